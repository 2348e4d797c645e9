//! What a claim's judgement holds: the comparisons, the paper's size, the three answers and the checks beside them.

use cqr_learn::{Algorithm, Mixer};
use serde::{Deserialize, Serialize};
use uav_env::Metric;

use crate::report::is_meta_label;
use crate::stats::{Claimed, Factor, Rule, Summary, Verdict};

/// What is compared per (task, seed) cell.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case")]
pub enum Measure {
    /// The metric after `epoch` fine-tune epochs.
    AtEpoch {
        /// The fine-tune epoch.
        epoch: usize,
    },
    /// The cell's mean of the metric over the evaluated fine-tune epochs `epochs` (the
    /// area under its curve up to the last of them).
    CurveMean {
        /// The epochs averaged.
        epochs: Vec<usize>,
    },
    /// Fine-tune epochs until the cell's curve first reaches its own threshold (95% of
    /// the way from its epoch 0 to its plateau; never censored,
    /// [`crate::report::curves::own_threshold_times`]).
    EpochsToOwnThreshold {
        /// The plateau epochs.
        plateau_epochs: Vec<usize>,
        /// The last evaluated epoch.
        last_epoch: usize,
    },
}

impl Measure {
    /// Short name, the same in every configuration (`epoch 20`, `mean over epochs 1–20`,
    /// `epochs to own threshold`).
    pub fn name(&self) -> String {
        match self {
            Measure::AtEpoch { epoch } => format!("epoch {epoch}"),
            Measure::CurveMean { epochs } => match (epochs.first(), epochs.last()) {
                (Some(a), Some(b)) => format!("mean over epochs {a}–{b}"),
                _ => "mean over no epoch".into(),
            },
            Measure::EpochsToOwnThreshold { .. } => "epochs to own threshold".into(),
        }
    }
}

/// One comparison of a claim: `a − b` of `metric` measured by `measure`, paired.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Comparison {
    /// Row label of a.
    pub a: String,
    /// Row label of b.
    pub b: String,
    /// The metric compared.
    pub metric: Metric,
    /// What is compared per cell.
    pub measure: Measure,
    /// The direction the claim states for a − b.
    pub claimed: Claimed,
    /// The paired differences a − b: μ̂, 95% half-width, ν, variance components.
    pub diff: Summary,
    /// Comparisons in the claim (k).
    pub k: usize,
    /// Which factor dominates the variance of μ̂ (none without an interval).
    pub dominant: Option<Factor>,
    /// Where seeds limit an inconclusive comparison whose μ̂ points the claimed way: the
    /// seeds with which that μ̂ would make the 95% interval exclude 0
    /// ([`Summary::seeds_needed`]).
    pub seeds_needed: Option<usize>,
    /// The treatment differs once per seed (meta against plain, CTDE against
    /// independent) and there are fewer than 3 seeds: the estimate is printed with "needs
    /// ≥ 3 seeds" instead of an interval, and every answer is withheld.
    #[serde(default)]
    pub needs_seeds: bool,
    /// The two-sided p-value of a − b = 0 that the rule's interval implies
    /// ([`Summary::p_value`]; NaN without an interval).
    pub p_value: f64,
    /// `p_value` after Holm's adjustment over the comparisons of the claim's family.
    pub holm_p: f64,
    /// Its direction ([`Verdict::of_part`] with `holm_p`).
    pub verdict: Verdict,
    /// The paper's a − b, where the paper reports it.
    pub paper: Option<PaperSize>,
    /// Whether the 95% interval excludes the paper's a − b (None: not reported, or no
    /// interval).
    pub size: Option<SizeAnswer>,
    /// The smallest effect of interest δ of the analysis plan for this metric and measure.
    pub delta: f64,
    /// Half-width of the 90% interval (the two one-sided tests at 5%).
    pub ci90: f64,
    /// Whether the 90% interval lies inside ±δ (None without an interval).
    pub equivalent: Option<bool>,
    /// The same comparison under the other interval rules (the sensitivity column).
    #[serde(default)]
    pub sensitivity: Vec<RuleInterval>,
}

/// The paper's value of a comparison.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PaperSize {
    /// The paper's a − b.
    pub value: f64,
    /// The paper states a bound: a − b is at most `value` (Fig. 1's "> 50 epochs without
    /// meta" against ≈ 20 with it); false: a point value (Table I).
    pub at_most: bool,
    /// Where the paper says it.
    pub source: String,
}

/// Is the paper's size inside the 95% interval?
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum SizeAnswer {
    /// The interval excludes it (for a bound: the whole interval is beyond it).
    Excluded,
    /// The interval holds it (for a bound: some of the interval is within it).
    Consistent,
}

