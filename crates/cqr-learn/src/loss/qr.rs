//! The QR-DQN quantile Huber loss.

use serde::{Deserialize, Serialize};

use super::TdObjective;
use crate::error::{Error, Result};

/// Which quantile's τ weights the asymmetric term.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum TauWeighting {
    /// `|τ_j − 1{u < 0}|` with τ of the *predicted* quantile j (Dabney et al. 2018, the
    /// paper's eqs. `QRDQN_eq` and `quantile_loss`, design §4). Default.
    #[default]
    Predicted,
    /// τ of the *target* quantile j′: what the authors' code computes, because its τ vector
    /// broadcasts over the last (target) axis of the `(B, N, N)` TD-error tensor. Offered to
    /// reproduce their numbers; it does not estimate quantiles.
    Target,
}

/// How the quantile term reduces ρ_b,j,j′ over its three axes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum QuantileReduction {
    /// `mean_b (1/N²) Σ_j Σ_j′ ρ`: the paper's eq. `QRDQN_eq` as printed. Default.
    #[default]
    MeanBoth,
    /// `mean_b Σ_j mean_j′ ρ`: Dabney et al. and the authors' code, N times `MeanBoth`.
    SumMean,
}

/// Quantile regression loss with the Huber kernel, paper eqs. `QRDQN_eq` and
/// `quantile_loss`, design §4:
///
/// ```text
/// u_b,j,j′ = y_b,j′ − Z_j(o_b, a_b)
/// Huber_κ(u) = ½u²            if |u| ≤ κ
///            = κ(|u| − ½κ)    otherwise
/// ρ_b,j,j′ = |τ_j − 1{u_b,j,j′ < 0}| · Huber_κ(u_b,j,j′),   τ_j = (2j + 1) / (2N)
/// L = mean_b (1/N²) Σ_j Σ_j′ ρ_b,j,j′          QuantileReduction::MeanBoth (paper)
/// L = mean_b Σ_j mean_j′ ρ_b,j,j′              QuantileReduction::SumMean (Dabney, authors)
/// ```
///
/// Which one, and which τ, follows from the run's
/// [`LossConvention`](super::LossConvention). The paper's eq. `quantile_loss` has a stray
/// minus sign in front of ½u²; the loss above is the standard (non-negative) one. Dabney et
/// al. divide the Huber term by κ; with the default κ = 1 that is the same.
/// With [`TauWeighting::Target`], τ_j′ replaces τ_j (the authors' code).
///
/// # Shapes
/// - `pred`: `(B, N)`, Z_j(o, a) of the data action
/// - `target`: `(B, N′)`, y_j′ (detached); N′ = N here
/// - output: `(1)`
#[derive(Debug, Clone)]
pub struct QuantileHuberLoss {
    kappa: f64,
    weighting: TauWeighting,
    reduction: QuantileReduction,
    taus: Vec<f32>,
}

impl QuantileHuberLoss {
    /// A loss for `quantiles` quantiles at the midpoints τ_j = (2j + 1)/(2N).
    pub fn new(
        quantiles: usize,
        kappa: f64,
        weighting: TauWeighting,
        reduction: QuantileReduction,
    ) -> Result<Self> {
        if quantiles == 0 {
            return Err(Error::config("quantiles", 0, "an integer ≥ 1"));
        }
        if !(kappa.is_finite() && kappa > 0.0) {
            return Err(Error::config("kappa", kappa, "a finite number > 0"));
        }
        let taus = quantile_midpoints(quantiles);
        Ok(Self {
            kappa,
            weighting,
            reduction,
            taus,
        })
    }

    /// κ of the Huber kernel.
    pub fn kappa(&self) -> f64 {
        self.kappa
    }

    /// The τ weighting.
    pub fn weighting(&self) -> TauWeighting {
        self.weighting
    }

    /// Number of quantiles N.
    pub fn quantiles(&self) -> usize {
        self.taus.len()
    }

    /// The quantile fractions τ_j for `n` quantiles: the ones set up at construction when
    /// `n` is their number, else the midpoints for `n`.
    pub(crate) fn taus_for(&self, n: usize) -> std::borrow::Cow<'_, [f32]> {
        if n == self.taus.len() {
            std::borrow::Cow::Borrowed(&self.taus)
        } else {
            std::borrow::Cow::Owned(quantile_midpoints(n))
        }
    }

    /// The reduction over quantiles.
    pub fn reduction(&self) -> QuantileReduction {
        self.reduction
    }
}

impl TdObjective for QuantileHuberLoss {}

/// τ_j = (2j + 1)/(2N), j = 0..N.
pub fn quantile_midpoints(n: usize) -> Vec<f32> {
    (0..n)
        .map(|j| ((2 * j + 1) as f64 / (2 * n) as f64) as f32)
        .collect()
}
