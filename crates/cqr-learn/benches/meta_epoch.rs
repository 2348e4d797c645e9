//! One meta-epoch of M-CTDE-CQR at the paper's settings (2 UAVs, 10 devices, 256-256
//! networks, N = 8, U = 5 tasks of 3,000 + 3,000 rows, batch 64, k = 1 inner step), for each
//! [`MetaBudget`] and both meta-gradient modes:
//!
//! - `whole-set/{mode}`: one epoch (= one outer step on the whole support and query sets);
//! - `minibatch/{mode}`: one epoch (= one outer step on one minibatch of each);
//! - `per-query-minibatch-step/{mode}`: **one outer step** of a `per-query-minibatch` epoch
//!   (whole-support inner step of each task, one query minibatch): the tasks' query splits are
//!   cut to 64 rows so that an epoch is one step. A full epoch is ⌈3000/64⌉ = 47 such steps.
//!
//! The target is fd-hvp ≤ 2.5× first-order. The 100-epoch paper meta-train (whole-set) is
//! timed by `MCQR_BENCH_FULL=1 cargo bench -p cqr-learn --bench meta_epoch` (one run,
//! printed). `MCQR_BENCH_CLOCK=cpu` measures the bench thread's CPU time instead of wall
//! time. Quick run: `… --bench meta_epoch -- --sample-size 10`.

use std::hint::black_box;
use std::time::{Duration, Instant};

use cqr_learn::Algorithm;
use cqr_learn::maml::{MetaBudget, MetaConfig, MetaGradMode, MetaLearner, TaskData};
use criterion::measurement::Measurement;
use criterion::{Criterion, SamplingMode, Throughput};
use rand::{RngExt, SeedableRng};
use rand_pcg::Pcg64;
use uav_env::Transitions;

const AGENTS: usize = 2;
const DEVICES: usize = 10;
const OBS: usize = 2 + DEVICES;
const ACTIONS: usize = 5 * (DEVICES + 1);

/// A synthetic split with the paper's shapes (values do not matter for timing).
fn split(rows: usize, seed: u64) -> Transitions {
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
        t.reward.push(rng.random_range(-50.0..0.0));
        t.done.push(0);
    }
    t
}

fn tasks() -> Vec<TaskData> {
    (0..10)
        .map(|k| TaskData {
            name: format!("train-{k:03}"),
            support: split(3000, 2 * k),
            query: split(3000, 2 * k + 1),
        })
        .collect()
}

#[path = "../../../benches/support/thread_cpu.rs"]
mod thread_cpu;

fn config(mode: MetaGradMode, budget: MetaBudget) -> MetaConfig {
    let mut cfg = MetaConfig::paper(Algorithm::MCtdeCqr, AGENTS, OBS, ACTIONS);
    cfg.mode = mode;
    cfg.budget = budget;
    cfg
}

const MODES: [MetaGradMode; 2] = [MetaGradMode::FirstOrder, MetaGradMode::FdHvp];

fn bench<M: Measurement>(c: &mut Criterion<M>) {
    let data = tasks();
    if std::env::var("MCQR_BENCH_FULL").is_ok() {
        for mode in MODES {
            let mut m = MetaLearner::new(config(mode, MetaBudget::WholeSet), &data).unwrap();
            let t0 = Instant::now();
            for _ in 0..100 {
                black_box(m.meta_epoch().unwrap());
            }
            eprintln!(
                "full paper meta-train (100 whole-set epochs, {mode}): {:.2} s",
                t0.elapsed().as_secs_f64()
            );
        }
    }
    // One query minibatch per task: a per-query-minibatch epoch is then one outer step.
    let short: Vec<TaskData> = data
        .iter()
        .map(|t| TaskData {
            query: t.query.slice(0..64),
            ..t.clone()
        })
        .collect();
    let mut g = c.benchmark_group("meta_epoch_m_ctde_cqr");
    g.throughput(Throughput::Elements(5));
    g.sampling_mode(SamplingMode::Flat);
    g.sample_size(10).measurement_time(Duration::from_secs(8));
    for (budget, name, tasks) in [
        (MetaBudget::WholeSet, "whole-set", &data),
        (MetaBudget::Minibatch, "minibatch", &data),
        (
            MetaBudget::PerQueryMinibatch,
            "per-query-minibatch-step",
            &short,
        ),
    ] {
        for mode in MODES {
            let mut m = MetaLearner::new(config(mode, budget), tasks).unwrap();
            g.bench_function(format!("{name}/{mode}"), |b| {
                b.iter(|| black_box(m.meta_epoch().unwrap()))
            });
        }
    }
    g.finish();
}

fn configure<M: Measurement>(c: Criterion<M>) -> Criterion<M> {
    c.configure_from_args()
}

/// Wall time by default; `MCQR_BENCH_CLOCK=cpu` times the bench thread's CPU time instead.
fn main() {
    if std::env::var("MCQR_BENCH_CLOCK").as_deref() == Ok("cpu") {
        let mut c = configure(Criterion::default().with_measurement(thread_cpu::ThreadCpu));
        bench(&mut c);
        c.final_summary();
    } else {
        let mut c = configure(Criterion::default());
        bench(&mut c);
        c.final_summary();
    }
}
