//! SPEC §2 metrics: return, normalized return, CVaR_α, AoI, power in dBm, violation rate,
//! and [`evaluate`], which runs a policy for n episodes of a task side by side.

use serde::{Deserialize, Serialize};

use crate::batch::BatchEnv;
use crate::config::EnvConfig;
use crate::error::{Error, Result};
use crate::policy::Policy;
use crate::task::Task;

/// The paper's plotted scale: normalized return = return / 1000.
pub const RETURN_SCALE: f64 = 1000.0;

/// CVaR_α of returns: the mean of the worst ⌈α·n⌉ of the n returns (ties broken by
/// value only, so which tied episode is taken does not matter). α must be in (0, 1].
pub fn cvar(returns: &[f64], alpha: f64) -> Result<f64> {
    if !(alpha > 0.0 && alpha <= 1.0) {
        return Err(Error::config(
            "alpha",
            alpha,
            "CVaR level must be in (0, 1]",
        ));
    }
    if returns.is_empty() {
        return Err(Error::Shape("CVaR of zero returns".into()));
    }
    let mut sorted = returns.to_vec();
    sorted.sort_by(f64::total_cmp);
    // The small slack keeps α·n = 15.000000000000002 from rounding up to 16.
    let k = ((alpha * sorted.len() as f64) - 1e-9).ceil().max(1.0) as usize;
    Ok(sorted[..k].iter().sum::<f64>() / k as f64)
}

/// Power in dBm of a power in W: 10·log10(p / 1 mW).
pub fn dbm(watts: f64) -> f64 {
    10.0 * (watts / 1e-3).log10()
}

/// Mean of a slice (0 for an empty one).
pub fn mean(v: &[f64]) -> f64 {
    if v.is_empty() {
        0.0
    } else {
        v.iter().sum::<f64>() / v.len() as f64
    }
}

/// Per-UAV part of an evaluation.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct UavMetrics {
    /// Mean transmit power per transmission of this UAV, dBm (`None` if it never transmitted).
    pub power_dbm: Option<f64>,
    /// Transmissions made.
    pub transmissions: u64,
    /// Share of this UAV's steps inside the risk region, %.
    pub violation_pct: f64,
    /// Penalties this UAV triggered.
    pub penalties: u64,
}

/// Metrics of one policy on one task over n episodes (SPEC §2).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EvalMetrics {
    /// Episodes run.
    pub episodes: usize,
    /// Σ_t r_t of every episode.
    pub returns: Vec<f64>,
    /// Mean return.
    pub mean_return: f64,
    /// Mean return / 1000.
    pub normalized_return: f64,
    /// The CVaR level α.
    pub cvar_alpha: f64,
    /// CVaR_α of the returns.
    pub cvar: f64,
    /// CVaR_α of the returns / 1000.
    pub normalized_cvar: f64,
    /// Mean AoI over devices, steps and episodes.
    pub aoi: f64,
    /// Mean transmit power per transmission over all UAVs, dBm (`None` if none).
    pub power_dbm: Option<f64>,
    /// Share of UAV-steps inside the risk region, %.
    pub violation_pct: f64,
    /// Per-UAV breakdown.
    pub per_uav: Vec<UavMetrics>,
}

/// Runs `policy` for `episodes` episodes of `task` side by side (one batched environment
/// per episode, episode k seeded from stream k of `seed`) and returns the SPEC §2 metrics.
pub fn evaluate(
    cfg: &EnvConfig,
    task: &Task,
    policy: &mut dyn Policy,
    episodes: usize,
    seed: u64,
    alpha: f64,
) -> Result<EvalMetrics> {
    if episodes == 0 {
        return Err(Error::config("episodes", 0, "must be ≥ 1"));
    }
    let mut batch = BatchEnv::replicate(cfg, task, episodes, seed)?;
    let agents = batch.num_agents();
    let mut actions = vec![0u32; episodes * agents];
    let mut returns = vec![0.0; episodes];
    let mut aoi_sum = 0.0;
    let mut power_sum = vec![0.0; agents];
    let mut tx = vec![0u64; agents];
    let mut viol = vec![0u64; agents];
    let mut pens = vec![0u64; agents];
    for _ in 0..cfg.episode_len {
        policy.act(batch.obs(), &mut actions);
        batch.step(&actions)?;
        for (r, x) in returns.iter_mut().zip(batch.rewards()) {
            *r += x;
        }
        aoi_sum += batch.aoi_mean().iter().sum::<f64>();
        for (j, &s) in batch.served().iter().enumerate() {
            let i = j % agents;
            if s >= 0 {
                power_sum[i] += batch.power_w()[j];
                tx[i] += 1;
            }
            viol[i] += batch.in_risk()[j] as u64;
            pens[i] += batch.penalty()[j] as u64;
        }
    }
    let steps = (episodes as u64) * cfg.episode_len as u64;
    let mean_return = mean(&returns);
    let c = cvar(&returns, alpha)?;
    let per_uav = (0..agents)
        .map(|i| UavMetrics {
            power_dbm: (tx[i] > 0).then(|| dbm(power_sum[i] / tx[i] as f64)),
            transmissions: tx[i],
            violation_pct: 100.0 * viol[i] as f64 / steps as f64,
            penalties: pens[i],
        })
        .collect();
    let tx_all: u64 = tx.iter().sum();
    Ok(EvalMetrics {
        episodes,
        mean_return,
        normalized_return: mean_return / RETURN_SCALE,
        cvar_alpha: alpha,
        cvar: c,
        normalized_cvar: c / RETURN_SCALE,
        aoi: aoi_sum / steps as f64,
        power_dbm: (tx_all > 0).then(|| dbm(power_sum.iter().sum::<f64>() / tx_all as f64)),
        violation_pct: 100.0 * viol.iter().sum::<u64>() as f64 / (steps * agents as u64) as f64,
        per_uav,
        returns,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cvar_hand_cases() {
        // n = 7, α = 0.15: ⌈1.05⌉ = 2 worst of {-5, -1, -3, -3, 0, 2, 9} → (-5 + -3)/2.
        assert_eq!(
            cvar(&[-5.0, -1.0, -3.0, -3.0, 0.0, 2.0, 9.0], 0.15).unwrap(),
            -4.0
        );
        // Ties: n = 20, α = 0.15 → 3 worst of a list with many equal values.
        let mut v = vec![-1.0; 10];
        v.extend([2.0; 10]);
        assert_eq!(cvar(&v, 0.15).unwrap(), -1.0);
        // 100 episodes at α = 0.15 average exactly the 15 worst.
        let v: Vec<f64> = (0..100).map(|k| k as f64).collect();
        assert_eq!(cvar(&v, 0.15).unwrap(), 7.0);
        assert_eq!(cvar(&[3.0], 0.15).unwrap(), 3.0);
        assert_eq!(cvar(&[1.0, 2.0], 1.0).unwrap(), 1.5);
        assert!(cvar(&[1.0], 0.0).is_err());
        assert!(cvar(&[], 0.5).is_err());
    }

    #[test]
    fn dbm_of_known_powers() {
        assert!((dbm(1e-3) - 0.0).abs() < 1e-12);
        assert!((dbm(1.0) - 30.0).abs() < 1e-12);
        assert!((dbm(9.3e-3) - 9.684_829_485_539_35).abs() < 1e-9);
    }
}
