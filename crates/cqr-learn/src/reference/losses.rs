//! The offline losses as burn tensor expressions, differentiated by burn's autodiff: the
//! second derivation of each formula that the host losses (`loss/host.rs`) are tested
//! against. The formulas are those of [`crate::loss`]'s types, whose documentation states
//! them; the learner never computes with these.

use burn::prelude::*;

use crate::loss::conservative::lse_line;
use crate::loss::{
    Mixer, Objective, OfflineLoss, QuantileHuberLoss, QuantileReduction, TauWeighting, TdLoss,
};

/// One agent's share of a batch, as every loss consumes it.
#[derive(Debug, Clone)]
pub struct AgentQuantiles {
    /// Online network at o, tracked for gradients. `(B, N, A)`.
    pub z: Tensor<3>,
    /// Target network at o′ (no gradient needed; it is detached). `(B, N, A)`.
    pub z_next: Tensor<3>,
    /// Data actions. `(B, 1)`.
    pub actions: Tensor<2, Int>,
}

/// The parts of a loss, as tensors (the total is what gets differentiated).
#[derive(Debug, Clone)]
pub struct LossParts {
    /// `td_weight · td + α · conservative`. `(1)`.
    pub total: Tensor<1>,
    /// TD part, unweighted, summed over groups (one per agent when independent). `(1)`.
    pub td: Tensor<1>,
    /// Conservative term, unweighted, summed over agents (0 for DQN and QR-DQN); for the
    /// `authors` convention summed over quantiles too. `(1)`.
    pub conservative: Tensor<1>,
}

impl LossParts {
    /// Reads the parts back as numbers (what training logs).
    pub fn values(&self) -> crate::loss::LossValues {
        let read = |t: &Tensor<1>| t.clone().into_scalar::<f32>();
        crate::loss::LossValues {
            total: read(&self.total),
            td: read(&self.td),
            conservative: read(&self.conservative),
        }
    }
}

/// The loss on one batch:
///
/// ```text
/// pred^i = Z^i(o^i, a^i),  next^i = Ẑ^i(o′^i, a*^i)         per agent, (B, N)
/// groups = mixer(pred, next)                                 I groups, or 1 VDN sum
/// y_g    = r + γ (1 − d) next_g                              detached
/// L      = td_weight · Σ_g td(pred_g, y_g) + α · s · Σ_i C^i
/// ```
///
/// with td, td_weight and s (1, or N for `authors`) from the loss kind and its
/// [`LossConvention`](crate::loss::LossConvention), see [`CqrLoss`](crate::loss::CqrLoss).
///
/// # Shapes
/// - `agents[i]`: see [`AgentQuantiles`]; all with the same B and N
/// - `reward`, `done`: `(B)`, done as 0./1.
pub fn forward(
    loss: &OfflineLoss,
    agents: Vec<AgentQuantiles>,
    reward: Tensor<1>,
    done: Tensor<1>,
) -> LossParts {
    let obj = loss.objective.as_dyn();
    let device = reward.device();
    let mut preds = Vec::with_capacity(agents.len());
    let mut nexts = Vec::with_capacity(agents.len());
    let mut conservative: Option<Tensor<1>> = None;
    for a in agents {
        // One gather of the data action's quantiles, shared by both terms.
        let [b, n, _] = a.z.dims();
        let z_a = a.z.clone().gather(2, action_index(a.actions, b, n)); // (B, N, 1)
        if obj.cql_weight() > 0.0 {
            let mut c = conservative_from(a.z, z_a.clone());
            let scale = obj.conservative_scale();
            if scale != 1.0 {
                c = c.mul_scalar(scale);
            }
            conservative = Some(match conservative {
                Some(acc) => acc.add(c),
                None => c,
            });
        }
        preds.push(z_a.reshape([b, n]));
        nexts.push(greedy_next(a.z_next));
    }
    let mut td: Option<Tensor<1>> = None;
    for (pred, next) in mix(loss.config().mixer, preds, nexts) {
        let y = bellman_target(reward.clone(), done.clone(), next, loss.config().gamma);
        let l = td_of(&loss.objective, pred, y);
        td = Some(match td {
            Some(acc) => acc.add(l),
            None => l,
        });
    }
    let td = td.expect("at least one agent");
    let mut total = td.clone().mul_scalar(obj.td_weight());
    let conservative = match conservative {
        Some(c) => {
            total = total.add(c.clone().mul_scalar(obj.cql_weight()));
            c
        }
        None => Tensor::zeros([1], &device),
    };
    LossParts {
        total,
        td,
        conservative,
    }
}

