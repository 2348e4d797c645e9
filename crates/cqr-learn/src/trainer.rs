//! Offline training: one optimiser step, epochs over a dataset, the loss at given parameters.
//!
//! Every step, loss value and gradient is computed on the host ([`crate::host_step`]): the
//! learner has one path. burn holds the parameters (storage, initialisation, shapes); its
//! autodiff forward and backward are the reference the host path is tested against
//! ([`crate::reference`]).

use burn::optim::GradientsParams;
use burn::prelude::*;
use rand::SeedableRng;
use rand_pcg::Pcg64;
use serde::{Deserialize, Serialize};
use uav_env::Transitions;

use crate::algorithm::Algorithm;
use crate::batch::{Batch, check_dataset, shuffled_batches};
use crate::error::{Error, Result};
use crate::host_step;
use crate::loss::{LossConfig, LossValues, OfflineLoss};
use crate::optim::{OptimConfig, Optimiser, detached};
use crate::qnet::{AgentNets, QNetConfig};

/// How long one Adam optimiser lives in a [`Learner`].
///
/// The paper's fine-tune keeps one Adam for the whole run. The authors' CTDE fine-tune files
/// build `torch.optim.Adam` inside their minibatch loop, so every step is a first Adam step:
/// with m̂ = g and v̂ = g² it moves each weight by lr·g/(|g| + ε), a sign step of size lr
/// with no momentum and no second-moment averaging.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum AdamScope {
    /// One Adam for the whole run (default).
    #[default]
    Run,
    /// A fresh Adam before every minibatch (the authors' CTDE fine-tunes).
    Minibatch,
}

impl AdamScope {
    /// Whether this is the default, one Adam for the run (such configs serialize as before
    /// the option existed, so their recorded settings and stage keys are unchanged).
    pub fn is_run(&self) -> bool {
        *self == AdamScope::Run
    }
}

/// Everything an offline learner needs. [`LearnerConfig::paper`] gives design §4's settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LearnerConfig {
    /// The algorithm (fixes loss kind and mixer; a meta algorithm trains its base loss here).
    pub algorithm: Algorithm,
    /// Number of agents I.
    pub agents: usize,
    /// Shape of each agent's network.
    pub net: QNetConfig,
    /// Loss settings (kind and mixer must match `algorithm`).
    pub loss: LossConfig,
    /// Adam and clipping.
    pub optim: OptimConfig,
    /// Polyak rate τ of the target networks, in (0, 1].
    pub target_tau: f64,
    /// Minibatch size.
    pub batch_size: usize,
    /// Drop the last, short minibatch of an epoch (PyTorch's `drop_last`; off as theirs).
    pub drop_last: bool,
    /// Seed of the initial weights and of the minibatch shuffles.
    pub seed: u64,
    /// One Adam for the run (default) or a fresh one every minibatch.
    #[serde(default, skip_serializing_if = "AdamScope::is_run")]
    pub adam_scope: AdamScope,
}

impl LearnerConfig {
    /// design §4: paper network (256-256, N = 8 for CQR, 1 otherwise), γ = 0.99, α = 1,
    /// κ = 1, Adam 1e-4, global clip 1.0, τ = 1e-3, batch 64.
    pub fn paper(algorithm: Algorithm, agents: usize, obs_dim: usize, num_actions: usize) -> Self {
        let base = algorithm.base();
        Self {
            algorithm,
            agents,
            net: QNetConfig::paper(obs_dim, num_actions, algorithm.default_quantiles()),
            loss: LossConfig::new(base.loss_kind(), base.mixer()),
            optim: OptimConfig::default(),
            target_tau: 1e-3,
            batch_size: 64,
            drop_last: false,
            seed: 0,
            adam_scope: AdamScope::Run,
        }
    }

