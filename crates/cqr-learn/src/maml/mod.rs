//! MAML over the offline losses (design §4.1, the paper's Algorithm 1) and the plain
//! multi-task trainer of the non-meta algorithms, with the run plumbing both share.
//!
//! One meta-epoch (Algorithm 1, paper `Meta_off_Alg`; the default `whole-set`
//! [`MetaBudget`], one outer step):
//!
//! ```text
//! T ← stop-gradient(θ)                                  Bellman targets of this epoch
//! sample U of the train tasks (seeded, without replacement)
//! for each sampled task u:
//!     θ′_u ← θ − η₁∇L_support(θ)       k inner SGD steps, each on the whole support set
//!     g_u  ← ∇_θ L_query(θ′_u)          on the whole query set; first-order, or
//!                                       second-order via FD Hessian-vector products
//! g ← mean_u g_u
//! θ ← Adam(θ, clip_global(g), η₂)
//! ```
//!
//! The other budgets change only which data each L is on and how many outer steps an epoch
//! takes; see [`MetaBudget`].
//!
//! The pieces: [`param_vec`] (vectors in parameter space and fast weights that keep the
//! parameter ids), [`meta_grad`] (one task's meta-gradient), [`MetaLearner`] (the epoch
//! above), [`MultiTaskLearner`] (the non-meta algorithms over all train tasks) and
//! [`run`] (config, checkpoints, `metrics.jsonl`, resume): [`meta_train`] and [`train`] are
//! the library entry points of `mcqr-cli meta-train` and `mcqr-cli train`.
//!
//! ```no_run
//! use cqr_learn::maml::{MetaConfig, RunOptions, TaskData, meta_train};
//! use cqr_learn::Algorithm;
//! # fn tasks() -> Vec<TaskData> { unimplemented!() }
//! let tasks: Vec<TaskData> = tasks(); // support + query split of every train task
//! let cfg = MetaConfig::paper(Algorithm::MCtdeCqr, 2, 12, 55);
//! let summary = meta_train(&cfg, &tasks, &RunOptions::new("runs/m-ctde-cqr"), &mut ())?;
//! println!("best query loss {} at epoch {}", summary.best_query_loss, summary.best_epoch);
//! # Ok::<(), cqr_learn::Error>(())
//! ```

pub mod meta_grad;
mod meta_learner;
mod multitask;
pub mod param_vec;
pub mod run;
mod state;

use std::fmt;
use std::str::FromStr;

use serde::{Deserialize, Serialize};
use uav_env::Transitions;

use crate::algorithm::Algorithm;
use crate::batch::check_dataset;
use crate::error::{Error, Result};
use crate::loss::LossValues;
use crate::trainer::LearnerConfig;

pub use meta_grad::{
    MetaGradSpec, TaskGradient, adapt, grad_vec, hessian_vector_product, maml_objective,
    set_grad_vec, task_meta_gradient, task_meta_gradient_on_sets,
};
pub use meta_learner::{
    DIVERGED_ADAPTED, DIVERGED_META_GRADIENT, DIVERGED_THETA_LOSS, MetaEpochStats, MetaLearner,
    TaskDraw,
};
pub use multitask::{MultiTaskLearner, TrainConfig};
pub use param_vec::{ParamVec, shifted};
pub use run::{
    EpochMetrics, RunHooks, RunOptions, RunState, RunStatus, RunSummary, meta_train, train,
};

/// How the meta-gradient is computed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum MetaGradMode {
    /// FOMAML: g ≈ ∇L_q(θ′), the Hessian terms dropped.
    FirstOrder,
    /// Second-order MAML with finite-difference Hessian-vector products, chained backwards
    /// through the inner steps. Costs 2 extra gradients per inner step.
    #[default]
    FdHvp,
}

impl MetaGradMode {
    /// The CLI / config name: `first-order` or `fd-hvp`.
    pub fn name(self) -> &'static str {
        match self {
            MetaGradMode::FirstOrder => "first-order",
            MetaGradMode::FdHvp => "fd-hvp",
        }
    }
}

