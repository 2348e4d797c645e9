//! The paper's claims, each judged on paired differences over the (test task, seed)
//! cells by the crossed rule of [`crate::stats`], with three answers per claim, each from
//! the same rule and the analysis plan ([`super::analysis`]):
//!
//! 1. **Direction**: *supported* when every comparison's 95% interval excludes 0 the
//!    claimed way (intersection–union), *contradicted* when some comparison points the
//!    other way with a Holm-adjusted p-value ≤ 0.05 (Holm over every comparison of the
//!    plan's family of claims), *inconclusive* otherwise.
//! 2. **The paper's size**, where the paper reports the effect (Table I's gaps between
//!    the algorithms it lists; Fig. 1's ≈ 20 against > 50 epochs): excluded from or inside
//!    the 95% interval.
//! 3. **Practical equivalence**: two one-sided tests at 5% with the plan's δ for the
//!    metric: "no effect as large as δ" when the 90% interval lies inside ±δ.
//!
//! A comparison whose treatment is made once per seed gets none of them with fewer than
//! 3 seeds: it shows its estimate and "needs ≥ 3 seeds".

use std::fmt::Write as _;

use serde::{Deserialize, Serialize};
use uav_env::Metric;

use super::analysis::AnalysisPlan;
use super::curves::{LATE_EPOCHS, LATE_MEASURABLE, curve_mean_over, own_threshold_times};
use super::table::{COLUMNS, PAPER_TABLE1};
use super::{find, rows_at, units_of};
use crate::report::Results;
use crate::stats::{
    Claimed, Factor, Rule, Summary, Unit, Verdict, current_rule, holm, paired, with_rule,
};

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
    /// [`super::curves::own_threshold_times`]).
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
/// share whose time to their own threshold is more than [`LATE_EPOCHS`].
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct LateShare {
    /// The plain learner.
    pub learner: String,
    /// Its cells.
    pub cells: usize,
    /// Those whose time is more than [`LATE_EPOCHS`] epochs.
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
    let base = |x: &str| x.split(" (").next().unwrap_or(x).to_string();
    let (a, b) = (base(a), base(b));
    let meta = |x: &str| x.starts_with("M-");
    let ctde = |x: &str| x.contains("CTDE");
    meta(&a) != meta(&b) || ctde(&a) != ctde(&b)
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
    /// enough ([`LATE_MEASURABLE`] epochs).
    #[serde(default)]
    pub late_shares: Vec<LateShare>,
    /// A claim read at the plan's read-out epoch, read again at the curves' last epoch
    /// where they go beyond it (None: they do not, or the claim is not read at one epoch).
    #[serde(default)]
    pub readout: Option<ReadoutCheck>,
}

/// A comparison before the claim's k is known.
struct Part {
    a: String,
    b: String,
    metric: Metric,
    measure: Measure,
    claimed: Claimed,
    diff: Summary,
}

fn part_at(
    res: &Results,
    a: &str,
    b: &str,
    metric: Metric,
    epoch: usize,
    claimed: Claimed,
) -> Option<Part> {
    let (oa, ob) = (find(&res.main, a)?, find(&res.main, b)?);
    let diff = paired(
        &units_of(&rows_at(oa, epoch), metric),
        &units_of(&rows_at(ob, epoch), metric),
    );
    Some(Part {
        a: a.into(),
        b: b.into(),
        metric,
        measure: Measure::AtEpoch { epoch },
        claimed,
        diff,
    })
}

fn part_of(
    a: &str,
    b: &str,
    measure: Measure,
    claimed: Claimed,
    xa: &[(Unit, f64)],
    xb: &[(Unit, f64)],
) -> Part {
    Part {
        a: a.into(),
        b: b.into(),
        metric: Metric::NormalizedReturn,
        measure,
        claimed,
        diff: paired(xa, xb),
    }
}

/// Fig. 1's "meta converges in ≈ 20 epochs, > 50 without": meta − plain epochs to
/// converge is at most 20 − 50.
const PAPER_EPOCHS: (f64, f64) = (20.0, 50.0);

