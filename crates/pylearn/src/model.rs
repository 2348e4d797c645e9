//! `Model`: a set of trained agent networks (one checkpoint), acting greedily on the mean
//! or the CVaR_β of its quantiles, and saved in the checkpoint format `mcqr-cli` reads.

use std::path::{Path, PathBuf};

use burn::prelude::*;
use cqr_learn::{AgentNets, Algorithm, Checkpoint, Policy, Risk};
use numpy::{PyArray1, PyArrayMethods, PyReadonlyArrayDyn, PyUntypedArrayMethods};
use pyo3::prelude::*;

use crate::data::Shape;
use crate::errors::{ShapeError, config_err, learn_err, new_err};
use crate::progress::EpochRecord;

/// Trained networks of every agent, with the algorithm that trained them.
#[pyclass(name = "Model", module = "mcqr_learn", frozen)]
pub struct PyModel {
    /// The networks and header, on the host, as saved.
    pub(crate) checkpoint: Checkpoint,
    /// The per-epoch records of the fit that made it (empty for a loaded model).
    pub(crate) history: Vec<EpochRecord>,
    /// The run directory it was trained into, if kept.
    pub(crate) run_dir: Option<PathBuf>,
}

/// The acting rule: `mean` or `cvar:β`, as `mcqr-cli eval --policy` parses it.
fn parse_rule(rule: &str) -> PyResult<Risk> {
    rule.parse::<Risk>().map_err(|e| {
        config_err(
            "rule",
            format!("rule = {rule:?}: {e}; allowed \"mean\" or \"cvar:β\" with β in (0, 1]"),
        )
    })
}

/// Observations as `(rows, agents·obs_dim)` values and whether they were one row.
struct Obs {
    values: Vec<f32>,
    rows: usize,
    single: bool,
}

impl PyModel {
    /// A model of `checkpoint` with no history.
    pub(crate) fn of(checkpoint: Checkpoint) -> Self {
        Self {
            checkpoint,
            history: Vec::new(),
            run_dir: None,
        }
    }

    /// The algorithm (a checkpoint that does not name one is refused at load).
    pub(crate) fn algorithm(&self) -> Algorithm {
        self.checkpoint
            .header
            .algorithm
            .expect("checked when the model was made")
    }

    /// The shape its networks take.
    pub(crate) fn shape(&self) -> Shape {
        let h = &self.checkpoint.header;
        Shape {
            agents: h.agents,
            obs_dim: h.net.obs_dim,
            num_actions: h.net.num_actions,
        }
    }

    /// The online networks, on the plain (no autodiff) device.
    fn nets(&self) -> PyResult<AgentNets> {
        crate::errors::kernel()?;
        self.checkpoint
            .online_nets(&Device::flex())
            .map_err(|e| learn_err(e, &[]))
    }

    /// `obs` as rows of joint observations: `(agents, obs_dim)` or `(n, agents, obs_dim)`.
    fn observations(&self, obs: &Bound<'_, PyAny>) -> PyResult<Obs> {
        let py = obs.py();
        let np = py.import("numpy")?;
        let raw = np.call_method1("asarray", (obs,))?;
        let kind: String = raw.getattr("dtype")?.getattr("kind")?.extract()?;
        let s = self.shape();
        let want = format!(
            "({}, {}) or (n, {}, {})",
            s.agents, s.obs_dim, s.agents, s.obs_dim
        );
        if !"fiub".contains(kind.as_str()) {
            return Err(new_err::<ShapeError>(
                format!(
                    "obs: dtype {} is not numeric; expected numbers of shape {want}",
                    raw.getattr("dtype")?.str()?
                ),
                Some("obs"),
                None,
            ));
        }
        let a = np.call_method1("ascontiguousarray", (raw, "float32"))?;
        let a: PyReadonlyArrayDyn<'_, f32> = a.extract()?;
        let shape = a.shape().to_vec();
        let (rows, single) = match shape[..] {
            [ag, od] if (ag, od) == (s.agents, s.obs_dim) => (1, true),
            [n, ag, od] if (ag, od) == (s.agents, s.obs_dim) => (n, false),
            _ => {
                return Err(new_err::<ShapeError>(
                    format!(
                        "obs: shape {shape:?}; the networks take {want} ({} agents, obs_dim {})",
                        s.agents, s.obs_dim
                    ),
                    Some("obs"),
                    None,
                ));
            }
        };
        let values = a.as_slice()?.to_vec();
        if let Some(p) = values.iter().position(|x| !x.is_finite()) {
            return Err(new_err::<ShapeError>(
                format!("obs: value {} at flat index {p} is not finite", values[p]),
                Some("obs"),
                None,
            ));
        }
        Ok(Obs {
            values,
            rows,
            single,
        })
    }

