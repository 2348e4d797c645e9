//! `UavEnv`: one environment, stepped from Python (Gymnasium-style tuples, numpy
//! observations), and `StepInfo`, the per-step diagnostics.

use numpy::{PyArray1, PyArray2, PyArrayMethods};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use std::sync::{Mutex, MutexGuard, TryLockError};

use uav_env::{Env, EnvConfig, EnvState, StepInfo, Task, TaskDistribution};

use crate::actions;
use crate::args::{Seed, u32_of, u64_of};
use crate::config::PyEnvConfig;
use crate::errors::{ConcurrencyError, IntoPyResult, config_err, new_err};
use crate::task::PyTask;

/// A fresh `(rows, cols)` float32 array holding `data`.
pub(crate) fn array2_f32<'py>(
    py: Python<'py>,
    data: &[f32],
    rows: usize,
    cols: usize,
) -> PyResult<Bound<'py, PyArray2<f32>>> {
    let arr = PyArray2::<f32>::zeros(py, [rows, cols], false);
    arr.try_readwrite()?.as_slice_mut()?.copy_from_slice(data);
    Ok(arr)
}

/// Diagnostics of one step (design §1), one entry per UAV: transmit power (W, without λ),
/// whether the UAV is in the risk region, whether the penalty fired, the device served
/// (−1 for none), lost packets (Rayleigh fading), and the mean AoI after serving.
#[pyclass(name = "StepInfo", module = "mcqr_env", frozen)]
pub struct PyStepInfo {
    info: StepInfo,
    t: u32,
}

#[pymethods]
impl PyStepInfo {
    /// Transmit power of each UAV's scheduled device, W, without λ (0 when none).
    #[getter]
    fn power_w<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        PyArray1::from_slice(py, &self.info.power_w)
    }
    /// Each UAV is inside the risk region after moving.
    #[getter]
    fn in_risk<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<bool>> {
        PyArray1::from_slice(py, &self.info.in_risk)
    }
    /// The risk penalty fired for this UAV.
    #[getter]
    fn penalty<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<bool>> {
        PyArray1::from_slice(py, &self.info.penalty)
    }
    /// Device served by each UAV, −1 for none.
    #[getter]
    fn served<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<i32>> {
        PyArray1::from_iter(
            py,
            self.info.served.iter().map(|s| s.map_or(-1, |d| d as i32)),
        )
    }
    /// With Rayleigh fading: the scheduled packet was lost.
    #[getter]
    fn lost<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<bool>> {
        PyArray1::from_slice(py, &self.info.lost)
    }
    /// Mean AoI over devices after serving.
    #[getter]
    fn aoi_mean(&self) -> f64 {
        self.info.aoi_mean
    }
    /// Steps taken in the episode after this step.
    #[getter]
    fn t(&self) -> u32 {
        self.t
    }
    /// All fields as a dict of numpy arrays and numbers.
    fn to_dict<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let d = PyDict::new(py);
        d.set_item("power_w", self.power_w(py))?;
        d.set_item("in_risk", self.in_risk(py))?;
        d.set_item("penalty", self.penalty(py))?;
        d.set_item("served", self.served(py))?;
        d.set_item("lost", self.lost(py))?;
        d.set_item("aoi_mean", self.info.aoi_mean)?;
        d.set_item("t", self.t)?;
        Ok(d)
    }
    fn __repr__(&self) -> String {
        format!(
            "StepInfo(t={}, power_w={:?}, in_risk={:?}, penalty={:?}, served={:?}, aoi_mean={})",
            self.t,
            self.info.power_w,
            self.info.in_risk,
            self.info.penalty,
            self.info.served,
            self.info.aoi_mean
        )
    }
}

/// The UAV-assisted IoT network (design §1) for one task.
///
/// `step(actions)` takes one action per UAV in `[0, 5·(devices+1))` and returns
/// `(obs, reward, terminated, truncated, info)`: observations `(uavs, obs_dim)` float32,
/// the shared reward, `terminated` (always False: the env has no terminal states),
/// `truncated` (True after `episode_len` steps) and a `StepInfo`. `state()` is the global
/// state for centralised training. A `UavEnv` is not shared across threads: a call while
/// another thread is inside one raises `ConcurrencyError`.
#[pyclass(name = "UavEnv", module = "mcqr_env", frozen)]
pub struct PyUavEnv {
    inner: Mutex<Inner>,
    config: EnvConfig,
    task: Task,
}

