//! `mcqr-cli collect` and `mcqr-cli dataset info` end to end, from the binary.

use std::path::Path;
mod common;

use common::{cli, err, ok};

use uav_env::{Behaviour, Dataset};

fn tiny_config(dir: &Path) -> String {
    let p = dir.join("tiny.toml");
    std::fs::write(&p, "episode_len = 10\n").unwrap();
    p.display().to_string()
}

fn collect_args<'a>(out: &'a str, cfg: &'a str, jobs: &'a str) -> Vec<&'a str> {
    vec![
        "collect",
        "--train-tasks",
        "3",
        "--test-tasks",
        "2",
        "--seed",
        "9",
        "--support",
        "60",
        "--query",
        "40",
        "--behaviour",
        "eps-det:0.3",
        "--config",
        cfg,
        "--jobs",
        jobs,
        "--out",
        out,
    ]
}

fn files(dir: &Path) -> Vec<(String, Vec<u8>)> {
    let mut v = Vec::new();
    for split in ["train", "test"] {
        let mut names: Vec<_> = std::fs::read_dir(dir.join(split))
            .unwrap()
            .map(|e| e.unwrap().path())
            .collect();
        names.sort();
        for p in names {
            v.push((
                format!("{split}/{}", p.file_name().unwrap().to_string_lossy()),
                std::fs::read(&p).unwrap(),
            ));
        }
    }
    v
}

#[test]
fn collect_writes_datasets_and_manifest_identically_for_any_thread_count() {
    let tmp = tempfile::tempdir().unwrap();
    let cfg = tiny_config(tmp.path());
    let a = tmp.path().join("a");
    let b = tmp.path().join("b");
    let (a_s, b_s) = (a.display().to_string(), b.display().to_string());
    let stdout = ok(&collect_args(&a_s, &cfg, "2"));
    assert!(
        stdout.contains("collected 3 train + 2 test datasets"),
        "{stdout}"
    );
    ok(&collect_args(&b_s, &cfg, "1"));

    let fa = files(&a);
    let names: Vec<&str> = fa.iter().map(|(n, _)| n.as_str()).collect();
    assert_eq!(
        names,
        [
            "train/train-000.mcap",
            "train/train-001.mcap",
            "train/train-002.mcap",
            "test/test-000.mcap",
            "test/test-001.mcap"
        ]
    );
    // Same seed, 2 threads vs 1: identical bytes, and an identical manifest.
    assert_eq!(fa, files(&b));
    let ma = std::fs::read_to_string(a.join("tasks.json")).unwrap();
    assert_eq!(ma, std::fs::read_to_string(b.join("tasks.json")).unwrap());

    // Each file is a complete, self-describing dataset.
    let manifest: serde_json::Value = serde_json::from_str(&ma).unwrap();
    let ds = Dataset::read(a.join("train/train-002.mcap")).unwrap();
    assert_eq!((ds.support.len(), ds.query.len()), (60, 40));
    assert_eq!(
        ds.meta.uav().unwrap().behaviour,
        Behaviour::EpsDet { epsilon: 0.3 }
    );
    assert_eq!(ds.meta.uav().unwrap().config.episode_len, 10);
    assert_eq!(ds.meta.name, "train-002");
    assert_eq!(
        serde_json::to_value(&ds.meta.uav().unwrap().task).unwrap(),
        manifest["train"][2]["task"]
    );
    assert_eq!(manifest["train"][2]["seed"].as_u64().unwrap(), ds.meta.seed);
    // Train and test tasks differ.
    assert_ne!(manifest["train"][0]["task"], manifest["test"][0]["task"]);

    // `dataset info` prints metadata, counts and returns.
    let info = ok(&[
        "dataset",
        "info",
        &a.join("test/test-001.mcap").display().to_string(),
    ]);
    for want in [
        "test-001",
        "eps-det:0.3",
        "support  60 transitions",
        "query    40 transitions",
        "return mean",
        "λ =",
    ] {
        assert!(info.contains(want), "missing {want:?} in:\n{info}");
    }

    // Re-collecting from the manifest with the same seed gives the same files.
    let c = tmp.path().join("c");
    let c_s = c.display().to_string();
    let manifest_path = a.join("tasks.json").display().to_string();
    ok(&[
        "collect",
        "--tasks-file",
        &manifest_path,
        "--seed",
        "9",
        "--support",
        "60",
        "--query",
        "40",
        "--behaviour",
        "eps-det:0.3",
        "--out",
        &c_s,
    ]);
    assert_eq!(files(&c), fa);
    // The manifest names the tasks file it read, with the SHA-256 of its bytes.
    let mc: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(c.join("tasks.json")).unwrap()).unwrap();
    assert_eq!(mc["tasks_source"], manifest_path.as_str());
    let read = std::fs::read(a.join("tasks.json")).unwrap();
    assert_eq!(mc["tasks_file_sha256"], common::sha256_hex(&read).as_str());
}

