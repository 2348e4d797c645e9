//! The collection manifest `DIR/tasks.json`: what a collection holds (settings, every
//! task and its dataset file with the file's SHA-256 and size), written last, atomically,
//! with `complete: true`, so that its presence means a finished collection and every
//! reader can check it is reading the files that were collected.
//!
//! # Layout (format `mcqr-tasks`, version 2)
//!
//! ```text
//! DIR/tasks.json          the Manifest (this module), written last
//! DIR/train/train-NNN.mcap  one dataset per train task (design §3)
//! DIR/test/test-NNN.mcap    one dataset per test task
//! ```
//!
//! Version 2 adds, per entry, `sha256` (lower-case hex) and `bytes`, and at the top level
//! `collection_penalty` (when the data's rewards were computed under another penalty than
//! the config's, design §3) and `complete` (last key). Version 1 manifests (no checksums)
//! are refused with a message saying so.
//!
//! Readers go through [`Manifest::read`] and [`Manifest::verify`] (or the loaders
//! [`Manifest::load_train`] / [`Manifest::load_test`], which verify what they load): a
//! file changed, swapped, truncated or replaced since the collection is an error naming
//! the file and what differs.

use std::io::Read;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};

use crate::config::EnvConfig;
use crate::dataset::{Behaviour, Dataset, DatasetMeta, SplitSizes};
use crate::error::{Error, Result};
use crate::protocol::salt;
use crate::rng::{EnvRng, splitmix64};
use crate::task::{Task, TaskDistribution};
use crate::transitions::Transitions;

/// File name of the manifest inside a collection directory.
pub const MANIFEST_FILE: &str = "tasks.json";
/// `format` of a manifest.
pub const MANIFEST_FORMAT: &str = "mcqr-tasks";
/// `version` this build writes and reads.
pub const MANIFEST_VERSION: u32 = 2;

/// The largest `tasks.json` read (256 MiB): one entry is ≈ 0.7 KB, so the paper's
/// 110 tasks take ≈ 80 KB and `collect`'s limit of 100,000 tasks ≈ 70 MB.
pub const MAX_MANIFEST_BYTES: u64 = 256 << 20;

/// The largest file whose SHA-256 is taken (16 GiB, streamed, never held in memory): the
/// outputs a manifest or a job's marker records are datasets (at most
/// [`crate::dataset::MAX_DATASET_BYTES`]), checkpoints (read up to 16 GiB) and rows files.
pub const MAX_HASHED_BYTES: u64 = 16 << 30;

/// One task of a collection and its dataset file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ManifestEntry {
    /// Dataset name, e.g. `train-003`.
    pub name: String,
    /// File, relative to the collection directory (`train/train-003.mcap`).
    pub file: String,
    /// Collection seed of this task's dataset.
    pub seed: u64,
    /// The task.
    pub task: Task,
    /// SHA-256 of the file, lower-case hex (empty until [`ManifestEntry::record`]).
    pub sha256: String,
    /// Size of the file in bytes.
    pub bytes: u64,
}

/// A collection's manifest (`tasks.json`). JSON field names are those of the version-1
/// manifest `mcqr-cli collect` wrote, plus the version-2 fields. A key it does not know is
/// refused on reading (a misspelt `collection_penalty` must not be dropped silently).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Manifest {
    /// Always [`MANIFEST_FORMAT`].
    pub format: String,
    /// Always [`MANIFEST_VERSION`].
    pub version: u32,
    /// The collection's base seed.
    pub seed: u64,
    /// Behaviour policy.
    pub behaviour: Behaviour,
    /// Split sizes of every dataset.
    pub sizes: SplitSizes,
    /// Where the tasks came from: `sampled` or a tasks file.
    pub tasks_source: String,
    /// Environment config (every dataset's metadata carries the same).
    pub config: EnvConfig,
    /// Penalty the stored rewards were computed under, if not `config.penalty`
    /// (every dataset's metadata carries the same).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub collection_penalty: Option<f64>,
    /// Train tasks.
    pub train: Vec<ManifestEntry>,
    /// Test tasks.
    pub test: Vec<ManifestEntry>,
    /// Version of the tool that wrote it.
    pub crate_version: String,
    /// `true` once every file is written and recorded; the last key of the file.
    pub complete: bool,
}

/// One test task loaded for fine-tuning and evaluation.
#[derive(Debug, Clone, PartialEq)]
pub struct TestTask {
    /// Name (`test-003`).
    pub name: String,
    /// The task.
    pub task: Task,
    /// Support then query transitions (the first `max_rows` if limited).
    pub data: Transitions,
}

fn manifest_err(path: &Path, message: impl Into<String>) -> Error {
    Error::Manifest {
        path: path.display().to_string(),
        message: message.into(),
    }
}

fn io_err(path: &Path, source: std::io::Error) -> Error {
    Error::Io {
        path: path.display().to_string(),
        source,
    }
}

/// The first index where `a` and `b` differ, with `split`.
fn first_unequal<'a>(a: &[Task], b: &[Task], split: &'a str) -> Option<(&'a str, usize)> {
    a.iter()
        .zip(b)
        .position(|(x, y)| x != y)
        .map(|k| (split, k))
}

