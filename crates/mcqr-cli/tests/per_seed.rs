//! `meta.train_tasks = "per-seed"` end to end: each seed meta-trains on its own train tasks,
//! collected once per seed and read by every learner of that seed, and a rerun from an empty
//! directory gives the same bytes.

mod common;

use std::path::Path;
use std::process::Command;

/// The tiny preset with each seed drawing its own train tasks.
fn per_seed_config(dir: &Path) -> std::path::PathBuf {
    let o = Command::new(env!("CARGO_BIN_EXE_mcqr-cli"))
        .args(["reproduce", "--preset", "tiny", "--print-config"])
        .output()
        .expect("runs");
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let text = String::from_utf8(o.stdout).unwrap();
    let text = text.replacen("[meta]\n", "[meta]\ntrain_tasks = \"per-seed\"\n", 1);
    let path = dir.join("per-seed.toml");
    std::fs::write(&path, text).unwrap();
    path
}

fn reproduce(config: &Path, out: &Path) {
    let o = Command::new(env!("CARGO_BIN_EXE_mcqr-cli"))
        .args(["reproduce", "--jobs", "2", "--config"])
        .arg(config)
        .arg("--out")
        .arg(out)
        .output()
        .expect("runs");
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
}

fn json(path: &Path) -> serde_json::Value {
    serde_json::from_slice(&std::fs::read(path).unwrap()).unwrap()
}

#[test]
fn seeds_draw_their_own_train_tasks_collected_once_and_a_rerun_gives_the_same_bytes() {
    let dir = tempfile::tempdir().unwrap();
    let config = per_seed_config(dir.path());
    let (a, b) = (dir.path().join("a"), dir.path().join("b"));
    reproduce(&config, &a);

    // The main collection holds the test tasks only; each seed has its own train tasks.
    assert_eq!(
        json(&a.join("data/tasks.json"))["train"],
        serde_json::json!([])
    );
    let tasks = |s: usize| {
        let m = json(&a.join(format!("data-seed-{s}/tasks.json")));
        assert_eq!(m["test"], serde_json::json!([]), "seed {s}");
        m["train"]
            .as_array()
            .unwrap()
            .iter()
            .map(|e| e["task"].to_string())
            .collect::<Vec<_>>()
    };
    let (t0, t1) = (tasks(0), tasks(1));
    assert_eq!(t0.len(), 2);
    assert!(
        t0.iter().all(|t| !t1.contains(t)),
        "seeds 0 and 1 share a train task"
    );

    // Every meta-training run of seed s read seed s's collection: its marker records the
    // SHA-256 of that collection's manifest.
    for s in 0..2 {
        let manifest = std::fs::read(a.join(format!("data-seed-{s}/tasks.json"))).unwrap();
        let sha = common::sha256_hex(&manifest);
        for algo in ["m-i-cql", "m-ctde-cql", "m-i-cqr", "m-ctde-cqr"] {
            let marker = json(&a.join(format!("runs/{algo}/seed-{s}/stage.json")));
            assert!(
                marker.to_string().contains(&sha),
                "runs/{algo}/seed-{s} does not record data-seed-{s}'s manifest"
            );
        }
    }
    // One collection per seed: no other train collection was made.
    let seed_dirs: Vec<String> = std::fs::read_dir(&a)
        .unwrap()
        .flatten()
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| n.starts_with("data-seed-"))
        .collect();
    assert_eq!(seed_dirs.len(), 2, "{seed_dirs:?}");

    // A rerun from an empty directory gives every byte again (timing records aside).
    reproduce(&config, &b);
    let keep = |rel: &str| !common::is_timing_record(rel) && !rel.starts_with("figures/");
    common::assert_same(
        &common::tree(&a, &keep),
        &common::tree(&b, &keep),
        "a per-seed rerun",
    );
}
