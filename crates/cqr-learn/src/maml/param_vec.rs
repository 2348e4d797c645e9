//! Vectors in parameter space, and the fast weights θ + α·v built from them.
//!
//! MAML manipulates gradients as vectors: it averages them over tasks, steps along them
//! (θ′ = θ − η₁ g), perturbs along them (θ ± ε v) and takes differences of them. burn's
//! [`GradientsParams`] is a map keyed by [`ParamId`] without arithmetic, so [`ParamVec`]
//! holds the same tensors flattened, laid out like the networks (agent, layer, weight then
//! bias), with the few linear-algebra operations MAML needs.

use std::collections::HashMap;

use burn::module::{Module, ModuleMapper, Param, ParamId};
use burn::optim::GradientsParams;
use burn::prelude::*;
use rand::{RngExt, SeedableRng};
use rand_pcg::Pcg64;

use crate::qnet::AgentNets;

/// One parameter tensor of a [`ParamVec`], flattened.
#[derive(Debug, Clone)]
struct Slot {
    id: ParamId,
    agent: usize,
    dims: Vec<usize>,
    value: Tensor<1>,
}

/// A vector in the parameter space of some [`AgentNets`] (a gradient, a direction, a
/// Hessian-vector product), keyed by the networks' parameter ids. Tensors are on the plain
/// (non-autodiff) device.
#[derive(Debug, Clone)]
pub struct ParamVec {
    slots: Vec<Slot>,
    agents: usize,
}

/// Every `(agent, id, dims, value)` of `nets`, in visiting order, values without autodiff.
fn params_of(nets: &AgentNets) -> Vec<(usize, ParamId, Vec<usize>, Tensor<1>)> {
    let mut out = Vec::new();
    for (i, net) in nets.nets.iter().enumerate() {
        for layer in &net.layers {
            let w = layer.weight.val().inner();
            let dims = w.dims().to_vec();
            out.push((
                i,
                layer.weight.id,
                dims.clone(),
                w.reshape([dims[0] * dims[1]]),
            ));
            if let Some(b) = &layer.bias {
                let v = b.val().inner();
                let d = v.dims().to_vec();
                out.push((i, b.id, d, v));
            }
        }
    }
    out
}

impl ParamVec {
    /// The gradients `grads` of a loss at `nets` (as [`GradientsParams::from_grads`] gives
    /// them) as a vector; a parameter without a gradient counts as zero.
    pub fn from_grads(nets: &AgentNets, grads: &GradientsParams) -> Self {
        Self::map_params(nets, |id, dims, p| {
            let n: usize = dims.iter().product();
            if dims.len() == 2 {
                grads.get::<2>(id).map(|g| g.reshape([n]))
            } else {
                grads.get::<1>(id)
            }
            .unwrap_or_else(|| Tensor::zeros([n], &p.device()))
        })
    }

    /// A vector shaped like `nets` whose value for each parameter tensor (in the visiting
    /// order: agent, layer, weight then bias) is `value(id, dims, the parameter flattened)`.
    fn map_params(
        nets: &AgentNets,
        mut value: impl FnMut(ParamId, &[usize], Tensor<1>) -> Tensor<1>,
    ) -> Self {
        let slots = params_of(nets)
            .into_iter()
            .map(|(agent, id, dims, p)| Slot {
                value: value(id, &dims, p),
                id,
                agent,
                dims,
            })
            .collect();
        Self {
            slots,
            agents: nets.agents(),
        }
    }

    /// A vector shaped like `nets` from host values, one `Vec` per parameter tensor in the
    /// visiting order (agent, layer, weight then bias), as the host step's gradients come.
    pub(crate) fn from_host(nets: &AgentNets, values: Vec<Vec<f32>>) -> Self {
        let mut values = values.into_iter();
        let vec = Self::map_params(nets, |_, dims, p| {
            let v = values.next().expect("one vector per parameter tensor");
            let n = v.len();
            assert_eq!(n, dims.iter().product::<usize>(), "parameter length");
            Tensor::from_data(TensorData::new(v, [n]), &p.device())
        });
        assert!(values.next().is_none(), "one vector per parameter tensor");
        vec
    }

    /// The parameters θ of `nets` themselves, as a vector.
    pub fn of_params(nets: &AgentNets) -> Self {
        Self::map_params(nets, |_, _, p| p)
    }

    /// A random direction shaped like `nets`, entries uniform in [−1, 1), from `seed`.
    pub fn random_like(nets: &AgentNets, seed: u64) -> Self {
        let mut rng = Pcg64::seed_from_u64(seed);
        let mut v = Self::of_params(nets);
        for s in &mut v.slots {
            let n = s.value.dims()[0];
            let data: Vec<f32> = (0..n).map(|_| rng.random_range(-1.0f32..1.0)).collect();
            s.value = Tensor::from_data(TensorData::new(data, [n]), &s.value.device());
        }
        v
    }