fn hex(digest: &[u8]) -> String {
    digest.iter().map(|b| format!("{b:02x}")).collect()
}

/// SHA-256 of `bytes`, lower-case hex.
pub fn sha256_hex(bytes: &[u8]) -> String {
    hex(&Sha256::digest(bytes))
}

/// Checks a manifest's `format`, `version` and `complete` keys (either kind of
/// collection).
pub(crate) fn check_header(path: &Path, v: &serde_json::Value) -> Result<()> {
    match v.get("format").and_then(|f| f.as_str()) {
        Some(MANIFEST_FORMAT) => {}
        other => {
            return Err(manifest_err(
                path,
                format!(
                    "`format` = {}, expected {MANIFEST_FORMAT:?}",
                    other.map_or("(missing)".into(), |f| format!("{f:?}"))
                ),
            ));
        }
    }
    match v.get("version").and_then(|f| f.as_u64()) {
        Some(x) if x == MANIFEST_VERSION as u64 => {}
        Some(1) => {
            return Err(manifest_err(
                path,
                format!(
                    "`version` = 1: a manifest from before files were checksummed; this build reads version {MANIFEST_VERSION} (collect again)"
                ),
            ));
        }
        other => {
            return Err(manifest_err(
                path,
                format!(
                    "`version` = {}, this build reads version {MANIFEST_VERSION}",
                    other.map_or("(missing)".into(), |x| x.to_string())
                ),
            ));
        }
    }
    if v.get("complete").and_then(|c| c.as_bool()) != Some(true) {
        return Err(manifest_err(
            path,
            "`complete` is not true: the collection did not finish",
        ));
    }
    Ok(())
}

/// The datasets of a collection's train entries, each read and checked by `load`; a
/// collection without train tasks is refused (the UAV and the generic manifests alike).
pub(crate) fn load_train_entries<E>(
    dir: &Path,
    train: &[E],
    load: impl Fn(&E) -> Result<Dataset>,
) -> Result<Vec<Dataset>> {
    if train.is_empty() {
        return Err(manifest_err(
            &Manifest::path(dir),
            "the collection has no train tasks",
        ));
    }
    train.iter().map(load).collect()
}

/// Reads listed file `file` (entry `name`) of collection `dir`, checking its size and
/// SHA-256 against the manifest's `bytes` and `sha256`; returns its path and bytes.
pub(crate) fn checked_file(
    dir: &Path,
    name: &str,
    file: &str,
    bytes: u64,
    sha256: &str,
) -> Result<(PathBuf, Vec<u8>)> {
    let path = crate::paths::inside(dir, file, &format!("`file` of entry `{name}`"))?;
    // Size first, from the metadata: a file of another size (or a symlink to
    // /dev/zero, or a FIFO) is refused before a byte is read.
    let size = match std::fs::metadata(&path) {
        Ok(m) => m.is_file().then_some(m.len()),
        Err(err) if err.kind() == std::io::ErrorKind::NotFound => {
            return Err(manifest_err(
                &path,
                format!("listed in {MANIFEST_FILE} as `{name}` but missing"),
            ));
        }
        Err(err) => return Err(io_err(&path, err)),
    };
    if size != Some(bytes) {
        return Err(manifest_err(
            &path,
            format!(
                "size is {}, {MANIFEST_FILE} records {bytes} bytes (truncated or replaced since collection)",
                size.map_or("not that of a regular file".into(), |n| format!(
                    "{n} bytes"
                ))
            ),
        ));
    }
    let data = crate::textfile::read_bytes_bounded(&path, "dataset file", bytes)?;
    let sha = sha256_hex(&data);
    if sha != sha256 {
        return Err(manifest_err(
            &path,
            format!(
                "sha256 is {sha}, {MANIFEST_FILE} records {sha256} (changed or swapped since collection)"
            ),
        ));
    }
    Ok((path, data))
}

impl ManifestEntry {
    /// An entry whose file is not written yet (`sha256` empty, `bytes` 0).
    pub fn new(name: impl Into<String>, file: impl Into<String>, seed: u64, task: Task) -> Self {
        ManifestEntry {
            name: name.into(),
            file: file.into(),
            seed,
            task,
            sha256: String::new(),
            bytes: 0,
        }
    }

    /// Path of the entry's file in collection `dir`.
    pub fn path(&self, dir: &Path) -> PathBuf {
        dir.join(&self.file)
    }

    /// [`ManifestEntry::path`], refused unless it stays inside `dir`
    /// ([`crate::paths::inside`]): what every read of a listed file goes through.
    pub fn checked_path(&self, dir: &Path) -> Result<PathBuf> {
        crate::paths::inside(dir, &self.file, &format!("`file` of entry `{}`", self.name))
    }

    /// Records the SHA-256 and size of the entry's file, once written.
    pub fn record(&mut self, dir: &Path) -> Result<()> {
        let (sha256, bytes) = Manifest::file_sha256(&self.path(dir))?;
        self.sha256 = sha256;
        self.bytes = bytes;
        Ok(())
    }
}

