//! `load_dataset` (a dataset MCAP file as numpy arrays plus its metadata) and
//! `collect_dataset` (write one with a cheap behaviour), over `uav_env::Dataset`.

use numpy::{PyArray1, PyArrayMethods};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use uav_env::{
    Behaviour, Dataset, DatasetError as RsDatasetError, Manifest, SplitSizes, Transitions,
    dataset::Origin,
};

use crate::args::{Query, Seed, Support, TestTasks, TrainTasks, path_of};
use crate::config::PyEnvConfig;
use crate::convert;
use crate::errors::{DatasetError, FileError, IntoPyResult, config_err, new_err};
use crate::task::PyTask;

pub(crate) fn dataset_err(e: RsDatasetError) -> PyErr {
    let path = e.path().to_string();
    match e {
        RsDatasetError::Io { .. } => new_err::<FileError>(e.to_string(), Some("path"), Some(&path)),
        _ => new_err::<DatasetError>(e.to_string(), None, Some(&path)),
    }
}

/// A flat Rust vector as a numpy array of `shape`, without copying the data.
fn shaped<'py, T: numpy::Element>(
    py: Python<'py>,
    v: Vec<T>,
    shape: &[usize],
) -> PyResult<Bound<'py, PyAny>> {
    let flat = PyArray1::from_vec(py, v);
    if shape.len() == 1 {
        Ok(flat.into_any())
    } else {
        Ok(flat.reshape(shape)?.into_any())
    }
}

/// A `u8` 0/1 column as a numpy bool array (a view: no copy).
fn bools<'py>(py: Python<'py>, v: Vec<u8>, shape: &[usize]) -> PyResult<Bound<'py, PyAny>> {
    shaped(py, v, shape)?.call_method1("view", ("bool",))
}

/// One split as a dict of numpy arrays.
fn split<'py>(py: Python<'py>, t: Transitions, uav: bool) -> PyResult<Bound<'py, PyDict>> {
    let (n, a, od) = (t.len(), t.agents, t.obs_dim);
    let d = PyDict::new(py);
    d.set_item("obs", shaped(py, t.obs, &[n, a, od])?)?;
    // int64: what torch/numpy indexing wants (the file stores uint32).
    let actions: Vec<i64> = t.actions.iter().map(|&x| x as i64).collect();
    d.set_item("actions", shaped(py, actions, &[n, a])?)?;
    d.set_item("reward", shaped(py, t.reward, &[n])?)?;
    d.set_item("next_obs", shaped(py, t.next_obs, &[n, a, od])?)?;
    d.set_item("done", bools(py, t.done, &[n])?)?;
    // The UAV step info, in UAV datasets only.
    if uav || !t.power_w.is_empty() {
        d.set_item("power_w", shaped(py, t.power_w, &[n, a])?)?;
        d.set_item("in_risk", bools(py, t.in_risk, &[n, a])?)?;
        d.set_item("penalty", bools(py, t.penalty, &[n, a])?)?;
        d.set_item("served", shaped(py, t.served, &[n, a])?)?;
    }
    let sd = t.state_dim;
    d.set_item("state", shaped(py, t.state, &[n, sd])?)?;
    d.set_item("next_state", shaped(py, t.next_state, &[n, sd])?)?;
    Ok(d)
}

