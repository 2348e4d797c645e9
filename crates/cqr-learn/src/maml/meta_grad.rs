//! The MAML meta-gradient of one task (design §4.1; the paper's eqs. `maml_1`, `maml_2`,
//! `task_update`, `meta_optimization`).
//!
//! With support minibatches b_0 … b_{k−1}, a query minibatch q and Bellman targets from a
//! fixed stop-gradient copy T of the meta-parameters:
//!
//! ```text
//! θ_0     = θ
//! θ_{t+1} = θ_t − η₁ ∇L_s(θ_t; b_t, T)                 t = 0 … k−1      (inner SGD)
//! J(θ)    = L_q(θ_k; q, T)                                               (query loss at θ′ = θ_k)
//! ∇J(θ)   = (I − η₁H_0) ⋯ (I − η₁H_{k−1}) ∇L_q(θ_k),   H_t = ∇²L_s(θ_t; b_t, T)
//! ```
//!
//! - `first-order` (FOMAML) drops the Hessians: g = ∇L_q(θ′).
//! - `fd-hvp` applies them backwards, v ← v − η₁ H_t v for t = k−1 … 0, with the central
//!   finite difference H v ≈ [∇L_s(θ_t + εv) − ∇L_s(θ_t − εv)] / 2ε, ε = ε₀/‖v‖.
//!
//! With the `whole-set` and `per-query-minibatch` [budgets](super::MetaBudget) every inner
//! step uses the task's whole support set S = {b_1 … b_m} (its minibatches in row order) and
//! the query loss a set Q of query minibatches; each set's loss is the mean of its
//! minibatches' losses, so its gradient is the mean of theirs ([`task_meta_gradient_on_sets`]):
//!
//! ```text
//! L_S(θ) = (1/m) Σ_b L(θ; b, T)          L_Q(θ) = (1/|Q|) Σ_q L(θ; q, T)
//! θ_{t+1} = θ_t − η₁ ∇L_S(θ_t),   J(θ) = L_Q(θ_k),   H_t = ∇²L_S(θ_t)
//! ```
//!
//! Those set gradients run on the host ([`set_grad_vec`]); the one-minibatch functions keep
//! burn's autodiff, so the `minibatch` budget computes exactly what it did before the
//! budgets existed.
//!
//! The query loss is taken at the *adapted* θ′, as the paper and Finn et al. state; the
//! authors' code takes it at θ, which is multi-task pre-training (design §4.1). That is the
//! [`OuterLoss::Initial`] option: g = ∇L_q(θ), with neither inner step nor Hessian term in
//! it (the support loss at θ is still computed, for the logs).
//!
//! Independent learners (M-I-*) are one meta-learner per agent: their loss is a sum of
//! per-agent losses, so the Hessian is block diagonal and one joint pass computes every
//! agent's meta-gradient; ε is chosen per agent from that agent's ‖vᵢ‖ exactly as separate
//! learners would. Under CTDE the agents share one loss, one ‖v‖ and one ε.

use crate::batch::Batch;
use crate::host_step;
use crate::loss::{LossValues, Mixer, OfflineLoss};
use crate::maml::param_vec::{ParamVec, shifted};
use crate::qnet::AgentNets;

use super::options::{MetaGradMode, OuterLoss};

/// How one task's meta-gradient is computed.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MetaGradSpec {
    /// Inner SGD step η₁ (≥ 0).
    pub inner_lr: f64,
    /// First order or finite-difference second order.
    pub mode: MetaGradMode,
    /// ε₀ of the finite difference: the probe is ε₀ long whatever ‖v‖ is.
    pub fd_eps: f64,
    /// Where the query loss is taken: θ′ (MAML) or θ (the authors' code).
    pub outer_loss: OuterLoss,
}

/// One task's meta-gradient and the losses seen on the way.
#[derive(Debug, Clone)]
pub struct TaskGradient {
    /// ∇_θ L_q(θ′) (exact for one inner step up to the finite difference, or FOMAML's
    /// approximation).
    pub grad: ParamVec,
    /// Support loss at θ (before adaptation), on b_0 (or the whole support set).
    pub support: LossValues,
    /// Query loss at the adapted θ′ (at θ with [`OuterLoss::Initial`]).
    pub query: LossValues,
}