    /// Agent `i`'s observations of every row, `(rows, obs_dim)`.
    fn agent_rows(&self, obs: &Obs, i: usize) -> Vec<f32> {
        let s = self.shape();
        let mut o = Vec::with_capacity(obs.rows * s.obs_dim);
        for r in 0..obs.rows {
            let at = (r * s.agents + i) * s.obs_dim;
            o.extend_from_slice(&obs.values[at..at + s.obs_dim]);
        }
        o
    }
}

/// A flat vector as a numpy array of `shape`.
fn shaped<'py, T: numpy::Element>(
    py: Python<'py>,
    v: Vec<T>,
    shape: &[usize],
) -> PyResult<Bound<'py, PyAny>> {
    Ok(PyArray1::from_vec(py, v).reshape(shape)?.into_any())
}

#[pymethods]
impl PyModel {
    /// Loads a checkpoint file, or the checkpoint of a run directory (`last.ckpt`, as
    /// `mcqr-cli eval --init DIR` picks it).
    #[staticmethod]
    fn load(py: Python<'_>, path: PathBuf) -> PyResult<Self> {
        let file = if path.is_dir() {
            mcqr_exp::meta_test::resolve_checkpoint(&path, 0, false).map_err(|e| {
                // The run directory is this call's `path`.
                let said = mcqr_exp::setting::chain_text(&e, &|s| match s {
                    mcqr_exp::setting::Setting::Init => "path".to_string(),
                    s => s.key().to_string(),
                });
                new_err::<crate::errors::CheckpointError>(
                    said,
                    Some("path"),
                    Some(&path.display().to_string()),
                )
            })?
        } else {
            path
        };
        let ck = py.detach(|| Checkpoint::load(&file)).map_err(|e| match e {
            cqr_learn::Error::Io { path, source } => new_err::<crate::errors::CheckpointError>(
                format!("checkpoint {}: {source}", path.display()),
                Some("path"),
                Some(&path.display().to_string()),
            ),
            e => learn_err(e, &[]),
        })?;
        from_checkpoint(ck, &file)
    }

    /// Writes the checkpoint to `path` (atomically), in the format `mcqr-cli` reads.
    fn save(&self, py: Python<'_>, path: PathBuf) -> PyResult<()> {
        py.detach(|| self.checkpoint.save(&path))
            .map_err(|e| match e {
                cqr_learn::Error::Io { path, source } => new_err::<crate::errors::CheckpointError>(
                    format!("writing {}: {source}", path.display()),
                    Some("path"),
                    Some(&path.display().to_string()),
                ),
                e => learn_err(e, &[]),
            })
    }

