//! A claim from its parts: each part's comparison at the read-out, the paper's size and δ, and the decision over the family.

use uav_env::Metric;

use super::types::{
    Claim, ClaimEquivalence, ClaimSize, Comparison, MIN_SEEDS, Measure, PaperSize, SizeAnswer,
    per_seed_treatment,
};
use crate::report::Results;
use crate::report::analysis::AnalysisPlan;
use crate::report::curves::LATE_MEASURABLE;
use crate::report::table::{COLUMNS, PAPER_TABLE1};
use crate::report::{find, rows_at, units_of};
use crate::stats::{Claimed, Factor, Rule, Summary, Unit, Verdict, holm, paired};

/// A comparison before the claim's k is known.
pub(super) struct Part {
    a: String,
    b: String,
    metric: Metric,
    measure: Measure,
    claimed: Claimed,
    diff: Summary,
}

pub(super) fn part_at(
    res: &Results,
    a: &str,
    b: &str,
    metric: Metric,
    epoch: usize,
    claimed: Claimed,
    rule: Rule,
) -> Option<Part> {
    let (oa, ob) = (find(&res.main, a)?, find(&res.main, b)?);
    let diff = paired(
        &units_of(&rows_at(oa, epoch), metric),
        &units_of(&rows_at(ob, epoch), metric),
        rule,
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

pub(super) fn part_of(
    a: &str,
    b: &str,
    measure: Measure,
    claimed: Claimed,
    (xa, xb): (&[(Unit, f64)], &[(Unit, f64)]),
    rule: Rule,
) -> Part {
    Part {
        a: a.into(),
        b: b.into(),
        metric: Metric::NormalizedReturn,
        measure,
        claimed,
        diff: paired(xa, xb, rule),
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

pub(super) fn claim(
    id: &str,
    text: &str,
    parts: Vec<Part>,
    notes: Vec<String>,
    plan: &AnalysisPlan,
) -> Claim {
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
pub(super) fn claim_size(
    with_paper: usize,
    answered: &[SizeAnswer],
) -> (ClaimSize, (usize, usize)) {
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
pub(super) fn decide(claims: &mut [Claim]) {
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