    /// Checks every field and their consistency.
    pub fn validate(&self) -> Result<()> {
        if self.agents == 0 {
            return Err(Error::config("agents", 0, "an integer ≥ 1"));
        }
        self.net.validate()?;
        self.loss.validate(self.net.quantiles)?;
        self.optim.validate()?;
        /// `value` of `field` is the one `algorithm` uses, or the error naming both.
        fn uses<T: PartialEq + std::fmt::Debug>(
            field: &'static str,
            value: T,
            used: T,
            algorithm: Algorithm,
        ) -> Result<()> {
            if value == used {
                return Ok(());
            }
            let allowed = format!("{used:?} (what `{algorithm}` uses)");
            Err(Error::config(field, format!("{value:?}"), allowed))
        }
        let algorithm = self.algorithm;
        uses(
            "loss.kind",
            self.loss.kind,
            algorithm.loss_kind(),
            algorithm,
        )?;
        uses("loss.mixer", self.loss.mixer, algorithm.mixer(), algorithm)?;
        if !(self.target_tau > 0.0 && self.target_tau <= 1.0) {
            return Err(Error::config(
                "target_tau",
                self.target_tau,
                "a number in (0, 1]",
            ));
        }
        if self.batch_size == 0 {
            return Err(Error::config("batch_size", 0, "an integer ≥ 1"));
        }
        Ok(())
    }
}

pub use crate::device::{release_autodiff_records, train_device};

/// The loss of `batch` at `params` as numbers only (validation, a MAML objective): computed
/// at untracked copies of the parameters (the buffers shared, nothing copied), so burn
/// records no graph of it, and the records of those copies are swept once they are
/// dropped. A loss at tracked parameters that is never differentiated would leave its whole
/// graph, saved activations included, in burn's records (≈ 8 MB per 1,024-row evaluation);
/// untracked but unswept, the copies' own records would still grow ≈ 65–440 KB per call.
pub(crate) fn loss_values_at(
    loss: &OfflineLoss,
    params: &AgentNets,
    target: &AgentNets,
    batch: &Batch,
) -> LossValues {
    // The host forward (the same kernels as training, the same bits on every machine).
    let values = crate::host_step::loss_values(loss, params, target, batch);
    release_autodiff_records();
    values
}

/// A step's loss and gradient norms are finite, or training diverged in `epoch`.
pub(crate) fn check_step(epoch: usize, s: &StepStats) -> Result<()> {
    let l = &s.loss;
    if !(l.total.is_finite() && l.td.is_finite() && l.conservative.is_finite()) {
        return Err(Error::diverged(epoch, "the loss"));
    }
    if s.grad_norm.iter().any(|g| !g.is_finite()) {
        return Err(Error::diverged(epoch, "the gradient"));
    }
    Ok(())
}

/// Every weight of `nets` is finite.
pub(crate) fn params_finite(nets: &AgentNets) -> bool {
    nets.nets.iter().all(|n| {
        n.parameters()
            .iter()
            .all(|(w, b)| w.iter().chain(b).all(|x| x.is_finite()))
    })
}

/// Statistics of one step.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StepStats {
    /// Loss parts before the step.
    pub loss: LossValues,
    /// Global gradient norm before clipping, per clipping group (per agent or joint).
    pub grad_norm: Vec<f32>,
}

/// Mean statistics of one epoch.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct EpochStats {
    /// Mean loss parts over the epoch's minibatches.
    pub loss: LossValues,
    /// Number of gradient steps taken.
    pub steps: usize,
}

/// An offline learner: online networks θ, Polyak targets θ̂, the loss and the optimiser.
#[derive(Debug)]
pub struct Learner {
    config: LearnerConfig,
    device: Device,
    loss: OfflineLoss,
    online: AgentNets,
    target: AgentNets,
    optim: Optimiser,
    rng: Pcg64,
    steps: u64,
    /// Epochs done by [`train_epoch`](Self::train_epoch).
    epochs: usize,
    /// Mean pre-clip gradient norm per clipping group over the last epoch's steps.
    last_grad_norm: Vec<f32>,
    /// Buffers of the host-side step, reused between steps.
    scratch: host_step::Scratch,
}

impl Learner {
    /// A learner with fresh networks drawn from `config.seed`.
    pub fn new(config: LearnerConfig) -> Result<Self> {
        config.validate()?;
        let device = train_device();
        let online = AgentNets::init(&config.net, config.agents, config.seed, &device)?;
        Self::with_nets(config, online)
    }

