//! The meta-learner: θ, the outer Adam, the sampling RNG, and one meta-epoch of
//! Algorithm 1.

use burn::prelude::*;
use rand::{RngExt, SeedableRng};
use rand_pcg::Pcg64;
use serde::{Deserialize, Serialize};

use crate::batch::Batch;
use crate::error::{Error, Result};
use crate::loss::{LossValues, OfflineLoss};
use crate::maml::meta_grad::{mean_values, task_meta_gradient};
use crate::maml::param_vec::ParamVec;
use crate::maml::{MetaConfig, TaskData, check_tasks};
use crate::optim::{Optimiser, detached};
use crate::qnet::AgentNets;
use crate::trainer::train_device;

/// What one meta-epoch did.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MetaEpochStats {
    /// Indices of the sampled tasks, in the order they were used.
    pub tasks: Vec<usize>,
    /// Mean over the sampled tasks of the support loss at θ (first inner batch).
    pub support: LossValues,
    /// Mean over the sampled tasks of the query loss at the adapted θ′.
    pub query: LossValues,
    /// Global norm of the averaged meta-gradient before clipping, per clipping group.
    pub grad_norm: Vec<f32>,
}

/// The minibatches one task contributes to a meta-epoch.
#[derive(Debug, Clone)]
pub struct TaskDraw {
    /// Index of the task.
    pub task: usize,
    /// k support minibatches, one per inner step.
    pub support: Vec<Batch>,
    /// The query minibatch.
    pub query: Batch,
}

/// MAML over the offline loss of a meta algorithm (SPEC §4.1): meta-parameters θ (one
/// network per agent), the outer Adam with global clipping, and the seeded RNG that picks
/// tasks and minibatches. Holds the train tasks by reference.
#[derive(Debug)]
pub struct MetaLearner<'a> {
    config: MetaConfig,
    tasks: &'a [TaskData],
    device: Device,
    loss: OfflineLoss,
    theta: AgentNets,
    optim: Optimiser,
    rng: Pcg64,
    epoch: usize,
}

/// `m` distinct indices of `0..n` (all of them, shuffled, when m ≥ n): a partial
/// Fisher–Yates shuffle, so the draw only depends on the RNG stream.
fn sample_distinct(n: usize, m: usize, rng: &mut Pcg64) -> Vec<usize> {
    let m = m.min(n);
    let mut idx: Vec<usize> = (0..n).collect();
    for i in 0..m {
        let j = rng.random_range(i..n);
        idx.swap(i, j);
    }
    idx.truncate(m);
    idx
}

impl<'a> MetaLearner<'a> {
    /// A meta-learner with fresh θ drawn from `config.learner.seed`.
    pub fn new(config: MetaConfig, tasks: &'a [TaskData]) -> Result<Self> {
        config.validate()?;
        let device = train_device();
        let theta = AgentNets::init(
            &config.learner.net,
            config.learner.agents,
            config.learner.seed,
            &device,
        )?;
        Self::with_nets(config, tasks, theta)
    }

    /// A meta-learner starting from given θ (fresh Adam state, RNG from the seed).
    pub fn with_nets(config: MetaConfig, tasks: &'a [TaskData], theta: AgentNets) -> Result<Self> {
        config.validate()?;
        check_tasks(tasks, &config.learner)?;
        if config.tasks_per_epoch > tasks.len() {
            return Err(Error::config(
                "tasks_per_epoch",
                config.tasks_per_epoch,
                format!(
                    "an integer in [1, {}] (the number of train tasks)",
                    tasks.len()
                ),
            ));
        }
        if theta.agents() != config.learner.agents || theta.config() != config.learner.net {
            return Err(Error::shape(
                "meta-parameters",
                format!("{} × {:?}", theta.agents(), theta.config()),
                format!("{} × {:?}", config.learner.agents, config.learner.net),
            ));
        }
        let device = train_device();
        let theta = rebuild(&theta, &device)?;
        let loss = config.learner.loss.init(config.learner.net.quantiles)?;
        let optim = Optimiser::new(config.learner.optim.clone(), config.learner.loss.mixer)?;
        // A stream of its own, apart from the weight initialisation's.
        let rng = Pcg64::seed_from_u64(config.learner.seed ^ 0x4d41_4d4c_5441_534b);
        Ok(Self {
            config,
            tasks,
            device,
            loss,
            theta,
            optim,
            rng,
            epoch: 0,
        })
    }

    /// Its config.
    pub fn config(&self) -> &MetaConfig {
        &self.config
    }

