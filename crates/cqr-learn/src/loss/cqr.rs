//! The CQR loss: half the QR-DQN loss plus the quantile-wise conservative term.

use burn::prelude::*;

use super::TdObjective;
use super::qr::QuantileHuberLoss;

/// Conservative quantile regression, paper eq. (10) `Ind_CQR_revised` (the SPEC cites it as
/// eq. 9) and, with the [VDN mixer](super::Mixer), eq. (11) `CTDE_CQR`; exactly SPEC §4:
///
/// ```text
/// L = ½ · L_QR + α · mean_b (1/N) Σ_j [ log Σ_ã exp Z_j(o_b, ã) − Z_j(o_b, a_b) ]
/// ```
///
/// with `L_QR` the [quantile Huber loss](QuantileHuberLoss). The ½ is the authors'
/// (`0.5 * loss`) and the SPEC's; the paper's eq. (10) has none. The conservative term
/// averages over quantiles (paper, SPEC); the authors' code sums over them (α·N).
///
/// # Shapes
/// As [`QuantileHuberLoss`]: `pred`, `target` `(B, N)`; the conservative term takes
/// `(B, N, A)`.
#[derive(Debug, Clone)]
pub struct CqrLoss {
    /// The TD (quantile regression) part.
    pub qr: QuantileHuberLoss,
    /// α, weight of the conservative term (1 in the paper).
    pub alpha: f64,
}

impl TdObjective for CqrLoss {
    fn td(&self, pred: Tensor<2>, target: Tensor<2>) -> Tensor<1> {
        self.qr.forward(pred, target)
    }
    fn td_weight(&self) -> f64 {
        0.5
    }
    fn alpha(&self) -> f64 {
        self.alpha
    }
}
