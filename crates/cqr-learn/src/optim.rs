//! The optimiser step: global gradient-norm clipping, Adam, and the Polyak target update.

use burn::module::{Module, ModuleMapper, ModuleVisitor, Param};
use burn::optim::{AdamConfig, GradientsParams, ModuleOptimizer};
use burn::prelude::*;
use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};
use crate::loss::Mixer;
use crate::qnet::{AgentNets, QNet};

/// Settings of [`Optimiser`]. Defaults are SPEC §4's (the authors' PyTorch settings).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct OptimConfig {
    /// Adam learning rate.
    pub lr: f64,
    /// Adam β₁.
    pub beta_1: f64,
    /// Adam β₂.
    pub beta_2: f64,
    /// Adam ε: 1e-8 as `torch.optim.Adam` (burn's default is 1e-5).
    pub epsilon: f64,
    /// Maximum global gradient norm, `None` for no clipping.
    pub grad_clip: Option<f64>,
}

impl Default for OptimConfig {
    fn default() -> Self {
        Self {
            lr: 1e-4,
            beta_1: 0.9,
            beta_2: 0.999,
            epsilon: 1e-8,
            grad_clip: Some(1.0),
        }
    }
}

impl OptimConfig {
    /// Checks the ranges.
    pub fn validate(&self) -> Result<()> {
        if !(self.lr.is_finite() && self.lr > 0.0) {
            return Err(Error::config("lr", self.lr, "a finite number > 0"));
        }
        for (field, b) in [("beta_1", self.beta_1), ("beta_2", self.beta_2)] {
            if !(0.0..1.0).contains(&b) {
                return Err(Error::config(field, b, "a number in [0, 1)"));
            }
        }
        if !(self.epsilon.is_finite() && self.epsilon > 0.0) {
            return Err(Error::config(
                "epsilon",
                self.epsilon,
                "a finite number > 0",
            ));
        }
        if let Some(c) = self.grad_clip
            && !(c.is_finite() && c > 0.0)
        {
            return Err(Error::config(
                "grad_clip",
                c,
                "a finite number > 0, or none",
            ));
        }
        Ok(())
    }
}

/// Adam with global gradient-norm clipping: the one optimiser step shared by offline
/// training, fine-tuning and the MAML outer update.
///
/// Clipping is PyTorch's `clip_grad_norm_`: the gradients of a whole parameter group are
/// scaled by `min(1, max_norm / (‖g‖₂ + 1e-6))`, ‖g‖₂ over all of the group's tensors.
/// (burn's `GradientClippingConfig::Norm` clips each tensor on its own, which is not the
/// same.) The groups follow the authors' code: with independent learners each agent has its
/// own optimiser and clips its own gradient; under CTDE one optimiser clips the joint
/// gradient of all agents.
pub struct Optimiser {
    config: OptimConfig,
    adam: ModuleOptimizer,
    clip_per_agent: bool,
}

impl std::fmt::Debug for Optimiser {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Optimiser")
            .field("config", &self.config)
            .field("clip_per_agent", &self.clip_per_agent)
            .finish_non_exhaustive()
    }
}

impl Optimiser {
    /// A fresh optimiser (no Adam moments yet) clipping per agent or jointly as `mixer` says.
    pub fn new(config: OptimConfig, mixer: Mixer) -> Result<Self> {
        config.validate()?;
        let adam = AdamConfig::new()
            .with_beta_1(config.beta_1 as f32)
            .with_beta_2(config.beta_2 as f32)
            .with_epsilon(config.epsilon as f32)
            .init();
        Ok(Self {
            config,
            adam,
            clip_per_agent: mixer == Mixer::Independent,
        })
    }

    /// Its config.
    pub fn config(&self) -> &OptimConfig {
        &self.config
    }

    /// One step: clip `grads` (gradients w.r.t. `nets`' parameters, e.g. from
    /// [`GradientsParams::from_grads`]) and apply Adam. Returns the updated networks and the
    /// pre-clipping global gradient norm of every clipping group.
    pub fn step(&mut self, nets: AgentNets, mut grads: GradientsParams) -> (AgentNets, Vec<f32>) {
        let norms = match self.config.grad_clip {
            Some(max) if self.clip_per_agent => nets
                .nets
                .iter()
                .map(|n| clip_global_norm(std::slice::from_ref(n), &mut grads, max))
                .collect(),
            Some(max) => vec![clip_global_norm(&nets.nets, &mut grads, max)],
            None => Vec::new(),
        };
        let nets = self.adam.step(self.config.lr, nets, grads);
        (nets, norms)
    }

    /// Adam's state as bytes (burnpack), to resume training exactly.
    pub fn state_bytes(&self) -> Result<Vec<u8>> {
        let bytes = self.adam.into_bytes().map_err(|e| Error::Checkpoint {
            path: "<optimiser state>".into(),
            reason: e.to_string(),
        })?;
        Ok(bytes.to_vec())
    }