#[test]
fn existing_outputs_need_force_and_dry_run_writes_nothing() {
    let tmp = tempfile::tempdir().unwrap();
    let cfg = tiny_config(tmp.path());
    let out = tmp.path().join("o");
    let out_s = out.display().to_string();

    let mut dry = collect_args(&out_s, &cfg, "1");
    dry.push("--dry-run");
    let plan = ok(&dry);
    assert!(
        plan.contains("train-000") && plan.contains("test/test-001.mcap"),
        "{plan}"
    );
    assert!(!out.exists(), "--dry-run created {}", out.display());

    ok(&collect_args(&out_s, &cfg, "1"));
    let before = files(&out);
    let e = err(&collect_args(&out_s, &cfg, "1"));
    assert!(e.contains("--force") && e.contains("already holds"), "{e}");
    assert_eq!(files(&out), before);

    // --force with a smaller collection replaces the old one entirely.
    let mut args = collect_args(&out_s, &cfg, "1");
    args[2] = "1";
    args.push("--force");
    ok(&args);
    assert_eq!(files(&out).len(), 1 + 2);
}

#[test]
fn bad_flags_name_the_flag_and_the_allowed_values() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("x").display().to_string();
    let cases: [(&[&str], &[&str]); 6] = [
        (
            &["--behaviour", "greedy"],
            &["--behaviour", "random, det, eps-det"],
        ),
        (&["--behaviour", "eps-det:2"], &["--behaviour", "[0, 1]"]),
        (&["--support", "0"], &["--support", "0"]),
        (&["--query", "-5"], &["--query"]),
        (&["--train-tasks", "ten"], &["--train-tasks"]),
        (
            &["--config", "/no/such/config.toml"],
            &["--config", "/no/such/config.toml"],
        ),
    ];
    for (extra, wants) in cases {
        let mut args = vec!["collect", "--out", &out];
        args.extend_from_slice(extra);
        let e = err(&args);
        for w in wants {
            assert!(e.contains(w), "{extra:?}: missing {w:?} in: {e}");
        }
    }
    // DQN windows that do not fit the run name the flags.
    let e = err(&[
        "collect",
        "--out",
        &out,
        "--behaviour",
        "dqn",
        "--dqn-episodes",
        "200",
        "--dqn-keep-from",
        "15000",
    ]);
    assert!(
        e.contains("--dqn-keep-from 15000") && e.contains("--dqn-episodes 200"),
        "{e}"
    );
    assert!(!Path::new(&out).exists());
    // Zero tasks in total, and more tasks than a tasks file holds.
    let e = err(&[
        "collect",
        "--out",
        &out,
        "--train-tasks",
        "0",
        "--test-tasks",
        "0",
    ]);
    assert!(e.contains("--train-tasks"), "{e}");
    let list = tmp.path().join("tasks.json");
    std::fs::write(
        &list,
        r#"{"tasks": [{"devices": [[0,0],[1,1],[2,2],[3,3],[4,4],[5,5],[6,6],[7,7],[8,8],[9,9]], "risk_origin": [1, 1], "lambda": 100.0}]}"#,
    )
    .unwrap();
    let e = err(&[
        "collect",
        "--out",
        &out,
        "--tasks-file",
        &list.display().to_string(),
        "--train-tasks",
        "2",
    ]);
    assert!(
        e.contains("--train-tasks 2") && e.contains("holds 1"),
        "{e}"
    );
    assert!(!Path::new(&out).exists());

    // `dataset info` on a file that is not a dataset: a clear error and a failing exit.
    let junk = tmp.path().join("junk.mcap");
    std::fs::write(&junk, b"hello").unwrap();
    let e = err(&["dataset", "info", &junk.display().to_string()]);
    assert!(e.contains("not an MCAP file"), "{e}");
}

