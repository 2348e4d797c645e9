//! What `fit`, `meta_fit` and `finetune` train on: a collection directory, dataset files,
//! datasets loaded by `mcqr_env.load_dataset`, or numpy arrays, resolved into the
//! learner's [`TaskData`] and the networks' shape.

use std::path::{Path, PathBuf};

use cqr_learn::TaskData;
use numpy::{PyReadonlyArrayDyn, PyUntypedArrayMethods};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList, PyString, PyTuple};
use uav_env::{Collection, Dataset, DatasetError, DatasetShape, Transitions};

use crate::errors::{data_err, env_err};

/// The shape every network of a run is built for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct Shape {
    /// Agents per row.
    pub agents: usize,
    /// Length of one agent's observation.
    pub obs_dim: usize,
    /// Actions per agent.
    pub num_actions: usize,
}

impl std::fmt::Display for Shape {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{} agents × obs_dim {} × {} actions",
            self.agents, self.obs_dim, self.num_actions
        )
    }
}

impl From<DatasetShape> for Shape {
    fn from(s: DatasetShape) -> Self {
        Self {
            agents: s.agents,
            obs_dim: s.obs_dim,
            num_actions: s.num_actions,
        }
    }
}

/// The shape of a dataset read from a file (UAV or generic).
fn dataset_shape(d: &Dataset) -> Shape {
    d.shape().into()
}

/// Resolved training data.
#[derive(Debug)]
pub(crate) struct Data {
    /// The tasks, in the order given (a collection's: its manifest's order).
    pub tasks: Vec<TaskData>,
    /// The networks' shape.
    pub shape: Shape,
    /// For a collection directory, its identity as `mcqr-cli` records it in a run's
    /// `config.json` (the SHA-256 of its `tasks.json`), so that the two runs' files agree.
    pub id: Option<String>,
}

/// A dataset reader error as a `DataError` naming argument `field` and the file.
pub(crate) fn dataset_err(e: &DatasetError, field: &str) -> PyErr {
    data_err(field, e.to_string(), Some(e.path()))
}

/// A `str` or `os.PathLike` as a path, or `None` for anything else.
fn as_path(obj: &Bound<'_, PyAny>) -> PyResult<Option<PathBuf>> {
    if obj.is_instance_of::<PyString>() {
        return Ok(Some(PathBuf::from(obj.extract::<String>()?)));
    }
    if obj.hasattr("__fspath__")? {
        let p = obj.call_method0("__fspath__")?;
        return Ok(Some(PathBuf::from(p.extract::<String>()?)));
    }
    Ok(None)
}

/// The train tasks of a collection directory (UAV or generic) through its verified
/// manifest, as `mcqr-cli train --data DIR` loads them.
fn collection(dir: &Path, field: &str) -> PyResult<Data> {
    let (m, sets) = Collection::load_train(dir).map_err(|e| env_err(&e, field))?;
    let (_, sha) = Collection::read_with_sha256(dir).map_err(|e| env_err(&e, field))?;
    let shape = m.shape().into();
    Ok(Data {
        tasks: sets.into_iter().map(TaskData::from).collect(),
        shape,
        id: Some(format!("tasks.json sha256 {sha}")),
    })
}

/// One task: a dataset file, a dataset dict or a dict of arrays.
fn one_task(
    py: Python<'_>,
    obj: &Bound<'_, PyAny>,
    field: &str,
    k: usize,
    num_actions: Option<usize>,
) -> PyResult<(TaskData, Option<Shape>)> {
    if let Some(path) = as_path(obj)? {
        if path.is_dir() {
            return Err(data_err(
                field,
                format!(
                    "{field}[{k}] = {}: a directory; a list holds dataset files or dicts (pass a collection directory alone)",
                    path.display()
                ),
                Some(&path.display().to_string()),
            ));
        }
        let d = py
            .detach(|| Dataset::read(&path))
            .map_err(|e| dataset_err(&e, field))?;
        let shape = dataset_shape(&d);
        return Ok((TaskData::from(d), Some(shape)));
    }
    let Ok(dict) = obj.cast::<PyDict>() else {
        return Err(data_err(
            field,
            format!(
                "{field}[{k}]: got {}; allowed a dataset file path, a dict from mcqr_env.load_dataset ({{'support': …, 'query': …}}) or a dict of arrays (obs, actions, reward, next_obs, done)",
                obj.get_type().name()?
            ),
            None,
        ));
    };
    let name = match dict.get_item("meta")? {
        Some(meta) => match meta.get_item("name") {
            Ok(n) => n.extract::<String>()?,
            Err(_) => format!("task-{k:03}"),
        },
        None => match dict.get_item("name")? {
            Some(n) => n.extract::<String>()?,
            None => format!("task-{k:03}"),
        },
    };
    let (support, query) = match (dict.get_item("support")?, dict.get_item("query")?) {
        (Some(s), Some(q)) => (
            arrays(&s, &format!("{field}[{k}]['support']"))?,
            arrays(&q, &format!("{field}[{k}]['query']"))?,
        ),
        (None, None) => {
            // One set of arrays: it is the support split and the query split.
            let t = arrays(dict.as_any(), &format!("{field}[{k}]"))?;
            (t.clone(), t)
        }
        _ => {
            return Err(data_err(
                field,
                format!("{field}[{k}]: give both 'support' and 'query', or neither"),
                None,
            ));
        }
    };
    let actions = match num_actions {
        Some(a) => Some(a),
        None => dict_num_actions(py, dict)?,
    };
    let shape = actions.map(|num_actions| Shape {
        agents: support.agents,
        obs_dim: support.obs_dim,
        num_actions,
    });
    Ok((
        TaskData {
            name,
            support,
            query,
        },
        shape,
    ))
}

