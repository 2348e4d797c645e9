//! The offline loss of a learner: its kind and settings, composed of a TD part and the
//! conservative term (computed on the host, `loss/host.rs`; as burn expressions in
//! [`crate::reference`]).

use serde::{Deserialize, Serialize};

use super::convention::LossConvention;
use super::cql::CqlLoss;
use super::cqr::CqrLoss;
use super::dqn::{DqnLoss, TdLoss};
use super::objective::TdObjective;
use super::qr::{QuantileHuberLoss, TauWeighting};
use super::vdn::Mixer;
use crate::error::{Error, Result};

/// Which offline loss.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum LossKind {
    /// [`DqnLoss`].
    Dqn,
    /// [`CqlLoss`].
    Cql,
    /// QR-DQN: [`QuantileHuberLoss`] alone (not one of the paper's ten algorithms, but
    /// the building block of CQR).
    QrDqn,
    /// [`CqrLoss`].
    Cqr,
}

impl LossKind {
    /// True for the quantile losses (QR-DQN, CQR).
    pub fn is_distributional(self) -> bool {
        matches!(self, LossKind::QrDqn | LossKind::Cqr)
    }
}

/// Settings of an offline loss. Defaults are design §4's: γ = 0.99, α = 1, κ = 1, the
/// `paper` convention (τ of the predicted quantile), squared TD error.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LossConfig {
    /// Which loss.
    pub kind: LossKind,
    /// Independent or VDN.
    pub mixer: Mixer,
    /// Discount γ ∈ [0, 1].
    pub gamma: f64,
    /// Conservative weight α ≥ 0 (ignored by DQN and QR-DQN); `alpha` in files.
    #[serde(rename = "alpha")]
    pub cql_weight: f64,
    /// Huber threshold κ > 0 (quantile losses only).
    pub kappa: f64,
    /// Normalisation of the quantile losses (QR-DQN, CQR), and with it their τ weighting;
    /// DQN and CQL ignore it. Absent from older configs: `paper`.
    #[serde(default)]
    pub convention: LossConvention,
    /// Kernel of the DQN / CQL TD error; the quantile losses ignore it. Absent from older
    /// configs: `squared`.
    #[serde(default)]
    pub td_loss: TdLoss,
}

/// The loss settings a configuration chooses; the rest of a [`LossConfig`] (kind, mixer,
/// γ, κ) follows from the algorithm. The experiment's learner settings, an evaluation's
/// fine-tune and the profiles carry them as this one value.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LossSettings {
    /// Normalisation of the quantile losses.
    pub convention: LossConvention,
    /// Conservative weight α ≥ 0.
    pub cql_weight: f64,
    /// Kernel of the DQN / CQL TD error.
    pub td_loss: TdLoss,
}

impl Default for LossSettings {
    /// The paper's: the `paper` convention, α = 1, squared TD error.
    fn default() -> Self {
        Self {
            convention: LossConvention::Paper,
            cql_weight: 1.0,
            td_loss: TdLoss::Squared,
        }
    }
}

impl LossSettings {
    /// These settings with those the `kind` of loss does not read put at their defaults
    /// (DQN reads neither α nor the convention, CQL not the convention, QR-DQN neither α nor
    /// the TD loss, CQR not the TD loss), so that two configurations that differ only in a
    /// setting a loss ignores give it the same config.
    pub fn for_kind(self, kind: LossKind) -> Self {
        let d = Self::default();
        let (convention, cql_weight, td_loss) = match kind {
            LossKind::Dqn => (d.convention, d.cql_weight, self.td_loss),
            LossKind::Cql => (d.convention, self.cql_weight, self.td_loss),
            LossKind::QrDqn => (self.convention, d.cql_weight, d.td_loss),
            LossKind::Cqr => (self.convention, self.cql_weight, d.td_loss),
        };
        Self {
            convention,
            cql_weight,
            td_loss,
        }
    }
}

