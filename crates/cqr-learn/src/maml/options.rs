//! The named options of meta-training: how the meta-gradient is computed, where the outer
//! loss is taken, and how much data an epoch reads.

use std::fmt;
use std::str::FromStr;

use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};

/// How the meta-gradient is computed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum MetaGradMode {
    /// FOMAML: g ≈ ∇L_q(θ′), the Hessian terms dropped.
    FirstOrder,
    /// Second-order MAML with finite-difference Hessian-vector products, chained backwards
    /// through the inner steps. Costs 2 extra gradients per inner step.
    #[default]
    FdHvp,
}

impl MetaGradMode {
    /// The CLI / config name: `first-order` or `fd-hvp`.
    pub fn name(self) -> &'static str {
        match self {
            MetaGradMode::FirstOrder => "first-order",
            MetaGradMode::FdHvp => "fd-hvp",
        }
    }
}

impl fmt::Display for MetaGradMode {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for MetaGradMode {
    type Err = Error;
    fn from_str(s: &str) -> Result<Self> {
        match s.trim().to_ascii_lowercase().replace('_', "-").as_str() {
            "first-order" | "fomaml" => Ok(MetaGradMode::FirstOrder),
            "fd-hvp" => Ok(MetaGradMode::FdHvp),
            _ => Err(Error::UnknownName {
                what: "meta-gradient mode",
                got: s.to_string(),
                allowed: "first-order, fd-hvp".into(),
            }),
        }
    }
}

/// Where the outer (query) loss of a task is taken.
///
/// MAML (Finn et al., the paper's Algorithm 1) differentiates the query loss at the adapted
/// parameters θ′ = θ − η₁∇L_support(θ). The authors' code evaluates the query loss at θ
/// itself, so its meta-gradient is ∇_θ L_query(θ): the inner step then has no effect on the
/// update, and the meta-training is a multi-task initialisation rather than MAML.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum OuterLoss {
    /// L_query(θ′) at the adapted parameters: MAML (default).
    #[default]
    Adapted,
    /// L_query(θ) at the meta-parameters: the authors' code.
    Initial,
}

impl OuterLoss {
    /// The config name: `adapted` or `initial`.
    pub fn name(self) -> &'static str {
        match self {
            OuterLoss::Adapted => "adapted",
            OuterLoss::Initial => "initial",
        }
    }

    /// Whether this is the default, MAML's θ′ (such configs serialize as before the option
    /// existed, so their recorded settings and stage keys are unchanged).
    pub fn is_adapted(&self) -> bool {
        *self == OuterLoss::Adapted
    }
}

impl fmt::Display for OuterLoss {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for OuterLoss {
    type Err = Error;
    fn from_str(s: &str) -> Result<Self> {
        match s.trim().to_ascii_lowercase().as_str() {
            "adapted" => Ok(OuterLoss::Adapted),
            "initial" => Ok(OuterLoss::Initial),
            _ => Err(Error::UnknownName {
                what: "meta outer loss",
                got: s.to_string(),
                allowed: "adapted (at θ′, MAML), initial (at θ, the authors' code)".into(),
            }),
        }
    }
}

/// How much data one meta-epoch reads and how many outer steps it takes (design §4.1). With a
/// task's support set S (its rows in order, cut into minibatches of `learner.batch_size`) and
/// query set Q (minibatches of `query_batch_size`), L_S and L_Q the mean of the minibatch
/// losses:
///
/// | budget | inner steps on | query loss on | outer steps per epoch |
/// |---|---|---|---|
/// | `whole-set` | all of S (row order) | all of Q (row order) | 1 |
/// | `minibatch` | one random minibatch of S per step | one random minibatch of Q | 1 |
/// | `per-query-minibatch` | all of S (row order) | minibatch m of a shuffle of Q | one per m |
///
/// The minibatches of S and Q under `whole-set` follow the row order, so they draw nothing
/// from the run's RNG (which only samples the tasks); the partition only matters through the
/// last, short minibatch, which weighs as much as a full one (as the authors' dataloader loop
/// averages its batches).
///
/// `per-query-minibatch`: the epoch samples its U tasks, then shuffles each sampled task's
/// query set into minibatches with the run's RNG (task by task, in sampling order). With M the
/// largest number of query minibatches among them, it takes M outer steps; step m recomputes
/// every task's whole-support-set inner step at the current θ (Bellman targets from the
/// current θ, stop-gradient), takes task u's query minibatch m mod M_u, averages the task
/// meta-gradients and steps Adam. At 3,000 rows and B = 64 that is 47 steps per epoch.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum MetaBudget {
    /// Algorithm 1 with "the support set" and "the query set" read as sets (default).
    #[default]
    WholeSet,
    /// One support minibatch per inner step and one query minibatch per task, sampled
    /// without replacement within a minibatch: the reading before the budgets existed.
    Minibatch,
    /// One outer step per query minibatch (a MAML practitioner's budget).
    PerQueryMinibatch,
}

impl MetaBudget {
    /// All three, as in the table.
    pub const ALL: [MetaBudget; 3] = [
        MetaBudget::WholeSet,
        MetaBudget::Minibatch,
        MetaBudget::PerQueryMinibatch,
    ];

    /// The CLI / config name: `whole-set`, `minibatch` or `per-query-minibatch`.
    pub fn name(self) -> &'static str {
        match self {
            MetaBudget::WholeSet => "whole-set",
            MetaBudget::Minibatch => "minibatch",
            MetaBudget::PerQueryMinibatch => "per-query-minibatch",
        }
    }
}

impl fmt::Display for MetaBudget {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for MetaBudget {
    type Err = Error;
    fn from_str(s: &str) -> Result<Self> {
        let key = s.trim().to_ascii_lowercase().replace('_', "-");
        MetaBudget::ALL
            .into_iter()
            .find(|b| b.name() == key)
            .ok_or_else(|| Error::UnknownName {
                what: "meta budget",
                got: s.to_string(),
                allowed: "whole-set, minibatch, per-query-minibatch".into(),
            })
    }
}