/// The TD part of one group under `objective`: [`dqn_td`] for DQN and CQL, [`quantile_huber`]
/// for QR-DQN and CQR.
fn td_of(objective: &Objective, pred: Tensor<2>, target: Tensor<2>) -> Tensor<1> {
    match objective {
        Objective::Dqn(l) | Objective::Cql(crate::loss::CqlLoss { dqn: l, .. }) => {
            dqn_td(l.td_loss, pred, target)
        }
        Objective::Qr(q) | Objective::Cqr(crate::loss::CqrLoss { qr: q, .. }) => {
            quantile_huber(q, pred, target)
        }
    }
}

/// [`DqnLoss`](crate::loss::DqnLoss): ½ · mean (y − Q)², or mean Huber_1(y − Q).
///
/// # Shapes
/// - `pred`: `(B, 1)`, Q(o, a) of the data action; `target`: `(B, 1)`, y (detached);
///   output `(1)`
pub fn dqn_td(td_loss: TdLoss, pred: Tensor<2>, target: Tensor<2>) -> Tensor<1> {
    let u = target.sub(pred);
    match td_loss {
        TdLoss::Squared => u.square().mean().mul_scalar(0.5),
        TdLoss::Huber => {
            // ½c² + (|u| − c) with c = min(|u|, 1): the two branches without a select
            // (as the quantile loss's Huber).
            let abs = u.abs();
            let c = abs.clone().clamp_max(1.0);
            c.clone().square().mul_scalar(0.5).add(abs.sub(c)).mean()
        }
    }
}

/// [`QuantileHuberLoss`]: the quantile regression loss with the Huber kernel, reduced as its
/// [`QuantileReduction`] says, τ as its [`TauWeighting`] says.
///
/// # Shapes
/// - `pred`: `(B, N)`, Z_j(o, a) of the data action; `target`: `(B, N′)`, y_j′ (detached);
///   output `(1)`
pub fn quantile_huber(loss: &QuantileHuberLoss, pred: Tensor<2>, target: Tensor<2>) -> Tensor<1> {
    let kappa = loss.kappa();
    let [b, n] = pred.dims();
    let [_, n_t] = target.dims();
    let device = pred.device();
    // u[b, j, j′] = y[b, j′] − Z[b, j]
    let u = target.unsqueeze_dim::<3>(1).sub(pred.unsqueeze_dim::<3>(2)); // (B, N, N′)
    let abs = u.clone().abs();
    // Huber as ½c² + κ(|u| − c) with c = min(|u|, κ): equal to the two-branch form and
    // its gradient (u inside, ±κ outside) with three element-wise kernels and no select.
    let c = abs.clone().clamp_max(kappa);
    let huber = c
        .clone()
        .square()
        .mul_scalar(0.5)
        .add(abs.sub(c).mul_scalar(kappa));
    let tau_shape = match loss.weighting() {
        TauWeighting::Predicted => [1, n, 1],
        TauWeighting::Target => [1, 1, n_t],
    };
    let tau_len = tau_shape[1] * tau_shape[2];
    let taus = loss.taus_for(tau_len).into_owned();
    let tau = Tensor::<3>::from_data(TensorData::new(taus, tau_shape), &device);
    // The indicator is a constant (comparison results carry no gradient).
    let below = u.lower_elem(0.0).float();
    let weight = tau.sub(below).abs();
    let divisor = match loss.reduction() {
        // mean_b Σ_j mean_j′ = Σ over everything / (B · N′)
        QuantileReduction::SumMean => b * n_t,
        // mean_b (1/N²) Σ_j Σ_j′ = Σ over everything / (B · N · N′)
        QuantileReduction::MeanBoth => b * n * n_t,
    };
    weight.mul(huber).sum().div_scalar(divisor as f64)
}