impl LossConfig {
    /// design §4 defaults for `kind` under `mixer`.
    pub fn new(kind: LossKind, mixer: Mixer) -> Self {
        Self {
            kind,
            mixer,
            gamma: 0.99,
            cql_weight: 1.0,
            kappa: 1.0,
            convention: LossConvention::Paper,
            td_loss: TdLoss::Squared,
        }
    }

    /// Its [`LossSettings`].
    pub fn settings(&self) -> LossSettings {
        LossSettings {
            convention: self.convention,
            cql_weight: self.cql_weight,
            td_loss: self.td_loss,
        }
    }

    /// Sets its [`LossSettings`].
    pub fn set_settings(&mut self, s: LossSettings) {
        self.convention = s.convention;
        self.cql_weight = s.cql_weight;
        self.td_loss = s.td_loss;
    }

    /// The τ weighting of the quantile loss, as the convention fixes it.
    pub fn tau_weighting(&self) -> TauWeighting {
        self.convention.tau_weighting()
    }

    /// Checks the ranges, and that the network's quantile count fits the loss.
    pub fn validate(&self, quantiles: usize) -> Result<()> {
        if !(0.0..=1.0).contains(&self.gamma) {
            return Err(Error::config("gamma", self.gamma, "a number in [0, 1]"));
        }
        if !(self.cql_weight.is_finite() && self.cql_weight >= 0.0) {
            return Err(Error::config(
                "alpha",
                self.cql_weight,
                "a finite number ≥ 0",
            ));
        }
        if !(self.kappa.is_finite() && self.kappa > 0.0) {
            return Err(Error::config("kappa", self.kappa, "a finite number > 0"));
        }
        match (self.kind.is_distributional(), quantiles) {
            (false, 1) | (true, 1..) => Ok(()),
            (false, q) => Err(Error::config(
                "quantiles",
                q,
                format!("1 for the {:?} loss (it is not distributional)", self.kind),
            )),
            (true, q) => Err(Error::config("quantiles", q, "an integer ≥ 1")),
        }
    }

    /// The loss for networks with `quantiles` quantiles.
    pub fn init(&self, quantiles: usize) -> Result<OfflineLoss> {
        self.validate(quantiles)?;
        let qr = || {
            QuantileHuberLoss::new(
                quantiles,
                self.kappa,
                self.convention.tau_weighting(),
                self.convention.reduction(),
            )
        };
        let dqn = DqnLoss::new(self.td_loss);
        let objective = match self.kind {
            LossKind::Dqn => Objective::Dqn(dqn),
            LossKind::Cql => Objective::Cql(CqlLoss {
                dqn,
                cql_weight: self.cql_weight,
            }),
            LossKind::QrDqn => Objective::Qr(qr()?),
            LossKind::Cqr => Objective::Cqr(CqrLoss {
                qr: qr()?,
                cql_weight: self.cql_weight,
                convention: self.convention,
            }),
        };
        Ok(OfflineLoss {
            config: self.clone(),
            objective,
        })
    }
}

#[derive(Debug, Clone)]
pub(crate) enum Objective {
    Dqn(DqnLoss),
    Cql(CqlLoss),
    Qr(QuantileHuberLoss),
    Cqr(CqrLoss),
}

impl Objective {
    pub(crate) fn as_dyn(&self) -> &dyn TdObjective {
        match self {
            Objective::Dqn(l) => l,
            Objective::Cql(l) => l,
            Objective::Qr(l) => l,
            Objective::Cqr(l) => l,
        }
    }
}

/// The parts of a loss as numbers: its total, and its TD and conservative parts unweighted
/// (summed over groups and agents, as [`crate::reference::LossParts`]).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct LossValues {
    /// Total loss.
    pub total: f32,
    /// TD / quantile part (unweighted).
    pub td: f32,
    /// Conservative part (unweighted).
    pub conservative: f32,
}

/// A configured offline loss. Built by [`LossConfig::init`].
#[derive(Debug, Clone)]
pub struct OfflineLoss {
    pub(super) config: LossConfig,
    pub(crate) objective: Objective,
}

impl OfflineLoss {
    /// Its config.
    pub fn config(&self) -> &LossConfig {
        &self.config
    }
}