impl Manifest {
    /// A manifest of the given settings and entries, not complete yet.
    pub fn new(
        seed: u64,
        behaviour: Behaviour,
        sizes: SplitSizes,
        tasks_source: impl Into<String>,
        config: EnvConfig,
        train: Vec<ManifestEntry>,
        test: Vec<ManifestEntry>,
    ) -> Self {
        Manifest {
            format: MANIFEST_FORMAT.into(),
            version: MANIFEST_VERSION,
            seed,
            behaviour,
            sizes,
            tasks_source: tasks_source.into(),
            config,
            collection_penalty: None,
            train,
            test,
            crate_version: env!("CARGO_PKG_VERSION").into(),
            complete: false,
        }
    }

    /// The train and test tasks a collection of base seed `seed` samples (salts
    /// [`salt::TRAIN_TASKS`], [`salt::TEST_TASKS`]).
    pub fn sample_tasks(
        config: &EnvConfig,
        train: usize,
        test: usize,
        seed: u64,
    ) -> (Vec<Task>, Vec<Task>) {
        let dist = TaskDistribution::new(config);
        (
            dist.sample_n(train, splitmix64(seed ^ salt::TRAIN_TASKS)),
            dist.sample_n(test, splitmix64(seed ^ salt::TEST_TASKS)),
        )
    }

    /// The manifest of a collection of `train` and `test` tasks, before any file is
    /// written: entry k of a split is named `SPLIT-NNN` (at least 3 digits, as many as the
    /// larger split needs), stored as `SPLIT/SPLIT-NNN.mcap`, and seeded
    /// `EnvRng::stream(splitmix64(seed ^ salt), k)` with salt [`salt::TRAIN_DATA`] or
    /// [`salt::TEST_DATA`] — the scheme of `mcqr-cli collect`.
    pub fn plan(
        seed: u64,
        behaviour: Behaviour,
        sizes: SplitSizes,
        tasks_source: impl Into<String>,
        config: EnvConfig,
        train: Vec<Task>,
        test: Vec<Task>,
    ) -> Self {
        let width = 3.max((train.len().max(test.len()).max(1) - 1).to_string().len());
        let entries = |tasks: Vec<Task>, split: &str, salt: u64| -> Vec<ManifestEntry> {
            tasks
                .into_iter()
                .enumerate()
                .map(|(k, task)| {
                    let name = format!("{split}-{k:0width$}");
                    let data_seed = EnvRng::stream(splitmix64(seed ^ salt), k as u64).next_u64();
                    ManifestEntry::new(&name, format!("{split}/{name}.mcap"), data_seed, task)
                })
                .collect()
        };
        let train = entries(train, "train", salt::TRAIN_DATA);
        let test = entries(test, "test", salt::TEST_DATA);
        Self::new(seed, behaviour, sizes, tasks_source, config, train, test)
    }

    /// Collects every dataset of the plan with its cheap behaviour (`random`, `det`,
    /// `eps-det:ε`; one task after another), records each file, then writes the manifest
    /// last. Temporary files of dead writers in `dir/train`, `dir/test` are removed first.
    pub fn collect_cheap(&mut self, dir: &Path) -> Result<()> {
        if matches!(self.behaviour, Behaviour::Dqn { .. }) {
            return Err(Error::config(
                "behaviour",
                "dqn",
                "the dqn behaviour is trained by the learner (mcqr-cli collect); allowed here: random, det, eps-det:ε",
            ));
        }
        for split in ["train", "test"] {
            let d = dir.join(split);
            std::fs::create_dir_all(&d).map_err(|e| io_err(&d, e))?;
            crate::atomic::remove_stale_temps(&d)?;
        }
        let (config, behaviour, sizes, penalty) = (
            self.config.clone(),
            self.behaviour.clone(),
            self.sizes,
            self.collection_penalty,
        );
        for e in self.train.iter_mut().chain(self.test.iter_mut()) {
            // Rewards under the collection penalty, metadata under the env's config.
            let mut cfg = config.clone();
            if let Some(p) = penalty {
                cfg.penalty = p;
            }
            let mut ds = Dataset::collect(&e.name, &cfg, &e.task, &behaviour, e.seed, sizes)?;
            if let Some(u) = ds.meta.uav_mut() {
                u.config = config.clone();
                u.collection_penalty = penalty;
            }
            ds.write(e.path(dir))?;
            e.record(dir)?;
        }
        self.write(dir)
    }

    /// `DIR/tasks.json`.
    pub fn path(dir: &Path) -> PathBuf {
        dir.join(MANIFEST_FILE)
    }

    /// Every entry, train then test.
    pub fn entries(&self) -> impl Iterator<Item = &ManifestEntry> {
        self.train.iter().chain(&self.test)
    }

    /// SHA-256 (lower-case hex) and size of a file, streamed: what [`ManifestEntry::record`]
    /// stores and [`Manifest::verify`] compares; resume logic can use it to keep the
    /// finished files of an interrupted collection.
    pub fn file_sha256(path: &Path) -> Result<(String, u64)> {
        let (mut f, _) = crate::textfile::open_bounded(path, "file to hash", MAX_HASHED_BYTES)?;
        let mut hasher = Sha256::new();
        let mut buf = vec![0u8; 1 << 20];
        let mut n = 0u64;
        loop {
            let k = f.read(&mut buf).map_err(|e| io_err(path, e))?;
            if k == 0 {
                break;
            }
            hasher.update(&buf[..k]);
            n += k as u64;
        }
        Ok((hex(&hasher.finalize()), n))
    }