    /// Restores Adam's state saved by [`state_bytes`](Self::state_bytes). The parameter ids
    /// of [`QNetConfig::init`](crate::QNetConfig::init) are deterministic, so the state
    /// re-attaches to networks loaded from a checkpoint.
    pub fn load_state_bytes(&mut self, bytes: &[u8]) -> Result<()> {
        let adam = self
            .adam
            .clone()
            .from_bytes(burn::tensor::Bytes::from_bytes_vec(bytes.to_vec()));
        self.adam = adam.map_err(|e| Error::Checkpoint {
            path: "<optimiser state>".into(),
            reason: e.to_string(),
        })?;
        Ok(())
    }
}

/// Scales the gradients of `nets`' parameters in place so their joint L2 norm is at most
/// `max_norm` (PyTorch's `clip_grad_norm_`, including its `+ 1e-6`). Returns the norm before
/// clipping.
pub fn clip_global_norm(nets: &[QNet], grads: &mut GradientsParams, max_norm: f64) -> f32 {
    let mut sq: Option<Tensor<1>> = None;
    let mut add = |t: Tensor<1>| {
        sq = Some(match sq.take() {
            Some(acc) => acc.add(t),
            None => t,
        })
    };
    for net in nets {
        for layer in &net.layers {
            if let Some(g) = grads.get::<2>(layer.weight.id) {
                add(g.square().sum());
            }
            if let Some(b) = &layer.bias
                && let Some(g) = grads.get::<1>(b.id)
            {
                add(g.square().sum());
            }
        }
    }
    let Some(sq) = sq else { return 0.0 };
    let norm = f64::from(sq.into_scalar::<f32>()).sqrt();
    let coef = max_norm / (norm + 1e-6);
    if coef < 1.0 {
        for net in nets {
            for layer in &net.layers {
                if let Some(g) = grads.remove::<2>(layer.weight.id) {
                    grads.register(layer.weight.id, g.mul_scalar(coef));
                }
                if let Some(b) = &layer.bias
                    && let Some(g) = grads.remove::<1>(b.id)
                {
                    grads.register(b.id, g.mul_scalar(coef));
                }
            }
        }
    }
    norm as f32
}

/// Collects a module's float parameters, in visiting order, without autodiff.
struct Collect(Vec<CollectedParam>);

enum CollectedParam {
    R1(Tensor<1>),
    R2(Tensor<2>),
}

impl ModuleVisitor for Collect {
    fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
        let t = param.val().inner();
        let shape = t.shape();
        let p = match D {
            1 => CollectedParam::R1(t.reshape([shape[0]])),
            2 => CollectedParam::R2(t.reshape([shape[0], shape[1]])),
            _ => unreachable!("Q-networks only have rank-1 and rank-2 parameters"),
        };
        self.0.push(p);
    }
}

/// Polyak averaging as a [`ModuleMapper`]: each parameter of the mapped (target) module
/// becomes `(1 − τ)·target + τ·source`, taking the source parameters in the same visiting
/// order. Parameter ids and the target's autodiff state are kept.
struct Polyak {
    source: std::vec::IntoIter<CollectedParam>,
    tau: f64,
}

impl ModuleMapper for Polyak {
    fn map_float<const D: usize>(&mut self, param: Param<Tensor<D>>) -> Param<Tensor<D>> {
        let (id, target, mapper) = param.consume();
        let shape = target.shape();
        let src: Tensor<D> = match self.source.next() {
            Some(CollectedParam::R1(t)) => t.reshape(shape.clone()),
            Some(CollectedParam::R2(t)) => t.reshape(shape.clone()),
            None => unreachable!("source and target have the same structure (checked)"),
        };
        let updated = target
            .mul_scalar(1.0 - self.tau)
            .add(src.mul_scalar(self.tau));
        Param::from_mapped_value(id, updated, mapper)
    }
}

/// Soft target update `θ̂ ← (1 − τ) θ̂ + τ θ` (SPEC §4: τ = 1e-3 after every gradient step).
/// `target` is typically on the plain device and `online` on the autodiff one; the result
/// stays where `target` was. Errors if the two do not have the same shape.
pub fn polyak_update(target: AgentNets, online: &AgentNets, tau: f64) -> Result<AgentNets> {
    if target.config() != online.config() || target.agents() != online.agents() {
        return Err(Error::shape(
            "polyak target",
            format!("{} agents of {:?}", target.agents(), target.config()),
            format!("{} agents of {:?}", online.agents(), online.config()),
        ));
    }
    let mut collect = Collect(Vec::new());
    online.visit(&mut collect);
    Ok(target.map(&mut Polyak {
        source: collect.0.into_iter(),
        tau,
    }))
}

/// A copy of `nets` without autodiff (e.g. a target network, or parameters for acting).
pub fn detached(nets: &AgentNets) -> AgentNets {
    nets.valid()
}
