//! The DQN temporal-difference loss and the greedy bootstrap value it (and QR-DQN) uses.

use std::fmt;
use std::str::FromStr;

use burn::prelude::*;
use serde::{Deserialize, Serialize};

use super::TdObjective;
use super::conservative::action_index;
use crate::error::{Error, Result};

/// The kernel of the DQN / CQL TD error u = y − Q(o, a). Quantile losses have their own
/// (κ-Huber inside ρ) and ignore it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum TdLoss {
    /// ½u²: the paper and the authors' code (`0.5 * F.mse_loss`). Default.
    #[default]
    Squared,
    /// Huber with κ = 1: ½u² for |u| ≤ 1, |u| − ½ otherwise — PyTorch's `smooth_l1_loss`
    /// (β = 1), d3rlpy's and the usual DQN's. The ½ of the squared branch is the same ½ as
    /// [`TdLoss::Squared`]'s, so both agree (value and gradient) for |u| ≤ 1; beyond, the
    /// gradient is ±1 instead of u.
    Huber,
}

impl TdLoss {
    /// Both, in declaration order.
    pub const ALL: [TdLoss; 2] = [TdLoss::Squared, TdLoss::Huber];

    /// The config / CLI name: `squared` or `huber`.
    pub fn name(self) -> &'static str {
        match self {
            TdLoss::Squared => "squared",
            TdLoss::Huber => "huber",
        }
    }
}

impl fmt::Display for TdLoss {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for TdLoss {
    type Err = Error;
    fn from_str(s: &str) -> Result<Self> {
        let key = s.trim().to_ascii_lowercase();
        TdLoss::ALL
            .into_iter()
            .find(|c| c.name() == key)
            .ok_or_else(|| Error::UnknownName {
                what: "TD loss",
                got: s.to_string(),
                allowed: "squared, huber".into(),
            })
    }
}

/// DQN loss, paper eq. `bellman_error` (eq. `Ind_DQN_CTDE` for CTDE through the
/// [VDN mixer](super::Mixer)), with the ½ of design §4:
///
/// ```text
/// y_b = r_b + γ (1 − d_b) max_a′ Q̂(o′_b, a′)        (target network, no gradient)
/// u_b = y_b − Q(o_b, a_b)
/// L   = ½ · mean_b u_b²                             TdLoss::Squared (default)
/// L   = mean_b Huber_1(u_b),  Huber_1(u) = ½u² if |u| ≤ 1, |u| − ½ otherwise   TdLoss::Huber
/// ```
///
/// The ½ is the authors' (`0.5 * F.mse_loss`); the paper writes it in front of L_DQN inside
/// the CQL loss, eq. `Ind_CQL_MARL`. It halves the gradient, no more.
///
/// # Shapes
/// - `pred`: `(B, 1)`, Q(o, a) of the data action
/// - `target`: `(B, 1)`, y (already detached)
/// - output: `(1)`
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct DqnLoss {
    /// The kernel of the TD error.
    pub td_loss: TdLoss,
}

impl DqnLoss {
    /// The loss with kernel `td_loss`.
    pub fn new(td_loss: TdLoss) -> Self {
        Self { td_loss }
    }

    /// ½ · mean (y − Q)², or mean Huber_1(y − Q).
    pub fn forward(&self, pred: Tensor<2>, target: Tensor<2>) -> Tensor<1> {
        let u = target.sub(pred);
        match self.td_loss {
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
}

impl TdObjective for DqnLoss {
    fn td(&self, pred: Tensor<2>, target: Tensor<2>) -> Tensor<1> {
        self.forward(pred, target)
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
