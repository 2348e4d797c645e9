//! `mcqr-cli compare`: the difference-in-differences of meta − plain between runs on shared
//! cells, with Benjamini–Hochberg and an omnibus test; the committed comparisons are what the
//! command prints from the committed rows.

use std::path::Path;
use std::process::Command;

fn cli(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_mcqr-cli"))
        .args(args)
        .current_dir(Path::new(env!("CARGO_MANIFEST_DIR")).join("../.."))
        .output()
        .expect("runs")
}

#[test]
fn committed_comparisons_are_what_the_rows_give() {
    for (base, others, file) in [
        (
            "docs/results/medium",
            vec!["docs/results/medium-authors"],
            "docs/results/did-medium-profiles.md",
        ),
        (
            "docs/results/ablation-authors/default",
            [
                "data-window-final",
                "fading-rayleigh",
                "finetune-optimiser-per-minibatch",
                "finetune-rows-support",
                "finetune-target-independent",
                "outer-loss-initial",
                "profile-authors",
            ]
            .iter()
            .map(|c| {
                Box::leak(format!("docs/results/ablation-authors/{c}").into_boxed_str()) as &str
            })
            .collect(),
            "docs/results/ablation-authors/did.md",
        ),
    ] {
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join("did.md");
        let mut args = vec!["compare", base];
        args.extend(others.iter().copied());
        args.extend(["--out", out.to_str().unwrap()]);
        let o = cli(&args);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
        assert_eq!(
            std::fs::read_to_string(&out).unwrap(),
            std::fs::read_to_string(root.join(file)).unwrap(),
            "{file} is not what `mcqr-cli compare` prints from the committed rows"
        );
        assert_eq!(
            std::fs::read(out.with_extension("json")).unwrap(),
            std::fs::read(root.join(file).with_extension("json")).unwrap(),
        );
    }
    // The medium comparison has intervals (3 seeds), BH q-values and an omnibus p-value.
    let t = std::fs::read_to_string(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../../docs/results/did-medium-profiles.md"),
    )
    .unwrap();
    assert!(
        t.contains(" ± ") && t.contains("q (BH)") && t.contains("Omnibus"),
        "{t}"
    );
}

#[test]
fn bad_input_names_what_is_wrong() {
    let o = cli(&["compare", "docs/results/medium"]);
    assert!(!o.status.success());
    let o = cli(&["compare", "docs/results/medium", "/nonexistent/run"]);
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(
        !o.status.success() && e.contains("/nonexistent/run") && e.contains("not a directory"),
        "{e}"
    );
    // An --out file holding something else is not written over without --force.
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("did.md");
    std::fs::write(&out, "mine").unwrap();
    let args = [
        "compare",
        "docs/results/medium",
        "docs/results/medium-authors",
        "--out",
        out.to_str().unwrap(),
    ];
    let o = cli(&args);
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && e.contains("--force"), "{e}");
    assert_eq!(std::fs::read_to_string(&out).unwrap(), "mine");
    let mut forced = args.to_vec();
    forced.push("--force");
    assert!(cli(&forced).status.success());
    assert!(
        cli(&args).status.success(),
        "the same bytes again need no --force"
    );
    let o = cli(&[
        "compare",
        "docs/results/medium",
        dir.path().to_str().unwrap(),
    ]);
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && e.contains("config.toml"), "{e}");
}
