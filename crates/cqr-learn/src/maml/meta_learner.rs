//! The meta-learner: θ, the outer Adam, the sampling RNG, and one meta-epoch of
//! Algorithm 1.

use burn::prelude::*;
use rand::{RngExt, SeedableRng};
use rand_pcg::Pcg64;
use serde::{Deserialize, Serialize};

use crate::batch::{Batch, shuffled_batches};
use crate::error::{Error, Result};
use crate::loss::{LossValues, OfflineLoss};
use crate::maml::meta_grad::{
    TaskGradient, mean_values, task_meta_gradient, task_meta_gradient_on_sets,
};
use crate::maml::param_vec::ParamVec;
use crate::maml::{MetaBudget, MetaConfig, TaskData, check_tasks};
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
    /// Mean over the sampled tasks of the query loss at the adapted θ′ (at θ with the
    /// authors' outer loss, [`OuterLoss::Initial`](super::OuterLoss::Initial)).
    pub query: LossValues,
    /// Global norm of the averaged meta-gradient before clipping, per clipping group (mean
    /// over the epoch's outer steps).
    pub grad_norm: Vec<f32>,
    /// Outer Adam steps the epoch took (1, or the number of query minibatches).
    pub steps: usize,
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

/// MAML over the offline loss of a meta algorithm (design §4.1): meta-parameters θ (one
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
    /// Outer steps taken so far.
    steps: u64,
    /// Every task's support and query sets as minibatches in row order, built on first use
    /// (`whole-set` and `per-query-minibatch` budgets).
    sets: Vec<Option<TaskSets>>,
}

/// A task's splits cut into minibatches in row order.
#[derive(Debug)]
struct TaskSets {
    support: Vec<Batch>,
    query: Vec<Batch>,
}

/// `data` in minibatches of `size` rows in row order, the last one possibly short.
fn in_row_order(data: &uav_env::Transitions, size: usize, device: &Device) -> Vec<Batch> {
    let rows: Vec<usize> = (0..data.len()).collect();
    rows.chunks(size)
        .map(|r| Batch::from_rows(data, r, device))
        .collect()
}

/// What [`Error::Diverged`] names when the support loss at θ is not finite (the outer
/// learning rate η₂ moved θ too far).
pub const DIVERGED_THETA_LOSS: &str = "the support loss at the meta-parameters θ";
/// ... when the query loss at the adapted θ′ is not finite (the inner learning rate η₁).
pub const DIVERGED_ADAPTED: &str = "the query loss at the adapted parameters θ′";
/// ... when the meta-gradient is not finite (taken through the inner steps: η₁).
pub const DIVERGED_META_GRADIENT: &str = "the meta-gradient";

