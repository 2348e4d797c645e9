//! Aggregation of per-task metrics into the SPEC §2 table: mean and 95% confidence
//! interval (Student's t) over test tasks and seeds.
//!
//! Self-contained (std + serde only) so the integration tests can include it by path.

use serde::{Deserialize, Serialize};

/// Two-sided 97.5% quantiles of Student's t for 1..=30 degrees of freedom.
const T975: [f64; 30] = [
    12.706, 4.303, 3.182, 2.776, 2.571, 2.447, 2.365, 2.306, 2.262, 2.228, 2.201, 2.179, 2.160,
    2.145, 2.131, 2.120, 2.110, 2.101, 2.093, 2.086, 2.080, 2.074, 2.069, 2.064, 2.060, 2.056,
    2.052, 2.048, 2.045, 2.042,
];

/// The 97.5% quantile of Student's t with `df` degrees of freedom (df ≥ 1): the table for
/// df ≤ 30, then a few anchor values, then the normal 1.96.
pub fn t_crit_95(df: usize) -> f64 {
    match df {
        0 => f64::NAN,
        1..=30 => T975[df - 1],
        31..=40 => 2.021,
        41..=60 => 2.000,
        61..=120 => 1.980,
        _ => 1.960,
    }
}

/// Mean, sample standard deviation, and 95% CI half-width of a sample.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Summary {
    /// Number of values.
    pub n: usize,
    /// Sample mean (NaN for n = 0).
    pub mean: f64,
    /// Sample standard deviation, n − 1 denominator (0 for n = 1).
    pub std: f64,
    /// Half-width of the 95% CI of the mean: t_{0.975, n−1} · s / √n (NaN for n < 2: one
    /// value gives no spread).
    pub ci95: f64,
}

impl Summary {
    /// Summary of `xs`; non-finite values are skipped (e.g. power of a policy that never
    /// transmitted), so `n` counts only the finite ones.
    pub fn of(xs: &[f64]) -> Summary {
        let v: Vec<f64> = xs.iter().copied().filter(|x| x.is_finite()).collect();
        let n = v.len();
        if n == 0 {
            return Summary {
                n,
                mean: f64::NAN,
                std: f64::NAN,
                ci95: f64::NAN,
            };
        }
        let mean = v.iter().sum::<f64>() / n as f64;
        if n == 1 {
            return Summary {
                n,
                mean,
                std: 0.0,
                ci95: f64::NAN,
            };
        }
        let var = v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1) as f64;
        let std = var.sqrt();
        Summary {
            n,
            mean,
            std,
            ci95: t_crit_95(n - 1) * std / (n as f64).sqrt(),
        }
    }

    /// Lower end of the CI (the mean when there is no CI).
    pub fn lo(&self) -> f64 {
        if self.ci95.is_finite() {
            self.mean - self.ci95
        } else {
            self.mean
        }
    }

    /// Upper end of the CI (the mean when there is no CI).
    pub fn hi(&self) -> f64 {
        if self.ci95.is_finite() {
            self.mean + self.ci95
        } else {
            self.mean
        }
    }

    /// `mean ± ci` with `digits` decimals (`mean` alone when there is no CI, `n/a` when empty).
    pub fn fmt(&self, digits: usize) -> String {
        if !self.mean.is_finite() {
            "n/a".into()
        } else if self.ci95.is_finite() {
            format!("{:.*} ± {:.*}", digits, self.mean, digits, self.ci95)
        } else {
            format!("{:.*}", digits, self.mean)
        }
    }
}

/// CVaR_α of a sample (pooled returns; tested against `uav_env::cvar`'s definition): the mean of its worst ⌈α·n⌉ values (ties by value only). Same
/// definition as `uav_env::cvar`; here for pooled returns. `None` for an empty sample or α
/// outside (0, 1].
#[allow(dead_code)] // used by the tests; the CLI takes per-task CVaR from uav_env
pub fn cvar(values: &[f64], alpha: f64) -> Option<f64> {
    if values.is_empty() || !(alpha > 0.0 && alpha <= 1.0) {
        return None;
    }
    let mut v = values.to_vec();
    v.sort_by(f64::total_cmp);
    let k = ((alpha * v.len() as f64) - 1e-9).ceil().max(1.0) as usize;
    Some(v[..k].iter().sum::<f64>() / k as f64)
}

/// Power in dBm of a mean power in W.
pub fn dbm(watts: f64) -> f64 {
    10.0 * (watts / 1e-3).log10()
}

/// Share of flagged steps, %.
#[allow(dead_code)] // used by the tests
pub fn violation_pct(in_risk: &[bool]) -> f64 {
    if in_risk.is_empty() {
        return 0.0;
    }
    100.0 * in_risk.iter().filter(|&&b| b).count() as f64 / in_risk.len() as f64
}

/// Per-group means: `values[k]` belongs to group `groups[k]`; returns the mean of each
/// group, ordered by group key. Used to average over tasks within a seed before the
/// spread over seeds.
pub fn group_means(groups: &[u64], values: &[f64]) -> Vec<f64> {
    let mut keys: Vec<u64> = groups.to_vec();
    keys.sort_unstable();
    keys.dedup();
    keys.iter()
        .map(|&g| {
            let v: Vec<f64> = groups
                .iter()
                .zip(values)
                .filter(|(k, x)| **k == g && x.is_finite())
                .map(|(_, x)| *x)
                .collect();
            if v.is_empty() {
                f64::NAN
            } else {
                v.iter().sum::<f64>() / v.len() as f64
            }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn summary_hand_case() {
        // 1, 2, 3, 4: mean 2.5, s² = 5/3, CI = 3.182 · √(5/3) / 2.
        let s = Summary::of(&[1.0, 2.0, 3.0, 4.0]);
        assert_eq!(s.n, 4);
        assert!((s.mean - 2.5).abs() < 1e-12);
        assert!((s.std - (5.0f64 / 3.0).sqrt()).abs() < 1e-12);
        assert!((s.ci95 - 3.182 * (5.0f64 / 3.0).sqrt() / 2.0).abs() < 1e-12);
        assert!(Summary::of(&[7.0]).ci95.is_nan());
        assert_eq!(Summary::of(&[7.0]).fmt(1), "7.0");
        assert_eq!(Summary::of(&[]).fmt(1), "n/a");
    }
}