/// Reads a dataset MCAP file (design §3) with the Rust reader.
///
/// Returns `{"support": split, "query": split, "meta": dict, "shape": dict, "config":
/// EnvConfig | None, "task": Task | None}` where each split holds numpy arrays: `obs`,
/// `next_obs` (n, agents, obs_dim) float32; `actions` (n, agents) int64; `reward` (n,)
/// float32; `done` (n,) bool; `state`, `next_state` (n, state_dim) float32 (state_dim 0
/// when none is stored); and, in UAV datasets only, `power_w` (n, uavs) float32;
/// `in_risk`, `penalty` (n, uavs) bool; `served` (n, uavs) int32 (−1 for none). `meta`
/// holds name, seed, support_start, query_start, format_version, crate_version and the
/// origin: config, task, behaviour (UAV; `config` and `task` are also given as objects)
/// or env, env_version, task, behaviour, num_actions, episode_len (generic; `config` and
/// `task` are then None). `shape` holds agents, obs_dim, state_dim, num_actions. Bad files raise `DatasetError`
/// (truncated, corrupted, foreign MCAP, other format version); missing ones `FileError`.
#[pyfunction]
pub(crate) fn load_dataset<'py>(
    py: Python<'py>,
    path: &Bound<'py, PyAny>,
) -> PyResult<Bound<'py, PyDict>> {
    let path = path_of("path", path)?;
    let ds = py.detach(|| Dataset::read(&path)).map_err(dataset_err)?;
    let shape = ds.shape();
    let uav = ds.is_uav();
    let Dataset {
        meta,
        support,
        query,
    } = ds;
    let out = PyDict::new(py);
    let shape_v = serde_json::to_value(shape).map_err(|e| config_err("shape", e.to_string()))?;
    out.set_item("shape", convert::to_py(py, &shape_v)?)?;
    let meta_v = serde_json::to_value(&meta).map_err(|e| config_err("meta", e.to_string()))?;
    match meta.origin {
        Origin::Uav(u) => {
            out.set_item("config", PyEnvConfig { inner: u.config })?;
            out.set_item("task", PyTask { inner: u.task })?;
        }
        Origin::Generic(_) => {
            // A generic dataset's task is free JSON: it is `meta["task"]`.
            out.set_item("config", py.None())?;
            out.set_item("task", py.None())?;
        }
    }
    out.set_item("meta", convert::to_py(py, &meta_v)?)?;
    out.set_item("support", split(py, support, uav)?)?;
    out.set_item("query", split(py, query, uav)?)?;
    Ok(out)
}

/// A dataset path that may be written: refused if something that is not a regular file is
/// there, and if a file is there and `force` is false.
pub(crate) fn check_mcap_target(path: &std::path::Path, force: bool) -> PyResult<()> {
    if let Ok(m) = std::fs::symlink_metadata(path) {
        let s = path.display().to_string();
        if !m.file_type().is_file() {
            return Err(new_err::<FileError>(
                format!("`path` = {s} exists and is not a regular file; give a new .mcap path"),
                Some("path"),
                Some(&s),
            ));
        }
        if !force {
            return Err(new_err::<FileError>(
                format!("`path` = {s} already exists; pass force=True to overwrite it"),
                Some("path"),
                Some(&s),
            ));
        }
    }
    Ok(())
}

/// Collects a task's dataset with a cheap behaviour (`"random"`, `"det"`,
/// `"eps-det:ε"`) and writes it to `path` (design §3): `support` then `query` transitions
/// of experience, deterministic in (config, task, behaviour, seed). Refuses an existing
/// `path` unless `force` (and never writes over something that is not a regular file).
#[pyfunction]
#[pyo3(signature = (path, task, behaviour="det", seed=Seed(0), support=Support(3000), query=Query(3000), config=None, name=None, force=false))]
#[allow(clippy::too_many_arguments)]
pub(crate) fn collect_dataset(
    py: Python<'_>,
    path: &Bound<'_, PyAny>,
    task: PyTask,
    behaviour: &str,
    seed: Seed,
    support: Support,
    query: Query,
    config: Option<PyEnvConfig>,
    name: Option<String>,
    force: bool,
) -> PyResult<()> {
    let path = path_of("path", path)?;
    if let Some(n) = name.as_deref().filter(|n| n.trim().is_empty()) {
        return Err(config_err(
            "name",
            format!("`name` = {n:?}; allowed: a non-empty string (or None: the file's stem)"),
        ));
    }
    check_mcap_target(&path, force)?;
    let cfg = PyEnvConfig::or_paper(config);
    let behaviour = offline_behaviour(behaviour)?;
    let sizes = SplitSizes {
        support: support.0,
        query: query.0,
    };
    let name = name.unwrap_or_else(|| {
        path.file_stem()
            .map_or_else(|| "dataset".into(), |s| s.to_string_lossy().into_owned())
    });
    let task = task.inner;
    py.detach(|| -> PyResult<()> {
        let ds = Dataset::collect(name, &cfg, &task, &behaviour, seed.0, sizes).py()?;
        ds.write(&path).map_err(dataset_err)
    })
}

