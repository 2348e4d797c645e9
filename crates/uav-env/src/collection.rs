//! Collections of any environment: the generic manifest ([`GenericManifest`]) and the
//! one entry point that reads either kind of collection directory ([`Collection`]).
//!
//! A generic collection has the layout of a UAV one (`DIR/tasks.json`, `DIR/train/*.mcap`,
//! `DIR/test/*.mcap`, every file's SHA-256 and size in the manifest, the manifest written
//! last with `complete: true`), but its manifest records the generic origin (env name and
//! version, behaviour, shape) instead of an [`EnvConfig`](crate::EnvConfig):
//!
//! ```json
//! {
//!   "format": "mcqr-tasks", "version": 2, "origin": "generic",
//!   "env": "mpe2.simple_spread_v4", "env_version": "0.0.1",
//!   "behaviour": {"name": "random", "settings": null},
//!   "shape": {"agents": 3, "obs_dim": 18, "state_dim": 54, "num_actions": 5},
//!   "episode_len": 25,
//!   "train": [{"name": "train-000", "file": "train/train-000.mcap", "seed": 0,
//!              "task": {...}, "support": 100, "query": 100, "sha256": "…", "bytes": 1234}],
//!   "test": [...],
//!   "crate_version": "…", "complete": true
//! }
//! ```
//!
//! Readers of UAV collections ([`Manifest::read`]) refuse it, saying it is generic; the
//! `origin` key is unknown to older builds, which refuse it too.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::dataset::{Dataset, DatasetShape, GenericBehaviour, GenericOrigin, ORIGIN_GENERIC};
use crate::error::{Error, Result};
use crate::manifest::{
    MANIFEST_FILE, MANIFEST_FORMAT, MANIFEST_VERSION, MAX_MANIFEST_BYTES, Manifest, checked_file,
    load_train_entries, sha256_hex,
};

/// One task of a generic collection and its dataset file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GenericEntry {
    /// Dataset name (the file's stem), e.g. `train-003`.
    pub name: String,
    /// File, relative to the collection directory (`train/train-003.mcap`).
    pub file: String,
    /// Seed recorded in the dataset.
    pub seed: u64,
    /// The task's parameters (free JSON, as in the dataset).
    pub task: serde_json::Value,
    /// Support rows.
    pub support: usize,
    /// Query rows.
    pub query: usize,
    /// SHA-256 of the file, lower-case hex.
    pub sha256: String,
    /// Size of the file in bytes.
    pub bytes: u64,
}

/// The manifest (`tasks.json`) of a collection of another environment's datasets.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GenericManifest {
    /// Always [`MANIFEST_FORMAT`].
    pub format: String,
    /// Always [`MANIFEST_VERSION`].
    pub version: u32,
    /// Always [`ORIGIN_GENERIC`].
    pub origin: String,
    /// Environment name (every dataset's metadata carries the same).
    pub env: String,
    /// Environment version.
    pub env_version: String,
    /// Behaviour policy (every dataset's metadata carries the same).
    pub behaviour: GenericBehaviour,
    /// Shape of every dataset's rows.
    pub shape: DatasetShape,
    /// Steps of a full episode, when fixed.
    #[serde(default)]
    pub episode_len: Option<u64>,
    /// Train tasks.
    pub train: Vec<GenericEntry>,
    /// Test tasks.
    pub test: Vec<GenericEntry>,
    /// Version of the tool that wrote it.
    pub crate_version: String,
    /// `true` once every file is written and recorded; the last key of the file.
    pub complete: bool,
}

fn manifest_err(path: &Path, message: impl Into<String>) -> Error {
    Error::Manifest {
        path: path.display().to_string(),
        message: message.into(),
    }
}