/// ∇L(params; batch, target) as a vector, and the loss values ([`set_grad_vec`] of one
/// minibatch).
pub fn grad_vec(
    loss: &OfflineLoss,
    params: &AgentNets,
    target: &AgentNets,
    batch: &Batch,
) -> (ParamVec, LossValues) {
    set_grad_vec(loss, params, target, std::slice::from_ref(batch))
}

/// ∇L_B(params) of a set of minibatches B, L_B the mean of their losses, as a vector, and the
/// mean loss values. Forward and backward run on the host, as in
/// [`Learner::train_step`](crate::Learner::train_step).
///
/// # Panics
/// If `batches` is empty, or a layer has no bias (never so for the networks this crate
/// builds).
pub fn set_grad_vec(
    loss: &OfflineLoss,
    params: &AgentNets,
    target: &AgentNets,
    batches: &[Batch],
) -> (ParamVec, LossValues) {
    assert!(!batches.is_empty(), "a set of at least one minibatch");
    // The host forward and backward (the training step's kernels).
    let mut scratch = host_step::Scratch::default();
    let (g, values) = host_step::mean_gradient(loss, params, target, batches, &mut scratch);
    // no backward ran: sweep the records of the dead trainable leaves of earlier θ_t
    // (see `release_autodiff_records`)
    crate::trainer::release_autodiff_records();
    (ParamVec::from_host(params, g), values)
}

/// The inner loop: θ_0 = θ, θ_{t+1} = θ_t − η₁∇L_s(θ_t; b_t). Returns θ_0 … θ_k (the fast
/// weights of every step, which the second-order pass revisits) and the support losses.
pub fn adapt(
    loss: &OfflineLoss,
    theta: &AgentNets,
    target: &AgentNets,
    support: &[Batch],
    inner_lr: f64,
) -> (Vec<AgentNets>, Vec<LossValues>) {
    let step = vec![-inner_lr; theta.agents()];
    let mut path = Vec::with_capacity(support.len() + 1);
    let mut losses = Vec::with_capacity(support.len());
    path.push(theta.clone());
    for b in support {
        let current = path.last().expect("θ_0 is there");
        let (g, values) = grad_vec(loss, current, target, b);
        let next = shifted(current, &g, &step);
        path.push(next);
        losses.push(values);
    }
    (path, losses)
}

/// J(θ) = L_q(θ′): the MAML objective of one task, as a number (what the finite-difference
/// check of the meta-gradient differentiates).
pub fn maml_objective(
    loss: &OfflineLoss,
    theta: &AgentNets,
    target: &AgentNets,
    support: &[Batch],
    query: &Batch,
    inner_lr: f64,
) -> LossValues {
    let (path, _) = adapt(loss, theta, target, support, inner_lr);
    let adapted = path.last().expect("θ′ is there");
    crate::trainer::loss_values_at(loss, adapted, target, query)
}

/// H v at `params` by a central difference of gradients, ε = ε₀/‖v‖ per clipping group
/// (all agents under CTDE, each agent when independent). A zero block gives a zero product.
pub fn hessian_vector_product(
    loss: &OfflineLoss,
    params: &AgentNets,
    target: &AgentNets,
    batch: &Batch,
    v: &ParamVec,
    fd_eps: f64,
) -> ParamVec {
    let grad = |p: &AgentNets| grad_vec(loss, p, target, batch).0;
    hvp_with(loss.config().mixer, &grad, params, v, fd_eps)
}

/// [`hessian_vector_product`] of a gradient function `grad` (one minibatch's, or a set's).
fn hvp_with(
    mixer: Mixer,
    grad: &dyn Fn(&AgentNets) -> ParamVec,
    params: &AgentNets,
    v: &ParamVec,
    fd_eps: f64,
) -> ParamVec {
    let sq = v.sq_norm_per_agent();
    let norms: Vec<f64> = match mixer {
        Mixer::Vdn => vec![sq.iter().sum::<f64>().sqrt(); sq.len()],
        Mixer::Independent => sq.iter().map(|s| s.sqrt()).collect(),
    };
    let eps: Vec<f64> = norms
        .iter()
        .map(|&n| if n > 0.0 { fd_eps / n } else { 0.0 })
        .collect();
    let neg: Vec<f64> = eps.iter().map(|e| -e).collect();
    let g_plus = grad(&shifted(params, v, &eps));
    let g_minus = grad(&shifted(params, v, &neg));
    let mut hv = g_plus;
    hv.add_scaled(-1.0, &g_minus);
    let inv: Vec<f64> = eps
        .iter()
        .map(|&e| if e > 0.0 { 0.5 / e } else { 0.0 })
        .collect();
    hv.scale_per_agent(&inv);
    hv
}

