//! The manifest and its entries: the resolved settings, every task and its file; writing,
//! reading, verifying and the train loader.

use std::io::Read;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};

use super::files::{
    MANIFEST_FILE, MANIFEST_FORMAT, MANIFEST_VERSION, MAX_HASHED_BYTES, MAX_MANIFEST_BYTES,
    check_header, checked_file, first_unequal, hex, io_err, load_train_entries, manifest_err,
    sha256_hex,
};
use crate::config::EnvConfig;
use crate::dataset::{Behaviour, Dataset, DatasetMeta, SplitSizes};
use crate::error::{Error, Result};
use crate::protocol::salt;
use crate::rng::{EnvRng, splitmix64};
use crate::task::{Task, TaskDistribution};
use crate::transitions::Transitions;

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
    /// Where the tasks came from: `sampled` (verified against `seed`), the λ sweep's
    /// [`Manifest::lambda_source`] (verified against the tasks), or the path of the tasks
    /// file read, with its `tasks_file_sha256`.
    pub tasks_source: String,
    /// SHA-256 of the tasks file the collection read (lower-case hex), where
    /// `tasks_source` is that file's path; absent otherwise.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub tasks_file_sha256: Option<String>,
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
            tasks_file_sha256: None,
            config,
            collection_penalty: None,
            train,
            test,
            crate_version: env!("CARGO_PKG_VERSION").into(),
            complete: false,
        }
    }

    /// The `tasks_source` of the λ sweep's collection: the first `k` test layouts of a
    /// collection with λ set to `lambda` (no train tasks).
    pub fn lambda_source(k: usize, lambda: f64) -> String {
        format!("the first {k} test layouts with λ = {lambda}")
    }

    /// What is wrong with `tasks_source` against the values it claims, if anything: `sampled`
    /// tasks are those `seed` samples; a [`Manifest::lambda_source`] has no train tasks, its
    /// count of test tasks, and each of them has its λ; any other value is a tasks file's
    /// path and needs the file's `tasks_file_sha256` (64 lower-case hex digits).
    pub fn tasks_source_problem(&self) -> Option<String> {
        let allowed = "allowed: `sampled`, the λ sweep's `the first K test layouts with λ = L`, or \
                       the path of the tasks file read, with its `tasks_file_sha256`";
        let src = self.tasks_source.as_str();
        if src.trim().is_empty() {
            return Some(format!("`tasks_source` is empty; {allowed}"));
        }
        let tasks = |es: &[ManifestEntry]| es.iter().map(|e| e.task.clone()).collect::<Vec<_>>();
        if src == "sampled" {
            let (a, b) =
                Self::sample_tasks(&self.config, self.train.len(), self.test.len(), self.seed);
            return first_unequal(&a, &tasks(&self.train), "train")
                .or_else(|| first_unequal(&b, &tasks(&self.test), "test"))
                .map(|(split, k)| {
                    format!(
                        "`{split}[{k}].task` is not the task `seed` = {} samples, though `tasks_source` is \"sampled\"",
                        self.seed
                    )
                });
        }
        if let Some((k, lambda)) = parse_lambda_source(src) {
            let wrong = self
                .test
                .iter()
                .position(|e| e.task.lambda != lambda)
                .map(|i| format!("`test[{i}].task.lambda` = {}", self.test[i].task.lambda));
            return (!self.train.is_empty() || self.test.len() != k || wrong.is_some()).then(|| {
                format!(
                    "`tasks_source` = {src:?} claims {k} test tasks with λ = {lambda} and no train tasks; the manifest has {} train and {} test tasks{}",
                    self.train.len(),
                    self.test.len(),
                    wrong.map_or(String::new(), |w| format!(", {w}"))
                )
            });
        }
        match &self.tasks_file_sha256 {
            Some(h)
                if h.len() == 64 && h.bytes().all(|b| matches!(b, b'0'..=b'9' | b'a'..=b'f')) =>
            {
                None
            }
            Some(h) => Some(format!(
                "`tasks_file_sha256` = {h:?}; allowed: 64 lower-case hex digits (the SHA-256 of the tasks file `tasks_source` names)"
            )),
            None => Some(format!(
                "`tasks_source` = {src:?} is not `sampled` or the λ sweep's, so it names a tasks file, but the manifest has no `tasks_file_sha256` of it; {allowed} (a collection written without it: collect it again from its tasks file)"
            )),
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
    /// `tasks_source` holds against the tasks ([`Manifest::tasks_source_problem`]).
    fn check_own_fields(&self, path: &Path) -> Result<()> {
        if let Some(problem) = self.tasks_source_problem() {
            return Err(manifest_err(path, problem));
        }
        let tasks = |es: &[ManifestEntry]| es.iter().map(|e| e.task.clone()).collect::<Vec<_>>();
        let (train, test) = (tasks(&self.train), tasks(&self.test));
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
}

/// `(k, λ)` of a [`Manifest::lambda_source`] label, written exactly as it writes it.
fn parse_lambda_source(s: &str) -> Option<(usize, f64)> {
    let rest = s.strip_prefix("the first ")?;
    let (k, lambda) = rest.split_once(" test layouts with λ = ")?;
    let (k, lambda) = (k.parse::<usize>().ok()?, lambda.parse::<f64>().ok()?);
    (Manifest::lambda_source(k, lambda) == s).then_some((k, lambda))
}