/// The paper's a − b for a comparison, where the paper reports it: Table I's values of
/// the four algorithms it lists, read at the plan's read-out epoch; Fig. 1's epochs.
fn paper_size(p: &Part, readout: usize) -> Option<PaperSize> {
    match &p.measure {
        Measure::AtEpoch { epoch } if *epoch == readout => {
            let k = COLUMNS.iter().position(|c| c.0 == p.metric)?;
            let of = |l: &str| PAPER_TABLE1.iter().find(|(n, _)| *n == l).map(|x| x.1[k]);
            let (va, vb) = (of(&p.a)?, of(&p.b)?);
            Some(PaperSize {
                value: va - vb,
                at_most: false,
                source: format!("Table I: {} {va} − {} {vb}", p.a, p.b),
            })
        }
        // Only where a plain time beyond 50 epochs can be seen: on shorter curves every
        // time is at most the last epoch, and the bound would be excluded by construction.
        Measure::EpochsToOwnThreshold { last_epoch, .. } if *last_epoch >= LATE_MEASURABLE => {
            Some(PaperSize {
                value: PAPER_EPOCHS.0 - PAPER_EPOCHS.1,
                at_most: true,
                source: format!(
                    "Fig. 1: ≈ {} epochs with meta-learning, > {} without",
                    PAPER_EPOCHS.0, PAPER_EPOCHS.1
                ),
            })
        }
        _ => None,
    }
}

/// The plan's δ for a comparison's metric and measure.
fn delta_of(plan: &AnalysisPlan, metric: Metric, measure: &Measure) -> f64 {
    let d = &plan.delta;
    match measure {
        Measure::EpochsToOwnThreshold { .. } => d.epochs,
        Measure::CurveMean { .. } => d.area,
        Measure::AtEpoch { .. } => match metric {
            Metric::NormalizedReturn | Metric::Return => d.ret,
            Metric::NormalizedCvar | Metric::Cvar => d.cvar,
            Metric::ViolationPct => d.violations,
            Metric::Aoi => d.aoi,
            Metric::PowerDbm | Metric::PowerDbmMeanOfTx | Metric::PowerDbmAllSteps => d.power,
            _ => f64::NAN,
        },
    }
}

fn claim(id: &str, text: &str, parts: Vec<Part>, notes: Vec<String>, plan: &AnalysisPlan) -> Claim {
    let k = parts.len();
    let parts: Vec<Comparison> = parts
        .into_iter()
        .map(|p| {
            let needs_seeds =
                per_seed_treatment(&p.a, &p.b) && p.diff.n > 0 && p.diff.seeds < MIN_SEEDS;
            let has_interval = !needs_seeds && p.diff.ci95.is_finite() && p.diff.mean.is_finite();
            let paper = paper_size(&p, plan.readout_epoch);
            let size = match (&paper, has_interval) {
                (Some(ps), true) => Some(if ps.at_most {
                    if p.diff.lo() > ps.value {
                        SizeAnswer::Excluded
                    } else {
                        SizeAnswer::Consistent
                    }
                } else if p.diff.lo() <= ps.value && ps.value <= p.diff.hi() {
                    SizeAnswer::Consistent
                } else {
                    SizeAnswer::Excluded
                }),
                _ => None,
            };
            let delta = delta_of(plan, p.metric, &p.measure);
            let ci90 = if needs_seeds {
                f64::NAN
            } else {
                p.diff.half_width(0.90)
            };
            let equivalent = (has_interval && ci90.is_finite() && delta.is_finite())
                .then(|| p.diff.mean - ci90 > -delta && p.diff.mean + ci90 < delta);
            Comparison {
                p_value: if has_interval {
                    p.diff.p_value()
                } else {
                    f64::NAN
                },
                holm_p: f64::NAN,
                dominant: p.diff.dominant(),
                seeds_needed: None,
                a: p.a,
                b: p.b,
                metric: p.metric,
                measure: p.measure,
                claimed: p.claimed,
                diff: p.diff,
                k,
                needs_seeds,
                verdict: Verdict::Inconclusive,
                paper,
                size,
                delta,
                ci90,
                equivalent,
                sensitivity: Vec::new(),
            }
        })
        .collect();
    let with_paper = parts.iter().filter(|c| c.paper.is_some()).count();
    let answered: Vec<SizeAnswer> = parts.iter().filter_map(|c| c.size).collect();
    let (size, size_excluded) = claim_size(with_paper, &answered);
    let tested: Vec<bool> = parts.iter().filter_map(|c| c.equivalent).collect();
    let inside = tested.iter().filter(|e| **e).count();
    let equivalence = if parts.is_empty() {
        ClaimEquivalence::NoComparison
    } else if tested.is_empty() {
        ClaimEquivalence::NeedsSeeds
    } else if inside == parts.len() {
        ClaimEquivalence::NoEffectAsLargeAsDelta
    } else {
        ClaimEquivalence::NotShown
    };
    Claim {
        id: id.into(),
        text: text.into(),
        parts,
        verdict: Verdict::Inconclusive,
        family: plan.family_of(id),
        size,
        size_excluded,
        equivalence,
        equivalent_parts: (inside, tested.len()),
        notes,
        sensitivity: Vec::new(),
        late_shares: Vec::new(),
        readout: None,
    }
}