    /// Marks the manifest complete and writes `DIR/tasks.json` atomically
    /// ([`crate::write_atomic`]). Call it after every file is written and recorded: an
    /// entry without a recorded checksum is an error naming it.
    pub fn write(&mut self, dir: &Path) -> Result<()> {
        let path = Self::path(dir);
        if let Some(e) = self.entries().find(|e| e.sha256.len() != 64) {
            return Err(manifest_err(
                &path,
                format!(
                    "entry `{}` ({}) has no recorded sha256: record its file before writing the manifest",
                    e.name, e.file
                ),
            ));
        }
        self.format = MANIFEST_FORMAT.into();
        self.version = MANIFEST_VERSION;
        self.complete = true;
        let text = serde_json::to_string_pretty(self)
            .map_err(|e| manifest_err(&path, format!("cannot serialize: {e}")))?;
        crate::atomic::write_atomic(&path, (text + "\n").as_bytes())
    }

    /// Reads `DIR/tasks.json` and checks its format, version and completion flag (not the
    /// files: see [`Manifest::verify`]).
    pub fn read(dir: &Path) -> Result<Manifest> {
        Ok(Self::read_with_sha256(dir)?.0)
    }

    /// [`Manifest::read`] plus the SHA-256 of the manifest file's bytes as read (what a
    /// rows file records as `data_manifest_sha256`).
    pub fn read_with_sha256(dir: &Path) -> Result<(Manifest, String)> {
        let path = Self::path(dir);
        let bytes = match crate::textfile::read_bytes_bounded(
            &path,
            MANIFEST_FILE,
            MAX_MANIFEST_BYTES,
        ) {
            Ok(b) => b,
            Err(Error::Io { source, .. }) if source.kind() == std::io::ErrorKind::NotFound => {
                return Err(manifest_err(
                    &path,
                    format!(
                        "`{}` is not a finished collection: it has no {MANIFEST_FILE} (written last by collect)",
                        dir.display()
                    ),
                ));
            }
            Err(e) => return Err(e),
        };
        let v: serde_json::Value = serde_json::from_slice(&bytes)
            .map_err(|e| manifest_err(&path, format!("not JSON: {e}")))?;
        check_header(&path, &v)?;
        if v.get("origin").and_then(|o| o.as_str()) == Some(crate::dataset::ORIGIN_GENERIC) {
            return Err(manifest_err(
                &path,
                format!(
                    "`{}` is a generic collection (env `{}`), this needs a UAV collection: collect, eval and the experiment plans work on the UAV network only (train, meta-train and dataset info take generic data)",
                    dir.display(),
                    v.get("env").and_then(|e| e.as_str()).unwrap_or("?")
                ),
            ));
        }
        let m: Manifest = serde_path_to_error::deserialize(v).map_err(|e| {
            manifest_err(
                &path,
                crate::textfile::short(format!("bad manifest: `{}`: {}", e.path(), e.inner())),
            )
        })?;
        m.config
            .validate()
            .map_err(|e| manifest_err(&path, format!("`config`: {e}")))?;
        let mut files = std::collections::BTreeSet::new();
        for (split, entries) in [("train", &m.train), ("test", &m.test)] {
            for (k, e) in entries.iter().enumerate() {
                e.task.validate(&m.config).map_err(|err| {
                    manifest_err(&path, format!("`{split}[{k}].task` ({}): {err}", e.name))
                })?;
                if !files.insert(e.file.as_str()) {
                    return Err(manifest_err(
                        &path,
                        format!("`{split}[{k}].file` = {:?} is listed twice", e.file),
                    ));
                }
            }
        }
        m.check_own_fields(&path)?;
        Ok((m, sha256_hex(&bytes)))
    }

    /// Cross-checks the manifest's own fields against each other: every entry's name, file
    /// and seed are those [`Manifest::plan`] gives its position under the manifest's `seed`;
    /// `sampled` tasks are the ones `seed` samples; `tasks_source` is named.
    fn check_own_fields(&self, path: &Path) -> Result<()> {
        let tasks = |es: &[ManifestEntry]| es.iter().map(|e| e.task.clone()).collect::<Vec<_>>();
        let (train, test) = (tasks(&self.train), tasks(&self.test));
        if self.tasks_source.trim().is_empty() {
            return Err(manifest_err(
                path,
                "`tasks_source` is empty: `sampled` or the tasks file the collection read",
            ));
        }
        if self.tasks_source == "sampled" {
            let (a, b) = Self::sample_tasks(&self.config, train.len(), test.len(), self.seed);
            if let Some((split, k)) =
                first_unequal(&a, &train, "train").or_else(|| first_unequal(&b, &test, "test"))
            {
                return Err(manifest_err(
                    path,
                    format!(
                        "`{split}[{k}].task` is not the task `seed` = {} samples, though `tasks_source` is \"sampled\"",
                        self.seed
                    ),
                ));
            }
        }
        let plan = Self::plan(
            self.seed,
            self.behaviour.clone(),
            self.sizes,
            self.tasks_source.clone(),
            self.config.clone(),
            train,
            test,
        );
        for (split, have, want) in [
            ("train", &self.train, &plan.train),
            ("test", &self.test, &plan.test),
        ] {
            for (k, (h, w)) in have.iter().zip(want).enumerate() {
                let field = if h.name != w.name {
                    Some(("name", format!("{:?}", h.name), format!("{:?}", w.name)))
                } else if h.file != w.file {
                    Some(("file", format!("{:?}", h.file), format!("{:?}", w.file)))
                } else if h.seed != w.seed {
                    Some((
                        "seed",
                        h.seed.to_string(),
                        format!("{} (from `seed` = {})", w.seed, self.seed),
                    ))
                } else {
                    None
                };
                if let Some((f, got, expected)) = field {
                    return Err(manifest_err(
                        path,
                        format!(
                            "`{split}[{k}].{f}` = {}, a collection's entry {k} has {expected}",
                            crate::textfile::short(got)
                        ),
                    ));
                }
            }
        }
        Ok(())
    }

