//! Every committed run under `docs/results/` that carries its per-cell rows — nested ones
//! such as an ablation's configurations included — rebuilds, with `mcqr-cli report`, to the
//! committed Table I, claims and report byte for byte: the verdicts in RESULTS.md can be
//! recomputed from what is in the repository. A committed report without rows says so in
//! its first line.

mod common;

use std::path::{Path, PathBuf};

fn results_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../docs/results")
}

/// Every directory under `root` (itself included), depth first, sorted.
fn dirs_under(root: &Path) -> Vec<PathBuf> {
    let mut out = vec![root.to_path_buf()];
    let mut kids: Vec<PathBuf> = std::fs::read_dir(root)
        .unwrap()
        .flatten()
        .map(|e| e.path())
        .filter(|p| p.is_dir())
        .collect();
    kids.sort();
    for k in kids {
        out.extend(dirs_under(&k));
    }
    out
}

/// The first line of every committed report without rows: what it is not.
const NO_ROWS: &str = "**No rows:**";

#[test]
fn committed_reports_rebuild_from_their_rows() {
    let dirs: Vec<PathBuf> = dirs_under(&results_root())
        .into_iter()
        .filter(|p| p.join("rows.csv").is_file())
        .collect();
    assert!(
        dirs.len() >= 2 && dirs.iter().any(|d| d.parent().unwrap() != results_root()),
        "the committed runs with rows, nested ones included: {dirs:?}"
    );
    for dir in &dirs {
        let tmp = tempfile::tempdir().unwrap();
        let out = tmp.path().join("out");
        common::ok(&[
            "report",
            dir.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ]);
        for f in [
            "table1.csv",
            "table1.md",
            "claims.json",
            "report.md",
            "fig2c_lambda.csv",
        ] {
            if f == "fig2c_lambda.csv" && !dir.join(f).exists() {
                // A run without the Fig. 2 sweeps (`paper-table1`) writes none.
                assert!(!out.join(f).exists(), "{}: {f} written", dir.display());
                continue;
            }
            let want = std::fs::read(dir.join(f)).unwrap();
            let got = std::fs::read(out.join(f)).unwrap();
            assert!(
                want == got,
                "{}: {f} does not rebuild from the rows",
                dir.display()
            );
        }
        // Every claim carries its three answers.
        let claims: serde_json::Value =
            serde_json::from_slice(&std::fs::read(dir.join("claims.json")).unwrap()).unwrap();
        for c in claims.as_array().unwrap() {
            for k in ["verdict", "size", "equivalence", "family"] {
                assert!(c.get(k).is_some(), "{}: claim without `{k}`", dir.display());
            }
        }
        let report = std::fs::read_to_string(dir.join("report.md")).unwrap();
        assert!(
            report.contains("figures/forest.png") && dir.join("figures/forest.png").is_file(),
            "{}: no forest plot",
            dir.display()
        );
    }
}

#[test]
fn committed_reports_without_rows_say_so_first() {
    for dir in dirs_under(&results_root()) {
        if dir.join("rows.csv").is_file() {
            continue;
        }
        for f in ["report.md", "ablation.md"] {
            let path = dir.join(f);
            if !path.is_file() {
                continue;
            }
            let text = std::fs::read_to_string(&path).unwrap();
            assert!(
                text.lines().next().unwrap_or("").starts_with(NO_ROWS),
                "{}: a report without rows must say so in its first line",
                path.display()
            );
        }
    }
}

#[test]
fn another_plan_rejudges_openly() {
    // A committed run with rows, copied with a registered plan (the default), re-judged
    // under one with another δ for the return.
    let src = results_root().join("paper-table1");
    let tmp = tempfile::tempdir().unwrap();
    let run = tmp.path().join("run");
    std::fs::create_dir_all(&run).unwrap();
    for f in ["config.toml", "rows.csv", "evals.json"] {
        std::fs::copy(src.join(f), run.join(f)).unwrap();
    }
    let default = mcqr_exp::report::analysis::AnalysisPlan::default();
    std::fs::write(run.join("analysis.toml"), default.to_toml()).unwrap();
    let mut other = default.clone();
    other.name = "tight".into();
    other.delta.ret = 0.001;
    let file = tmp.path().join("tight.toml");
    std::fs::write(&file, other.to_toml()).unwrap();

    let out = tmp.path().join("registered");
    common::ok(&[
        "report",
        run.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    let report = std::fs::read_to_string(out.join("report.md")).unwrap();
    assert!(
        report.contains("Judged under the run's registered analysis plan")
            && report.contains(&default.sha256()),
        "{report}"
    );
    let claims = std::fs::read_to_string(out.join("claims.json")).unwrap();
    assert!(
        claims.contains("\"no-effect-as-large-as-delta\""),
        "the default's δ shows equivalence"
    );

    let out = tmp.path().join("rejudged");
    common::ok(&[
        "report",
        run.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--analysis",
        file.to_str().unwrap(),
    ]);
    let report = std::fs::read_to_string(out.join("report.md")).unwrap();
    let want = format!(
        "**Re-judged under plan `tight` (SHA-256 `{}`, tight.toml), registered plan `default` (SHA-256 `{}`, analysis.toml).**",
        other.sha256(),
        default.sha256()
    );
    assert!(report.contains(&want), "{report}");
    // The registered plan travels with the rebuilt report.
    assert_eq!(
        std::fs::read(out.join("analysis.toml")).unwrap(),
        default.to_toml().into_bytes()
    );
    // A bad plan is refused with its field named.
    std::fs::write(&file, other.to_toml().replace("aoi = 0.5", "aoi = -1.0")).unwrap();
    let e = common::err(&[
        "report",
        run.to_str().unwrap(),
        "--out",
        tmp.path().join("bad").to_str().unwrap(),
        "--analysis",
        file.to_str().unwrap(),
    ]);
    assert!(e.contains("delta.aoi"), "{e}");
}