/// A claim's answer on the paper's size from its comparisons that the paper sizes
/// (`with_paper`) and the answers of those with an interval; and (excluded, answered).
fn claim_size(with_paper: usize, answered: &[SizeAnswer]) -> (ClaimSize, (usize, usize)) {
    let excluded = answered
        .iter()
        .filter(|a| **a == SizeAnswer::Excluded)
        .count();
    let size = if with_paper == 0 {
        ClaimSize::NotReported
    } else if answered.is_empty() {
        ClaimSize::NeedsSeeds
    } else if excluded == answered.len() {
        ClaimSize::Excluded
    } else if excluded == 0 {
        ClaimSize::Consistent
    } else {
        ClaimSize::Mixed
    };
    (size, (excluded, answered.len()))
}

/// Holm's adjustment over each family's comparisons, then every comparison's and
/// claim's direction.
fn decide(claims: &mut [Claim]) {
    let mut families: Vec<String> = claims.iter().map(|c| c.family.clone()).collect();
    families.sort();
    families.dedup();
    for f in families {
        let idx: Vec<(usize, usize)> = claims
            .iter()
            .enumerate()
            .filter(|(_, c)| c.family == f)
            .flat_map(|(i, c)| (0..c.parts.len()).map(move |j| (i, j)))
            .collect();
        let ps: Vec<f64> = idx
            .iter()
            .map(|&(i, j)| claims[i].parts[j].p_value)
            .collect();
        for (&(i, j), q) in idx.iter().zip(holm(&ps)) {
            claims[i].parts[j].holm_p = q;
        }
    }
    for c in claims.iter_mut() {
        for p in &mut c.parts {
            p.verdict = if p.needs_seeds {
                Verdict::Inconclusive
            } else {
                Verdict::of_part(&p.diff, p.claimed, p.holm_p)
            };
            let toward = match p.claimed {
                Claimed::Greater => p.diff.mean > 0.0,
                Claimed::Less => p.diff.mean < 0.0,
            };
            p.seeds_needed = if !p.needs_seeds
                && p.verdict == Verdict::Inconclusive
                && p.dominant == Some(Factor::Seeds)
                && toward
            {
                p.diff.seeds_needed()
            } else {
                None
            };
        }
        c.verdict = Verdict::all(&c.parts.iter().map(|p| p.verdict).collect::<Vec<_>>());
    }
}

/// The pairs of Fig. 1 and of Table I's meta claims: (meta, plain).
const META_PAIRS: [(&str, &str); 2] = [("M-I-CQR", "I-CQR"), ("M-CTDE-CQR", "CTDE-CQR")];

/// Judges every claim of the paper on `res` under the default analysis plan with this
/// thread's rule ([`crate::stats::current_rule`]).
pub fn judge(res: &Results) -> Vec<Claim> {
    let plan = AnalysisPlan {
        rule: current_rule(),
        ..AnalysisPlan::default()
    };
    judge_with(res, &plan)
}

/// Judges every claim of the paper on `res` under `plan`, and gives each claim and
/// comparison its direction and interval under every other rule.
pub fn judge_with(res: &Results, plan: &AnalysisPlan) -> Vec<Claim> {
    let mut claims = with_rule(plan.rule, || judge_once(res, plan));
    for other in Rule::ALL.into_iter().filter(|r| *r != plan.rule) {
        let alt = with_rule(other, || judge_once(res, plan));
        for (c, a) in claims.iter_mut().zip(&alt) {
            debug_assert_eq!(c.id, a.id);
            c.sensitivity.push(RuleVerdict {
                rule: other,
                verdict: a.verdict,
            });
            for (p, q) in c.parts.iter_mut().zip(&a.parts) {
                p.sensitivity.push(RuleInterval {
                    rule: other,
                    mean: q.diff.mean,
                    ci95: if q.needs_seeds { f64::NAN } else { q.diff.ci95 },
                });
            }
        }
    }
    readout_sensitivity(res, plan, &mut claims);
    claims
}

/// Table I's claims read again at the curves' last evaluated epoch, where the curves go
/// beyond the plan's read-out (the plateau, where they reach it): each claim read at the
/// read-out epoch alone gets its direction there, and whether it changed. A claim whose
/// comparisons are not all made there on the same cells (a baseline evaluated once, an
/// acting rule read only at the read-out) gets none.
fn readout_sensitivity(res: &Results, plan: &AnalysisPlan, claims: &mut [Claim]) {
    let Some(last) = res
        .main
        .iter()
        .map(|o| super::curves::epochs(o).last().copied().unwrap_or(0))
        .max()
    else {
        return;
    };
    if last <= plan.readout_epoch {
        return;
    }
    let at_last = AnalysisPlan {
        readout_epoch: last,
        ..plan.clone()
    };
    let alt = with_rule(plan.rule, || judge_once(res, &at_last));
    let read_at = |c: &Claim, e: usize| {
        !c.parts.is_empty()
            && c.parts
                .iter()
                .all(|p| p.measure == Measure::AtEpoch { epoch: e })
    };
    for (c, a) in claims.iter_mut().zip(&alt) {
        let same_cells = c.parts.len() == a.parts.len()
            && c.parts.iter().zip(&a.parts).all(|(p, q)| {
                (p.a.as_str(), p.b.as_str(), p.metric, p.diff.n)
                    == (q.a.as_str(), q.b.as_str(), q.metric, q.diff.n)
            });
        if read_at(c, plan.readout_epoch) && read_at(a, last) && same_cells {
            c.readout = Some(ReadoutCheck {
                epoch: last,
                verdict: a.verdict,
                changed: a.verdict != c.verdict,
            });
        }
    }
}