    /// The differences between a dataset's metadata and what the manifest says about
    /// `e`, in words (empty if none).
    fn meta_differences(
        &self,
        e: &ManifestEntry,
        meta: &DatasetMeta,
        sizes: (usize, usize),
    ) -> Vec<String> {
        let mut d = Vec::new();
        if meta.name != e.name {
            d.push(format!(
                "name is {:?}, the manifest says {:?}",
                meta.name, e.name
            ));
        }
        let Some(meta_uav) = meta.uav() else {
            d.push(format!(
                "it is a generic dataset (env `{}`), the manifest is a UAV collection's",
                meta.env_name()
            ));
            return d;
        };
        let seed = meta.seed;
        let meta = meta_uav;
        if meta.task != e.task {
            d.push(format!(
                "task is {}, the manifest says {}",
                serde_json::to_string(&meta.task).unwrap_or_default(),
                serde_json::to_string(&e.task).unwrap_or_default()
            ));
        }
        if seed != e.seed {
            d.push(format!("seed is {}, the manifest says {}", seed, e.seed));
        }
        if !meta.behaviour.same_settings(&self.behaviour) {
            d.push(format!(
                "behaviour is {}, the manifest says {}",
                meta.behaviour, self.behaviour
            ));
        }
        if meta.config != self.config {
            d.push("env config differs from the manifest's `config`".into());
        }
        if meta.collection_penalty != self.collection_penalty {
            d.push(format!(
                "collection_penalty is {:?}, the manifest says {:?}",
                meta.collection_penalty, self.collection_penalty
            ));
        }
        if sizes != (self.sizes.support, self.sizes.query) {
            d.push(format!(
                "holds support {} + query {} rows, the manifest says {} + {}",
                sizes.0, sizes.1, self.sizes.support, self.sizes.query
            ));
        }
        d
    }

    /// Reads entry `e`'s file and checks size and SHA-256; returns its bytes.
    fn checked_bytes(&self, dir: &Path, e: &ManifestEntry) -> Result<Vec<u8>> {
        Ok(checked_file(dir, &e.name, &e.file, e.bytes, &e.sha256)?.1)
    }

    fn check_meta(
        &self,
        path: &Path,
        e: &ManifestEntry,
        meta: &DatasetMeta,
        sizes: (usize, usize),
    ) -> Result<()> {
        let d = self.meta_differences(e, meta, sizes);
        if d.is_empty() {
            Ok(())
        } else {
            Err(manifest_err(
                path,
                format!(
                    "metadata does not match entry `{}`: {}",
                    e.name,
                    d.join("; ")
                ),
            ))
        }
    }

    /// Checks one entry's file: present, of the recorded size and SHA-256, and its MCAP
    /// metadata (read without decompressing the transitions) has the entry's name, task
    /// and seed and the manifest's config, penalty and split sizes.
    pub fn verify_entry(&self, dir: &Path, e: &ManifestEntry) -> Result<()> {
        let bytes = self.checked_bytes(dir, e)?;
        let path = e.checked_path(dir)?;
        let (meta, s, q) = Dataset::read_meta_at(&bytes, &path.display().to_string())?;
        self.check_meta(&path, e, &meta, (s, q))
    }

    /// [`Manifest::verify_entry`] for every entry, train then test; the first mismatch is
    /// the error.
    pub fn verify(&self, dir: &Path) -> Result<()> {
        self.entries().try_for_each(|e| self.verify_entry(dir, e))
    }

    /// Reads, verifies and fully checks one entry's dataset.
    pub fn load_entry(&self, dir: &Path, e: &ManifestEntry) -> Result<Dataset> {
        let bytes = self.checked_bytes(dir, e)?;
        let path = e.checked_path(dir)?;
        let ds = Dataset::from_bytes_at(&bytes, &path.display().to_string())?;
        self.check_meta(&path, e, &ds.meta, (ds.support.len(), ds.query.len()))?;
        Ok(ds)
    }

    /// The manifest of `dir` and its train datasets, verified (meta-training's input).
    pub fn load_train(dir: &Path) -> Result<(Manifest, Vec<Dataset>)> {
        let m = Self::read(dir)?;
        let data = load_train_entries(dir, &m.train, |e| m.load_entry(dir, e))?;
        Ok((m, data))
    }

