//! The reproduction as a plan of deterministic jobs. The tiny preset run job by
//! job (`mcqr-cli job`) in a seeded random order the dependencies allow gives the bytes of
//! `mcqr-cli reproduce`; a job killed mid-way and run again gives the bytes of an
//! uninterrupted one; bad input (unknown id, a plan of another version or config, a job
//! whose dependencies are not finished) is a clear error that writes nothing.

mod common;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use common::{assert_same, err, ok};

/// splitmix64: the seeded job order and kill points (a failure replays).
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^ (z >> 31)
    }
    fn below(&mut self, n: u64) -> u64 {
        self.next() % n
    }
}

fn p(path: &Path) -> &str {
    path.to_str().unwrap()
}

/// Every file under `root` but the timing records, relative path → bytes.
fn outputs(root: &Path) -> BTreeMap<String, Vec<u8>> {
    common::tree(root, &|rel| !common::is_timing_record(rel))
}

/// The plan's jobs: (id, deps).
fn jobs(plan: &Path) -> Vec<(String, Vec<String>)> {
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(plan).unwrap()).unwrap();
    v["jobs"]
        .as_array()
        .unwrap()
        .iter()
        .map(|j| {
            (
                j["id"].as_str().unwrap().to_string(),
                j["deps"]
                    .as_array()
                    .unwrap()
                    .iter()
                    .map(|d| d.as_str().unwrap().to_string())
                    .collect(),
            )
        })
        .collect()
}

/// A random order of `jobs` in which every job comes after its dependencies.
fn random_order(jobs: &[(String, Vec<String>)], rng: &mut Rng) -> Vec<String> {
    let mut done: Vec<String> = Vec::new();
    while done.len() < jobs.len() {
        let ready: Vec<&String> = jobs
            .iter()
            .filter(|(id, deps)| !done.contains(id) && deps.iter().all(|d| done.contains(d)))
            .map(|(id, _)| id)
            .collect();
        done.push(ready[rng.below(ready.len() as u64) as usize].clone());
    }
    done
}

fn job(plan: &Path, id: &str) -> String {
    ok(&["job", "--plan", p(plan), "--id", id])
}

#[test]
fn jobs_in_random_order_give_the_bytes_of_reproduce() {
    let dir = tempfile::tempdir().unwrap();
    let a = dir.path().join("reproduce");
    ok(&[
        "reproduce",
        "--preset",
        "tiny",
        "--jobs",
        "2",
        "--out",
        p(&a),
    ]);
    let want = outputs(&a);
    assert!(want.keys().any(|k| k.ends_with("seed-1/rows.json")));

    let b = dir.path().join("jobs");
    let waves = ok(&["plan", "--preset", "tiny", "--out", p(&b), "--print-waves"]);
    let plan = b.join("plan.json");
    let all = jobs(&plan);
    // The waves hold every job once, dependencies in earlier lines.
    let lines: Vec<Vec<&str>> = waves.lines().map(|l| l.split(' ').collect()).collect();
    assert_eq!(lines.iter().map(Vec::len).sum::<usize>(), all.len());
    assert_eq!(lines.last().unwrap(), &["report"]);
    for (w, line) in lines.iter().enumerate() {
        for id in line {
            let (_, deps) = all.iter().find(|(j, _)| j == id).unwrap();
            for d in deps {
                assert!(
                    lines[..w].iter().any(|l| l.contains(&d.as_str())),
                    "{id} <- {d}"
                );
            }
        }
    }
    // reproduce writes the same plan.
    assert_eq!(
        std::fs::read(&plan).unwrap(),
        std::fs::read(a.join("plan.json")).unwrap()
    );
    for (i, id) in random_order(&all, &mut Rng(13)).iter().enumerate() {
        let o = job(&plan, id);
        assert!(o.contains(&format!("job {id}: ran")), "{i}: {o}");
    }
    assert_same(&want, &outputs(&b), "job by job in random order");
    // Idempotent: a finished job is skipped.
    let o = job(&plan, "meta/m-ctde-cqr/seed-0");
    assert!(o.contains("reused (outputs finished and verified)"), "{o}");
    // A damaged output is not verified: the job runs again and restores it.
    let rows = b.join("eval/main/i-cqr/seed-1/rows.json");
    std::fs::write(&rows, b"[]").unwrap();
    assert!(job(&plan, "eval/main/i-cqr/seed-1").contains("ran"));
    assert_same(&want, &outputs(&b), "after the damaged output was rerun");
    // And reproduce over the finished jobs runs nothing.
    let o = ok(&[
        "reproduce",
        "--preset",
        "tiny",
        "--jobs",
        "2",
        "--out",
        p(&b),
    ]);
    assert!(o.contains(": 0 stage(s) ran"), "{o}");
}

