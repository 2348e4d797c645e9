//! The DQN temporal-difference loss and the greedy bootstrap value it (and QR-DQN) uses.

use std::fmt;
use std::str::FromStr;

use serde::{Deserialize, Serialize};

use super::TdObjective;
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
}

impl TdObjective for DqnLoss {}
