//! Generic datasets (any environment's shape): round trip, the UAV bytes unchanged beside
//! them, each bad input refused naming its field, and generic collections.

use uav_env::dataset::{GenericBehaviour, GenericOrigin, Origin};
use uav_env::{
    Behaviour, Collection, Dataset, DatasetMeta, DatasetShape, EnvConfig, GenericManifest,
    Manifest, SplitSizes, TaskDistribution, Transitions,
};

/// Rows of a made-up env: `agents` agents, observations of `obs_dim`, a global state of
/// `state_dim`, episodes of 4 steps; every value distinct.
fn rows(n: usize, agents: usize, obs_dim: usize, state_dim: usize, salt: u32) -> Transitions {
    let mut t = Transitions::with_capacity(agents, obs_dim, n).with_state_dim(state_dim);
    for k in 0..n {
        let kk = k as u32 + salt;
        t.reward.push(kk as f32 * -0.5 + 0.25);
        t.done.push((k % 4 == 3) as u8);
        for i in 0..agents {
            t.actions.push((kk + i as u32) % 5);
            for j in 0..obs_dim {
                t.obs
                    .push((kk * 7 + (i * obs_dim + j) as u32) as f32 * 0.125);
                t.next_obs
                    .push((kk * 11 + (i * obs_dim + j) as u32) as f32 * 0.5);
            }
        }
        for j in 0..state_dim {
            t.state.push((kk * 3 + j as u32) as f32);
            t.next_state.push((kk * 5 + j as u32) as f32 - 0.75);
        }
    }
    t.validate().unwrap();
    t
}

fn origin(task: serde_json::Value) -> GenericOrigin {
    GenericOrigin {
        env: "toy.spread".into(),
        env_version: "1.2.3".into(),
        task,
        behaviour: GenericBehaviour {
            name: "random".into(),
            settings: serde_json::json!({"eps": 1.0}),
        },
        num_actions: 5,
        episode_len: Some(4),
    }
}

fn generic(name: &str, state_dim: usize, salt: u32) -> Dataset {
    let meta = DatasetMeta::with_origin(
        name,
        Origin::Generic(origin(
            serde_json::json!({"landmarks": [[0.5, -0.5]], "k": salt}),
        )),
        salt as u64,
    );
    Dataset {
        meta,
        support: rows(12, 3, 4, state_dim, salt),
        query: rows(8, 3, 4, state_dim, salt + 100),
    }
}

#[test]
fn a_generic_dataset_round_trips_with_and_without_a_state() {
    let dir = tempfile::tempdir().unwrap();
    for state_dim in [0, 6] {
        let ds = generic("train-000", state_dim, 7);
        let path = dir.path().join(format!("g{state_dim}.mcap"));
        ds.write(&path).unwrap();
        let back = Dataset::read(&path).unwrap();
        assert_eq!(back, ds);
        assert_eq!(
            back.shape(),
            DatasetShape {
                agents: 3,
                obs_dim: 4,
                state_dim,
                num_actions: 5
            }
        );
        assert!(!back.is_uav());
        assert!(!back.support.has_step_info());
        // Same data, same bytes.
        assert_eq!(ds.to_bytes().unwrap(), std::fs::read(&path).unwrap());
        // The metadata reads alone too.
        let (meta, s, q) = Dataset::read_meta(&path).unwrap();
        assert_eq!((meta, s, q), (ds.meta.clone(), 12, 8));
        // Statistics work; the UAV-only ones are empty.
        let (st, _) = back.stats();
        assert_eq!(st.episodes, 3);
        assert_eq!(st.power_dbm, None);
    }
}

#[test]
fn uav_files_keep_their_bytes_and_shape() {
    let cfg = EnvConfig {
        episode_len: 10,
        ..EnvConfig::paper()
    };
    let task = TaskDistribution::new(&cfg).sample(3);
    let sizes = SplitSizes {
        support: 30,
        query: 20,
    };
    let ds = Dataset::collect("train-000", &cfg, &task, &Behaviour::Det, 3, sizes).unwrap();
    let bytes = ds.to_bytes().unwrap();
    // Nothing of the generic layout appears in a UAV file.
    let text = String::from_utf8_lossy(&bytes);
    for key in ["generic", "state_dim", "next_state"] {
        assert!(!text.contains(key), "{key} in a UAV file");
    }
    assert_eq!(
        ds.shape(),
        DatasetShape {
            agents: cfg.uavs as usize,
            obs_dim: cfg.obs_dim(),
            state_dim: 0,
            num_actions: cfg.num_actions()
        }
    );
    assert!(ds.is_uav());
    assert_eq!(Dataset::from_bytes(&bytes).unwrap(), ds);
}

