//! The claims as text: the rule, each comparison and the claims table of `report.md`.

use std::fmt::Write as _;

use super::types::{
    Claim, ClaimEquivalence, ClaimSize, Comparison, LateShare, MIN_SEEDS, SizeAnswer,
};
use crate::report::analysis::AnalysisPlan;
use crate::report::curves::{LATE_EPOCHS, LATE_MEASURABLE};
use crate::stats::{Claimed, Factor, Summary, Verdict};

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
            part_line(&mut r, p);
        }
        for l in &c.late_shares {
            late_share_line(&mut r, l);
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

/// One comparison's line: estimate, intervals, p-values, basis and verdict, then what
/// limits it, the paper's size, equivalence and the other rules' intervals.
fn part_line(r: &mut String, p: &Comparison) {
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
        return;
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
        Some(s) => write!(r, "; seeds limit it: the observed μ̂ would need ≈ {s} seeds").unwrap(),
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

/// One learner's share of cells later than the paper's epochs to threshold.
fn late_share_line(r: &mut String, l: &LateShare) {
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
