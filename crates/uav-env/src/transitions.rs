//! Columnar offline transitions: the in-memory form of a dataset split, shared by the
//! dataset reader/writer, the learner and the Python module.

use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};

/// A set of multi-agent transitions stored column by column (struct of arrays).
///
/// Row `k` is one environment step of all `agents` UAVs. Per-agent columns are laid out
/// row-major as `[k][agent][..]`, so the observation of agent `i` in row `k` is
/// `obs[(k * agents + i) * obs_dim ..][..obs_dim]`.
///
/// | column | shape | type |
/// |---|---|---|
/// | `obs`, `next_obs` | (n, agents, obs_dim) | f32 |
/// | `actions` | (n, agents) | u32 |
/// | `reward` | (n) | f32 (shared) |
/// | `done` | (n) | bool as u8 (1 at the last step of an episode) |
/// | `power_w` | (n, agents) | f32, transmit power in W without λ (0 when not scheduling) |
/// | `in_risk` | (n, agents) | u8 |
/// | `penalty` | (n, agents) | u8, the risk penalty fired |
/// | `served` | (n, agents) | i32, device served, −1 for none |
/// | `state`, `next_state` | (n, state_dim) | f32, the global state (CTDE), optional |
///
/// The last four per-agent columns are the UAV env's step info: a dataset of another
/// environment leaves all four empty. The global state is optional: `state_dim = 0` and
/// both columns empty when the dataset does not store one (UAV datasets do not).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Transitions {
    /// Number of agents per row.
    pub agents: usize,
    /// Length of one agent's observation.
    pub obs_dim: usize,
    /// Per-agent observations before the step.
    pub obs: Vec<f32>,
    /// Per-agent actions.
    pub actions: Vec<u32>,
    /// Shared reward of the step.
    pub reward: Vec<f32>,
    /// Per-agent observations after the step.
    pub next_obs: Vec<f32>,
    /// 1 where the episode ended at this step.
    pub done: Vec<u8>,
    /// Per-agent transmit power (W, without λ).
    pub power_w: Vec<f32>,
    /// Per-agent flag: the UAV was inside the risk region after moving.
    pub in_risk: Vec<u8>,
    /// Per-agent flag: the risk penalty fired.
    pub penalty: Vec<u8>,
    /// Per-agent served device, −1 for none.
    pub served: Vec<i32>,
    /// Length of the global state of a row (0: no state stored).
    #[serde(default)]
    pub state_dim: usize,
    /// Global state before the step (rows × state_dim), empty when `state_dim` is 0.
    #[serde(default)]
    pub state: Vec<f32>,
    /// Global state after the step (rows × state_dim).
    #[serde(default)]
    pub next_state: Vec<f32>,
}

impl Transitions {
    /// An empty set for `agents` agents with observations of length `obs_dim`.
    pub fn new(agents: usize, obs_dim: usize) -> Self {
        Self {
            agents,
            obs_dim,
            ..Self::default()
        }
    }

    /// An empty set with room for `rows` rows.
    pub fn with_capacity(agents: usize, obs_dim: usize, rows: usize) -> Self {
        let per_agent = rows * agents;
        Self {
            agents,
            obs_dim,
            obs: Vec::with_capacity(per_agent * obs_dim),
            actions: Vec::with_capacity(per_agent),
            reward: Vec::with_capacity(rows),
            next_obs: Vec::with_capacity(per_agent * obs_dim),
            done: Vec::with_capacity(rows),
            power_w: Vec::with_capacity(per_agent),
            in_risk: Vec::with_capacity(per_agent),
            penalty: Vec::with_capacity(per_agent),
            served: Vec::with_capacity(per_agent),
            ..Self::default()
        }
    }

    /// The same set, declared to store a global state of length `state_dim` per row
    /// (`state` and `next_state` columns); for an empty set.
    pub fn with_state_dim(mut self, state_dim: usize) -> Self {
        self.state_dim = state_dim;
        self
    }

    /// Whether the rows carry the UAV step info (`power_w`, `in_risk`, `penalty`,
    /// `served`); an empty set counts as carrying it.
    pub fn has_step_info(&self) -> bool {
        self.is_empty() || !self.power_w.is_empty()
    }

    /// Global state of row `row` (empty when none is stored).
    pub fn state_of(&self, row: usize) -> &[f32] {
        &self.state[row * self.state_dim..(row + 1) * self.state_dim]
    }

    /// Number of rows (environment steps).
    pub fn len(&self) -> usize {
        self.reward.len()
    }

    /// True when there are no rows.
    pub fn is_empty(&self) -> bool {
        self.reward.is_empty()
    }

