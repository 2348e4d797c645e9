//! `mcqr-cli design`: the candidate table from a committed run's rows, with the CPU kind
//! of its calibration named; bad input is a clear error naming the flag, never a panic.

mod common;

use std::path::PathBuf;

use common::{err, ok};

fn run_dir(name: &str) -> String {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../docs/results")
        .join(name)
        .to_str()
        .unwrap()
        .to_string()
}

#[test]
fn design_prints_the_candidates_and_the_best_within_the_budget() {
    let from = run_dir("paper-table1");
    let out = ok(&["design", "--from", &from, "--budget", "12"]);
    for want in [
        "Zen 3",
        "banerjee",
        "| T tasks | S seeds | episodes | learners | epochs evaluated | CPU h |",
        "meta-return-ctde",
        "cqr-cql-ctde",
        "σ_seed (upper 95%, used)",
        "## Within 12 CPU-hours",
        "The design that decides the most claims",
    ] {
        assert!(out.contains(want), "no {want:?} in:\n{out}");
    }
    // The same input gives the same table.
    assert_eq!(out, ok(&["design", "--from", &from, "--budget", "12"]));
}

#[test]
fn bad_input_names_the_flag_and_what_is_allowed() {
    let from = run_dir("paper-table1");
    let empty = tempfile::tempdir().unwrap();
    let empty = empty.path().to_str().unwrap();
    for (args, says) in [
        (vec!["--budget", "0"], vec!["--budget", "> 0"]),
        (vec!["--budget", "-3"], vec!["--budget", "> 0"]),
        (vec!["--budget", "inf"], vec!["--budget", "finite"]),
        (vec!["--budget", "NaN"], vec!["--budget", "finite"]),
        (
            vec!["--claims", "meta-wins"],
            vec!["--claims", "meta-return-ctde"],
        ),
        (vec!["--learners", "most"], vec!["--learners", "ctde-pair"]),
        (vec!["--curves", "late"], vec!["--curves", "readout"]),
        (vec!["--delta", "speed=1"], vec!["--delta", "return"]),
        (vec!["--delta", "return=-1"], vec!["--delta", "> 0"]),
        (vec!["--tasks", "1"], vec!["--tasks", "2..=10000"]),
        (vec!["--seeds", "1"], vec!["--seeds", "2..=1000"]),
        (vec!["--cores", "0"], vec!["--cores"]),
    ] {
        let mut all = vec!["design", "--from", from.as_str()];
        all.extend(args.iter().copied());
        let e = err(&all);
        assert!(!e.contains("panicked"), "{all:?}: {e}");
        for s in says {
            assert!(e.contains(s), "{all:?}: no {s:?} in {e}");
        }
    }
    // A directory without rows, and one that is not there.
    let e = err(&["design", "--from", empty]);
    assert!(e.contains("--from") && e.contains("rows"), "{e}");
    let e = err(&["design", "--from", &format!("{empty}/missing")]);
    assert!(
        e.contains("--from") && e.contains("no such directory"),
        "{e}"
    );
    // An analysis plan that is not there.
    let e = err(&[
        "design",
        "--from",
        &from,
        "--analysis",
        &format!("{empty}/analysis.toml"),
    ]);
    assert!(e.contains("--analysis") && e.contains("reading"), "{e}");
    // No --from at all.
    let e = err(&["design"]);
    assert!(e.contains("--from"), "{e}");
}