/// What a call changes, behind the lock.
struct Inner {
    env: Env,
    obs: Vec<f32>,
    actions: Vec<u32>,
}

impl PyUavEnv {
    /// The state, or `ConcurrencyError` if another thread is inside this env.
    fn lock(&self) -> PyResult<MutexGuard<'_, Inner>> {
        match self.inner.try_lock() {
            Ok(g) => Ok(g),
            Err(TryLockError::Poisoned(p)) => Ok(p.into_inner()),
            Err(TryLockError::WouldBlock) => Err(new_err::<ConcurrencyError>(
                "this UavEnv is in use by another thread: envs are not shared across threads; give each thread its own UavEnv",
                None,
                None,
            )),
        }
    }
}

impl Inner {
    fn obs_array<'py>(&mut self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f32>>> {
        self.env.observe_all(&mut self.obs);
        let (rows, cols) = (self.env.num_agents(), self.env.config().obs_dim());
        array2_f32(py, &self.obs, rows, cols)
    }

    fn info(&self) -> PyStepInfo {
        PyStepInfo {
            info: self.env.info().clone(),
            t: self.env.t(),
        }
    }
}

#[pymethods]
impl PyUavEnv {
    /// An environment for `task` (default: a task drawn from `seed`) under `config`
    /// (default: the paper preset), reset with `seed`.
    #[new]
    #[pyo3(signature = (task=None, config=None, seed=Seed(0)))]
    fn new(task: Option<PyTask>, config: Option<PyEnvConfig>, seed: Seed) -> PyResult<Self> {
        let Seed(seed) = seed;
        let cfg = PyEnvConfig::or_paper(config);
        let task = match task {
            Some(t) => t.inner,
            None => TaskDistribution::new(&cfg).sample(seed),
        };
        let mut env = Env::new(cfg.clone(), task.clone()).py()?;
        env.reset(seed);
        let n = env.num_agents() * env.config().obs_dim();
        let agents = env.num_agents();
        Ok(PyUavEnv {
            inner: Mutex::new(Inner {
                env,
                obs: vec![0.0; n],
                actions: Vec::with_capacity(agents),
            }),
            config: cfg,
            task,
        })
    }

    /// The configuration.
    #[getter]
    fn config(&self) -> PyEnvConfig {
        PyEnvConfig {
            inner: self.config.clone(),
        }
    }
    /// The task.
    #[getter]
    fn task(&self) -> PyTask {
        PyTask {
            inner: self.task.clone(),
        }
    }
    /// Number of UAVs (agents).
    #[getter]
    fn num_agents(&self) -> usize {
        self.config.uavs as usize
    }
    /// Agent names `uav_0`, `uav_1`, ….
    #[getter]
    fn agents(&self) -> Vec<String> {
        (0..self.config.uavs as usize)
            .map(|i| format!("uav_{i}"))
            .collect()
    }
    /// Actions per UAV: 5·(devices + 1).
    #[getter]
    fn num_actions(&self) -> usize {
        self.config.num_actions()
    }
    /// Length of one UAV's observation.
    #[getter]
    fn obs_dim(&self) -> usize {
        self.config.obs_dim()
    }
    /// Length of the global state.
    #[getter]
    fn state_dim(&self) -> usize {
        self.config.state_dim()
    }
    /// Steps per episode.
    #[getter]
    fn episode_len(&self) -> u32 {
        self.config.episode_len
    }
    /// Steps taken in this episode.
    #[getter]
    fn t(&self) -> PyResult<u32> {
        Ok(self.lock()?.env.t())
    }