/// The number of actions a dataset dict states: its `num_actions`, or that of the
/// metadata in its `meta` (a dict from `mcqr_env.load_dataset`, UAV or generic).
fn dict_num_actions(py: Python<'_>, dict: &Bound<'_, PyDict>) -> PyResult<Option<usize>> {
    if let Some(a) = dict.get_item("num_actions")? {
        return Ok(Some(a.extract()?));
    }
    let Some(meta) = dict.get_item("meta")? else {
        return Ok(None);
    };
    let json: String = py
        .import("json")?
        .call_method1("dumps", (meta,))?
        .extract()?;
    Ok(serde_json::from_str::<uav_env::DatasetMeta>(&json)
        .ok()
        .map(|m| m.num_actions()))
}

/// A numpy array (or anything `numpy.asarray` takes) of `dtype`, C-contiguous.
fn array<'py, T: numpy::Element + Clone>(
    d: &Bound<'py, PyAny>,
    key: &str,
    dtype: &str,
    kinds: &str,
    at: &str,
) -> PyResult<(Vec<T>, Vec<usize>)> {
    let py = d.py();
    let x = d.get_item(key).map_err(|_| {
        data_err(
            key,
            format!("{at}: no '{key}' array; give obs, actions, reward, next_obs and done"),
            None,
        )
    })?;
    let np = py.import("numpy")?;
    let raw = np.call_method1("asarray", (x,))?;
    let kind: String = raw.getattr("dtype")?.getattr("kind")?.extract()?;
    if !kinds.contains(kind.as_str()) {
        return Err(data_err(
            key,
            format!(
                "{at}['{key}']: dtype {} not allowed (kinds {kinds:?})",
                raw.getattr("dtype")?.str()?
            ),
            None,
        ));
    }
    let a = np.call_method1("ascontiguousarray", (raw, dtype))?;
    let a: PyReadonlyArrayDyn<'py, T> = a.extract()?;
    let shape = a.shape().to_vec();
    Ok((a.as_slice()?.to_vec(), shape))
}

