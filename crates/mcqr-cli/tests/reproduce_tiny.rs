//! `mcqr-cli reproduce --preset tiny` end to end from the binary: every output
//! exists and parses, figures are valid PNG / SVG, and a re-run reuses finished stages.
//! Also the Fig. 2c λ sweep: its datasets are the test layouts with λ replaced, its
//! numbers parse, and its stages are reused like the others.

use std::path::{Path, PathBuf};
use std::process::Command;

mod common;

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
    reproduce_with(out, &[])
}

fn reproduce_with(out: &Path, extra: &[&Path]) -> String {
    reproduce_on("auto", out, extra)
}

/// `reproduce_with` computing on the matrix kernel `kernel` (`MCQR_KERNEL`).
fn reproduce_on(kernel: &str, out: &Path, extra: &[&Path]) -> String {
    let o = Command::new(env!("CARGO_BIN_EXE_mcqr-cli"))
        .env("MCQR_KERNEL", kernel)
        .args(["reproduce", "--preset", "tiny", "--jobs", "2", "--out"])
        .arg(out)
        .args(extra)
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
    let mut found = common::tree(dir, &|rel| {
        rel.ends_with("/stage.json") || rel == "stage.json"
    })
    .into_iter()
    .map(|(rel, bytes)| (dir.join(rel), String::from_utf8(bytes).unwrap()))
    .collect::<Vec<_>>();
    found.sort();
    found
}

/// Files left out of the recorded hashes: the timing records and locks, and the figures
/// (their text is drawn with whichever system font the machine has).
fn is_unrecorded(rel: &str) -> bool {
    rel.starts_with("figures/") || common::is_timing_record(rel)
}

/// Same bits on another kind of CPU, checked on this one: the whole reproduction with the
/// portable kernel and the baseline element-wise loops (`MCQR_KERNEL=scalar`, as on a CPU
/// without AVX2, FMA or NEON) hashes as recorded, as the default run does.
#[test]
fn reproduce_tiny_on_the_portable_kernel_hashes_as_recorded() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out");
    let o = Command::new(env!("CARGO_BIN_EXE_mcqr-cli"))
        .env("MCQR_KERNEL", "scalar")
        .args(["reproduce", "--preset", "tiny", "--jobs", "2", "--out"])
        .arg(&out)
        .output()
        .expect("runs");
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    common::check_recorded_hashes(
        &out,
        &|rel| !is_unrecorded(rel),
        "tests/data/tiny-outputs.sha256",
        "MCQR_KERNEL=scalar mcqr-cli reproduce --preset tiny --jobs 2 --out OUT",
    );
    // Every job computed on the portable kernel (its profile names it).
    let profiles = common::tree(&out, &|rel| {
        common::is_timing_record(rel) && rel.ends_with(".json") && !rel.ends_with("stage.json")
    });
    assert!(profiles.len() > 20, "{:?}", profiles.keys());
    for (rel, bytes) in &profiles {
        let p: serde_json::Value = serde_json::from_slice(bytes).unwrap();
        assert_eq!(p["kernel"], "scalar", "{rel}");
    }
}

/// A kernel this CPU cannot run, or no kernel at all, is refused before anything is
/// written, naming the variable and the values allowed here.
#[test]
fn an_unknown_or_unavailable_kernel_is_refused_naming_the_variable() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out");
    let unavailable = ["avx512f", "avx2+fma", "neon"]
        .into_iter()
        .find(|k| !cqr_kernel_available(k));
    for value in ["bogus", ""].into_iter().chain(unavailable) {
        let o = Command::new(env!("CARGO_BIN_EXE_mcqr-cli"))
            .env("MCQR_KERNEL", value)
            .args(["reproduce", "--preset", "tiny", "--out"])
            .arg(&out)
            .output()
            .expect("runs");
        let e = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{value:?}: {e}");
        assert!(
            e.contains("MCQR_KERNEL") && e.contains("allowed here: auto, ") && e.contains("scalar"),
            "{value:?}: {e}"
        );
        assert!(!out.exists(), "{value:?}: wrote {}", out.display());
    }
    // `auto` is the default.
    let o = Command::new(env!("CARGO_BIN_EXE_mcqr-cli"))
        .env("MCQR_KERNEL", "auto")
        .args(["reproduce", "--preset", "tiny", "--print-config"])
        .output()
        .expect("runs");
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
}

