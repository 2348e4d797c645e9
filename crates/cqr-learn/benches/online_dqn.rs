//! `cargo bench -p cqr-learn --bench online_dqn`
//!
//! The online DQN behaviour of design §3 (the `dqn` collection of every dataset task), at the
//! paper's settings: two UAVs, each an MLP 14 → 256 → 256 → 55 over the global state, one
//! ε-greedy action and one gradient step on a replay minibatch of 32 per UAV per
//! environment step.
//!
//! - `online_dqn/greedy_steps`: 3 episodes (300 environment steps, ε at its floor 0.01 from
//!   the start, so nearly every action is greedy) after 500 random prefill steps; the
//!   throughput is environment steps. This is the steady state of a collection task (its
//!   last 20,000 of 30,000 steps); the per-step time × 30,000 is a task's time, less the
//!   first 10,000 steps' mostly random actions.
//! - `online_dqn/random_steps`: the same with ε = 1 (no greedy action), so the difference
//!   of the two is the acting's cost.
//!
//! `MCQR_BENCH_CLOCK=cpu` measures the bench thread's CPU time instead of wall time.

use std::hint::black_box;

use cqr_learn::{OnlineDqnConfig, train_behaviour};
use criterion::measurement::Measurement;
use criterion::{Criterion, Throughput};
use uav_env::{EnvConfig, TaskDistribution};

const EPISODES: usize = 3;

fn config(eps: f64) -> OnlineDqnConfig {
    OnlineDqnConfig {
        episodes: EPISODES,
        eps_start: eps,
        eps_end: eps,
        support: 0..100,
        query: 100..200,
        ..OnlineDqnConfig::default()
    }
}

fn online_dqn<M: Measurement>(c: &mut Criterion<M>) {
    let env = EnvConfig::paper();
    let task = TaskDistribution::new(&env).sample(0);
    let steps = EPISODES as u64 * u64::from(env.episode_len);
    let mut g = c.benchmark_group("online_dqn");
    g.throughput(Throughput::Elements(steps));
    for (name, eps) in [("greedy_steps", 0.01), ("random_steps", 1.0)] {
        let cfg = config(eps);
        g.bench_function(name, |b| {
            b.iter(|| black_box(train_behaviour(&env, &task, &cfg, |_| {}).unwrap()))
        });
    }
    g.finish();
}

#[path = "../../../benches/support/thread_cpu.rs"]
mod thread_cpu;

fn configure<M: Measurement>(c: Criterion<M>) -> Criterion<M> {
    c.sample_size(10)
        .measurement_time(std::time::Duration::from_secs(8))
        .configure_from_args()
}

/// Wall time by default; `MCQR_BENCH_CLOCK=cpu` times the bench thread's CPU time instead
/// (fairer on a shared machine: time spent waiting for a core is not counted).
fn main() {
    if std::env::var("MCQR_BENCH_CLOCK").as_deref() == Ok("cpu") {
        let mut c = configure(Criterion::default().with_measurement(thread_cpu::ThreadCpu));
        online_dqn(&mut c);
        c.final_summary();
    } else {
        let mut c = configure(Criterion::default());
        online_dqn(&mut c);
        c.final_summary();
    }
}
