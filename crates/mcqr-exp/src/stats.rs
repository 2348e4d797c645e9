//! The one aggregation rule of the experiment (SPEC §5.1).
//!
//! - **Unit.** One evaluation of one algorithm on one (test task, seed) pair: the mean over
//!   its episodes. Every algorithm sees the same tasks and seeds.
//! - **One algorithm's mean.** Mean and 95% CI (Student t) over its task × seed units, so
//!   the interval holds the spread over test tasks as well as over seeds ([`Summary::of`]).
//! - **A comparison of two algorithms.** The paired differences a − b over the units both
//!   have, summarised the same way ([`paired`]).
//! - **A verdict** ([`Verdict`]): *supported* only when the 95% CI of the paired difference
//!   excludes 0 in the claimed direction, *contradicted* when it excludes 0 the other way,
//!   *inconclusive* otherwise (also with fewer than 2 units: no interval). Point estimates
//!   alone never support a claim.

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

/// A comparison unit: one (test task, seed) pair.
pub type Unit = (usize, usize);

/// Paired differences `a − b` over the units present (and finite) in both, in `a`'s order.
pub fn paired_differences(a: &[(Unit, f64)], b: &[(Unit, f64)]) -> Vec<f64> {
    a.iter()
        .filter_map(|(u, x)| {
            let y = b.iter().find(|(v, _)| v == u)?.1;
            (x.is_finite() && y.is_finite()).then_some(x - y)
        })
        .collect()
}

/// Summary of the paired differences `a − b`.
pub fn paired(a: &[(Unit, f64)], b: &[(Unit, f64)]) -> Summary {
    Summary::of(&paired_differences(a, b))
}

/// The direction a claim states for `a − b`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Claimed {
    /// a > b (e.g. a higher return).
    Greater,
    /// a < b (e.g. fewer violations).
    Less,
}

/// The three words a report may use of a claim (SPEC §5.1).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Verdict {
    /// The 95% CI of the paired difference excludes 0 in the claimed direction.
    Supported,
    /// The 95% CI excludes 0 in the other direction.
    Contradicted,
    /// The 95% CI includes 0, or there is no CI.
    Inconclusive,
}

impl Verdict {
    /// The verdict on a paired difference `diff` of a claim stating `claimed`.
    pub fn of(diff: &Summary, claimed: Claimed) -> Verdict {
        if !(diff.ci95.is_finite() && diff.mean.is_finite()) {
            return Verdict::Inconclusive;
        }
        let (lo, hi) = (diff.lo(), diff.hi());
        match claimed {
            Claimed::Greater if lo > 0.0 => Verdict::Supported,
            Claimed::Greater if hi < 0.0 => Verdict::Contradicted,
            Claimed::Less if hi < 0.0 => Verdict::Supported,
            Claimed::Less if lo > 0.0 => Verdict::Contradicted,
            _ => Verdict::Inconclusive,
        }
    }

    /// A claim made of several comparisons: contradicted if any part is, supported only
    /// if every part is, inconclusive otherwise (and when there is no part).
    pub fn all(parts: &[Verdict]) -> Verdict {
        if parts.contains(&Verdict::Contradicted) {
            Verdict::Contradicted
        } else if !parts.is_empty() && parts.iter().all(|v| *v == Verdict::Supported) {
            Verdict::Supported
        } else {
            Verdict::Inconclusive
        }
    }

    /// `supported`, `contradicted` or `inconclusive`.
    pub fn word(self) -> &'static str {
        match self {
            Verdict::Supported => "supported",
            Verdict::Contradicted => "contradicted",
            Verdict::Inconclusive => "inconclusive",
        }
    }
}

impl std::fmt::Display for Verdict {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.word())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn units(vals: &[f64]) -> Vec<(Unit, f64)> {
        vals.iter()
            .enumerate()
            .map(|(k, &v)| ((k / 3, k % 3), v))
            .collect()
    }

    #[test]
    fn a_built_in_difference_is_found() {
        // Tasks differ a lot (wide per-algorithm CIs that overlap), but a beats b by
        // 0.5 ± small noise on every (task, seed): paired, the claim is supported.
        let base: Vec<f64> = (0..12)
            .map(|k| (k / 3) as f64 * 10.0 + (k % 3) as f64)
            .collect();
        let noise = [
            0.01, -0.02, 0.03, 0.0, 0.02, -0.01, 0.01, 0.0, -0.03, 0.02, 0.01, -0.01,
        ];
        let a: Vec<f64> = base.iter().zip(noise).map(|(x, e)| x + 0.5 + e).collect();
        let (ua, ub) = (units(&a), units(&base));
        let (sa, sb) = (Summary::of(&a), Summary::of(&base));
        assert!(sa.lo() < sb.hi(), "the unpaired CIs overlap");
        let d = paired(&ua, &ub);
        assert_eq!(d.n, 12);
        assert!((d.mean - 0.5 - noise.iter().sum::<f64>() / 12.0).abs() < 1e-12);
        assert_eq!(Verdict::of(&d, Claimed::Greater), Verdict::Supported);
        assert_eq!(Verdict::of(&d, Claimed::Less), Verdict::Contradicted);
        let back = paired(&ub, &ua);
        assert_eq!(Verdict::of(&back, Claimed::Less), Verdict::Supported);
    }

    #[test]
    fn no_difference_is_inconclusive() {
        // Same means, symmetric noise: the CI of the paired difference straddles 0.
        let base: Vec<f64> = (0..12).map(|k| k as f64).collect();
        let noise = [
            0.3, -0.3, 0.2, -0.2, 0.1, -0.1, 0.25, -0.25, 0.05, -0.05, 0.15, -0.15,
        ];
        let a: Vec<f64> = base.iter().zip(noise).map(|(x, e)| x + e).collect();
        let d = paired(&units(&a), &units(&base));
        assert!(d.mean.abs() < 1e-12);
        assert_eq!(Verdict::of(&d, Claimed::Greater), Verdict::Inconclusive);
        assert_eq!(Verdict::of(&d, Claimed::Less), Verdict::Inconclusive);
        // One unit has no interval: never a verdict.
        let one = paired(&units(&[5.0]), &units(&[1.0]));
        assert_eq!(Verdict::of(&one, Claimed::Greater), Verdict::Inconclusive);
    }

    #[test]
    fn pairing_uses_common_finite_units_only() {
        let a = vec![
            ((0, 0), 1.0),
            ((0, 1), f64::NAN),
            ((1, 0), 3.0),
            ((2, 0), 9.0),
        ];
        let b = vec![((1, 0), 1.0), ((0, 0), 0.5), ((0, 1), 2.0)];
        assert_eq!(paired_differences(&a, &b), vec![0.5, 2.0]);
    }

    #[test]
    fn claims_of_several_parts() {
        use Verdict::*;
        assert_eq!(Verdict::all(&[Supported, Supported]), Supported);
        assert_eq!(Verdict::all(&[Supported, Inconclusive]), Inconclusive);
        assert_eq!(Verdict::all(&[Supported, Contradicted]), Contradicted);
        assert_eq!(Verdict::all(&[]), Inconclusive);
    }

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