    /// Observation of `agent` in row `row`.
    pub fn obs_of(&self, row: usize, agent: usize) -> &[f32] {
        let start = (row * self.agents + agent) * self.obs_dim;
        &self.obs[start..start + self.obs_dim]
    }

    /// Next observation of `agent` in row `row`.
    pub fn next_obs_of(&self, row: usize, agent: usize) -> &[f32] {
        let start = (row * self.agents + agent) * self.obs_dim;
        &self.next_obs[start..start + self.obs_dim]
    }

    /// Appends all rows of `other` (same shape). An empty set made without a state
    /// (`Transitions::new`, as a pool of several datasets starts) takes `other`'s
    /// `state_dim`, so pooling datasets that carry a global state works.
    pub fn extend_from(&mut self, other: &Transitions) -> Result<()> {
        if self.is_empty() && self.state_dim == 0 {
            self.state_dim = other.state_dim;
        }
        if other.agents != self.agents
            || other.obs_dim != self.obs_dim
            || other.state_dim != self.state_dim
        {
            return Err(Error::Shape(format!(
                "cannot append transitions of {} agents × obs_dim {} (state_dim {}) to {} agents × obs_dim {} (state_dim {})",
                other.agents,
                other.obs_dim,
                other.state_dim,
                self.agents,
                self.obs_dim,
                self.state_dim
            )));
        }
        if !self.is_empty() && !other.is_empty() && self.has_step_info() != other.has_step_info() {
            return Err(Error::Shape(
                "cannot append transitions with the UAV step info to transitions without it (or the reverse)".into(),
            ));
        }
        self.obs.extend_from_slice(&other.obs);
        self.actions.extend_from_slice(&other.actions);
        self.reward.extend_from_slice(&other.reward);
        self.next_obs.extend_from_slice(&other.next_obs);
        self.done.extend_from_slice(&other.done);
        self.power_w.extend_from_slice(&other.power_w);
        self.in_risk.extend_from_slice(&other.in_risk);
        self.penalty.extend_from_slice(&other.penalty);
        self.served.extend_from_slice(&other.served);
        self.state.extend_from_slice(&other.state);
        self.next_state.extend_from_slice(&other.next_state);
        Ok(())
    }

    /// Rows `range` as a new set.
    pub fn slice(&self, range: std::ops::Range<usize>) -> Transitions {
        let a = self.agents;
        let od = self.obs_dim;
        let sd = self.state_dim;
        let (s, e) = (range.start, range.end);
        // Optional columns (step info, state) stay empty when they are.
        fn cut<T: Clone>(v: &[T], s: usize, e: usize, per: usize) -> Vec<T> {
            if v.is_empty() {
                Vec::new()
            } else {
                v[s * per..e * per].to_vec()
            }
        }
        Transitions {
            agents: a,
            obs_dim: od,
            obs: self.obs[s * a * od..e * a * od].to_vec(),
            actions: self.actions[s * a..e * a].to_vec(),
            reward: self.reward[s..e].to_vec(),
            next_obs: self.next_obs[s * a * od..e * a * od].to_vec(),
            done: self.done[s..e].to_vec(),
            power_w: cut(&self.power_w, s, e, a),
            in_risk: cut(&self.in_risk, s, e, a),
            penalty: cut(&self.penalty, s, e, a),
            served: cut(&self.served, s, e, a),
            state_dim: sd,
            state: cut(&self.state, s, e, sd),
            next_state: cut(&self.next_state, s, e, sd),
        }
    }

    /// Checks that every column has the length the row count implies (the step info
    /// columns: all four of that length, or all four empty).
    pub fn validate(&self) -> Result<()> {
        let n = self.len();
        let a = self.agents;
        let od = self.obs_dim;
        let sd = self.state_dim;
        let info = if self.power_w.is_empty()
            && self.in_risk.is_empty()
            && self.penalty.is_empty()
            && self.served.is_empty()
        {
            0
        } else {
            n * a
        };
        let checks: [(&str, usize, usize); 11] = [
            ("obs", self.obs.len(), n * a * od),
            ("next_obs", self.next_obs.len(), n * a * od),
            ("actions", self.actions.len(), n * a),
            ("done", self.done.len(), n),
            ("power_w", self.power_w.len(), info),
            ("in_risk", self.in_risk.len(), info),
            ("penalty", self.penalty.len(), info),
            ("served", self.served.len(), info),
            ("reward", self.reward.len(), n),
            ("state", self.state.len(), n * sd),
            ("next_state", self.next_state.len(), n * sd),
        ];
        for (name, got, want) in checks {
            if got != want {
                return Err(Error::Shape(format!(
                    "transitions column `{name}` has {got} values, expected {want} ({n} rows × {a} agents, obs_dim {od}, state_dim {sd})"
                )));
            }
        }
        Ok(())
    }
}
