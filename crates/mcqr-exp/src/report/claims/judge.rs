//! The paper's claims judged on a run's rows.

use cqr_learn::Algorithm::{
    CtdeCql, CtdeCqr, CtdeDqn, ICql, ICqr, IDqn, MCtdeCql, MCtdeCqr, MICql, MICqr,
};
use uav_env::Metric;

use super::parts::{Part, claim, claim_size, decide, part_at, part_of};
use super::types::{
    Claim, LateShare, Measure, ReadoutCheck, RuleInterval, RuleVerdict, SizeAnswer,
};
use crate::report::Results;
use crate::report::analysis::AnalysisPlan;
use crate::report::curves::{LATE_EPOCHS, LATE_MEASURABLE, curve_mean_over, own_threshold_times};
use crate::report::{META_PAIRS, find};
use crate::stats::{Claimed, Rule, Unit, paired};

/// Judges every claim of the paper on `res` under the default analysis plan.
pub fn judge(res: &Results) -> Vec<Claim> {
    judge_with(res, &AnalysisPlan::default())
}

/// Judges every claim of the paper on `res` under `plan`, and gives each claim and
/// comparison its direction and interval under every other rule.
pub fn judge_with(res: &Results, plan: &AnalysisPlan) -> Vec<Claim> {
    let mut claims = judge_once(res, plan, plan.rule);
    for other in Rule::ALL.into_iter().filter(|r| *r != plan.rule) {
        let alt = judge_once(res, plan, other);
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
        .map(|o| {
            crate::report::curves::epochs(o)
                .last()
                .copied()
                .unwrap_or(0)
        })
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
    let alt = judge_once(res, &at_last, plan.rule);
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

/// Judges every claim of the paper on `res` under `plan`, every interval by `rule` alone.
fn judge_once(res: &Results, plan: &AnalysisPlan, rule: Rule) -> Vec<Claim> {
    use Claimed::{Greater, Less};
    use Metric::{NormalizedReturn, ViolationPct};
    let te = plan.readout_epoch;
    // The claim `id` that `a` beats `b` on `m` at epoch `e` (`c`: which side is better),
    // for each pair.
    let pairwise = |id: &str, text: &str, pairs: &[(&str, &str)], m, e, c| {
        let parts = pairs
            .iter()
            .filter_map(|(a, b)| part_at(res, a, b, m, e, c, rule))
            .collect();
        claim(id, text, parts, Vec::new(), plan)
    };
    let mut out = vec![
        // 1. Meta-learning adapts faster (Fig. 1), judged on the curves.
        adapts_faster(res, plan, rule),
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
            &CTDE_VS_INDEPENDENT,
            NormalizedReturn,
            te,
            Greater,
        ),
        // 3. CQR lowers violations.
        pairwise(
            "cqr-fewer-violations",
            "The distributional CQR learners enter the risk region less than the CQL ones (violation %; paper 3.79% for M-CTDE-CQR vs 12.20% for CTDE-CQR)",
            &CQR_VS_CQL,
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
        meta_lowers_aoi_power(res, te, plan, rule),
        // 4. DQN fails offline.
        pairwise(
            "dqn-fails-offline",
            "Offline DQN fails (distributional shift): the conservative learners beat it (return)",
            &CONSERVATIVE_VS_DQN,
            NormalizedReturn,
            te,
            Greater,
        ),
        // 4b. CQL fails where CQR works (the paper's Fig. 1).
        pairwise(
            "cqr-beats-cql",
            "The CQR learners beat the CQL ones (return; the paper's Fig. 1)",
            &CQR_VS_CQL,
            NormalizedReturn,
            te,
            Greater,
        ),
        // 5. M-CTDE-CQR best of Table I.
        m_ctde_cqr_best(res, te, plan, rule),
    ];
    // 6. Acting on CVaR (motivated by the paper, never evaluated there).
    if let Some(beta) = res.config.meta_test.cvar_rows_beta {
        out.push(cvar_acting_safer(res, te, beta, plan, rule));
    }
    decide(&mut out);
    out
}

/// Meta-CQR lowers AoI and transmit power against plain CQR at epoch `te` (Table I).
fn meta_lowers_aoi_power(res: &Results, te: usize, plan: &AnalysisPlan, rule: Rule) -> Claim {
    use Claimed::Less;
    use Metric::{Aoi, PowerDbm};
    let parts = [Aoi, PowerDbm]
        .into_iter()
        .flat_map(|m| {
            META_PAIRS
                .iter()
                .filter_map(move |(a, b)| part_at(res, a, b, m, te, Less, rule))
        })
        .collect();
    claim(
        "meta-lowers-aoi-power",
        "The meta-learned initialisation lowers AoI and transmit power against a random one (Table I: AoI 10.87 vs 18.845, 8.32 vs 16.26; power 3.79 vs 5.94, 2.87 vs 4.89 dBm)",
        parts,
        Vec::new(),
        plan,
    )
}

/// The CQR learners against the CQL ones, pair by pair.
const CQR_VS_CQL: [(&str, &str); 4] = [
    (ICqr.label(), ICql.label()),
    (CtdeCqr.label(), CtdeCql.label()),
    (MICqr.label(), MICql.label()),
    (MCtdeCqr.label(), MCtdeCql.label()),
];

/// CTDE learners against their independent counterparts.
const CTDE_VS_INDEPENDENT: [(&str, &str); 3] = [
    (MCtdeCqr.label(), MICqr.label()),
    (CtdeCqr.label(), ICqr.label()),
    (CtdeCql.label(), ICql.label()),
];

/// The conservative learners against offline DQN.
const CONSERVATIVE_VS_DQN: [(&str, &str); 4] = [
    (ICqr.label(), IDqn.label()),
    (CtdeCqr.label(), CtdeDqn.label()),
    (ICql.label(), IDqn.label()),
    (CtdeCql.label(), CtdeDqn.label()),
];

/// One Fig. 1 area of a meta pair: the paired mean return over the evaluated epochs of
/// `[first, last]`, or a note saying why there is none.
fn area_part(
    (m, mo): (&str, &crate::meta_test::EvalOutput),
    (b, bo): (&str, &crate::meta_test::EvalOutput),
    [first, last]: [usize; 2],
    what: &str,
    notes: &mut Vec<String>,
    rule: Rule,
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
    Some(part_of(m, b, measure, Claimed::Greater, (&xm, &xb), rule))
}

/// Fig. 1's claim on the curves: for each meta pair, the paired mean return over the
/// plan's early window (epochs 1–5) and over its area (1–20), and the epochs to each
/// cell's own threshold, and the share of the plain learner's late cells.
fn adapts_faster(res: &Results, plan: &AnalysisPlan, rule: Rule) -> Claim {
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
            rule,
        ));
        parts.extend(area_part(
            (m, mo),
            (b, bo),
            plan.area_window,
            "area",
            &mut notes,
            rule,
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
            late.push(late_share(b, &tb, rule));
        }
        let measure = Measure::EpochsToOwnThreshold {
            plateau_epochs: tb.plateau_epochs.clone(),
            last_epoch: tb.last_epoch,
        };
        parts.push(part_of(
            m,
            b,
            measure,
            Claimed::Less,
            (&tm.times, &tb.times),
            rule,
        ));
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
fn late_share(plain: &str, t: &crate::report::curves::CellTimes, rule: Rule) -> LateShare {
    let lateness: Vec<(Unit, f64)> = t
        .times
        .iter()
        .map(|(u, x)| (*u, f64::from(u8::from(*x > LATE_EPOCHS as f64))))
        .collect();
    let zeros: Vec<(Unit, f64)> = t.times.iter().map(|(u, _)| (*u, 0.0)).collect();
    let share = paired(&lateness, &zeros, rule);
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
fn m_ctde_cqr_best(res: &Results, te: usize, plan: &AnalysisPlan, rule: Rule) -> Claim {
    use Claimed::{Greater, Less};
    use Metric::{Aoi, NormalizedCvar, NormalizedReturn, PowerDbm};
    let mut parts = Vec::new();
    for other in [ICqr.label(), MICqr.label(), CtdeCqr.label()] {
        for (m, c) in [
            (NormalizedReturn, Greater),
            (NormalizedCvar, Greater),
            (Aoi, Less),
            (PowerDbm, Less),
        ] {
            parts.extend(part_at(res, MCtdeCqr.label(), other, m, te, c, rule));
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
fn cvar_acting_safer(
    res: &Results,
    te: usize,
    beta: f64,
    plan: &AnalysisPlan,
    rule: Rule,
) -> Claim {
    let labels = [
        ICqr.label(),
        CtdeCqr.label(),
        MICqr.label(),
        MCtdeCqr.label(),
    ];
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
                rule,
            )
        })
        .collect();
    parts.extend(labels.iter().filter_map(|a| {
        part_at(
            res,
            &label(a),
            a,
            Metric::ViolationPct,
            te,
            Claimed::Less,
            rule,
        )
    }));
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