/// The tiny preset with longer meta-training, so that a kill lands mid-job.
fn slow_config(dir: &Path) -> PathBuf {
    let toml = ok(&["reproduce", "--preset", "tiny", "--print-config"]).replace(
        "epochs = 2\ntasks_per_epoch",
        "epochs = 100\ntasks_per_epoch",
    );
    assert!(toml.contains("epochs = 100"), "{toml}");
    let path = dir.join("slow.toml");
    std::fs::write(&path, toml).unwrap();
    path
}

#[test]
fn a_killed_job_reruns_to_the_bytes_of_an_uninterrupted_one() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = slow_config(dir.path());
    let base = dir.path().join("base");
    ok(&["plan", "--config", p(&cfg), "--out", p(&base)]);
    let plan = base.join("plan.json");
    for (id, _) in jobs(&plan)
        .iter()
        .filter(|(id, _)| id.starts_with("collect/"))
    {
        job(&plan, id);
    }
    let id = "meta/m-ctde-cqr/seed-1";
    let copy = |name: &str| {
        let to = dir.path().join(name);
        let status = Command::new("cp")
            .arg("-a")
            .arg(&base)
            .arg(&to)
            .status()
            .unwrap();
        assert!(status.success());
        to
    };
    let want_dir = copy("want");
    let t = Instant::now();
    job(&want_dir.join("plan.json"), id);
    let took = t.elapsed().as_millis() as u64;
    let want = outputs(&want_dir.join("runs"));
    let mut rng = Rng(131);
    for round in 0..3 {
        let killed = copy(&format!("killed-{round}"));
        let ms = 30 + rng.below(took.max(60));
        let mut child = Command::new(env!("CARGO_BIN_EXE_mcqr-cli"))
            .args(["job", "--plan", p(&killed.join("plan.json")), "--id", id])
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .unwrap();
        std::thread::sleep(Duration::from_millis(ms));
        let _ = child.kill();
        let status = child.wait().unwrap();
        // The next job that needs it refuses an unfinished run, naming it.
        if !killed.join("runs/m-ctde-cqr/seed-1/stage.json").exists() {
            let e = err(&[
                "job",
                "--plan",
                p(&killed.join("plan.json")),
                "--id",
                "eval/main/m-ctde-cqr/seed-1",
            ]);
            assert!(
                e.contains(&format!("needs job {id}, which is not finished")),
                "{e}"
            );
            assert!(!killed.join("eval/main/m-ctde-cqr/seed-1").exists());
        }
        job(&killed.join("plan.json"), id);
        assert_same(
            &want,
            &outputs(&killed.join("runs")),
            &format!("round {round}: killed after {ms} ms ({status})"),
        );
    }

    // A run directory without its config.json and marker — a clear of a damaged run cut
    // short, the files it had not reached yet still there — holds no run to resume: the job
    // clears it and recomputes the run.
    let cleared = dir.path().join("cleared");
    let status = Command::new("cp")
        .arg("-a")
        .arg(&want_dir)
        .arg(&cleared)
        .status()
        .unwrap();
    assert!(status.success());
    let run = cleared.join("runs/m-ctde-cqr/seed-1");
    for f in ["config.json", "stage.json"] {
        std::fs::remove_file(run.join(f)).unwrap();
    }
    let o = job(&cleared.join("plan.json"), id);
    assert!(o.contains(&format!("job {id}: ran")), "{o}");
    assert_same(
        &want,
        &outputs(&cleared.join("runs")),
        "after a clear that was cut short",
    );
    // A file no run writes is not a run's remains: the directory is refused, naming it,
    // and nothing in it is removed.
    for f in ["config.json", "stage.json"] {
        std::fs::remove_file(run.join(f)).unwrap();
    }
    std::fs::write(run.join("notes.txt"), "mine").unwrap();
    let e = err(&["job", "--plan", p(&cleared.join("plan.json")), "--id", id]);
    assert!(
        e.contains("runs/m-ctde-cqr/seed-1") && e.contains("a new or empty directory"),
        "{e}"
    );
    assert_eq!(
        std::fs::read_to_string(run.join("notes.txt")).unwrap(),
        "mine"
    );
    assert!(run.join("last.ckpt").is_file());

    // Two processes on one job: the second waits for the first's lock, then finds the
    // job finished; the outputs are those of one uninterrupted run.
    let twice = copy("twice");
    let first = Command::new(env!("CARGO_BIN_EXE_mcqr-cli"))
        .args(["job", "--plan", p(&twice.join("plan.json")), "--id", id])
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    std::thread::sleep(Duration::from_millis(took / 3));
    let second = job(&twice.join("plan.json"), id);
    let first = first.wait_with_output().unwrap();
    assert!(first.status.success());
    let outs = [String::from_utf8_lossy(&first.stdout).into_owned(), second];
    assert_eq!(
        outs.iter().filter(|o| o.contains("reused")).count(),
        1,
        "one ran, one found it done: {outs:?}"
    );
    assert_same(
        &want,
        &outputs(&twice.join("runs")),
        "two processes on one job",
    );
}

