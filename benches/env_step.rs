//! Environment throughput: a single step of the paper preset (with the risk draw), and
//! batched steps for 1, 64 and 1024 environments and for 2, 4 and 8 UAVs.
//!
//! Run: `cargo bench --bench env_step` (wall time), or `MCQR_BENCH_CLOCK=cpu cargo bench
//! --bench env_step` to time the bench thread's own CPU time — the number to quote on a
//! shared machine, where wall time also counts waiting for a core.

use std::hint::black_box;
use std::time::Duration;

use criterion::measurement::Measurement;
use criterion::{BenchmarkId, Criterion, Throughput};
use uav_env::{BatchEnv, Env, EnvConfig, EnvRng, Task, TaskDistribution};

/// Actions drawn once up front, so the bench measures the env and not the policy.
fn action_table(cfg: &EnvConfig, rows: usize, seed: u64) -> Vec<u32> {
    let mut rng = EnvRng::seed_from(seed);
    (0..rows)
        .map(|_| rng.below(cfg.num_actions() as u64) as u32)
        .collect()
}

/// A task whose risk region covers the middle of the grid, so that UAVs wander in and out
/// of it and the risk draw is exercised.
fn paper_task(cfg: &EnvConfig) -> Task {
    let mut t = TaskDistribution::new(cfg).sample(1);
    t.risk_origin = [3, 2];
    t
}

fn single_step<M: Measurement>(c: &mut Criterion<M>) {
    let cfg = EnvConfig::paper();
    let mut env = Env::new(cfg.clone(), paper_task(&cfg)).unwrap();
    env.reset(1);
    const ROWS: usize = 4096;
    let table = action_table(&cfg, ROWS * 2, 3);
    let mut obs = vec![0f32; 2 * cfg.obs_dim()];
    let mut k = 0;
    let mut g = c.benchmark_group("env_step");
    g.throughput(Throughput::Elements(1));
    g.bench_function("paper_single_step_with_obs", |b| {
        b.iter(|| {
            if env.is_done() {
                env.reset_continue();
            }
            let s = env.step(&table[2 * k..2 * k + 2]).unwrap();
            env.observe_all(&mut obs);
            k = (k + 1) % ROWS;
            black_box((s, &obs));
        })
    });
    g.finish();
}

fn batched<M: Measurement>(c: &mut Criterion<M>) {
    let mut g = c.benchmark_group("batch_step");
    for uavs in [2u32, 4, 8] {
        let cfg = EnvConfig {
            uavs,
            ..EnvConfig::paper()
        };
        for n in [1usize, 64, 1024] {
            if uavs != 2 && n != 1024 {
                continue;
            }
            let tasks: Vec<Task> = TaskDistribution::new(&cfg).sample_n(n, 5);
            let mut batch = BatchEnv::new(&cfg, &tasks, 9).unwrap();
            const ROWS: usize = 16;
            let table = action_table(&cfg, ROWS * n * uavs as usize, 4);
            let stride = n * uavs as usize;
            let mut k = 0;
            g.throughput(Throughput::Elements(n as u64));
            g.bench_with_input(BenchmarkId::new(format!("uavs{uavs}"), n), &n, |b, _| {
                b.iter(|| {
                    batch.step(&table[k * stride..(k + 1) * stride]).unwrap();
                    k = (k + 1) % ROWS;
                    black_box(batch.obs());
                })
            });
        }
    }
    g.finish();
}

#[path = "support/thread_cpu.rs"]
mod thread_cpu;

fn configure<M: Measurement>(c: Criterion<M>) -> Criterion<M> {
    c.sample_size(30)
        .measurement_time(Duration::from_secs(2))
        .warm_up_time(Duration::from_millis(500))
        .configure_from_args()
}

fn main() {
    if std::env::var("MCQR_BENCH_CLOCK").as_deref() == Ok("cpu") {
        let mut c = configure(Criterion::default().with_measurement(thread_cpu::ThreadCpu));
        single_step(&mut c);
        batched(&mut c);
        c.final_summary();
    } else {
        let mut c = configure(Criterion::default());
        single_step(&mut c);
        batched(&mut c);
        c.final_summary();
    }
}
