//! The offline loss ([`OfflineLoss`]) and its gradient ∂L/∂Z written out on the host, for
//! the host training step ([`crate::host_step`]): the learner's one computation of it.
//!
//! The burn version ([`crate::reference::forward`], the tests' reference) builds ≈ 60 small tensors per step and differentiates them through the
//! autodiff graph; on the paper's shapes (2 agents × 64 rows × 8 quantiles × 55 actions) that
//! was a fifth of a CQR step. Here one pass over each agent's Z(o) gives the conservative
//! term and its softmax gradient, one over Ẑ(o′) the greedy bootstrap, and one over the
//! (B, N, N′) quantile pairs the TD part and its gradient. The arithmetic is the same as the
//! burn loss term by term (the same log-sum-exp with its floor, the same Bellman target in
//! f32, the same quantile Huber weights); only the order of the sums differs, so results
//! agree to float rounding, not bit for bit (`tests` below and `host_step`'s tests check it
//! against burn's autodiff for every loss, mixer, convention and TD kernel).
//!
//! The gradient of each term, as burn's autodiff takes it:
//! - conservative, `scale · mean_{b,j}(lse_a Z[b,j,·] − Z[b,j,a_b])`:
//!   `scale/(B·N) · (softmax(Z[b,j,·]) − 1{a = a_b})`;
//! - squared TD `½·mean_b u²`, `u = y − ẑ`: `−u/B` on the data action's value;
//! - Huber TD (κ = 1) `mean_b h(u)`: `−clamp(u, −1, 1)/B`;
//! - quantile Huber `Σ_{b,j,k} |τ − 1{u<0}| · h_κ(u_{bjk}) / divisor`,
//!   `u_{bjk} = y_{bk} − ẑ_{bj}`: `−Σ_k |τ − 1{u<0}| · clamp(u, −κ, κ) / divisor` on ẑ_{bj}
//!   (the weight's indicator has no gradient, as in burn).
//!
//! Under VDN the TD part sees Σ_i ẑ_i and Σ_i ẑ′_i, so each agent's data-action value gets
//! the same TD gradient.

use super::conservative::lse_line;
use super::{LossValues, Objective, OfflineLoss, QuantileReduction, TauWeighting, TdLoss};
use crate::loss::Mixer;

/// One batch's network outputs and data on the host.
pub(crate) struct HostLossInput<'a> {
    /// Per agent, Z(o) as `rows × quantiles × actions`, row-major.
    pub z: Vec<&'a [f32]>,
    /// Per agent, Ẑ(o′) from the target network, same layout.
    pub z_next: Vec<&'a [f32]>,
    /// Per agent, the data action of every row.
    pub actions: Vec<&'a [i64]>,
    /// Shared reward, one per row.
    pub reward: &'a [f32],
    /// 1 where the episode ended at the row, else 0.
    pub done: &'a [f32],
    pub rows: usize,
    pub quantiles: usize,
    pub num_actions: usize,
}

/// Buffers reused between calls.
#[derive(Debug, Default)]
pub(crate) struct HostLossScratch {
    /// Per agent, Z(o) at the data action, `rows × quantiles`.
    pred: Vec<Vec<f32>>,
    /// Per agent, Ẑ(o′) at the greedy next action, `rows × quantiles`.
    next: Vec<Vec<f32>>,
    /// Per TD pair, ∂td/∂ẑ, `rows × quantiles`.
    grad_pred: Vec<Vec<f32>>,
    mixed_pred: Vec<f32>,
    mixed_next: Vec<f32>,
    softmax: Vec<f32>,
    mean_next: Vec<f32>,
    /// One row's Bellman targets, `quantiles` long.
    targets: Vec<f32>,
}

