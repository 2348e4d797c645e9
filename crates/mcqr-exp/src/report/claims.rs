//! The paper's claims, each judged on paired differences over the (test task, seed)
//! cells by the crossed rule of [`crate::stats`]: *supported* when every comparison's 95%
//! interval excludes 0 the claimed way, *contradicted* when some comparison's Bonferroni
//! interval (level 1 − 0.05/k for a claim of k comparisons) excludes 0 the other way,
//! *inconclusive* otherwise. Nothing else.

use std::fmt::Write as _;

use serde::{Deserialize, Serialize};
use uav_env::Metric;

use super::curves::{Threshold, curve_mean, epochs_to};
use super::{find, rows_at, units_of};
use crate::report::Results;
use crate::stats::{
    Claimed, Factor, Rule, Summary, Unit, Verdict, bonferroni_level, current_rule, paired,
    with_rule,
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
    /// Fine-tune epochs until the cell's curve first reaches the common threshold, censored
    /// at the last epoch + 1.
    EpochsToThreshold {
        /// The threshold and how it was built.
        threshold: Threshold,
        /// Cells of a that never reached it (censored).
        censored_a: usize,
        /// Cells of b that never reached it.
        censored_b: usize,
    },
}

impl Measure {
    /// Short name, the same in every configuration (`epoch 20`, `mean over epochs 1–20`,
    /// `epochs to threshold`).
    pub fn name(&self) -> String {
        match self {
            Measure::AtEpoch { epoch } => format!("epoch {epoch}"),
            Measure::CurveMean { epochs } => match (epochs.first(), epochs.last()) {
                (Some(a), Some(b)) => format!("mean over epochs {a}–{b}"),
                _ => "mean over no epoch".into(),
            },
            Measure::EpochsToThreshold { .. } => "epochs to threshold".into(),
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
    /// Half-width of the Bonferroni interval (level 1 − 0.05/k).
    pub bonferroni_ci: f64,
    /// Which factor dominates the variance of μ̂ (none without an interval).
    pub dominant: Option<Factor>,
    /// Where seeds limit an inconclusive comparison whose μ̂ points the claimed way: the
    /// seeds with which that μ̂ would make the 95% interval exclude 0
    /// ([`Summary::seeds_needed`]).
    pub seeds_needed: Option<usize>,
    /// The treatment differs once per seed (meta against plain, CTDE against
    /// independent) and there are fewer than 3 seeds: the estimate is printed with "needs
    /// ≥ 3 seeds" instead of an interval, and the verdict is inconclusive.
    #[serde(default)]
    pub needs_seeds: bool,
    /// Its verdict ([`Verdict::of_part`]).
    pub verdict: Verdict,
    /// The same comparison under the other interval rules (the sensitivity column).
    #[serde(default)]
    pub sensitivity: Vec<RuleInterval>,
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
    /// The verdict over all parts ([`Verdict::all`]).
    pub verdict: Verdict,
    /// Context that is not part of the verdict.
    pub notes: Vec<String>,
    /// The verdict under each other interval rule (the sensitivity column).
    #[serde(default)]
    pub sensitivity: Vec<RuleVerdict>,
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

fn claim(id: &str, text: &str, parts: Vec<Part>, notes: Vec<String>) -> Claim {
    let k = parts.len();
    let parts: Vec<Comparison> = parts
        .into_iter()
        .map(|p| {
            let needs_seeds = per_seed_treatment(&p.a, &p.b)
                && p.diff.n > 0
                && p.diff.seeds < MIN_SEEDS;
            let verdict = if needs_seeds {
                Verdict::Inconclusive
            } else {
                Verdict::of_part(&p.diff, p.claimed, k)
            };
            let dominant = p.diff.dominant();
            let toward = match p.claimed {
                Claimed::Greater => p.diff.mean > 0.0,
                Claimed::Less => p.diff.mean < 0.0,
            };
            let seeds_needed = if !needs_seeds
                && verdict == Verdict::Inconclusive
                && dominant == Some(Factor::Seeds)
                && toward
            {
                    p.diff.seeds_needed()
                } else {
                    None
                };
            Comparison {
                bonferroni_ci: p.diff.half_width(bonferroni_level(k)),
                a: p.a,
                b: p.b,
                metric: p.metric,
                measure: p.measure,
                claimed: p.claimed,
                diff: p.diff,
                k,
                dominant,
                seeds_needed,
                needs_seeds,
                verdict,
                sensitivity: Vec::new(),
            }
        })
        .collect();
    let verdict = Verdict::all(&parts.iter().map(|c| c.verdict).collect::<Vec<_>>());
    Claim {
        id: id.into(),
        text: text.into(),
        parts,
        verdict,
        notes,
        sensitivity: Vec::new(),
    }
}

/// The pairs of Fig. 1 and of Table I's meta claims: (meta, plain).
const META_PAIRS: [(&str, &str); 2] = [("M-I-CQR", "I-CQR"), ("M-CTDE-CQR", "CTDE-CQR")];

/// Judges every claim of the paper on `res` under this thread's rule
/// ([`crate::stats::current_rule`]), and gives each claim and comparison its verdict and
/// interval under every other rule.
pub fn judge(res: &Results) -> Vec<Claim> {
    let rule = current_rule();
    let mut claims = judge_once(res);
    for other in Rule::ALL.into_iter().filter(|r| *r != rule) {
        let alt = with_rule(other, || judge_once(res));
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
    claims
}

/// Judges every claim of the paper on `res` under this thread's rule alone.
fn judge_once(res: &Results) -> Vec<Claim> {
    use Claimed::{Greater, Less};
    use Metric::{NormalizedReturn, ViolationPct};
    let te = res.config.meta_test.table_epoch;
    // The claim `id` that `a` beats `b` on `m` at epoch `e` (`c`: which side is better),
    // for each pair.
    let pairwise = |id: &str, text: &str, pairs: &[(&str, &str)], m, e, c| {
        let parts = pairs
            .iter()
            .filter_map(|(a, b)| part_at(res, a, b, m, e, c))
            .collect();
        claim(id, text, parts, Vec::new())
    };
    let cqr_vs_cql = [
        ("I-CQR", "I-CQL"),
        ("CTDE-CQR", "CTDE-CQL"),
        ("M-I-CQR", "M-I-CQL"),
        ("M-CTDE-CQR", "M-CTDE-CQL"),
    ];
    let mut out = vec![
        // 1. Meta-learning adapts faster (Fig. 1), judged on the curves.
        adapts_faster(res),
        // 1a. Table I's ordering at the table epoch.
        pairwise(
            "meta-beats-plain",
            &format!(
                "After {te} fine-tune epochs the meta-learned initialisation beats a random one (return, Table I)"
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
        m_ctde_cqr_best(res, te),
    ];
    // 6. Acting on CVaR (motivated by the paper, never evaluated there).
    if let Some(beta) = res.config.meta_test.cvar_rows_beta {
        out.push(cvar_acting_safer(res, te, beta));
    }
    out
}

/// Fig. 1's claim on the curves: for each meta pair, the paired mean return over fine-tune
/// epochs 1–20 and the epochs to the plain learner's common threshold.
fn adapts_faster(res: &Results) -> Claim {
    let mut parts = Vec::new();
    let mut notes = Vec::new();
    for (m, b) in META_PAIRS {
        let (Some(mo), Some(bo)) = (find(&res.main, m), find(&res.main, b)) else {
            continue;
        };
        let ((xm, used), (xb, _)) = (curve_mean(mo), curve_mean(bo));
        if used.len() == 1 {
            // One epoch is a point, not an area: the same comparison as Table I's.
            notes.push(format!(
                "{m} vs {b}: no area: the curves are evaluated at only one epoch of 1–{} ({:?}; `meta_test.curve_points`), so Fig. 1's claim is not judged on them",
                super::curves::AUC_LAST,
                used
            ));
        } else if !used.is_empty() {
            if used.last() != Some(&super::curves::AUC_LAST) {
                notes.push(format!(
                    "{m} vs {b}: the curves end before epoch {}, so the area is over epochs {:?}",
                    super::curves::AUC_LAST,
                    used
                ));
            }
            let measure = Measure::CurveMean { epochs: used };
            parts.push(part_of(m, b, measure, Claimed::Greater, &xm, &xb));
        }
        let thr = match Threshold::of(bo) {
            Ok(thr) => thr,
            Err(why) => {
                notes.push(format!("{m} vs {b}: no epochs to threshold: {why}"));
                continue;
            }
        };
        let ((tm, cm), (tb, cb)) = (epochs_to(mo, &thr), epochs_to(bo, &thr));
        notes.push(format!(
            "{m} vs {b}: common threshold {:.4} = {:.4} + 0.95 · ({:.4} − {:.4}), from {b}'s epoch-0 level to its plateau over epochs {:?}; {cm} of {} cells of {m} and {cb} of {} of {b} never reach it and count as last epoch + 1",
            thr.value,
            thr.start,
            thr.plateau,
            thr.start,
            thr.plateau_epochs,
            tm.len(),
            tb.len()
        ));
        let measure = Measure::EpochsToThreshold {
            threshold: thr,
            censored_a: cm,
            censored_b: cb,
        };
        parts.push(part_of(m, b, measure, Claimed::Less, &tm, &tb));
    }
    claim(
        "meta-adapts-faster",
        "Meta-learning adapts faster (Fig. 1: meta converges in ≈ 20 epochs, > 50 without): a higher mean return over fine-tune epochs 1–20, and fewer epochs to the common threshold",
        parts,
        notes,
    )
}

/// M-CTDE-CQR against each other algorithm of Table I on return, CVaR, AoI and power.
fn m_ctde_cqr_best(res: &Results, te: usize) -> Claim {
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
    )
}

/// Acting on CVaR_β against acting on the mean, for each CQR learner: CVaR of the return
/// and violations.
fn cvar_acting_safer(res: &Results, te: usize, beta: f64) -> Claim {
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
    )
}

/// How a report states the rule behind the verdicts.
pub fn rule_text() -> String {
    format!(
        "Each comparison is a paired difference a − b per (test task, seed) cell, with the {} (rule `{}`; one seed: the one-way interval over tasks; one task: over seeds). A comparison whose treatment is made once per seed (a meta learner against a plain one, CTDE against independent) needs ≥ {MIN_SEEDS} seeds: with fewer it shows its estimate and no interval, and counts as inconclusive. A claim of k comparisons is *supported* when every comparison's 95% interval excludes 0 the claimed way, *contradicted* when some comparison's Bonferroni interval (level 1 − 0.05/k) excludes 0 the other way, *inconclusive* otherwise. Each line shows μ̂, the 95% interval, the Bonferroni interval, T × S, ν (the effective ν of the interval: t_ν·√V equals its half-width), the factor whose estimated variance component contributes more to the variance of μ̂ (σ̂²_task/T against σ̂²_seed/S; residual when both are estimated at 0), and the 95% interval under each other rule (the sensitivity column; the claim's verdict under each follows its own). Where seeds dominate an inconclusive comparison whose μ̂ points the claimed way, it gives the smallest number of seeds S′ with which that μ̂ would clear 0 under the same rule, the task part and the variance per seed as estimated.",
        crate::stats::current_rule().words(),
        crate::stats::current_rule().name()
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

/// The claims as the report's markdown list.
pub fn markdown(claims: &[Claim]) -> String {
    let mut r = format!(
        "{}

",
        rule_text()
    );
    for (k, c) in claims.iter().enumerate() {
        let others: Vec<String> = c
            .sensitivity
            .iter()
            .map(|x| format!("{} {}", x.rule.name(), x.verdict))
            .collect();
        writeln!(
            r,
            "{}. *{}* — **{}**{}.",
            k + 1,
            c.text,
            c.verdict,
            if others.is_empty() {
                String::new()
            } else {
                format!(" (other rules: {})", others.join(", "))
            }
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
            if p.needs_seeds {
                writeln!(
                    r,
                    "   - {} − {} ({}, {}): μ̂ = {mean}; {} tasks × {} seeds: **needs ≥ {MIN_SEEDS} seeds** (the treatment is made once per seed), no interval → {}",
                    p.a,
                    p.b,
                    p.metric.label(),
                    p.measure.name(),
                    d.tasks,
                    d.seeds,
                    p.verdict
                )
                .unwrap();
                continue;
            }
            write!(
                r,
                "   - {} − {} ({}, {}): μ̂ = {mean}, 95% {}, Bonferroni {:.2}% {}; {}; claimed {} 0 → {}",
                p.a,
                p.b,
                p.metric.label(),
                p.measure.name(),
                interval(d, d.ci95),
                100.0 * bonferroni_level(p.k),
                interval(d, p.bonferroni_ci),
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
            for x in &p.sensitivity {
                let d = Summary {
                    mean: x.mean,
                    ..*d
                };
                write!(r, "; {} {}", x.rule.name(), interval(&d, x.ci95)).unwrap();
            }
            r.push('\n');
        }
        for n in &c.notes {
            writeln!(r, "   - note: {n}").unwrap();
        }
        r.push('\n');
    }
    r
}
