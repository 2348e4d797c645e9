//! Whether a change of settings changes meta − plain: the paired difference-in-differences of
//! two runs on the same test tasks and seeds (`mcqr-cli compare BASE OTHER…`).
//!
//! For a meta learner M and its plain counterpart P, each run gives per (task, seed) cell
//! d = M − P (a return at the read-out epoch, or a mean over a window of epochs). Another run
//! of the same tasks and seeds under other settings gives d′; the change of the gap is the
//! crossed interval ([`crate::stats`], the analysis plan's rule) of d′ − d over the cells both
//! runs have. Never one run's interval against another's. Across the rows of a comparison
//! (every other run × pair × measure) the p-values the intervals imply are adjusted by
//! Benjamini–Hochberg (the false-discovery rate at 5%), and an omnibus test asks whether any
//! row changes the gap at all: the Bonferroni global test, min(1, m · min p), valid whatever
//! the rows' dependence. Meta − plain is a treatment made once per seed, so a row needs ≥ 3
//! seeds for an interval, as in the claims.

use std::path::Path;

use anyhow::{Context, Result, bail};
use serde::Serialize;

use super::analysis::{AnalysisPlan, CitedPlan};
use super::curves::curve_mean_over;
use super::{META_PAIRS, Results, find, read_run, rows_at, units_of};
use crate::stats::{Summary, Unit, paired_differences};
use uav_env::Metric;

/// Fewest seeds for an interval of a per-seed treatment (as the claims).
const MIN_SEEDS: usize = 3;

/// One row: how much a run's meta − plain gap differs from the base run's.
#[derive(Debug, Clone, Serialize)]
pub struct DidRow {
    /// The other run (its directory name).
    pub run: String,
    /// The meta learner and its plain counterpart.
    pub pair: (String, String),
    /// What is compared (`return at epoch 20`, `mean return over epochs 1–5`).
    pub measure: String,
    /// The base run's meta − plain, and the other's (means over the shared cells).
    pub base_gap: f64,
    /// The other run's meta − plain.
    pub other_gap: f64,
    /// The crossed interval of (other − base) over the shared cells.
    pub did: Summary,
    /// Its two-sided p-value (NaN without an interval).
    pub p: f64,
    /// Benjamini–Hochberg's adjusted p-value over the rows.
    pub q: f64,
    /// Fewer than 3 seeds: an estimate, no interval.
    pub needs_seeds: bool,
}

/// The whole comparison.
#[derive(Debug, Clone, Serialize)]
pub struct Did {
    /// The base run.
    pub base: String,
    /// The rule of the intervals.
    pub rule: String,
    /// Every row.
    pub rows: Vec<DidRow>,
    /// The omnibus p-value (Bonferroni global test over the rows with an interval).
    pub omnibus_p: f64,
    /// The rows it is over.
    pub omnibus_rows: usize,
}

/// Benjamini–Hochberg's adjusted p-values (NaN stays NaN and does not count).
pub fn benjamini_hochberg(ps: &[f64]) -> Vec<f64> {
    let mut idx: Vec<usize> = (0..ps.len()).filter(|&i| ps[i].is_finite()).collect();
    idx.sort_by(|&a, &b| ps[a].total_cmp(&ps[b]).then(a.cmp(&b)));
    let m = idx.len();
    let mut out = vec![f64::NAN; ps.len()];
    let mut run = 1.0f64;
    for (rank, &i) in idx.iter().enumerate().rev() {
        run = run.min(ps[i] * m as f64 / (rank + 1) as f64).min(1.0);
        out[i] = run;
    }
    out
}

/// meta − plain per cell of `res` under `measure` (`None`: the read-out epoch; `Some((a,
/// b))`: the mean over epochs a–b), or why there is none.
fn gap_cells(
    res: &Results,
    pair: (&str, &str),
    measure: Option<(usize, usize)>,
    readout: usize,
) -> Result<Vec<(Unit, f64)>> {
    let (Some(m), Some(p)) = (find(&res.main, pair.0), find(&res.main, pair.1)) else {
        bail!("no {} or no {} evaluation", pair.0, pair.1);
    };
    let cells = |o| -> Result<Vec<(Unit, f64)>> {
        Ok(match measure {
            None => units_of(&rows_at(o, readout), Metric::NormalizedReturn),
            Some((a, b)) => {
                let (cells, used) = curve_mean_over(o, a, b);
                if used.len() != b - a + 1 {
                    bail!("its curves do not have every epoch of {a}–{b}");
                }
                cells
            }
        })
    };
    Ok(paired_differences(&cells(m)?, &cells(p)?))
}