    /// Starts an episode: with `seed`, the generator is reseeded (same seed, same
    /// episode); without, it continues its own stream. Returns `(obs, info)`.
    #[pyo3(signature = (seed=None))]
    fn reset<'py>(
        &self,
        py: Python<'py>,
        seed: Option<&Bound<'py, PyAny>>,
    ) -> PyResult<(Bound<'py, PyArray2<f32>>, PyStepInfo)> {
        let seed = match seed {
            Some(s) if !s.is_none() => Some(u64_of("seed", s)?),
            _ => None,
        };
        let mut this = self.lock()?;
        match seed {
            Some(s) => this.env.reset(s),
            None => this.env.reset_continue(),
        }
        Ok((this.obs_array(py)?, this.info()))
    }

    /// Starts an episode with the UAVs at the given cells (outside the risk region).
    #[pyo3(signature = (cells, seed=Seed(0)))]
    fn reset_to<'py>(
        &self,
        py: Python<'py>,
        cells: Vec<(Bound<'py, PyAny>, Bound<'py, PyAny>)>,
        seed: Seed,
    ) -> PyResult<(Bound<'py, PyArray2<f32>>, PyStepInfo)> {
        let Seed(seed) = seed;
        let cells = cells
            .iter()
            .map(|(x, y)| Ok([u32_of("cells", x)?, u32_of("cells", y)?]))
            .collect::<PyResult<Vec<_>>>()?;
        let mut this = self.lock()?;
        this.env
            .reset_to(seed, &cells)
            .map_err(|e| config_err("cells", e.to_string()))?;
        Ok((this.obs_array(py)?, this.info()))
    }

    /// One step: `actions` holds one integer per UAV (list, tuple or integer numpy array).
    /// Returns `(obs, reward, terminated, truncated, info)`.
    #[allow(clippy::type_complexity)]
    fn step<'py>(
        &self,
        py: Python<'py>,
        actions: &Bound<'py, PyAny>,
    ) -> PyResult<(Bound<'py, PyArray2<f32>>, f64, bool, bool, PyStepInfo)> {
        let mut guard = self.lock()?;
        let this = &mut *guard;
        let shape = [this.env.num_agents()];
        let num_actions = self.config.num_actions() as u32;
        actions::extract(actions, &shape, num_actions, &mut this.actions)?;
        if this.env.is_done() {
            return Err(new_err::<crate::errors::EpisodeOverError>(
                format!(
                    "episode is over (t = {} = episode_len); call reset() before step()",
                    this.env.t()
                ),
                None,
                None,
            ));
        }
        let step = this.env.step(&this.actions).py()?;
        Ok((
            this.obs_array(py)?,
            step.reward,
            false,
            step.done,
            this.info(),
        ))
    }

    /// Current observations `(uavs, obs_dim)` float32.
    fn observe<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f32>>> {
        self.lock()?.obs_array(py)
    }

    /// Global state `(x_1, y_1, …, x_I, y_I, A_1, …, A_D)` as float32.
    fn state<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray1<f32>>> {
        Ok(PyArray1::from_vec(py, self.lock()?.env.state()))
    }

    /// Cells `(x, y)` of the UAVs.
    #[getter]
    fn uav_cells(&self) -> PyResult<Vec<(u32, u32)>> {
        Ok(self
            .lock()?
            .env
            .uav_cells()
            .iter()
            .map(|c| (c[0], c[1]))
            .collect())
    }

    /// AoI of the devices.
    #[getter]
    fn aoi(&self) -> PyResult<Vec<u32>> {
        Ok(self.lock()?.env.aoi().to_vec())
    }

    /// Everything that changes during an episode (cells, AoIs, step count, generator) as
    /// JSON text; `restore` of it followed by steps equals never having saved.
    fn snapshot(&self) -> PyResult<String> {
        serde_json::to_string(&self.lock()?.env.snapshot())
            .map_err(|e| config_err("snapshot", e.to_string()))
    }

    /// Restores a `snapshot` of an environment with the same config and task.
    fn restore(&self, snapshot: &str) -> PyResult<()> {
        let state: EnvState = serde_json::from_str(snapshot)
            .map_err(|e| config_err("snapshot", format!("invalid snapshot: {e}")))?;
        self.lock()?
            .env
            .restore(&state)
            .map_err(|e| config_err("snapshot", e.to_string()))
    }

    fn __repr__(&self) -> String {
        let t = self
            .lock()
            .map_or_else(|_| "busy".to_string(), |g| g.env.t().to_string());
        format!(
            "UavEnv(uavs={}, devices={}, t={t}/{})",
            self.config.uavs, self.config.devices, self.config.episode_len
        )
    }
}
