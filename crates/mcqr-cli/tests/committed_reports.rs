//! Every committed run under `docs/results/` that carries its per-cell rows rebuilds, with
//! `mcqr-cli report`, to the committed Table I, claims and report byte for byte: the
//! verdicts in RESULTS.md can be recomputed from what is in the repository.

mod common;

#[test]
fn committed_reports_rebuild_from_their_rows() {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../docs/results");
    let mut dirs: Vec<_> = std::fs::read_dir(&root)
        .unwrap()
        .flatten()
        .map(|e| e.path())
        .filter(|p| p.join("rows.csv").is_file())
        .collect();
    dirs.sort();
    assert!(
        dirs.len() >= 2,
        "the committed runs with rows: {dirs:?} (expected both profiles)"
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
    }
}