    /// A learner starting from given networks (e.g. meta-learned θ at meta-test), targets
    /// equal to them, fresh Adam state.
    pub fn with_nets(config: LearnerConfig, online: AgentNets) -> Result<Self> {
        config.validate()?;
        if online.agents() != config.agents {
            return Err(Error::shape("networks", online.agents(), config.agents));
        }
        if online.config() != config.net {
            return Err(Error::shape(
                "network config",
                format!("{:?}", online.config()),
                format!("{:?}", config.net),
            ));
        }
        if !online.every_layer_has_a_bias() {
            return Err(Error::shape(
                "networks",
                "a layer without bias",
                "a bias in every layer (the host step's networks)",
            ));
        }
        let device = train_device();
        // Rebuild from the values: fresh leaf parameters on the training device whatever
        // `online` was (plain, autodiff, or non-leaf fast weights of a MAML step), with the
        // same deterministic parameter ids.
        let online = online.rebuilt(&device)?;
        let target = detached(&online);
        let loss = config.loss.init(config.net.quantiles)?;
        let optim = Optimiser::new(config.optim.clone(), config.loss.mixer)?;
        // A separate stream from the weight initialisation's.
        let rng = Pcg64::seed_from_u64(config.seed ^ 0x5348_5546_464c_4553);
        Ok(Self {
            config,
            device,
            loss,
            online,
            target,
            optim,
            rng,
            steps: 0,
            epochs: 0,
            last_grad_norm: Vec::new(),
            scratch: host_step::Scratch::default(),
        })
    }

    /// Its config.
    pub fn config(&self) -> &LearnerConfig {
        &self.config
    }

    /// The training device (Flex + autodiff).
    pub fn device(&self) -> &Device {
        &self.device
    }

    /// The loss.
    pub fn loss(&self) -> &OfflineLoss {
        &self.loss
    }

    /// The online networks θ.
    pub fn online(&self) -> &AgentNets {
        &self.online
    }

    /// θ, to act on in place between steps (the host step's trick, `host_step.rs`).
    pub(crate) fn online_mut(&mut self) -> &mut AgentNets {
        &mut self.online
    }

    /// The target networks θ̂ (plain device).
    pub fn target(&self) -> &AgentNets {
        &self.target
    }

    /// Replaces θ by (a copy of the values of) `online`, e.g. after an outer MAML update
    /// computed elsewhere. Targets and Adam state are left as they are.
    pub fn set_online(&mut self, online: &AgentNets) -> Result<()> {
        if online.agents() != self.config.agents || online.config() != self.config.net {
            return Err(Error::shape(
                "networks",
                format!("{} × {:?}", online.agents(), online.config()),
                format!("{} × {:?}", self.config.agents, self.config.net),
            ));
        }
        self.online = online.rebuilt(&self.device)?;
        Ok(())
    }

    /// Replaces θ̂.
    pub fn set_target(&mut self, target: AgentNets) {
        self.target = detached(&target);
    }

    /// Gradient steps taken so far.
    pub fn steps(&self) -> u64 {
        self.steps
    }

    /// The optimiser (e.g. to save its state).
    pub fn optimiser(&mut self) -> &mut Optimiser {
        &mut self.optim
    }

    /// The loss of `batch` at the current θ with the current targets (no step).
    pub fn evaluate(&self, batch: &Batch) -> LossValues {
        loss_values_at(&self.loss, &self.online, &self.target, batch)
    }

    /// The one optimiser step: global clip, Adam on θ with `grads` (w.r.t. θ's parameter
    /// ids), then the Polyak update of θ̂. Returns the pre-clip gradient norms.
    pub fn apply_gradients(&mut self, grads: GradientsParams) -> Vec<f32> {
        let online = std::mem::replace(&mut self.online, AgentNets { nets: Vec::new() });
        let target = std::mem::replace(&mut self.target, AgentNets { nets: Vec::new() });
        // Adam and the Polyak update in one pass (same bits as `step` then `polyak_update`).
        let (online, target, norms) = self
            .optim
            .step_polyak(online, grads, target, self.config.target_tau)
            .expect("online and target networks share one shape");
        self.online = online;
        self.target = target;
        self.steps += 1;
        norms
    }