/// Groups of `(pred, next)` the TD loss runs on under `mixer`: one per agent (independent)
/// or a single summed one (VDN).
///
/// # Shapes
/// - `pred[i]`, `next[i]`: `(B, N)` for agent i
/// - output: `Vec` of `(B, N)` pairs, length I (independent) or 1 (VDN)
pub fn mix(
    mixer: Mixer,
    pred: Vec<Tensor<2>>,
    next: Vec<Tensor<2>>,
) -> Vec<(Tensor<2>, Tensor<2>)> {
    let sum = |xs: Vec<Tensor<2>>| {
        xs.into_iter()
            .reduce(|a, b| a.add(b))
            .expect("at least one agent")
    };
    match mixer {
        Mixer::Independent => pred.into_iter().zip(next).collect(),
        Mixer::Vdn => vec![(sum(pred), sum(next))],
    }
}

/// Values of the data action: `Z_j(o_b, a_b)`.
///
/// # Shapes
/// - `z`: `(B, N, A)`; `actions`: `(B, 1)`; output `(B, N)`
pub fn chosen(z: Tensor<3>, actions: Tensor<2, Int>) -> Tensor<2> {
    let [b, n, _] = z.dims();
    z.gather(2, action_index(actions, b, n)).reshape([b, n])
}

/// Bootstrap value of the next observation under the greedy action of the target network:
/// `a* = argmax_a′ mean_j Ẑ_j(o′, a′)`, output `Ẑ_j(o′, a*)`.
///
/// For N = 1 this is `max_a′ Q̂(o′, a′)` (DQN); for N > 1 it is QR-DQN's greedy quantiles
/// (Dabney et al.; the authors' `argmax(Q_targets_next.mean(dim=1))`). Ties go to the lowest
/// action index, as `torch.argmax`. The result is detached: targets carry no gradient.
///
/// # Shapes
/// - `z_next`: `(B, N, A)`, the target network at o′; output `(B, N)`
pub fn greedy_next(z_next: Tensor<3>) -> Tensor<2> {
    let z_next = z_next.detach();
    let [b, n, _] = z_next.dims();
    if n == 1 {
        return z_next.max_dim(2).reshape([b, 1]);
    }
    let a_star = z_next.clone().mean_dim(1).argmax(2); // (B, 1, 1)
    z_next.gather(2, a_star.repeat_dim(1, n)).reshape([b, n])
}

/// Bellman target `y = r + γ (1 − d) · next`, broadcast over quantiles, detached.
///
/// # Shapes
/// - `reward`, `done`: `(B)`; `next`: `(B, N)`; output `(B, N)`
pub fn bellman_target(
    reward: Tensor<1>,
    done: Tensor<1>,
    next: Tensor<2>,
    gamma: f64,
) -> Tensor<2> {
    let [b] = reward.dims();
    let discount = done.neg().add_scalar(1.0).mul_scalar(gamma).reshape([b, 1]);
    next.mul(discount).add(reward.reshape([b, 1])).detach()
}

