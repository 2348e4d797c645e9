//! The non-meta algorithms trained on all train tasks at once (`mcqr-cli train`): the
//! baseline that meta-training is compared with.
//!
//! One epoch is one pass, in shuffled minibatches, over the pooled *support* splits of all
//! train tasks, each step the ordinary offline step (global clip, Adam, Polyak target): it is
//! a [`Learner`] over the pooled data, so it takes the fast host step. The
//! pooled *query* splits are held out: their loss at θ (with θ̂) after every epoch is the
//! "query loss" that picks the best checkpoint, as the meta-learner's query loss does.

use serde::{Deserialize, Serialize};
use uav_env::Transitions;

use crate::batch::Batch;
use crate::error::{Error, Result};
use crate::loss::LossValues;
use crate::maml::state::{EpochMetrics, TrainState};
use crate::maml::{TaskData, add_values, check_tasks};
use crate::optim::detached;
use crate::qnet::AgentNets;
use crate::trainer::{Learner, LearnerConfig, loss_values_at};

/// Settings of a multi-task training run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrainConfig {
    /// The learner (design §4 settings); `algorithm` must be one of the six plain ones.
    pub learner: LearnerConfig,
    /// Epochs over the pooled support splits.
    pub epochs: usize,
    /// Rows per forward pass when evaluating the query loss (memory only; no effect on
    /// the value).
    pub eval_batch_size: usize,
}

impl TrainConfig {
    /// design §4's learner for `algorithm`, `epochs` epochs.
    pub fn paper(
        algorithm: crate::Algorithm,
        agents: usize,
        obs_dim: usize,
        num_actions: usize,
        epochs: usize,
    ) -> Self {
        Self {
            learner: LearnerConfig::paper(algorithm, agents, obs_dim, num_actions),
            epochs,
            eval_batch_size: 1024,
        }
    }

    /// Checks every field, naming the first bad one.
    pub fn validate(&self) -> Result<()> {
        self.learner.validate()?;
        if self.learner.algorithm.is_meta() {
            return Err(Error::config(
                "algorithm",
                self.learner.algorithm,
                "a plain algorithm: i-dqn, ctde-dqn, i-cql, ctde-cql, i-cqr, ctde-cqr (use `meta-train` for the m-* ones)",
            ));
        }
        if self.eval_batch_size == 0 {
            return Err(Error::config("eval_batch_size", 0, "an integer ≥ 1"));
        }
        Ok(())
    }
}

/// Rows of several datasets as one (same agents and observation length, checked before).
fn pool<'t>(sets: impl Iterator<Item = &'t Transitions>) -> Result<Transitions> {
    let mut out: Option<Transitions> = None;
    for t in sets {
        let o = out.get_or_insert_with(|| Transitions::new(t.agents, t.obs_dim));
        o.extend_from(t)
            .map_err(|e| Error::config("tasks", "mixed shapes", e.to_string()))?;
    }
    Ok(out.expect("at least one task (checked)"))
}

/// A plain offline learner over the pooled train tasks: a [`Learner`] on the pooled support
/// splits, with the pooled query splits held out.
#[derive(Debug)]
pub struct MultiTaskLearner {
    config: TrainConfig,
    learner: Learner,
    support: Transitions,
    query: Transitions,
}

impl MultiTaskLearner {
    /// Fresh networks from `config.learner.seed`, over the splits of `tasks`.
    pub fn new(config: TrainConfig, tasks: &[TaskData]) -> Result<Self> {
        config.validate()?;
        check_tasks(tasks, &config.learner)?;
        // The learner's weights and shuffle stream come from the seed as for one task.
        let learner = Learner::new(config.learner.clone())?;
        Ok(Self {
            support: pool(tasks.iter().map(|t| &t.support))?,
            query: pool(tasks.iter().map(|t| &t.query))?,
            config,
            learner,
        })
    }

    /// Its config.
    pub fn config(&self) -> &TrainConfig {
        &self.config
    }

    /// θ.
    pub fn online(&self) -> &AgentNets {
        self.learner.online()
    }

    /// θ̂.
    pub fn target(&self) -> &AgentNets {
        self.learner.target()
    }

    /// Epochs done.
    pub fn epoch(&self) -> usize {
        self.learner.epochs()
    }

    /// The loss of the pooled query splits at θ with θ̂.
    pub fn query_loss(&self) -> LossValues {
        let n = self.query.len();
        let rows: Vec<usize> = (0..n).collect();
        let mut sum = LossValues::default();
        let l = &self.learner;
        for chunk in rows.chunks(self.config.eval_batch_size) {
            let b = Batch::from_rows(&self.query, chunk, l.device());
            let v = loss_values_at(l.loss(), l.online(), l.target(), &b);
            let w = chunk.len() as f32 / n as f32;
            add_values(
                &mut sum,
                &LossValues {
                    total: v.total * w,
                    td: v.td * w,
                    conservative: v.conservative * w,
                },
            );
        }
        sum
    }

    /// One epoch over the pooled support splits, then the query loss. Stops with
    /// [`Error::Diverged`] at a non-finite loss, gradient norm, weight or query loss.
    pub fn train_epoch(&mut self) -> Result<EpochMetrics> {
        let stats = self.learner.train_epoch(&self.support)?;
        let query = self.query_loss();
        if !query.total.is_finite() {
            return Err(Error::diverged(self.learner.epochs(), "the query loss"));
        }
        Ok(EpochMetrics {
            epoch: self.learner.epochs(),
            tasks: Vec::new(),
            support: stats.loss,
            query,
            grad_norm: self.learner.last_epoch_grad_norm().to_vec(),
            steps: self.learner.steps(),
        })
    }

    pub(crate) fn snapshot(&self) -> Result<TrainState> {
        let l = &self.learner;
        Ok(TrainState {
            epoch: l.epochs(),
            steps: l.steps(),
            rng: l.rng().clone(),
            online: detached(l.online()),
            target: Some(detached(l.target())),
            optim: l.optim_state()?,
        })
    }

    pub(crate) fn restore(&mut self, s: TrainState) -> Result<()> {
        let target = s.target.ok_or_else(|| Error::Checkpoint {
            path: "<run state>".into(),
            reason: "the saved state of a `train` run has no target networks".into(),
        })?;
        self.learner
            .restore(&s.online, target, &s.optim, s.rng, (s.epoch, s.steps))
    }
}