/// A claim's answer on the paper's size.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ClaimSize {
    /// Every comparison with a paper's value excludes it.
    Excluded,
    /// Every comparison with a paper's value holds it.
    Consistent,
    /// Some exclude it, some hold it.
    Mixed,
    /// The paper reports no size for these comparisons.
    NotReported,
    /// The paper reports one, but the comparisons need ≥ 3 seeds.
    NeedsSeeds,
}

/// A claim's answer on practical equivalence.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ClaimEquivalence {
    /// Every comparison's 90% interval lies inside ±δ.
    NoEffectAsLargeAsDelta,
    /// Some comparison's does not.
    NotShown,
    /// No comparison has an interval (fewer than 3 seeds).
    NeedsSeeds,
    /// No comparison was made.
    NoComparison,
}

/// A comparison's interval under another rule.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct RuleInterval {
    /// The rule.
    pub rule: Rule,
    /// μ̂ (the same under every rule).
    pub mean: f64,
    /// Its 95% half-width under `rule`.
    pub ci95: f64,
}

/// A claim's direction verdict under another rule.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct RuleVerdict {
    /// The rule.
    pub rule: Rule,
    /// The verdict the claim would get under it.
    pub verdict: Verdict,
}

/// Fig. 1's "> 50 epochs without meta-learning", tested on a plain learner's cells: the
/// share whose time to their own threshold is more than [`LATE_EPOCHS`](crate::report::curves::LATE_EPOCHS).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct LateShare {
    /// The plain learner.
    pub learner: String,
    /// Its cells.
    pub cells: usize,
    /// Those whose time is more than [`LATE_EPOCHS`](crate::report::curves::LATE_EPOCHS) epochs.
    pub late: usize,
    /// The cells' mean 0/1 lateness (the share) with its 95% interval under the plan's
    /// rule, the crossed one of every comparison.
    pub share: Summary,
    /// Against the paper's statement read as "most plain cells need more than 50 epochs"
    /// (a share above 1/2): excluded when the interval's upper end is below 1/2 (None
    /// without an interval).
    pub size: Option<SizeAnswer>,
}

/// A Table I claim read again at the end of the curves.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct ReadoutCheck {
    /// The epoch it was read at: the last evaluated one.
    pub epoch: usize,
    /// The direction there.
    pub verdict: Verdict,
    /// Whether it differs from the direction at the plan's read-out epoch.
    pub changed: bool,
}

/// The fewest seeds with which a comparison whose treatment is made once per seed gets
/// an interval.
pub const MIN_SEEDS: usize = 3;

/// Whether `a` and `b` differ in something made once per seed: the meta-learned θ (a
/// meta learner against a plain one) or the training scheme (CTDE against independent).
pub fn per_seed_treatment(a: &str, b: &str) -> bool {
    let ctde = |x: &str| Algorithm::of_label(x).is_some_and(|a| a.mixer() == Mixer::Vdn);
    is_meta_label(a) != is_meta_label(b) || ctde(a) != ctde(b)
}

/// One claim and its verdict.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Claim {
    /// Short id (`meta-beats-plain`, …), stable across runs for the ablation table.
    pub id: String,
    /// The claim as the paper makes it.
    pub text: String,
    /// Its comparisons.
    pub parts: Vec<Comparison>,
    /// The direction over all parts ([`Verdict::all`]; the field keeps its name for the
    /// readers of earlier `claims.json`).
    pub verdict: Verdict,
    /// The family of claims Holm's adjustment ran over.
    pub family: String,
    /// The answer on the paper's size.
    pub size: ClaimSize,
    /// Comparisons whose 95% interval excludes the paper's size, of those with one.
    pub size_excluded: (usize, usize),
    /// The answer on practical equivalence at the plan's δ.
    pub equivalence: ClaimEquivalence,
    /// Comparisons whose 90% interval lies inside ±δ, of those with an interval.
    pub equivalent_parts: (usize, usize),
    /// Context that is not part of the verdict.
    pub notes: Vec<String>,
    /// The verdict under each other interval rule (the sensitivity column).
    #[serde(default)]
    pub sensitivity: Vec<RuleVerdict>,
    /// Fig. 1's claim: the plain learners' share of late cells, where the curves are long
    /// enough ([`LATE_MEASURABLE`](crate::report::curves::LATE_MEASURABLE) epochs).
    #[serde(default)]
    pub late_shares: Vec<LateShare>,
    /// A claim read at the plan's read-out epoch, read again at the curves' last epoch
    /// where they go beyond it (None: they do not, or the claim is not read at one epoch).
    #[serde(default)]
    pub readout: Option<ReadoutCheck>,
}
