//! Output to a stream that is gone: every command that prints ends quietly with status 0
//! when the reader closed the pipe (`| head -c1`), with a clear error naming stdout when
//! the device is full (`> /dev/full`), and never with a panic — whatever it prints.

use std::process::{Command, Stdio};

mod common;

/// Every printing command, run against a tiny plan / dataset made once.
fn commands(dir: &std::path::Path) -> Vec<Vec<String>> {
    let d = dir.display().to_string();
    let plan = format!("{d}/run/plan.json");
    let data = format!("{d}/run/data/train/train-000.mcap");
    [
        vec!["reproduce", "--preset", "tiny", "--print-config"],
        vec![
            "reproduce",
            "--preset",
            "tiny",
            "--profile",
            "authors",
            "--print-config",
        ],
        vec!["job", "--plan", &plan, "--list"],
        vec!["ablation", "--list"],
        vec!["dataset", "info", &data],
        vec!["dataset", "info", &data, "--json"],
        vec![
            "plan",
            "--preset",
            "tiny",
            "--out",
            &format!("{d}/run"),
            "--print-waves",
        ],
        vec!["job", "--plan", &plan, "--id", "collect/train-000"],
        vec!["--help"],
        vec!["reproduce", "--help"],
    ]
    .into_iter()
    .map(|v| v.into_iter().map(str::to_owned).collect())
    .collect()
}

fn setup() -> tempfile::TempDir {
    let dir = tempfile::tempdir().unwrap();
    let run = dir.path().join("run");
    common::ok(&["plan", "--preset", "tiny", "--out", run.to_str().unwrap()]);
    common::ok(&[
        "job",
        "--plan",
        run.join("plan.json").to_str().unwrap(),
        "--id",
        "collect/train-000",
    ]);
    dir
}

#[test]
fn a_closed_pipe_ends_quietly_with_status_0() {
    let dir = setup();
    let mut cases = 0;
    for args in commands(dir.path()) {
        let mut child = Command::new(env!("CARGO_BIN_EXE_mcqr-cli"))
            .args(&args)
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        // The reader goes away before (or while) the command writes.
        drop(child.stdout.take());
        let out = child.wait_with_output().unwrap();
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(!stderr.contains("panicked"), "{args:?}: {stderr}");
        assert!(out.status.success(), "{args:?}: {:?} {stderr}", out.status);
        cases += 1;
    }
    eprintln!("closed pipe: {cases} commands, 0 panics");
}

#[test]
fn a_full_device_is_a_clear_error() {
    if !std::path::Path::new("/dev/full").exists() {
        eprintln!("no /dev/full here: skipped");
        return;
    }
    let dir = setup();
    let mut cases = 0;
    for args in commands(dir.path()) {
        let full = std::fs::OpenOptions::new()
            .write(true)
            .open("/dev/full")
            .unwrap();
        let out = Command::new(env!("CARGO_BIN_EXE_mcqr-cli"))
            .args(&args)
            .stdout(full)
            .output()
            .unwrap();
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(!stderr.contains("panicked"), "{args:?}: {stderr}");
        // clap writes --help itself and reports its own error; every other command names stdout
        if !args.iter().any(|a| a == "--help") {
            assert!(
                !out.status.success(),
                "{args:?} exited 0 with its output lost"
            );
            assert!(
                stderr.contains("writing to stdout") && stderr.contains("No space left"),
                "{args:?}: {stderr}"
            );
        }
        cases += 1;
    }
    eprintln!("full device: {cases} commands, 0 panics");
}