/// Checks that the losses, the gradient norms and θ are finite.
fn check_finite(
    epoch: usize,
    losses: &[&LossValues],
    grad_norm: &[f32],
    theta: &AgentNets,
) -> Result<()> {
    let finite =
        |l: &LossValues| l.total.is_finite() && l.td.is_finite() && l.conservative.is_finite();
    // losses = [support at θ, query at θ′]: a finite support loss with a non-finite query
    // loss means the inner steps (η₁) blew θ′ up; a non-finite support loss, that the outer
    // steps (η₂) did θ.
    if let Some(l) = losses.first()
        && !finite(l)
    {
        return Err(Error::diverged(epoch, DIVERGED_THETA_LOSS));
    }
    if losses.iter().any(|l| !finite(l)) {
        return Err(Error::diverged(epoch, DIVERGED_ADAPTED));
    }
    if grad_norm.iter().any(|g| !g.is_finite()) {
        return Err(Error::diverged(epoch, DIVERGED_META_GRADIENT));
    }
    if !crate::trainer::params_finite(theta) {
        return Err(Error::diverged(epoch, "the meta-parameters θ"));
    }
    Ok(())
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
        let theta = theta.rebuilt(&device)?;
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
            steps: 0,
            sets: (0..tasks.len()).map(|_| None).collect(),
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

    /// Outer steps taken so far.
    pub fn steps(&self) -> u64 {
        self.steps
    }

    /// Step 1 of a `minibatch` meta-epoch: sample U tasks, and per task k support minibatches
    /// and one query minibatch (rows without replacement within a minibatch). Advances the
    /// RNG.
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

    /// Steps 2–3 of a `minibatch` meta-epoch: the meta-gradient of every drawn task at the
    /// current θ, averaged, with the mean support and query losses. Bellman targets come from
    /// stop-gradient θ.
    pub fn meta_gradient(&self, draws: &[TaskDraw]) -> (ParamVec, LossValues, LossValues) {
        let target = detached(&self.theta);
        let spec = self.config.spec();
        let mut sum = TaskSum::default();
        for d in draws {
            sum.add(task_meta_gradient(
                &self.loss,
                &self.theta,
                &target,
                &d.support,
                &d.query,
                &spec,
            ));
        }
        sum.mean()
    }

    /// Step 4: one Adam step on θ with the global clip of the learner config. Returns the
    /// pre-clip norms.
    pub fn apply(&mut self, meta_grad: &ParamVec) -> Vec<f32> {
        let theta = std::mem::replace(&mut self.theta, AgentNets { nets: Vec::new() });
        let (theta, norms) = self.optim.step(theta, meta_grad.to_grads());
        self.theta = theta;
        norms
    }

    /// Task `u`'s support and query sets in row-order minibatches (built once).
    fn sets_of(&mut self, u: usize) -> &TaskSets {
        let (b, q) = (self.config.learner.batch_size, self.config.query_batch_size);
        let (task, device) = (&self.tasks[u], &self.device);
        self.sets[u].get_or_insert_with(|| TaskSets {
            support: in_row_order(&task.support, b, device),
            query: in_row_order(&task.query, q, device),
        })
    }

    /// The averaged meta-gradient over `tasks` at the current θ, each task's inner steps on
    /// its whole support set and its query loss on `query(u)` (whole set, or one minibatch).
    fn set_meta_gradient(
        &mut self,
        tasks: &[usize],
        query: &dyn Fn(&TaskSets, usize) -> Vec<Batch>,
    ) -> (ParamVec, LossValues, LossValues) {
        for &u in tasks {
            self.sets_of(u);
        }
        let target = detached(&self.theta);
        let spec = self.config.spec();
        let mut sum = TaskSum::default();
        for (k, &u) in tasks.iter().enumerate() {
            let sets = self.sets[u].as_ref().expect("built above");
            let q = query(sets, k);
            sum.add(task_meta_gradient_on_sets(
                &self.loss,
                &self.theta,
                &target,
                &sets.support,
                self.config.inner_steps,
                &q,
                &spec,
            ));
        }
        sum.mean()
    }

    /// Steps 2–3 of a `whole-set` meta-epoch for the given task indices: each task's
    /// meta-gradient at the current θ on its whole support and query sets (minibatches in row
    /// order), averaged, with the mean support and query losses. Does not touch the RNG.
    pub fn whole_set_meta_gradient(
        &mut self,
        tasks: &[usize],
    ) -> (ParamVec, LossValues, LossValues) {
        self.set_meta_gradient(tasks, &|s: &TaskSets, _| s.query.clone())
    }

    /// One meta-epoch of Algorithm 1 under the config's [`MetaBudget`]: sample tasks,
    /// meta-gradient(s), outer step(s). A non-finite loss, meta-gradient or θ stops it with
    /// [`Error::Diverged`].
    pub fn meta_epoch(&mut self) -> Result<MetaEpochStats> {
        let epoch = self.epoch + 1;
        let stats = match self.config.budget {
            MetaBudget::Minibatch => {
                let draws = self.draw();
                let (g, support, query) = self.meta_gradient(&draws);
                let grad_norm = self.apply(&g);
                check_finite(epoch, &[&support, &query], &grad_norm, &self.theta)?;
                MetaEpochStats {
                    tasks: draws.iter().map(|d| d.task).collect(),
                    support,
                    query,
                    grad_norm,
                    steps: 1,
                }
            }
            MetaBudget::WholeSet => {
                let tasks =
                    sample_distinct(self.tasks.len(), self.config.tasks_per_epoch, &mut self.rng);
                let (g, support, query) = self.whole_set_meta_gradient(&tasks);
                let grad_norm = self.apply(&g);
                check_finite(epoch, &[&support, &query], &grad_norm, &self.theta)?;
                MetaEpochStats {
                    tasks,
                    support,
                    query,
                    grad_norm,
                    steps: 1,
                }
            }
            MetaBudget::PerQueryMinibatch => self.per_query_minibatch_epoch(epoch)?,
        };
        self.epoch = epoch;
        self.steps += stats.steps as u64;
        Ok(stats)
    }

    /// A `per-query-minibatch` meta-epoch (see [`MetaBudget`]): one outer step per query
    /// minibatch index m.
    fn per_query_minibatch_epoch(&mut self, epoch: usize) -> Result<MetaEpochStats> {
        let cfg = &self.config;
        let tasks = sample_distinct(self.tasks.len(), cfg.tasks_per_epoch, &mut self.rng);
        // Each sampled task's query set, shuffled into minibatches (in sampling order).
        let shuffles: Vec<Vec<Vec<usize>>> = tasks
            .iter()
            .map(|&u| {
                shuffled_batches(
                    self.tasks[u].query.len(),
                    cfg.query_batch_size,
                    false,
                    &mut self.rng,
                )
            })
            .collect();
        let steps = shuffles.iter().map(Vec::len).max().unwrap_or(0).max(1);
        let (mut support, mut query) = (Vec::new(), Vec::new());
        let mut norm_sum: Vec<f32> = Vec::new();
        for m in 0..steps {
            let (data, device) = (self.tasks, self.device.clone());
            let batch_of = |_: &TaskSets, k: usize| {
                let rows = &shuffles[k][m % shuffles[k].len()];
                vec![Batch::from_rows(&data[tasks[k]].query, rows, &device)]
            };
            let (g, s, q) = self.set_meta_gradient(&tasks, &batch_of);
            let norms = self.apply(&g);
            check_finite(epoch, &[&s, &q], &norms, &self.theta)?;
            support.push(s);
            query.push(q);
            norm_sum.resize(norms.len(), 0.0);
            for (a, n) in norm_sum.iter_mut().zip(norms) {
                *a += n;
            }
        }
        let k = steps as f32;
        Ok(MetaEpochStats {
            tasks,
            support: mean_values(&support),
            query: mean_values(&query),
            grad_norm: norm_sum.into_iter().map(|n| n / k).collect(),
            steps,
        })
    }

    /// The optimiser (its state is part of a resumable run).
    pub fn optimiser(&self) -> &Optimiser {
        &self.optim
    }

    /// Everything needed to continue exactly where this learner is.
    pub(crate) fn snapshot(&self) -> Result<super::state::TrainState> {
        Ok(super::state::TrainState {
            epoch: self.epoch,
            steps: self.steps,
            rng: self.rng.clone(),
            online: detached(&self.theta),
            target: None,
            optim: self.optim.state_bytes()?,
        })
    }

    /// Restores a [`snapshot`](Self::snapshot).
    pub(crate) fn restore(&mut self, s: super::state::TrainState) -> Result<()> {
        self.theta = s.online.rebuilt(&self.device)?;
        self.optim.load_state_bytes(&s.optim)?;
        self.rng = s.rng;
        self.epoch = s.epoch;
        self.steps = s.steps;
        Ok(())
    }
}

/// The sum of an epoch's task meta-gradients, in task order, with their losses.
#[derive(Default)]
struct TaskSum {
    grad: Option<ParamVec>,
    support: Vec<LossValues>,
    query: Vec<LossValues>,
}

impl TaskSum {
    fn add(&mut self, g: TaskGradient) {
        self.support.push(g.support);
        self.query.push(g.query);
        match self.grad.as_mut() {
            Some(s) => s.add_scaled(1.0, &g.grad),
            None => self.grad = Some(g.grad),
        }
    }

    /// The averaged meta-gradient and the mean support and query losses.
    fn mean(self) -> (ParamVec, LossValues, LossValues) {
        let mut g = self.grad.expect("at least one task per epoch (validated)");
        g.scale(1.0 / self.support.len() as f64);
        (g, mean_values(&self.support), mean_values(&self.query))
    }
}