    /// Greedy actions: `(agents,)` for one joint observation `(agents, obs_dim)`, `(n,
    /// agents)` for a batch `(n, agents, obs_dim)`; int64.
    #[pyo3(signature = (obs, rule="mean"))]
    fn act<'py>(
        &self,
        py: Python<'py>,
        obs: &Bound<'py, PyAny>,
        rule: &str,
    ) -> PyResult<Bound<'py, PyAny>> {
        let risk = parse_rule(rule)?;
        let o = self.observations(obs)?;
        let nets = self.nets()?;
        let policy = Policy::new(&nets, risk).map_err(|e| learn_err(e, &[("beta", "rule")]))?;
        let actions = policy
            .act(&o.values, o.rows)
            .map_err(|e| learn_err(e, &[]))?;
        let actions: Vec<i64> = actions.into_iter().map(i64::from).collect();
        let agents = self.shape().agents;
        if o.single {
            shaped(py, actions, &[agents])
        } else {
            shaped(py, actions, &[o.rows, agents])
        }
    }

    /// The value each action is ranked by under `rule`: `(agents, num_actions)` or `(n,
    /// agents, num_actions)`, float32. For DQN / CQL (one quantile) and `mean`, the Q-values.
    #[pyo3(signature = (obs, rule="mean"))]
    fn q_values<'py>(
        &self,
        py: Python<'py>,
        obs: &Bound<'py, PyAny>,
        rule: &str,
    ) -> PyResult<Bound<'py, PyAny>> {
        let risk = parse_rule(rule)?;
        let o = self.observations(obs)?;
        let s = self.shape();
        let nets = self.nets()?;
        let policy = Policy::new(&nets, risk).map_err(|e| learn_err(e, &[("beta", "rule")]))?;
        if o.rows == 0 {
            // No observations, no values (as `act` and `quantiles` answer).
            return shaped(py, Vec::<f32>::new(), &[0, s.agents, s.num_actions]);
        }
        let device = Device::flex();
        let mut out = vec![0f32; o.rows * s.agents * s.num_actions];
        for i in 0..s.agents {
            let x = Tensor::<2>::from_data(
                TensorData::new(self.agent_rows(&o, i), [o.rows, s.obs_dim]),
                &device,
            );
            let v = policy
                .action_values(i, x)
                .into_data()
                .convert::<f32>()
                .try_to_vec::<f32>()
                .expect("f32 values");
            for r in 0..o.rows {
                let at = (r * s.agents + i) * s.num_actions;
                out[at..at + s.num_actions]
                    .copy_from_slice(&v[r * s.num_actions..(r + 1) * s.num_actions]);
            }
        }
        if o.single {
            shaped(py, out, &[s.agents, s.num_actions])
        } else {
            shaped(py, out, &[o.rows, s.agents, s.num_actions])
        }
    }

    /// The quantiles Z_j(o, a) of every action, `(agents, N, num_actions)` or `(n, agents,
    /// N, num_actions)`, float32, quantile j at τ_j = (2j + 1)/(2N) (the CQR algorithms).
    fn quantiles<'py>(
        &self,
        py: Python<'py>,
        obs: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyAny>> {
        let algo = self.algorithm();
        if !algo.base().loss_kind().is_distributional() {
            return Err(config_err(
                "algorithm",
                format!(
                    "quantiles: the model's algorithm {algo} is not distributional (one value per action); use q_values, or train i-cqr, ctde-cqr, m-i-cqr or m-ctde-cqr"
                ),
            ));
        }
        let o = self.observations(obs)?;
        let s = self.shape();
        let n_q = self.checkpoint.header.net.quantiles;
        let nets = self.nets()?;
        let device = Device::flex();
        let per_row = n_q * s.num_actions;
        let mut out = vec![0f32; o.rows * s.agents * per_row];
        for (i, net) in nets.nets.iter().enumerate() {
            let x = Tensor::<2>::from_data(
                TensorData::new(self.agent_rows(&o, i), [o.rows, s.obs_dim]),
                &device,
            );
            let z = net
                .forward(x)
                .into_data()
                .convert::<f32>()
                .try_to_vec::<f32>()
                .expect("f32 quantiles");
            for r in 0..o.rows {
                let at = (r * s.agents + i) * per_row;
                out[at..at + per_row].copy_from_slice(&z[r * per_row..(r + 1) * per_row]);
            }
        }
        if o.single {
            shaped(py, out, &[s.agents, n_q, s.num_actions])
        } else {
            shaped(py, out, &[o.rows, s.agents, n_q, s.num_actions])
        }
    }

    /// The algorithm that trained it, e.g. `"ctde-cqr"`.
    #[getter(algorithm)]
    fn algorithm_name(&self) -> &'static str {
        self.algorithm().name()
    }

    /// Number of agents (one network each).
    #[getter]
    fn agents(&self) -> usize {
        self.checkpoint.header.agents
    }

    /// Length of one agent's observation.
    #[getter]
    fn obs_dim(&self) -> usize {
        self.checkpoint.header.net.obs_dim
    }

    /// Actions per agent.
    #[getter]
    fn num_actions(&self) -> usize {
        self.checkpoint.header.net.num_actions
    }

    /// Quantiles per action N (1 for DQN and CQL).
    #[getter(quantiles_per_action)]
    fn n_quantiles(&self) -> usize {
        self.checkpoint.header.net.quantiles
    }

    /// Hidden layer widths.
    #[getter]
    fn hidden(&self) -> Vec<usize> {
        self.checkpoint.header.net.hidden.clone()
    }

    /// The checkpoint header's metadata (e.g. the epoch and its losses), as a dict.
    #[getter]
    fn metadata<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let json = serde_json::to_string(&self.checkpoint.header.extra)
            .map_err(|e| config_err("metadata", e.to_string()))?;
        py.import("json")?.call_method1("loads", (json,))
    }

    /// The per-epoch loss parts of the fit, meta-fit or fine-tune that made this model (a
    /// list of dicts; empty for a loaded model).
    #[getter]
    fn history<'py>(&self, py: Python<'py>) -> PyResult<Vec<Bound<'py, pyo3::types::PyDict>>> {
        crate::progress::Progress::history(py, &self.history)
    }

    /// The run directory it was trained into (`out`), or None.
    #[getter]
    fn run_dir(&self) -> Option<PathBuf> {
        self.run_dir.clone()
    }

    fn __repr__(&self) -> String {
        let s = self.shape();
        format!(
            "Model(algorithm='{}', agents={}, obs_dim={}, num_actions={}, quantiles={}, hidden={:?})",
            self.algorithm(),
            s.agents,
            s.obs_dim,
            s.num_actions,
            self.checkpoint.header.net.quantiles,
            self.checkpoint.header.net.hidden
        )
    }
}

/// A model of a checkpoint read from `path`; one that names no algorithm is refused.
pub(crate) fn from_checkpoint(ck: Checkpoint, path: &Path) -> PyResult<PyModel> {
    if ck.header.algorithm.is_none() {
        return Err(new_err::<crate::errors::CheckpointError>(
            format!(
                "checkpoint {}: it does not name the algorithm that trained it",
                path.display()
            ),
            Some("path"),
            Some(&path.display().to_string()),
        ));
    }
    Ok(PyModel::of(ck))
}
