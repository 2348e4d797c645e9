//! The `dqn` behaviour of `mcqr-cli collect` (cqr-learn's online DQN, design §3).

use std::process::Command;
use std::time::Instant;

use uav_env::{Behaviour, Dataset};

mod common;

fn collect(args: &[&str]) {
    collect_on("auto", args);
}

/// `mcqr-cli collect args` with `MCQR_KERNEL=kernel`.
fn collect_on(kernel: &str, args: &[&str]) {
    let out = Command::new(env!("CARGO_BIN_EXE_mcqr-cli"))
        .env("MCQR_KERNEL", kernel)
        .arg("collect")
        .args(args)
        .output()
        .expect("the mcqr-cli binary runs");
    assert!(
        out.status.success(),
        "mcqr-cli collect {args:?} failed:\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
}

/// Mean return over the complete episodes of both splits.
fn mean_return(ds: &Dataset) -> f64 {
    let (s, q) = ds.stats();
    let all: Vec<f64> = s.returns.iter().chain(&q.returns).copied().collect();
    assert!(!all.is_empty());
    all.iter().sum::<f64>() / all.len() as f64
}

#[test]
fn dqn_behaviour_writes_its_kept_windows_and_settings() {
    let tmp = tempfile::tempdir().unwrap();
    let cfg = tmp.path().join("tiny.toml");
    std::fs::write(&cfg, "episode_len = 10\n").unwrap();
    let out = tmp.path().join("d");
    let (cfg_s, out_s) = (cfg.display().to_string(), out.display().to_string());
    let args = [
        "--behaviour",
        "dqn",
        "--dqn-episodes",
        "6",
        "--train-tasks",
        "1",
        "--test-tasks",
        "1",
        "--support",
        "20",
        "--query",
        "15",
        "--seed",
        "4",
        "--config",
        &cfg_s,
        "--out",
        &out_s,
    ];
    collect(&args);
    let ds = Dataset::read(out.join("test/test-000.mcap")).unwrap();
    assert_eq!((ds.support.len(), ds.query.len()), (20, 15));
    // 60 recorded steps; the window ends 60/15 = 4 steps before the end: rows 21..56.
    assert_eq!((ds.meta.support_start, ds.meta.query_start), (21, 41));
    let Behaviour::Dqn { settings } = &ds.meta.uav().unwrap().behaviour else {
        panic!("{:?}", ds.meta.uav().unwrap().behaviour)
    };
    assert_eq!(settings["episodes"], 6);
    assert_eq!(settings["support"]["start"], 21);
    assert_eq!(settings["seed"].as_u64().unwrap(), ds.meta.seed);
    // Deterministic: the same command gives the same bytes.
    let again = tmp.path().join("e");
    let again_s = again.display().to_string();
    let mut args2 = args.to_vec();
    *args2.last_mut().unwrap() = &again_s;
    collect(&args2);
    for f in ["train/train-000.mcap", "test/test-000.mcap"] {
        assert_eq!(
            std::fs::read(out.join(f)).unwrap(),
            std::fs::read(again.join(f)).unwrap(),
            "{f}"
        );
    }
}

/// A small online-DQN collection of the paper's env (one task, three episodes) hashes as
/// recorded, on every machine.
/// On this CPU's fastest kernel, and on the portable one (as a CPU without AVX2, FMA or
/// NEON computes: the greedy one-row actions and the 32-row gradient steps of the online
/// DQN take paths the tiny reproduction does not).
#[test]
fn dqn_collection_matches_the_recorded_hashes() {
    for kernel in ["auto", "scalar"] {
        dqn_collection_on(kernel);
    }
}

fn dqn_collection_on(kernel: &str) {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("out");
    let out_s = out.display().to_string();
    let args = [
        "--behaviour",
        "dqn",
        "--dqn-episodes",
        "3",
        "--train-tasks",
        "1",
        "--test-tasks",
        "0",
        "--support",
        "100",
        "--query",
        "100",
        "--seed",
        "4",
        "--out",
        &out_s,
    ];
    collect_on(kernel, &args);
    common::check_recorded_hashes(
        &out,
        &|rel| !common::is_timing_record(rel),
        "tests/data/dqn-collection.sha256",
        &format!("mcqr-cli collect {} OUT", args[..args.len() - 1].join(" ")),
    );
}

/// The paper's behaviour on one paper task (300 episodes, ≈ 1–2 min on one core): the kept
/// late experience (rows 22,000–28,000) scores better than the random behaviour.
/// Run: `cargo test --release -p mcqr-cli --test collect_dqn -- --ignored --nocapture`.
#[test]
#[ignore = "trains the paper's DQN behaviour for 300 episodes (about a minute or two)"]
fn dqn_final_experience_beats_random_on_a_paper_task() {
    let tmp = tempfile::tempdir().unwrap();
    let run = |behaviour: &str, dir: &str| {
        let out = tmp.path().join(dir);
        let out_s = out.display().to_string();
        let t = Instant::now();
        collect(&[
            "--behaviour",
            behaviour,
            "--train-tasks",
            "1",
            "--test-tasks",
            "0",
            "--seed",
            "3",
            "--jobs",
            "1",
            "--out",
            &out_s,
        ]);
        let secs = t.elapsed().as_secs_f64();
        (
            Dataset::read(out.join("train/train-000.mcap")).unwrap(),
            secs,
        )
    };
    let (dqn, secs) = run("dqn", "dqn");
    let (random, _) = run("random", "random");
    assert_eq!(
        dqn.meta.uav().unwrap().task,
        random.meta.uav().unwrap().task
    );
    let (d, r) = (mean_return(&dqn), mean_return(&random));
    eprintln!("dqn final-experience return {d:.1} vs random {r:.1}; dqn collection {secs:.1} s");
    assert!(d > r, "dqn {d} should beat random {r}");
}
