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
use crate::simd::simd_dispatch;

/// Settings of [`Optimiser`]. Defaults are design §4's (the authors' PyTorch settings).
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
        let (nets, _, norms) = self.step_inner(nets, grads, None);
        (nets, norms)
    }

    /// [`step`](Self::step) followed by the Polyak update `θ̂ ← (1 − τ) θ̂ + τ θ` of `target`
    /// towards the updated networks (as [`polyak_update`], same bits), fused into the Adam
    /// pass so each parameter is read and written once. Returns (θ, θ̂, norms). `target`
    /// must have the shape of `nets`.
    pub fn step_polyak(
        &mut self,
        nets: AgentNets,
        grads: GradientsParams,
        target: AgentNets,
        tau: f64,
    ) -> Result<(AgentNets, AgentNets, Vec<f32>)> {
        if target.config() != nets.config() || target.agents() != nets.agents() {
            return Err(Error::shape(
                "polyak target",
                format!("{} agents of {:?}", target.agents(), target.config()),
                format!("{} agents of {:?}", nets.agents(), nets.config()),
            ));
        }
        let (nets, target, norms) = self.step_inner(nets, grads, Some((target, tau)));
        Ok((nets, target.expect("target given"), norms))
    }

    fn step_inner(
        &mut self,
        nets: AgentNets,
        mut grads: GradientsParams,
        target: Option<(AgentNets, f64)>,
    ) -> (AgentNets, Option<AgentNets>, Vec<f32>) {
        // Gradients to host, per agent and layer. `remove` hands over the only reference,
        // so reading them back is zero-copy.
        let g: Vec<Vec<LayerGrads>> = nets
            .nets
            .iter()
            .map(|n| {
                n.layers
                    .iter()
                    .map(|l| {
                        let gw = grads.remove::<2>(l.weight.id).map(to_data);
                        let gb = l
                            .bias
                            .as_ref()
                            .and_then(|b| grads.remove::<1>(b.id))
                            .map(to_data);
                        (gw, gb)
                    })
                    .collect()
            })
            .collect();
        let sq = |agent: &Vec<LayerGrads>| -> f64 {
            agent
                .iter()
                .flat_map(|(w, b)| w.iter().chain(b.iter()))
                .map(|v| sum_squares(f32s(v)))
                .sum()
        };
        let sq: Vec<f64> = g.iter().map(sq).collect();
        let (coefs, norms) = self.clip_coefficients(&sq);
        let (mut targets, tau) = match target {
            Some((t, tau)) => (Some(t.nets.into_iter()), tau),
            None => (None, 0.0),
        };
        let mut new_targets = Vec::new();
        let nets = nets
            .nets
            .into_iter()
            .zip(g)
            .zip(coefs)
            .map(|((net, grads), coef)| {
                let mut tnet = targets
                    .as_mut()
                    .map(|t| t.next().expect("same agent count"));
                let mut tlayers = tnet
                    .as_mut()
                    .map(|t| std::mem::take(&mut t.layers).into_iter());
                let mut new_tlayers = Vec::new();
                let layers = net
                    .layers
                    .into_iter()
                    .zip(grads)
                    .map(|(layer, (gw, gb))| {
                        let tl = tlayers.as_mut().map(|t| t.next().expect("same layers"));
                        let (tw, tb) = match tl {
                            Some(tl) => (Some(tl.weight), tl.bias),
                            None => (None, None),
                        };
                        let (weight, tw) = self.update(layer.weight, gw, coef, tw, tau);
                        let (bias, tb) = match (layer.bias, gb) {
                            (Some(b), gb) => {
                                let (b, tb) = self.update(b, gb, coef, tb, tau);
                                (Some(b), tb)
                            }
                            (None, _) => (None, tb),
                        };
                        if let Some(tw) = tw {
                            new_tlayers.push(Linear {
                                weight: tw,
                                bias: tb,
                            });
                        }
                        Linear { weight, bias }
                    })
                    .collect();
                if let Some(mut t) = tnet {
                    t.layers = new_tlayers;
                    new_targets.push(t);
                }
                QNet { layers, ..net }
            })
            .collect();
        let targets = targets.map(|_| AgentNets { nets: new_targets });
        (AgentNets { nets }, targets, norms)
    }

    /// Per agent, the clipping scale of its gradient (1 = none), and the pre-clipping global
    /// norm of every clipping group, from each agent's squared gradient norm `sq[i]`.
    pub(crate) fn clip_coefficients(&self, sq: &[f64]) -> (Vec<f32>, Vec<f32>) {
        let mut norms = Vec::new();
        let mut coefs = vec![1.0f32; sq.len()];
        if let Some(max) = self.config.grad_clip {
            let groups: Vec<Vec<usize>> = if self.clip_per_agent {
                (0..sq.len()).map(|i| vec![i]).collect()
            } else {
                vec![(0..sq.len()).collect()]
            };
            for group in groups {
                let norm = group.iter().map(|&i| sq[i]).sum::<f64>().sqrt();
                norms.push(norm as f32);
                // PyTorch: clip_coef = max_norm / (total_norm + 1e-6), applied when < 1
                let coef = max / (norm + 1e-6);
                if coef < 1.0 {
                    for &i in &group {
                        coefs[i] = coef as f32;
                    }
                }
            }
        }
        (coefs, norms)
    }

    /// Adam on the parameter `id` held as a host slice: `theta` moves by the gradient
    /// `grad · coef`; when `target` is given, the target's matching parameter then takes the
    /// Polyak step `θ̂ ← (1 − τ) θ̂ + τ θ` in the same pass (both factors rounded to f32, as
    /// [`polyak_update`]).
    pub(crate) fn adam_slice(
        &mut self,
        id: ParamId,
        theta: &mut [f32],
        grad: &[f32],
        coef: f32,
        target: Option<(&mut [f32], f64)>,
    ) {
        let n = theta.len();
        assert_eq!(grad.len(), n, "a gradient has its parameter's shape");
        let st = self.state.entry(id).or_insert_with(|| Moments {
            t: 0,
            m: vec![0.0; n],
            v: vec![0.0; n],
        });
        st.t += 1;
        let (b1, b2) = (self.config.beta_1 as f32, self.config.beta_2 as f32);
        let bc1 = 1.0 - uav_env::portable::powi(self.config.beta_1, st.t);
        let bc2_sqrt = (1.0 - uav_env::portable::powi(self.config.beta_2, st.t)).sqrt();
        let step_size = (self.config.lr / bc1) as f32;
        let (inv_bc2_sqrt, eps) = ((1.0 / bc2_sqrt) as f32, self.config.epsilon as f32);
        let (m, v) = (&mut st.m[..n], &mut st.v[..n]);
        let k = AdamStep {
            b1,
            b2,
            step_size,
            inv_bc2_sqrt,
            eps,
            coef,
        };
        let target = target.map(|(tv, tau)| {
            assert_eq!(tv.len(), n, "target and online parameters have one shape");
            (tv, (1.0 - tau) as f32, tau as f32)
        });
        adam_pass(&k, theta, grad, m, v, target);
    }

    /// Adam on one parameter, fused with the clipping scale `coef` and, when `target` is
    /// given, the Polyak update of the target's matching parameter.
    fn update<const D: usize>(
        &mut self,
        param: Param<Tensor<D>>,
        grad: Option<TensorData>,
        coef: f32,
        target: Option<Param<Tensor<D>>>,
        tau: f64,
    ) -> (Param<Tensor<D>>, Option<Param<Tensor<D>>>) {
        let Some(grad) = grad else {
            let target = target.map(|t| polyak_param(t, &param, tau));
            return (param, target);
        };
        // `consume` leaves the tensor as the only reference, so reading it is zero-copy.
        let (id, tensor, _) = param.consume();
        let device = tensor.device();
        // Updated in place in the tensor's own (aligned) buffer, handed back without a copy.
        let mut theta_data = to_data(tensor);
        let grad = f32s(&grad);
        let target = match target {
            None => {
                self.adam_slice(id, f32s_mut(&mut theta_data), grad, coef, None);
                None
            }
            Some(tp) => {
                let (tid, t, mapper) = tp.consume();
                let tdevice = t.device();
                let mut tv = to_data(t);
                self.adam_slice(
                    id,
                    f32s_mut(&mut theta_data),
                    grad,
                    coef,
                    Some((f32s_mut(&mut tv), tau)),
                );
                let t = Tensor::<D>::from_data(tv, &tdevice);
                Some(Param::from_mapped_value(tid, t, mapper))
            }
        };
        let t = Tensor::<D>::from_data(theta_data, &device);
        (Param::initialized(id, t).set_require_grad(true), target)
    }

    /// Forgets every Adam moment and step count: the next step is a first Adam step,
    /// `lr·m̂/(√v̂ + ε)` with m̂ = g and v̂ = g², i.e. lr·g/(|g| + ε) per weight (a sign step
    /// of size lr where |g| ≫ ε). What a fresh `torch.optim.Adam` built before each
    /// minibatch does.
    pub fn reset(&mut self) {
        self.state.clear();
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

/// The constants of one Adam step of one parameter.
pub(crate) struct AdamStep {
    pub(crate) b1: f32,
    pub(crate) b2: f32,
    pub(crate) step_size: f32,
    pub(crate) inv_bc2_sqrt: f32,
    pub(crate) eps: f32,
    pub(crate) coef: f32,
}

impl AdamStep {
    /// The Adam pass over one parameter at the baseline SIMD width; [`adam_pass`] runs it
    /// with the width the CPU offers ([`simd_dispatch`]): element-wise IEEE arithmetic, so
    /// every width gives the same bits, the wider ones only make the divisions and square
    /// roots cheaper.
    #[inline(always)]
    fn run_any(
        &self,
        theta: &mut [f32],
        grad: &[f32],
        m: &mut [f32],
        v: &mut [f32],
        target: Option<(&mut [f32], f32, f32)>,
    ) {
        let n = theta.len();
        let (grad, m, v) = (&grad[..n], &mut m[..n], &mut v[..n]);
        let (b1, b2, eps, coef) = (self.b1, self.b2, self.eps, self.coef);
        let (step_size, inv_bc2_sqrt) = (self.step_size, self.inv_bc2_sqrt);
        // Moments that have decayed to (almost) nothing are flushed to 0 before they become
        // subnormal: a dead ReLU unit's weights get exactly-zero gradients, their m shrinks
        // by β₁ every step into f32's subnormal range, and subnormal arithmetic is ~100×
        // slower on x86 (thousands of such weights made the Adam pass a sixth of a DQN step).
        // The thresholds are far below anything that moves θ: with |m| < 1e-30 the step is
        // < lr·1e-30/ε = 1e-26, with v < 1e-36 (and g² terms < 1e-37) √v·(bias correction) is
        // < 1e-16, under half an ulp of ε = 1e-8; so θ keeps its bits.
        let adam = |p: &mut f32, g: f32, m: &mut f32, v: &mut f32| {
            let mn = b1 * *m + (1.0 - b1) * g;
            let g2 = if g.abs() < 1e-17 { 0.0 } else { g };
            let vn = b2 * *v + (1.0 - b2) * g2 * g2;
            *m = if mn.abs() < 1e-30 { 0.0 } else { mn };
            *v = if vn < 1e-36 { 0.0 } else { vn };
            *p -= step_size * *m / (v.sqrt() * inv_bc2_sqrt + eps);
        };
        match target {
            None if coef == 1.0 => {
                for i in 0..n {
                    adam(&mut theta[i], grad[i], &mut m[i], &mut v[i]);
                }
            }
            None => {
                for i in 0..n {
                    adam(&mut theta[i], grad[i] * coef, &mut m[i], &mut v[i]);
                }
            }
            // Polyak: (1 − τ)·θ̂ + τ·θ with both factors rounded to f32.
            Some((tv, keep, take)) => {
                let tv = &mut tv[..n];
                for i in 0..n {
                    let g = if coef == 1.0 { grad[i] } else { grad[i] * coef };
                    adam(&mut theta[i], g, &mut m[i], &mut v[i]);
                    tv[i] = tv[i] * keep + theta[i] * take;
                }
            }
        }
    }
}

/// Gradients of one layer on the host: (weight, bias).
type LayerGrads = (Option<TensorData>, Option<TensorData>);

/// The tensor's data; zero-copy when the tensor holds the only reference to its buffer.
pub(crate) fn to_data<const D: usize>(t: Tensor<D>) -> TensorData {
    t.inner().into_data()
}

pub(crate) fn f32s(d: &TensorData) -> &[f32] {
    d.as_slice::<f32>().expect("f32 parameters")
}

pub(crate) fn f32s_mut(d: &mut TensorData) -> &mut [f32] {
    d.as_mut_slice::<f32>().expect("f32 parameters")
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

/// Soft target update `θ̂ ← (1 − τ) θ̂ + τ θ` (design §4: τ = 1e-3 after every gradient step).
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

simd_dispatch! {
    pub(crate) fn adam_pass(
        step: &AdamStep,
        theta: &mut [f32],
        grad: &[f32],
        m: &mut [f32],
        v: &mut [f32],
        target: Option<(&mut [f32], f32, f32)>,
    ) = AdamStep::run_any;
}

simd_dispatch! {
    /// Σ x² in f64, over 32 running sums (a single running sum is one long dependency
    /// chain, ~4 cycles per element; this vectorises), with the CPU's SIMD width.
    pub(crate) fn sum_squares(v: &[f32]) -> f64 = sum_squares_any;
}

/// [`sum_squares`]' body: 32 running sums (four vectors of eight f64 lanes, so four
/// independent chains of additions), added up in a fixed order; no fused multiply-add, so
/// every SIMD width gives the same bits.
#[inline(always)]
fn sum_squares_any(v: &[f32]) -> f64 {
    const LANES: usize = 32;
    let mut acc = [0f64; LANES];
    let chunks = v.chunks_exact(LANES);
    let rest = chunks.remainder();
    for c in chunks {
        for k in 0..LANES {
            acc[k] += f64::from(c[k]) * f64::from(c[k]);
        }
    }
    for (k, &x) in rest.iter().enumerate() {
        acc[k] += f64::from(x) * f64::from(x);
    }
    // Pairwise, in a fixed order.
    let mut width = LANES;
    while width > 1 {
        width /= 2;
        for k in 0..width {
            acc[k] += acc[k + width];
        }
    }
    acc[0]
}

/// The Polyak update of one target parameter from an online one, with tensor ops (the
/// fallback for a parameter that got no gradient).
fn polyak_param<const D: usize>(
    target: Param<Tensor<D>>,
    online: &Param<Tensor<D>>,
    tau: f64,
) -> Param<Tensor<D>> {
    let (id, t, mapper) = target.consume();
    let src = online.val().inner();
    let src = Tensor::<D>::from_data(src.into_data(), &t.device());
    let updated = t.mul_scalar(1.0 - tau).add(src.mul_scalar(tau));
    Param::from_mapped_value(id, updated, mapper)
}

#[cfg(test)]
mod tests {
    use super::AdamStep;

    /// The SIMD versions of the Adam pass give the bits of the plain loop, with and without
    /// clipping and Polyak target, on values around the flush thresholds too.
    #[test]
    fn every_simd_width_gives_the_same_bits() {
        let n = 1003; // not a multiple of any vector width
        let mut x = 0x2545_f491_4f6c_dd1du64;
        let mut next = |scale: f32| {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            ((x >> 40) as f32 / (1u64 << 24) as f32 - 0.5) * scale
        };
        let scales = [1.0, 1e-3, 1e-16, 1e-18, 1e-29, 1e-31];
        let grad: Vec<f32> = (0..n).map(|i| next(scales[i % scales.len()])).collect();
        let theta: Vec<f32> = (0..n).map(|_| next(2.0)).collect();
        let m: Vec<f32> = (0..n)
            .map(|i| next(scales[(i + 1) % scales.len()]))
            .collect();
        let v: Vec<f32> = (0..n)
            .map(|i| next(scales[(i + 2) % scales.len()]).abs())
            .collect();
        let target: Vec<f32> = (0..n).map(|_| next(2.0)).collect();
        for coef in [1.0, 0.37] {
            for polyak in [false, true] {
                let k = AdamStep {
                    b1: 0.9,
                    b2: 0.999,
                    step_size: 1e-3,
                    inv_bc2_sqrt: 31.6,
                    eps: 1e-8,
                    coef,
                };
                let run = |dispatch: bool| {
                    let (mut t, mut m, mut v, mut tg) =
                        (theta.clone(), m.clone(), v.clone(), target.clone());
                    let tgt = polyak.then_some((&mut tg[..], 0.995f32, 0.005f32));
                    if dispatch {
                        super::adam_pass(&k, &mut t, &grad, &mut m, &mut v, tgt);
                    } else {
                        k.run_any(&mut t, &grad, &mut m, &mut v, tgt);
                    }
                    let bits = |x: &[f32]| x.iter().map(|f| f.to_bits()).collect::<Vec<_>>();
                    (bits(&t), bits(&m), bits(&v), bits(&tg))
                };
                assert_eq!(run(true), run(false), "coef {coef}, polyak {polyak}");
            }
        }
    }
}