/// Whether this CPU runs the kernel named `name` (as `cqr_learn::matmul::Kernel` decides).
fn cqr_kernel_available(name: &str) -> bool {
    cqr_learn::matmul::Kernel::available()
        .iter()
        .any(|k| k.name() == name)
}

#[test]
fn reproduce_tiny_writes_everything_and_reuses_stages() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out");
    let first = reproduce(&out);
    assert!(first.contains("0 reused"), "{first}");
    // Same bits on every machine: every output (timing records aside) hashes as recorded.
    common::check_recorded_hashes(
        &out,
        &|rel| !is_unrecorded(rel),
        "tests/data/tiny-outputs.sha256",
        "mcqr-cli reproduce --preset tiny --jobs 2 --out OUT",
    );

    // Resolved settings and datasets.
    let cfg = std::fs::read_to_string(out.join("config.toml")).unwrap();
    assert!(cfg.contains("name = \"tiny\""), "{cfg}");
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
    assert_eq!(&labels[..ALGOS.len()], ALGOS);
    // The risk-averse rows of the CQR learners (design §5.1).
    assert_eq!(
        &labels[ALGOS.len()..],
        [
            "I-CQR (CVaR 0.15)",
            "CTDE-CQR (CVaR 0.15)",
            "M-I-CQR (CVaR 0.15)",
            "M-CTDE-CQR (CVaR 0.15)"
        ]
    );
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

    // The λ sweep (tiny: λ ∈ {100, 1000} on the first test layout).
    let main_manifest = json(&out.join("data/tasks.json"));
    let test0 = &main_manifest["test"][0];
    let mut datasets = Vec::new();
    for l in [100.0, 1000.0] {
        let d = out.join(format!("data-lambda/lambda-{l}"));
        let m = json(&d.join("tasks.json"));
        let test = m["test"].as_array().unwrap();
        assert_eq!(test.len(), 1, "lambda {l}");
        assert!(m["train"].as_array().unwrap().is_empty(), "lambda {l}");
        // Same layout and data seed as test task 0; only λ differs.
        assert_eq!(test[0]["task"]["devices"], test0["task"]["devices"]);
        assert_eq!(test[0]["task"]["risk_origin"], test0["task"]["risk_origin"]);
        assert_eq!(test[0]["task"]["lambda"].as_f64(), Some(l));
        assert_eq!(test[0]["seed"], test0["seed"]);
        assert_eq!(m["config"], main_manifest["config"]);
        datasets.push(uav_env::Dataset::read(d.join(test[0]["file"].as_str().unwrap())).unwrap());
        for a in ["m-ctde-cqr", "ctde-cqr"] {
            let e = out.join(format!("eval/lambda-{l}")).join(a);
            let rows = json(&e.join("metrics.json"))["rows"]
                .as_array()
                .unwrap()
                .clone();
            assert!(!rows.is_empty(), "{}", e.display());
            assert!(rows.iter().all(|r| r["lambda"].as_f64() == Some(l)));
            check_csv(&e.join("metrics.csv"));
        }
    }
    // The behaviour ignores λ: same states and actions, rewards that differ by the power term.
    let (a, b) = (&datasets[0].support, &datasets[1].support);
    assert_eq!(a.obs, b.obs);
    assert_eq!(a.actions, b.actions);
    assert_eq!(a.power_w, b.power_w);
    assert_ne!(a.reward, b.reward);
    let sweep = check_csv(&out.join("fig2c_lambda.csv"));
    let scol = |name: &str| sweep[0].iter().position(|h| h == name).unwrap();
    let keys: Vec<(&str, &str)> = sweep[1..]
        .iter()
        .map(|r| (r[scol("algorithm")].as_str(), r[scol("lambda")].as_str()))
        .collect();
    assert_eq!(
        keys,
        [
            ("M-CTDE-CQR", "100"),
            ("M-CTDE-CQR", "1000"),
            ("CTDE-CQR", "100"),
            ("CTDE-CQR", "1000")
        ]
    );
    for r in &sweep[1..] {
        assert_eq!(r[scol("maml")], (r[0] == "M-CTDE-CQR").to_string());
        assert_eq!(r[scol("epoch")], "2", "fig2_epochs of tiny");
        assert_eq!(r[scol("n")], "2", "1 layout × 2 seeds");
        for c in ["aoi_mean", "aoi_ci95", "return_mean"] {
            r[scol(c)]
                .parse::<f64>()
                .unwrap_or_else(|_| panic!("{c} of {r:?}"));
        }
        // Power is empty only when no evaluation transmitted.
        let pn: usize = r[scol("power_dbm_n")].parse().unwrap();
        assert_eq!(
            r[scol("power_dbm_mean")].parse::<f64>().is_ok(),
            pn > 0,
            "{r:?}"
        );
    }

    // Figures.
    for f in FIGURES {
        check_png(&out.join("figures").join(format!("{f}.png")));
        check_svg(&out.join("figures").join(format!("{f}.svg")));
    }

    // report.md: a verdict per claim, and every link resolves.
    let report = std::fs::read_to_string(out.join("report.md")).unwrap();
    for claim in [
        "Meta-learning adapts faster",
        "CTDE beats independent",
        "violations",
        "Offline DQN fails",
        "Acting on CVaR",
    ] {
        assert!(report.contains(claim), "report lacks the claim {claim:?}");
    }
    // Only the three verdict words of design §5.1.
    for word in ["partly", "point estimates only", "not supported", "**seen"] {
        assert!(!report.contains(word), "report uses {word:?}");
    }
    let verdicts = report.matches("— **supported**").count()
        + report.matches("— **contradicted**").count()
        + report.matches("— **inconclusive**").count();
    assert!(verdicts >= 9, "{verdicts} verdicts in {report}");
    assert!(report.contains("### Zero-shot"), "{report}");
    assert!(
        report.contains("| M-CTDE-CQR | meta-learned θ |"),
        "{report}"
    );
    assert!(report.contains("### Power, read three ways"), "{report}");
    assert!(report.contains("### Fig. 2c: the λ sweep"), "{report}");
    assert!(report.contains("Expected trade-off"), "{report}");
    assert!(report.contains("| M-CTDE-CQR | 1000 |"), "{report}");
    assert!(
        !report.contains("λ of the test tasks themselves"),
        "the old caveat is gone"
    );
    let mut links = 0;
    for part in report.split("](").skip(1) {
        let target = &part[..part.find(')').unwrap()];
        assert!(
            out.join(target).is_file(),
            "report links a missing file {target}"
        );
        links += 1;
    }
    assert!(links >= 13, "{links} links");

    // The report rebuilt from the rows alone, into another directory: the same bytes.
    rebuild_from_rows(&out, &dir.path().join("rebuilt"));

    // A re-run reuses every job (the report's too, its inputs being the same
    // bytes): markers untouched.
    let before = stage_markers(&out);
    assert!(before.len() >= 50, "{} markers", before.len());
    assert!(
        before
            .iter()
            .any(|(p, _)| p.ends_with("eval/lambda-1000/m-ctde-cqr/seed-1/stage.json"))
    );
    let tables: Vec<Vec<u8>> = ["table1.csv", "fig2c_lambda.csv", "claims.json"]
        .iter()
        .map(|f| std::fs::read(out.join(f)).unwrap())
        .collect();
    let second = reproduce(&out);
    assert!(second.contains(": 0 stage(s) ran"), "{second}");
    assert_eq!(stage_markers(&out), before);
    // Reuse gives byte-identical outputs (the first run went on from the
    // stored rows too).
    for (f, t) in ["table1.csv", "fig2c_lambda.csv", "claims.json"]
        .iter()
        .zip(&tables)
    {
        assert_eq!(
            &std::fs::read(out.join(f)).unwrap(),
            t,
            "{f} changed on a no-op rerun"
        );
    }

    // An interrupted job (marker missing) runs again, alone: it gives the same rows, so
    // the report is reused.
    std::fs::remove_file(out.join("eval/main/m-ctde-cqr/seed-0/stage.json")).unwrap();
    let third = reproduce(&out);
    assert!(third.contains(": 1 stage(s) ran"), "{third}");
    assert!(
        third.contains("eval M-CTDE-CQR seed 0:")
            && !third.contains("eval M-CTDE-CQR seed 0: reused"),
        "{third}"
    );
    // A changed output is not reused: its marker's SHA-256 no longer matches.
    std::fs::write(out.join("table1.csv"), "edited").unwrap();
    let edited = reproduce(&out);
    assert!(edited.contains(": 1 stage(s) ran"), "{edited}");
    assert_eq!(std::fs::read(out.join("table1.csv")).unwrap(), tables[0]);

    // A λ collection whose marker is gone is collected again; its data come out the
    // same, so the evaluations on it are reused.
    std::fs::remove_file(out.join("data-lambda/lambda-100/stage.json")).unwrap();
    let fourth = reproduce(&out);
    assert!(fourth.contains(": 1 stage(s) ran"), "{fourth}");
    assert!(
        fourth.contains("collect λ = 100:") && !fourth.contains("collect λ = 100: reused"),
        "{fourth}"
    );
    assert!(
        fourth.contains("eval M-CTDE-CQR at λ = 100 seed 0: reused"),
        "{fourth}"
    );

    // An interrupted λ evaluation runs again, alone.
    std::fs::remove_file(out.join("eval/lambda-1000/ctde-cqr/seed-1/stage.json")).unwrap();
    let fifth = reproduce(&out);
    assert!(fifth.contains(": 1 stage(s) ran"), "{fifth}");
    assert!(
        fifth.contains("eval CTDE-CQR at λ = 1000 seed 1:")
            && !fifth.contains("eval CTDE-CQR at λ = 1000 seed 1: reused"),
        "{fifth}"
    );

    goes_on_elsewhere_from_committed_rows(&out, dir.path(), &tables[0]);
}

