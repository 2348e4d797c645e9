//! fault injection at tiny scale. Every long command is
//! killed with SIGKILL at seeded random points and then resumed or rerun; the result must be
//! byte-identical to an uninterrupted run. Damaged collections are refused naming the file,
//! two collects cannot write into one directory, and the temporary files a killed writer
//! leaves are removed by the next start.
//!
//! The tests are robust to timing: a process that finished before its kill is a valid case
//! too (the rerun must then be a no-op that changes nothing).

mod common;

use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::time::{Duration, Instant};

use common::{assert_same, err, ok, tree};

/// splitmix64: the tests' seeded kill points (no OS randomness: a failure replays).
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^ (z >> 31)
    }
    /// Uniform in `lo..hi`.
    fn range(&mut self, lo: u64, hi: u64) -> u64 {
        lo + self.next() % (hi - lo)
    }
}

fn spawn(args: &[String]) -> Child {
    Command::new(env!("CARGO_BIN_EXE_mcqr-cli"))
        .args(args)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .expect("the mcqr-cli binary starts")
}

/// SIGKILLs `child` (a no-op if it already exited) and reaps it.
fn kill(mut child: Child) -> ExitStatus {
    let _ = child.kill();
    child.wait().expect("reaped")
}

/// Runs `args`, killing it after `ms` milliseconds.
fn kill_after(args: &[String], ms: u64) -> ExitStatus {
    let child = spawn(args);
    std::thread::sleep(Duration::from_millis(ms));
    kill(child)
}

fn strs(args: &[String]) -> Vec<&str> {
    args.iter().map(String::as_str).collect()
}

fn s(v: &[&str]) -> Vec<String> {
    v.iter().map(|x| x.to_string()).collect()
}

fn p(path: &Path) -> String {
    path.to_str().unwrap().to_string()
}

/// Temporary files (`.NAME.tmp-PID…` or any `.tmp-`) anywhere under `root`.
fn temps(root: &Path) -> Vec<String> {
    tree(root, &|rel| rel.contains(".tmp-"))
        .into_keys()
        .collect()
}

/// A stale temporary file of a dead writer (PID 0 is never a user process).
fn plant_stale(dir: &Path, name: &str) -> PathBuf {
    std::fs::create_dir_all(dir).unwrap();
    let path = dir.join(format!(".{name}.tmp-0"));
    std::fs::write(&path, b"half a file").unwrap();
    path
}

// ---------------------------------------------------------------- collect

/// About a second of collection on a loaded 2-core machine: 8 tasks, one after another.
fn collect_args(out: &Path) -> Vec<String> {
    let mut a = s(&[
        "collect",
        "--behaviour",
        "eps-det:0.3",
        "--support",
        "40000",
        "--query",
        "40000",
        "--train-tasks",
        "4",
        "--test-tasks",
        "4",
        "--jobs",
        "1",
        "--out",
    ]);
    a.push(p(out));
    a
}

fn collection_files(rel: &str) -> bool {
    rel == "tasks.json" || rel.ends_with(".mcap")
}

#[test]
fn killed_collect_resumes_byte_identical() {
    let dir = tempfile::tempdir().unwrap();
    let full = dir.path().join("full");
    let t = Instant::now();
    ok(&strs(&collect_args(&full)));
    let took = t.elapsed().as_millis() as u64;
    let want = tree(&full, &collection_files);
    assert_eq!(want.len(), 9);

    let mut rng = Rng(15);
    for i in 0..3 {
        let out = dir.path().join(format!("killed-{i}"));
        let ms = rng.range(20, took.max(100) + 50);
        let status = kill_after(&collect_args(&out), ms);
        // Leftovers of an earlier killed writer, wherever the collection writes.
        let stale = [
            plant_stale(&out, "tasks.json"),
            plant_stale(&out.join("train"), "train-000.mcap"),
            plant_stale(&out.join("test"), "test-003.mcap"),
        ];
        let mut args = collect_args(&out);
        args.push("--resume".into());
        ok(&strs(&args));
        assert_same(
            &want,
            &tree(&out, &collection_files),
            &format!("collect killed after {ms} ms ({status})"),
        );
        for f in &stale {
            assert!(!f.exists(), "{} survived the resume", f.display());
        }
        assert_eq!(temps(&out), Vec::<String>::new(), "after {ms} ms");
    }
}