/// A dataset name usable as a file stem: 1–128 of `A-Z a-z 0-9 . _ -`, not starting
/// with `.`.
fn check_name(at: &str, name: &str) -> Result<()> {
    let ok = !name.is_empty()
        && name.len() <= 128
        && !name.starts_with('.')
        && name
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || matches!(c, '.' | '_' | '-'));
    if ok {
        Ok(())
    } else {
        Err(Error::config(
            "name",
            format!("{at}.name = {name:?}"),
            "a dataset name usable as a file name: 1 to 128 of A-Z a-z 0-9 . _ -, not starting with `.`",
        ))
    }
}

impl GenericManifest {
    /// Checks the datasets of a collection before anything is written: every dataset
    /// generic, valid, of the same env, env version, behaviour and shape as `train[0]`, with
    /// names unique across both splits; at least one train dataset. Returns `train[0]`'s
    /// origin and shape. A writer that makes its directory (or takes its lock) first calls
    /// this before, so a refusal leaves nothing.
    pub fn check_datasets(
        train: &[Dataset],
        test: &[Dataset],
    ) -> Result<(GenericOrigin, DatasetShape)> {
        let first = train.first().ok_or_else(|| {
            Error::config(
                "train",
                0,
                "at least 1 train dataset (train and meta-train read the train split)",
            )
        })?;
        let origin = |ds: &Dataset, at: &str| -> Result<GenericOrigin> {
            ds.meta.generic().cloned().ok_or_else(|| {
                Error::config(
                    "datasets",
                    format!("{at}: dataset `{}` of the UAV network", ds.meta.name),
                    "generic datasets only (a UAV collection is written by mcqr-cli collect)",
                )
            })
        };
        let g0 = origin(first, "train[0]")?;
        let shape = first.shape();
        let mut names = std::collections::BTreeSet::new();
        for (split, list) in [("train", train), ("test", test)] {
            for (k, ds) in list.iter().enumerate() {
                let field = format!("{split}[{k}]");
                let g = origin(ds, &field)?;
                ds.validate().map_err(|e| Error::Dataset {
                    path: field.clone(),
                    message: e.to_string(),
                })?;
                check_name(&field, &ds.meta.name)?;
                if !names.insert(ds.meta.name.clone()) {
                    return Err(Error::config(
                        "name",
                        format!("{field}.name = {:?}", ds.meta.name),
                        "names unique across the train and test datasets",
                    ));
                }
                let differs = [
                    ("env", g.env != g0.env),
                    ("env_version", g.env_version != g0.env_version),
                    ("behaviour", g.behaviour != g0.behaviour),
                    ("episode_len", g.episode_len != g0.episode_len),
                    ("shape", ds.shape() != shape),
                ];
                if let Some((what, _)) = differs.iter().find(|(_, d)| *d) {
                    return Err(Error::config(
                        "datasets",
                        format!("{field} ({})", ds.meta.name),
                        format!(
                            "every dataset of a collection has train[0]'s `{what}` (env {} {}, behaviour {}, {:?})",
                            g0.env, g0.env_version, g0.behaviour.name, shape
                        ),
                    ));
                }
            }
        }
        Ok((g0, shape))
    }