/// A run continued on another machine from the evaluation seeds' committed records:
/// `--rows-to` copies each seed's rows and marker (nothing else), and a run with
/// `--rows-from` that recomputed their inputs adopts every seed whose recorded inputs hash
/// the same (the same Table I, no evaluation run) and runs, naming why, a seed whose record
/// is damaged or was made from other inputs.
fn goes_on_elsewhere_from_committed_rows(out: &Path, tmp: &Path, table: &[u8]) {
    let rows = tmp.join("committed");
    let sixth = reproduce_with(out, &[Path::new("--rows-to"), &rows]);
    assert!(sixth.contains(": 0 stage(s) ran"), "{sixth}");
    let carried = common::tree(&rows, &|rel| rel != "records.json");
    assert!(
        carried.keys().all(|rel| rel.starts_with("eval/")
            && (rel.ends_with("/rows.json") || rel.ends_with("/stage.json"))),
        "{:?}",
        carried.keys()
    );
    // The directory names its run; another run's records are never written over.
    let names = json(&rows.join("records.json"));
    assert_eq!(names["config"], "tiny");
    let before = common::tree(&rows, &|_| true);
    let o = Command::new(env!("CARGO_BIN_EXE_mcqr-cli"))
        .args([
            "reproduce",
            "--preset",
            "tiny",
            "--seeds",
            "1",
            "--jobs",
            "2",
            "--out",
        ])
        .arg(tmp.join("another"))
        .arg("--rows-to")
        .arg(&rows)
        .output()
        .expect("runs");
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(
        !o.status.success() && e.contains("--rows-to") && e.contains("records of another run"),
        "{e}"
    );
    common::assert_same(
        &before,
        &common::tree(&rows, &|_| true),
        "another run's records",
    );
    // A directory of files that names no run is not written into either.
    let foreign = tmp.join("foreign");
    std::fs::create_dir_all(&foreign).unwrap();
    std::fs::write(foreign.join("notes.txt"), "mine").unwrap();
    let o = Command::new(env!("CARGO_BIN_EXE_mcqr-cli"))
        .args(["reproduce", "--preset", "tiny", "--jobs", "2", "--out"])
        .arg(out)
        .arg("--rows-to")
        .arg(&foreign)
        .output()
        .expect("runs");
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && e.contains("names no run"), "{e}");
    assert_eq!(std::fs::read_dir(&foreign).unwrap().count(), 1);
    let evals = json(&out.join("plan.json"))["jobs"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|j| j["spec"]["kind"] == "eval")
        .count();
    assert_eq!(carried.len(), 2 * evals, "{:?}", carried.keys());

    // Another machine, of another CPU kind (the portable kernel, as a CPU without AVX2,
    // FMA or NEON): the main collection, one meta-training seed and the report recomputed
    // from nothing (the other seeds' runs and the λ collections copied), no evaluation.
    let other = tmp.join("other");
    for (rel, bytes) in common::tree(out, &|rel| {
        (rel.starts_with("runs/") && !rel.starts_with("runs/m-i-cqr/seed-0/"))
            || rel.starts_with("data-lambda/")
    }) {
        let p = other.join(rel);
        std::fs::create_dir_all(p.parent().unwrap()).unwrap();
        std::fs::write(p, bytes).unwrap();
    }
    // A damaged record and a record of another initial checkpoint are not adopted.
    std::fs::write(rows.join("eval/main/i-cqr/seed-1/rows.json"), "[]").unwrap();
    let marker = rows.join("eval/main/m-i-cqr/seed-0/stage.json");
    let mut m: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&marker).unwrap()).unwrap();
    m["key"]["init"]["sha256"] = serde_json::json!("0".repeat(64));
    std::fs::write(&marker, serde_json::to_string(&m).unwrap()).unwrap();

    let said = reproduce_on("scalar", &other, &[Path::new("--rows-from"), &rows]);
    assert!(
        said.contains("collect train-000:") && !said.contains("collect train-000: reused"),
        "{said}"
    );
    assert!(
        said.contains("eval M-CTDE-CQR seed 0: rows adopted from the records"),
        "{said}"
    );
    assert!(
        said.contains("rows.json that differs from its recorded SHA-256; running the job"),
        "{said}"
    );
    assert!(
        said.contains("recorded other initial checkpoint (its SHA-256); running the job"),
        "{said}"
    );
    assert!(
        said.contains("eval I-CQR seed 1:") && !said.contains("eval I-CQR seed 1: reused"),
        "{said}"
    );
    assert_eq!(
        std::fs::read(other.join("table1.csv")).unwrap(),
        table,
        "the same Table I"
    );
    let ran = |label: &str| {
        said.lines()
            .any(|l| l.contains(label) && l.ends_with(" s") && !l.contains("reused"))
    };
    assert!(
        ran("eval M-I-CQR seed 0:") && ran("eval I-CQR seed 1:"),
        "{said}"
    );
    assert!(
        !ran("eval M-CTDE-CQR seed 0:") && !ran("eval RW seed 0:"),
        "{said}"
    );
}