impl OfflineLoss {
    /// The loss of one batch and ∂L/∂Z per agent (written into `dz`, resized to the layout
    /// of `input.z`), computed on the host; see the module documentation.
    pub(crate) fn host_forward_backward(
        &self,
        input: &HostLossInput,
        scratch: &mut HostLossScratch,
        dz: &mut [Vec<f32>],
    ) -> LossValues {
        let (rows, n, na) = (input.rows, input.quantiles, input.num_actions);
        let agents = input.z.len();
        let obj = self.objective.as_dyn();
        let cql_weight = obj.cql_weight();
        let len = rows * n * na;

        // ---- per agent: the conservative term and its gradient, ẑ at the data action,
        // the greedy bootstrap ẑ′ ----
        let mut conservative = 0f64;
        let coef_c = (cql_weight * obj.conservative_scale() / (rows * n) as f64) as f32;
        scratch.pred.resize_with(agents, Vec::new);
        scratch.next.resize_with(agents, Vec::new);
        scratch.softmax.resize(na, 0.0);
        scratch.mean_next.resize(na, 0.0);
        for (i, d) in dz.iter_mut().enumerate().take(agents) {
            let (z, z_next, actions) = (input.z[i], input.z_next[i], input.actions[i]);
            assert!(z.len() >= len && z_next.len() >= len && actions.len() >= rows);
            d.clear();
            d.resize(len, 0.0);
            let at_data = AtDataAction {
                z,
                actions: &actions[..rows],
                n,
                na,
            };
            let c = at_data.gather(
                &mut scratch.pred[i],
                (cql_weight > 0.0).then_some(coef_c),
                &mut scratch.softmax,
                d,
            );
            if cql_weight > 0.0 {
                conservative += c / (rows * n) as f64 * obj.conservative_scale();
            }
            greedy_bootstrap(
                &z_next[..len],
                (n, na),
                &mut scratch.mean_next,
                &mut scratch.next[i],
            );
        }

        let td = self.mixed_td(input, scratch);
        td_onto_data_actions(input, obj.td_weight() as f32, &scratch.grad_pred, dz);
        let total = td * obj.td_weight() + cql_weight * conservative;
        LossValues {
            total: total as f32,
            td: td as f32,
            conservative: conservative as f32,
        }
    }

    /// The TD part on each (prediction, bootstrap) pair of the mixer (each agent's under
    /// independent learners, the agents' sums under VDN): its value, and ∂td/∂ẑ per pair in
    /// `scratch.grad_pred`.
    fn mixed_td(&self, input: &HostLossInput, scratch: &mut HostLossScratch) -> f64 {
        let (rows, n) = (input.rows, input.quantiles);
        let gamma = self.config.gamma as f32;
        let pairs = match self.config.mixer {
            Mixer::Independent => input.z.len(),
            Mixer::Vdn => 1,
        };
        scratch.grad_pred.resize_with(pairs, Vec::new);
        let mut td = 0f64;
        for p in 0..pairs {
            let (pred, next): (&[f32], &[f32]) = match self.config.mixer {
                Mixer::Independent => (&scratch.pred[p], &scratch.next[p]),
                Mixer::Vdn => {
                    let sum = |xs: &[Vec<f32>], out: &mut Vec<f32>| {
                        out.clear();
                        out.extend_from_slice(&xs[0]);
                        for x in &xs[1..] {
                            out.iter_mut().zip(x).for_each(|(o, &v)| *o += v);
                        }
                    };
                    sum(&scratch.pred, &mut scratch.mixed_pred);
                    sum(&scratch.next, &mut scratch.mixed_next);
                    (&scratch.mixed_pred, &scratch.mixed_next)
                }
            };
            let grad = &mut scratch.grad_pred[p];
            grad.clear();
            grad.resize(rows * n, 0.0);
            td += match &self.objective {
                Objective::Dqn(l) | Objective::Cql(super::CqlLoss { dqn: l, .. }) => {
                    dqn_td(l.td_loss, pred, next, input, gamma, grad)
                }
                Objective::Qr(q) | Objective::Cqr(super::CqrLoss { qr: q, .. }) => {
                    let taus = q.taus_for(n);
                    let tau_pred = q.weighting() == TauWeighting::Predicted;
                    let divisor = match q.reduction() {
                        QuantileReduction::SumMean => rows * n,
                        QuantileReduction::MeanBoth => rows * n * n,
                    };
                    quantile_td(
                        (pred, next),
                        input,
                        gamma,
                        q.kappa() as f32,
                        (&taus, tau_pred),
                        divisor,
                        (grad, &mut scratch.targets),
                    )
                }
            };
        }
        td
    }
}