    /// One gradient step on `batch`: the loss's gradient at θ with θ̂, clipping, Adam and the
    /// Polyak update, with the networks' forward and backward passes written out on the host
    /// (see `host_step.rs`; [`crate::reference::autodiff_step`] is the same step through
    /// burn's autodiff, up to float rounding; the `train_step` bench times it).
    pub fn train_step(&mut self, batch: &Batch) -> StepStats {
        self.begin_step();
        let online = std::mem::replace(&mut self.online, AgentNets { nets: Vec::new() });
        let target = std::mem::replace(&mut self.target, AgentNets { nets: Vec::new() });
        let nets = (online, target);
        let tau = self.config.target_tau;
        let s = host_step::step(
            &self.loss,
            &mut self.optim,
            &mut self.scratch,
            nets,
            batch,
            tau,
        );
        self.online = s.online;
        self.target = s.target;
        self.steps += 1;
        StepStats {
            loss: s.loss,
            grad_norm: s.grad_norm,
        }
    }

    /// Before a minibatch's step: with [`AdamScope::Minibatch`], a fresh Adam (no moments,
    /// step count 0).
    pub(crate) fn begin_step(&mut self) {
        if self.config.adam_scope == AdamScope::Minibatch {
            self.optim.reset();
        }
    }

    /// Mean pre-clip gradient norm per clipping group over the last epoch's steps (empty
    /// before the first epoch).
    pub fn last_epoch_grad_norm(&self) -> &[f32] {
        &self.last_grad_norm
    }

    /// The minibatch RNG (part of a resumable run's state).
    pub(crate) fn rng(&self) -> &Pcg64 {
        &self.rng
    }

    /// Its optimiser's state as bytes.
    pub(crate) fn optim_state(&self) -> Result<Vec<u8>> {
        self.optim.state_bytes()
    }

    /// Puts back a saved state: θ, θ̂, Adam, the RNG and the counters.
    pub(crate) fn restore(
        &mut self,
        online: &AgentNets,
        target: AgentNets,
        optim: &[u8],
        rng: Pcg64,
        (epochs, steps): (usize, u64),
    ) -> Result<()> {
        self.set_online(online)?;
        self.set_target(target);
        self.optim.load_state_bytes(optim)?;
        self.rng = rng;
        self.epochs = epochs;
        self.steps = steps;
        Ok(())
    }

    /// Epochs done by [`train_epoch`](Self::train_epoch) (and [`fit`](Self::fit)).
    pub fn epochs(&self) -> usize {
        self.epochs
    }

    /// One epoch over `data` in shuffled minibatches (shuffled with the learner's seeded
    /// RNG, so the same seed gives the same epoch). A non-finite loss or gradient norm of a
    /// step, or non-finite weights after the epoch, stop it with [`Error::Diverged`] (θ is
    /// then left as the failing step made it).
    pub fn train_epoch(&mut self, data: &Transitions) -> Result<EpochStats> {
        check_dataset(data, self.config.agents, &self.config.net)?;
        let batches = shuffled_batches(
            data.len(),
            self.config.batch_size,
            self.config.drop_last,
            &mut self.rng,
        );
        let mut sum = LossValues::default();
        let mut norm_sum: Vec<f32> = Vec::new();
        for rows in &batches {
            let batch = Batch::from_rows(data, rows, &self.device);
            let s = self.train_step(&batch);
            check_step(self.epochs + 1, &s)?;
            sum.total += s.loss.total;
            sum.td += s.loss.td;
            sum.conservative += s.loss.conservative;
            norm_sum.resize(s.grad_norm.len(), 0.0);
            for (a, n) in norm_sum.iter_mut().zip(&s.grad_norm) {
                *a += n;
            }
        }
        if !params_finite(&self.online) {
            return Err(Error::diverged(self.epochs + 1, "the network weights"));
        }
        self.epochs += 1;
        let k = batches.len().max(1) as f32;
        self.last_grad_norm = norm_sum.into_iter().map(|n| n / k).collect();
        Ok(EpochStats {
            loss: LossValues {
                total: sum.total / k,
                td: sum.td / k,
                conservative: sum.conservative / k,
            },
            steps: batches.len(),
        })
    }

    /// `epochs` epochs; returns each epoch's statistics.
    pub fn fit(&mut self, data: &Transitions, epochs: usize) -> Result<Vec<EpochStats>> {
        (0..epochs).map(|_| self.train_epoch(data)).collect()
    }
}
