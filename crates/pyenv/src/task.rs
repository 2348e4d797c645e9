//! `Task` (one network layout of the meta-learning distribution), task sampling and task
//! list files.

use pyo3::prelude::*;
use pyo3::types::{PyDict, PyTuple};
use uav_env::{Task, TaskDistribution, TaskList};

use crate::args::{Count, Seed, path_of, real, u32_of};
use crate::config::{PyEnvConfig, is_json, write_text};
use crate::convert;
use crate::errors::{IntoPyResult, task_err};

/// Extracts a list of `(x, y)` cells.
fn cells(field: &str, v: &Bound<'_, PyAny>) -> PyResult<Vec<[u32; 2]>> {
    let items = v.try_iter().map_err(|_| {
        task_err(
            field,
            format!("`{field}` must be a sequence of (x, y) cells"),
        )
    })?;
    let mut out = Vec::new();
    for (k, item) in items.enumerate() {
        out.push(
            cell(&format!("{field}[{k}]"), &item?)
                .map_err(|e| Python::attach(|py| task_err(field, e.value(py).to_string())))?,
        );
    }
    Ok(out)
}

/// Extracts one `(x, y)` cell.
fn cell(what: &str, v: &Bound<'_, PyAny>) -> PyResult<[u32; 2]> {
    let xs = v
        .try_iter()
        .map_err(|_| task_err(what, format!("`{what}` must be an (x, y) pair of integers")))?
        .collect::<PyResult<Vec<_>>>()?;
    if xs.len() != 2 {
        return Err(task_err(
            what,
            format!("`{what}` must be an (x, y) pair, got {} values", xs.len()),
        ));
    }
    Ok([u32_of(what, &xs[0])?, u32_of(what, &xs[1])?])
}

/// One environment of the task distribution: device cells, risk-region origin (i, j) and
/// λ (the weight of transmit power in the reward), plus optional per-device AoI weights.
/// A task is checked against its config when an environment is built from it (or by
/// `validate`).
#[pyclass(name = "Task", module = "mcqr_env", frozen, eq, from_py_object)]
#[derive(Clone, PartialEq)]
pub struct PyTask {
    pub(crate) inner: Task,
}

#[pymethods]
impl PyTask {
    #[new]
    #[pyo3(signature = (devices, risk_origin, lambda_, weights=None))]
    fn new(
        devices: &Bound<'_, PyAny>,
        risk_origin: &Bound<'_, PyAny>,
        lambda_: &Bound<'_, PyAny>,
        weights: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<Self> {
        let lambda =
            real("lambda", lambda_).map_err(|_| task_err("lambda", "`lambda` must be a number"))?;
        if !(lambda.is_finite() && lambda >= 0.0) {
            return Err(task_err(
                "lambda",
                format!("invalid task field `lambda` = {lambda}: must be a finite number ≥ 0"),
            ));
        }
        let weights = match weights {
            None => None,
            Some(w) if w.is_none() => None,
            Some(w) => {
                let vals = w
                    .try_iter()
                    .map_err(|_| task_err("weights", "`weights` must be a sequence of numbers"))?
                    .map(|x| {
                        real("weights", &x?)
                            .map_err(|_| task_err("weights", "`weights` must be numbers"))
                    })
                    .collect::<PyResult<Vec<f64>>>()?;
                if let Some(bad) = vals.iter().find(|v| !(v.is_finite() && **v >= 0.0)) {
                    return Err(task_err(
                        "weights",
                        format!(
                            "invalid task field `weights`: {bad}: each weight must be a finite number ≥ 0"
                        ),
                    ));
                }
                Some(vals)
            }
        };
        Ok(PyTask {
            inner: Task {
                devices: cells("devices", devices)?,
                risk_origin: cell("risk_origin", risk_origin)?,
                lambda,
                weights,
            },
        })
    }

    /// Cells `(x, y)` of the devices.
    #[getter]
    fn devices(&self) -> Vec<(u32, u32)> {
        self.inner.devices.iter().map(|c| (c[0], c[1])).collect()
    }
    /// Origin `(i, j)` of the risk region.
    #[getter]
    fn risk_origin(&self) -> (u32, u32) {
        (self.inner.risk_origin[0], self.inner.risk_origin[1])
    }
    /// λ, the weight of transmit power in the reward (`lambda` in dicts and files).
    #[getter]
    fn lambda_(&self) -> f64 {
        self.inner.lambda
    }
    /// Per-device AoI weights, or None for 1/D each.
    #[getter]
    fn weights(&self) -> Option<Vec<f64>> {
        self.inner.weights.clone()
    }

    /// Checks the task against a config (default: the paper preset); raises `TaskError`.
    #[pyo3(signature = (config=None))]
    fn validate(&self, config: Option<PyEnvConfig>) -> PyResult<()> {
        self.inner.validate(&PyEnvConfig::or_paper(config)).py()
    }

    /// `{"devices": [[x, y], ...], "risk_origin": [i, j], "lambda": λ, "weights": [...]?}`.
    fn to_dict<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let v = serde_json::to_value(&self.inner).map_err(|e| task_err("task", e.to_string()))?;
        convert::to_py(py, &v)
    }

