//! The DQN temporal-difference loss and the greedy bootstrap value it (and QR-DQN) uses.

use burn::prelude::*;

use super::TdObjective;
use super::conservative::action_index;

/// DQN loss, paper eq. (1) `bellman_error` (eq. (4) `Ind_DQN_CTDE` for CTDE through the
/// [VDN mixer](super::Mixer)), with the ½ of SPEC §4:
///
/// ```text
/// y_b = r_b + γ (1 − d_b) max_a′ Q̂(o′_b, a′)        (target network, no gradient)
/// L   = ½ · mean_b (y_b − Q(o_b, a_b))²
/// ```
///
/// The ½ is the authors' (`0.5 * F.mse_loss`); the paper writes it in front of L_DQN inside
/// the CQL loss, eq. (2). It halves the gradient, no more.
///
/// # Shapes
/// - `pred`: `(B, 1)`, Q(o, a) of the data action
/// - `target`: `(B, 1)`, y (already detached)
/// - output: `(1)`
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct DqnLoss;

impl DqnLoss {
    /// ½ · mean (y − Q)².
    pub fn forward(&self, pred: Tensor<2>, target: Tensor<2>) -> Tensor<1> {
        target.sub(pred).square().mean().mul_scalar(0.5)
    }
}

impl TdObjective for DqnLoss {
    fn td(&self, pred: Tensor<2>, target: Tensor<2>) -> Tensor<1> {
        self.forward(pred, target)
    }
    fn td_weight(&self) -> f64 {
        1.0
    }
    fn alpha(&self) -> f64 {
        0.0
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