    /// Checks a `max_tasks` limit against the `n` test tasks: `None` = all; otherwise it
    /// must be in 1..=n (no silent clamp). Returns how many tasks to take.
    pub fn test_count(&self, max_tasks: Option<usize>) -> Result<usize> {
        let n = self.test.len();
        match max_tasks {
            None => Ok(n),
            Some(k) if (1..=n).contains(&k) => Ok(k),
            Some(k) => Err(Error::config(
                "max_tasks",
                k,
                format!("must be in 1..={n} (the collection's test tasks)"),
            )),
        }
    }

    /// The manifest of `dir` and its first `max_tasks` test tasks (all if `None`) with
    /// their fine-tune data (support then query, the first `max_rows` rows if given),
    /// verified. `max_tasks` must be in 1..=test tasks and `max_rows` in
    /// 1..=support + query: out of range is an error naming the range.
    pub fn load_test(
        dir: &Path,
        max_tasks: Option<usize>,
        max_rows: Option<usize>,
    ) -> Result<(Manifest, Vec<TestTask>)> {
        let t = TestTasks::open(dir, max_tasks, max_rows)?;
        let tasks = (0..t.len())
            .map(|k| t.load(k))
            .collect::<Result<Vec<_>>>()?;
        Ok((t.manifest, tasks))
    }
}

/// The first test tasks of a collection, read one at a time ([`TestTasks::load`]), so
/// that what an evaluation of many tasks holds in memory is the task at hand, not all of
/// them. [`Manifest::load_test`] is the same tasks loaded at once.
#[derive(Debug, Clone)]
pub struct TestTasks {
    dir: PathBuf,
    manifest: Manifest,
    count: usize,
    max_rows: Option<usize>,
}

impl TestTasks {
    /// The test split of the collection in `dir`: its manifest read and the limits
    /// checked as by [`Manifest::load_test`] (`max_tasks` in 1..=test tasks, `max_rows` in
    /// 1..=support + query); no dataset is read yet (see [`TestTasks::verify`]).
    pub fn open(dir: &Path, max_tasks: Option<usize>, max_rows: Option<usize>) -> Result<Self> {
        let m = Manifest::read(dir)?;
        if m.test.is_empty() {
            return Err(manifest_err(
                &Manifest::path(dir),
                "the collection has no test tasks",
            ));
        }
        let count = m.test_count(max_tasks)?;
        let total = m.sizes.total();
        if let Some(r) = max_rows
            && !(1..=total).contains(&r)
        {
            return Err(Error::config(
                "max_rows",
                r,
                format!(
                    "must be in 1..={total} (support {} + query {} rows per task)",
                    m.sizes.support, m.sizes.query
                ),
            ));
        }
        Ok(Self {
            dir: dir.to_path_buf(),
            manifest: m,
            count,
            max_rows,
        })
    }

    /// Checks every file of the tasks against the manifest ([`Manifest::verify_entry`]:
    /// size, SHA-256, metadata) without keeping their data: a damaged file is found before
    /// hours of work, not when its turn comes.
    pub fn verify(&self) -> Result<()> {
        self.entries()
            .iter()
            .try_for_each(|e| self.manifest.verify_entry(&self.dir, e))
    }

    fn entries(&self) -> &[ManifestEntry] {
        &self.manifest.test[..self.count]
    }

    /// The collection's manifest.
    pub fn manifest(&self) -> &Manifest {
        &self.manifest
    }

    /// How many tasks.
    pub fn len(&self) -> usize {
        self.count
    }

    /// Whether there are none (never, once opened).
    pub fn is_empty(&self) -> bool {
        self.count == 0
    }

    /// The name of task `k` (`test-003`).
    pub fn name(&self, k: usize) -> &str {
        &self.entries()[k].name
    }