/// A split from a dict of arrays: `obs`, `next_obs` (n, agents, obs_dim) numbers,
/// `actions` (n, agents) non-negative integers, `reward` (n,) numbers and `done` (n,)
/// booleans or 0/1 integers. The UAV env's step info columns stay empty, as in a generic
/// dataset: the learners do not read them.
fn arrays(d: &Bound<'_, PyAny>, at: &str) -> PyResult<Transitions> {
    let (obs, os) = array::<f32>(d, "obs", "float32", "fiu", at)?;
    let (next_obs, ns) = array::<f32>(d, "next_obs", "float32", "fiu", at)?;
    let (actions, acs) = array::<i64>(d, "actions", "int64", "iu", at)?;
    let (reward, rs) = array::<f32>(d, "reward", "float32", "fiub", at)?;
    let (done, ds) = array::<i64>(d, "done", "int64", "iub", at)?;
    let shape_err = |key: &str, got: &[usize], want: String| {
        data_err(
            key,
            format!("{at}['{key}']: shape {got:?}, expected {want}"),
            None,
        )
    };
    let [n, agents, obs_dim] = os[..] else {
        return Err(shape_err("obs", &os, "(n, agents, obs_dim)".into()));
    };
    if n == 0 {
        return Err(data_err("obs", format!("{at}: 0 rows; at least 1"), None));
    }
    if agents == 0 || obs_dim == 0 {
        return Err(shape_err(
            "obs",
            &os,
            "(n, agents, obs_dim) with agents ≥ 1 and obs_dim ≥ 1".into(),
        ));
    }
    if ns != os {
        return Err(shape_err("next_obs", &ns, format!("{os:?} (as obs)")));
    }
    if acs != [n, agents] {
        return Err(shape_err("actions", &acs, format!("[{n}, {agents}]")));
    }
    if rs != [n] {
        return Err(shape_err("reward", &rs, format!("[{n}]")));
    }
    if ds != [n] {
        return Err(shape_err("done", &ds, format!("[{n}]")));
    }
    let actions = actions
        .iter()
        .enumerate()
        .map(|(i, &a)| {
            u32::try_from(a).map_err(|_| {
                data_err(
                    "actions",
                    format!(
                        "{at}['actions'][{}, {}] = {a}: allowed 0..num_actions",
                        i / agents,
                        i % agents
                    ),
                    None,
                )
            })
        })
        .collect::<PyResult<Vec<u32>>>()?;
    let done = done
        .iter()
        .enumerate()
        .map(|(i, &x)| match x {
            0 | 1 => Ok(x as u8),
            _ => Err(data_err(
                "done",
                format!("{at}['done'][{i}] = {x}: allowed 0 or 1 (or booleans)"),
                None,
            )),
        })
        .collect::<PyResult<Vec<u8>>>()?;
    Ok(Transitions {
        obs,
        actions,
        reward,
        next_obs,
        done,
        ..Transitions::new(agents, obs_dim)
    })
}

/// Resolves `data` (argument `field`): a collection directory, a dataset file, a dict, or a
/// list of files and dicts. `num_actions` is needed for arrays that do not state it.
pub(crate) fn resolve(
    py: Python<'_>,
    data: &Bound<'_, PyAny>,
    field: &str,
    num_actions: Option<usize>,
) -> PyResult<Data> {
    if let Some(path) = as_path(data)?
        && path.is_dir()
    {
        let d = py.detach(|| collection(&path, field))?;
        if let Some(a) = num_actions
            && a != d.shape.num_actions
        {
            return Err(crate::errors::config_err(
                "num_actions",
                format!(
                    "num_actions = {a}, but the collection's env has {}; leave it out",
                    d.shape.num_actions
                ),
            ));
        }
        return Ok(d);
    }
    let items: Vec<Bound<'_, PyAny>> =
        if data.is_instance_of::<PyList>() || data.is_instance_of::<PyTuple>() {
            data.try_iter()?.collect::<PyResult<_>>()?
        } else {
            vec![data.clone()]
        };
    if items.is_empty() {
        return Err(data_err(
            field,
            format!("{field}: an empty list; at least one dataset"),
            None,
        ));
    }
    let mut tasks = Vec::with_capacity(items.len());
    let mut shape: Option<Shape> = None;
    for (k, item) in items.iter().enumerate() {
        let (t, s) = one_task(py, item, field, k, num_actions)?;
        if let Some(split) = [("support", &t.support), ("query", &t.query)]
            .into_iter()
            .find(|(_, x)| x.is_empty())
        {
            return Err(data_err(
                field,
                format!(
                    "{field}[{k}] (`{}`): its {} split is empty; every split needs at least 1 row",
                    t.name, split.0
                ),
                None,
            ));
        }
        let s = s.unwrap_or(Shape {
            agents: t.support.agents,
            obs_dim: t.support.obs_dim,
            num_actions: 0,
        });
        if let Some(first) = shape
            && (first != s && s.num_actions != 0
                || (first.agents, first.obs_dim) != (s.agents, s.obs_dim))
        {
            return Err(data_err(
                field,
                format!(
                    "{field}[{k}] (`{}`) has {s}, but {field}[0] has {first}: every task needs one shape",
                    t.name
                ),
                None,
            ));
        }
        if shape.is_none_or(|f| f.num_actions == 0) {
            shape = Some(s);
        }
        tasks.push(t);
    }
    let shape = shape.expect("at least one task");
    if shape.num_actions == 0 {
        return Err(crate::errors::config_err(
            "num_actions",
            "num_actions: arrays do not say how many actions each agent has; pass num_actions=…",
        ));
    }
    Ok(Data {
        tasks,
        shape,
        id: None,
    })
}