/// Collects a whole collection with a cheap behaviour (`"random"`, `"det"`,
/// `"eps-det:ε"`) into `out`, as `mcqr-cli collect` lays it out: `train/train-NNN.mcap`,
/// `test/test-NNN.mcap` and, last, the manifest `tasks.json` (format `mcqr-tasks` v2, with
/// every file's SHA-256). Tasks are sampled from `seed` as the CLI samples them. With
/// `collection_penalty`, rewards are computed under that penalty and recorded as such
/// (design §3). Refuses an `out` that already holds a manifest unless `force`, and one that
/// another writer (this module or `mcqr-cli collect`) holds the lock of, even with `force`.
/// Returns the manifest as a dict.
#[pyfunction]
#[pyo3(signature = (out, *, train_tasks=TrainTasks(10), test_tasks=TestTasks(100), behaviour="eps-det:0.3", seed=Seed(0), support=Support(3000), query=Query(3000), config=None, collection_penalty=None, force=false))]
#[allow(clippy::too_many_arguments)]
pub(crate) fn collect_collection<'py>(
    py: Python<'py>,
    out: &Bound<'py, PyAny>,
    train_tasks: TrainTasks,
    test_tasks: TestTasks,
    behaviour: &str,
    seed: Seed,
    support: Support,
    query: Query,
    config: Option<PyEnvConfig>,
    collection_penalty: Option<&Bound<'py, PyAny>>,
    force: bool,
) -> PyResult<Bound<'py, PyAny>> {
    let dir = path_of("out", out)?;
    let cfg = PyEnvConfig::or_paper(config);
    let behaviour = offline_behaviour(behaviour)?;
    let penalty = match collection_penalty {
        Some(p) if !p.is_none() => {
            let v = crate::args::real("collection_penalty", p)?;
            if !(v.is_finite() && v >= 0.0) {
                return Err(config_err(
                    "collection_penalty",
                    format!(
                        "invalid value for `collection_penalty` = {v}: must be a finite number ≥ 0"
                    ),
                ));
            }
            // The rewards are computed under it: they must be finite too.
            let mut c = cfg.clone();
            c.penalty = v;
            if let Err(e) = c.validate() {
                return Err(config_err(
                    "collection_penalty",
                    format!("invalid value for `collection_penalty` = {v}: {e}"),
                ));
            }
            Some(v)
        }
        _ => None,
    };
    let manifest_path = Manifest::path(&dir);
    // The lock `mcqr-cli collect` holds: a running collection is never replaced, with or
    // without `force`.
    let lock = uav_env::lock::CollectLock::acquire(&dir, "out").py()?;
    if manifest_path.exists() && !force {
        let s = manifest_path.display().to_string();
        return Err(new_err::<FileError>(
            format!("`out` already holds a collection ({s}); pass force=True to overwrite it"),
            Some("out"),
            Some(&s),
        ));
    }
    let sizes = SplitSizes {
        support: support.0,
        query: query.0,
    };
    let m = py
        .detach(|| -> uav_env::Result<Manifest> {
            if manifest_path.exists() {
                // Overwriting: the old manifest goes first, so a failure cannot leave it
                // describing new files.
                std::fs::remove_file(&manifest_path).map_err(|e| uav_env::Error::Io {
                    path: manifest_path.display().to_string(),
                    source: e,
                })?;
            }
            let (train, test) = Manifest::sample_tasks(&cfg, train_tasks.0, test_tasks.0, seed.0);
            let mut m = Manifest::plan(seed.0, behaviour, sizes, "sampled", cfg, train, test);
            m.collection_penalty = penalty;
            m.collect_cheap(&dir)?;
            drop(lock);
            Ok(m)
        })
        .py()?;
    let v = serde_json::to_value(&m).map_err(|e| config_err("manifest", e.to_string()))?;
    convert::to_py(py, &v)
}

/// The `behaviour` argument: a behaviour that needs no learner.
fn offline_behaviour(behaviour: &str) -> PyResult<Behaviour> {
    let behaviour: Behaviour = behaviour.parse().py()?;
    if matches!(behaviour, Behaviour::Dqn { .. }) {
        return Err(config_err(
            "behaviour",
            "the dqn behaviour is trained by the learner (mcqr-cli collect); allowed here: random, det, eps-det:ε",
        ));
    }
    Ok(behaviour)
}
