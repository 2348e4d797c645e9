//! Writers of generic datasets (any environment's shape) and of generic collections, the
//! native half of `mcqr_env.write_dataset`, `DatasetWriter` and `write_collection`
//! (`python/mcqr_env/datasets.py` checks and converts the arrays first).

use numpy::{PyReadonlyArray1, PyReadonlyArray2, PyReadonlyArray3, PyUntypedArrayMethods};
use pyo3::conversion::FromPyObjectOwned;
use pyo3::prelude::*;
use pyo3::types::PyDict;
use uav_env::dataset::{GenericBehaviour, GenericOrigin, Origin};
use uav_env::{Dataset, DatasetMeta, GenericManifest, Transitions};

use crate::args::path_of;
use crate::convert;
use crate::dataset::{check_mcap_target, dataset_err};
use crate::errors::{FileError, IntoPyResult, ShapeError, config_err, new_err};

/// Column `key` of split dict `d`, as the numpy type `T`.
fn column<'py, T: FromPyObjectOwned<'py>>(
    d: &Bound<'py, PyDict>,
    split: &str,
    key: &str,
) -> PyResult<T> {
    let v = d.get_item(key)?.ok_or_else(|| {
        new_err::<ShapeError>(format!("`{split}` lacks column `{key}`"), Some(key), None)
    })?;
    v.extract::<T>().map_err(|_| {
        new_err::<ShapeError>(
            format!("`{split}.{key}`: an array of the wrong dtype or number of dimensions"),
            Some(key),
            None,
        )
    })
}

/// One split dict (arrays already converted by the Python side) as transitions.
fn transitions(d: &Bound<'_, PyDict>, split: &str) -> PyResult<Transitions> {
    let obs: PyReadonlyArray3<f32> = column(d, split, "obs")?;
    let next_obs: PyReadonlyArray3<f32> = column(d, split, "next_obs")?;
    let actions: PyReadonlyArray2<u32> = column(d, split, "actions")?;
    let reward: PyReadonlyArray1<f32> = column(d, split, "reward")?;
    let done: PyReadonlyArray1<bool> = column(d, split, "done")?;
    let shape = obs.shape();
    let (agents, obs_dim) = (shape[1], shape[2]);
    let state = match d.get_item("state")? {
        Some(v) if !v.is_none() => Some((
            column::<PyReadonlyArray2<f32>>(d, split, "state")?,
            column::<PyReadonlyArray2<f32>>(d, split, "next_state")?,
        )),
        _ => None,
    };
    let state_dim = state.as_ref().map_or(0, |(s, _)| s.shape()[1]);
    let vec = |a: &PyReadonlyArray3<f32>| a.as_array().iter().copied().collect::<Vec<f32>>();
    let mut t = Transitions::new(agents, obs_dim).with_state_dim(state_dim);
    t.obs = vec(&obs);
    t.next_obs = vec(&next_obs);
    t.actions = actions.as_array().iter().copied().collect();
    t.reward = reward.as_array().iter().copied().collect();
    t.done = done.as_array().iter().map(|&b| b as u8).collect();
    if let Some((s, ns)) = state {
        t.state = s.as_array().iter().copied().collect();
        t.next_state = ns.as_array().iter().copied().collect();
    }
    t.validate()
        .map_err(|e| new_err::<ShapeError>(format!("`{split}`: {e}"), None, None))?;
    Ok(t)
}

/// The metadata JSON the Python side built (keys checked there) as a generic meta.
fn meta_of(json: &str) -> PyResult<DatasetMeta> {
    let v: serde_json::Value =
        serde_json::from_str(json).map_err(|e| config_err("meta", format!("`meta`: {e}")))?;
    let s = |k: &str| -> PyResult<String> {
        v.get(k)
            .and_then(|x| x.as_str())
            .map(str::to_string)
            .ok_or_else(|| config_err(k, format!("`meta[{k:?}]` must be a string")))
    };
    let u = |k: &str| -> PyResult<u64> {
        v.get(k)
            .and_then(|x| x.as_u64())
            .ok_or_else(|| config_err(k, format!("`meta[{k:?}]` must be an integer ≥ 0")))
    };
    let behaviour: GenericBehaviour =
        serde_json::from_value(v.get("behaviour").cloned().unwrap_or_default())
            .map_err(|e| config_err("behaviour", format!("`meta[\"behaviour\"]`: {e}")))?;
    let episode_len = match v.get("episode_len") {
        None | Some(serde_json::Value::Null) => None,
        Some(_) => Some(u("episode_len")?),
    };
    let origin = GenericOrigin {
        env: s("env")?,
        env_version: s("env_version")?,
        task: v.get("task").cloned().unwrap_or_default(),
        behaviour,
        num_actions: u("num_actions")? as usize,
        episode_len,
    };
    Ok(DatasetMeta::with_origin(
        s("name")?,
        Origin::Generic(origin),
        u("seed")?,
    ))
}

/// A generic dataset from its split dicts and metadata JSON.
fn dataset_of(
    support: &Bound<'_, PyDict>,
    query: &Bound<'_, PyDict>,
    meta: &str,
) -> PyResult<Dataset> {
    Ok(Dataset {
        meta: meta_of(meta)?,
        support: transitions(support, "support")?,
        query: transitions(query, "query")?,
    })
}

/// Writes one generic dataset (atomically: nothing at `path` unless it is whole).
#[pyfunction]
#[pyo3(signature = (path, support, query, meta, force=false))]
pub(crate) fn _write_generic(
    py: Python<'_>,
    path: &Bound<'_, PyAny>,
    support: &Bound<'_, PyDict>,
    query: &Bound<'_, PyDict>,
    meta: &str,
    force: bool,
) -> PyResult<()> {
    let path = path_of("path", path)?;
    check_mcap_target(&path, force)?;
    let ds = dataset_of(support, query, meta)?;
    py.detach(|| ds.write(&path)).map_err(dataset_err)
}

/// Writes a generic collection (train and test datasets, then `tasks.json`); returns the
/// manifest as a dict.
#[pyfunction]
#[pyo3(signature = (out, train, test, force=false))]
pub(crate) fn _write_generic_collection<'py>(
    py: Python<'py>,
    out: &Bound<'py, PyAny>,
    train: Vec<(Bound<'py, PyDict>, Bound<'py, PyDict>, String)>,
    test: Vec<(Bound<'py, PyDict>, Bound<'py, PyDict>, String)>,
    force: bool,
) -> PyResult<Bound<'py, PyAny>> {
    let dir = path_of("out", out)?;
    let all = |list: &[(Bound<'py, PyDict>, Bound<'py, PyDict>, String)]| {
        list.iter()
            .map(|(s, q, m)| dataset_of(s, q, m))
            .collect::<PyResult<Vec<_>>>()
    };
    let (train, test) = (all(&train)?, all(&test)?);
    // Refused datasets leave no directory and no lock behind.
    GenericManifest::check_datasets(&train, &test).py()?;
    std::fs::create_dir_all(&dir).map_err(|e| {
        let s = dir.display().to_string();
        new_err::<FileError>(format!("`out` = {s}: {e}"), Some("out"), Some(&s))
    })?;
    // The lock `mcqr-cli collect` and `collect_collection` hold: no two writers at once.
    let lock = uav_env::lock::CollectLock::acquire(&dir, "out").py()?;
    let m = py
        .detach(|| GenericManifest::write_collection(&dir, &train, &test, force))
        .py()?;
    drop(lock);
    let v = serde_json::to_value(&m).map_err(|e| config_err("manifest", e.to_string()))?;
    convert::to_py(py, &v)
}