/// Judges every claim of the paper on `res` under `plan` with this thread's rule alone.
fn judge_once(res: &Results, plan: &AnalysisPlan) -> Vec<Claim> {
    use Claimed::{Greater, Less};
    use Metric::{Aoi, NormalizedReturn, PowerDbm, ViolationPct};
    let te = plan.readout_epoch;
    // The claim `id` that `a` beats `b` on `m` at epoch `e` (`c`: which side is better),
    // for each pair.
    let pairwise = |id: &str, text: &str, pairs: &[(&str, &str)], m, e, c| {
        let parts = pairs
            .iter()
            .filter_map(|(a, b)| part_at(res, a, b, m, e, c))
            .collect();
        claim(id, text, parts, Vec::new(), plan)
    };
    let cqr_vs_cql = [
        ("I-CQR", "I-CQL"),
        ("CTDE-CQR", "CTDE-CQL"),
        ("M-I-CQR", "M-I-CQL"),
        ("M-CTDE-CQR", "M-CTDE-CQL"),
    ];
    let mut out = vec![
        // 1. Meta-learning adapts faster (Fig. 1), judged on the curves.
        adapts_faster(res, plan),
        // 1a. Table I's ordering at the read-out epoch.
        pairwise(
            "meta-beats-plain",
            &format!(
                "After {te} fine-tune epochs the meta-learned initialisation beats a random one (return, Table I: −1.8 vs −2.4, −1.7 vs −2.3)"
            ),
            &META_PAIRS,
            NormalizedReturn,
            te,
            Greater,
        ),
        // 1b. The meta-learned θ is a better starting point (zero-shot).
        pairwise(
            "meta-zero-shot",
            "The meta-learned θ is already better than a random init before any fine-tune (epoch 0, return) — implied by MAML, not stated by the paper",
            &META_PAIRS,
            NormalizedReturn,
            0,
            Greater,
        ),
        // 2. CTDE ≥ independent.
        pairwise(
            "ctde-beats-independent",
            "CTDE beats independent learning (return)",
            &[
                ("M-CTDE-CQR", "M-I-CQR"),
                ("CTDE-CQR", "I-CQR"),
                ("CTDE-CQL", "I-CQL"),
            ],
            NormalizedReturn,
            te,
            Greater,
        ),
        // 3. CQR lowers violations.
        pairwise(
            "cqr-fewer-violations",
            "The distributional CQR learners enter the risk region less than the CQL ones (violation %; paper 3.79% for M-CTDE-CQR vs 12.20% for CTDE-CQR)",
            &cqr_vs_cql,
            ViolationPct,
            te,
            Less,
        ),
        // 3b. Meta-CQR lowers violations against plain CQR (Table I's 3.79 vs 12.20).
        pairwise(
            "meta-cqr-fewer-violations",
            "M-CTDE-CQR and M-I-CQR violate less than CTDE-CQR and I-CQR (Table I: 3.79 vs 12.20, 4.24 vs 13.34)",
            &META_PAIRS,
            ViolationPct,
            te,
            Less,
        ),
        // 3c. Meta-CQR lowers AoI and power against plain CQR (Table I).
        {
            let parts = [Aoi, PowerDbm]
                .into_iter()
                .flat_map(|m| {
                    META_PAIRS
                        .iter()
                        .filter_map(move |(a, b)| part_at(res, a, b, m, te, Less))
                })
                .collect();
            claim(
                "meta-lowers-aoi-power",
                "The meta-learned initialisation lowers AoI and transmit power against a random one (Table I: AoI 10.87 vs 18.845, 8.32 vs 16.26; power 3.79 vs 5.94, 2.87 vs 4.89 dBm)",
                parts,
                Vec::new(),
                plan,
            )
        },
        // 4. DQN fails offline.
        pairwise(
            "dqn-fails-offline",
            "Offline DQN fails (distributional shift): the conservative learners beat it (return)",
            &[
                ("I-CQR", "I-DQN"),
                ("CTDE-CQR", "CTDE-DQN"),
                ("I-CQL", "I-DQN"),
                ("CTDE-CQL", "CTDE-DQN"),
            ],
            NormalizedReturn,
            te,
            Greater,
        ),
        // 4b. CQL fails where CQR works (the paper's Fig. 1).
        pairwise(
            "cqr-beats-cql",
            "The CQR learners beat the CQL ones (return; the paper's Fig. 1)",
            &cqr_vs_cql,
            NormalizedReturn,
            te,
            Greater,
        ),
        // 5. M-CTDE-CQR best of Table I.
        m_ctde_cqr_best(res, te, plan),
    ];
    // 6. Acting on CVaR (motivated by the paper, never evaluated there).
    if let Some(beta) = res.config.meta_test.cvar_rows_beta {
        out.push(cvar_acting_safer(res, te, beta, plan));
    }
    decide(&mut out);
    out
}

