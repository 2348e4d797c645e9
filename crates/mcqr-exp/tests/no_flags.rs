//! The library speaks of its settings by name ([`mcqr_exp::setting::Setting`]), never as a
//! command line's flags: each front end says them its own way, and says advice
//! ([`mcqr_exp::setting::Advice`]) as its own command line. A source scan: no `--flag` in the
//! code of `src/` (comments and test modules aside). The one exception is the text of a
//! written report (`src/report/`), a document for its reader, which says in a backticked
//! whole command how the run is rerun (`` `mcqr-cli reproduce --config config.toml` ``).

use std::path::{Path, PathBuf};

fn sources(dir: &Path, out: &mut Vec<PathBuf>) {
    for e in std::fs::read_dir(dir).unwrap().flatten() {
        let p = e.path();
        if p.is_dir() {
            sources(&p, out);
        } else if p.extension().is_some_and(|x| x == "rs") {
            out.push(p);
        }
    }
}

/// The flags on `line`, but for those inside a backticked `mcqr-cli …` command where
/// `commands_allowed`.
fn flags_in(line: &str, commands_allowed: bool) -> Vec<String> {
    let mut found = Vec::new();
    let bytes = line.as_bytes();
    let mut i = 0;
    while let Some(k) = line[i..].find("--") {
        let at = i + k;
        i = at + 2;
        let word: String = line[at + 2..]
            .chars()
            .take_while(|c| c.is_ascii_lowercase() || *c == '-')
            .collect();
        let starts_word = word.chars().next().is_some_and(|c| c.is_ascii_lowercase());
        let after_dash = at > 0 && bytes[at - 1] == b'-';
        if !starts_word || after_dash {
            continue;
        }
        let before = &line[..at];
        let inside = commands_allowed
            && before.matches('`').count() % 2 == 1
            && before[before.rfind('`').unwrap() + 1..].starts_with("mcqr-cli ");
        if !inside {
            found.push(format!("--{word}"));
        }
    }
    found
}

#[test]
fn no_flag_is_written_in_the_library() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("src");
    let mut files = Vec::new();
    sources(&root, &mut files);
    files.sort();
    assert!(files.len() > 30, "{} files", files.len());
    let mut bad = Vec::new();
    for f in &files {
        if f.file_name().is_some_and(|n| n == "tests.rs") {
            continue;
        }
        let text = std::fs::read_to_string(f).unwrap();
        let report_text = f.strip_prefix(&root).unwrap().starts_with("report");
        for (n, line) in text.lines().enumerate() {
            if line.trim_start().starts_with("#[cfg(test)]") {
                break;
            }
            if line.trim_start().starts_with("//") {
                continue;
            }
            for flag in flags_in(line, report_text) {
                bad.push(format!(
                    "{}:{}: {flag}",
                    f.strip_prefix(&root).unwrap().display(),
                    n + 1
                ));
            }
        }
    }
    assert!(
        bad.is_empty(),
        "flags written in the library (name the setting instead):\n{}",
        bad.join("\n")
    );
}

#[test]
fn the_scan_sees_a_flag_and_lets_a_whole_command_be_only_in_report_text() {
    assert_eq!(flags_in(r#"bail!("--plan {}: bad", p)"#, true), ["--plan"]);
    let advice = r#""list them with `mcqr-cli job --plan PLAN --list`""#;
    assert_eq!(flags_in(advice, true), Vec::<String>::new());
    assert_eq!(flags_in(advice, false), ["--plan", "--list"]);
    assert_eq!(
        flags_in(r#""`mcqr-cli job` then --force""#, true),
        ["--force"]
    );
    assert_eq!(flags_in("|---|---|", false), Vec::<String>::new());
    assert_eq!(flags_in("x -= 1; --", false), Vec::<String>::new());
}