/// Files the report renders, compared byte for byte between a run and its rebuild.
const RENDERED: [&str; 7] = [
    "table1.csv",
    "table1.md",
    "claims.json",
    "report.md",
    "fig2c_lambda.csv",
    "rows.csv",
    "evals.json",
];

/// `mcqr-cli report OUT --out REBUILT`: every table, verdict, figure and the report come
/// out byte-identical from the rows and config.toml alone, and a damaged rows file is
/// refused with the file, line and column named.
fn rebuild_from_rows(out: &Path, rebuilt: &Path) {
    let said = common::ok(&[
        "report",
        out.to_str().unwrap(),
        "--out",
        rebuilt.to_str().unwrap(),
    ]);
    assert!(said.contains("report `tiny`"), "{said}");
    for f in RENDERED {
        assert_eq!(
            std::fs::read(out.join(f)).unwrap(),
            std::fs::read(rebuilt.join(f)).unwrap_or_else(|e| panic!("{f}: {e}")),
            "{f} differs when rebuilt from the rows"
        );
    }
    for f in FIGURES {
        for ext in ["svg", "png"] {
            let name = format!("figures/{f}.{ext}");
            assert_eq!(
                std::fs::read(out.join(&name)).unwrap(),
                std::fs::read(rebuilt.join(&name)).unwrap(),
                "{name} differs when rebuilt from the rows"
            );
        }
    }
    // Every (evaluation, acting rule, task, seed, epoch) of the run is a row: tiny has 2
    // tasks × 2 seeds, curves of epochs 0..=2.
    let rows = std::fs::read_to_string(out.join("rows.csv")).unwrap();
    let main_mcq = rows
        .lines()
        .filter(|l| l.starts_with("main/m-ctde-cqr,M-CTDE-CQR,mean,"))
        .count();
    assert_eq!(main_mcq, 2 * 2 * 3, "{rows}");
    assert!(
        rows.lines()
            .any(|l| l.starts_with("main/m-ctde-cqr,M-CTDE-CQR (CVaR 0.15),cvar:0.15,")),
        "the CVaR rows carry their acting rule"
    );
    // The report in place (no --out) rewrites the same bytes.
    common::ok(&["report", rebuilt.to_str().unwrap()]);
    for f in RENDERED {
        assert_eq!(
            std::fs::read(out.join(f)).unwrap(),
            std::fs::read(rebuilt.join(f)).unwrap(),
            "{f} differs after an in-place rebuild"
        );
    }

    // Bad input, by class: each error names the file and what is wrong.
    let bad = rebuilt.parent().unwrap().join("bad");
    let reset = || {
        let _ = std::fs::remove_dir_all(&bad);
        std::fs::create_dir_all(&bad).unwrap();
        for f in ["config.toml", "rows.csv", "evals.json"] {
            std::fs::copy(rebuilt.join(f), bad.join(f)).unwrap();
        }
    };
    let b = bad.to_str().unwrap();
    let edit_rows = |f: &dyn Fn(&str) -> String| {
        reset();
        let text = std::fs::read_to_string(bad.join("rows.csv")).unwrap();
        std::fs::write(bad.join("rows.csv"), f(&text)).unwrap();
        common::err(&["report", b])
    };
    // A number that is not one: line and column named.
    let e = edit_rows(&|t| {
        let mut lines: Vec<String> = t.lines().map(str::to_string).collect();
        let mut f: Vec<String> = lines[2].split(',').map(str::to_string).collect();
        f[9] = "abc".into();
        lines[2] = f.join(",");
        lines.join("\n") + "\n"
    });
    assert!(
        e.contains("rows.csv line 3, column `mean_return`: \"abc\" is not a number"),
        "{e}"
    );
    // A row of an evaluation that evals.json does not list.
    let e = edit_rows(&|t| t.replacen("main/rw,", "main/nope,", 1));
    assert!(
        e.contains("rows.csv line 2, column `eval`") && e.contains("\"main/nope\""),
        "{e}"
    );
    // A ragged row, a wrong header, a repeated row.
    let e = edit_rows(&|t| t.replacen("\n", "\nx,y\n", 1));
    assert!(e.contains("rows.csv line 2: 2 fields; expected 19"), "{e}");
    let e = edit_rows(&|t| t.replacen("eval,algo", "evaluation,algo", 1));
    assert!(
        e.contains("rows.csv: header") && e.contains("expected eval,algo"),
        "{e}"
    );
    // A run written before the last three scores existed reads, with their defaults; one
    // without a score that has no default is refused at its header.
    let drop_last = |t: &str, n: usize| -> String {
        t.lines()
            .map(|l| {
                let f: Vec<&str> = l.split(',').collect();
                f[..f.len() - n].join(",") + "\n"
            })
            .collect()
    };
    reset();
    let text = std::fs::read_to_string(bad.join("rows.csv")).unwrap();
    std::fs::write(bad.join("rows.csv"), drop_last(&text, 3)).unwrap();
    common::ok(&["report", b]);
    let e = edit_rows(&|t| drop_last(t, 4));
    assert!(
        e.contains("rows.csv: header") && e.contains("expected eval,algo"),
        "{e}"
    );
    let e = edit_rows(&|t| {
        let second = t.lines().nth(1).unwrap();
        format!("{t}{second}\n")
    });
    assert!(
        e.contains("a second row of main/rw / RW for task 0 seed 0 epoch 0"),
        "{e}"
    );
    // Missing files and a foreign evaluations file.
    reset();
    std::fs::remove_file(bad.join("rows.csv")).unwrap();
    let e = common::err(&["report", b]);
    assert!(e.contains("reading") && e.contains("rows.csv"), "{e}");
    reset();
    std::fs::write(
        bad.join("evals.json"),
        "{\"format\": \"other\", \"version\": 1, \"evaluations\": []}",
    )
    .unwrap();
    let e = common::err(&["report", b]);
    assert!(e.contains("evals.json: format \"other\""), "{e}");
    reset();
    std::fs::remove_file(bad.join("config.toml")).unwrap();
    let e = common::err(&["report", b]);
    assert!(e.contains("config.toml"), "{e}");
    let e = common::err(&["report", bad.join("nowhere").to_str().unwrap()]);
    assert!(e.contains("not a directory"), "{e}");
}