/// One agent's Z(o), `rows × n × na`, and its data actions.
struct AtDataAction<'a> {
    z: &'a [f32],
    actions: &'a [i64],
    n: usize,
    na: usize,
}

impl AtDataAction<'_> {
    /// Pushes Z(o)[b, j, a_b] onto `pred` row by row. With `coef_c` (the conservative
    /// term's weight over `B·N`), also writes the conservative gradient
    /// `coef_c · (softmax(Z[b,j,·]) − 1{a = a_b})` into `d` and returns
    /// `Σ_{b,j} lse_a Z[b,j,·] − Z[b,j,a_b]`; without it, returns 0.
    fn gather(
        &self,
        pred: &mut Vec<f32>,
        coef_c: Option<f32>,
        softmax: &mut [f32],
        d: &mut [f32],
    ) -> f64 {
        let (n, na) = (self.n, self.na);
        pred.clear();
        let mut c = 0f64;
        for (b, &a) in self.actions.iter().enumerate() {
            let a = a as usize;
            assert!(a < na, "action {a} of row {b} out of range");
            for j in 0..n {
                let at = (b * n + j) * na;
                let line = &self.z[at..at + na];
                pred.push(line[a]);
                if let Some(coef_c) = coef_c {
                    let lse = lse_line(line, softmax);
                    c += f64::from(lse - line[a]);
                    let g = &mut d[at..at + na];
                    for (g, &p) in g.iter_mut().zip(softmax.iter()) {
                        *g = coef_c * p;
                    }
                    g[a] -= coef_c;
                }
            }
        }
        c
    }
}

/// The greedy bootstrap of each row of Ẑ(o′) (`rows × n × na`), pushed onto `next`: with one
/// quantile the row's maximum; with several, Ẑ(o′)[j, a*] for every j, where
/// a* = argmax_a mean_j Ẑ(o′)[j, a] (the first of equal maxima).
fn greedy_bootstrap(
    z_next: &[f32],
    (n, na): (usize, usize),
    mean: &mut [f32],
    next: &mut Vec<f32>,
) {
    next.clear();
    for block in z_next.chunks_exact(n * na) {
        if n == 1 {
            next.push(block.iter().copied().fold(f32::NEG_INFINITY, f32::max));
            continue;
        }
        mean.copy_from_slice(&block[..na]);
        for line in block.chunks_exact(na).skip(1) {
            for (m, &v) in mean.iter_mut().zip(line) {
                *m += v;
            }
        }
        mean.iter_mut().for_each(|m| *m /= n as f32);
        let mut best = 0;
        for k in 1..na {
            if mean[k] > mean[best] {
                best = k;
            }
        }
        next.extend(block.chunks_exact(na).map(|line| line[best]));
    }
}

/// Adds `td_weight · ∂td/∂ẑ` onto each agent's data-action values in `dz`; under VDN (one
/// pair) every agent gets the same gradient.
fn td_onto_data_actions(
    input: &HostLossInput,
    td_weight: f32,
    grad_pred: &[Vec<f32>],
    dz: &mut [Vec<f32>],
) {
    let (rows, n, na) = (input.rows, input.quantiles, input.num_actions);
    for (i, d) in dz.iter_mut().enumerate().take(input.z.len()) {
        let grad = &grad_pred[if grad_pred.len() == 1 { 0 } else { i }];
        let actions = input.actions[i];
        for b in 0..rows {
            let a = actions[b] as usize;
            for j in 0..n {
                d[(b * n + j) * na + a] += td_weight * grad[b * n + j];
            }
        }
    }
}