/// Every bad generic dataset, with the field its error must name.
#[test]
fn bad_generic_datasets_are_refused_naming_the_field() {
    type Case = (&'static str, &'static str, fn(&mut Dataset));
    let cases: &[Case] = &[
        ("nan reward", "reward", |d| d.support.reward[3] = f32::NAN),
        ("inf obs", "obs", |d| d.query.obs[5] = f32::INFINITY),
        ("nan next_obs", "next_obs", |d| {
            d.support.next_obs[0] = f32::NAN
        }),
        ("nan state", "state", |d| d.support.state[1] = f32::NAN),
        ("short obs", "obs", |d| {
            d.support.obs.pop();
        }),
        ("short actions", "actions", |d| {
            d.query.actions.pop();
        }),
        ("short state", "state", |d| {
            d.query.state.pop();
        }),
        ("action out of range", "num_actions", |d| {
            d.support.actions[4] = 5
        }),
        ("zero actions", "num_actions", |d| {
            if let Origin::Generic(g) = &mut d.meta.origin {
                g.num_actions = 0;
            }
        }),
        ("empty env name", "env", |d| {
            if let Origin::Generic(g) = &mut d.meta.origin {
                g.env = " ".into();
            }
        }),
        ("empty behaviour name", "behaviour.name", |d| {
            if let Origin::Generic(g) = &mut d.meta.origin {
                g.behaviour.name.clear();
            }
        }),
        ("zero episode_len", "episode_len", |d| {
            if let Origin::Generic(g) = &mut d.meta.origin {
                g.episode_len = Some(0);
            }
        }),
        ("empty query", "query split is empty", |d| {
            d.query = Transitions::new(3, 4).with_state_dim(6);
        }),
        ("zero agents", "agents", |d| {
            d.support = Transitions::new(0, 4).with_state_dim(6);
            d.query = d.support.clone();
        }),
        ("zero obs_dim", "obs_dim", |d| {
            d.support = Transitions::new(3, 0).with_state_dim(6);
            d.query = d.support.clone();
        }),
        ("agents differ between splits", "agents", |d| {
            d.query = rows(8, 2, 4, 6, 1);
        }),
    ];
    let dir = tempfile::tempdir().unwrap();
    for (what, field, spoil) in cases {
        let mut ds = generic("train-000", 6, 1);
        spoil(&mut ds);
        let path = dir.path().join("bad.mcap");
        let e = ds.write(&path).unwrap_err().to_string();
        assert!(e.contains(field), "{what}: `{field}` not named in: {e}");
        assert!(!path.exists(), "{what}: a file was left at the path");
        assert!(
            std::fs::read_dir(dir.path()).unwrap().next().is_none(),
            "{what}: a temporary file was left"
        );
    }
}

#[test]
fn a_generic_collection_loads_for_training_and_uav_readers_refuse_it() {
    let dir = tempfile::tempdir().unwrap();
    let train = [generic("train-000", 6, 1), generic("train-001", 6, 2)];
    let test = [generic("test-000", 6, 3)];
    let m = GenericManifest::write_collection(dir.path(), &train, &test, false).unwrap();
    assert_eq!(m.shape.num_actions, 5);
    assert!(dir.path().join("train/train-001.mcap").is_file());
    assert!(dir.path().join("test/test-000.mcap").is_file());
    let (c, data) = Collection::load_train(dir.path()).unwrap();
    assert_eq!(data, train.to_vec());
    assert_eq!(c.shape(), train[0].shape());
    // Collect, eval and the experiment plans read UAV collections only, and say so.
    let e = Manifest::read(dir.path()).unwrap_err().to_string();
    assert!(
        e.contains("generic collection") && e.contains("toy.spread"),
        "{e}"
    );
    // An existing collection is kept unless forced.
    let e = GenericManifest::write_collection(dir.path(), &train, &test, false)
        .unwrap_err()
        .to_string();
    assert!(e.contains("force"), "{e}");
    GenericManifest::write_collection(dir.path(), &train, &[], true).unwrap();

    // A changed file is found.
    let f = dir.path().join("train/train-000.mcap");
    let mut bytes = std::fs::read(&f).unwrap();
    let k = bytes.len() / 2;
    bytes[k] ^= 1;
    std::fs::write(&f, &bytes).unwrap();
    let e = Collection::load_train(dir.path()).unwrap_err().to_string();
    assert!(e.contains("sha256"), "{e}");
}

#[test]
fn bad_collections_are_refused_naming_the_field() {
    let dir = tempfile::tempdir().unwrap();
    let a = generic("train-000", 6, 1);
    let mut other_env = generic("train-001", 6, 2);
    if let Origin::Generic(g) = &mut other_env.meta.origin {
        g.env = "another".into();
    }
    let cases: Vec<(&str, Vec<Dataset>, &str)> = vec![
        ("no train dataset", vec![], "train"),
        ("two envs", vec![a.clone(), other_env], "`env`"),
        ("same name twice", vec![a.clone(), a.clone()], "name"),
        (
            "other shape",
            vec![a.clone(), generic("train-001", 0, 2)],
            "`shape`",
        ),
        ("bad file name", vec![generic("../x", 6, 1)], "name"),
    ];
    for (what, train, field) in cases {
        let e = GenericManifest::write_collection(dir.path(), &train, &[], false)
            .unwrap_err()
            .to_string();
        assert!(e.contains(field), "{what}: {e}");
        assert!(!dir.path().join("tasks.json").exists(), "{what}");
    }
}

/// Pooling datasets with a global state into a set made by `Transitions::new` (as the
/// multi-task learner pools its tasks) failed on the state width (0 against the data's);
/// the empty pool now takes it, and a pool with rows still refuses another width.
#[test]
fn an_empty_pool_takes_the_state_width_of_the_first_rows() {
    let (a, b) = (rows(8, 3, 4, 6, 0), rows(4, 3, 4, 6, 50));
    let mut pool = Transitions::new(3, 4);
    pool.extend_from(&a).unwrap();
    pool.extend_from(&b).unwrap();
    assert_eq!((pool.len(), pool.state_dim), (12, 6));
    pool.validate().unwrap();
    assert_eq!(pool.state_of(8), b.state_of(0));
    let err = pool.extend_from(&rows(4, 3, 4, 2, 0)).unwrap_err();
    assert!(err.to_string().contains("state_dim 2"), "{err}");
    // Without a state the pool stays state-less.
    let mut plain = Transitions::new(3, 4);
    plain.extend_from(&rows(4, 3, 4, 0, 0)).unwrap();
    assert_eq!(plain.state_dim, 0);
}
