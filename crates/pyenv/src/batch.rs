//! `BatchEnv`: n environments stepped per call into preallocated numpy arrays, with the
//! GIL released while stepping and auto-reset of finished environments.

use std::sync::{Mutex, MutexGuard, TryLockError};

use numpy::{
    Element, PyArray1, PyArray2, PyArray3, PyArrayDescrMethods, PyArrayMethods, PyUntypedArray,
    PyUntypedArrayMethods,
};
use pyo3::prelude::*;
use uav_env::{BatchEnv, Task, TaskDistribution};

use crate::actions;
use crate::args::{Count, Seed, u64_of};
use crate::config::PyEnvConfig;
use crate::errors::{ConcurrencyError, IntoPyResult, ShapeError, new_err, task_err};

/// Checks that output array `name` still has `shape`, dtype `T` and C-contiguous memory
/// (numpy lets a user `resize` it or reassign its `dtype` in place).
fn check_output<T: Element>(
    py: Python<'_>,
    arr: &Bound<'_, PyUntypedArray>,
    name: &str,
    shape: &[usize],
) -> PyResult<()> {
    let want = numpy::dtype::<T>(py);
    let dtype = arr.dtype();
    if arr.shape() != shape || !dtype.is_equiv_to(&want) || !arr.is_c_contiguous() {
        return Err(new_err::<ShapeError>(
            format!(
                "BatchEnv output `{name}` was changed in place: it has shape {:?} and dtype {}, it must keep shape {shape:?}, dtype {} and C order (do not resize it or reassign its dtype; copy it instead)",
                arr.shape(),
                dtype.str().map(|s| s.to_string()).unwrap_or_default(),
                want.str().map(|s| s.to_string()).unwrap_or_default(),
            ),
            Some(name),
            None,
        ));
    }
    Ok(())
}
use crate::task::PyTask;

/// `n` environments stepped together. Outputs are numpy arrays allocated once and
/// overwritten by every `step` (keep a `.copy()` if you need an old value):
///
/// | attribute | shape | dtype |
/// |---|---|---|
/// | `obs` | (n, uavs, obs_dim) | float32, after auto-reset for finished envs |
/// | `final_obs` | (n, uavs, obs_dim) | float32, last obs before the reset where `dones` |
/// | `rewards` | (n,) | float64 |
/// | `dones` | (n,) | bool (episode reached `episode_len`: a truncation) |
/// | `power_w` | (n, uavs) | float64, W without λ |
/// | `in_risk`, `penalty` | (n, uavs) | bool |
/// | `served` | (n, uavs) | int32, −1 for none |
/// | `aoi_mean` | (n,) | float64 |
///
/// The GIL is released while the environments step. A `BatchEnv` is not shared across
/// threads: a call while another thread is inside one raises `ConcurrencyError`. An
/// output array that was resized or had its dtype changed raises `ShapeError` at the
/// next call that writes it.
#[pyclass(name = "BatchEnv", module = "mcqr_env", frozen)]
pub struct PyBatchEnv {
    inner: Mutex<Inner>,
    n: usize,
    agents: usize,
    obs_dim: usize,
    num_actions: u32,
    state_dim: usize,
    obs: Py<PyArray3<f32>>,
    final_obs: Py<PyArray3<f32>>,
    rewards: Py<PyArray1<f64>>,
    dones: Py<PyArray1<bool>>,
    power_w: Py<PyArray2<f64>>,
    in_risk: Py<PyArray2<bool>>,
    penalty: Py<PyArray2<bool>>,
    served: Py<PyArray2<i32>>,
    aoi_mean: Py<PyArray1<f64>>,
}

/// What a call changes, behind the lock.
struct Inner {
    batch: BatchEnv,
    seed: u64,
    actions: Vec<u32>,
}

fn u8_to_bool(dst: &mut [bool], src: &[u8]) {
    for (d, s) in dst.iter_mut().zip(src) {
        *d = *s != 0;
    }
}

