//! MCAP datasets — round trip, determinism, and one distinct error per way a
//! file can be bad.

use std::borrow::Cow;
use std::collections::BTreeMap;
use std::io::Cursor;
use std::sync::Arc;

use uav_env::dataset::{Split, TransitionChunk, episode_seed};
use uav_env::{
    Behaviour, Dataset, DatasetError, DatasetMeta, EnvConfig, SplitSizes, TaskDistribution,
    Transitions,
};

fn tiny_cfg() -> EnvConfig {
    EnvConfig {
        episode_len: 10,
        ..EnvConfig::paper()
    }
}

fn small_dataset(seed: u64) -> Dataset {
    let cfg = tiny_cfg();
    let task = TaskDistribution::new(&cfg).sample(seed);
    Dataset::collect(
        "train-000",
        &cfg,
        &task,
        &Behaviour::EpsDet { epsilon: 0.3 },
        seed,
        SplitSizes {
            support: 45,
            query: 25,
        },
    )
    .unwrap()
}

/// Transitions whose every column holds distinct, non-trivial values.
fn synthetic(
    rows: usize,
    agents: usize,
    obs_dim: usize,
    salt: u32,
    cfg: &EnvConfig,
) -> Transitions {
    let mut t = Transitions::with_capacity(agents, obs_dim, rows);
    let na = cfg.num_actions() as u32;
    for k in 0..rows {
        let kk = k as u32 + salt;
        t.reward.push(-(kk as f32) * 1.25 - 0.001);
        t.done.push((k % 7 == 6) as u8);
        for i in 0..agents {
            let ki = kk * 31 + i as u32;
            t.actions.push(ki % na);
            t.power_w.push(ki as f32 * 1e-4);
            t.in_risk.push(ki.is_multiple_of(3) as u8);
            t.penalty.push(ki.is_multiple_of(5) as u8);
            t.served.push((ki % (cfg.devices + 1)) as i32 - 1);
            for j in 0..obs_dim {
                t.obs.push((ki * 17 + j as u32) as f32 * 0.5);
                t.next_obs.push((ki * 13 + j as u32) as f32 * 0.25 + 0.125);
            }
        }
    }
    t.validate().unwrap();
    t
}

fn kind(e: &DatasetError) -> &'static str {
    match e {
        DatasetError::Io { .. } => "io",
        DatasetError::NotMcap { .. } => "not-mcap",
        DatasetError::Truncated { .. } => "truncated",
        DatasetError::Corrupted { .. } => "corrupted",
        DatasetError::Foreign { .. } => "foreign",
        DatasetError::Version { .. } => "version",
        DatasetError::Invalid { .. } => "invalid",
    }
}

#[test]
fn write_read_round_trip_of_every_field() {
    let cfg = EnvConfig {
        uavs: 3,
        devices: 4,
        episode_len: 7,
        p_risk: 0.25,
        ..EnvConfig::paper()
    };
    let mut task = TaskDistribution::new(&cfg).sample(5);
    task.weights = Some(vec![0.1, 0.2, 0.3, 0.4]);
    let od = cfg.obs_dim();
    let settings = serde_json::json!({"episodes": 300, "lr": 1e-4, "keep": [22000, 28000]});
    let mut meta = DatasetMeta::new(
        "test-042",
        cfg.clone(),
        task,
        Behaviour::Dqn { settings },
        u64::MAX - 3,
    );
    meta.support_start = 0;
    let ds = Dataset {
        meta,
        support: synthetic(23, 3, od, 0, &cfg),
        query: synthetic(9, 3, od, 1000, &cfg),
    };
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("rt.mcap");
    ds.write(&path).unwrap();
    let back = Dataset::read(&path).unwrap();
    assert_eq!(back, ds);
    // Metadata alone, without decoding the transitions.
    let (meta, s, q) = Dataset::read_meta(&path).unwrap();
    assert_eq!((meta, s, q), (ds.meta.clone(), 23, 9));
    // In memory too, and an empty query split is allowed on read.
    assert_eq!(Dataset::from_bytes(&ds.to_bytes().unwrap()).unwrap(), ds);
    // Nothing but the file itself is left in the directory (no temp file).
    let names: Vec<_> = std::fs::read_dir(dir.path())
        .unwrap()
        .map(|e| e.unwrap().file_name())
        .collect();
    assert_eq!(names, vec![std::ffi::OsString::from("rt.mcap")]);
}

#[test]
fn collected_transitions_chain_and_end_episodes() {
    let ds = small_dataset(3);
    let t = &ds.support;
    assert_eq!((ds.support.len(), ds.query.len()), (45, 25));
    assert_eq!((ds.meta.support_start, ds.meta.query_start), (0, 45));
    for k in 0..t.len() {
        assert_eq!(t.done[k], (k % 10 == 9) as u8, "row {k}");
        if k + 1 < t.len() && t.done[k] == 0 {
            for i in 0..t.agents {
                assert_eq!(t.next_obs_of(k, i), t.obs_of(k + 1, i));
            }
        }
    }
    // The query continues the same experience stream: row 45 is step 5 of episode 4.
    assert_eq!(ds.query.done[4], 1);
    let (s, q) = ds.stats();
    assert_eq!((s.episodes, s.partial_rows), (4, 5));
    assert_eq!((q.episodes, q.partial_rows), (2, 5));
    assert!(s.mean_return < 0.0);
    // Episode seeds are distinct per episode.
    assert_ne!(episode_seed(3, 0), episode_seed(3, 1));
}