/// The Bellman target of row `b`, quantile value `next`: `ẑ′·γ(1 − done) + r` in f32, the
/// burn loss's order of operations.
#[inline]
fn target(input: &HostLossInput, b: usize, next: f32, gamma: f32) -> f32 {
    next * ((1.0 - input.done[b]) * gamma) + input.reward[b]
}

/// The squared or Huber TD loss of one pair (N = 1) and ∂/∂ẑ into `grad`.
fn dqn_td(
    kind: TdLoss,
    pred: &[f32],
    next: &[f32],
    input: &HostLossInput,
    gamma: f32,
    grad: &mut [f32],
) -> f64 {
    let rows = input.rows;
    let inv = 1.0 / rows as f32;
    let mut sum = 0f64;
    for b in 0..rows {
        let u = target(input, b, next[b], gamma) - pred[b];
        match kind {
            TdLoss::Squared => {
                sum += f64::from(u * u);
                grad[b] = -u * inv;
            }
            TdLoss::Huber => {
                let c = u.abs().min(1.0);
                sum += f64::from(0.5 * c * c + (u.abs() - c));
                grad[b] = -u.clamp(-1.0, 1.0) * inv;
            }
        }
    }
    match kind {
        TdLoss::Squared => 0.5 * sum / rows as f64,
        TdLoss::Huber => sum / rows as f64,
    }
}

/// The quantile Huber loss of one pair and ∂/∂ẑ into `grad`.
#[allow(clippy::too_many_arguments)]
fn quantile_td(
    (pred, next): (&[f32], &[f32]),
    input: &HostLossInput,
    gamma: f32,
    kappa: f32,
    (taus, tau_pred): (&[f32], bool),
    divisor: usize,
    (grad, y): (&mut [f32], &mut Vec<f32>),
) -> f64 {
    let (rows, n) = (input.rows, input.quantiles);
    let inv = 1.0 / divisor as f32;
    y.resize(n, 0.0);
    let mut sum = 0f64;
    for b in 0..rows {
        for (k, y) in y.iter_mut().enumerate() {
            *y = target(input, b, next[b * n + k], gamma);
        }
        for j in 0..n {
            let zj = pred[b * n + j];
            let (mut s, mut g) = (0f32, 0f32);
            for (k, &yk) in y.iter().enumerate() {
                let u = yk - zj;
                let abs = u.abs();
                let c = abs.min(kappa);
                let h = 0.5 * c * c + kappa * (abs - c);
                let tau = if tau_pred { taus[j] } else { taus[k] };
                let w = (tau - if u < 0.0 { 1.0 } else { 0.0 }).abs();
                s += w * h;
                g += w * u.clamp(-kappa, kappa);
            }
            sum += f64::from(s);
            grad[b * n + j] = -g * inv;
        }
    }
    sum / divisor as f64
}

#[cfg(test)]
mod tests {
    use burn::prelude::*;
    use rand::{RngExt, SeedableRng};
    use rand_pcg::Pcg64;

    use super::*;
    use crate::loss::{LossConfig, LossConvention, LossKind};
    use crate::reference::{AgentQuantiles, forward};
    use crate::trainer::train_device;

