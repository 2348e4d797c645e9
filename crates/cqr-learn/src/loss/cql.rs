//! The CQL loss: DQN plus the conservative term.

use super::TdObjective;
use super::dqn::DqnLoss;

/// Conservative Q-learning, paper eq. `Ind_CQL_MARL` (eq. `Ind_CQL_CTDE` with the
/// [VDN mixer](super::Mixer)), design §4:
///
/// ```text
/// L = ½ · mean_b (y_b − Q(o_b, a_b))² + α · mean_b [ log Σ_ã exp Q(o_b, ã) − Q(o_b, a_b) ]
/// ```
///
/// with, under [`TdLoss::Huber`](super::TdLoss), mean_b Huber_1(y_b − Q(o_b, a_b)) as the
/// first term (½u² near 0, so the two agree there). The
/// [`LossConvention`](super::LossConvention) does not apply (N = 1).
///
/// The first term is [`DqnLoss`] (which already carries the ½), the second the
/// [conservative term](super::conservative) with N = 1. The composition
/// itself happens in [`OfflineLoss`](super::OfflineLoss): this type only says "TD part of DQN
/// at weight 1, conservative term at weight α".
///
/// # Shapes
/// As [`DqnLoss`]: `pred`, `target` `(B, 1)`; the conservative term takes `(B, 1, A)`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CqlLoss {
    /// The TD part.
    pub dqn: DqnLoss,
    /// α, weight of the conservative term (1 in the paper).
    pub cql_weight: f64,
}

impl TdObjective for CqlLoss {
    fn cql_weight(&self) -> f64 {
        self.cql_weight
    }
}