#[test]
fn same_seed_gives_identical_bytes_other_seed_differs() {
    let a = small_dataset(11).to_bytes().unwrap();
    let b = small_dataset(11).to_bytes().unwrap();
    assert_eq!(a, b);
    let c = small_dataset(12).to_bytes().unwrap();
    assert_ne!(a, c);
    // And through the file writer.
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("x.mcap");
    small_dataset(11).write(&p).unwrap();
    assert_eq!(std::fs::read(&p).unwrap(), a);
}

#[test]
fn truncated_files_are_truncated_errors() {
    let bytes = small_dataset(1).to_bytes().unwrap();
    let n = bytes.len();
    for cut in [0, 3, 8, 20, n / 3, n / 2, n - 30, n - 9, n - 1] {
        let e = Dataset::from_bytes(&bytes[..cut]).unwrap_err();
        assert_eq!(kind(&e), "truncated", "cut at {cut}/{n}: {e}");
        assert!(e.to_string().contains("truncated"), "{e}");
    }
}

#[test]
fn every_flipped_byte_is_an_error_and_inside_the_file_a_corruption() {
    let bytes = small_dataset(2).to_bytes().unwrap();
    let mut kinds = BTreeMap::new();
    // Every byte of the header, metadata and summary regions, every 3rd of the chunks.
    let n = bytes.len();
    let positions = (0..n).filter(|&p| p < 700 || p + 700 > n || p % 3 == 0);
    for pos in positions {
        let mut bad = bytes.clone();
        bad[pos] ^= 0x20;
        match Dataset::from_bytes(&bad) {
            Ok(_) => panic!("flipping byte {pos} of {} went unnoticed", bytes.len()),
            Err(e) => {
                *kinds.entry(kind(&e)).or_insert(0) += 1;
                assert_eq!(kind(&e), "corrupted", "byte {pos}: {e}");
            }
        }
    }
    assert_eq!(kinds.len(), 1, "{kinds:?}");
}

#[test]
fn a_file_from_another_tool_is_foreign_and_a_non_mcap_file_not_mcap() {
    // Not MCAP at all.
    let e = Dataset::from_bytes(b"{\"tasks\": []}\n").unwrap_err();
    assert_eq!(kind(&e), "not-mcap", "{e}");
    let e = Dataset::from_bytes(&[0u8; 4096]).unwrap_err();
    assert_eq!(kind(&e), "not-mcap", "{e}");

    // A valid MCAP file from another tool: JSON messages on a topic of its own.
    let mut cur = Cursor::new(Vec::new());
    {
        let mut w = mcap::Writer::new(&mut cur).unwrap();
        let schema = w.add_schema("Pose", "jsonschema", b"{}").unwrap();
        let ch = w
            .add_channel(schema, "/pose", "json", &BTreeMap::new())
            .unwrap();
        for k in 0..5u32 {
            w.write_to_known_channel(
                &mcap::records::MessageHeader {
                    channel_id: ch,
                    sequence: k,
                    log_time: k as u64,
                    publish_time: k as u64,
                },
                br#"{"x": 1}"#,
            )
            .unwrap();
        }
        w.finish().unwrap();
    }
    let e = Dataset::from_bytes(cur.get_ref()).unwrap_err();
    assert_eq!(kind(&e), "foreign", "{e}");
    assert!(e.to_string().contains("not an M-CQR dataset"), "{e}");

    // Our metadata but no transitions channel: still not one of ours.
    let e = Dataset::from_bytes(&rewrite(
        &small_dataset(4).to_bytes().unwrap(),
        |_| {},
        false,
    ))
    .unwrap_err();
    assert_eq!(kind(&e), "foreign", "{e}");
}

/// Copies an MCAP file record by record with the mcap crate (as another tool would),
/// letting `edit` change the metadata; drops the messages unless `keep_messages`.
fn rewrite(
    bytes: &[u8],
    edit: impl Fn(&mut mcap::records::Metadata),
    keep_messages: bool,
) -> Vec<u8> {
    let summary = mcap::Summary::read(bytes).unwrap().unwrap();
    let mut cur = Cursor::new(Vec::new());
    {
        let mut w = mcap::WriteOptions::new()
            .compression_threads(0)
            .create(&mut cur)
            .unwrap();
        for idx in &summary.metadata_indexes {
            let mut m = mcap::read::metadata(bytes, idx).unwrap();
            edit(&mut m);
            w.write_metadata(&m).unwrap();
        }
        if keep_messages {
            for msg in mcap::MessageStream::new(bytes).unwrap() {
                w.write(&msg.unwrap()).unwrap();
            }
        }
        w.finish().unwrap();
    }
    cur.into_inner()
}

