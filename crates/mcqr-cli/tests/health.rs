//! The health of a run directory from the CLI. A diverging run stops with
//! an error naming the epoch and the setting to lower, and says `diverged` in
//! `status.json`; `--epochs 0` is refused before anything is written; a resume can extend
//! a run but not shorten it, and not continue it on other data; `eval --init` of an
//! unfinished run is refused unless `--allow-unfinished`.

mod common;

use std::path::Path;

use common::{err, ok};

fn collection(out: &Path, seed: &str) {
    common::small_collection(out, seed, "1");
}

fn status(run: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(run.join("status.json")).unwrap()).unwrap()
}

/// `train` or `meta-train` on `data` into `out`, with `extra` flags.
fn args<'a>(cmd: &'a str, data: &'a Path, out: &'a Path, extra: &[&'a str]) -> Vec<&'a str> {
    let mut a = vec![
        cmd,
        "--data",
        data.to_str().unwrap(),
        "--hidden",
        "8,8",
        "--quiet",
        "--out",
        out.to_str().unwrap(),
    ];
    if cmd == "meta-train" {
        a.extend(["--tasks-per-epoch", "2"]);
    }
    a.extend(extra);
    a
}

#[test]
fn divergence_names_the_epoch_and_the_setting() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("data");
    collection(&data, "0");
    for (cmd, flag) in [("train", "--lr"), ("meta-train", "--meta-lr")] {
        let out = dir.path().join(cmd);
        let e = err(&args(cmd, &data, &out, &["--epochs", "5", flag, "1e30"]));
        let st = status(&out);
        assert_eq!(st["state"], "diverged", "{cmd}: {st}");
        let epoch = st["epoch"].as_u64().unwrap();
        assert!(
            e.contains(&format!("diverged in epoch {epoch}")) && e.contains(flag),
            "{cmd}: {e}"
        );
        assert!(e.contains("1000000000000000000000000000000"), "{cmd}: {e}");
    }
}

/// `eval --init` of an unfinished or diverged run is refused with what its status.json
/// says; `--allow-unfinished` uses the checkpoint anyway, with a warning naming the state.
#[test]
fn eval_init_refuses_an_unfinished_run_unless_told() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("data");
    collection(&data, "0");
    let eval = |init: &Path, extra: &[&str]| {
        common::cli(&common::eval_of_run(
            data.to_str().unwrap(),
            init.to_str().unwrap(),
            extra,
        ))
    };
    let diverged = dir.path().join("diverged");
    err(&args(
        "meta-train",
        &data,
        &diverged,
        &["--epochs", "3", "--meta-lr", "1e30"],
    ));
    let o = eval(&diverged, &[]);
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success(), "eval of a diverged run ran");
    assert!(
        e.contains("the run is diverged") && e.contains("--allow-unfinished"),
        "{e}"
    );
    // A finished run whose status says it was killed after epoch 1 of 2.
    let run = dir.path().join("run");
    ok(&args("meta-train", &data, &run, &["--epochs", "2"]));
    let mut st = status(&run);
    assert_eq!(st["state"], "finished");
    st["state"] = "running".into();
    st["epoch"] = 1.into();
    std::fs::write(run.join("status.json"), st.to_string()).unwrap();
    let o = eval(&run, &[]);
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success(), "eval of a running run ran");
    assert!(e.contains("the run is running (epoch 1 of 2"), "{e}");
    let o = eval(&run, &["--allow-unfinished"]);
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "--allow-unfinished refused: {e}");
    assert!(
        e.contains("warning:") && e.contains("the run is running") && e.contains("used anyway"),
        "{e}"
    );
    // The flag means nothing without a run to read.
    let e = err(&[
        "eval",
        "--data",
        data.to_str().unwrap(),
        "--algo",
        "i-cqr",
        "--allow-unfinished",
    ]);
    assert!(
        e.contains("--allow-unfinished") && e.contains("random"),
        "{e}"
    );
}

#[test]
fn zero_epochs_are_refused_writing_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("data");
    collection(&data, "0");
    for cmd in ["train", "meta-train"] {
        let out = dir.path().join(cmd);
        let e = err(&args(cmd, &data, &out, &["--epochs", "0"]));
        assert!(e.contains("--epochs") && e.contains("1.."), "{cmd}: {e}");
        assert!(!out.exists(), "{cmd} --epochs 0 wrote {}", out.display());
    }
}

#[test]
fn a_resume_cannot_shorten_a_run_or_change_its_data() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("data");
    collection(&data, "0");
    let other = dir.path().join("other");
    collection(&other, "7");
    for cmd in ["train", "meta-train"] {
        let out = dir.path().join(cmd);
        ok(&args(cmd, &data, &out, &["--epochs", "4"]));
        let config = std::fs::read(out.join("config.json")).unwrap();
        let ckpt = std::fs::read(out.join("last.ckpt")).unwrap();

        // Fewer epochs than done: refused, the run untouched.
        let e = err(&args(cmd, &data, &out, &["--epochs", "2", "--resume"]));
        assert!(
            e.contains("--epochs 2") && e.contains("has done 4 epochs"),
            "{cmd}: {e}"
        );
        assert_eq!(std::fs::read(out.join("config.json")).unwrap(), config);
        assert_eq!(status(&out)["state"], "finished");
        assert_eq!(status(&out)["epochs"], 4);

        // Other data (a re-collection with another seed, same task names): refused.
        let e = err(&args(cmd, &other, &out, &["--epochs", "6", "--resume"]));
        assert!(
            e.contains("train data") && e.contains("tasks.json sha256"),
            "{cmd}: {e}"
        );
        assert_eq!(std::fs::read(out.join("config.json")).unwrap(), config);
        assert_eq!(std::fs::read(out.join("last.ckpt")).unwrap(), ckpt);

        // The same data re-collected byte for byte is the same data: extending works.
        let again = dir.path().join(format!("again-{cmd}"));
        collection(&again, "0");
        ok(&args(cmd, &again, &out, &["--epochs", "5", "--resume"]));
        assert_eq!(status(&out)["epoch"], 5);
        assert_eq!(status(&out)["state"], "finished");
    }
}