    /// Zero, shaped like `self`.
    pub fn zeros_like(&self) -> Self {
        let mut v = self.clone();
        for s in &mut v.slots {
            s.value = s.value.clone().zeros_like();
        }
        v
    }

    /// The vector as burn gradients keyed by parameter id (for [`crate::Optimiser::step`]).
    pub fn to_grads(&self) -> GradientsParams {
        let mut g = GradientsParams::new();
        for s in &self.slots {
            if s.dims.len() == 2 {
                g.register::<2>(s.id, s.value.clone().reshape([s.dims[0], s.dims[1]]));
            } else {
                g.register::<1>(s.id, s.value.clone());
            }
        }
        g
    }

    /// Number of agents of the networks it is shaped like.
    pub fn agents(&self) -> usize {
        self.agents
    }

    /// `self ← self + alpha · x`.
    pub fn add_scaled(&mut self, alpha: f64, x: &ParamVec) {
        self.add_scaled_per_agent(&vec![alpha; self.agents], x);
    }

    /// `self ← self + alpha[i] · x` on agent `i`'s parameters.
    pub fn add_scaled_per_agent(&mut self, alpha: &[f64], x: &ParamVec) {
        assert_eq!(self.slots.len(), x.slots.len(), "vectors of one shape");
        for (s, o) in self.slots.iter_mut().zip(&x.slots) {
            debug_assert_eq!(s.id, o.id);
            let a = alpha[s.agent];
            if a != 0.0 {
                s.value = s.value.clone().add(o.value.clone().mul_scalar(a));
            }
        }
    }

    /// `self ← alpha[i] · self` on agent `i`'s parameters.
    pub fn scale_per_agent(&mut self, alpha: &[f64]) {
        for s in &mut self.slots {
            s.value = s.value.clone().mul_scalar(alpha[s.agent]);
        }
    }

    /// `self ← alpha · self`.
    pub fn scale(&mut self, alpha: f64) {
        self.scale_per_agent(&vec![alpha; self.agents]);
    }

    /// The dot product ⟨self, x⟩: each parameter tensor's in f32 ([`crate::simd::dot_f32`],
    /// one order fixed independently of the CPU), accumulated in f64 over tensors.
    pub fn dot(&self, x: &ParamVec) -> f64 {
        assert_eq!(self.slots.len(), x.slots.len(), "vectors of one shape");
        self.slots
            .iter()
            .zip(&x.slots)
            .map(|(s, o)| f64::from(crate::simd::dot_f32(&host(&s.value), &host(&o.value))))
            .sum()
    }

    /// ‖v_i‖² of every agent's block: each parameter tensor's Σ x² in f32
    /// ([`crate::simd::dot_f32`]), accumulated in f64 per agent.
    pub fn sq_norm_per_agent(&self) -> Vec<f64> {
        let mut out = vec![0.0; self.agents];
        for s in &self.slots {
            let v = host(&s.value);
            out[s.agent] += f64::from(crate::simd::dot_f32(&v, &v));
        }
        out
    }

    /// All entries, agent by agent in visiting order (for tests and bitwise comparisons).
    pub fn to_host(&self) -> Vec<f32> {
        self.slots.iter().flat_map(|s| host(&s.value)).collect()
    }
}

/// A tensor's values on the host.
fn host(t: &Tensor<1>) -> Vec<f32> {
    t.clone()
        .into_data()
        .try_into_vec::<f32>()
        .expect("f32 parameters")
}

/// The fast weights `θ + alpha[i] · v` (agent `i` shifted by `alpha[i]`) as fresh leaf
/// parameters that keep θ's [`ParamId`]s, so gradients of a loss at the result line up with
/// θ's parameters. Nothing is differentiated through the shift (burn's autodiff is first
/// order): this is what both FOMAML and the finite-difference HVP need.
pub fn shifted(theta: &AgentNets, v: &ParamVec, alpha: &[f64]) -> AgentNets {
    assert_eq!(alpha.len(), theta.agents(), "one shift per agent");
    let by_id = v
        .slots
        .iter()
        .map(|s| (s.id, (s.agent, &s.value)))
        .collect::<HashMap<_, _>>();
    theta.clone().map(&mut Shift { by_id, alpha })
}

struct Shift<'a> {
    by_id: HashMap<ParamId, (usize, &'a Tensor<1>)>,
    alpha: &'a [f64],
}

impl ModuleMapper for Shift<'_> {
    fn map_float<const D: usize>(&mut self, param: Param<Tensor<D>>) -> Param<Tensor<D>> {
        let (id, tensor, mapper) = param.consume();
        let autodiff = tensor.is_autodiff();
        let mut value = tensor.inner();
        if let Some(&(agent, dir)) = self.by_id.get(&id) {
            let a = self.alpha[agent];
            if a != 0.0 {
                let shape = value.shape();
                value = value.add(dir.clone().reshape(shape).mul_scalar(a));
            }
        }
        let value = if autodiff {
            value.autodiff().require_grad()
        } else {
            value
        };
        Param::from_mapped_value(id, value, mapper)
    }
}
