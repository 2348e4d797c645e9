//! `MCQR_BENCH_CLOCK=cpu cargo bench -p cqr-learn --bench kernels`
//!
//! The learner's deterministic matrix kernels (`cqr_learn::matmul`, one FMA chain per output
//! element) side by side with the general-purpose `gemm` 0.19 kernels they replaced, in one
//! run, on the three workloads whose speed matters:
//!
//! - `ctde_cqr_step/{fma-chain,gemm-0.19}`: one CTDE-CQR gradient step at paper settings (2
//!   agents, batch 64, obs 12 → 256 → 256 → 55·8; loss, backward, clip, Adam, Polyak);
//! - `meta_epoch/{…}`: one whole-set first-order M-CTDE-CQR meta-epoch (5 tasks of 3,000 +
//!   3,000 rows, the paper's networks);
//! - `dqn_behaviour/{…}`: 300 steps of the online DQN behaviour (ε = 0.01: nearly every action
//!   greedy; one gradient step on 32 replay rows per UAV per step);
//!
//! and `matmul/{shape}/{kernel}` for the products of the step, in GFLOP/s (criterion's
//! throughput is in FLOPs), for the % of the FMA peak. `MCQR_BENCH_CLOCK=cpu` measures the
//! bench thread's CPU time (fair on a shared machine); the default is wall time.

use std::hint::black_box;
use std::time::Duration;

use cqr_learn::maml::{MetaBudget, MetaConfig, MetaGradMode, MetaLearner, TaskData};
use cqr_learn::matmul::{Kernel, bench_matmul, with_gemm_baseline, with_kernel};
use cqr_learn::{Algorithm, Batch, Learner, LearnerConfig, OnlineDqnConfig, train_behaviour};
use criterion::measurement::Measurement;
use criterion::{Criterion, SamplingMode, Throughput};
use rand::{RngExt, SeedableRng};
use rand_pcg::Pcg64;
use uav_env::{EnvConfig, TaskDistribution, Transitions};

const AGENTS: usize = 2;
const OBS: usize = 12;
const ACTIONS: usize = 55;

/// Env-shaped random transitions.
fn data(rows: usize, seed: u64) -> Transitions {
    let mut rng = Pcg64::seed_from_u64(seed);
    let mut t = Transitions::with_capacity(AGENTS, OBS, rows);
    for _ in 0..rows {
        for _ in 0..AGENTS {
            for _ in 0..OBS {
                t.obs.push(rng.random_range(0.0..10.0));
                t.next_obs.push(rng.random_range(0.0..10.0));
            }
            t.actions.push(rng.random_range(0..ACTIONS as u32));
            t.power_w.push(0.0);
            t.in_risk.push(0);
            t.penalty.push(0);
            t.served.push(-1);
        }
        t.reward.push(rng.random_range(-400.0..-20.0));
        t.done.push(u8::from(rng.random_bool(0.01)));
    }
    t
}

/// The two ways to compute a product: ours (the CPU's fastest deterministic kernel) and the
/// `gemm` crate's.
const BACKENDS: [&str; 2] = ["fma-chain", "gemm-0.19"];

fn on<R>(backend: &str, f: impl FnOnce() -> R) -> R {
    match backend {
        "gemm-0.19" => with_gemm_baseline(f),
        _ => with_kernel(Kernel::detected(), f),
    }
}

fn step<M: Measurement>(c: &mut Criterion<M>) {
    let d = data(64, 1);
    let mut g = c.benchmark_group("ctde_cqr_step");
    g.throughput(Throughput::Elements(64));
    for backend in BACKENDS {
        let cfg = LearnerConfig::paper(Algorithm::CtdeCqr, AGENTS, OBS, ACTIONS);
        let mut learner = Learner::new(cfg).unwrap();
        let batch = Batch::all(&d, learner.device());
        g.bench_function(backend, |b| {
            b.iter(|| on(backend, || black_box(learner.train_step(&batch))))
        });
    }
    g.finish();
}

