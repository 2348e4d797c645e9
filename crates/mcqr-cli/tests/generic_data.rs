//! The CLI on a generic collection (another environment's datasets, written from Rust as
//! the Python writer writes them): `train`, `meta-train` and `dataset info` take it;
//! `collect` and `eval` say they work on the UAV network only.

use std::path::Path;
mod common;

use common::{err, ok};
use uav_env::dataset::{GenericBehaviour, GenericOrigin, Origin};
use uav_env::{Dataset, DatasetMeta, GenericManifest, Transitions};

/// A made-up env's rows: 3 agents, observations of 4, a global state of 6, 5 actions,
/// episodes of 5 steps.
fn rows(n: usize, salt: u32) -> Transitions {
    let (agents, obs_dim, state_dim) = (3, 4, 6);
    let mut t = Transitions::with_capacity(agents, obs_dim, n).with_state_dim(state_dim);
    for k in 0..n {
        let kk = k as u32 + salt;
        t.reward.push(-((kk % 7) as f32) * 0.5);
        t.done.push((k % 5 == 4) as u8);
        for i in 0..agents {
            t.actions.push((kk * 3 + i as u32) % 5);
            for j in 0..obs_dim {
                t.obs.push(((kk + j as u32) % 11) as f32 * 0.1);
                t.next_obs.push(((kk + 1 + j as u32) % 11) as f32 * 0.1);
            }
        }
        for j in 0..state_dim {
            t.state.push(((kk + j as u32) % 13) as f32 * 0.05);
            t.next_state.push(((kk + 1 + j as u32) % 13) as f32 * 0.05);
        }
    }
    t
}

fn dataset(name: &str, k: u32) -> Dataset {
    let origin = GenericOrigin {
        env: "toy.spread".into(),
        env_version: "0.1".into(),
        task: serde_json::json!({"layout": k}),
        behaviour: GenericBehaviour {
            name: "random".into(),
            settings: serde_json::Value::Null,
        },
        num_actions: 5,
        episode_len: Some(5),
    };
    Dataset {
        meta: DatasetMeta::with_origin(name, Origin::Generic(origin), k as u64),
        support: rows(40, k * 100),
        query: rows(40, k * 100 + 50),
    }
}

fn generic_collection(dir: &Path) -> String {
    let train: Vec<_> = (0..3)
        .map(|k| dataset(&format!("train-{k:03}"), k))
        .collect();
    let test = vec![dataset("test-000", 9)];
    GenericManifest::write_collection(dir, &train, &test, false).unwrap();
    dir.display().to_string()
}

#[test]
fn train_meta_train_and_info_take_a_generic_collection() {
    let tmp = tempfile::tempdir().unwrap();
    let data = generic_collection(&tmp.path().join("data"));

    let out = tmp.path().join("train-run");
    ok(&[
        "train",
        "--data",
        &data,
        "--algo",
        "ctde-cqr",
        "--epochs",
        "2",
        "--batch-size",
        "16",
        "--hidden",
        "16,16",
        "--quiet",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(out.join("last.ckpt").is_file());

    let out = tmp.path().join("meta-run");
    ok(&[
        "meta-train",
        "--data",
        &data,
        "--algo",
        "m-ctde-cqr",
        "--mode",
        "fd-hvp",
        "--epochs",
        "2",
        "--tasks-per-epoch",
        "2",
        "--inner-steps",
        "1",
        "--batch-size",
        "16",
        "--hidden",
        "16,16",
        "--quiet",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(out.join("last.ckpt").is_file());

    let file = format!("{data}/train/train-001.mcap");
    let text = ok(&["dataset", "info", &file]);
    assert!(text.contains("toy.spread 0.1 (generic)"), "{text}");
    assert!(
        text.contains("3 agents × obs_dim 4, global state of 6, 5 actions"),
        "{text}"
    );
    assert!(text.contains("UAV-only"), "{text}");
    let json = ok(&["dataset", "info", "--json", &file]);
    let v: serde_json::Value = serde_json::from_str(&json).unwrap();
    assert_eq!(v["shape"]["state_dim"], 6);
    assert_eq!(v["meta"]["env"], "toy.spread");
    assert!(v["support"]["uav_only"].is_string());
    assert!(v["support"].get("power_dbm").is_none());
}

#[test]
fn collect_and_eval_say_they_take_uav_collections_only() {
    let tmp = tempfile::tempdir().unwrap();
    let data = generic_collection(&tmp.path().join("data"));
    let e = err(&["eval", "--data", &data, "--algo", "det", "--episodes", "1"]);
    assert!(e.contains("generic collection") && e.contains("UAV"), "{e}");
    let e = err(&[
        "collect",
        "--tasks-file",
        &format!("{data}/tasks.json"),
        "--out",
        tmp.path().join("out").to_str().unwrap(),
    ]);
    assert!(e.contains("generic collection") && e.contains("UAV"), "{e}");
}
