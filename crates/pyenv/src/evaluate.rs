//! `evaluate`: design §2 metrics of a baseline (`"random"`, `"det"`) or a Python policy.

use numpy::{PyArray1, PyArray3, PyArrayMethods};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyString};
use uav_env::{Baseline, EnvConfig, Policy};

use crate::actions;
use crate::args::{Alpha, CvarLevel, Episodes, Seed};
use crate::config::PyEnvConfig;
use crate::convert;
use crate::errors::{IntoPyResult, config_err};
use crate::task::PyTask;

/// A Python callable as a [`Policy`]: called with the observation batch
/// `(episodes, uavs, obs_dim)` float32, it returns actions `(episodes, uavs)`. The first
/// error is kept (and the remaining steps act with zeros) and raised after the run.
pub(crate) struct CallablePolicy<'py> {
    f: Bound<'py, PyAny>,
    shape: [usize; 3],
    num_actions: u32,
    scratch: Vec<u32>,
    pub(crate) error: Option<PyErr>,
}

impl<'py> CallablePolicy<'py> {
    /// `f` acting on batches of `episodes` environments under `cfg`.
    pub(crate) fn new(f: Bound<'py, PyAny>, cfg: &EnvConfig, episodes: usize) -> Self {
        CallablePolicy {
            f,
            shape: [episodes, cfg.uavs as usize, cfg.obs_dim()],
            num_actions: cfg.num_actions() as u32,
            scratch: Vec::new(),
            error: None,
        }
    }

    fn call(&mut self, obs: &[f32], actions: &mut [u32]) -> PyResult<()> {
        let py = self.f.py();
        let arr = PyArray3::<f32>::zeros(py, self.shape, false);
        arr.try_readwrite()?.as_slice_mut()?.copy_from_slice(obs);
        let out = self.f.call1((arr,))?;
        actions::extract(&out, &self.shape[..2], self.num_actions, &mut self.scratch)?;
        actions.copy_from_slice(&self.scratch);
        Ok(())
    }
}

impl Policy for CallablePolicy<'_> {
    fn act(&mut self, obs: &[f32], actions: &mut [u32]) {
        if self.error.is_none()
            && let Err(e) = self.call(obs, actions)
        {
            self.error = Some(e);
        }
        if self.error.is_some() {
            actions.fill(0);
        }
    }
}

/// Runs `policy` for `episodes` episodes of `task` side by side (episode k seeded from
/// stream k of `seed`) and returns the design §2 metrics as a dict.
///
/// `policy`: `"random"` (uniform actions, "RW"), `"det"` (the paper's deterministic
/// scheduler), or a callable mapping observations `(episodes, uavs, obs_dim)` float32 to
/// integer actions `(episodes, uavs)`.
#[pyfunction]
#[pyo3(signature = (policy, task, episodes=Episodes(100), seed=Seed(0), cvar_level=None, config=None, *, alpha=None))]
pub(crate) fn evaluate<'py>(
    py: Python<'py>,
    policy: &Bound<'py, PyAny>,
    task: PyTask,
    episodes: Episodes,
    seed: Seed,
    cvar_level: Option<CvarLevel>,
    config: Option<PyEnvConfig>,
    alpha: Option<Alpha>,
) -> PyResult<Bound<'py, PyAny>> {
    let (Episodes(episodes), Seed(seed)) = (episodes, seed);
    let alpha = crate::args::resolve_cvar_level(cvar_level, alpha)?;
    let cfg: EnvConfig = PyEnvConfig::or_paper(config);
    let task = task.inner;
    task.validate(&cfg).py()?;
    let metrics = if let Ok(name) = policy.cast::<PyString>() {
        let name = name.to_cow()?;
        let baseline: Baseline = name.parse::<Baseline>().map_err(|_| {
            config_err(
                "policy",
                format!("unknown policy {name:?}: allowed \"random\", \"det\" or a callable"),
            )
        })?;
        let mut p = baseline.build(&cfg, &task, seed).py()?;
        py.detach(|| uav_env::evaluate(&cfg, &task, p.as_mut(), episodes, seed, alpha))
            .py()?
    } else if policy.is_callable() {
        let mut p = CallablePolicy::new(policy.clone(), &cfg, episodes);
        let m = uav_env::evaluate(&cfg, &task, &mut p, episodes, seed, alpha).py()?;
        if let Some(e) = p.error {
            return Err(e);
        }
        m
    } else {
        return Err(config_err(
            "policy",
            "`policy` must be \"random\", \"det\" or a callable (obs batch -> actions)",
        ));
    };
    let v = serde_json::to_value(&metrics).map_err(|e| config_err("metrics", e.to_string()))?;
    let d = convert::to_py(py, &v)?;
    d.cast::<PyDict>()?
        .set_item("returns", PyArray1::from_vec(py, metrics.returns))?;
    Ok(d)
}