/// A collection killed midway (some task files written, no manifest) is
/// completed by `--resume`, byte-identical to an uninterrupted run; a task file of other
/// settings is collected again.
#[test]
fn resume_completes_an_interrupted_collection_byte_for_byte() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = tiny_config(dir.path());
    let full = dir.path().join("full");
    ok(&collect_args(full.to_str().unwrap(), &cfg, "2"));
    let want = files(&full);

    let part = dir.path().join("part");
    let p = part.to_str().unwrap();
    ok(&collect_args(p, &cfg, "1"));
    // The kill: the manifest and two task files gone, a stale temporary file left.
    std::fs::remove_file(part.join("tasks.json")).unwrap();
    std::fs::remove_file(part.join("train/train-001.mcap")).unwrap();
    std::fs::remove_file(part.join("test/test-001.mcap")).unwrap();
    std::fs::write(part.join("test/.test-000.mcap.tmp-99999"), b"half").unwrap();
    // A task file of another collection in its place is not kept.
    std::fs::copy(
        full.join("train/train-002.mcap"),
        part.join("train/train-000.mcap"),
    )
    .unwrap();
    // Without --resume or --force it is refused.
    let e = err(&collect_args(p, &cfg, "1"));
    assert!(e.contains("--resume"), "{e}");
    let mut args = collect_args(p, &cfg, "2");
    args.push("--resume");
    let s = ok(&args);
    assert!(s.contains("3 of them now"), "{s}");
    assert_eq!(files(&part), want);
}

/// Two collects into one --out cannot both write: the second one is refused
/// while the first holds the directory's lock.
#[test]
fn a_second_collect_into_a_locked_directory_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = tiny_config(dir.path());
    let out = dir.path().join("out");
    std::fs::create_dir_all(&out).unwrap();
    let lock = std::fs::OpenOptions::new()
        .create(true)
        .truncate(false)
        .write(true)
        .open(out.join(".collect.lock"))
        .unwrap();
    lock.try_lock().unwrap();
    let e = err(&collect_args(out.to_str().unwrap(), &cfg, "1"));
    assert!(e.contains("another collect is writing into it"), "{e}");
    assert!(!out.join("tasks.json").exists());
    drop(lock);
    // The lock is free once dropped, but a child that another test thread is starting
    // holds a copy of every open descriptor between its fork and its exec; wait that out
    // (bounded), then the collect must run.
    let args = collect_args(out.to_str().unwrap(), &cfg, "1");
    for _ in 0..100 {
        let o = cli(&args);
        if o.status.success() {
            return;
        }
        let e = String::from_utf8_lossy(&o.stderr);
        assert!(e.contains("another collect is writing into it"), "{e}");
        std::thread::sleep(std::time::Duration::from_millis(50));
    }
    panic!("the released lock was still held after 5 s");
}

/// Clear messages and bounded sizes. A seed out of u64's range names the range;
/// a task count past the bound is refused before anything is allocated (even with
/// --dry-run); --dry-run shows the memory estimate; a closed pipe ends the listing quietly.
#[test]
fn seeds_sizes_and_dry_runs_are_clear() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out");
    let o = out.to_str().unwrap();
    for bad in ["-1", "18446744073709551616"] {
        for cmd in [
            vec!["collect", "--out", o, "--seed", bad],
            vec!["eval", "--data", o, "--algo", "det", "--seed", bad],
            vec!["train", "--data", o, "--out", o, "--seed", bad],
            vec!["meta-train", "--data", o, "--out", o, "--seed", bad],
        ] {
            let e = err(&cmd);
            assert!(
                e.contains("is not a seed") && e.contains("18446744073709551615"),
                "{cmd:?}: {e}"
            );
        }
    }
    let e = err(&[
        "collect",
        "--out",
        o,
        "--train-tasks",
        "1000000000",
        "--dry-run",
    ]);
    assert!(
        e.contains("--train-tasks 1000000000") && e.contains("0..=100000"),
        "{e}"
    );
    let s = ok(&[
        "collect",
        "--out",
        o,
        "--train-tasks",
        "2",
        "--test-tasks",
        "1",
        "--dry-run",
    ]);
    assert!(s.contains("memory: ≈") && s.contains("MB per task"), "{s}");
    let s = ok(&[
        "collect",
        "--out",
        o,
        "--train-tasks",
        "2",
        "--test-tasks",
        "1",
        "--behaviour",
        "dqn",
        "--dry-run",
    ]);
    assert!(s.contains("replay"), "{s}");
    assert!(!out.exists(), "--dry-run wrote {}", out.display());
    // `collect --dry-run | head -1`: the reader goes away; no panic, a quiet end.
    let mut child = std::process::Command::new(env!("CARGO_BIN_EXE_mcqr-cli"))
        .args([
            "collect",
            "--out",
            o,
            "--train-tasks",
            "3000",
            "--test-tasks",
            "3000",
            "--dry-run",
        ])
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    drop(child.stdout.take());
    let res = child.wait_with_output().unwrap();
    let stderr = String::from_utf8_lossy(&res.stderr);
    assert!(!stderr.contains("panicked"), "{stderr}");
}
