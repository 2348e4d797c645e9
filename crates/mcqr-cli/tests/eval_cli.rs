//! `mcqr-cli eval` from the binary: outputs, independence of the thread count,
//! the baselines' path, `--record` MCAP rollouts, and clear errors on bad flags.

use std::path::Path;
use std::process::{Command, Output};

fn cli(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_mcqr-cli"))
        .args(args)
        .output()
        .expect("runs")
}

fn ok(o: Output) -> String {
    let s = String::from_utf8_lossy(&o.stdout).into_owned();
    assert!(
        o.status.success(),
        "failed:\n{s}\n{}",
        String::from_utf8_lossy(&o.stderr)
    );
    s
}

fn collect(dir: &Path) {
    ok(cli(&[
        "collect",
        "--train-tasks",
        "1",
        "--test-tasks",
        "3",
        "--support",
        "120",
        "--query",
        "80",
        "--out",
        dir.to_str().unwrap(),
    ]));
}

#[test]
fn eval_outputs_do_not_depend_on_threads_and_record_plays_back() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("data");
    collect(&data);
    let d = data.to_str().unwrap();
    let run = |jobs: &str, out: &str, extra: &[&str]| {
        let out = dir.path().join(out);
        let mut a = vec![
            "eval",
            "--data",
            d,
            "--algo",
            "ctde-cqr",
            "--finetune-epochs",
            "2",
            "--episodes",
            "4",
            "--seeds",
            "2",
            "--hidden",
            "16,16",
            "--jobs",
            jobs,
            "--out",
            out.to_str().unwrap(),
        ];
        a.extend_from_slice(extra);
        let stdout = ok(cli(&a));
        (
            stdout,
            std::fs::read_to_string(out.join("metrics.csv")).unwrap(),
        )
    };
    let rec = dir.path().join("rollout.mcap");
    let (stdout, one) = run(
        "1",
        "e1",
        &["--record", rec.to_str().unwrap(), "--record-episodes", "2"],
    );
    let (_, two) = run("2", "e2", &[]);
    assert_eq!(one, two, "metrics depend on the thread count");
    // 3 tasks × 2 seeds × (epoch 0 + 2 epochs) rows + header.
    assert_eq!(one.lines().count(), 1 + 3 * 2 * 3);
    assert!(
        stdout.contains("CTDE-CQR") && stdout.contains("violation %"),
        "{stdout}"
    );
    let m: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.path().join("e1/metrics.json")).unwrap())
            .unwrap();
    assert_eq!(m["table"]["epoch"], 2);
    assert_eq!(m["table"]["normalized_return"]["n"], 6);

    // The recording: one task message and one message per step of 2 episodes.
    let bytes = std::fs::read(&rec).unwrap();
    let mut per_topic = std::collections::BTreeMap::<String, usize>::new();
    let mut last_t = 0;
    for msg in mcap::MessageStream::new(&bytes).unwrap() {
        let msg = msg.unwrap();
        assert!(msg.log_time >= last_t, "log times must not go back");
        last_t = msg.log_time;
        assert_eq!(msg.channel.message_encoding, "json");
        let v: serde_json::Value = serde_json::from_slice(&msg.data).unwrap();
        if msg.channel.topic == "/uav/rollout" {
            assert_eq!(v["uavs"].as_array().unwrap().len(), 2);
            assert_eq!(v["aoi"].as_array().unwrap().len(), 10);
            assert!(v["uavs"][0]["x"].is_u64() && v["uavs"][0]["penalty"].is_boolean());
        }
        *per_topic.entry(msg.channel.topic.clone()).or_default() += 1;
    }
    assert_eq!(per_topic["/uav/task"], 1);
    assert_eq!(per_topic["/uav/rollout"], 2 * 100);
}

#[test]
fn baselines_go_through_the_same_path() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("data");
    collect(&data);
    for algo in ["det", "random"] {
        let out = dir.path().join(algo);
        let s = ok(cli(&[
            "eval",
            "--data",
            data.to_str().unwrap(),
            "--algo",
            algo,
            "--episodes",
            "5",
            "--out",
            out.to_str().unwrap(),
        ]));
        assert!(s.contains(if algo == "det" { "det" } else { "RW" }), "{s}");
        let csv = std::fs::read_to_string(out.join("metrics.csv")).unwrap();
        assert_eq!(
            csv.lines().count(),
            1 + 3,
            "one evaluation per task, no fine-tuning"
        );
    }
}

