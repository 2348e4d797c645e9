//! The `authors` profile from the command line: `--profile authors` over a scale preset
//! prints every factor as the authors' code ran it, a tiny reproduction under it completes
//! and records each factor where it acts, and a bad profile name is one clear error.

mod common;

use std::path::Path;

use common::{err, ok};

fn json(path: &Path) -> serde_json::Value {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    serde_json::from_str(&text).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

#[test]
fn the_authors_profile_prints_every_factor() {
    let t = ok(&[
        "reproduce",
        "--preset",
        "tiny",
        "--profile",
        "authors",
        "--print-config",
    ]);
    for line in [
        "profile = \"authors\"",
        "collection_penalty = 1100.0",
        "window = \"authors\"",
        "fading = \"none\"",
        "convention = \"authors\"",
        "alpha = 1.0",
        "td_loss = \"squared\"",
        "budget = \"whole-set\"",
        "outer_loss = \"initial\"",
        "acting = \"mean\"",
        "finetune_optimiser = \"per-minibatch-ctde\"",
        "finetune_target = \"independent\"",
        "finetune_rows = \"support\"",
    ] {
        assert!(t.contains(line), "{line} missing:\n{t}");
    }
    // The scale is the preset's.
    assert!(
        t.contains("name = \"tiny\"") && t.contains("support = 100"),
        "{t}"
    );
    // The paper profile is the default, and its print shows the same keys.
    let p = ok(&["reproduce", "--preset", "tiny", "--print-config"]);
    assert_eq!(
        ok(&[
            "reproduce",
            "--preset",
            "tiny",
            "--profile",
            "paper",
            "--print-config"
        ]),
        p
    );
    for line in [
        "profile = \"paper\"",
        "outer_loss = \"adapted\"",
        "finetune_optimiser = \"one\"",
        "finetune_target = \"copy\"",
        "finetune_rows = \"support-query\"",
    ] {
        assert!(p.contains(line), "{line} missing:\n{p}");
    }
    // The printed config reads back as the same run.
    let dir = tempfile::tempdir().unwrap();
    let f = dir.path().join("authors.toml");
    std::fs::write(&f, &t).unwrap();
    assert_eq!(
        ok(&[
            "reproduce",
            "--config",
            f.to_str().unwrap(),
            "--print-config"
        ]),
        t
    );
    // `plan` and `ablation` take it too.
    let l = ok(&[
        "ablation",
        "--preset",
        "tiny",
        "--profile",
        "authors",
        "--list",
    ]);
    assert!(l.contains("profile = paper"), "{l}");
    let l = ok(&["ablation", "--preset", "tiny", "--list"]);
    for id in [
        "profile-authors",
        "outer-loss-initial",
        "finetune-optimiser-per-minibatch",
        "finetune-target-independent",
        "finetune-rows-support",
        "fading-rayleigh",
    ] {
        assert!(l.contains(id), "{id} missing:\n{l}");
    }
    // tiny's data are not the online DQN's: the window, which picks rows of its
    // experience, is no factor there (at quick scale it is).
    assert!(!l.contains("data-window-final"), "{l}");
    let l = ok(&["ablation", "--preset", "quick", "--list"]);
    assert!(l.contains("data-window-final"), "{l}");
}

#[test]
fn unknown_profiles_name_the_allowed_ones() {
    let e = err(&[
        "reproduce",
        "--preset",
        "tiny",
        "--profile",
        "mine",
        "--print-config",
    ]);
    assert!(
        e.contains("--profile") && e.contains("paper, authors"),
        "{e}"
    );
    let dir = tempfile::tempdir().unwrap();
    let tiny = ok(&["reproduce", "--preset", "tiny", "--print-config"]);
    let f = dir.path().join("bad.toml");
    std::fs::write(
        &f,
        tiny.replace("profile = \"paper\"", "profile = \"mine\""),
    )
    .unwrap();
    let e = err(&[
        "reproduce",
        "--config",
        f.to_str().unwrap(),
        "--print-config",
    ]);
    assert!(e.contains("profile") && e.contains("`authors`"), "{e}");
}

/// A tiny reproduction under the authors' profile runs to its report, and each factor is
/// recorded where it acts: the collection penalty in the datasets, the outer loss in the
/// meta-trainings, the fine-tune settings in the evaluations (per algorithm: a new Adam
/// every minibatch for the CTDE learners only; the independent target for the plain ones).
#[test]
fn a_tiny_run_under_the_authors_profile_completes() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out");
    let o = ok(&[
        "reproduce",
        "--preset",
        "tiny",
        "--profile",
        "authors",
        "--seeds",
        "1",
        "--jobs",
        "2",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.contains("0 reused"), "{o}");
    for f in ["report.md", "table1.csv", "table1.md", "claims.json"] {
        assert!(out.join(f).is_file(), "{f} missing");
    }
    let cfg = std::fs::read_to_string(out.join("config.toml")).unwrap();
    assert!(cfg.contains("profile = \"authors\""), "{cfg}");
    let manifest = json(&out.join("data/tasks.json"));
    assert_eq!(
        manifest["collection_penalty"].as_f64(),
        Some(1100.0),
        "{manifest}"
    );
    let run = json(&out.join("runs/m-ctde-cqr/seed-0/config.json"));
    assert_eq!(run["config"]["outer_loss"], "initial", "{run}");
    let eval =
        |algo: &str| json(&out.join("eval/main").join(algo).join("metrics.json"))["config"].clone();
    let ctde = eval("ctde-cqr");
    assert_eq!(ctde["finetune_optimiser"], "per-minibatch");
    assert_eq!(ctde["finetune_target"], "independent");
    assert_eq!(ctde["finetune_rows"], "support");
    let ind = eval("i-cqr");
    assert!(ind.get("finetune_optimiser").is_none(), "{ind}");
    assert_eq!(ind["finetune_target"], "independent");
    let meta = eval("m-ctde-cqr");
    assert_eq!(meta["finetune_optimiser"], "per-minibatch");
    assert!(meta.get("finetune_target").is_none(), "{meta}");
    assert_eq!(meta["finetune_rows"], "support");
    // Support-only fine-tuning: the tiny preset's 100 support rows of 200.
    assert_eq!(meta["convention"], "authors");
}