    /// Writes a generic collection into `dir`: each dataset as `train/NAME.mcap` or
    /// `test/NAME.mcap` (atomically), then the manifest last. The datasets must pass
    /// [`GenericManifest::check_datasets`]. Refuses a `dir` that already holds a manifest
    /// unless `force` (the old manifest is then removed first, so a failure cannot leave it
    /// describing new files).
    pub fn write_collection(
        dir: &Path,
        train: &[Dataset],
        test: &[Dataset],
        force: bool,
    ) -> Result<GenericManifest> {
        let (g0, shape) = Self::check_datasets(train, test)?;
        let manifest_path = Manifest::path(dir);
        if manifest_path.symlink_metadata().is_ok() {
            if !force {
                return Err(Error::config(
                    "out",
                    dir.display(),
                    "a directory without a collection (it holds tasks.json; pass force to overwrite it)",
                ));
            }
            std::fs::remove_file(&manifest_path).map_err(|e| Error::Io {
                path: manifest_path.display().to_string(),
                source: e,
            })?;
        }
        let entries = |split: &str, list: &[Dataset]| -> Result<Vec<GenericEntry>> {
            let d = dir.join(split);
            std::fs::create_dir_all(&d).map_err(|e| Error::Io {
                path: d.display().to_string(),
                source: e,
            })?;
            crate::atomic::remove_stale_temps(&d)?;
            list.iter()
                .map(|ds| {
                    let file = format!("{split}/{}.mcap", ds.meta.name);
                    let path = dir.join(&file);
                    ds.write(&path)?;
                    let (sha256, bytes) = Manifest::file_sha256(&path)?;
                    Ok(GenericEntry {
                        name: ds.meta.name.clone(),
                        file,
                        seed: ds.meta.seed,
                        task: ds
                            .meta
                            .generic()
                            .map_or(serde_json::Value::Null, |g| g.task.clone()),
                        support: ds.support.len(),
                        query: ds.query.len(),
                        sha256,
                        bytes,
                    })
                })
                .collect()
        };
        let train = entries("train", train)?;
        let test = entries("test", test)?;
        let m = GenericManifest {
            format: MANIFEST_FORMAT.into(),
            version: MANIFEST_VERSION,
            origin: ORIGIN_GENERIC.into(),
            env: g0.env,
            env_version: g0.env_version,
            behaviour: g0.behaviour,
            shape,
            episode_len: g0.episode_len,
            train,
            test,
            crate_version: env!("CARGO_PKG_VERSION").into(),
            complete: true,
        };
        let text = serde_json::to_string_pretty(&m)
            .map_err(|e| manifest_err(&manifest_path, format!("cannot serialize: {e}")))?;
        crate::atomic::write_atomic(&manifest_path, (text + "\n").as_bytes())?;
        Ok(m)
    }

    /// Every entry, train then test.
    pub fn entries(&self) -> impl Iterator<Item = &GenericEntry> {
        self.train.iter().chain(&self.test)
    }

    /// Parses a generic manifest's JSON (`path` names the file in errors) and checks its
    /// own fields.
    fn from_value(path: &Path, v: serde_json::Value) -> Result<GenericManifest> {
        let m: GenericManifest = serde_path_to_error::deserialize(v).map_err(|e| {
            manifest_err(
                path,
                crate::textfile::short(format!("bad manifest: `{}`: {}", e.path(), e.inner())),
            )
        })?;
        let s = m.shape;
        for (field, n) in [
            ("shape.agents", s.agents),
            ("shape.obs_dim", s.obs_dim),
            ("shape.num_actions", s.num_actions),
        ] {
            if n == 0 {
                return Err(manifest_err(path, format!("`{field}` = 0; allowed: ≥ 1")));
            }
        }
        let mut files = std::collections::BTreeSet::new();
        for (split, entries) in [("train", &m.train), ("test", &m.test)] {
            for (k, e) in entries.iter().enumerate() {
                if !files.insert(e.file.as_str()) {
                    return Err(manifest_err(
                        path,
                        format!("`{split}[{k}].file` = {:?} is listed twice", e.file),
                    ));
                }
            }
        }
        Ok(m)
    }

