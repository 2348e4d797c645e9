use std::path::Path;

use super::*;
use crate::config::EnvConfig;
use crate::dataset::{Behaviour, Dataset, SplitSizes};
use crate::error::Result;
use crate::rng::{EnvRng, splitmix64};

/// A finished 2 train + 2 test collection of tiny det datasets.
fn collection(dir: &Path) -> Manifest {
    let cfg = EnvConfig::paper();
    let sizes = SplitSizes {
        support: 30,
        query: 20,
    };
    // The tasks and entries a collection of seed 0 has (the manifest cross-checks both).
    let (train, test) = Manifest::sample_tasks(&cfg, 2, 2, 0);
    let mut m = Manifest::plan(
        0,
        Behaviour::Det,
        sizes,
        "sampled",
        cfg.clone(),
        train,
        test,
    );
    for e in m.train.iter_mut().chain(m.test.iter_mut()) {
        let ds = Dataset::collect(&e.name, &cfg, &e.task, &Behaviour::Det, e.seed, sizes).unwrap();
        std::fs::create_dir_all(e.path(dir).parent().unwrap()).unwrap();
        ds.write(e.path(dir)).unwrap();
        e.record(dir).unwrap();
    }
    m.write(dir).unwrap();
    m
}

fn err_of(r: Result<impl std::fmt::Debug>) -> String {
    r.unwrap_err().to_string()
}

#[test]
fn round_trip_verify_and_load() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let m = collection(d);
    let (back, sha) = Manifest::read_with_sha256(d).unwrap();
    assert_eq!(back, m);
    assert!(back.complete);
    assert_eq!(sha, Manifest::file_sha256(&Manifest::path(d)).unwrap().0);
    back.verify(d).unwrap();
    // `complete` is the last key of the file.
    let text = std::fs::read_to_string(Manifest::path(d)).unwrap();
    assert!(
        text.trim_end()
            .trim_end_matches('}')
            .trim_end()
            .ends_with("\"complete\": true")
    );

    let (_, train) = Manifest::load_train(d).unwrap();
    assert_eq!(train.len(), 2);
    assert_eq!(train[1].meta.name, "train-001");
    let (_, test) = Manifest::load_test(d, Some(1), Some(40)).unwrap();
    assert_eq!(test.len(), 1);
    assert_eq!(
        (test[0].name.as_str(), test[0].data.len()),
        ("test-000", 40)
    );
    let (_, all) = Manifest::load_test(d, None, None).unwrap();
    assert_eq!(all[1].data.len(), 50);
}

/// `TestTasks` reads task by task what `load_test` reads at once, checks the same
/// limits, and its `verify` finds a damaged file before any task is read.
#[test]
fn test_tasks_load_one_at_a_time_what_load_test_loads() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    collection(d);
    let (_, all) = Manifest::load_test(d, None, Some(45)).unwrap();
    let lazy = TestTasks::open(d, None, Some(45)).unwrap();
    lazy.verify().unwrap();
    assert_eq!(lazy.len(), all.len());
    for (k, t) in all.iter().enumerate() {
        assert_eq!(lazy.name(k), t.name);
        assert_eq!(&lazy.load(k).unwrap(), t);
    }
    assert!(err_of(TestTasks::open(d, Some(3), None)).contains("max_tasks"));
    assert!(err_of(TestTasks::open(d, None, Some(51))).contains("max_rows"));
    let m = Manifest::read(d).unwrap();
    let path = m.test[1].path(d);
    let mut bytes = std::fs::read(&path).unwrap();
    let at = bytes.len() / 2;
    bytes[at] ^= 0x40;
    std::fs::write(&path, bytes).unwrap();
    let lazy = TestTasks::open(d, None, None).unwrap();
    let e = err_of(lazy.verify());
    assert!(e.contains("test-001"), "{e}");
    assert!(lazy.load(0).is_ok(), "the undamaged task still reads");
}

#[test]
fn out_of_range_limits_name_the_range() {
    let dir = tempfile::tempdir().unwrap();
    collection(dir.path());
    for (t, r, want) in [
        (Some(0), None, "max_tasks"),
        (Some(3), None, "1..=2"),
        (None, Some(0), "max_rows"),
        (None, Some(51), "1..=50"),
    ] {
        let e = err_of(Manifest::load_test(dir.path(), t, r));
        assert!(e.contains(want), "{want}: {e}");
    }
}

#[test]
fn tampered_byte_is_a_checksum_error_naming_the_file() {
    let dir = tempfile::tempdir().unwrap();
    let m = collection(dir.path());
    let p = m.test[1].path(dir.path());
    let mut b = std::fs::read(&p).unwrap();
    let mid = b.len() / 2;
    b[mid] ^= 0x40;
    std::fs::write(&p, b).unwrap();
    let e = err_of(m.verify(dir.path()));
    assert!(e.contains("test-001.mcap") && e.contains("sha256"), "{e}");
    let e = err_of(Manifest::load_test(dir.path(), None, None));
    assert!(e.contains("test-001.mcap") && e.contains("sha256"), "{e}");
}

