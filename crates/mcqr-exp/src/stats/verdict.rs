//! What a comparison says of a claim, and the family corrections.

use serde::{Deserialize, Serialize};

use super::summary::Summary;
use super::units::LEVEL;

/// The direction a claim states for `a − b`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Claimed {
    /// a > b (e.g. a higher return).
    Greater,
    /// a < b (e.g. fewer violations).
    Less,
}

/// The three words a report may use of a claim's direction.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Verdict {
    /// Every comparison's 95% interval excludes 0 in the claimed direction.
    Supported,
    /// Some comparison's Holm-adjusted test excludes 0 in the other direction.
    Contradicted,
    /// Neither, or there is no interval.
    Inconclusive,
}

/// Holm's step-down adjustment of the p-values `ps` (a family of tests): the adjusted
/// p-value of the i-th smallest of m is max over j ≤ i of min(1, (m − j + 1)·p_(j)).
/// Rejecting where the adjusted value is ≤ α keeps the family-wise error rate ≤ α.
/// Non-finite p-values (no test) stay NaN and do not count in m.
pub fn holm(ps: &[f64]) -> Vec<f64> {
    let mut idx: Vec<usize> = (0..ps.len()).filter(|&i| ps[i].is_finite()).collect();
    idx.sort_by(|&a, &b| ps[a].total_cmp(&ps[b]).then(a.cmp(&b)));
    let m = idx.len();
    let mut out = vec![f64::NAN; ps.len()];
    let mut run = 0.0f64;
    for (j, &i) in idx.iter().enumerate() {
        run = run.max(((m - j) as f64 * ps[i]).min(1.0));
        out[i] = run;
    }
    out
}

/// The Bonferroni level of each of `k` intervals: 1 − 0.05/k.
pub fn bonferroni_level(k: usize) -> f64 {
    1.0 - (1.0 - LEVEL) / k.max(1) as f64
}

impl Verdict {
    /// One comparison: *supported* when its 95% interval excludes 0 the claimed way,
    /// *contradicted* when its μ̂ points the other way and its `adjusted_p` (the
    /// two-sided p-value of [`Summary::p_value`] after Holm's adjustment over the family,
    /// [`holm`]) is ≤ 0.05, *inconclusive* otherwise.
    pub fn of_part(diff: &Summary, claimed: Claimed, adjusted_p: f64) -> Verdict {
        if !(diff.ci95.is_finite() && diff.mean.is_finite()) {
            return Verdict::Inconclusive;
        }
        let m = match claimed {
            Claimed::Greater => diff.mean,
            Claimed::Less => -diff.mean,
        };
        if m - diff.ci95 > 0.0 {
            Verdict::Supported
        } else if m < 0.0 && adjusted_p <= 1.0 - LEVEL {
            Verdict::Contradicted
        } else {
            Verdict::Inconclusive
        }
    }

    /// A claim from its comparisons' [`Verdict::of_part`]: supported only if every part
    /// is, contradicted if any part is, inconclusive otherwise (and when there is no part).
    pub fn all(parts: &[Verdict]) -> Verdict {
        if !parts.is_empty() && parts.iter().all(|v| *v == Verdict::Supported) {
            Verdict::Supported
        } else if parts.contains(&Verdict::Contradicted) {
            Verdict::Contradicted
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