/// One task's meta-gradient (see the module docs): adapt on `support` (k = its length),
/// differentiate the query loss at θ′, and for `fd-hvp` chain (I − η₁H_t) backwards.
pub fn task_meta_gradient(
    loss: &OfflineLoss,
    theta: &AgentNets,
    target: &AgentNets,
    support: &[Batch],
    query: &Batch,
    spec: &MetaGradSpec,
) -> TaskGradient {
    let support_grad = |p: &AgentNets, t: usize| grad_vec(loss, p, target, &support[t]);
    let query_grad = |p: &AgentNets| grad_vec(loss, p, target, query);
    meta_gradient_with(
        loss.config().mixer,
        theta,
        support.len(),
        &support_grad,
        &query_grad,
        spec,
    )
}

/// One task's meta-gradient on sets (the `whole-set` budget, see the module docs): k inner
/// steps each on the whole `support` set, the query loss the mean over the `query`
/// minibatches, gradients on the host ([`set_grad_vec`]).
pub fn task_meta_gradient_on_sets(
    loss: &OfflineLoss,
    theta: &AgentNets,
    target: &AgentNets,
    support: &[Batch],
    inner_steps: usize,
    query: &[Batch],
    spec: &MetaGradSpec,
) -> TaskGradient {
    let support_grad = |p: &AgentNets, _t: usize| set_grad_vec(loss, p, target, support);
    let query_grad = |p: &AgentNets| set_grad_vec(loss, p, target, query);
    meta_gradient_with(
        loss.config().mixer,
        theta,
        inner_steps,
        &support_grad,
        &query_grad,
        spec,
    )
}

/// The algorithm of the module docs, on any support loss of step t (`support_grad(θ_t, t)`)
/// and query loss (`query_grad(θ′)`).
fn meta_gradient_with(
    mixer: Mixer,
    theta: &AgentNets,
    inner_steps: usize,
    support_grad: &dyn Fn(&AgentNets, usize) -> (ParamVec, LossValues),
    query_grad: &dyn Fn(&AgentNets) -> (ParamVec, LossValues),
    spec: &MetaGradSpec,
) -> TaskGradient {
    if spec.outer_loss == OuterLoss::Initial {
        // The authors' outer loss: the query loss at θ itself. Only the support loss at θ
        // is computed, for the logs; θ′ does not enter the gradient.
        let (_, support) = support_grad(theta, 0);
        let (grad, query) = query_grad(theta);
        return TaskGradient {
            grad,
            support,
            query,
        };
    }
    // Inner loop: θ → θ′ by k SGD steps on the support loss, keeping θ_0 … θ_k.
    let step = vec![-spec.inner_lr; theta.agents()];
    let mut path = Vec::with_capacity(inner_steps + 1);
    let mut support_losses = Vec::with_capacity(inner_steps);
    path.push(theta.clone());
    for t in 0..inner_steps {
        let current = path.last().expect("θ_0 is there");
        let (g, values) = support_grad(current, t);
        let next = shifted(current, &g, &step);
        path.push(next);
        support_losses.push(values);
    }
    let adapted = path.last().expect("θ′ is there");
    // Outer gradient at the adapted parameters.
    let (mut v, query_loss) = query_grad(adapted);
    // Second order: v ← (I − η₁ H_s(θ_t)) v for t = k−1 … 0.
    if spec.mode == MetaGradMode::FdHvp {
        for t in (0..inner_steps).rev() {
            let grad = |p: &AgentNets| support_grad(p, t).0;
            let hv = hvp_with(mixer, &grad, &path[t], &v, spec.fd_eps);
            v.add_scaled(-spec.inner_lr, &hv);
        }
    }
    // k ≥ 1 (validated), so there is a first support loss: the one at θ itself.
    let support = support_losses[0];
    TaskGradient {
        grad: v,
        support,
        query: query_loss,
    }
}

/// Mean of a set of loss values.
pub(crate) fn mean_values(xs: &[LossValues]) -> LossValues {
    let k = xs.len().max(1) as f32;
    let mut m = LossValues::default();
    for x in xs {
        m.total += x.total;
        m.td += x.td;
        m.conservative += x.conservative;
    }
    m.total /= k;
    m.td /= k;
    m.conservative /= k;
    m
}
