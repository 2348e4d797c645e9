//! The optimiser step: global gradient-norm clipping, Adam, and the Polyak target update.

use std::collections::HashMap;

use burn::module::{Module, ModuleMapper, ModuleVisitor, Param, ParamId};
use burn::nn::Linear;
use burn::optim::GradientsParams;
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
///
/// Adam is `torch.optim.Adam` (no weight decay, no AMSGrad), written out as one fused pass
/// over each parameter instead of burn's `Adam`: burn's runs ~12 separate tensor kernels per
/// parameter, each allocating a fresh output, which on the paper's 0.36 M-parameter CQR
/// networks cost more than the forward and backward passes together. The fused loop reads
/// the gradient and moments once and writes parameter and moments once:
///
/// ```text
/// m ← β₁ m + (1 − β₁) g        v ← β₂ v + (1 − β₂) g²
/// θ ← θ − lr / (1 − β₁ᵗ) · m / (√v / √(1 − β₂ᵗ) + ε)
/// ```
pub struct Optimiser {
    config: OptimConfig,
    clip_per_agent: bool,
    /// Per parameter id: (steps taken t, first moment m, second moment v).
    state: HashMap<ParamId, Moments>,
}

#[derive(Debug, Clone, PartialEq)]
struct Moments {
    t: u64,
    m: Vec<f32>,
    v: Vec<f32>,
}

impl std::fmt::Debug for Optimiser {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Optimiser")
            .field("config", &self.config)
            .field("clip_per_agent", &self.clip_per_agent)
            .field("params_with_state", &self.state.len())
            .finish()
    }
}

const STATE_MAGIC: &[u8; 8] = b"MCQRADAM";

impl Optimiser {
    /// A fresh optimiser (no Adam moments yet) clipping per agent or jointly as `mixer` says.
    pub fn new(config: OptimConfig, mixer: Mixer) -> Result<Self> {
        config.validate()?;
        Ok(Self {
            config,
            clip_per_agent: mixer == Mixer::Independent,
            state: HashMap::new(),
        })
    }

    /// Its config.
    pub fn config(&self) -> &OptimConfig {
        &self.config
    }

    /// One step: clip `grads` (gradients w.r.t. `nets`' parameters, e.g. from
    /// [`GradientsParams::from_grads`]) and apply Adam. Parameters without a gradient are left
    /// unchanged. Returns the updated networks (fresh leaf parameters with the same ids, on
    /// the same device) and the pre-clipping global gradient norm of every clipping group.
    pub fn step(&mut self, nets: AgentNets, grads: GradientsParams) -> (AgentNets, Vec<f32>) {
        // Gradients to host, per agent and layer.
        let mut g: Vec<Vec<(Option<Vec<f32>>, Option<Vec<f32>>)>> = nets
            .nets
            .iter()
            .map(|n| {
                n.layers
                    .iter()
                    .map(|l| {
                        let gw = grads.get::<2>(l.weight.id).map(to_vec);
                        let gb = l
                            .bias
                            .as_ref()
                            .and_then(|b| grads.get::<1>(b.id))
                            .map(to_vec);
                        (gw, gb)
                    })
                    .collect()
            })
            .collect();
        let sq = |agent: &Vec<(Option<Vec<f32>>, Option<Vec<f32>>)>| -> f64 {
            agent
                .iter()
                .flat_map(|(w, b)| w.iter().chain(b.iter()))
                .map(|v| v.iter().map(|&x| f64::from(x) * f64::from(x)).sum::<f64>())
                .sum()
        };
        let mut norms = Vec::new();
        if let Some(max) = self.config.grad_clip {
            let groups: Vec<Vec<usize>> = if self.clip_per_agent {
                (0..g.len()).map(|i| vec![i]).collect()
            } else {
                vec![(0..g.len()).collect()]
            };
            for group in groups {
                let norm = group.iter().map(|&i| sq(&g[i])).sum::<f64>().sqrt();
                norms.push(norm as f32);
                // PyTorch: clip_coef = max_norm / (total_norm + 1e-6), applied when < 1
                let coef = max / (norm + 1e-6);
                if coef < 1.0 {
                    let coef = coef as f32;
                    for &i in &group {
                        for (w, b) in &mut g[i] {
                            for v in w.iter_mut().chain(b.iter_mut()) {
                                v.iter_mut().for_each(|x| *x *= coef);
                            }
                        }
                    }
                }
            }
        }
        let nets = nets
            .nets
            .into_iter()
            .zip(g)
            .map(|(net, grads)| {
                let layers = net
                    .layers
                    .into_iter()
                    .zip(grads)
                    .map(|(layer, (gw, gb))| {
                        let weight = self.update(layer.weight, gw);
                        let bias = match (layer.bias, gb) {
                            (Some(b), gb) => Some(self.update(b, gb)),
                            (None, _) => None,
                        };
                        Linear { weight, bias }
                    })
                    .collect();
                QNet { layers, ..net }
            })
            .collect();
        (AgentNets { nets }, norms)
    }