impl PyBatchEnv {
    /// The state, or `ConcurrencyError` if another thread is inside this env.
    fn lock(&self) -> PyResult<MutexGuard<'_, Inner>> {
        match self.inner.try_lock() {
            Ok(g) => Ok(g),
            // A panic cannot happen inside (every failure is a PyErr), but if it did the
            // state is still consistent enough to read.
            Err(TryLockError::Poisoned(p)) => Ok(p.into_inner()),
            Err(TryLockError::WouldBlock) => Err(new_err::<ConcurrencyError>(
                "this BatchEnv is in use by another thread: envs are not shared across threads; give each thread its own BatchEnv",
                None,
                None,
            )),
        }
    }

    /// Checks every output array's shape and dtype.
    fn check_outputs(&self, py: Python<'_>) -> PyResult<()> {
        let (n, a, od) = (self.n, self.agents, self.obs_dim);
        check_output::<f32>(py, self.obs.bind(py).as_untyped(), "obs", &[n, a, od])?;
        check_output::<f32>(
            py,
            self.final_obs.bind(py).as_untyped(),
            "final_obs",
            &[n, a, od],
        )?;
        check_output::<f64>(py, self.rewards.bind(py).as_untyped(), "rewards", &[n])?;
        check_output::<bool>(py, self.dones.bind(py).as_untyped(), "dones", &[n])?;
        check_output::<f64>(py, self.power_w.bind(py).as_untyped(), "power_w", &[n, a])?;
        check_output::<bool>(py, self.in_risk.bind(py).as_untyped(), "in_risk", &[n, a])?;
        check_output::<bool>(py, self.penalty.bind(py).as_untyped(), "penalty", &[n, a])?;
        check_output::<i32>(py, self.served.bind(py).as_untyped(), "served", &[n, a])?;
        check_output::<f64>(py, self.aoi_mean.bind(py).as_untyped(), "aoi_mean", &[n])
    }

    /// Copies every output of the Rust batch into the numpy arrays (GIL released).
    fn publish(&self, py: Python<'_>, b: &BatchEnv, all_final: bool) -> PyResult<()> {
        self.check_outputs(py)?;
        let mut obs = self.obs.bind(py).try_readwrite()?;
        let mut final_obs = self.final_obs.bind(py).try_readwrite()?;
        let mut rewards = self.rewards.bind(py).try_readwrite()?;
        let mut dones = self.dones.bind(py).try_readwrite()?;
        let mut power_w = self.power_w.bind(py).try_readwrite()?;
        let mut in_risk = self.in_risk.bind(py).try_readwrite()?;
        let mut penalty = self.penalty.bind(py).try_readwrite()?;
        let mut served = self.served.bind(py).try_readwrite()?;
        let mut aoi_mean = self.aoi_mean.bind(py).try_readwrite()?;
        let (obs, final_obs, rewards, dones) = (
            obs.as_slice_mut()?,
            final_obs.as_slice_mut()?,
            rewards.as_slice_mut()?,
            dones.as_slice_mut()?,
        );
        let (power_w, in_risk, penalty, served, aoi_mean) = (
            power_w.as_slice_mut()?,
            in_risk.as_slice_mut()?,
            penalty.as_slice_mut()?,
            served.as_slice_mut()?,
            aoi_mean.as_slice_mut()?,
        );
        py.detach(|| {
            copy_out(
                b, all_final, obs, final_obs, rewards, dones, power_w, in_risk, penalty, served,
                aoi_mean,
            )
        });
        Ok(())
    }
}

#[allow(clippy::too_many_arguments)]
fn copy_out(
    b: &BatchEnv,
    all_final: bool,
    obs: &mut [f32],
    final_obs: &mut [f32],
    rewards: &mut [f64],
    dones: &mut [bool],
    power_w: &mut [f64],
    in_risk: &mut [bool],
    penalty: &mut [bool],
    served: &mut [i32],
    aoi_mean: &mut [f64],
) {
    obs.copy_from_slice(b.obs());
    if all_final {
        final_obs.copy_from_slice(b.final_obs());
    } else {
        // Only finished environments have a new final observation.
        let per_env = b.num_agents() * b.obs_dim();
        for (k, &d) in b.dones().iter().enumerate() {
            if d != 0 {
                let rows = k * per_env..(k + 1) * per_env;
                final_obs[rows.clone()].copy_from_slice(&b.final_obs()[rows]);
            }
        }
    }
    rewards.copy_from_slice(b.rewards());
    u8_to_bool(dones, b.dones());
    power_w.copy_from_slice(b.power_w());
    u8_to_bool(in_risk, b.in_risk());
    u8_to_bool(penalty, b.penalty());
    served.copy_from_slice(b.served());
    aoi_mean.copy_from_slice(b.aoi_mean());
}

