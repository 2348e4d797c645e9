//! Every run from a config file. `reproduce --print-config` shows the paper's
//! experiment as the default, `--config` drives the stages, and a bad file is one clear
//! error naming the key, before anything is written.

mod common;

use common::{err, ok};

#[test]
fn quick_prints_the_papers_experiment() {
    let t = ok(&["reproduce", "--preset", "quick", "--print-config"]);
    assert!(t.contains("behaviour = \"dqn\""), "{t}");
    assert!(t.contains("convention = \"paper\""), "{t}");
    assert!(t.contains("alpha = 1.0"), "{t}");
    assert!(t.contains("budget = \"whole-set\""), "{t}");
    assert!(t.contains("td_loss = \"squared\""), "{t}");
    // The default preset is quick.
    assert_eq!(ok(&["reproduce", "--print-config"]), t);
    // Every preset prints and reads back.
    for p in ["tiny", "medium", "paper"] {
        let t = ok(&["reproduce", "--preset", p, "--print-config"]);
        assert!(t.contains(&format!("name = \"{p}\"")), "{t}");
    }
}

/// Every flag is checked before `--print-config` prints.
#[test]
fn print_config_checks_the_other_flags_first() {
    let e = err(&[
        "reproduce",
        "--preset",
        "tiny",
        "--jobs",
        "0",
        "--print-config",
    ]);
    assert!(e.contains("'--jobs <N>': 0 is not in 1..=1024"), "{e}");
    // `--jobs` is one flag with one check in every command that takes it.
    for command in [
        &["collect", "--out", "x"][..],
        &["eval", "--algo", "det", "--data", "x"],
        &["reproduce"],
        &["ablation"],
    ] {
        for (v, says) in [
            ("0", "0 is not in 1..=1024"),
            ("1025", "1025 is not in 1..=1024"),
        ] {
            let e = err(&[command, &["--jobs", v]].concat());
            assert!(
                e.contains(&format!("'--jobs <N>': {says}")),
                "{command:?}: {e}"
            );
        }
    }
    let e = err(&[
        "reproduce",
        "--preset",
        "tiny",
        "--rows-from",
        "/nonexistent/records",
        "--print-config",
    ]);
    assert!(e.contains("--rows-from"), "{e}");
}

#[test]
fn bad_config_files_name_the_key_and_write_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let tiny = ok(&["reproduce", "--preset", "tiny", "--print-config"]);
    let out = dir.path().join("out");
    let cases: [(&str, String, &[&str]); 9] = [
        ("malformed", "name = [".to_string(), &["TOML", "parse"]),
        (
            "unknown key",
            tiny.replace("[meta]\n", "[meta]\nepoch = 3\n"),
            &["unknown field `epoch`", "epochs"],
        ),
        (
            "wrong type",
            tiny.replace("episodes = 3", "episodes = \"three\""),
            &["episodes"],
        ),
        (
            "out of range",
            tiny.replace("train_tasks = 2", "train_tasks = 0"),
            &["data.train_tasks", "1..="],
        ),
        (
            "unknown convention",
            tiny.replace("convention = \"paper\"", "convention = \"mine\""),
            &["mine", "paper", "dabney", "authors"],
        ),
        (
            "unknown behaviour",
            tiny.replace("behaviour = \"eps-det:0.3\"", "behaviour = \"greedy\""),
            &["data.behaviour", "dqn"],
        ),
        (
            "a window without DQN data (no effect)",
            tiny.replace("window = \"authors\"", "window = \"final\""),
            &["data.window", "no effect", "dqn"],
        ),
        (
            "a Fig. 2a size beyond the dataset (no effect)",
            tiny.replacen("sizes = [", "sizes = [1000000, ", 1),
            &["figures.sizes[0] = 1000000", "below the dataset"],
        ),
        (
            "an unknown algorithm",
            tiny.replace(
                "[meta_test]\n",
                "[meta_test]\nalgorithms = [\"m-ctde-cqr\", \"q-learning\"]\n",
            ),
            &["meta_test.algorithms[1]", "m-ctde-cqr"],
        ),
    ];
    for (what, text, needles) in cases {
        let f = dir.path().join("bad.toml");
        std::fs::write(&f, &text).unwrap();
        let e = err(&[
            "reproduce",
            "--config",
            f.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ]);
        assert!(
            needles.iter().any(|n| e.contains(n)) && e.contains("bad.toml"),
            "{what}: {e}"
        );
        assert!(!e.contains("panicked"), "{what}: {e}");
        assert!(
            !out.exists(),
            "{what}: a bad config wrote {}",
            out.display()
        );
    }
    let e = err(&["reproduce", "--preset", "tiny", "--config", "x.toml"]);
    assert!(e.contains("cannot be used with"), "{e}");
}

/// A negative number after a flag is its value (`--lr -1`, not "unexpected argument '-1'"),
/// so the flag's own range check names it — on every subcommand.
#[test]
fn negative_numbers_are_values_and_get_the_range_error() {
    for args in [
        vec![
            "reproduce",
            "--preset",
            "tiny",
            "--seeds",
            "-2",
            "--print-config",
        ],
        vec!["plan", "--preset", "tiny", "--seeds", "-1"],
    ] {
        let out = std::process::Command::new(env!("CARGO_BIN_EXE_mcqr-cli"))
            .args(&args)
            .output()
            .unwrap();
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "{args:?} accepted a negative count");
        assert!(
            !stderr.contains("unexpected argument"),
            "{args:?}: the number was taken for a flag: {stderr}"
        );
        assert!(stderr.contains("seeds"), "{args:?}: {stderr}");
    }
}
