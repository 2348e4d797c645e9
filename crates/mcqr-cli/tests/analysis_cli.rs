//! The analysis plan is registered before any stage runs: `analysis.toml` in the run
//! directory, its SHA-256 in `plan.json` and in the report; a run directory that registered
//! another plan is refused, and `--analysis FILE` registers the user's own.

mod common;

use std::path::Path;
use std::process::Command;

fn mcqr(args: &[&str], out: &Path) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_mcqr-cli"))
        .args(args)
        .arg("--out")
        .arg(out)
        .output()
        .expect("runs")
}

#[test]
fn the_plan_is_registered_before_the_run_and_another_one_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("run");
    // `plan` registers it before anything runs.
    let o = mcqr(&["plan", "--preset", "tiny"], &out);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let text = std::fs::read(out.join("analysis.toml")).unwrap();
    let sha = common::sha256_hex(&text);
    let plan: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("plan.json")).unwrap()).unwrap();
    assert_eq!(plan["analysis_sha256"], sha.as_str());
    assert!(!out.join("data").exists(), "no stage ran");

    // The run keeps it, and its report cites it.
    let o = mcqr(&["reproduce", "--preset", "tiny", "--jobs", "2"], &out);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert_eq!(std::fs::read(out.join("analysis.toml")).unwrap(), text);
    let report = std::fs::read_to_string(out.join("report.md")).unwrap();
    assert!(
        report.contains(&sha),
        "the report cites the registered plan"
    );

    // Another plan over it is refused, naming both, and nothing is changed.
    let other = dir.path().join("other.toml");
    let edited = String::from_utf8(text.clone()).unwrap().replacen(
        "name = \"default\"",
        "name = \"mine\"",
        1,
    );
    assert_ne!(edited.as_bytes(), &text[..]);
    std::fs::write(&other, &edited).unwrap();
    let before = common::tree(&out, &|_| true);
    let o = mcqr(
        &[
            "reproduce",
            "--preset",
            "tiny",
            "--analysis",
            other.to_str().unwrap(),
        ],
        &out,
    );
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success());
    assert!(
        e.contains("analysis.toml") && e.contains(&sha) && e.contains("report DIR --analysis"),
        "{e}"
    );
    common::assert_same(&before, &common::tree(&out, &|_| true), "a refused run");

    // In a new directory it is registered, and the report is judged under it.
    let mine = dir.path().join("mine");
    let o = mcqr(
        &[
            "reproduce",
            "--preset",
            "tiny",
            "--analysis",
            other.to_str().unwrap(),
        ],
        &mine,
    );
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert_eq!(
        std::fs::read_to_string(mine.join("analysis.toml")).unwrap(),
        edited
    );
    let report = std::fs::read_to_string(mine.join("report.md")).unwrap();
    assert!(
        report.contains("`mine`"),
        "judged under the registered plan"
    );

    // A bad plan file is refused before anything is written, naming the flag.
    let bad = dir.path().join("bad.toml");
    std::fs::write(
        &bad,
        edited.replacen("rule = \"banerjee\"", "rule = \"bogus\"", 1),
    )
    .unwrap();
    let none = dir.path().join("none");
    let o = mcqr(
        &[
            "plan",
            "--preset",
            "tiny",
            "--analysis",
            bad.to_str().unwrap(),
        ],
        &none,
    );
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(
        !o.status.success() && e.contains("--analysis") && e.contains("banerjee"),
        "{e}"
    );
    assert!(!none.exists());
}

