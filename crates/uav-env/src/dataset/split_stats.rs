//! Summary statistics of a split ([`SplitStats`]): what `mcqr-cli dataset info` prints.

use serde::{Deserialize, Serialize};

use crate::metrics::{RETURN_SCALE, cvar, dbm, mean};
use crate::transitions::Transitions;

/// Counts and return statistics of one split.
///
/// Returns are over the *complete* episodes inside the split (from a row after a `done`,
/// or the split's first row when it starts an episode, to the next `done`); rows before
/// the first and after the last episode boundary are counted in `partial_rows`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SplitStats {
    /// Number of transitions.
    pub rows: usize,
    /// Number of complete episodes.
    pub episodes: usize,
    /// Rows outside complete episodes.
    pub partial_rows: usize,
    /// Episode returns (complete episodes only).
    pub returns: Vec<f64>,
    /// Mean episode return (NaN without a complete episode).
    pub mean_return: f64,
    /// Standard deviation of the episode returns (population; NaN without episodes).
    pub std_return: f64,
    /// Smallest episode return.
    pub min_return: f64,
    /// Largest episode return.
    pub max_return: f64,
    /// CVaR 15 % of the episode returns (NaN without episodes).
    pub cvar15_return: f64,
    /// Mean per-step reward over all rows.
    pub mean_reward: f64,
    /// Share of UAV-steps inside the risk region, %.
    pub violation_pct: f64,
    /// Number of UAV-steps whose risk penalty fired.
    pub penalties: u64,
    /// Mean transmit power per transmission, dBm (None without transmissions).
    pub power_dbm: Option<f64>,
}

impl SplitStats {
    /// Statistics of `t`. `starts_episode`: the first row is the first step of an episode
    /// (true when the row before it, if any, ended an episode).
    pub fn of(t: &Transitions, starts_episode: bool) -> SplitStats {
        let mut returns = Vec::new();
        let mut acc = 0.0f64;
        let mut in_episode = starts_episode;
        let mut covered = 0usize;
        let mut len = 0usize;
        for (r, &d) in t.reward.iter().zip(&t.done) {
            acc += *r as f64;
            len += 1;
            if d != 0 {
                if in_episode {
                    returns.push(acc);
                    covered += len;
                }
                in_episode = true;
                acc = 0.0;
                len = 0;
            }
        }
        let n = returns.len();
        let nan = f64::NAN;
        let mean_return = if n > 0 { mean(&returns) } else { nan };
        let std_return = if n > 0 {
            (returns
                .iter()
                .map(|r| (r - mean_return) * (r - mean_return))
                .sum::<f64>()
                / n as f64)
                .sqrt()
        } else {
            nan
        };
        let agent_steps = t.in_risk.len().max(1) as f64;
        let sends: Vec<f64> = t
            .served
            .iter()
            .zip(&t.power_w)
            .filter(|(s, _)| **s >= 0)
            .map(|(_, p)| *p as f64)
            .collect();
        SplitStats {
            rows: t.len(),
            episodes: n,
            partial_rows: t.len() - covered,
            mean_return,
            std_return,
            min_return: returns.iter().copied().fold(nan, f64::min),
            max_return: returns.iter().copied().fold(nan, f64::max),
            cvar15_return: cvar(&returns, 0.15).unwrap_or(nan),
            mean_reward: mean(&t.reward.iter().map(|&r| r as f64).collect::<Vec<_>>()),
            violation_pct: 100.0 * t.in_risk.iter().filter(|&&b| b != 0).count() as f64
                / agent_steps,
            penalties: t.penalty.iter().filter(|&&b| b != 0).count() as u64,
            power_dbm: (!sends.is_empty()).then(|| dbm(mean(&sends))),
            returns,
        }
    }

    /// Mean return on the paper's plotted scale (/1000).
    pub fn normalized_mean_return(&self) -> f64 {
        self.mean_return / RETURN_SCALE
    }
}
