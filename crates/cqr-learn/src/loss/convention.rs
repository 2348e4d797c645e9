//! How the quantile losses are normalised: the paper's formula, Dabney et al.'s, or the
//! authors' code (design §4). One named option, recorded in every run's config.

use std::fmt;
use std::str::FromStr;

use serde::{Deserialize, Serialize};

use super::qr::{QuantileReduction, TauWeighting};
use crate::error::{Error, Result};

/// The normalisation of the quantile losses (QR-DQN and CQR). With N quantiles,
/// ρ_b,j,j′ = |τ − 1{u < 0}|·Huber_κ(u_b,j,j′) and C_j = lse_ã Z_j(o, ã) − Z_j(o, a):
///
/// | convention | quantile term | τ of | CQR's weight on it | CQR's conservative term |
/// |---|---|---|---|---|
/// | `paper` | (1/N²)·mean_b Σ_j Σ_j′ ρ | predicted j | 1 | α·mean_b (1/N) Σ_j C_j |
/// | `dabney` | mean_b Σ_j mean_j′ ρ (N × paper's) | predicted j | ½ | α·mean_b (1/N) Σ_j C_j |
/// | `authors` | mean_b Σ_j mean_j′ ρ | target j′ | ½ | α·mean_b Σ_j C_j (α·N × paper's) |
///
/// So CQR's total quantile part under `dabney` is N/2 times the `paper` one. QR-DQN alone
/// takes the quantile term at weight 1 in every convention (the ½ is CQR's, paper eq.
/// `Ind_CQR_revised` has none, the authors' CQR has `0.5 * loss`). DQN and CQL (N = 1) do
/// not depend on the convention: they keep ½·DQN (eqs. `Ind_CQL_MARL`, `Ind_CQL_CTDE`).
///
/// The reported [`LossValues::td`](super::LossValues) is the quantile term as the convention
/// defines it and [`LossValues::conservative`](super::LossValues) the conservative term as
/// it defines it (for `authors`, summed over j), so that `total = weight·td + α·conservative`
/// in every convention.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum LossConvention {
    /// The paper's eqs. `QRDQN_eq`, `Ind_CQR_revised`, `CTDE_CQR` as printed (design §4's
    /// default).
    #[default]
    Paper,
    /// Dabney et al.'s QR-DQN normalisation with the ½ of an earlier reading of the paper: what
    /// this crate computed before the conventions existed.
    Dabney,
    /// The authors' code (`Eslam211/MA_Meta_ODRL`): τ broadcast over the target axis,
    /// ½·QR, conservative term summed over quantiles.
    Authors,
}

impl LossConvention {
    /// Every convention, in the order of the table.
    pub const ALL: [LossConvention; 3] = [
        LossConvention::Paper,
        LossConvention::Dabney,
        LossConvention::Authors,
    ];

    /// The config / CLI name: `paper`, `dabney` or `authors`.
    pub fn name(self) -> &'static str {
        match self {
            LossConvention::Paper => "paper",
            LossConvention::Dabney => "dabney",
            LossConvention::Authors => "authors",
        }
    }

    /// Which quantile's τ weights the asymmetric term.
    pub fn tau_weighting(self) -> TauWeighting {
        match self {
            LossConvention::Paper | LossConvention::Dabney => TauWeighting::Predicted,
            LossConvention::Authors => TauWeighting::Target,
        }
    }

    /// How the quantile term reduces the (B, N, N′) array ρ.
    pub fn reduction(self) -> QuantileReduction {
        match self {
            LossConvention::Paper => QuantileReduction::MeanBoth,
            LossConvention::Dabney | LossConvention::Authors => QuantileReduction::SumMean,
        }
    }

    /// CQR's weight on its quantile term: 1 (paper) or ½.
    pub fn cqr_td_weight(self) -> f64 {
        match self {
            LossConvention::Paper => 1.0,
            LossConvention::Dabney | LossConvention::Authors => 0.5,
        }
    }

    /// Factor on the quantile-averaged conservative term of a network with `quantiles`
    /// quantiles: N for `authors` (their sum over j), 1 otherwise.
    pub fn conservative_scale(self, quantiles: usize) -> f64 {
        match self {
            LossConvention::Authors => quantiles as f64,
            LossConvention::Paper | LossConvention::Dabney => 1.0,
        }
    }
}

impl fmt::Display for LossConvention {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for LossConvention {
    type Err = Error;
    fn from_str(s: &str) -> Result<Self> {
        let key = s.trim().to_ascii_lowercase();
        LossConvention::ALL
            .into_iter()
            .find(|c| c.name() == key)
            .ok_or_else(|| Error::UnknownName {
                what: "loss convention",
                got: s.to_string(),
                allowed: "paper, dabney, authors".into(),
            })
    }
}
