//! Value decomposition (VDN): how per-agent values enter the TD loss.

use serde::{Deserialize, Serialize};

/// How the per-agent values of the data actions and the per-agent bootstrap values are
/// combined before the TD loss. Composes with every [`TdObjective`](super::TdObjective): the
/// losses never know which mixer they run under.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Mixer {
    /// Independent learners: one TD loss per agent on its own values, L = Σ_i L^i (the agents'
    /// parameters are disjoint, so each agent's gradient is that of its own loss).
    #[default]
    Independent,
    /// VDN, paper eq. `value_dec_eq`: one TD loss on the sums over agents,
    ///
    /// ```text
    /// Z_tot,j(s, a)  = Σ_i Z^i_j(o^i, a^i)
    /// Ẑ_tot,j′(s′)  = Σ_i Ẑ^i_j′(o′^i, a*^i),   a*^i greedy for agent i alone
    /// ```
    ///
    /// (eqs. `Ind_DQN_CTDE`, `Ind_CQL_CTDE`, `CTDE_CQR`); the conservative term stays per agent and is summed.
    Vdn,
}

impl Mixer {
    /// The paper's name prefix: `i` or `ctde`.
    pub fn name(self) -> &'static str {
        match self {
            Mixer::Independent => "i",
            Mixer::Vdn => "ctde",
        }
    }
}
