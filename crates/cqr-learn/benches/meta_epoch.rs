//! One meta-epoch of M-CTDE-CQR at the paper's settings (2 UAVs, 10 devices, 256-256
//! networks, N = 8, U = 5 tasks, batch 64, k = 1 inner step): first-order vs fd-hvp.
//! Issue 5 requires fd-hvp ≤ 2.5× first-order. The 100-epoch paper meta-train is timed by
//! `MCQR_BENCH_FULL=1 cargo bench -p cqr-learn --bench meta_epoch` (one run, printed).

use std::hint::black_box;
use std::time::{Duration, Instant};

use cqr_learn::Algorithm;
use cqr_learn::maml::{MetaConfig, MetaGradMode, MetaLearner, TaskData};
use criterion::{Criterion, Throughput, criterion_group, criterion_main};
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

fn config(mode: MetaGradMode) -> MetaConfig {
    let mut cfg = MetaConfig::paper(Algorithm::MCtdeCqr, AGENTS, OBS, ACTIONS);
    cfg.mode = mode;
    cfg
}

fn bench(c: &mut Criterion) {
    let data = tasks();
    if std::env::var("MCQR_BENCH_FULL").is_ok() {
        for mode in [MetaGradMode::FirstOrder, MetaGradMode::FdHvp] {
            let mut m = MetaLearner::new(config(mode), &data).unwrap();
            let t0 = Instant::now();
            for _ in 0..100 {
                black_box(m.meta_epoch());
            }
            eprintln!(
                "full paper meta-train (100 epochs, {mode}): {:.2} s",
                t0.elapsed().as_secs_f64()
            );
        }
    }
    let mut g = c.benchmark_group("meta_epoch_m_ctde_cqr");
    g.throughput(Throughput::Elements(5));
    g.sample_size(20).measurement_time(Duration::from_secs(8));
    for mode in [MetaGradMode::FirstOrder, MetaGradMode::FdHvp] {
        let mut m = MetaLearner::new(config(mode), &data).unwrap();
        g.bench_function(mode.name(), |b| b.iter(|| black_box(m.meta_epoch())));
    }
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
