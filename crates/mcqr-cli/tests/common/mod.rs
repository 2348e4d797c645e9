//! Helpers shared by the CLI integration tests: run the built `mcqr-cli` binary.

#![allow(dead_code)] // each test binary uses its own subset

use std::process::{Command, Output};

/// Runs `mcqr-cli` with `args`.
pub fn cli(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_mcqr-cli"))
        .args(args)
        .output()
        .expect("the mcqr-cli binary runs")
}

/// Runs `mcqr-cli`, asserts success, returns stdout.
pub fn ok(args: &[&str]) -> String {
    let out = cli(args);
    assert!(
        out.status.success(),
        "mcqr-cli {args:?} failed:\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8(out.stdout).unwrap()
}

/// Runs `mcqr-cli`, asserts failure, returns stderr.
pub fn err(args: &[&str]) -> String {
    let out = cli(args);
    assert!(!out.status.success(), "mcqr-cli {args:?} should fail");
    String::from_utf8(out.stderr).unwrap()
}

/// `eval` of M-CTDE-CQR on `data` initialised from the run in `init`, one episode and no
/// fine-tuning (the cheapest evaluation that reads a run), then `extra`.
pub fn eval_of_run<'a>(data: &'a str, init: &'a str, extra: &[&'a str]) -> Vec<&'a str> {
    let mut a = vec![
        "eval",
        "--data",
        data,
        "--algo",
        "m-ctde-cqr",
        "--init",
        init,
        "--episodes",
        "1",
        "--finetune-epochs",
        "0",
    ];
    a.extend_from_slice(extra);
    a
}

/// A small `eps-det:0.3` collection (200 + 200 rows per task, 2 train tasks, `test`
/// test tasks, one thread) into `out`.
pub fn small_collection(out: &std::path::Path, seed: &str, test: &str) {
    ok(&[
        "collect",
        "--behaviour",
        "eps-det:0.3",
        "--support",
        "200",
        "--query",
        "200",
        "--train-tasks",
        "2",
        "--test-tasks",
        test,
        "--seed",
        seed,
        "--jobs",
        "1",
        "--out",
        out.to_str().unwrap(),
    ]);
}

/// Every file under `root` whose path relative to it passes `keep`, with its bytes, by
/// relative path.
pub fn tree(
    root: &std::path::Path,
    keep: &dyn Fn(&str) -> bool,
) -> std::collections::BTreeMap<String, Vec<u8>> {
    let mut found = std::collections::BTreeMap::new();
    let mut stack = vec![root.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap().flatten() {
            let path = e.path();
            if path.is_dir() {
                stack.push(path);
                continue;
            }
            let rel = path
                .strip_prefix(root)
                .unwrap()
                .to_string_lossy()
                .into_owned();
            if keep(&rel) {
                found.insert(rel, std::fs::read(&path).unwrap());
            }
        }
    }
    found
}
