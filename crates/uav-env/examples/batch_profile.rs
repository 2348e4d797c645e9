//! Steps a 1024-env batch for a fixed number of steps (for profiling with callgrind/perf).
use uav_env::{BatchEnv, EnvConfig, EnvRng, TaskDistribution};
fn main() {
    let steps: usize = std::env::args()
        .nth(1)
        .and_then(|s| s.parse().ok())
        .unwrap_or(1000);
    let cfg = EnvConfig::paper();
    let tasks = TaskDistribution::new(&cfg).sample_n(1024, 5);
    let mut b = BatchEnv::new(&cfg, &tasks, 1).unwrap();
    let mut rng = EnvRng::seed_from(3);
    let table: Vec<u32> = (0..16 * 2048).map(|_| rng.below(55) as u32).collect();
    let t0 = std::time::Instant::now();
    for k in 0..steps {
        let r = k % 16;
        b.step(&table[r * 2048..(r + 1) * 2048]).unwrap();
    }
    let dt = t0.elapsed().as_secs_f64();
    println!("{:.2} M env-steps/s", (steps * 1024) as f64 / dt / 1e6);
}