/// One Fig. 1 area of a meta pair: the paired mean return over the evaluated epochs of
/// `[first, last]`, or a note saying why there is none.
fn area_part(
    (m, mo): (&str, &crate::meta_test::EvalOutput),
    (b, bo): (&str, &crate::meta_test::EvalOutput),
    [first, last]: [usize; 2],
    what: &str,
    notes: &mut Vec<String>,
) -> Option<Part> {
    let ((xm, used), (xb, _)) = (
        curve_mean_over(mo, first, last),
        curve_mean_over(bo, first, last),
    );
    if used.is_empty() {
        notes.push(format!(
            "{m} vs {b}: no {what}: the curves are evaluated at no epoch of {first}–{last}"
        ));
        return None;
    }
    if used.len() == 1 {
        // One epoch is a point, not an area: the same comparison as Table I's.
        notes.push(format!(
            "{m} vs {b}: no {what}: the curves are evaluated at only one epoch of {first}–{last} ({used:?}; `meta_test.curve_points`), so it is not judged on them"
        ));
        return None;
    }
    if used.last() != Some(&last) {
        notes.push(format!(
            "{m} vs {b}: the curves end before epoch {last}, so the {what} is over epochs {used:?}"
        ));
    }
    let measure = Measure::CurveMean { epochs: used };
    Some(part_of(m, b, measure, Claimed::Greater, &xm, &xb))
}

/// Fig. 1's claim on the curves: for each meta pair, the paired mean return over the
/// plan's early window (epochs 1–5) and over its area (1–20), and the epochs to each
/// cell's own threshold, and the share of the plain learner's late cells.
fn adapts_faster(res: &Results, plan: &AnalysisPlan) -> Claim {
    let mut parts = Vec::new();
    let mut notes = Vec::new();
    let mut late = Vec::new();
    for (m, b) in META_PAIRS {
        let (Some(mo), Some(bo)) = (find(&res.main, m), find(&res.main, b)) else {
            continue;
        };
        parts.extend(area_part(
            (m, mo),
            (b, bo),
            plan.early_window,
            "early window",
            &mut notes,
        ));
        parts.extend(area_part(
            (m, mo),
            (b, bo),
            plan.area_window,
            "area",
            &mut notes,
        ));
        let (tm, tb) = match (own_threshold_times(mo), own_threshold_times(bo)) {
            (Ok(tm), Ok(tb)) => (tm, tb),
            (Err(why), _) | (_, Err(why)) => {
                notes.push(format!("{m} vs {b}: no epochs to own threshold: {why}"));
                continue;
            }
        };
        notes.push(format!(
            "{m} vs {b}: each cell's time is the first epoch at which its curve is 95% of the way from its own epoch-0 return to its own plateau (the mean over epochs {:?}), so no time is censored{}",
            tb.plateau_epochs,
            if tb.last_epoch >= LATE_MEASURABLE {
                String::new()
            } else {
                format!(
                    "; the curves end at epoch {}, before the {LATE_MEASURABLE} on which a time beyond {LATE_EPOCHS} epochs can be seen, so the paper's ≈ 20 against > 50 epochs is not sized and the share of late cells is not measured",
                    tb.last_epoch
                )
            }
        ));
        if tb.last_epoch >= LATE_MEASURABLE {
            late.push(late_share(b, &tb));
        }
        let measure = Measure::EpochsToOwnThreshold {
            plateau_epochs: tb.plateau_epochs.clone(),
            last_epoch: tb.last_epoch,
        };
        parts.push(part_of(m, b, measure, Claimed::Less, &tm.times, &tb.times));
    }
    let [e0, e1] = plan.early_window;
    let [a0, a1] = plan.area_window;
    let mut c = claim(
        "meta-adapts-faster",
        &format!(
            "Meta-learning adapts faster (Fig. 1: meta converges in ≈ 20 epochs, > 50 without): a higher mean return over the early window (fine-tune epochs {e0}–{e1}) and over epochs {a0}–{a1}, and fewer epochs to each cell's own threshold"
        ),
        parts,
        notes,
        plan,
    );
    // The share of late plain cells answers the paper's size beside the comparisons.
    let with_paper = c.parts.iter().filter(|p| p.paper.is_some()).count() + late.len();
    let answered: Vec<SizeAnswer> = c
        .parts
        .iter()
        .filter_map(|p| p.size)
        .chain(late.iter().filter_map(|l| l.size))
        .collect();
    (c.size, c.size_excluded) = claim_size(with_paper, &answered);
    c.late_shares = late;
    c
}