#[test]
fn swapped_files_are_caught_by_checksum_and_by_metadata() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let mut m = collection(d);
    let (a, b) = (m.test[0].path(d), m.test[1].path(d));
    let tmp = d.join("swap");
    std::fs::rename(&a, &tmp).unwrap();
    std::fs::rename(&b, &a).unwrap();
    std::fs::rename(&tmp, &b).unwrap();
    let e = err_of(m.verify(d));
    // Different sizes or, at equal size, different checksums.
    assert!(
        e.contains("test-000.mcap") && (e.contains("sha256") || e.contains("size is")),
        "{e}"
    );
    // Even with the checksums swapped as well, the metadata gives the swap away.
    let (s0, s1) = (m.test[0].clone(), m.test[1].clone());
    (m.test[0].sha256, m.test[0].bytes) = (s1.sha256, s1.bytes);
    (m.test[1].sha256, m.test[1].bytes) = (s0.sha256, s0.bytes);
    m.write(d).unwrap();
    let m = Manifest::read(d).unwrap();
    let e = err_of(m.verify(d));
    assert!(
        e.contains("test-000.mcap") && e.contains("name is \"test-001\"") && e.contains("seed"),
        "{e}"
    );
    let e = err_of(Manifest::load_test(d, None, None));
    assert!(
        e.contains("metadata does not match entry `test-000`"),
        "{e}"
    );
}

#[test]
fn truncated_and_missing_files_are_errors() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let m = collection(d);
    let p = m.train[0].path(d);
    let b = std::fs::read(&p).unwrap();
    std::fs::write(&p, &b[..b.len() - 9]).unwrap();
    let e = err_of(m.verify(d));
    assert!(
        e.contains("train-000.mcap") && e.contains("truncated"),
        "{e}"
    );
    std::fs::remove_file(&p).unwrap();
    let e = err_of(m.verify(d));
    assert!(e.contains("train-000.mcap") && e.contains("missing"), "{e}");
}

#[test]
fn incomplete_missing_or_foreign_manifests_are_refused() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let e = err_of(Manifest::read(d));
    assert!(e.contains("not a finished collection"), "{e}");
    collection(d);
    let path = Manifest::path(d);
    let good: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
    let cases: [(&str, &str, serde_json::Value); 5] = [
        ("complete", "`complete` is not true", false.into()),
        ("version", "`version` = 1", 1.into()),
        ("version", "`version` = 3", 3.into()),
        ("format", "`format`", "mcqr-score-rows".into()),
        ("complete", "did not finish", serde_json::Value::Null),
    ];
    for (key, want, value) in cases {
        let mut v = good.clone();
        if value.is_null() {
            v.as_object_mut().unwrap().remove(key);
        } else {
            v[key] = value;
        }
        std::fs::write(&path, v.to_string()).unwrap();
        let e = err_of(Manifest::read(d));
        assert!(e.contains(want) && e.contains("tasks.json"), "{want}: {e}");
    }
    // A task that does not fit the config, a file listed twice.
    let mut v = good.clone();
    v["test"][0]["task"]["lambda"] = (-1.0).into();
    std::fs::write(&path, v.to_string()).unwrap();
    let e = err_of(Manifest::read(d));
    assert!(e.contains("`test[0].task`") && e.contains("lambda"), "{e}");
    let mut v = good.clone();
    v["test"][1]["file"] = v["test"][0]["file"].clone();
    std::fs::write(&path, v.to_string()).unwrap();
    let e = err_of(Manifest::read(d));
    assert!(e.contains("`test[1].file`") && e.contains("twice"), "{e}");
    // Writing needs every file recorded.
    let mut m: Manifest = serde_json::from_value(good).unwrap();
    m.test[0].sha256.clear();
    let e = err_of(m.write(d));
    assert!(e.contains("test-000") && e.contains("sha256"), "{e}");
}

#[test]
fn plan_names_and_seeds_as_collect_did() {
    let cfg = EnvConfig::paper();
    let (train, test) = Manifest::sample_tasks(&cfg, 2, 12, 5);
    let m = Manifest::plan(
        5,
        Behaviour::Det,
        SplitSizes::default(),
        "sampled",
        cfg,
        train,
        test,
    );
    assert_eq!(m.train[1].name, "train-001");
    assert_eq!(m.test[11].file, "test/test-011.mcap");
    // mcqr-cli collect's formula, written out.
    let want = EnvRng::stream(splitmix64(5 ^ 0x7465_7374_0000_0004), 11).next_u64();
    assert_eq!(m.test[11].seed, want);
    assert!(!m.complete && m.test[0].sha256.is_empty());
}