/// `report A --out B` never writes over another run: B must be new, empty, or an earlier
/// rebuild of A; otherwise it is refused with B untouched.
#[test]
fn a_rebuilt_report_never_writes_over_another_run() {
    let dir = tempfile::tempdir().unwrap();
    let (a, b) = (dir.path().join("a"), dir.path().join("b"));
    for (out, seeds) in [(&a, "2"), (&b, "1")] {
        let o = mcqr(
            &[
                "reproduce",
                "--preset",
                "tiny",
                "--jobs",
                "2",
                "--seeds",
                seeds,
            ],
            out,
        );
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    }
    let report = |out: &Path| {
        Command::new(env!("CARGO_BIN_EXE_mcqr-cli"))
            .arg("report")
            .arg(&a)
            .arg("--out")
            .arg(out)
            .output()
            .expect("runs")
    };
    // Over another finished run: refused, nothing changed.
    let before = common::tree(&b, &|_| true);
    let o = report(&b);
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(
        !o.status.success() && e.contains("--out") && e.contains("another run"),
        "{e}"
    );
    common::assert_same(&before, &common::tree(&b, &|_| true), "another run");
    // Over a directory of other files: refused too.
    let other = dir.path().join("other");
    std::fs::create_dir_all(&other).unwrap();
    std::fs::write(other.join("notes.md"), "mine").unwrap();
    let o = report(&other);
    assert!(
        !o.status.success(),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    assert_eq!(std::fs::read_dir(&other).unwrap().count(), 1);
    // A new directory, then the same rebuild again: fine, the same bytes.
    let rebuilt = dir.path().join("rebuilt");
    for _ in 0..2 {
        let o = report(&rebuilt);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    }
    assert_eq!(
        std::fs::read(rebuilt.join("claims.json")).unwrap(),
        std::fs::read(a.join("claims.json")).unwrap()
    );
}

/// Damaged rows are refused before anything is judged, naming what is wrong: a deleted
/// row, a NaN metric, a value no evaluation writes (a positive return, a share over 100 %),
/// a seed the run does not have, a config.toml of another run.
#[test]
fn damaged_rows_are_refused_before_they_are_judged() {
    let dir = tempfile::tempdir().unwrap();
    let run = dir.path().join("run");
    let o = mcqr(&["reproduce", "--preset", "tiny", "--jobs", "2"], &run);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let rows = std::fs::read_to_string(run.join("rows.csv")).unwrap();
    let header: Vec<&str> = rows.lines().next().unwrap().split(',').collect();
    let col = |name: &str| header.iter().position(|c| *c == name).unwrap();
    // A line of RW's rows (no quoted fields), edited.
    let edit = |f: &dyn Fn(&mut Vec<String>)| -> String {
        let mut done = false;
        rows.lines()
            .map(|l| {
                if !done && l.contains(",RW,") {
                    done = true;
                    let mut v: Vec<String> = l.split(',').map(str::to_string).collect();
                    f(&mut v);
                    v.join(",")
                } else {
                    l.to_string()
                }
            })
            .collect::<Vec<_>>()
            .join("\n")
            + "\n"
    };
    let deleted: String = {
        let mut skipped = false;
        rows.lines()
            .filter(|l| {
                let skip = !skipped && l.contains(",RW,");
                skipped |= skip;
                !skip
            })
            .map(|l| format!("{l}\n"))
            .collect()
    };
    let config = std::fs::read_to_string(run.join("config.toml")).unwrap();
    let cases: Vec<(&str, String, String, &[&str])> = vec![
        (
            "a deleted row",
            deleted,
            config.clone(),
            &["lacks the row", "RW"],
        ),
        (
            "a NaN metric",
            edit(&|v| v[col("mean_return")] = "NaN".into()),
            config.clone(),
            &["mean_return", "not a finite number"],
        ),
        (
            "a return no evaluation writes",
            edit(&|v| v[col("mean_return")] = "1000000".into()),
            config.clone(),
            &[
                "`mean_return` = 1000000",
                "not a value an evaluation writes",
            ],
        ),
        (
            "a violation share over 100 %",
            edit(&|v| v[col("violation_pct")] = "250".into()),
            config.clone(),
            &["`violation_pct` = 250", "0..=100"],
        ),
        (
            "a seed the run does not have",
            edit(&|v| v[col("seed")] = "99".into()),
            config.clone(),
            &["seed 99"],
        ),
        (
            "another run's config.toml",
            rows.clone(),
            config.replace("seeds = 2", "seeds = 3"),
            &["meta_test.seeds", "not one run's"],
        ),
    ];
    for (what, rows_text, config_text, needles) in cases {
        let bad = dir.path().join("bad");
        let _ = std::fs::remove_dir_all(&bad);
        std::fs::create_dir_all(&bad).unwrap();
        for f in ["evals.json", "analysis.toml"] {
            std::fs::copy(run.join(f), bad.join(f)).unwrap();
        }
        std::fs::write(bad.join("rows.csv"), rows_text).unwrap();
        std::fs::write(bad.join("config.toml"), config_text).unwrap();
        let out = dir.path().join("out");
        let o = Command::new(env!("CARGO_BIN_EXE_mcqr-cli"))
            .arg("report")
            .arg(&bad)
            .arg("--out")
            .arg(&out)
            .output()
            .expect("runs");
        let e = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success(), "{what}: judged");
        assert!(needles.iter().all(|n| e.contains(n)), "{what}: {e}");
        assert!(!out.exists(), "{what}: wrote {}", out.display());
        assert!(!bad.join("claims.json").exists(), "{what}: judged in place");
    }
}