    /// Task `k` with its fine-tune data (support then query, the first `max_rows` rows if
    /// limited), read and verified now.
    pub fn load(&self, k: usize) -> Result<TestTask> {
        let e = &self.entries()[k];
        let ds = self.manifest.load_entry(&self.dir, e)?;
        let mut data = ds.support;
        data.extend_from(&ds.query)?;
        if let Some(r) = self.max_rows {
            data = data.slice(0..r);
        }
        Ok(TestTask {
            name: e.name.clone(),
            task: e.task.clone(),
            data,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A finished 2 train + 2 test collection of tiny det datasets.
    fn collection(dir: &Path) -> Manifest {
        let cfg = EnvConfig::paper();
        let sizes = SplitSizes {
            support: 30,
            query: 20,
        };
        // The tasks and entries a collection of seed 0 has (the manifest cross-checks both).
        let (train, test) = Manifest::sample_tasks(&cfg, 2, 2, 0);
        let mut m = Manifest::plan(
            0,
            Behaviour::Det,
            sizes,
            "sampled",
            cfg.clone(),
            train,
            test,
        );
        for e in m.train.iter_mut().chain(m.test.iter_mut()) {
            let ds =
                Dataset::collect(&e.name, &cfg, &e.task, &Behaviour::Det, e.seed, sizes).unwrap();
            std::fs::create_dir_all(e.path(dir).parent().unwrap()).unwrap();
            ds.write(e.path(dir)).unwrap();
            e.record(dir).unwrap();
        }
        m.write(dir).unwrap();
        m
    }

    fn err_of(r: Result<impl std::fmt::Debug>) -> String {
        r.unwrap_err().to_string()
    }

    #[test]
    fn round_trip_verify_and_load() {
        let dir = tempfile::tempdir().unwrap();
        let d = dir.path();
        let m = collection(d);
        let (back, sha) = Manifest::read_with_sha256(d).unwrap();
        assert_eq!(back, m);
        assert!(back.complete);
        assert_eq!(sha, Manifest::file_sha256(&Manifest::path(d)).unwrap().0);
        back.verify(d).unwrap();
        // `complete` is the last key of the file.
        let text = std::fs::read_to_string(Manifest::path(d)).unwrap();
        assert!(
            text.trim_end()
                .trim_end_matches('}')
                .trim_end()
                .ends_with("\"complete\": true")
        );

        let (_, train) = Manifest::load_train(d).unwrap();
        assert_eq!(train.len(), 2);
        assert_eq!(train[1].meta.name, "train-001");
        let (_, test) = Manifest::load_test(d, Some(1), Some(40)).unwrap();
        assert_eq!(test.len(), 1);
        assert_eq!(
            (test[0].name.as_str(), test[0].data.len()),
            ("test-000", 40)
        );
        let (_, all) = Manifest::load_test(d, None, None).unwrap();
        assert_eq!(all[1].data.len(), 50);
    }

    /// `TestTasks` reads task by task what `load_test` reads at once, checks the same
    /// limits, and its `verify` finds a damaged file before any task is read.
    #[test]
    fn test_tasks_load_one_at_a_time_what_load_test_loads() {
        let dir = tempfile::tempdir().unwrap();
        let d = dir.path();
        collection(d);
        let (_, all) = Manifest::load_test(d, None, Some(45)).unwrap();
        let lazy = TestTasks::open(d, None, Some(45)).unwrap();
        lazy.verify().unwrap();
        assert_eq!(lazy.len(), all.len());
        for (k, t) in all.iter().enumerate() {
            assert_eq!(lazy.name(k), t.name);
            assert_eq!(&lazy.load(k).unwrap(), t);
        }
        assert!(err_of(TestTasks::open(d, Some(3), None)).contains("max_tasks"));
        assert!(err_of(TestTasks::open(d, None, Some(51))).contains("max_rows"));
        let m = Manifest::read(d).unwrap();
        let path = m.test[1].path(d);
        let mut bytes = std::fs::read(&path).unwrap();
        let at = bytes.len() / 2;
        bytes[at] ^= 0x40;
        std::fs::write(&path, bytes).unwrap();
        let lazy = TestTasks::open(d, None, None).unwrap();
        let e = err_of(lazy.verify());
        assert!(e.contains("test-001"), "{e}");
        assert!(lazy.load(0).is_ok(), "the undamaged task still reads");
    }

    #[test]
    fn out_of_range_limits_name_the_range() {
        let dir = tempfile::tempdir().unwrap();
        collection(dir.path());
        for (t, r, want) in [
            (Some(0), None, "max_tasks"),
            (Some(3), None, "1..=2"),
            (None, Some(0), "max_rows"),
            (None, Some(51), "1..=50"),
        ] {
            let e = err_of(Manifest::load_test(dir.path(), t, r));
            assert!(e.contains(want), "{want}: {e}");
        }
    }

    #[test]
    fn tampered_byte_is_a_checksum_error_naming_the_file() {
        let dir = tempfile::tempdir().unwrap();
        let m = collection(dir.path());
        let p = m.test[1].path(dir.path());
        let mut b = std::fs::read(&p).unwrap();
        let mid = b.len() / 2;
        b[mid] ^= 0x40;
        std::fs::write(&p, b).unwrap();
        let e = err_of(m.verify(dir.path()));
        assert!(e.contains("test-001.mcap") && e.contains("sha256"), "{e}");
        let e = err_of(Manifest::load_test(dir.path(), None, None));
        assert!(e.contains("test-001.mcap") && e.contains("sha256"), "{e}");
    }

    #[test]
    fn swapped_files_are_caught_by_checksum_and_by_metadata() {
        let dir = tempfile::tempdir().unwrap();
        let d = dir.path();
        let mut m = collection(d);
        let (a, b) = (m.test[0].path(d), m.test[1].path(d));
        let tmp = d.join("swap");
        std::fs::rename(&a, &tmp).unwrap();
        std::fs::rename(&b, &a).unwrap();
        std::fs::rename(&tmp, &b).unwrap();
        let e = err_of(m.verify(d));
        // Different sizes or, at equal size, different checksums.
        assert!(
            e.contains("test-000.mcap") && (e.contains("sha256") || e.contains("size is")),
            "{e}"
        );
        // Even with the checksums swapped as well, the metadata gives the swap away.
        let (s0, s1) = (m.test[0].clone(), m.test[1].clone());
        (m.test[0].sha256, m.test[0].bytes) = (s1.sha256, s1.bytes);
        (m.test[1].sha256, m.test[1].bytes) = (s0.sha256, s0.bytes);
        m.write(d).unwrap();
        let m = Manifest::read(d).unwrap();
        let e = err_of(m.verify(d));
        assert!(
            e.contains("test-000.mcap") && e.contains("name is \"test-001\"") && e.contains("seed"),
            "{e}"
        );
        let e = err_of(Manifest::load_test(d, None, None));
        assert!(
            e.contains("metadata does not match entry `test-000`"),
            "{e}"
        );
    }

    #[test]
    fn truncated_and_missing_files_are_errors() {
        let dir = tempfile::tempdir().unwrap();
        let d = dir.path();
        let m = collection(d);
        let p = m.train[0].path(d);
        let b = std::fs::read(&p).unwrap();
        std::fs::write(&p, &b[..b.len() - 9]).unwrap();
        let e = err_of(m.verify(d));
        assert!(
            e.contains("train-000.mcap") && e.contains("truncated"),
            "{e}"
        );
        std::fs::remove_file(&p).unwrap();
        let e = err_of(m.verify(d));
        assert!(e.contains("train-000.mcap") && e.contains("missing"), "{e}");
    }

    #[test]
    fn incomplete_missing_or_foreign_manifests_are_refused() {
        let dir = tempfile::tempdir().unwrap();
        let d = dir.path();
        let e = err_of(Manifest::read(d));
        assert!(e.contains("not a finished collection"), "{e}");
        collection(d);
        let path = Manifest::path(d);
        let good: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
        let cases: [(&str, &str, serde_json::Value); 5] = [
            ("complete", "`complete` is not true", false.into()),
            ("version", "`version` = 1", 1.into()),
            ("version", "`version` = 3", 3.into()),
            ("format", "`format`", "mcqr-score-rows".into()),
            ("complete", "did not finish", serde_json::Value::Null),
        ];
        for (key, want, value) in cases {
            let mut v = good.clone();
            if value.is_null() {
                v.as_object_mut().unwrap().remove(key);
            } else {
                v[key] = value;
            }
            std::fs::write(&path, v.to_string()).unwrap();
            let e = err_of(Manifest::read(d));
            assert!(e.contains(want) && e.contains("tasks.json"), "{want}: {e}");
        }
        // A task that does not fit the config, a file listed twice.
        let mut v = good.clone();
        v["test"][0]["task"]["lambda"] = (-1.0).into();
        std::fs::write(&path, v.to_string()).unwrap();
        let e = err_of(Manifest::read(d));
        assert!(e.contains("`test[0].task`") && e.contains("lambda"), "{e}");
        let mut v = good.clone();
        v["test"][1]["file"] = v["test"][0]["file"].clone();
        std::fs::write(&path, v.to_string()).unwrap();
        let e = err_of(Manifest::read(d));
        assert!(e.contains("`test[1].file`") && e.contains("twice"), "{e}");
        // Writing needs every file recorded.
        let mut m: Manifest = serde_json::from_value(good).unwrap();
        m.test[0].sha256.clear();
        let e = err_of(m.write(d));
        assert!(e.contains("test-000") && e.contains("sha256"), "{e}");
    }

    #[test]
    fn plan_names_and_seeds_as_collect_did() {
        let cfg = EnvConfig::paper();
        let (train, test) = Manifest::sample_tasks(&cfg, 2, 12, 5);
        let m = Manifest::plan(
            5,
            Behaviour::Det,
            SplitSizes::default(),
            "sampled",
            cfg,
            train,
            test,
        );
        assert_eq!(m.train[1].name, "train-001");
        assert_eq!(m.test[11].file, "test/test-011.mcap");
        // mcqr-cli collect's formula, written out.
        let want = EnvRng::stream(splitmix64(5 ^ 0x7465_7374_0000_0004), 11).next_u64();
        assert_eq!(m.test[11].seed, want);
        assert!(!m.complete && m.test[0].sha256.is_empty());
    }

    #[test]
    fn collect_cheap_writes_a_verified_collection_under_a_collection_penalty() {
        let dir = tempfile::tempdir().unwrap();
        let d = dir.path();
        let cfg = EnvConfig::paper();
        let (train, test) = Manifest::sample_tasks(&cfg, 1, 2, 3);
        let sizes = SplitSizes {
            support: 20,
            query: 10,
        };
        let mut m = Manifest::plan(3, Behaviour::Det, sizes, "sampled", cfg, train, test);
        m.collection_penalty = Some(1100.0);
        m.collect_cheap(d).unwrap();
        let back = Manifest::read(d).unwrap();
        back.verify(d).unwrap();
        let (_, t) = Manifest::load_test(d, None, None).unwrap();
        assert_eq!(t.len(), 2);
        let ds = Dataset::read(back.test[0].path(d)).unwrap();
        assert_eq!(ds.meta.uav().unwrap().config.penalty, 300.0);
        assert_eq!(ds.meta.uav().unwrap().reward_penalty(), 1100.0);
    }

    #[test]
    fn collection_penalty_must_agree() {
        let dir = tempfile::tempdir().unwrap();
        let d = dir.path();
        let mut m = collection(d);
        m.collection_penalty = Some(1100.0);
        m.write(d).unwrap();
        let e = err_of(Manifest::read(d).unwrap().verify(d));
        assert!(e.contains("collection_penalty"), "{e}");
    }
}