/// Sizes are bounded before anything is allocated, and a batch larger
/// than the data is refused instead of silently cut.
#[test]
fn sizes_are_bounded_and_never_clamped() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("data");
    collection(&data, "3");
    for cmd in ["train", "meta-train"] {
        let out = dir.path().join(format!("{cmd}-huge"));
        let mut a = args(cmd, &data, &out, &["--epochs", "1"]);
        let k = a.iter().position(|x| *x == "8,8").unwrap();
        a[k] = "1000000,1000000";
        let e = err(&a);
        assert!(e.contains("--hidden") && e.contains("65536"), "{cmd}: {e}");
        assert!(!out.exists(), "{cmd}: wrote {}", out.display());
        let out = dir.path().join(format!("{cmd}-batch"));
        let e = err(&args(
            cmd,
            &data,
            &out,
            &["--epochs", "1", "--batch-size", "5000"],
        ));
        assert!(
            e.contains("--batch-size 5000") && e.contains("1..=200"),
            "{cmd}: {e}"
        );
        assert!(!out.exists(), "{cmd}: wrote {}", out.display());
    }
    let e = err(&[
        "eval",
        "--data",
        data.to_str().unwrap(),
        "--algo",
        "i-cqr",
        "--hidden",
        "1000000,1000000",
    ]);
    assert!(e.contains("--hidden") && e.contains("65536"), "{e}");
    let e = err(&[
        "eval",
        "--data",
        data.to_str().unwrap(),
        "--algo",
        "i-cqr",
        "--finetune-epochs",
        "100001",
    ]);
    assert!(
        e.contains("--finetune-epochs") && e.contains("100000"),
        "{e}"
    );
}

/// A collection larger than the machine's memory (here a 1 GB limit) is refused before
/// anything is allocated or written; `--dry-run` shows the estimate and the refusal.
#[test]
fn a_collection_beyond_memory_is_refused_before_writing() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("huge");
    let a = [
        "collect",
        "--support",
        "10000000",
        "--query",
        "10000000",
        "--train-tasks",
        "1",
        "--test-tasks",
        "1",
        "--jobs",
        "1",
        "--out",
        out.to_str().unwrap(),
    ];
    let run = |extra: &[&str], limit: &str| {
        let mut v = a.to_vec();
        v.extend_from_slice(extra);
        std::process::Command::new(env!("CARGO_BIN_EXE_mcqr-cli"))
            .args(&v)
            .env("MCQR_MEMORY_LIMIT", limit)
            .output()
            .unwrap()
    };
    let o = run(&[], "1000000000");
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(
        !o.status.success(),
        "a 20M-row collection ran under a 1 GB limit"
    );
    assert!(
        e.contains("--support 10000000") && e.contains("1000.0 MB") && e.contains("MB per task"),
        "{e}"
    );
    assert!(!out.exists(), "wrote {}", out.display());
    // A dry run prints the plan and its refusal, and fails as the real run would.
    let o = run(&["--dry-run"], "1000000000");
    let t = String::from_utf8_lossy(&o.stdout);
    assert!(!o.status.success(), "a refused dry run exited 0");
    assert!(
        String::from_utf8_lossy(&o.stderr).contains("--support 10000000"),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    assert!(
        t.contains("memory: ≈") && t.contains("refused: --support"),
        "{t}"
    );
    let o = run(&["--dry-run"], "lots");
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(
        !o.status.success() && e.contains("MCQR_MEMORY_LIMIT=lots") && e.contains("bytes"),
        "{e}"
    );
}

/// `eval --init` sizes its memory estimate from the checkpoint's own networks (read from
/// its header alone), so a run whose learners would not fit is refused before anything is
/// loaded, naming `--init/--jobs`; the same run fits under a generous limit.
#[test]
fn eval_init_is_sized_by_its_checkpoint() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("data");
    collection(&data, "0");
    let run = dir.path().join("run");
    ok(&args("meta-train", &data, &run, &["--epochs", "1"]));
    let eval = |limit: &str| {
        std::process::Command::new(env!("CARGO_BIN_EXE_mcqr-cli"))
            .args(common::eval_of_run(
                data.to_str().unwrap(),
                run.to_str().unwrap(),
                &["--jobs", "1"],
            ))
            .env("MCQR_MEMORY_LIMIT", limit)
            .output()
            .unwrap()
    };
    let o = eval("10000");
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success(), "an evaluation ran under a 10 kB limit");
    assert!(e.contains("--init/--jobs") && e.contains("MB"), "{e}");
    let o = eval("100000000000");
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
}