fn meta_epoch<M: Measurement>(c: &mut Criterion<M>) {
    let tasks: Vec<TaskData> = (0..10)
        .map(|k| TaskData {
            name: format!("train-{k:03}"),
            support: data(3000, 2 * k),
            query: data(3000, 2 * k + 1),
        })
        .collect();
    let mut g = c.benchmark_group("meta_epoch");
    g.sampling_mode(SamplingMode::Flat);
    g.sample_size(10).measurement_time(Duration::from_secs(20));
    for backend in BACKENDS {
        let mut cfg = MetaConfig::paper(Algorithm::MCtdeCqr, AGENTS, OBS, ACTIONS);
        cfg.mode = MetaGradMode::FirstOrder;
        cfg.budget = MetaBudget::WholeSet;
        let mut m = MetaLearner::new(cfg, &tasks).unwrap();
        g.bench_function(backend, |b| {
            b.iter(|| on(backend, || black_box(m.meta_epoch().unwrap())))
        });
    }
    g.finish();
}

fn dqn_behaviour<M: Measurement>(c: &mut Criterion<M>) {
    let env = EnvConfig::paper();
    let task = TaskDistribution::new(&env).sample(0);
    let cfg = OnlineDqnConfig {
        episodes: 3,
        eps_start: 0.01,
        eps_end: 0.01,
        support: 0..100,
        query: 100..200,
        ..OnlineDqnConfig::default()
    };
    let mut g = c.benchmark_group("dqn_behaviour");
    g.throughput(Throughput::Elements(3 * u64::from(env.episode_len)));
    g.sample_size(10).measurement_time(Duration::from_secs(10));
    for backend in BACKENDS {
        g.bench_function(backend, |b| {
            b.iter(|| {
                on(backend, || {
                    black_box(train_behaviour(&env, &task, &cfg, |_| {}).unwrap())
                })
            })
        });
    }
    g.finish();
}

fn matmul<M: Measurement>(c: &mut Criterion<M>) {
    let mut g = c.benchmark_group("matmul");
    // (name, m, k, n, a transposed, b transposed): the products of one agent's step.
    let shapes = [
        ("fwd-64x12x256", 64, 12, 256, false, false),
        ("fwd-64x256x256", 64, 256, 256, false, false),
        ("fwd-64x256x440", 64, 256, 440, false, false),
        ("dW-12x64x256", 12, 64, 256, true, false),
        ("dW-256x64x256", 256, 64, 256, true, false),
        ("dX-64x440x256", 64, 440, 256, false, true),
    ];
    let mut rng = Pcg64::seed_from_u64(11);
    for (name, m, k, n, ta, tb) in shapes {
        let a: Vec<f32> = (0..m * k).map(|_| rng.random_range(-1.0..1.0)).collect();
        let b: Vec<f32> = (0..k * n).map(|_| rng.random_range(-1.0..1.0)).collect();
        let mut dst = vec![0f32; m * n];
        g.throughput(Throughput::Elements((2 * m * n * k) as u64));
        let mut kernels: Vec<String> = Kernel::available()
            .into_iter()
            .filter(|k| *k != Kernel::Scalar)
            .map(|k| k.name().to_owned())
            .collect();
        kernels.push("gemm-0.19".into());
        for kernel in kernels {
            g.bench_function(format!("{name}/{kernel}"), |bch| {
                bch.iter(|| {
                    let run = || bench_matmul(&mut dst, &a, &b, (m, k, n), (ta, tb));
                    match Kernel::ALL.into_iter().find(|x| x.name() == kernel) {
                        Some(x) => with_kernel(x, run),
                        None => with_gemm_baseline(run),
                    }
                })
            });
        }
    }
    g.finish();
}

#[path = "../../../benches/support/thread_cpu.rs"]
mod thread_cpu;

fn configure<M: Measurement>(c: Criterion<M>) -> Criterion<M> {
    c.sample_size(30)
        .measurement_time(Duration::from_secs(4))
        .configure_from_args()
}

fn run<M: Measurement>(mut c: Criterion<M>) {
    eprintln!(
        "kernel: {} (of {:?})",
        Kernel::detected(),
        Kernel::available()
    );
    matmul(&mut c);
    step(&mut c);
    dqn_behaviour(&mut c);
    meta_epoch(&mut c);
    c.final_summary();
}

fn main() {
    if std::env::var("MCQR_BENCH_CLOCK").as_deref() == Ok("cpu") {
        run(configure(
            Criterion::default().with_measurement(thread_cpu::ThreadCpu),
        ));
    } else {
        run(configure(Criterion::default()));
    }
}
