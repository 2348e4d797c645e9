//! Building parameter sets from others: what MAML needs to evaluate a loss at θ′ = θ − η∇L
//! or at θ ± εv with gradients that line up with θ's.

use burn::module::{Module, ModuleMapper, Param};
use burn::optim::GradientsParams;
use burn::prelude::*;

use crate::qnet::AgentNets;

/// `θ + alpha · v` as fresh, trainable leaf parameters that keep θ's [`ParamId`](burn::module::ParamId)s,
/// so that the gradients of a loss evaluated at the result (via
/// [`reference::gradients_at`](crate::reference::gradients_at)) are keyed like θ's and can be combined with them or
/// passed to [`Learner::apply_gradients`](crate::Learner::apply_gradients).
///
/// `v` is keyed by parameter id (a gradient, or any direction built like one); parameters
/// missing from `v` are copied unchanged. The result is computed without autodiff, so
/// nothing is differentiated *through* it (burn's autodiff is first order; second-order
/// MAML uses finite-difference Hessian-vector products instead, design §4.1).
///
/// `theta + (−η₁)·∇L_s(θ)` is one inner SGD step; `theta + (±ε)·v` the two probes of a
/// central difference.
pub fn axpy(theta: &AgentNets, alpha: f64, v: &GradientsParams) -> AgentNets {
    theta.clone().map(&mut Axpy { alpha, v })
}

struct Axpy<'a> {
    alpha: f64,
    v: &'a GradientsParams,
}

impl ModuleMapper for Axpy<'_> {
    fn map_float<const D: usize>(&mut self, param: Param<Tensor<D>>) -> Param<Tensor<D>> {
        let (id, tensor, mapper) = param.consume();
        let autodiff = tensor.is_autodiff();
        let mut value = tensor.inner();
        if let Some(dir) = self.v.get::<D>(id) {
            value = value.add(dir.inner().mul_scalar(self.alpha));
        }
        let value = if autodiff {
            value.autodiff().require_grad()
        } else {
            value
        };
        Param::from_mapped_value(id, value, mapper)
    }
}
