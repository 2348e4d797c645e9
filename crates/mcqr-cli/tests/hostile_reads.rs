//! Files that are not what they claim: every read of a user's config, task or plan file
//! opens only a regular file, reads a bounded size, refuses a JSON document that is not an
//! object, and quotes at most a short excerpt — each case a clear error within seconds
//! (never a hang on a FIFO or `/dev/zero`, never a panic).

use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

/// Runs `mcqr-cli args`, killing it after 20 s: (status success, stderr).
fn run(args: &[&str]) -> (bool, String) {
    run_with(args, &[])
}

/// [`run`] with the environment variables `env` set.
fn run_with(args: &[&str], env: &[(&str, &str)]) -> (bool, String) {
    let mut child = Command::new(env!("CARGO_BIN_EXE_mcqr-cli"))
        .args(args)
        .envs(env.iter().copied())
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let t = Instant::now();
    while child.try_wait().unwrap().is_none() {
        if t.elapsed() > Duration::from_secs(20) {
            child.kill().unwrap();
            panic!("{args:?} hung (killed after 20 s)");
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    let out = child.wait_with_output().unwrap();
    (
        out.status.success(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

#[test]
fn bad_files_are_clear_errors_not_hangs() {
    let dir = tempfile::tempdir().unwrap();
    let d = |f: &str| dir.path().join(f).display().to_string();
    let fifo = d("fifo");
    let have_fifo = Command::new("mkfifo")
        .arg(&fifo)
        .status()
        .is_ok_and(|s| s.success());
    std::fs::write(d("array.json"), "[5]").unwrap();
    std::fs::write(d("number.json"), "7").unwrap();
    std::fs::write(
        d("long.toml"),
        format!("a = \"{}\"\n", "x".repeat(2_000_000)),
    )
    .unwrap();
    std::fs::write(d("binary.toml"), [0xffu8, 0xfe, 0x00]).unwrap();
    let out = d("out");
    let mut cases: Vec<(Vec<String>, &str)> = Vec::new();
    let mut case = |args: &[&str], want: &'static str| {
        cases.push((args.iter().map(|s| s.to_string()).collect(), want));
    };
    for dev in ["/dev/zero", "/dev/null"] {
        case(
            &["reproduce", "--config", dev, "--print-config"],
            "a device",
        );
        case(
            &["collect", "--config", dev, "--out", &out, "--dry-run"],
            "a device",
        );
        case(
            &["collect", "--tasks-file", dev, "--out", &out, "--dry-run"],
            "a device",
        );
        case(&["job", "--plan", dev, "--list"], "a device");
    }
    let dirpath = dir.path().display().to_string();
    case(
        &["reproduce", "--config", &dirpath, "--print-config"],
        "a directory",
    );
    case(
        &[
            "collect",
            "--config",
            &d("array.json"),
            "--out",
            &out,
            "--dry-run",
        ],
        "not an array",
    );
    case(
        &[
            "collect",
            "--config",
            &d("number.json"),
            "--out",
            &out,
            "--dry-run",
        ],
        "not a number",
    );
    case(
        &[
            "collect",
            "--tasks-file",
            &d("array.json"),
            "--out",
            &out,
            "--dry-run",
        ],
        "array",
    );
    case(
        &["reproduce", "--config", &d("long.toml"), "--print-config"],
        "cut at",
    );
    case(
        &["reproduce", "--config", &d("binary.toml"), "--print-config"],
        "not UTF-8",
    );
    if have_fifo {
        case(
            &["reproduce", "--config", &fifo, "--print-config"],
            "a FIFO",
        );
        case(
            &["collect", "--tasks-file", &fifo, "--out", &out, "--dry-run"],
            "a FIFO",
        );
        case(&["job", "--plan", &fifo, "--list"], "a FIFO");
    }
    let n = cases.len();
    for (args, want) in cases {
        let a: Vec<&str> = args.iter().map(String::as_str).collect();
        let (ok, stderr) = run(&a);
        assert!(!ok, "{a:?} accepted");
        assert!(!stderr.contains("panicked"), "{a:?}: {stderr}");
        assert!(stderr.contains(want), "{a:?}: wanted {want:?} in: {stderr}");
        assert!(
            stderr.len() < 2_000,
            "{a:?}: a {}-byte message",
            stderr.len()
        );
    }
    assert!(
        !std::path::Path::new(&out).exists(),
        "a refused command wrote its output"
    );
    eprintln!("hostile reads: {n} cases, each a clear error");
}

/// A committed run's `config.toml`, `evals.json` and `rows.csv` (those `report` reads).
const RUN: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/../../docs/results/quick-authors"
);

/// `report DIR` reads `config.toml`, `evals.json` and `rows.csv` of DIR, and the font of
/// `MCQR_FONT`, through the bounded reader: a FIFO or a link to `/dev/zero` in their place
/// is a clear error naming the file within seconds (never a hang, never "out of memory");
/// a `MCQR_FONT` that is not a regular file is said, and the report is drawn with the
/// system fonts.
#[test]
fn report_files_and_the_font_are_clear_errors_not_hangs() {
    let tmp = tempfile::tempdir().unwrap();
    let fifo = tmp.path().join("fifo");
    if !Command::new("mkfifo")
        .arg(&fifo)
        .status()
        .is_ok_and(|s| s.success())
    {
        eprintln!("no mkfifo: skipped");
        return;
    }
    let mut n = 0;
    for (k, (file, target, want)) in [
        ("rows.csv", fifo.as_path(), "a FIFO"),
        ("rows.csv", Path::new("/dev/zero"), "a device"),
        ("evals.json", fifo.as_path(), "a FIFO"),
        ("evals.json", Path::new("/dev/zero"), "a device"),
        ("config.toml", Path::new("/dev/zero"), "a device"),
        ("config.toml", fifo.as_path(), "a FIFO"),
    ]
    .into_iter()
    .enumerate()
    {
        let dir = tmp.path().join(format!("run-{k}"));
        std::fs::create_dir(&dir).unwrap();
        for f in ["config.toml", "evals.json", "rows.csv"] {
            if f != file {
                std::fs::copy(Path::new(RUN).join(f), dir.join(f)).unwrap();
            }
        }
        std::os::unix::fs::symlink(target, dir.join(file)).unwrap();
        let out = tmp.path().join(format!("out-{k}"));
        let (d, o) = (dir.display().to_string(), out.display().to_string());
        let (ok, stderr) = run(&["report", &d, "--out", &o]);
        assert!(!ok, "report with {file} → {} accepted", target.display());
        assert!(!stderr.contains("panicked"), "{stderr}");
        assert!(
            stderr.contains(want) && stderr.contains(file),
            "{file} → {}: wanted {want:?} naming {file} in: {stderr}",
            target.display()
        );
        assert!(stderr.len() < 2_000, "a {}-byte message", stderr.len());
        assert!(
            !out.join("report.md").exists(),
            "a refused report was written"
        );
        n += 1;
    }
    // MCQR_FONT naming a FIFO, a device or a directory: said, then the system fonts.
    let dir = tmp.path().join("run-font");
    std::fs::create_dir(&dir).unwrap();
    for f in ["config.toml", "evals.json", "rows.csv"] {
        std::fs::copy(Path::new(RUN).join(f), dir.join(f)).unwrap();
    }
    let d = dir.display().to_string();
    let tmp_dir = tmp.path().display().to_string();
    for (k, (font, want)) in [
        (fifo.display().to_string(), "a FIFO"),
        ("/dev/zero".to_string(), "a device"),
        (tmp_dir, "a directory"),
    ]
    .into_iter()
    .enumerate()
    {
        let o = tmp
            .path()
            .join(format!("out-font-{k}"))
            .display()
            .to_string();
        let (ok, stderr) = run_with(&["report", &d, "--out", &o], &[("MCQR_FONT", &font)]);
        assert!(ok, "MCQR_FONT={font}: report failed: {stderr}");
        assert!(
            stderr.contains(&format!("MCQR_FONT={font}")) && stderr.contains(want),
            "MCQR_FONT={font}: wanted a warning naming it and {want:?} in: {stderr}"
        );
        assert!(Path::new(&o).join("report.md").is_file());
        n += 1;
    }
    eprintln!("hostile report reads: {n} cases, each a clear error or a said fallback");
}
