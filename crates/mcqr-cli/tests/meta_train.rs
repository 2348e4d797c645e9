//! `mcqr-cli meta-train` and `mcqr-cli train` end to end, from the binary, on a
//! tiny collection.

use std::path::Path;
mod common;

use common::{err, ok};

fn collect(dir: &Path) -> String {
    let cfg = dir.join("tiny.toml");
    std::fs::write(&cfg, "episode_len = 10\n").unwrap();
    let data = dir.join("data");
    ok(&[
        "collect",
        "--train-tasks",
        "3",
        "--test-tasks",
        "1",
        "--seed",
        "1",
        "--support",
        "40",
        "--query",
        "40",
        "--behaviour",
        "eps-det:0.3",
        "--config",
        cfg.to_str().unwrap(),
        "--jobs",
        "1",
        "--out",
        data.to_str().unwrap(),
    ]);
    data.display().to_string()
}

fn meta_args<'a>(data: &'a str, out: &'a str, epochs: &'a str) -> Vec<&'a str> {
    vec![
        "meta-train",
        "--data",
        data,
        "--algo",
        "m-ctde-cqr",
        "--mode",
        "fd-hvp",
        "--epochs",
        epochs,
        "--tasks-per-epoch",
        "2",
        "--inner-steps",
        "1",
        "--batch-size",
        "16",
        "--hidden",
        "16,16",
        "--seed",
        "3",
        "--quiet",
        "--out",
        out,
    ]
}

#[test]
fn meta_train_writes_a_resumable_run() {
    let dir = tempfile::tempdir().unwrap();
    let data = collect(dir.path());
    let (a, b) = (dir.path().join("a"), dir.path().join("b"));
    let (a, b) = (a.to_str().unwrap(), b.to_str().unwrap());
    let stdout = ok(&meta_args(&data, a, "3"));
    assert!(stdout.contains("3 epochs"), "{stdout}");
    for f in [
        "config.json",
        "last.ckpt",
        "best.ckpt",
        "metrics.jsonl",
        "state/LATEST",
    ] {
        assert!(Path::new(a).join(f).is_file(), "{f} missing");
    }
    let metrics = std::fs::read_to_string(Path::new(a).join("metrics.jsonl")).unwrap();
    assert_eq!(metrics.lines().count(), 3);
    let first: serde_json::Value = serde_json::from_str(metrics.lines().next().unwrap()).unwrap();
    for k in ["support", "query"] {
        for part in ["total", "td", "conservative"] {
            assert!(first[k][part].is_number(), "{k}.{part} in {first}");
        }
    }
    let config: serde_json::Value =
        serde_json::from_slice(&std::fs::read(Path::new(a).join("config.json")).unwrap()).unwrap();
    assert_eq!(config["command"], "meta-train");
    assert_eq!(config["config"]["mode"], "fd-hvp");
    assert_eq!(config["tasks"].as_array().unwrap().len(), 3);

    // 2 epochs, then --resume to 3: the same files as the uninterrupted run.
    ok(&meta_args(&data, b, "2"));
    let again = err(&meta_args(&data, b, "3"));
    assert!(again.contains("resume"), "{again}");
    let mut resume = meta_args(&data, b, "3");
    resume.push("--resume");
    ok(&resume);
    for f in ["last.ckpt", "best.ckpt", "metrics.jsonl"] {
        assert_eq!(
            std::fs::read(Path::new(a).join(f)).unwrap(),
            std::fs::read(Path::new(b).join(f)).unwrap(),
            "{f}"
        );
    }
}

#[test]
fn train_and_bad_flags() {
    let dir = tempfile::tempdir().unwrap();
    let data = collect(dir.path());
    let out = dir.path().join("t");
    let out = out.to_str().unwrap();
    ok(&[
        "train",
        "--data",
        &data,
        "--algo",
        "i-cql",
        "--epochs",
        "2",
        "--batch-size",
        "32",
        "--hidden",
        "8",
        "--quiet",
        "--out",
        out,
    ]);
    let metrics = std::fs::read_to_string(Path::new(out).join("metrics.jsonl")).unwrap();
    assert_eq!(metrics.lines().count(), 2);

    let e = err(&[
        "train",
        "--data",
        &data,
        "--algo",
        "m-ctde-cqr",
        "--out",
        "x",
    ]);
    assert!(e.contains("meta-train"), "{e}");
    let e = err(&[
        "meta-train",
        "--data",
        &data,
        "--algo",
        "ctde-cqr",
        "--out",
        "x",
    ]);
    assert!(
        e.contains("--algo") && e.contains("a meta algorithm: m-i-cql"),
        "{e}"
    );
    let e = err(&[
        "meta-train",
        "--data",
        &data,
        "--mode",
        "second",
        "--out",
        "x",
    ]);
    assert!(e.contains("first-order"), "{e}");
    let x = dir.path().join("x");
    let x = x.to_str().unwrap();
    let e = err(&[
        "meta-train",
        "--data",
        &data,
        "--tasks-per-epoch",
        "5",
        "--hidden",
        "8",
        // The collection's splits hold 40 rows: the default batch of 64 is refused.
        "--batch-size",
        "16",
        "--out",
        x,
    ]);
    assert!(e.contains("--tasks-per-epoch 5"), "{e}");
    let e = err(&[
        "meta-train",
        "--data",
        &data,
        "--inner-steps",
        "0",
        "--out",
        x,
    ]);
    assert!(e.contains("--inner-steps 0"), "{e}");
    let e = err(&[
        "meta-train",
        "--data",
        dir.path().to_str().unwrap(),
        "--out",
        x,
    ]);
    // Not a collection: the verified manifest says which file is missing.
    assert!(
        e.contains("not a finished collection") && e.contains("tasks.json"),
        "{e}"
    );
}