#[test]
fn bad_plans_and_ids_are_clear_errors_that_write_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out");
    ok(&["plan", "--preset", "tiny", "--out", p(&out)]);
    let plan = out.join("plan.json");
    let before = outputs(&out);

    let e = err(&["job", "--plan", p(&plan), "--id", "collect/train-999"]);
    assert!(e.contains("--id collect/train-999: no such job"), "{e}");
    assert!(e.contains("mcqr-cli job --plan PLAN --list"), "{e}");
    let list = ok(&["job", "--plan", p(&plan), "--list"]);
    assert!(
        list.contains("collect/train-001") && list.contains("report"),
        "{list}"
    );

    // A job whose dependencies are not finished.
    let e = err(&["job", "--plan", p(&plan), "--id", "meta/m-i-cqr/seed-0"]);
    assert!(
        e.contains("needs job collect/manifest, which is not finished"),
        "{e}"
    );

    // A plan of another version, or whose config was edited.
    let text = std::fs::read_to_string(&plan).unwrap();
    let version = env!("CARGO_PKG_VERSION");
    let other = out.join("other-version.json");
    std::fs::write(
        &other,
        text.replace(
            &format!("\"crate_version\": \"{version}\""),
            "\"crate_version\": \"0.0.1\"",
        ),
    )
    .unwrap();
    let e = err(&["job", "--plan", p(&other), "--id", "collect/train-000"]);
    assert!(e.contains("written by mcqr-cli \"0.0.1\""), "{e}");
    assert!(e.contains(&format!("this is mcqr-cli {version}")), "{e}");
    let edited = out.join("edited.json");
    std::fs::write(&edited, text.replace("\"episodes\": 3", "\"episodes\": 4")).unwrap();
    let e = err(&["job", "--plan", p(&edited), "--id", "collect/train-000"]);
    assert!(e.contains("the config was edited after planning"), "{e}");
    std::fs::remove_file(&other).unwrap();
    std::fs::remove_file(&edited).unwrap();

    // Planning another config into the same directory.
    let e = err(&["plan", "--preset", "quick", "--out", p(&out)]);
    assert!(e.contains("holds the plan of another config"), "{e}");
    assert!(e.contains("--force"), "{e}");
    assert_same(&before, &outputs(&out), "after the refused commands");
    // The same config again is fine, and --force replaces.
    ok(&["plan", "--preset", "tiny", "--out", p(&out)]);
    ok(&["plan", "--preset", "quick", "--out", p(&out), "--force"]);
    assert!(
        std::fs::read_to_string(&plan)
            .unwrap()
            .contains("\"name\": \"quick\"")
    );
}