/// The share of `plain`'s cells whose time to their own threshold is more than
/// [`LATE_EPOCHS`], with its interval, against the paper's "> 50 epochs without".
fn late_share(plain: &str, t: &super::curves::CellTimes) -> LateShare {
    let lateness: Vec<(Unit, f64)> = t
        .times
        .iter()
        .map(|(u, x)| (*u, f64::from(u8::from(*x > LATE_EPOCHS as f64))))
        .collect();
    let zeros: Vec<(Unit, f64)> = t.times.iter().map(|(u, _)| (*u, 0.0)).collect();
    let share = paired(&lateness, &zeros);
    let size = (share.ci95.is_finite() && share.mean.is_finite()).then(|| {
        if share.hi() < 0.5 {
            SizeAnswer::Excluded
        } else {
            SizeAnswer::Consistent
        }
    });
    LateShare {
        learner: plain.into(),
        cells: t.times.len(),
        late: lateness.iter().filter(|(_, x)| *x > 0.0).count(),
        share,
        size,
    }
}

/// M-CTDE-CQR against each other algorithm of Table I on return, CVaR, AoI and power.
fn m_ctde_cqr_best(res: &Results, te: usize, plan: &AnalysisPlan) -> Claim {
    use Claimed::{Greater, Less};
    use Metric::{Aoi, NormalizedCvar, NormalizedReturn, PowerDbm};
    let mut parts = Vec::new();
    for other in ["I-CQR", "M-I-CQR", "CTDE-CQR"] {
        for (m, c) in [
            (NormalizedReturn, Greater),
            (NormalizedCvar, Greater),
            (Aoi, Less),
            (PowerDbm, Less),
        ] {
            parts.extend(part_at(res, "M-CTDE-CQR", other, m, te, c));
        }
    }
    claim(
        "m-ctde-cqr-best",
        "M-CTDE-CQR has the best return, CVaR, AoI and power of Table I's four algorithms",
        parts,
        Vec::new(),
        plan,
    )
}

/// Acting on CVaR_β against acting on the mean, for each CQR learner: CVaR of the return
/// and violations.
fn cvar_acting_safer(res: &Results, te: usize, beta: f64, plan: &AnalysisPlan) -> Claim {
    let labels = ["I-CQR", "CTDE-CQR", "M-I-CQR", "M-CTDE-CQR"];
    let label = |a: &str| crate::meta_test::risk_label(a, cqr_learn::Risk::Cvar { beta });
    let mut parts: Vec<Part> = labels
        .iter()
        .filter_map(|a| {
            part_at(
                res,
                &label(a),
                a,
                Metric::NormalizedCvar,
                te,
                Claimed::Greater,
            )
        })
        .collect();
    parts.extend(
        labels
            .iter()
            .filter_map(|a| part_at(res, &label(a), a, Metric::ViolationPct, te, Claimed::Less)),
    );
    claim(
        "cvar-acting-safer",
        &format!(
            "Acting on CVaR_{beta} of the quantiles (risk-averse) raises the CVaR of the return and lowers violations against acting on their mean (the paper's motivation; its code never evaluates it)"
        ),
        parts,
        Vec::new(),
        plan,
    )
}

