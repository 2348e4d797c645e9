//! The ten algorithms of the paper, by name.

use std::fmt;
use std::str::FromStr;

use serde::{Deserialize, Serialize};

use crate::error::Error;
use crate::loss::{LossKind, Mixer};

/// One of the paper's ten algorithms: {independent, CTDE} × {DQN, CQL, CQR} plus the four
/// MAML versions. Parses from and prints to the paper's names (`m-ctde-cqr`, …).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(try_from = "String", into = "String")]
pub enum Algorithm {
    /// Independent DQN (eq. `bellman_error`).
    IDqn,
    /// CTDE (VDN) DQN (eq. `Ind_DQN_CTDE`).
    CtdeDqn,
    /// Independent CQL (eq. `Ind_CQL_MARL`).
    ICql,
    /// CTDE CQL (eq. `Ind_CQL_CTDE`).
    CtdeCql,
    /// Independent CQR (eq. `Ind_CQR_revised`).
    ICqr,
    /// CTDE CQR (eq. `CTDE_CQR`).
    CtdeCqr,
    /// MAML over I-CQL.
    MICql,
    /// MAML over CTDE-CQL.
    MCtdeCql,
    /// MAML over I-CQR.
    MICqr,
    /// MAML over CTDE-CQR (the paper's M-CTDE-CQR).
    MCtdeCqr,
}

impl Algorithm {
    /// All ten, in the paper's order.
    pub const ALL: [Algorithm; 10] = [
        Algorithm::IDqn,
        Algorithm::CtdeDqn,
        Algorithm::ICql,
        Algorithm::CtdeCql,
        Algorithm::ICqr,
        Algorithm::CtdeCqr,
        Algorithm::MICql,
        Algorithm::MCtdeCql,
        Algorithm::MICqr,
        Algorithm::MCtdeCqr,
    ];

    /// The paper's name, lower case: `i-dqn`, …, `m-ctde-cqr` (the list of labels the
    /// config and the scoring of outside policies read too; [`Algorithm::ALL`] is in its order).
    pub fn name(self) -> &'static str {
        uav_env::LEARNERS[self as usize]
    }

    /// Its label in tables, rows and reports, as the paper writes it: `I-DQN`, …,
    /// `M-CTDE-CQR` (its [`Algorithm::name`] upper case).
    pub const fn label(self) -> &'static str {
        match self {
            Algorithm::IDqn => "I-DQN",
            Algorithm::CtdeDqn => "CTDE-DQN",
            Algorithm::ICql => "I-CQL",
            Algorithm::CtdeCql => "CTDE-CQL",
            Algorithm::ICqr => "I-CQR",
            Algorithm::CtdeCqr => "CTDE-CQR",
            Algorithm::MICql => "M-I-CQL",
            Algorithm::MCtdeCql => "M-CTDE-CQL",
            Algorithm::MICqr => "M-I-CQR",
            Algorithm::MCtdeCqr => "M-CTDE-CQR",
        }
    }

    /// The algorithm whose [`Algorithm::label`] is `label`, or the one a row label of it
    /// names with its acting rule after a space (`M-CTDE-CQR (CVaR 0.15)`); `None` for a
    /// baseline (`RW`, `DET`) or an outside policy's label.
    pub fn of_label(label: &str) -> Option<Algorithm> {
        let base = label.split(" (").next().unwrap_or(label);
        Algorithm::ALL.into_iter().find(|a| a.label() == base)
    }

    /// The offline loss it minimises (the meta versions minimise the same loss through MAML).
    pub fn loss_kind(self) -> LossKind {
        match self {
            Algorithm::IDqn | Algorithm::CtdeDqn => LossKind::Dqn,
            Algorithm::ICql | Algorithm::CtdeCql | Algorithm::MICql | Algorithm::MCtdeCql => {
                LossKind::Cql
            }
            Algorithm::ICqr | Algorithm::CtdeCqr | Algorithm::MICqr | Algorithm::MCtdeCqr => {
                LossKind::Cqr
            }
        }
    }

    /// How per-agent values are combined: independent learners or the VDN sum.
    pub fn mixer(self) -> Mixer {
        match self {
            Algorithm::IDqn
            | Algorithm::ICql
            | Algorithm::ICqr
            | Algorithm::MICql
            | Algorithm::MICqr => Mixer::Independent,
            _ => Mixer::Vdn,
        }
    }

    /// True for the four MAML algorithms.
    pub fn is_meta(self) -> bool {
        matches!(
            self,
            Algorithm::MICql | Algorithm::MCtdeCql | Algorithm::MICqr | Algorithm::MCtdeCqr
        )
    }

    /// The plain algorithm a meta algorithm fine-tunes with at meta-test (itself if not meta).
    pub fn base(self) -> Algorithm {
        match self {
            Algorithm::MICql => Algorithm::ICql,
            Algorithm::MCtdeCql => Algorithm::CtdeCql,
            Algorithm::MICqr => Algorithm::ICqr,
            Algorithm::MCtdeCqr => Algorithm::CtdeCqr,
            other => other,
        }
    }

    /// Number of quantiles of its network: 8 for the CQR family, 1 otherwise (design §4).
    pub fn default_quantiles(self) -> usize {
        if self.loss_kind().is_distributional() {
            8
        } else {
            1
        }
    }

    fn allowed() -> String {
        Algorithm::ALL
            .iter()
            .map(|a| a.name())
            .collect::<Vec<_>>()
            .join(", ")
    }
}