#[test]
fn racing_collects_one_writes_the_other_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out");
    let mut first = spawn(&collect_args(&out));
    // Wait for the first to hold the lock (it creates the lock file, then the splits).
    let t = Instant::now();
    while !out.join("train").is_dir() && t.elapsed() < Duration::from_secs(30) {
        std::thread::sleep(Duration::from_millis(2));
    }
    let mut refused = 0;
    for extra in [None, Some("--resume"), Some("--force")] {
        let mut args = collect_args(&out);
        args.extend(extra.map(str::to_string));
        let o = Command::new(env!("CARGO_BIN_EXE_mcqr-cli"))
            .args(&args)
            .output()
            .unwrap();
        let still_running = first.try_wait().unwrap().is_none();
        let stderr = String::from_utf8_lossy(&o.stderr);
        if still_running {
            // The first held the directory all along: the second must not have written.
            assert!(
                !o.status.success() && stderr.contains("another collect is writing into it"),
                "collect {extra:?} beside a running one: {}\n{stderr}",
                o.status
            );
            refused += 1;
        }
    }
    let status = first.wait().unwrap();
    assert!(status.success(), "the first collect: {status}");
    eprintln!("{refused} of 3 racing collects ran beside the first");
    // The result is a complete, consistent collection.
    let (m, train) = uav_env::Manifest::load_train(&out).expect("tasks.json verifies");
    assert_eq!(train.len(), 4);
    assert_eq!(m.test.len(), 4);
    uav_env::Manifest::load_test(&out, None, None).expect("test files verify");
}

// ---------------------------------------------------------------- meta-train

fn tiny_collection(out: &Path, seed: &str) {
    common::small_collection(out, seed, "2");
}

fn meta_args(data: &Path, out: &Path, epochs: usize) -> Vec<String> {
    let mut a = s(&["meta-train", "--data"]);
    a.push(p(data));
    a.extend(s(&[
        "--hidden",
        "16,16",
        "--tasks-per-epoch",
        "2",
        "--quiet",
        "--epochs",
    ]));
    a.push(epochs.to_string());
    a.push("--out".into());
    a.push(p(out));
    a
}

/// Every file of a run directory but its cost profile (CPU seconds): checkpoints, metrics,
/// config, status and the saved state, which a resumed run must leave as an uninterrupted
/// one does, and no other file.
fn run_files(rel: &str) -> bool {
    !common::is_timing_record(rel)
}

fn status_of(run: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(run.join("status.json")).unwrap()).unwrap()
}

fn lines(path: &Path) -> usize {
    std::fs::read_to_string(path).map_or(0, |t| t.lines().count())
}

#[test]
fn killed_meta_train_resumes_byte_identical_and_is_not_evaluated_meanwhile() {
    const EPOCHS: usize = 30;
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("data");
    tiny_collection(&data, "0");
    let full = dir.path().join("full");
    ok(&strs(&meta_args(&data, &full, EPOCHS)));
    assert_eq!(status_of(&full)["state"], "finished");
    let want = tree(&full, &run_files);
    let names: Vec<&str> = want.keys().map(String::as_str).collect();
    assert_eq!(
        names,
        [
            "best.ckpt",
            "config.json",
            "last.ckpt",
            "metrics.jsonl",
            "state/LATEST",
            "state/epoch-000030/nets.ckpt",
            "state/epoch-000030/optim.bin",
            "state/epoch-000030/state.json",
            "status.json",
        ]
    );

    let mut rng = Rng(1500);
    for i in 0..3 {
        let out = dir.path().join(format!("killed-{i}"));
        // Kill once `k` epochs are on disk (and the next one is under way).
        let k = rng.range(1, EPOCHS as u64 - 2) as usize;
        let child = spawn(&meta_args(&data, &out, EPOCHS));
        let t = Instant::now();
        while lines(&out.join("metrics.jsonl")) < k && t.elapsed() < Duration::from_secs(60) {
            std::thread::sleep(Duration::from_millis(1));
        }
        let status = kill(child);
        let st = status_of(&out);
        let finished = st["state"] == "finished";
        if !finished {
            assert_eq!(st["state"], "running", "killed after epoch {k}: {st}");
            // A killed run initialises no evaluation; the refusal names its state.
            let e = err(&common::eval_of_run(
                data.to_str().unwrap(),
                out.to_str().unwrap(),
                &[],
            ));
            assert!(
                e.contains("the run is running") && e.contains("status.json"),
                "eval of a killed run: {e}"
            );
        }
        let stale = [
            plant_stale(&out, "last.ckpt"),
            plant_stale(&out.join("state"), "LATEST"),
        ];
        let mut args = meta_args(&data, &out, EPOCHS);
        args.push("--resume".into());
        ok(&strs(&args));
        assert_eq!(status_of(&out)["state"], "finished");
        assert_same(
            &want,
            &tree(&out, &run_files),
            &format!("meta-train killed after epoch {k} ({status}, finished: {finished})"),
        );
        for f in &stale {
            assert!(!f.exists(), "{} survived the resume", f.display());
        }
        assert_eq!(temps(&out), Vec::<String>::new());
    }
}

// ---------------------------------------------------------------- reproduce

fn reproduce_args(out: &Path) -> Vec<String> {
    let mut a = s(&["reproduce", "--preset", "tiny", "--jobs", "1", "--out"]);
    a.push(p(out));
    a
}

/// What a rerun must reproduce exactly: every file of the run directory — the table, the
/// claims, the report and figures, every evaluation's rows, every dataset, every run's
/// checkpoints, metrics and saved state — and no other file, timing records aside.
fn reproduce_files(rel: &str) -> bool {
    !common::is_timing_record(rel)
}

