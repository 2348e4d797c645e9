//! The CQR loss: the QR-DQN loss plus the quantile-wise conservative term.

use super::TdObjective;
use super::convention::LossConvention;
use super::qr::QuantileHuberLoss;

/// Conservative quantile regression, paper eq. `Ind_CQR_revised` and, with the
/// [VDN mixer](super::Mixer), eq. `CTDE_CQR`; design §4. With ρ and C_j as in
/// [`LossConvention`]:
///
/// ```text
/// paper:    L = (1/N²)·mean_b Σ_j Σ_j′ ρ_τj   + α · mean_b (1/N) Σ_j C_j      (default)
/// dabney:   L = ½·mean_b Σ_j mean_j′ ρ_τj     + α · mean_b (1/N) Σ_j C_j
/// authors:  L = ½·mean_b Σ_j mean_j′ ρ_τj′    + α · mean_b Σ_j C_j
/// C_j = log Σ_ã exp Z_j(o_b, ã) − Z_j(o_b, a_b)
/// ```
///
/// The quantile term is the [quantile Huber loss](QuantileHuberLoss) with the convention's
/// reduction and τ; the ½ (dabney, authors) is the authors' `0.5 * loss`, which the paper
/// does not print. `dabney`'s quantile part is N/2 times `paper`'s; `authors`' conservative
/// part α·N times the quantile mean.
///
/// # Shapes
/// As [`QuantileHuberLoss`]: `pred`, `target` `(B, N)`; the conservative term takes
/// `(B, N, A)`.
#[derive(Debug, Clone)]
pub struct CqrLoss {
    /// The TD (quantile regression) part.
    pub qr: QuantileHuberLoss,
    /// α, weight of the conservative term (1 in the paper).
    pub cql_weight: f64,
    /// The normalisation (its ½ and its sum or mean over j of the conservative term).
    pub convention: LossConvention,
}

impl TdObjective for CqrLoss {
    fn td_weight(&self) -> f64 {
        self.convention.cqr_td_weight()
    }
    fn conservative_scale(&self) -> f64 {
        self.convention.conservative_scale(self.qr.quantiles())
    }
    fn cql_weight(&self) -> f64 {
        self.cql_weight
    }
}
