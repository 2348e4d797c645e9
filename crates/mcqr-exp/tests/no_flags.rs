//! The library speaks of its settings by name ([`mcqr_exp::setting::Setting`]), never as a
//! command line's flags: each front end says them its own way. A source scan: no `--flag` in
//! the code of `src/` (comments and test modules aside), except inside a backticked whole
//! command given as advice (`` `mcqr-cli job --plan PLAN --list` ``).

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

/// The flags on `line` outside a backticked `mcqr-cli …` command.
fn flags_in(line: &str) -> Vec<String> {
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
        let inside = before.matches('`').count() % 2 == 1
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
        for (n, line) in text.lines().enumerate() {
            if line.trim_start().starts_with("#[cfg(test)]") {
                break;
            }
            if line.trim_start().starts_with("//") {
                continue;
            }
            for flag in flags_in(line) {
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
fn the_scan_sees_a_flag_and_lets_a_whole_command_be() {
    assert_eq!(flags_in(r#"bail!("--plan {}: bad", p)"#), ["--plan"]);
    assert_eq!(
        flags_in(r#""list them with `mcqr-cli job --plan PLAN --list`""#),
        Vec::<String>::new()
    );
    assert_eq!(flags_in(r#""`mcqr-cli job` then --force""#), ["--force"]);
    assert_eq!(flags_in("|---|---|"), Vec::<String>::new());
    assert_eq!(flags_in("x -= 1; --"), Vec::<String>::new());
}