#[test]
fn bad_flags_are_named() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("data");
    collect(&data);
    let d = data.to_str().unwrap();
    let err = |a: &[&str]| {
        let o = cli(a);
        assert!(!o.status.success(), "{a:?} should fail");
        String::from_utf8_lossy(&o.stderr).into_owned()
    };
    // A --record where nothing can be written is named as --record, before the evaluation.
    let e = err(&[
        "eval",
        "--data",
        d,
        "--init",
        "random",
        "--algo",
        "random",
        "--record",
        "/proc/self/x.mcap",
    ]);
    assert!(
        e.contains("--record /proc/self/x.mcap: cannot be written"),
        "{e}"
    );
    let e = err(&["eval", "--data", d, "--algo", "ctde-qr"]);
    assert!(
        e.contains("ctde-qr") && e.contains("m-ctde-cqr") && e.contains("det"),
        "{e}"
    );
    let e = err(&[
        "eval",
        "--data",
        d,
        "--algo",
        "i-cqr",
        "--init",
        "/nonexistent/run",
    ]);
    assert!(
        e.contains("--init") && e.contains("/nonexistent/run"),
        "{e}"
    );
    let e = err(&["eval", "--data", d, "--algo", "i-cqr", "--policy", "cvar:2"]);
    assert!(e.contains("beta") || e.contains("β"), "{e}");
    let e = err(&["eval", "--data", d, "--algo", "det", "--init", d]);
    assert!(e.contains("baselines"), "{e}");
    let e = err(&["eval", "--data", "/nonexistent", "--algo", "det"]);
    assert!(e.contains("tasks.json"), "{e}");
    let e = err(&[
        "reproduce",
        "--preset",
        "huge",
        "--out",
        dir.path().join("r").to_str().unwrap(),
    ]);
    assert!(e.contains("tiny, quick, medium, paper"), "{e}");
}

/// `eval --out` and `--record` never overwrite silently, and `--record` never
/// writes over something that is not a regular file.
#[test]
fn eval_refuses_to_overwrite_without_force() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("data");
    collect(&data);
    let d = data.to_str().unwrap();
    let out = dir.path().join("e");
    let o = out.to_str().unwrap();
    let base = [
        "eval",
        "--data",
        d,
        "--algo",
        "det",
        "--episodes",
        "2",
        "--out",
        o,
    ];
    ok(cli(&base));
    let before = std::fs::read(out.join("metrics.json")).unwrap();
    let again = cli(&base);
    assert!(!again.status.success());
    let e = String::from_utf8_lossy(&again.stderr);
    assert!(e.contains("--out") && e.contains("--force"), "{e}");
    assert_eq!(std::fs::read(out.join("metrics.json")).unwrap(), before);
    let mut forced = base.to_vec();
    forced.push("--force");
    ok(cli(&forced));

    // --record over an existing file (here: a training dataset) needs --force.
    let victim = data.join("test/test-000.mcap");
    let bytes = std::fs::read(&victim).unwrap();
    let r = cli(&[
        "eval",
        "--data",
        d,
        "--algo",
        "det",
        "--episodes",
        "2",
        "--record",
        victim.to_str().unwrap(),
    ]);
    assert!(!r.status.success());
    let e = String::from_utf8_lossy(&r.stderr);
    assert!(e.contains("--record") && e.contains("exists"), "{e}");
    assert_eq!(
        std::fs::read(&victim).unwrap(),
        bytes,
        "the dataset was overwritten"
    );
    // … and never over something that is not a regular file, even with --force.
    let r = cli(&[
        "eval",
        "--data",
        d,
        "--algo",
        "det",
        "--episodes",
        "2",
        "--force",
        "--record",
        "/dev/null",
    ]);
    assert!(!r.status.success());
    let e = String::from_utf8_lossy(&r.stderr);
    assert!(e.contains("not a regular file"), "{e}");
}