impl fmt::Display for Algorithm {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for Algorithm {
    type Err = Error;

    /// Case-insensitive; `_` is accepted for `-`.
    fn from_str(s: &str) -> Result<Self, Error> {
        let norm = s.trim().to_ascii_lowercase().replace('_', "-");
        Algorithm::ALL
            .into_iter()
            .find(|a| a.name() == norm)
            .ok_or_else(|| Error::UnknownName {
                what: "algorithm",
                got: s.to_string(),
                allowed: Algorithm::allowed(),
            })
    }
}

impl TryFrom<String> for Algorithm {
    type Error = Error;
    fn try_from(s: String) -> Result<Self, Error> {
        s.parse()
    }
}

impl From<Algorithm> for String {
    fn from(a: Algorithm) -> String {
        a.name().to_string()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_are_the_papers_in_order() {
        let names: Vec<_> = Algorithm::ALL.iter().map(|a| a.name()).collect();
        assert_eq!(
            names,
            [
                "i-dqn",
                "ctde-dqn",
                "i-cql",
                "ctde-cql",
                "i-cqr",
                "ctde-cqr",
                "m-i-cql",
                "m-ctde-cql",
                "m-i-cqr",
                "m-ctde-cqr"
            ]
        );
        assert_eq!(uav_env::LEARNERS.len(), Algorithm::ALL.len());
        for a in Algorithm::ALL {
            assert_eq!(a.label(), a.name().to_ascii_uppercase());
        }
    }

    #[test]
    fn names_round_trip() {
        for a in Algorithm::ALL {
            assert_eq!(a.to_string().parse::<Algorithm>().unwrap(), a);
            let json = serde_json::to_string(&a).unwrap();
            assert_eq!(json, format!("\"{}\"", a.name()));
            assert_eq!(serde_json::from_str::<Algorithm>(&json).unwrap(), a);
        }
        assert_eq!(
            "M_CTDE_CQR".parse::<Algorithm>().unwrap(),
            Algorithm::MCtdeCqr
        );
        let names: std::collections::HashSet<_> = Algorithm::ALL.iter().map(|a| a.name()).collect();
        assert_eq!(names.len(), 10);
    }

    #[test]
    fn unknown_name_lists_the_allowed_ones() {
        let err = "ctde-qr".parse::<Algorithm>().unwrap_err().to_string();
        assert!(
            err.contains("ctde-qr") && err.contains("m-ctde-cqr") && err.contains("i-dqn"),
            "{err}"
        );
    }

    #[test]
    fn properties() {
        assert_eq!(Algorithm::MCtdeCqr.base(), Algorithm::CtdeCqr);
        assert!(Algorithm::MICql.is_meta() && !Algorithm::ICql.is_meta());
        for a in Algorithm::ALL {
            assert_eq!(Algorithm::of_label(a.label()), Some(a));
            assert_eq!(
                Algorithm::of_label(&format!("{} (CVaR 0.15)", a.label())),
                Some(a)
            );
        }
        for other in ["RW", "DET", "M-", "m-ctde-cqr", "M-CTDE-CQRX", ""] {
            assert_eq!(Algorithm::of_label(other), None, "{other}");
        }
        assert_eq!(Algorithm::CtdeDqn.mixer(), Mixer::Vdn);
        assert_eq!(Algorithm::MICqr.mixer(), Mixer::Independent);
        assert_eq!(Algorithm::ICqr.default_quantiles(), 8);
        assert_eq!(Algorithm::CtdeCql.default_quantiles(), 1);
    }
}