/// How a report states the rule behind the verdicts.
pub fn rule_text(plan: &AnalysisPlan) -> String {
    let d = &plan.delta;
    format!(
        "Each comparison is a paired difference a − b per (test task, seed) cell, with the {} (rule `{}`; one seed: the one-way interval over tasks; one task: over seeds); Table I's claims are read at fine-tune epoch {}. A comparison whose treatment is made once per seed (a meta learner against a plain one, CTDE against independent) needs ≥ {MIN_SEEDS} seeds: with fewer it shows its estimate and no interval, and gets no answer. Each claim gets three answers. **Direction:** *supported* when every comparison's 95% interval excludes 0 the claimed way (intersection–union), *contradicted* when some comparison points the other way with a Holm-adjusted p-value ≤ 0.05 (Holm over every comparison of the claim's family; the p-value is the two-sided one the rule's interval implies), *inconclusive* otherwise. **The paper's size**, where the paper reports the effect (Table I's values of the four algorithms it lists, at epoch {}; Fig. 1's ≈ 20 against > 50 epochs: a − b ≤ −30 epochs to each cell's own threshold, and most plain cells needing more than 50, both on curves of at least {LATE_MEASURABLE} epochs): *excluded* when the 95% interval lies wholly on one side of it (for Fig. 1's bound: above it; for the share of late plain cells: below 1/2), *consistent* otherwise. **Practical equivalence** (two one-sided tests at 5%): *no effect as large as δ* when every comparison's 90% interval lies inside ±δ, with δ = {} (return ÷1000), {} (CVaR ÷1000), {} points (violations), {} (AoI), {} dB (power), {} epochs (time to threshold), {} (mean return over a window of epochs). Each line shows μ̂, the 95% and 90% intervals, the p-value and its Holm adjustment, T × S, ν (the effective ν of the interval: t_ν·√V equals its half-width), the factor whose estimated variance component contributes more to the variance of μ̂ (σ̂²_task/T against σ̂²_seed/S; residual when both are estimated at 0), the three answers, and the 95% interval under each other rule (the sensitivity column; the claim's direction under each follows its own). Where seeds dominate an inconclusive comparison whose μ̂ points the claimed way, it gives the smallest number of seeds S′ with which that μ̂ would clear 0 under the same rule, the task part and the variance per seed as estimated. Where the curves go beyond the read-out epoch, each claim read at that epoch whose comparisons all have rows at the curves' last epoch is read again there (the read-out sensitivity), and a direction that changes there says so.",
        plan.rule.words(),
        plan.rule.name(),
        plan.readout_epoch,
        plan.readout_epoch,
        d.ret,
        d.cvar,
        d.violations,
        d.aoi,
        d.power,
        d.epochs,
        d.area,
    )
}

/// Whether μ̂ points the way the comparison claims.
fn toward(p: &Comparison) -> bool {
    match p.claimed {
        Claimed::Greater => p.diff.mean > 0.0,
        Claimed::Less => p.diff.mean < 0.0,
    }
}

fn interval(d: &Summary, half: f64) -> String {
    if d.mean.is_finite() && half.is_finite() {
        format!("[{:.3}, {:.3}]", d.mean - half, d.mean + half)
    } else {
        "none".into()
    }
}

fn p_text(p: f64) -> String {
    if !p.is_finite() {
        "n/a".into()
    } else if p < 0.001 {
        "< 0.001".into()
    } else {
        format!("{p:.3}")
    }
}

impl ClaimSize {
    /// How the report states it.
    pub fn words(self, (excluded, of): (usize, usize)) -> String {
        match self {
            ClaimSize::Excluded => "the paper's size is excluded".into(),
            ClaimSize::Consistent => "consistent with the paper's size".into(),
            ClaimSize::Mixed => {
                format!("the paper's size is excluded in {excluded} of {of} comparisons")
            }
            ClaimSize::NotReported => "the paper reports no size".into(),
            ClaimSize::NeedsSeeds => format!("needs ≥ {MIN_SEEDS} seeds"),
        }
    }
}

impl ClaimEquivalence {
    /// How the report states it.
    pub fn words(self, (inside, of): (usize, usize)) -> String {
        match self {
            ClaimEquivalence::NoEffectAsLargeAsDelta => "no effect as large as δ".into(),
            ClaimEquivalence::NotShown => {
                format!("not shown ({inside} of {of} comparisons inside ±δ)")
            }
            ClaimEquivalence::NeedsSeeds => format!("needs ≥ {MIN_SEEDS} seeds"),
            ClaimEquivalence::NoComparison => "no comparison".into(),
        }
    }
}

impl Claim {
    /// The direction as the report states it: the verdict in bold, and "needs ≥ 3
    /// seeds" where no comparison has an interval for that reason.
    pub fn direction_words(&self) -> String {
        if self.verdict == Verdict::Inconclusive
            && !self.parts.is_empty()
            && self.parts.iter().all(|p| p.needs_seeds)
        {
            format!("**inconclusive** (needs ≥ {MIN_SEEDS} seeds)")
        } else {
            format!("**{}**", self.verdict.word())
        }
    }
}

/// A comparison's label: `a − b (metric, measure)`.
pub fn comparison_label(p: &Comparison) -> String {
    format!(
        "{} − {} ({}, {})",
        p.a,
        p.b,
        p.metric.label(),
        p.measure.name()
    )
}

