//! The offline loss of a learner: its kind and settings, and the composed loss over every
//! agent's network outputs on one batch.

use burn::prelude::*;
use serde::{Deserialize, Serialize};

use super::convention::LossConvention;
use super::cql::CqlLoss;
use super::cqr::CqrLoss;
use super::dqn::{DqnLoss, TdLoss};
use super::objective::TdObjective;
use super::qr::{QuantileHuberLoss, TauWeighting};
use super::vdn::Mixer;
use super::{conservative, dqn};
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
    pub(super) fn as_dyn(&self) -> &dyn TdObjective {
        match self {
            Objective::Dqn(l) => l,
            Objective::Cql(l) => l,
            Objective::Qr(l) => l,
            Objective::Cqr(l) => l,
        }
    }
}

/// One agent's share of a batch, as every loss consumes it.
#[derive(Debug, Clone)]
pub struct AgentQuantiles {
    /// Online network at o, tracked for gradients. `(B, N, A)`.
    pub z: Tensor<3>,
    /// Target network at o′ (no gradient needed; it is detached). `(B, N, A)`.
    pub z_next: Tensor<3>,
    /// Data actions. `(B, 1)`.
    pub actions: Tensor<2, Int>,
}

/// The parts of a loss, as tensors (the total is what gets differentiated).
#[derive(Debug, Clone)]
pub struct LossParts {
    /// `td_weight · td + α · conservative`. `(1)`.
    pub total: Tensor<1>,
    /// TD part, unweighted, summed over groups (one per agent when independent). `(1)`.
    pub td: Tensor<1>,
    /// Conservative term, unweighted, summed over agents (0 for DQN and QR-DQN); for the
    /// `authors` convention summed over quantiles too. `(1)`.
    pub conservative: Tensor<1>,
}

impl LossParts {
    /// Reads the parts back as numbers (what training logs).
    pub fn values(&self) -> LossValues {
        let read = |t: &Tensor<1>| t.clone().into_scalar::<f32>();
        LossValues {
            total: read(&self.total),
            td: read(&self.td),
            conservative: read(&self.conservative),
        }
    }
}

/// The parts of a loss as numbers; see [`LossParts`].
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
    pub(super) objective: Objective,
}

impl OfflineLoss {
    /// Its config.
    pub fn config(&self) -> &LossConfig {
        &self.config
    }

    /// The loss on one batch:
    ///
    /// ```text
    /// pred^i = Z^i(o^i, a^i),  next^i = Ẑ^i(o′^i, a*^i)         per agent, (B, N)
    /// groups = mixer(pred, next)                                 I groups, or 1 VDN sum
    /// y_g    = r + γ (1 − d) next_g                              detached
    /// L      = td_weight · Σ_g td(pred_g, y_g) + α · s · Σ_i C^i
    /// ```
    ///
    /// with td, td_weight and s (1, or N for `authors`) from the loss kind and its
    /// [`LossConvention`], see [`CqrLoss`].
    ///
    /// # Shapes
    /// - `agents[i]`: see [`AgentQuantiles`]; all with the same B and N
    /// - `reward`, `done`: `(B)`, done as 0./1.
    pub fn forward(
        &self,
        agents: Vec<AgentQuantiles>,
        reward: Tensor<1>,
        done: Tensor<1>,
    ) -> LossParts {
        let obj = self.objective.as_dyn();
        let device = reward.device();
        let mut preds = Vec::with_capacity(agents.len());
        let mut nexts = Vec::with_capacity(agents.len());
        let mut conservative: Option<Tensor<1>> = None;
        for a in agents {
            // One gather of the data action's quantiles, shared by both terms.
            let [b, n, _] = a.z.dims();
            let z_a =
                a.z.clone()
                    .gather(2, conservative::action_index(a.actions, b, n)); // (B, N, 1)
            if obj.cql_weight() > 0.0 {
                let mut c = conservative::conservative_from(a.z, z_a.clone());
                let scale = obj.conservative_scale();
                if scale != 1.0 {
                    c = c.mul_scalar(scale);
                }
                conservative = Some(match conservative {
                    Some(acc) => acc.add(c),
                    None => c,
                });
            }
            preds.push(z_a.reshape([b, n]));
            nexts.push(dqn::greedy_next(a.z_next));
        }
        let mut td: Option<Tensor<1>> = None;
        for (pred, next) in self.config.mixer.mix(preds, nexts) {
            let y = dqn::bellman_target(reward.clone(), done.clone(), next, self.config.gamma);
            let l = obj.td(pred, y);
            td = Some(match td {
                Some(acc) => acc.add(l),
                None => l,
            });
        }
        let td = td.expect("at least one agent");
        let mut total = td.clone().mul_scalar(obj.td_weight());
        let conservative = match conservative {
            Some(c) => {
                total = total.add(c.clone().mul_scalar(obj.cql_weight()));
                c
            }
            None => Tensor::zeros([1], &device),
        };
        LossParts {
            total,
            td,
            conservative,
        }
    }
}
