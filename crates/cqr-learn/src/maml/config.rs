//! What a meta-training run is given: its settings (meta-gradient mode, outer loss,
//! budget, rates) and its train tasks' data.

use serde::{Deserialize, Serialize};
use uav_env::Transitions;

use crate::algorithm::Algorithm;
use crate::batch::check_dataset;
use crate::error::{Error, Result};
use crate::loss::LossValues;
use crate::trainer::LearnerConfig;

use super::meta_grad::MetaGradSpec;
use super::options::{MetaBudget, MetaGradMode, OuterLoss};

/// Most inner SGD steps k per task (the paper takes 1; each step keeps a copy of θ′ for the
/// meta-gradient, so k drives the memory).
pub const MAX_INNER_STEPS: usize = 1_000;
/// Largest ε₀ of the finite-difference HVP ([`MetaConfig::fd_eps`]).
const MAX_FD_EPS: f64 = 1.0;
/// Most tasks sampled per meta-epoch.
pub const MAX_TASKS_PER_EPOCH: usize = 100_000;

/// Settings of a meta-training run. [`MetaConfig::paper`] gives design §4.1's.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MetaConfig {
    /// The networks, the loss, and the outer optimiser: `learner.optim.lr` is η₂ and
    /// `learner.optim.grad_clip` the global clip of the outer step; `learner.batch_size` is
    /// the support minibatch; `learner.seed` seeds the initial θ and the task / minibatch
    /// sampling. `learner.algorithm` must be one of the four meta algorithms.
    /// (`target_tau` and `drop_last` are not used: MAML bootstraps from stop-gradient θ.)
    pub learner: LearnerConfig,
    /// Inner SGD step η₁ ≥ 0 (paper 1e-3). 0 turns MAML into multi-task training.
    pub inner_lr: f64,
    /// Inner SGD steps k per task, ≥ 1 (paper 1).
    pub inner_steps: usize,
    /// Tasks U sampled per meta-epoch, 1 ≤ U ≤ number of train tasks (paper 5 of 10).
    pub tasks_per_epoch: usize,
    /// Meta-epochs (paper 100): one outer Adam step each, or one per query minibatch (see
    /// `budget`).
    pub epochs: usize,
    /// What data an epoch reads and how many outer steps it takes (default `whole-set`).
    #[serde(default)]
    pub budget: MetaBudget,
    /// First-order or finite-difference second-order meta-gradient.
    pub mode: MetaGradMode,
    /// ε₀ of the finite-difference HVP (the probe length; ε = ε₀/‖v‖). 1e-3 suits f32.
    pub fd_eps: f64,
    /// Rows of a query minibatch (paper: the support batch size, 64).
    pub query_batch_size: usize,
    /// Where the query loss is taken: at θ′ (MAML, default) or at θ (the authors' code).
    #[serde(default, skip_serializing_if = "OuterLoss::is_adapted")]
    pub outer_loss: OuterLoss,
}

impl MetaConfig {
    /// design §4.1: paper networks and loss, η₁ = 1e-3, k = 1, U = 5, 100 epochs of the
    /// whole-set budget, Adam η₂ = 1e-4 with global clip 1.0, batch 64, fd-hvp with
    /// ε₀ = 1e-3.
    pub fn paper(algorithm: Algorithm, agents: usize, obs_dim: usize, num_actions: usize) -> Self {
        Self {
            learner: LearnerConfig::paper(algorithm, agents, obs_dim, num_actions),
            inner_lr: 1e-3,
            inner_steps: 1,
            tasks_per_epoch: 5,
            epochs: 100,
            budget: MetaBudget::WholeSet,
            mode: MetaGradMode::FdHvp,
            fd_eps: 1e-3,
            query_batch_size: 64,
            outer_loss: OuterLoss::Adapted,
        }
    }

    /// Checks every field, naming the first bad one.
    pub fn validate(&self) -> Result<()> {
        self.learner.validate()?;
        if !self.learner.algorithm.is_meta() {
            return Err(Error::config(
                "algorithm",
                self.learner.algorithm,
                "a meta algorithm: m-i-cql, m-ctde-cql, m-i-cqr, m-ctde-cqr (use `train` for the others)",
            ));
        }
        if !(self.inner_lr.is_finite() && self.inner_lr >= 0.0) {
            return Err(Error::config(
                "inner_lr",
                self.inner_lr,
                "a finite number ≥ 0",
            ));
        }
        if !(1..=MAX_INNER_STEPS).contains(&self.inner_steps) {
            return Err(Error::config(
                "inner_steps",
                self.inner_steps,
                format!("an integer in 1..={MAX_INNER_STEPS} (each step keeps a copy of θ′)"),
            ));
        }
        if self.tasks_per_epoch > MAX_TASKS_PER_EPOCH {
            return Err(Error::config(
                "tasks_per_epoch",
                self.tasks_per_epoch,
                format!("an integer in 1..={MAX_TASKS_PER_EPOCH}"),
            ));
        }
        if self.tasks_per_epoch == 0 {
            return Err(Error::config("tasks_per_epoch", 0, "an integer ≥ 1"));
        }
        // ε₀ is the length of the probe θ ± ε₀·v/‖v‖ in parameter space: beyond 1 it is no
        // longer a finite difference (the probe leaves the neighbourhood the HVP describes, and
        // a huge one makes the loss non-finite, which would be misread as a divergence).
        if !(self.fd_eps.is_finite() && self.fd_eps > 0.0 && self.fd_eps <= MAX_FD_EPS) {
            return Err(Error::config(
                "fd_eps",
                self.fd_eps,
                format!(
                    "a number in (0, {MAX_FD_EPS}] (the probe length of the finite-difference HVP; 1e-3 suits f32)"
                ),
            ));
        }
        if self.query_batch_size == 0 {
            return Err(Error::config("query_batch_size", 0, "an integer ≥ 1"));
        }
        Ok(())
    }

    /// The per-task meta-gradient settings.
    pub fn spec(&self) -> MetaGradSpec {
        MetaGradSpec {
            inner_lr: self.inner_lr,
            mode: self.mode,
            fd_eps: self.fd_eps,
            outer_loss: self.outer_loss,
        }
    }
}

/// One train task's offline data: the support split (inner loop) and the query split
/// (meta-loss), as read from its MCAP file.
#[derive(Debug, Clone, PartialEq)]
pub struct TaskData {
    /// The dataset's name, e.g. `train-003` (recorded in the run's config).
    pub name: String,
    /// Support split.
    pub support: Transitions,
    /// Query split.
    pub query: Transitions,
}

impl From<uav_env::Dataset> for TaskData {
    fn from(d: uav_env::Dataset) -> Self {
        Self {
            name: d.meta.name,
            support: d.support,
            query: d.query,
        }
    }
}

/// Checks every task's splits fit the networks of `learner`, naming the task and split.
pub(crate) fn check_tasks(tasks: &[TaskData], learner: &LearnerConfig) -> Result<()> {
    if tasks.is_empty() {
        return Err(Error::config("tasks", 0, "at least one train task"));
    }
    for t in tasks {
        for (split, data) in [("support", &t.support), ("query", &t.query)] {
            check_dataset(data, learner.agents, &learner.net).map_err(|e| {
                Error::shape(
                    format!("task `{}`, {split} split", t.name),
                    e,
                    "data that fits the networks",
                )
            })?;
        }
    }
    Ok(())
}

/// Sum of loss values, for averaging.
pub(crate) fn add_values(acc: &mut LossValues, x: &LossValues) {
    acc.total += x.total;
    acc.td += x.td;
    acc.conservative += x.conservative;
}