impl fmt::Display for MetaGradMode {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for MetaGradMode {
    type Err = Error;
    fn from_str(s: &str) -> Result<Self> {
        match s.trim().to_ascii_lowercase().replace('_', "-").as_str() {
            "first-order" | "fomaml" => Ok(MetaGradMode::FirstOrder),
            "fd-hvp" => Ok(MetaGradMode::FdHvp),
            _ => Err(Error::UnknownName {
                what: "meta-gradient mode",
                got: s.to_string(),
                allowed: "first-order, fd-hvp".into(),
            }),
        }
    }
}

/// Where the outer (query) loss of a task is taken.
///
/// MAML (Finn et al., the paper's Algorithm 1) differentiates the query loss at the adapted
/// parameters θ′ = θ − η₁∇L_support(θ). The authors' code evaluates the query loss at θ
/// itself, so its meta-gradient is ∇_θ L_query(θ): the inner step then has no effect on the
/// update, and the meta-training is a multi-task initialisation rather than MAML.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum OuterLoss {
    /// L_query(θ′) at the adapted parameters: MAML (default).
    #[default]
    Adapted,
    /// L_query(θ) at the meta-parameters: the authors' code.
    Initial,
}

impl OuterLoss {
    /// The config name: `adapted` or `initial`.
    pub fn name(self) -> &'static str {
        match self {
            OuterLoss::Adapted => "adapted",
            OuterLoss::Initial => "initial",
        }
    }

    /// Whether this is the default, MAML's θ′ (such configs serialize as before the option
    /// existed, so their recorded settings and stage keys are unchanged).
    pub fn is_adapted(&self) -> bool {
        *self == OuterLoss::Adapted
    }
}

impl fmt::Display for OuterLoss {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for OuterLoss {
    type Err = Error;
    fn from_str(s: &str) -> Result<Self> {
        match s.trim().to_ascii_lowercase().as_str() {
            "adapted" => Ok(OuterLoss::Adapted),
            "initial" => Ok(OuterLoss::Initial),
            _ => Err(Error::UnknownName {
                what: "meta outer loss",
                got: s.to_string(),
                allowed: "adapted (at θ′, MAML), initial (at θ, the authors' code)".into(),
            }),
        }
    }
}

/// How much data one meta-epoch reads and how many outer steps it takes (design §4.1). With a
/// task's support set S (its rows in order, cut into minibatches of `learner.batch_size`) and
/// query set Q (minibatches of `query_batch_size`), L_S and L_Q the mean of the minibatch
/// losses:
///
/// | budget | inner steps on | query loss on | outer steps per epoch |
/// |---|---|---|---|
/// | `whole-set` | all of S (row order) | all of Q (row order) | 1 |
/// | `minibatch` | one random minibatch of S per step | one random minibatch of Q | 1 |
/// | `per-query-minibatch` | all of S (row order) | minibatch m of a shuffle of Q | one per m |
///
/// The minibatches of S and Q under `whole-set` follow the row order, so they draw nothing
/// from the run's RNG (which only samples the tasks); the partition only matters through the
/// last, short minibatch, which weighs as much as a full one (as the authors' dataloader loop
/// averages its batches).
///
/// `per-query-minibatch`: the epoch samples its U tasks, then shuffles each sampled task's
/// query set into minibatches with the run's RNG (task by task, in sampling order). With M the
/// largest number of query minibatches among them, it takes M outer steps; step m recomputes
/// every task's whole-support-set inner step at the current θ (Bellman targets from the
/// current θ, stop-gradient), takes task u's query minibatch m mod M_u, averages the task
/// meta-gradients and steps Adam. At 3,000 rows and B = 64 that is 47 steps per epoch.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum MetaBudget {
    /// Algorithm 1 with "the support set" and "the query set" read as sets (default).
    #[default]
    WholeSet,
    /// One support minibatch per inner step and one query minibatch per task, sampled
    /// without replacement within a minibatch: the reading before the budgets existed.
    Minibatch,
    /// One outer step per query minibatch (a MAML practitioner's budget).
    PerQueryMinibatch,
}

impl MetaBudget {
    /// All three, as in the table.
    pub const ALL: [MetaBudget; 3] = [
        MetaBudget::WholeSet,
        MetaBudget::Minibatch,
        MetaBudget::PerQueryMinibatch,
    ];

    /// The CLI / config name: `whole-set`, `minibatch` or `per-query-minibatch`.
    pub fn name(self) -> &'static str {
        match self {
            MetaBudget::WholeSet => "whole-set",
            MetaBudget::Minibatch => "minibatch",
            MetaBudget::PerQueryMinibatch => "per-query-minibatch",
        }
    }
}

impl fmt::Display for MetaBudget {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for MetaBudget {
    type Err = Error;
    fn from_str(s: &str) -> Result<Self> {
        let key = s.trim().to_ascii_lowercase().replace('_', "-");
        MetaBudget::ALL
            .into_iter()
            .find(|b| b.name() == key)
            .ok_or_else(|| Error::UnknownName {
                what: "meta budget",
                got: s.to_string(),
                allowed: "whole-set, minibatch, per-query-minibatch".into(),
            })
    }
}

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