    /// ∂L/∂Z and the loss values equal burn's autodiff of [`crate::reference::forward`] to float
    /// rounding, for every loss, both mixers, every convention and TD kernel, with ties in
    /// the bootstrap's argmax, ended episodes and softmax entries below the floor.
    #[test]
    fn host_loss_matches_burn_autodiff() {
        let device = train_device();
        let mut rng = Pcg64::seed_from_u64(11);
        let mut case = 0usize;
        for kind in [LossKind::Dqn, LossKind::Cql, LossKind::QrDqn, LossKind::Cqr] {
            for mixer in [Mixer::Independent, Mixer::Vdn] {
                for (agents, rows, na) in [(1usize, 7usize, 5usize), (2, 16, 55), (3, 5, 3)] {
                    case += 1;
                    let n = if kind.is_distributional() {
                        1 + case % 8
                    } else {
                        1
                    };
                    let mut lc = LossConfig::new(kind, mixer);
                    lc.convention = LossConvention::ALL[case % 3];
                    lc.td_loss = TdLoss::ALL[case % 2];
                    lc.cql_weight = [1.0, 0.5, 4.0][case % 3];
                    lc.kappa = [1.0, 0.3][case % 2];
                    let loss = lc.init(n).unwrap();
                    let len = rows * n * na;
                    // Values on a coarse grid (ties) with a few far below the rest (floor).
                    let draw = |rng: &mut Pcg64| -> Vec<f32> {
                        (0..len)
                            .map(|_| {
                                let v = rng.random_range(-8..8) as f32 * 0.25;
                                if rng.random_bool(0.03) { v - 90.0 } else { v }
                            })
                            .collect()
                    };
                    let z: Vec<Vec<f32>> = (0..agents).map(|_| draw(&mut rng)).collect();
                    let z_next: Vec<Vec<f32>> = (0..agents).map(|_| draw(&mut rng)).collect();
                    let actions: Vec<Vec<i64>> = (0..agents)
                        .map(|_| (0..rows).map(|_| rng.random_range(0..na as i64)).collect())
                        .collect();
                    let reward: Vec<f32> = (0..rows).map(|_| rng.random_range(-3.0..1.0)).collect();
                    let done: Vec<f32> = (0..rows)
                        .map(|_| f32::from(u8::from(rng.random_bool(0.3))))
                        .collect();

                    let shape = [rows, n, na];
                    let leaves: Vec<Tensor<3>> = z
                        .iter()
                        .map(|z| {
                            Tensor::<3>::from_data(TensorData::new(z.clone(), shape), &device)
                                .require_grad()
                        })
                        .collect();
                    let quantiles = (0..agents)
                        .map(|i| AgentQuantiles {
                            z: leaves[i].clone(),
                            z_next: Tensor::from_data(
                                TensorData::new(z_next[i].clone(), shape),
                                &device,
                            ),
                            actions: Tensor::from_data(
                                TensorData::new(actions[i].clone(), [rows, 1]),
                                &device,
                            ),
                        })
                        .collect();
                    let parts = forward(
                        &loss,
                        quantiles,
                        Tensor::from_data(TensorData::new(reward.clone(), [rows]), &device),
                        Tensor::from_data(TensorData::new(done.clone(), [rows]), &device),
                    );
                    let want = parts.values();
                    let grads = parts.total.backward();

                    let input = HostLossInput {
                        z: z.iter().map(Vec::as_slice).collect(),
                        z_next: z_next.iter().map(Vec::as_slice).collect(),
                        actions: actions.iter().map(Vec::as_slice).collect(),
                        reward: &reward,
                        done: &done,
                        rows,
                        quantiles: n,
                        num_actions: na,
                    };
                    let mut dz = vec![Vec::new(); agents];
                    let got = loss.host_forward_backward(
                        &input,
                        &mut HostLossScratch::default(),
                        &mut dz,
                    );
                    let what = format!("{kind:?}/{mixer:?} {} {} N={n}", lc.convention, lc.td_loss);
                    let close = |a: f32, b: f32| (a - b).abs() <= 1e-5 * (1.0 + b.abs());
                    assert!(close(got.total, want.total), "{what}: {got:?} vs {want:?}");
                    assert!(close(got.td, want.td), "{what}: {got:?} vs {want:?}");
                    assert!(close(got.conservative, want.conservative), "{what}");
                    for (i, leaf) in leaves.iter().enumerate() {
                        let g: Vec<f32> = leaf
                            .grad(&grads)
                            .map(|g| g.into_data().try_into_vec::<f32>().unwrap())
                            .unwrap_or_else(|| vec![0.0; len]);
                        for (e, (h, r)) in dz[i].iter().zip(&g).enumerate() {
                            assert!(
                                (h - r).abs() <= 1e-6 + 1e-5 * r.abs(),
                                "{what}: agent {i} ∂Z[{e}] {h} vs {r}"
                            );
                        }
                    }
                }
            }
        }
    }
}