#[test]
fn killed_reproduce_reruns_byte_identical_and_reuse_changes_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let full = dir.path().join("full");
    let t = Instant::now();
    ok(&strs(&reproduce_args(&full)));
    let took = t.elapsed().as_millis() as u64;
    let want = tree(&full, &reproduce_files);
    assert!(want.len() > 40, "{} files", want.len());

    // A rerun reuses every job (the report's too: its inputs are the
    // same bytes) and changes nothing.
    let o = ok(&strs(&reproduce_args(&full)));
    assert!(o.contains("0 stage(s) ran, 58 reused"), "{o}");
    assert_same(&want, &tree(&full, &reproduce_files), "no-op rerun");

    // A finished run whose checkpoint was damaged afterwards is neither reused nor
    // resumed (which would record the damaged bytes as its output): it is recomputed, to
    // the same bytes, and so is everything downstream of it.
    let ckpt = full.join("runs/m-ctde-cqr/seed-0/last.ckpt");
    let mut b = std::fs::read(&ckpt).unwrap();
    b[100] ^= 0x40;
    std::fs::write(&ckpt, b).unwrap();
    let o = ok(&strs(&reproduce_args(&full)));
    assert!(
        o.contains("last.ckpt differs from its recorded SHA-256; recomputing the run"),
        "{o}"
    );
    assert!(!o.contains("0 stage(s) ran"), "{o}");
    assert_same(
        &want,
        &tree(&full, &reproduce_files),
        "rerun after a damaged checkpoint",
    );

    let mut rng = Rng(150);
    for i in 0..8 {
        let out = dir.path().join(format!("killed-{i}"));
        let ms = rng.range(50, took.max(200));
        let status = kill_after(&reproduce_args(&out), ms);
        let stale = [
            plant_stale(&out, "table1.csv"),
            plant_stale(&out.join("eval/main/det"), "metrics.csv"),
            plant_stale(&out.join("runs/m-ctde-cqr/seed-0"), "best.ckpt"),
            plant_stale(&out.join("data/train"), "train-000.mcap"),
        ];
        ok(&strs(&reproduce_args(&out)));
        assert_same(
            &want,
            &tree(&out, &reproduce_files),
            &format!("reproduce killed after {ms} ms ({status})"),
        );
        for f in &stale {
            assert!(!f.exists(), "{} survived the rerun", f.display());
        }
        assert_eq!(temps(&out), Vec::<String>::new(), "after {ms} ms");
    }
}

// ---------------------------------------------------------------- damaged data

fn flip_middle_byte(path: &Path) {
    let mut b = std::fs::read(path).unwrap();
    let i = b.len() / 2;
    b[i] ^= 0xff;
    std::fs::write(path, b).unwrap();
}

fn swap(a: &Path, b: &Path) {
    let tmp = a.with_extension("swap");
    std::fs::rename(a, &tmp).unwrap();
    std::fs::rename(b, a).unwrap();
    std::fs::rename(&tmp, b).unwrap();
}

fn truncate(path: &Path) {
    let b = std::fs::read(path).unwrap();
    std::fs::write(path, &b[..b.len() - 100]).unwrap();
}

fn copy_dir(from: &Path, to: &Path) {
    for (rel, bytes) in tree(from, &|_| true) {
        let dst = to.join(rel);
        std::fs::create_dir_all(dst.parent().unwrap()).unwrap();
        std::fs::write(dst, bytes).unwrap();
    }
}

#[test]
fn damaged_collections_are_refused_naming_the_file() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("data");
    tiny_collection(&data, "0");
    type Fault = fn(&Path, &str);
    let faults: [(&str, Fault, &str); 3] = [
        (
            "corrupt",
            |d, split| flip_middle_byte(&d.join(format!("{split}/{split}-001.mcap"))),
            "sha256",
        ),
        (
            "swap",
            |d, split| {
                swap(
                    &d.join(format!("{split}/{split}-000.mcap")),
                    &d.join(format!("{split}/{split}-001.mcap")),
                )
            },
            "tasks.json records",
        ),
        (
            "truncate",
            |d, split| truncate(&d.join(format!("{split}/{split}-001.mcap"))),
            "size is",
        ),
    ];
    for (name, fault, says) in faults {
        for split in ["train", "test"] {
            let d = dir.path().join(format!("{name}-{split}"));
            copy_dir(&data, &d);
            fault(&d, split);
            let run = dir.path().join(format!("run-{name}-{split}"));
            let eval = [
                "eval",
                "--data",
                d.to_str().unwrap(),
                "--algo",
                "det",
                "--episodes",
                "1",
            ];
            let e = if split == "train" {
                err(&strs(&meta_args(&d, &run, 2)))
            } else {
                err(&eval)
            };
            assert!(
                e.contains(&format!("{split}/{split}-00")) && e.contains(says),
                "{name} {split}: {e}"
            );
            if split == "train" {
                assert!(!run.exists(), "{name}: meta-train wrote {}", run.display());
            }
        }
    }
}