    /// The loss.
    pub fn loss(&self) -> &OfflineLoss {
        &self.loss
    }

    /// The meta-parameters θ.
    pub fn params(&self) -> &AgentNets {
        &self.theta
    }

    /// Meta-epochs done.
    pub fn epoch(&self) -> usize {
        self.epoch
    }

    /// Step 1 of a meta-epoch: sample U tasks, and per task k support minibatches and one
    /// query minibatch (rows without replacement within a minibatch). Advances the RNG.
    pub fn draw(&mut self) -> Vec<TaskDraw> {
        let cfg = &self.config;
        let picks = sample_distinct(self.tasks.len(), cfg.tasks_per_epoch, &mut self.rng);
        picks
            .into_iter()
            .map(|task| {
                let t = &self.tasks[task];
                let support = (0..cfg.inner_steps)
                    .map(|_| {
                        let rows =
                            sample_distinct(t.support.len(), cfg.learner.batch_size, &mut self.rng);
                        Batch::from_rows(&t.support, &rows, &self.device)
                    })
                    .collect();
                let rows = sample_distinct(t.query.len(), cfg.query_batch_size, &mut self.rng);
                let query = Batch::from_rows(&t.query, &rows, &self.device);
                TaskDraw {
                    task,
                    support,
                    query,
                }
            })
            .collect()
    }

    /// Steps 2–3: the meta-gradient of every drawn task at the current θ, averaged, with the
    /// mean support and query losses. Bellman targets come from stop-gradient θ.
    pub fn meta_gradient(&self, draws: &[TaskDraw]) -> (ParamVec, LossValues, LossValues) {
        let target = detached(&self.theta);
        let spec = self.config.spec();
        let mut sum: Option<ParamVec> = None;
        let mut support = Vec::with_capacity(draws.len());
        let mut query = Vec::with_capacity(draws.len());
        for d in draws {
            let g = task_meta_gradient(
                &self.loss,
                &self.theta,
                &target,
                &d.support,
                &d.query,
                &spec,
            );
            support.push(g.support);
            query.push(g.query);
            match sum.as_mut() {
                Some(s) => s.add_scaled(1.0, &g.grad),
                None => sum = Some(g.grad),
            }
        }
        let mut g = sum.expect("at least one task per epoch (validated)");
        g.scale(1.0 / draws.len() as f64);
        (g, mean_values(&support), mean_values(&query))
    }

    /// Step 4: one Adam step on θ with the global clip of the learner config. Returns the
    /// pre-clip norms.
    pub fn apply(&mut self, meta_grad: &ParamVec) -> Vec<f32> {
        let theta = std::mem::replace(&mut self.theta, AgentNets { nets: Vec::new() });
        let (theta, norms) = self.optim.step(theta, meta_grad.to_grads());
        self.theta = theta;
        norms
    }

    /// One meta-epoch of Algorithm 1: draw, meta-gradient, outer step.
    pub fn meta_epoch(&mut self) -> MetaEpochStats {
        let draws = self.draw();
        let (g, support, query) = self.meta_gradient(&draws);
        let grad_norm = self.apply(&g);
        self.epoch += 1;
        MetaEpochStats {
            tasks: draws.iter().map(|d| d.task).collect(),
            support,
            query,
            grad_norm,
        }
    }

    /// The optimiser (its state is part of a resumable run).
    pub fn optimiser(&self) -> &Optimiser {
        &self.optim
    }

    /// Everything needed to continue exactly where this learner is.
    pub(crate) fn snapshot(&self) -> Result<super::run::TrainState> {
        Ok(super::run::TrainState {
            epoch: self.epoch,
            steps: self.epoch as u64,
            rng: self.rng.clone(),
            online: detached(&self.theta),
            target: None,
            optim: self.optim.state_bytes()?,
        })
    }

    /// Restores a [`snapshot`](Self::snapshot).
    pub(crate) fn restore(&mut self, s: super::run::TrainState) -> Result<()> {
        self.theta = rebuild(&s.online, &self.device)?;
        self.optim.load_state_bytes(&s.optim)?;
        self.rng = s.rng;
        self.epoch = s.epoch;
        Ok(())
    }
}

/// The same networks as fresh leaf parameters on `device`, same (deterministic) ids.
pub(crate) fn rebuild(nets: &AgentNets, device: &Device) -> Result<AgentNets> {
    let cfg = nets.config();
    let nets = nets
        .nets
        .iter()
        .enumerate()
        .map(|(i, n)| cfg.from_parameters(i, &n.parameters(), device))
        .collect::<Result<_>>()?;
    Ok(AgentNets { nets })
}
