//! Helpers shared by the CLI integration tests: run the built `mcqr-cli` binary.

#![allow(dead_code)] // each test binary uses its own subset

use std::process::{Command, Output};

/// Runs `mcqr-cli` with `args`.
pub fn cli(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_mcqr-cli"))
        .args(args)
        .output()
        .expect("the mcqr-cli binary runs")
}

/// Runs `mcqr-cli`, asserts success, returns stdout.
pub fn ok(args: &[&str]) -> String {
    let out = cli(args);
    assert!(
        out.status.success(),
        "mcqr-cli {args:?} failed:\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8(out.stdout).unwrap()
}

/// Runs `mcqr-cli`, asserts failure, returns stderr.
pub fn err(args: &[&str]) -> String {
    let out = cli(args);
    assert!(!out.status.success(), "mcqr-cli {args:?} should fail");
    String::from_utf8(out.stderr).unwrap()
}

/// `eval` of M-CTDE-CQR on `data` initialised from the run in `init`, one episode and no
/// fine-tuning (the cheapest evaluation that reads a run), then `extra`.
pub fn eval_of_run<'a>(data: &'a str, init: &'a str, extra: &[&'a str]) -> Vec<&'a str> {
    let mut a = vec![
        "eval",
        "--data",
        data,
        "--algo",
        "m-ctde-cqr",
        "--init",
        init,
        "--episodes",
        "1",
        "--finetune-epochs",
        "0",
    ];
    a.extend_from_slice(extra);
    a
}

/// A small `eps-det:0.3` collection (200 + 200 rows per task, 2 train tasks, `test`
/// test tasks, one thread) into `out`.
pub fn small_collection(out: &std::path::Path, seed: &str, test: &str) {
    ok(&[
        "collect",
        "--behaviour",
        "eps-det:0.3",
        "--support",
        "200",
        "--query",
        "200",
        "--train-tasks",
        "2",
        "--test-tasks",
        test,
        "--seed",
        seed,
        "--jobs",
        "1",
        "--out",
        out.to_str().unwrap(),
    ]);
}

/// A file whose bytes may differ between two runs of the same work: what records how long
/// something took (a stage's marker `stage.json` with its seconds, a job's cost profile:
/// `profile.json`, `profile/*.json`) and the (empty) job locks. Every other output of a
/// run is compared byte for byte.
pub fn is_timing_record(rel: &str) -> bool {
    let mut parts = rel.rsplit('/');
    let name = parts.next().unwrap_or(rel);
    name == "stage.json"
        || name == "profile.json"
        || name.ends_with(".lock")
        || parts.any(|dir| dir == "profile")
}

/// Asserts two trees hold the same files with the same bytes, naming the first that
/// differs.
pub fn assert_same(
    want: &std::collections::BTreeMap<String, Vec<u8>>,
    got: &std::collections::BTreeMap<String, Vec<u8>>,
    what: &str,
) {
    let names =
        |t: &std::collections::BTreeMap<String, Vec<u8>>| t.keys().cloned().collect::<Vec<_>>();
    assert_eq!(names(want), names(got), "{what}: the same files");
    for (k, v) in want {
        assert!(v == &got[k], "{what}: {k} differs");
    }
}

/// Every file under `root` whose path relative to it passes `keep`, with its bytes, by
/// relative path.
pub fn tree(
    root: &std::path::Path,
    keep: &dyn Fn(&str) -> bool,
) -> std::collections::BTreeMap<String, Vec<u8>> {
    let mut found = std::collections::BTreeMap::new();
    let mut stack = vec![root.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap().flatten() {
            let path = e.path();
            if path.is_dir() {
                stack.push(path);
                continue;
            }
            let rel = path
                .strip_prefix(root)
                .unwrap()
                .to_string_lossy()
                .into_owned();
            if keep(&rel) {
                found.insert(rel, std::fs::read(&path).unwrap());
            }
        }
    }
    found
}

/// The SHA-256 of `bytes`, lower-case hex.
pub fn sha256_hex(bytes: &[u8]) -> String {
    use sha2::{Digest, Sha256};
    Sha256::digest(bytes)
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect()
}

/// Checks the files under `root` that pass `keep` against the `sha256sum` listing at
/// `record` (a path relative to the workspace root; lines starting with `#` are comments,
/// the first being `command`, the command that produced `root`): the same set of files,
/// each with its recorded hash. With `MCQR_RECORD_HASHES=1` the listing is written instead.
///
/// # Panics
/// Naming every file that is missing, extra or different.
pub fn check_recorded_hashes(
    root: &std::path::Path,
    keep: &dyn Fn(&str) -> bool,
    record: &str,
    command: &str,
) {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../..")
        .join(record);
    let got: std::collections::BTreeMap<String, String> = tree(root, keep)
        .into_iter()
        .map(|(rel, bytes)| (rel, sha256_hex(&bytes)))
        .collect();
    if std::env::var("MCQR_RECORD_HASHES").as_deref() == Ok("1") {
        let mut text = format!(
            "# {command}\n# to check a machine: run the command above, then, inside OUT, `sha256sum --quiet -c` this file (timing records, lock files and figures, whose text depends on the system font, are not listed)\n"
        );
        for (rel, hash) in &got {
            text.push_str(&format!("{hash}  {rel}\n"));
        }
        std::fs::write(&path, text).unwrap();
        eprintln!("recorded {} hashes in {record}", got.len());
        return;
    }
    let text = std::fs::read_to_string(&path)
        .unwrap_or_else(|e| panic!("{record}: {e} (record it with MCQR_RECORD_HASHES=1)"));
    let want: std::collections::BTreeMap<String, String> = text
        .lines()
        .filter(|l| !l.starts_with('#') && !l.trim().is_empty())
        .map(|l| {
            let (hash, rel) = l.split_once("  ").expect("`HASH  PATH` lines");
            (rel.to_owned(), hash.to_owned())
        })
        .collect();
    let mut problems = Vec::new();
    for (rel, hash) in &want {
        match got.get(rel) {
            None => problems.push(format!("missing: {rel}")),
            Some(h) if h != hash => problems.push(format!("differs: {rel}")),
            Some(_) => {}
        }
    }
    for rel in got.keys().filter(|r| !want.contains_key(*r)) {
        problems.push(format!("not recorded: {rel}"));
    }
    assert!(
        problems.is_empty(),
        "{} of {} outputs do not match {record} (same config and seed must give the same bytes on every machine):\n{}",
        problems.len(),
        want.len(),
        problems.join("\n")
    );
}