#[pymethods]
impl PyBatchEnv {
    /// `n` environments under `config` (default paper). `tasks`: one `Task` for all, a
    /// sequence of `n` tasks, or None to draw `n` tasks with `sample_tasks(n, task_seed)`
    /// (`task_seed` defaults to `seed`). Environment k is reset from stream k of `seed`.
    #[new]
    #[pyo3(signature = (n, tasks=None, seed=Seed(0), config=None, task_seed=None))]
    fn new(
        py: Python<'_>,
        n: Count,
        tasks: Option<&Bound<'_, PyAny>>,
        seed: Seed,
        config: Option<PyEnvConfig>,
        task_seed: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<Self> {
        let (Count(n), Seed(seed)) = (n, seed);
        let cfg = PyEnvConfig::or_paper(config);
        let tasks: Vec<Task> = match tasks {
            None => {
                let ts = match task_seed {
                    Some(s) if !s.is_none() => u64_of("task_seed", s)?,
                    _ => seed,
                };
                TaskDistribution::new(&cfg).sample_n(n, ts)
            }
            Some(t) if t.is_none() => TaskDistribution::new(&cfg).sample_n(n, seed),
            Some(t) => {
                if let Ok(one) = t.extract::<PyTask>() {
                    vec![one.inner; n]
                } else {
                    let list: Vec<PyTask> = t.extract().map_err(|_| {
                        task_err(
                            "tasks",
                            "`tasks` must be a Task, a sequence of Tasks, or None",
                        )
                    })?;
                    if list.len() != n {
                        return Err(new_err::<ShapeError>(
                            format!(
                                "{} tasks given for n = {n} environments; give one Task or exactly n",
                                list.len()
                            ),
                            Some("tasks"),
                            None,
                        ));
                    }
                    list.into_iter().map(|t| t.inner).collect()
                }
            }
        };
        // Each task checked as `UavEnv` checks it: a `TaskError` naming the task's field,
        // its message the task's place in `tasks`.
        cfg.validate().py()?;
        for (k, t) in tasks.iter().enumerate() {
            match t.validate(&cfg) {
                Err(e @ uav_env::Error::Task { field, .. }) => {
                    return Err(task_err(field, format!("tasks[{k}]: {e}")));
                }
                r => r.py()?,
            }
        }
        let batch = py.detach(|| BatchEnv::new(&cfg, &tasks, seed)).py()?;
        let (a, od) = (batch.num_agents(), batch.obs_dim());
        let this = PyBatchEnv {
            n,
            agents: a,
            obs_dim: od,
            num_actions: cfg.num_actions() as u32,
            state_dim: cfg.state_dim(),
            obs: PyArray3::zeros(py, [n, a, od], false).unbind(),
            final_obs: PyArray3::zeros(py, [n, a, od], false).unbind(),
            rewards: PyArray1::zeros(py, n, false).unbind(),
            dones: PyArray1::zeros(py, n, false).unbind(),
            power_w: PyArray2::zeros(py, [n, a], false).unbind(),
            in_risk: PyArray2::zeros(py, [n, a], false).unbind(),
            penalty: PyArray2::zeros(py, [n, a], false).unbind(),
            served: PyArray2::zeros(py, [n, a], false).unbind(),
            aoi_mean: PyArray1::zeros(py, n, false).unbind(),
            inner: Mutex::new(Inner {
                actions: Vec::with_capacity(n * a),
                batch,
                seed,
            }),
        };
        {
            let inner = this.lock()?;
            this.publish(py, &inner.batch, true)?;
        }
        Ok(this)
    }

    /// Resets every environment (env k from stream k of `seed`; default: the seed given
    /// at construction) and returns `obs`.
    #[pyo3(signature = (seed=None))]
    fn reset<'py>(
        &self,
        py: Python<'py>,
        seed: Option<&Bound<'py, PyAny>>,
    ) -> PyResult<Bound<'py, PyArray3<f32>>> {
        let mut inner = self.lock()?;
        let seed = match seed {
            Some(s) if !s.is_none() => u64_of("seed", s)?,
            _ => inner.seed,
        };
        self.check_outputs(py)?;
        let batch = &mut inner.batch;
        py.detach(|| batch.reset(seed));
        self.publish(py, &inner.batch, true)?;
        Ok(self.obs.bind(py).clone())
    }

    /// Steps every environment with `actions` of shape `(n, uavs)` (any integer dtype).
    /// All actions are checked first, so a bad one leaves the batch untouched. Finished
    /// environments reset themselves. Returns `(obs, rewards, dones)` — the same arrays as
    /// the attributes, overwritten in place.
    #[allow(clippy::type_complexity)]
    fn step<'py>(
        &self,
        py: Python<'py>,
        actions: &Bound<'py, PyAny>,
    ) -> PyResult<(
        Bound<'py, PyArray3<f32>>,
        Bound<'py, PyArray1<f64>>,
        Bound<'py, PyArray1<bool>>,
    )> {
        let mut inner = self.lock()?;
        let shape = [self.n, self.agents];
        actions::extract(actions, &shape, self.num_actions, &mut inner.actions)?;
        // Outputs checked before the step, so a changed array leaves the batch untouched.
        self.check_outputs(py)?;
        let Inner { batch, actions, .. } = &mut *inner;
        py.detach(|| batch.step(actions)).py()?;
        self.publish(py, &inner.batch, false)?;
        Ok((
            self.obs.bind(py).clone(),
            self.rewards.bind(py).clone(),
            self.dones.bind(py).clone(),
        ))
    }

    /// Global states `(n, state_dim)` float32; written into `out` when given (a
    /// C-contiguous float32 array of that shape).
    #[pyo3(signature = (out=None))]
    fn states<'py>(
        &self,
        py: Python<'py>,
        out: Option<&Bound<'py, PyAny>>,
    ) -> PyResult<Bound<'py, PyArray2<f32>>> {
        let shape = [self.n, self.state_dim];
        let out_err = |msg: String| new_err::<ShapeError>(msg, Some("out"), None);
        let out = match out {
            Some(o) if !o.is_none() => {
                let arr = o.cast::<PyUntypedArray>().map_err(|_| {
                    out_err(format!(
                        "`out` must be a numpy float32 array of shape (n, state_dim) = {shape:?}, got {}",
                        o.get_type().name().map(|n| n.to_string()).unwrap_or_default()
                    ))
                })?;
                let dtype = arr.dtype().str().map(|s| s.to_string()).unwrap_or_default();
                let typed = o.cast::<PyArray2<f32>>().map_err(|_| {
                    out_err(format!(
                        "`out` has dtype {dtype} and {} dimension(s), expected dtype float32 ('<f4') and shape (n, state_dim) = {shape:?}",
                        arr.ndim()
                    ))
                })?;
                if typed.shape() != shape {
                    return Err(out_err(format!(
                        "`out` has shape {:?}, expected (n, state_dim) = {shape:?}",
                        typed.shape()
                    )));
                }
                if !typed.is_c_contiguous() {
                    return Err(out_err(
                        "`out` is not C-contiguous; pass np.empty((n, state_dim), np.float32) or np.ascontiguousarray(...)".into(),
                    ));
                }
                typed.clone()
            }
            _ => PyArray2::zeros(py, shape, false),
        };
        let inner = self.lock()?;
        {
            let mut rw = out.try_readwrite()?;
            let slice = rw.as_slice_mut()?;
            let batch = &inner.batch;
            py.detach(|| batch.states_into(slice));
        }
        Ok(out)
    }

    /// Number of environments.
    #[getter]
    fn num_envs(&self) -> usize {
        self.n
    }
    fn __len__(&self) -> usize {
        self.n
    }
    /// Agents per environment.
    #[getter]
    fn num_agents(&self) -> usize {
        self.agents
    }
    /// Observation length per agent.
    #[getter]
    fn obs_dim(&self) -> usize {
        self.obs_dim
    }
    /// Global state length.
    #[getter]
    fn state_dim(&self) -> usize {
        self.state_dim
    }
    /// Actions per agent.
    #[getter]
    fn num_actions(&self) -> u32 {
        self.num_actions
    }
    /// The configuration.
    #[getter]
    fn config(&self) -> PyResult<PyEnvConfig> {
        Ok(PyEnvConfig {
            inner: self.lock()?.batch.config().clone(),
        })
    }
    /// Each environment's task.
    #[getter]
    fn tasks(&self) -> PyResult<Vec<PyTask>> {
        Ok(self
            .lock()?
            .batch
            .tasks()
            .iter()
            .map(|t| PyTask { inner: t.clone() })
            .collect())
    }
    /// Steps taken in the current episode of each environment.
    #[getter]
    fn t<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray1<u32>>> {
        Ok(PyArray1::from_slice(py, self.lock()?.batch.t()))
    }

    #[getter]
    fn obs<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray3<f32>> {
        self.obs.bind(py).clone()
    }
    #[getter]
    fn final_obs<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray3<f32>> {
        self.final_obs.bind(py).clone()
    }
    #[getter]
    fn rewards<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        self.rewards.bind(py).clone()
    }
    #[getter]
    fn dones<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<bool>> {
        self.dones.bind(py).clone()
    }
    #[getter]
    fn power_w<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        self.power_w.bind(py).clone()
    }
    #[getter]
    fn in_risk<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<bool>> {
        self.in_risk.bind(py).clone()
    }
    #[getter]
    fn penalty<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<bool>> {
        self.penalty.bind(py).clone()
    }
    #[getter]
    fn served<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<i32>> {
        self.served.bind(py).clone()
    }
    #[getter]
    fn aoi_mean<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        self.aoi_mean.bind(py).clone()
    }

    fn __repr__(&self) -> String {
        format!(
            "BatchEnv(n={}, uavs={}, obs_dim={})",
            self.n, self.agents, self.obs_dim
        )
    }
}
