//! The non-meta algorithms trained on all train tasks at once (`mcqr-cli train`): the
//! baseline that meta-training is compared with.
//!
//! One epoch is one pass, in shuffled minibatches, over the pooled *support* splits of all
//! train tasks, each step the ordinary offline step (global clip, Adam, Polyak target). The
//! pooled *query* splits are held out: their loss at θ (with θ̂) after every epoch is the
//! "query loss" that picks the best checkpoint, as the meta-learner's query loss does.

use burn::prelude::*;
use rand::SeedableRng;
use rand_pcg::Pcg64;
use serde::{Deserialize, Serialize};
use uav_env::Transitions;

use crate::batch::{Batch, shuffled_batches};
use crate::error::{Error, Result};
use crate::loss::{LossValues, OfflineLoss};
use crate::maml::meta_learner::rebuild;
use crate::maml::run::{EpochMetrics, TrainState};
use crate::maml::{TaskData, add_values, check_tasks};
use crate::optim::{Optimiser, detached};
use crate::qnet::AgentNets;
use crate::trainer::{LearnerConfig, gradients_at, loss_at, train_device};

/// Settings of a multi-task training run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrainConfig {
    /// The learner (SPEC §4 settings); `algorithm` must be one of the six plain ones.
    pub learner: LearnerConfig,
    /// Epochs over the pooled support splits.
    pub epochs: usize,
    /// Rows per forward pass when evaluating the query loss (memory only; no effect on
    /// the value).
    pub eval_batch_size: usize,
}

impl TrainConfig {
    /// SPEC §4's learner for `algorithm`, `epochs` epochs.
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

/// A plain offline learner over the pooled train tasks.
#[derive(Debug)]
pub struct MultiTaskLearner {
    config: TrainConfig,
    device: Device,
    loss: OfflineLoss,
    online: AgentNets,
    target: AgentNets,
    optim: Optimiser,
    rng: Pcg64,
    epoch: usize,
    steps: u64,
    support: Transitions,
    query: Transitions,
}

impl MultiTaskLearner {
    /// Fresh networks from `config.learner.seed`, over the splits of `tasks`.
    pub fn new(config: TrainConfig, tasks: &[TaskData]) -> Result<Self> {
        config.validate()?;
        check_tasks(tasks, &config.learner)?;
        let device = train_device();
        let lc = &config.learner;
        let online = AgentNets::init(&lc.net, lc.agents, lc.seed, &device)?;
        let target = detached(&online);
        let loss = lc.loss.init(lc.net.quantiles)?;
        let optim = Optimiser::new(lc.optim.clone(), lc.loss.mixer)?;
        // The same shuffle stream as `Learner` uses for one task.
        let rng = Pcg64::seed_from_u64(lc.seed ^ 0x5348_5546_464c_4553);
        Ok(Self {
            support: pool(tasks.iter().map(|t| &t.support))?,
            query: pool(tasks.iter().map(|t| &t.query))?,
            config,
            device,
            loss,
            online,
            target,
            optim,
            rng,
            epoch: 0,
            steps: 0,
        })
    }

    /// Its config.
    pub fn config(&self) -> &TrainConfig {
        &self.config
    }

    /// θ.
    pub fn online(&self) -> &AgentNets {
        &self.online
    }

    /// θ̂.
    pub fn target(&self) -> &AgentNets {
        &self.target
    }

    /// Epochs done.
    pub fn epoch(&self) -> usize {
        self.epoch
    }

    /// The loss of the pooled query splits at θ with θ̂.
    pub fn query_loss(&self) -> LossValues {
        let n = self.query.len();
        let rows: Vec<usize> = (0..n).collect();
        let mut sum = LossValues::default();
        for chunk in rows.chunks(self.config.eval_batch_size) {
            let b = Batch::from_rows(&self.query, chunk, &self.device);
            let v = loss_at(&self.loss, &self.online, &self.target, &b).values();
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

    /// One epoch over the pooled support splits, then the query loss.
    pub fn train_epoch(&mut self) -> Result<EpochMetrics> {
        let lc = &self.config.learner;
        let batches = shuffled_batches(
            self.support.len(),
            lc.batch_size,
            lc.drop_last,
            &mut self.rng,
        );
        let mut sum = LossValues::default();
        let mut norm_sum: Vec<f32> = Vec::new();
        for rows in &batches {
            let batch = Batch::from_rows(&self.support, rows, &self.device);
            let (grads, values) = gradients_at(&self.loss, &self.online, &self.target, &batch);
            let online = std::mem::replace(&mut self.online, AgentNets { nets: Vec::new() });
            let target = std::mem::replace(&mut self.target, AgentNets { nets: Vec::new() });
            // Adam and the Polyak update in one pass (same bits as `step` + `polyak_update`).
            let (online, target, norms) = self
                .optim
                .step_polyak(online, grads, target, lc.target_tau)
                .expect("online and target networks share one shape");
            self.online = online;
            self.target = target;
            self.steps += 1;
            add_values(&mut sum, &values);
            norm_sum.resize(norms.len(), 0.0);
            for (a, n) in norm_sum.iter_mut().zip(norms) {
                *a += n;
            }
        }
        let k = batches.len().max(1) as f32;
        self.epoch += 1;
        Ok(EpochMetrics {
            epoch: self.epoch,
            tasks: Vec::new(),
            support: LossValues {
                total: sum.total / k,
                td: sum.td / k,
                conservative: sum.conservative / k,
            },
            query: self.query_loss(),
            grad_norm: norm_sum.into_iter().map(|n| n / k).collect(),
            steps: self.steps,
        })
    }

    pub(crate) fn snapshot(&self) -> Result<TrainState> {
        Ok(TrainState {
            epoch: self.epoch,
            steps: self.steps,
            rng: self.rng.clone(),
            online: detached(&self.online),
            target: Some(detached(&self.target)),
            optim: self.optim.state_bytes()?,
        })
    }

    pub(crate) fn restore(&mut self, s: TrainState) -> Result<()> {
        self.online = rebuild(&s.online, &self.device)?;
        let target = s.target.ok_or_else(|| Error::Checkpoint {
            path: "<run state>".into(),
            reason: "the saved state of a `train` run has no target networks".into(),
        })?;
        self.target = detached(&target);
        self.optim.load_state_bytes(&s.optim)?;
        self.rng = s.rng;
        self.epoch = s.epoch;
        self.steps = s.steps;
        Ok(())
    }
}