/// The difference-in-differences of every run of `others` against `base` (directories with
/// rows), for both pairs, at the plan's read-out epoch and over its early window, under the
/// plan's rule.
pub fn compare(base: &Path, others: &[&Path], plan: &AnalysisPlan) -> Result<Did> {
    for d in std::iter::once(&base).chain(others) {
        if !d.is_dir() {
            bail!(
                "compare {}: not a directory (a finished run with rows)",
                d.display()
            );
        }
    }
    let b = read_run(base).with_context(|| format!("{}", base.display()))?;
    let name = |p: &Path| {
        p.file_name().map_or_else(
            || p.display().to_string(),
            |n| n.to_string_lossy().into_owned(),
        )
    };
    let [w0, w1] = plan.early_window;
    let measures: [(String, Option<(usize, usize)>); 2] = [
        (format!("return at epoch {}", plan.readout_epoch), None),
        (format!("mean return over epochs {w0}–{w1}"), Some((w0, w1))),
    ];
    let mut rows = Vec::new();
    {
        for other in others {
            let o = read_run(other).with_context(|| format!("{}", other.display()))?;
            for (mname, measure) in &measures {
                for pair in META_PAIRS {
                    let (Ok(gb), Ok(go)) = (
                        gap_cells(&b, pair, *measure, plan.readout_epoch),
                        gap_cells(&o, pair, *measure, plan.readout_epoch),
                    ) else {
                        continue;
                    };
                    let diff = paired_differences(&go, &gb);
                    let did = Summary::of_units(&diff, plan.rule);
                    let mean_of = |c: &[(Unit, f64)]| {
                        let shared: Vec<f64> = c
                            .iter()
                            .filter(|(u, _)| diff.iter().any(|(v, _)| v == u))
                            .map(|(_, x)| *x)
                            .collect();
                        shared.iter().sum::<f64>() / shared.len().max(1) as f64
                    };
                    let needs_seeds = did.seeds < MIN_SEEDS;
                    rows.push(DidRow {
                        run: name(other),
                        pair: (pair.0.into(), pair.1.into()),
                        measure: mname.clone(),
                        base_gap: mean_of(&gb),
                        other_gap: mean_of(&go),
                        p: if needs_seeds { f64::NAN } else { did.p_value() },
                        did,
                        q: f64::NAN,
                        needs_seeds,
                    });
                }
            }
        }
    }
    if rows.is_empty() {
        bail!(
            "no comparison: the runs share no (task, seed) cell of {} and {}",
            META_PAIRS[0].0,
            META_PAIRS[1].0
        );
    }
    let ps: Vec<f64> = rows.iter().map(|r| r.p).collect();
    for (r, q) in rows.iter_mut().zip(benjamini_hochberg(&ps)) {
        r.q = q;
    }
    let tested: Vec<f64> = ps.iter().copied().filter(|p| p.is_finite()).collect();
    let omnibus_p = match tested.iter().copied().reduce(f64::min) {
        Some(p) => (p * tested.len() as f64).min(1.0),
        None => f64::NAN,
    };
    Ok(Did {
        base: name(base),
        rule: plan.rule.name().into(),
        rows,
        omnibus_p,
        omnibus_rows: tested.len(),
    })
}

impl Did {
    /// The comparison as markdown, headed by the plan it is judged under.
    pub fn text(&self, plan: &CitedPlan) -> String {
        format!(
            "Under the analysis plan {}.\n\n{}",
            plan.cite(),
            self.markdown()
        )
    }

    /// Writes `text` (its [`Did::text`]) to `out` and the rows as JSON beside it (`out`
    /// with the extension `.json`), both or neither; a file there that holds something else
    /// is replaced only with `force`.
    pub fn write(&self, text: &str, out: &Path, force: bool) -> Result<()> {
        let json_text =
            serde_json::to_string_pretty(self).context("serializing the comparison")? + "\n";
        let json = out.with_extension("json");
        let files = [
            (out, text.as_bytes()),
            (json.as_path(), json_text.as_bytes()),
        ];
        crate::io::write_atomic_replacing(&files, force)
    }

    /// The comparison as a markdown table with its method and omnibus line.
    pub fn markdown(&self) -> String {
        let mut t = format!(
            "Difference-in-differences against `{}`: per (task, seed) cell, (meta − plain) of the other run minus (meta − plain) of `{}`, over the cells both have; mean ± 95% interval by the crossed rule `{}`; q: Benjamini–Hochberg over the rows with an interval. A row needs ≥ {MIN_SEEDS} seeds for an interval (meta − plain is made once per seed).\n\n",
            self.base, self.base, self.rule
        );
        t.push_str("| run | pair | measure | gap in base | gap in run | change of the gap | T × S | p | q (BH) |\n");
        t.push_str("|---|---|---|---:|---:|---:|---|---:|---:|\n");
        let num = |x: f64| {
            if x.is_finite() {
                format!("{x:.3}")
            } else {
                "—".into()
            }
        };
        for r in &self.rows {
            let change = if r.needs_seeds {
                format!("{:+.3} (needs ≥ {MIN_SEEDS} seeds)", r.did.mean)
            } else {
                format!("{:+.3} ± {:.3}", r.did.mean, r.did.ci95)
            };
            t.push_str(&format!(
                "| {} | {} − {} | {} | {:+.3} | {:+.3} | {} | {} × {} | {} | {} |\n",
                r.run,
                r.pair.0,
                r.pair.1,
                r.measure,
                r.base_gap,
                r.other_gap,
                change,
                r.did.tasks,
                r.did.seeds,
                num(r.p),
                num(r.q)
            ));
        }
        t.push_str(&format!(
            "\nOmnibus (does any row change meta − plain?), the Bonferroni global test min(1, m · min p) over {} row(s) with an interval: p = {}.\n",
            self.omnibus_rows,
            num(self.omnibus_p)
        ));
        t
    }
}

#[cfg(test)]
mod tests {
    use super::benjamini_hochberg;

    #[test]
    fn benjamini_hochberg_steps_up() {
        let q = benjamini_hochberg(&[0.01, 0.04, f64::NAN, 0.03, 0.5]);
        // m = 4: sorted 0.01, 0.03, 0.04, 0.5 → 0.04, 0.0533, 0.0533, 0.5.
        let want = [0.04, 0.16 / 3.0, f64::NAN, 0.16 / 3.0, 0.5];
        for (a, b) in q.iter().zip(want) {
            assert!((a.is_nan() && b.is_nan()) || (a - b).abs() < 1e-12, "{q:?}");
        }
    }
}
