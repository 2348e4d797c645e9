//! Issue 6: `mcqr-cli reproduce --preset tiny` end to end from the binary: every output
//! exists and parses, figures are valid PNG / SVG, and a re-run reuses finished stages.

use std::path::{Path, PathBuf};
use std::process::Command;

const ALGOS: [&str; 12] = [
    "RW",
    "det",
    "I-DQN",
    "CTDE-DQN",
    "I-CQL",
    "CTDE-CQL",
    "I-CQR",
    "CTDE-CQR",
    "M-I-CQL",
    "M-CTDE-CQL",
    "M-I-CQR",
    "M-CTDE-CQR",
];
const FIGURES: [&str; 5] = [
    "fig1a_independent",
    "fig1b_ctde",
    "fig2a_dataset_size",
    "fig2b_train_tasks",
    "fig2c_aoi_power",
];

fn reproduce(out: &Path) -> String {
    let o = Command::new(env!("CARGO_BIN_EXE_mcqr-cli"))
        .args(["reproduce", "--preset", "tiny", "--jobs", "2", "--out"])
        .arg(out)
        .output()
        .expect("runs");
    let stdout = String::from_utf8_lossy(&o.stdout).into_owned();
    assert!(
        o.status.success(),
        "reproduce failed\nstdout:\n{stdout}\nstderr:\n{}",
        String::from_utf8_lossy(&o.stderr)
    );
    stdout
}

fn json(path: &Path) -> serde_json::Value {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    serde_json::from_str(&text).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

fn check_png(path: &Path) {
    let b = std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    assert_eq!(
        &b[..8],
        b"\x89PNG\r\n\x1a\n",
        "{}: PNG magic",
        path.display()
    );
    assert_eq!(&b[12..16], b"IHDR", "{}: first chunk IHDR", path.display());
    let w = u32::from_be_bytes(b[16..20].try_into().unwrap());
    let h = u32::from_be_bytes(b[20..24].try_into().unwrap());
    assert!(w > 0 && h > 0, "{}: {w}×{h}", path.display());
    assert_eq!(
        &b[b.len() - 8..b.len() - 4],
        b"IEND",
        "{}: ends with IEND",
        path.display()
    );
}

fn check_svg(path: &Path) {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let doc =
        roxmltree::Document::parse(&text).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    assert_eq!(
        doc.root_element().tag_name().name(),
        "svg",
        "{}",
        path.display()
    );
}

fn check_csv(path: &Path) -> Vec<Vec<String>> {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let rows: Vec<Vec<String>> = text
        .lines()
        .map(|l| l.split(',').map(str::to_string).collect())
        .collect();
    assert!(rows.len() >= 2, "{}: header and rows", path.display());
    for r in &rows {
        assert_eq!(
            r.len(),
            rows[0].len(),
            "{}: ragged row {r:?}",
            path.display()
        );
    }
    rows
}

fn stage_markers(dir: &Path) -> Vec<(PathBuf, String)> {
    let mut found = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap().flatten() {
            let p = e.path();
            if p.is_dir() {
                stack.push(p);
            } else if p.file_name().is_some_and(|n| n == "stage.json") {
                found.push((p.clone(), std::fs::read_to_string(&p).unwrap()));
            }
        }
    }
    found.sort();
    found
}

#[test]
fn reproduce_tiny_writes_everything_and_reuses_stages() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out");
    let first = reproduce(&out);
    assert!(first.contains("0 reused"), "{first}");

    // Resolved settings and datasets.
    assert_eq!(json(&out.join("config.json"))["name"], "tiny");
    assert!(
        json(&out.join("data/tasks.json"))["test"]
            .as_array()
            .unwrap()
            .len()
            == 2
    );

    // Table I: every algorithm, numbers that parse, the paper's four rows.
    let t = check_csv(&out.join("table1.csv"));
    let labels: Vec<&str> = t[1..].iter().map(|r| r[0].as_str()).collect();
    assert_eq!(labels, ALGOS);
    let col = |name: &str| t[0].iter().position(|h| h == name).unwrap();
    for r in &t[1..] {
        for c in ["return_mean", "cvar_mean", "aoi_mean", "violation_pct_mean"] {
            r[col(c)]
                .parse::<f64>()
                .unwrap_or_else(|_| panic!("{c} of {r:?}"));
        }
    }
    let mcq = t.iter().find(|r| r[0] == "M-CTDE-CQR").unwrap();
    assert_eq!(mcq[col("paper_return")], "-1.7");
    assert_eq!(mcq[col("paper_violation_pct")], "3.79");
    assert!(t.iter().find(|r| r[0] == "I-DQN").unwrap()[col("paper_return")].is_empty());
    let md = std::fs::read_to_string(out.join("table1.md")).unwrap();
    for a in ALGOS {
        assert!(md.contains(&format!("| {a} |")), "table1.md lacks {a}");
    }

    // Per-algorithm evaluations.
    for a in ALGOS {
        let slug = a.to_lowercase();
        let d = out.join("eval/main").join(&slug);
        let m = json(&d.join("metrics.json"));
        assert!(!m["rows"].as_array().unwrap().is_empty(), "{a}");
        json(&d.join("summary.json"));
        check_csv(&d.join("metrics.csv"));
    }

    // Figures.
    for f in FIGURES {
        check_png(&out.join("figures").join(format!("{f}.png")));
        check_svg(&out.join("figures").join(format!("{f}.svg")));
    }

    // report.md: a verdict per claim, and every link resolves.
    let report = std::fs::read_to_string(out.join("report.md")).unwrap();
    for claim in [
        "converges",
        "CTDE ≥ independent",
        "violations",
        "DQN fails offline",
    ] {
        assert!(report.contains(claim), "report lacks the claim {claim:?}");
    }
    let mut links = 0;
    for part in report.split("](").skip(1) {
        let target = &part[..part.find(')').unwrap()];
        assert!(
            out.join(target).is_file(),
            "report links a missing file {target}"
        );
        links += 1;
    }
    assert!(links >= 12, "{links} links");

    // A re-run reuses every stage: markers untouched, only the cheap outputs rewritten.
    let before = stage_markers(&out);
    assert!(before.len() >= 20, "{} markers", before.len());
    let second = reproduce(&out);
    assert!(second.contains(": 1 stage(s) ran"), "{second}");
    assert_eq!(stage_markers(&out), before);

    // An interrupted stage (marker missing) runs again, alone.
    std::fs::remove_file(out.join("eval/main/m-ctde-cqr/stage.json")).unwrap();
    let third = reproduce(&out);
    assert!(third.contains(": 2 stage(s) ran"), "{third}");
    assert!(
        third.contains("eval M-CTDE-CQR:") && !third.contains("eval M-CTDE-CQR: reused"),
        "{third}"
    );
}