    /// Reads, verifies (size, SHA-256) and fully checks entry `e`'s dataset, and that its
    /// metadata is the entry's and the manifest's.
    pub fn load_entry(&self, dir: &Path, e: &GenericEntry) -> Result<Dataset> {
        let (path, bytes) = checked_file(dir, &e.name, &e.file, e.bytes, &e.sha256)?;
        let ds = Dataset::from_bytes_at(&bytes, &path.display().to_string())?;
        let mut d = Vec::new();
        match ds.meta.generic() {
            None => d.push("it is a UAV dataset, the manifest is a generic collection's".into()),
            Some(g) => {
                let checks = [
                    ("name", ds.meta.name != e.name),
                    ("seed", ds.meta.seed != e.seed),
                    ("task", g.task != e.task),
                    ("env", g.env != self.env),
                    ("env_version", g.env_version != self.env_version),
                    ("behaviour", g.behaviour != self.behaviour),
                    ("episode_len", g.episode_len != self.episode_len),
                    ("shape", ds.shape() != self.shape),
                    (
                        "support/query rows",
                        (ds.support.len(), ds.query.len()) != (e.support, e.query),
                    ),
                ];
                d.extend(
                    checks
                        .iter()
                        .filter(|(_, differs)| *differs)
                        .map(|(what, _)| format!("its `{what}` differs from the manifest's")),
                );
            }
        }
        if d.is_empty() {
            Ok(ds)
        } else {
            Err(manifest_err(
                &path,
                format!(
                    "metadata does not match entry `{}`: {}",
                    e.name,
                    d.join("; ")
                ),
            ))
        }
    }
}

/// A collection directory of either kind, as its manifest describes it.
#[derive(Debug, Clone, PartialEq)]
pub enum Collection {
    /// The UAV network's (`mcqr-cli collect`).
    Uav(Manifest),
    /// Another environment's (the Python writer and recorder).
    Generic(GenericManifest),
}

impl Collection {
    /// Reads `DIR/tasks.json` of either kind and checks its format, version and
    /// completion flag; returns it with the SHA-256 of the manifest's bytes.
    pub fn read_with_sha256(dir: &Path) -> Result<(Collection, String)> {
        let path = Manifest::path(dir);
        let generic = crate::textfile::read_bytes_bounded(&path, MANIFEST_FILE, MAX_MANIFEST_BYTES)
            .ok()
            .and_then(|b| Some((serde_json::from_slice::<serde_json::Value>(&b).ok()?, b)))
            .filter(|(v, _)| v.get("origin").and_then(|o| o.as_str()) == Some(ORIGIN_GENERIC));
        let Some((v, bytes)) = generic else {
            // Missing, unreadable or not generic: the UAV reader says what it is.
            let (m, sha) = Manifest::read_with_sha256(dir)?;
            return Ok((Collection::Uav(m), sha));
        };
        crate::manifest::check_header(&path, &v)?;
        let m = GenericManifest::from_value(&path, v)?;
        Ok((Collection::Generic(m), sha256_hex(&bytes)))
    }

    /// [`Collection::read_with_sha256`] without the hash.
    pub fn read(dir: &Path) -> Result<Collection> {
        Ok(Self::read_with_sha256(dir)?.0)
    }

    /// The shape of the collection's rows.
    pub fn shape(&self) -> DatasetShape {
        match self {
            Collection::Uav(m) => DatasetShape {
                agents: m.config.uavs as usize,
                obs_dim: m.config.obs_dim(),
                state_dim: 0,
                num_actions: m.config.num_actions(),
            },
            Collection::Generic(g) => g.shape,
        }
    }

    /// The collection of `dir` and its train datasets, verified (training's input).
    pub fn load_train(dir: &Path) -> Result<(Collection, Vec<Dataset>)> {
        match Self::read(dir)? {
            Collection::Uav(_) => {
                let (m, data) = Manifest::load_train(dir)?;
                Ok((Collection::Uav(m), data))
            }
            Collection::Generic(m) => {
                let data = load_train_entries(dir, &m.train, |e| m.load_entry(dir, e))?;
                Ok((Collection::Generic(m), data))
            }
        }
    }

    /// Paths of the listed files, train then test.
    pub fn files(&self, dir: &Path) -> Vec<PathBuf> {
        match self {
            Collection::Uav(m) => m.entries().map(|e| e.path(dir)).collect(),
            Collection::Generic(m) => m.entries().map(|e| dir.join(&e.file)).collect(),
        }
    }
}
