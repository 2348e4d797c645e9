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