    /// A task from a dict as written by `to_dict` (`lambda` or `lambda_`).
    #[staticmethod]
    fn from_dict(d: &Bound<'_, PyDict>) -> PyResult<Self> {
        let mut devices = None;
        let mut origin = None;
        let mut lambda = None;
        let mut weights = None;
        for (k, v) in d.iter() {
            let key: String = k
                .extract()
                .map_err(|_| task_err("task", "task keys must be str"))?;
            match key.as_str() {
                "devices" => devices = Some(v),
                "risk_origin" => origin = Some(v),
                "lambda" | "lambda_" => lambda = Some(v),
                "weights" => weights = Some(v),
                other => {
                    return Err(task_err(
                        other,
                        format!(
                            "unknown task field `{other}`; allowed: devices, risk_origin, lambda, weights"
                        ),
                    ));
                }
            }
        }
        let missing = |f: &str| task_err(f, format!("missing task field `{f}`"));
        Self::new(
            &devices.ok_or_else(|| missing("devices"))?,
            &origin.ok_or_else(|| missing("risk_origin"))?,
            &lambda.ok_or_else(|| missing("lambda"))?,
            weights.as_ref(),
        )
    }

    /// JSON text.
    fn to_json(&self) -> String {
        self.inner.to_json_string()
    }

    /// Parses JSON text (validated against `config`, default the paper preset).
    #[staticmethod]
    #[pyo3(signature = (text, config=None))]
    fn from_json(text: &str, config: Option<PyEnvConfig>) -> PyResult<Self> {
        let inner: Task = serde_json::from_str(text).map_err(|e| {
            crate::errors::new_err::<crate::errors::ParseError>(
                format!("cannot parse task `<string>`: {e}"),
                None,
                None,
            )
        })?;
        inner.validate(&PyEnvConfig::or_paper(config)).py()?;
        Ok(PyTask { inner })
    }

    /// Reads a `.json` or `.toml` task file, validated against `config` (default paper).
    #[staticmethod]
    #[pyo3(signature = (path, config=None))]
    fn from_file(path: &Bound<'_, PyAny>, config: Option<PyEnvConfig>) -> PyResult<Self> {
        let cfg = PyEnvConfig::or_paper(config);
        Ok(PyTask {
            inner: Task::from_file(path_of("path", path)?, &cfg).py()?,
        })
    }

    /// Writes the task as JSON (`.json`) or TOML (anything else).
    fn save(&self, path: &Bound<'_, PyAny>) -> PyResult<()> {
        let p = path_of("path", path)?;
        let text = if is_json(&p) {
            self.to_json()
        } else {
            toml::to_string(&self.inner).map_err(|e| task_err("task", e.to_string()))?
        };
        write_text(&p, &text)
    }

    fn __repr__(&self) -> String {
        let t = &self.inner;
        format!(
            "Task(devices={:?}, risk_origin={:?}, lambda_={}{})",
            self.devices(),
            (t.risk_origin[0], t.risk_origin[1]),
            t.lambda,
            t.weights
                .as_ref()
                .map_or(String::new(), |w| format!(", weights={w:?}"))
        )
    }

    fn __reduce__<'py>(
        &self,
        py: Python<'py>,
    ) -> PyResult<(Bound<'py, PyAny>, Bound<'py, PyTuple>)> {
        // Tasks may be built for non-paper configs, so unpickling goes through the
        // unvalidated constructor rather than `from_json`.
        let ctor = py.get_type::<PyTask>();
        let args = (
            self.devices(),
            self.risk_origin(),
            self.inner.lambda,
            self.inner.weights.clone(),
        );
        Ok((ctor.into_any(), args.into_pyobject(py)?))
    }
}

/// Draws `n` tasks from the paper's distribution for `config` (default paper): task k
/// comes from stream k of `seed`, so the first k tasks do not depend on `n`.
#[pyfunction]
#[pyo3(signature = (n, seed=Seed(0), config=None))]
pub(crate) fn sample_tasks(
    n: Count,
    seed: Seed,
    config: Option<PyEnvConfig>,
) -> PyResult<Vec<PyTask>> {
    let (Count(n), Seed(seed)) = (n, seed);
    let cfg = PyEnvConfig::or_paper(config);
    Ok(TaskDistribution::new(&cfg)
        .sample_n(n, seed)
        .into_iter()
        .map(|inner| PyTask { inner })
        .collect())
}

/// Reads a tasks file (`{"tasks": [...]}`, JSON or TOML), each task validated.
#[pyfunction]
#[pyo3(signature = (path, config=None))]
pub(crate) fn load_tasks(
    path: &Bound<'_, PyAny>,
    config: Option<PyEnvConfig>,
) -> PyResult<Vec<PyTask>> {
    let cfg = PyEnvConfig::or_paper(config);
    Ok(TaskList::from_file(path_of("path", path)?, &cfg)
        .py()?
        .into_iter()
        .map(|inner| PyTask { inner })
        .collect())
}

/// Writes a tasks file (`{"tasks": [...]}`) as JSON (`.json`) or TOML.
#[pyfunction]
pub(crate) fn save_tasks(path: &Bound<'_, PyAny>, tasks: Vec<PyTask>) -> PyResult<()> {
    let p = path_of("path", path)?;
    let list = TaskList {
        tasks: tasks.into_iter().map(|t| t.inner).collect(),
    };
    let text = if is_json(&p) {
        serde_json::to_string_pretty(&list).map_err(|e| task_err("tasks", e.to_string()))?
    } else {
        toml::to_string(&list).map_err(|e| task_err("tasks", e.to_string()))?
    };
    write_text(&p, &text)
}