#[test]
fn collect_cheap_writes_a_verified_collection_under_a_collection_penalty() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let cfg = EnvConfig::paper();
    let (train, test) = Manifest::sample_tasks(&cfg, 1, 2, 3);
    let sizes = SplitSizes {
        support: 20,
        query: 10,
    };
    let mut m = Manifest::plan(3, Behaviour::Det, sizes, "sampled", cfg, train, test);
    m.collection_penalty = Some(1100.0);
    m.collect_cheap(d).unwrap();
    let back = Manifest::read(d).unwrap();
    back.verify(d).unwrap();
    let (_, t) = Manifest::load_test(d, None, None).unwrap();
    assert_eq!(t.len(), 2);
    let ds = Dataset::read(back.test[0].path(d)).unwrap();
    assert_eq!(ds.meta.uav().unwrap().config.penalty, 300.0);
    assert_eq!(ds.meta.uav().unwrap().reward_penalty(), 1100.0);
}

#[test]
fn collection_penalty_must_agree() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let mut m = collection(d);
    m.collection_penalty = Some(1100.0);
    m.write(d).unwrap();
    let e = err_of(Manifest::read(d).unwrap().verify(d));
    assert!(e.contains("collection_penalty"), "{e}");
}

#[test]
fn tasks_source_is_checked_against_what_it_claims() {
    let cfg = EnvConfig::paper();
    let sizes = SplitSizes {
        support: 30,
        query: 20,
    };
    let (train, test) = Manifest::sample_tasks(&cfg, 2, 3, 0);
    let plan = |source: &str, train: Vec<crate::task::Task>, test: Vec<crate::task::Task>| {
        Manifest::plan(0, Behaviour::Det, sizes, source, cfg.clone(), train, test)
    };
    assert_eq!(
        plan("sampled", train.clone(), test.clone()).tasks_source_problem(),
        None
    );
    // Sampled tasks that are not the seed's.
    let swapped = plan("sampled", test[..2].to_vec(), test.clone());
    assert!(
        swapped
            .tasks_source_problem()
            .unwrap()
            .contains("`train[0].task`")
    );

    // The λ sweep's label: no train tasks, its count of test tasks, each with its λ.
    let with_lambda = |l: f64| {
        test.iter()
            .map(|t| crate::task::Task {
                lambda: l,
                ..t.clone()
            })
            .collect::<Vec<_>>()
    };
    let label = Manifest::lambda_source(3, 100.0);
    assert_eq!(label, "the first 3 test layouts with λ = 100");
    assert_eq!(
        plan(&label, Vec::new(), with_lambda(100.0)).tasks_source_problem(),
        None
    );
    for (what, m) in [
        ("λ", plan(&label, Vec::new(), with_lambda(200.0))),
        (
            "count",
            plan(
                &Manifest::lambda_source(2, 100.0),
                Vec::new(),
                with_lambda(100.0),
            ),
        ),
        ("train", plan(&label, train.clone(), with_lambda(100.0))),
    ] {
        let p = m
            .tasks_source_problem()
            .unwrap_or_else(|| panic!("{what}: accepted"));
        assert!(
            p.contains("claims 3 test tasks") || p.contains("claims 2 test tasks"),
            "{what}: {p}"
        );
    }

    // Anything else names a tasks file and needs its hash.
    let mut file = plan("xyz", train.clone(), test.clone());
    let p = file.tasks_source_problem().unwrap();
    assert!(
        p.contains("`tasks_source` = \"xyz\"") && p.contains("tasks_file_sha256"),
        "{p}"
    );
    file.tasks_file_sha256 = Some("A".repeat(64));
    assert!(
        file.tasks_source_problem()
            .unwrap()
            .contains("lower-case hex")
    );
    file.tasks_file_sha256 = Some(sha256_hex(b"tasks"));
    assert_eq!(file.tasks_source_problem(), None);
    // Empty is never a source.
    assert!(
        plan(" ", train, test)
            .tasks_source_problem()
            .unwrap()
            .contains("empty")
    );
}

#[test]
fn a_manifest_whose_tasks_source_does_not_hold_is_refused_on_reading() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    collection(d);
    let path = Manifest::path(d);
    let text = std::fs::read_to_string(&path).unwrap();
    std::fs::write(&path, text.replace("\"sampled\"", "\"xyz\"")).unwrap();
    let e = err_of(Manifest::read(d));
    assert!(
        e.contains("`tasks_source` = \"xyz\"") && e.contains("tasks_file_sha256"),
        "{e}"
    );
}
