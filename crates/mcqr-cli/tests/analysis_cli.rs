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
    assert!(report.contains(&sha), "the report cites the registered plan");

    // Another plan over it is refused, naming both, and nothing is changed.
    let other = dir.path().join("other.toml");
    let edited = String::from_utf8(text.clone())
        .unwrap()
        .replacen("name = \"default\"", "name = \"mine\"", 1);
    assert_ne!(edited.as_bytes(), &text[..]);
    std::fs::write(&other, &edited).unwrap();
    let before = common::tree(&out, &|_| true);
    let o = mcqr(
        &["reproduce", "--preset", "tiny", "--analysis", other.to_str().unwrap()],
        &out,
    );
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success());
    assert!(e.contains("analysis.toml") && e.contains(&sha) && e.contains("report DIR --analysis"), "{e}");
    common::assert_same(&before, &common::tree(&out, &|_| true), "a refused run");

    // In a new directory it is registered, and the report is judged under it.
    let mine = dir.path().join("mine");
    let o = mcqr(
        &["reproduce", "--preset", "tiny", "--analysis", other.to_str().unwrap()],
        &mine,
    );
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert_eq!(std::fs::read_to_string(mine.join("analysis.toml")).unwrap(), edited);
    let report = std::fs::read_to_string(mine.join("report.md")).unwrap();
    assert!(report.contains("`mine`"), "judged under the registered plan");

    // A bad plan file is refused before anything is written, naming the flag.
    let bad = dir.path().join("bad.toml");
    std::fs::write(&bad, edited.replacen("rule = \"banerjee\"", "rule = \"bogus\"", 1)).unwrap();
    let none = dir.path().join("none");
    let o = mcqr(&["plan", "--preset", "tiny", "--analysis", bad.to_str().unwrap()], &none);
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && e.contains("--analysis") && e.contains("banerjee"), "{e}");
    assert!(!none.exists());
}

/// `report A --out B` never writes over another run: B must be new, empty, or an earlier
/// rebuild of A; otherwise it is refused with B untouched.
#[test]
fn a_rebuilt_report_never_writes_over_another_run() {
    let dir = tempfile::tempdir().unwrap();
    let (a, b) = (dir.path().join("a"), dir.path().join("b"));
    for (out, seeds) in [(&a, "2"), (&b, "1")] {
        let o = mcqr(&["reproduce", "--preset", "tiny", "--jobs", "2", "--seeds", seeds], out);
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
    assert!(!o.status.success() && e.contains("--out") && e.contains("another run"), "{e}");
    common::assert_same(&before, &common::tree(&b, &|_| true), "another run");
    // Over a directory of other files: refused too.
    let other = dir.path().join("other");
    std::fs::create_dir_all(&other).unwrap();
    std::fs::write(other.join("notes.md"), "mine").unwrap();
    let o = report(&other);
    assert!(!o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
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