#[test]
fn an_unknown_format_version_is_a_version_error() {
    let bytes = small_dataset(5).to_bytes().unwrap();
    // The copy with the version untouched still reads.
    let same = rewrite(&bytes, |_| {}, true);
    assert_eq!(Dataset::from_bytes(&same).unwrap(), small_dataset(5));
    let v2 = rewrite(
        &bytes,
        |m| {
            if m.name == uav_env::dataset::META_DATASET {
                m.metadata.insert("format_version".into(), "2".into());
            }
        },
        true,
    );
    let e = Dataset::from_bytes(&v2).unwrap_err();
    assert_eq!(kind(&e), "version", "{e}");
    assert!(e.to_string().contains("format version 2"), "{e}");
}

#[test]
fn inconsistent_contents_are_invalid() {
    let bytes = small_dataset(6).to_bytes().unwrap();
    // Metadata claims more rows than the file holds.
    let lying = rewrite(
        &bytes,
        |m| {
            if m.name == uav_env::dataset::META_DATASET {
                m.metadata.insert("support_size".into(), "46".into());
            }
        },
        true,
    );
    let e = Dataset::from_bytes(&lying).unwrap_err();
    assert_eq!(kind(&e), "invalid", "{e}");
    assert!(e.to_string().contains("support 46"), "{e}");

    // A message with a column of the wrong length.
    let summary = mcap::Summary::read(&bytes).unwrap().unwrap();
    let mut cur = Cursor::new(Vec::new());
    {
        let mut w = mcap::WriteOptions::new().create(&mut cur).unwrap();
        for idx in &summary.metadata_indexes {
            w.write_metadata(&mcap::read::metadata(&bytes, idx).unwrap())
                .unwrap();
        }
        for (k, msg) in mcap::MessageStream::new(&bytes).unwrap().enumerate() {
            let mut msg = msg.unwrap();
            if k == 1 {
                use prost::Message as _;
                let mut c = TransitionChunk::decode(&msg.data[..]).unwrap();
                assert_eq!(c.split, Split::Support as i32);
                c.reward.pop();
                msg.data = Cow::Owned(c.encode_to_vec());
                msg.channel = Arc::clone(&msg.channel);
            }
            w.write(&msg).unwrap();
        }
        w.finish().unwrap();
    }
    let e = Dataset::from_bytes(cur.get_ref()).unwrap_err();
    assert_eq!(kind(&e), "invalid", "{e}");
    assert!(e.to_string().contains("`reward`"), "{e}");
}

#[test]
fn writer_rejects_bad_data_and_leaves_no_file() {
    let mut ds = small_dataset(7);
    ds.support.actions[3] = 10_000;
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("bad.mcap");
    let e = ds.write(&p).unwrap_err();
    assert_eq!(kind(&e), "invalid", "{e}");
    assert!(e.to_string().contains("action 10000"), "{e}");
    assert!(std::fs::read_dir(dir.path()).unwrap().next().is_none());
    // A directory that does not exist: an I/O error naming the path, nothing written.
    let e = small_dataset(7)
        .write(dir.path().join("no/such/dir/x.mcap"))
        .unwrap_err();
    assert_eq!(kind(&e), "io", "{e}");
    assert!(e.to_string().contains("no/such/dir"), "{e}");
    // Bad sizes and behaviours are named.
    let cfg = tiny_cfg();
    let task = TaskDistribution::new(&cfg).sample(1);
    let e = Dataset::collect(
        "x",
        &cfg,
        &task,
        &Behaviour::Det,
        1,
        SplitSizes {
            support: 0,
            query: 5,
        },
    )
    .unwrap_err();
    assert!(e.to_string().contains("support"), "{e}");
    let e = Dataset::collect(
        "x",
        &cfg,
        &task,
        &Behaviour::Dqn {
            settings: serde_json::Value::Null,
        },
        1,
        SplitSizes::default(),
    )
    .unwrap_err();
    assert!(e.to_string().contains("dqn"), "{e}");
}

#[test]
fn behaviours_rank_det_above_random() {
    let cfg = EnvConfig::paper();
    let task = TaskDistribution::new(&cfg).sample(21);
    let sizes = SplitSizes {
        support: 1000,
        query: 1000,
    };
    let mean = |b: Behaviour| {
        let ds = Dataset::collect("t", &cfg, &task, &b, 9, sizes).unwrap();
        ds.stats().0.mean_return
    };
    let det = mean(Behaviour::Det);
    let mid = mean(Behaviour::EpsDet { epsilon: 0.5 });
    let random = mean(Behaviour::Random);
    assert!(
        det > mid && mid > random,
        "det {det}, eps-det:0.5 {mid}, random {random}"
    );
    // ε = 0 is det and ε = 1 is random, draw for draw... for det.
    let a = Dataset::collect(
        "t",
        &cfg,
        &task,
        &Behaviour::EpsDet { epsilon: 0.0 },
        9,
        sizes,
    )
    .unwrap();
    let b = Dataset::collect("t", &cfg, &task, &Behaviour::Det, 9, sizes).unwrap();
    assert_eq!(a.support, b.support);
}
