//! Dataset I/O: write and read one MCAP dataset of 1 M transitions of the paper
//! preset (2 UAVs, obs_dim 12; 500 k support + 500 k query rows, one message per episode).
//! Budget: each ≤ 2 s.
//!
//! Run: `cargo bench --bench dataset_io` (10 samples each, about a minute in all).

use std::hint::black_box;
use std::time::Duration;

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use uav_env::dataset::rollout;
use uav_env::{Behaviour, Dataset, DatasetMeta, EnvConfig, SplitSizes, TaskDistribution};

const ROWS: usize = 1_000_000;

/// 1 M transitions of the eps-det:0.3 behaviour (realistic, partly compressible data).
fn million() -> Dataset {
    let cfg = EnvConfig::paper();
    let task = TaskDistribution::new(&cfg).sample(3);
    let behaviour = Behaviour::EpsDet { epsilon: 0.3 };
    let mut policy = uav_env::dataset::behaviour_policy(&behaviour, &cfg, &task, 1).unwrap();
    let experience = rollout(&cfg, &task, policy.as_mut(), ROWS, 1).unwrap();
    let meta = DatasetMeta::new("bench", cfg, task, behaviour, 1);
    let sizes = SplitSizes {
        support: ROWS / 2,
        query: ROWS / 2,
    };
    Dataset::from_experience(meta, &experience, 0, sizes).unwrap()
}

fn dataset_io(c: &mut Criterion) {
    let ds = million();
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("million.mcap");
    ds.write(&path).unwrap();
    let size = std::fs::metadata(&path).unwrap().len();
    eprintln!(
        "dataset_io: 1 M transitions -> {:.1} MiB on disk",
        size as f64 / (1 << 20) as f64
    );

    let mut g = c.benchmark_group("dataset_io");
    g.sample_size(10);
    g.warm_up_time(Duration::from_millis(500));
    g.measurement_time(Duration::from_secs(12));
    g.throughput(Throughput::Elements(ROWS as u64));
    g.bench_function("write_1M_transitions", |b| {
        b.iter(|| ds.write(black_box(&path)).unwrap())
    });
    g.bench_function("read_1M_transitions", |b| {
        b.iter(|| black_box(Dataset::read(black_box(&path)).unwrap()))
    });
    g.finish();
}

criterion_group!(benches, dataset_io);
criterion_main!(benches);
