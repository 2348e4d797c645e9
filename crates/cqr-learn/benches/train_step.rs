//! `cargo bench -p cqr-learn --bench train_step`
//!
//! - `train_step/ctde-cqr`: one CTDE-CQR gradient step at paper settings — 2 agents, batch
//!   64, obs 12 → 256 → 256 → 55·8 — including the loss, backward, global clip, Adam and the
//!   Polyak update, on one thread (Flex is built without `rayon`). Also I-CQR and CTDE-CQL
//!   for comparison. `bench/compare_torch.py` times the identical step in PyTorch.
//! - `loss/…`: the loss alone as the host step runs it on burn tensors (forward on the
//!   networks' outputs, autodiff backward to ∂L/∂Z) — the reference the host loss
//!   (`loss/host.rs`) replaced in the step; what it cost is what the step saved.
//! - `act/…`: batched greedy action selection for 1,024 observations.
//!
//! `MCQR_BENCH_CLOCK=cpu` measures the bench thread's CPU time instead of wall time.

use std::hint::black_box;

use cqr_learn::{AgentNets, Algorithm, Batch, Learner, LearnerConfig, Policy, QNetConfig, Risk};
use criterion::measurement::Measurement;
use criterion::{Criterion, Throughput};
use rand::{RngExt, SeedableRng};
use rand_pcg::Pcg64;
use uav_env::Transitions;

const AGENTS: usize = 2;
const OBS: usize = 12;
const ACTIONS: usize = 55;

/// Env-shaped random transitions (cells 0..10, AoI 1..100, rewards in the hundreds).
fn data(rows: usize, seed: u64) -> Transitions {
    let mut rng = Pcg64::seed_from_u64(seed);
    let mut t = Transitions::with_capacity(AGENTS, OBS, rows);
    let obs = |rng: &mut Pcg64| -> Vec<f32> {
        let mut o = vec![
            rng.random_range(0..10) as f32,
            rng.random_range(0..10) as f32,
        ];
        o.extend((0..OBS - 2).map(|_| rng.random_range(1..=100) as f32));
        o
    };
    for _ in 0..rows {
        for _ in 0..AGENTS {
            t.obs.extend(obs(&mut rng));
            t.next_obs.extend(obs(&mut rng));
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

fn train_step<M: Measurement>(c: &mut Criterion<M>) {
    let d = data(64, 1);
    let mut g = c.benchmark_group("train_step");
    g.throughput(Throughput::Elements(64));
    for alg in [Algorithm::CtdeCqr, Algorithm::ICqr, Algorithm::CtdeCql] {
        let cfg = LearnerConfig::paper(alg, AGENTS, OBS, ACTIONS);
        let mut learner = Learner::new(cfg).unwrap();
        let batch = Batch::all(&d, learner.device());
        g.bench_function(alg.name(), |b| {
            b.iter(|| black_box(learner.train_step(&batch)))
        });
    }
    g.finish();
}

/// The loss alone through burn's autodiff (the reference the host step is tested against):
/// forward on leaf tensors of the networks'
/// outputs Z(o), Ẑ(o′) (2 agents × 64 × 8 × 55), backward to ∂L/∂Z, values read back.
fn loss_only<M: Measurement>(c: &mut Criterion<M>) {
    use burn::prelude::*;
    use cqr_learn::reference::{AgentQuantiles, forward};
    let d = data(64, 1);
    let mut g = c.benchmark_group("loss");
    g.throughput(Throughput::Elements(64));
    for alg in [Algorithm::CtdeCqr, Algorithm::ICqr, Algorithm::CtdeCql] {
        let cfg = LearnerConfig::paper(alg, AGENTS, OBS, ACTIONS);
        let learner = Learner::new(cfg).unwrap();
        let device = learner.device().clone();
        let batch = Batch::all(&d, &device);
        let n = learner.config().net.quantiles;
        let mut rng = Pcg64::seed_from_u64(5);
        let z: Vec<Vec<f32>> = (0..2 * AGENTS)
            .map(|_| {
                (0..64 * n * ACTIONS)
                    .map(|_| rng.random_range(-300.0..0.0))
                    .collect()
            })
            .collect();
        g.bench_function(alg.name(), |b| {
            b.iter(|| {
                let mut leaves = Vec::new();
                let agents: Vec<AgentQuantiles> = (0..AGENTS)
                    .map(|i| {
                        let shape = [64, n, ACTIONS];
                        let zi = Tensor::<3>::from_data(
                            TensorData::new(z[2 * i].clone(), shape),
                            &device,
                        )
                        .require_grad();
                        leaves.push(zi.clone());
                        AgentQuantiles {
                            z: zi,
                            z_next: Tensor::<3>::from_data(
                                TensorData::new(z[2 * i + 1].clone(), shape),
                                &device,
                            ),
                            actions: batch.actions[i].clone(),
                        }
                    })
                    .collect();
                let parts = forward(
                    learner.loss(),
                    agents,
                    batch.reward.clone(),
                    batch.done.clone(),
                );
                let v = parts.values();
                let grads = parts.total.backward();
                let dz: Vec<_> = leaves
                    .iter()
                    .map(|l| l.grad(&grads).map(|g| g.into_data()))
                    .collect();
                black_box((v, dz))
            })
        });
    }
    g.finish();
}

fn act<M: Measurement>(c: &mut Criterion<M>) {
    let n = 1024;
    let d = data(n, 2);
    let mut g = c.benchmark_group("act");
    g.throughput(Throughput::Elements(n as u64));
    for (name, risk) in [
        ("mean", Risk::Mean),
        ("cvar0.15", Risk::Cvar { beta: 0.15 }),
    ] {
        let cfg = QNetConfig::paper(OBS, ACTIONS, 8);
        let nets = AgentNets::init(&cfg, AGENTS, 3, &burn::tensor::Device::flex()).unwrap();
        let policy = Policy::new(&nets, risk).unwrap();
        // 1,024 joint observations = 1,024 rows × 2 UAVs (2,048 network evaluations)
        g.bench_function(format!("{name}/1024x2agents"), |b| {
            b.iter(|| black_box(policy.act(black_box(&d.obs), n).unwrap()))
        });
        let single = AgentNets {
            nets: vec![nets.nets[0].clone()],
        };
        let policy1 = Policy::new(&single, risk).unwrap();
        let obs1: Vec<f32> = (0..n).flat_map(|r| d.obs_of(r, 0).to_vec()).collect();
        g.bench_function(format!("{name}/1024x1agent"), |b| {
            b.iter(|| black_box(policy1.act(black_box(&obs1), n).unwrap()))
        });
    }
    g.finish();
}

#[path = "../../../benches/support/thread_cpu.rs"]
mod thread_cpu;

fn configure<M: Measurement>(c: Criterion<M>) -> Criterion<M> {
    c.sample_size(30)
        .measurement_time(std::time::Duration::from_secs(4))
        .configure_from_args()
}

/// Wall time by default; `MCQR_BENCH_CLOCK=cpu` times the bench thread's CPU time instead
/// (fairer on a shared machine: time spent waiting for a core is not counted).
fn main() {
    if std::env::var("MCQR_BENCH_CLOCK").as_deref() == Ok("cpu") {
        let mut c = configure(Criterion::default().with_measurement(thread_cpu::ThreadCpu));
        train_step(&mut c);
        loss_only(&mut c);
        act(&mut c);
        c.final_summary();
    } else {
        let mut c = configure(Criterion::default());
        train_step(&mut c);
        loss_only(&mut c);
        act(&mut c);
        c.final_summary();
    }
}