/// The conservative term of one agent:
///
/// ```text
/// C = mean_b (1/N) Σ_j [ log Σ_ã exp Z_j(o_b, ã) − Z_j(o_b, a_b) ]
/// ```
///
/// With N = 1 this is CQL's α-term, paper eq. `Ind_CQL_MARL` (and, summed over agents,
/// eq. `Ind_CQL_CTDE`); with N quantiles it is CQR's, eqs. `Ind_CQR_revised` and
/// `CTDE_CQR`. It pushes down the soft-max of Q over all actions while pushing up the Q of
/// the action in the data, so actions the data never took are not over-estimated.
///
/// The average over j (the 1/N) follows the paper and docs/design.md; the authors' code sums
/// over j, which is the same as α·N (the `authors`
/// [`LossConvention`](crate::loss::LossConvention) multiplies this term by N).
///
/// # Shapes
/// - `z`: `(B, N, A)`, the online network's quantiles at o
/// - `actions`: `(B, 1)`, the data action
/// - output: `(1)`
pub fn conservative_term(z: Tensor<3>, actions: Tensor<2, Int>) -> Tensor<1> {
    let [b, n, _] = z.dims();
    let z_a = z.clone().gather(2, action_index(actions, b, n)); // (B, N, 1)
    conservative_from(z, z_a)
}

/// [`conservative_term`] given the already gathered `z_a = Z_j(o_b, a_b)` `(B, N, 1)` (the
/// loss shares one gather between this term and the TD part).
fn conservative_from(z: Tensor<3>, z_a: Tensor<3>) -> Tensor<1> {
    let lse = log_sum_exp(z, 2); // (B, N, 1)
    lse.sub(z_a).mean()
}

/// `(B, 1)` actions → `(B, N, 1)` gather index along the action axis.
fn action_index(actions: Tensor<2, Int>, b: usize, n: usize) -> Tensor<3, Int> {
    let idx = actions.reshape([b, 1, 1]);
    if n == 1 { idx } else { idx.repeat_dim(1, n) }
}

/// Log-sum-exp over `dim`, stabilised by subtracting the (detached) maximum, each shift
/// floored at −60 before `exp` (as the host's `lse_line`, whose values it takes: see
/// `loss/conservative.rs` for why the floor).
///
/// The value is computed off the graph and the gradient is attached through its closed form,
/// ∂ lse/∂x = softmax(x): `lse + Σ (x − x̄)·p` with x̄ = x detached and p the (detached)
/// softmax. `x − x̄` is exactly 0, so the value keeps its bits.
pub fn log_sum_exp<const D: usize>(x: Tensor<D>, dim: usize) -> Tensor<D> {
    let xd = x.clone().detach();
    let (value, p) = lse_and_softmax(&xd, dim);
    value.add(x.sub(xd).mul(p).sum_dim(dim))
}

/// Log-sum-exp along `dim` (that axis kept with length 1) and the softmax along `dim`, of
/// a tensor without gradient, line by line through the host's `lse_line`.
fn lse_and_softmax<const D: usize>(x: &Tensor<D>, dim: usize) -> (Tensor<D>, Tensor<D>) {
    let dims = x.dims();
    let device = x.device();
    let values = x
        .clone()
        .into_data()
        .convert::<f32>()
        .try_into_vec::<f32>()
        .expect("f32 after convert");
    let len = dims[dim];
    let inner: usize = dims[dim + 1..].iter().product();
    let outer: usize = dims[..dim].iter().product();
    let mut lse = vec![0f32; outer * inner];
    let mut p = vec![0f32; values.len()];
    if inner == 1 {
        // The usual case (the last axis): each line is contiguous.
        for ((x, p), lse) in values
            .chunks_exact(len)
            .zip(p.chunks_exact_mut(len))
            .zip(&mut lse)
        {
            *lse = lse_line(x, p);
        }
    } else {
        let (mut x, mut q) = (vec![0f32; len], vec![0f32; len]);
        for o in 0..outer {
            for i in 0..inner {
                let at = |k: usize| (o * len + k) * inner + i;
                x.iter_mut()
                    .enumerate()
                    .for_each(|(k, v)| *v = values[at(k)]);
                lse[o * inner + i] = lse_line(&x, &mut q);
                q.iter().enumerate().for_each(|(k, &v)| p[at(k)] = v);
            }
        }
    }
    let mut lse_dims = dims;
    lse_dims[dim] = 1;
    (
        Tensor::from_data(TensorData::new(lse, lse_dims), &device),
        Tensor::from_data(TensorData::new(p, dims), &device),
    )
}