#[test]
fn a_run_of_one_family_draws_only_its_panel_of_fig1_and_shows_it() {
    // The CTDE side alone, as `quick` runs it, without the Fig. 2 sweeps.
    let dir = tempfile::tempdir().unwrap();
    let printed = Command::new(env!("CARGO_BIN_EXE_mcqr-cli"))
        .args(["reproduce", "--preset", "tiny", "--print-config"])
        .output()
        .unwrap();
    assert!(printed.status.success());
    let mut t: toml::Table = toml::from_str(&String::from_utf8_lossy(&printed.stdout)).unwrap();
    let algos = [
        "rw",
        "det",
        "ctde-dqn",
        "ctde-cql",
        "ctde-cqr",
        "m-ctde-cqr",
    ];
    t["meta_test"].as_table_mut().unwrap().insert(
        "algorithms".into(),
        toml::Value::Array(algos.iter().map(|a| (*a).into()).collect()),
    );
    t["figures"]
        .as_table_mut()
        .unwrap()
        .insert("enabled".into(), false.into());
    let cfg = dir.path().join("ctde.toml");
    std::fs::write(&cfg, toml::to_string(&t).unwrap()).unwrap();
    let out = dir.path().join("out");
    let o = Command::new(env!("CARGO_BIN_EXE_mcqr-cli"))
        .args(["reproduce", "--jobs", "2", "--config"])
        .arg(&cfg)
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let figs = out.join("figures");
    check_png(&figs.join("fig1b_ctde.png"));
    assert!(
        !figs.join("fig1a_independent.png").exists(),
        "a panel of baselines alone is not drawn"
    );
    assert!(!figs.join("fig2a_dataset_size.png").exists());
    let report = std::fs::read_to_string(out.join("report.md")).unwrap();
    assert!(report.contains("## Figures") && report.contains("(figures/fig1b_ctde.png)"));
    assert!(!report.contains("fig1a_independent") && !report.contains("Fig. 2a"));
}