    /// Adam on one parameter, fused.
    fn update<const D: usize>(
        &mut self,
        param: Param<Tensor<D>>,
        grad: Option<Vec<f32>>,
    ) -> Param<Tensor<D>> {
        let Some(grad) = grad else { return param };
        let id = param.id;
        let tensor = param.val();
        let (shape, device) = (tensor.shape(), tensor.device());
        let mut theta = to_vec(tensor);
        let st = self.state.entry(id).or_insert_with(|| Moments {
            t: 0,
            m: vec![0.0; grad.len()],
            v: vec![0.0; grad.len()],
        });
        st.t += 1;
        let (b1, b2) = (self.config.beta_1 as f32, self.config.beta_2 as f32);
        let bc1 = 1.0 - self.config.beta_1.powi(st.t as i32);
        let bc2_sqrt = (1.0 - self.config.beta_2.powi(st.t as i32)).sqrt();
        let step_size = (self.config.lr / bc1) as f32;
        let (inv_bc2_sqrt, eps) = ((1.0 / bc2_sqrt) as f32, self.config.epsilon as f32);
        for (((p, &g), m), v) in theta
            .iter_mut()
            .zip(&grad)
            .zip(st.m.iter_mut())
            .zip(st.v.iter_mut())
        {
            *m = b1 * *m + (1.0 - b1) * g;
            *v = b2 * *v + (1.0 - b2) * g * g;
            *p -= step_size * *m / (v.sqrt() * inv_bc2_sqrt + eps);
        }
        let t = Tensor::<D>::from_data(TensorData::new(theta, shape), &device);
        Param::initialized(id, t).set_require_grad(true)
    }

    /// Adam's state (step counts and moments of every parameter) as bytes, to resume
    /// training exactly.
    pub fn state_bytes(&self) -> Result<Vec<u8>> {
        let mut ids: Vec<&ParamId> = self.state.keys().collect();
        ids.sort_by_key(|id| id.val());
        let mut out = Vec::new();
        out.extend_from_slice(STATE_MAGIC);
        out.extend_from_slice(&(ids.len() as u64).to_le_bytes());
        for id in ids {
            let s = &self.state[id];
            out.extend_from_slice(&id.val().to_le_bytes());
            out.extend_from_slice(&s.t.to_le_bytes());
            out.extend_from_slice(&(s.m.len() as u64).to_le_bytes());
            for x in s.m.iter().chain(&s.v) {
                out.extend_from_slice(&x.to_le_bytes());
            }
        }
        Ok(out)
    }

    /// Restores Adam's state saved by [`state_bytes`](Self::state_bytes). The parameter ids
    /// of [`QNetConfig::init`](crate::QNetConfig::init) are deterministic, so the state
    /// re-attaches to networks loaded from a checkpoint.
    pub fn load_state_bytes(&mut self, bytes: &[u8]) -> Result<()> {
        let bad = |reason: &str| Error::Checkpoint {
            path: "<optimiser state>".into(),
            reason: reason.into(),
        };
        let mut rd = Reader { bytes, at: 0 };
        if rd.take(8).ok_or_else(|| bad("truncated"))? != STATE_MAGIC {
            return Err(bad("not an M-CQR Adam state (magic `MCQRADAM` missing)"));
        }
        let n = rd.u64().ok_or_else(|| bad("truncated"))?;
        let mut state = HashMap::new();
        for _ in 0..n {
            let (id, t, len) = match (rd.u64(), rd.u64(), rd.u64()) {
                (Some(a), Some(b), Some(c)) => (a, b, c as usize),
                _ => return Err(bad("truncated")),
            };
            let mut floats = |k: usize| -> Option<Vec<f32>> {
                let raw = rd.take(k.checked_mul(4)?)?;
                Some(
                    raw.chunks_exact(4)
                        .map(|c| f32::from_le_bytes(c.try_into().expect("4 bytes")))
                        .collect(),
                )
            };
            let m = floats(len).ok_or_else(|| bad("truncated"))?;
            let v = floats(len).ok_or_else(|| bad("truncated"))?;
            state.insert(ParamId::from(id), Moments { t, m, v });
        }
        if rd.at != bytes.len() {
            return Err(bad("trailing bytes after the last parameter"));
        }
        self.state = state;
        Ok(())
    }
}

struct Reader<'a> {
    bytes: &'a [u8],
    at: usize,
}

impl<'a> Reader<'a> {
    fn take(&mut self, k: usize) -> Option<&'a [u8]> {
        let s = self.bytes.get(self.at..self.at.checked_add(k)?)?;
        self.at += k;
        Some(s)
    }
    fn u64(&mut self) -> Option<u64> {
        self.take(8)
            .map(|b| u64::from_le_bytes(b.try_into().expect("8 bytes")))
    }
}

fn to_vec<const D: usize>(t: Tensor<D>) -> Vec<f32> {
    t.inner()
        .into_data()
        .try_into_vec::<f32>()
        .expect("f32 parameters")
}

/// Scales the gradients of `nets`' parameters in place so their joint L2 norm is at most
/// `max_norm` (PyTorch's `clip_grad_norm_`, including its `+ 1e-6`). Returns the norm before
/// clipping. ([`Optimiser::step`] does the same on the host; this is the tensor version for
/// callers holding gradients.)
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