/// The claims as the report's markdown list.
pub fn markdown(claims: &[Claim], plan: &AnalysisPlan) -> String {
    let mut r = format!("{}\n\n", rule_text(plan));
    for (k, c) in claims.iter().enumerate() {
        let others: Vec<String> = c
            .sensitivity
            .iter()
            .map(|x| format!("{} {}", x.rule.name(), x.verdict))
            .collect();
        writeln!(
            r,
            "{}. *{}* — {}{}; the paper's size: **{}**; equivalence: **{}**.",
            k + 1,
            c.text,
            c.direction_words(),
            if others.is_empty() {
                String::new()
            } else {
                format!(" (other rules: {})", others.join(", "))
            },
            c.size.words(c.size_excluded),
            c.equivalence.words(c.equivalent_parts),
        )
        .unwrap();
        if c.parts.is_empty() {
            if c.notes.is_empty() {
                writeln!(r, "   - no comparison could be made (rows missing)").unwrap();
            } else {
                writeln!(r, "   - no comparison could be made (the notes say why)").unwrap();
            }
        }
        for p in &c.parts {
            let d = &p.diff;
            let mean = if d.mean.is_finite() {
                format!("{:.3}", d.mean)
            } else {
                "n/a".into()
            };
            let paper = p.paper.as_ref().map(|ps| {
                format!(
                    "paper {}{:.2} ({})",
                    if ps.at_most { "≤ " } else { "" },
                    ps.value,
                    ps.source
                )
            });
            if p.needs_seeds {
                writeln!(
                    r,
                    "   - {}: μ̂ = {mean}; {} tasks × {} seeds: **needs ≥ {MIN_SEEDS} seeds** (the treatment is made once per seed), no interval → {}{}",
                    comparison_label(p),
                    d.tasks,
                    d.seeds,
                    p.verdict,
                    paper.map_or(String::new(), |x| format!("; {x}"))
                )
                .unwrap();
                continue;
            }
            write!(
                r,
                "   - {}: μ̂ = {mean}, 95% {}, 90% {}, p {}, Holm {}; {}; claimed {} 0 → {}",
                comparison_label(p),
                interval(d, d.ci95),
                interval(d, p.ci90),
                p_text(p.p_value),
                p_text(p.holm_p),
                d.basis(),
                match p.claimed {
                    Claimed::Greater => ">",
                    Claimed::Less => "<",
                },
                p.verdict
            )
            .unwrap();
            match p.seeds_needed {
                Some(s) => {
                    write!(r, "; seeds limit it: the observed μ̂ would need ≈ {s} seeds").unwrap()
                }
                None if p.verdict == Verdict::Inconclusive
                    && p.dominant == Some(Factor::Seeds)
                    && toward(p) =>
                {
                    r.push_str("; seeds dominate, but more seeds alone would not clear 0 at this μ̂")
                }
                None => {}
            }
            if let (Some(x), Some(a)) = (&paper, p.size) {
                write!(
                    r,
                    "; {x}: {}",
                    match a {
                        SizeAnswer::Excluded => "excluded",
                        SizeAnswer::Consistent => "consistent",
                    }
                )
                .unwrap();
            }
            if let Some(e) = p.equivalent {
                write!(
                    r,
                    "; ±δ = ±{}: {}",
                    p.delta,
                    if e { "inside" } else { "not inside" }
                )
                .unwrap();
            }
            for x in &p.sensitivity {
                let d = Summary { mean: x.mean, ..*d };
                write!(r, "; {} {}", x.rule.name(), interval(&d, x.ci95)).unwrap();
            }
            r.push('\n');
        }
        for l in &c.late_shares {
            let d = &l.share;
            write!(
                r,
                "   - {}: {} of {} cells need more than {LATE_EPOCHS} epochs to their own threshold, share {:.3}, 95% {}",
                l.learner,
                l.late,
                l.cells,
                d.mean,
                interval(d, d.ci95),
            )
            .unwrap();
            if l.size.is_some() && d.ci95 == 0.0 {
                r.push_str(" (every cell alike, so the crossed interval has no width)");
            }
            if let Some(a) = l.size {
                write!(
                    r,
                    "; the paper's \"> {LATE_EPOCHS} epochs without meta-learning\" read as most cells: {}",
                    match a {
                        SizeAnswer::Excluded => "excluded",
                        SizeAnswer::Consistent => "consistent",
                    }
                )
                .unwrap();
            }
            r.push('\n');
        }
        if let Some(x) = &c.readout {
            writeln!(
                r,
                "   - read-out sensitivity: at epoch {} (the curves' last) → {}{}",
                x.epoch,
                x.verdict,
                if x.changed {
                    "; **the direction changes with the read-out epoch**"
                } else {
                    "; the same direction"
                }
            )
            .unwrap();
        }
        for n in &c.notes {
            writeln!(r, "   - note: {n}").unwrap();
        }
        r.push('\n');
    }
    r
}
