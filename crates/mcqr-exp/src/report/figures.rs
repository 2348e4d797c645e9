//! The figures: Fig. 1 (return vs fine-tune epoch), Fig. 2a (dataset size), Fig. 2b
//! (number of train tasks) and Fig. 2c (AoI vs power as λ changes: the λ sweep).

use std::fmt::Write as _;
use std::path::Path;

use anyhow::Result;
use uav_env::Metric;

use super::plot::{Series, XySeries, line_chart, xy_chart};
use super::{SWEEP_PAIR, agg, find, is_meta_label, rows_at};
use crate::io::write_atomic;
use crate::meta_test::{EvalAlgo, EvalOutput, ScoreRow};
use crate::report::Results;
use crate::stats::{Rule, Summary};

/// Normalized-return curve of one evaluation over its evaluated fine-tune epochs.
pub fn curve(o: &EvalOutput, rule: Rule) -> Series {
    let mut ser = Series::new(&o.table.algo);
    let mut epochs: Vec<usize> = o.rows.iter().map(|r| r.epoch).collect();
    epochs.sort_unstable();
    epochs.dedup();
    for e in epochs {
        ser.push(
            e as f64,
            agg(&rows_at(o, e), Metric::NormalizedReturn, rule),
        );
    }
    ser.dashed = matches!(o.config.algo, EvalAlgo::Baseline(_));
    ser
}

/// Fig. 1's panels: file stem, label, the family of learners it draws, and whether that is the independent one.
const FIG1: [(&str, &str, &str, bool); 2] = [
    ("fig1a_independent", "Fig. 1a", "independent", true),
    ("fig1b_ctde", "Fig. 1b", "CTDE", false),
];

/// The markdown of the figures with their captions: the Fig. 1 panels written (`fig1`,
/// stems as [`write_curves`] returns them) and, with `sweeps`, Fig. 2.
pub fn captions(fig1: &[&str], sweeps: bool) -> String {
    let mut r = String::new();
    let panels = FIG1
        .iter()
        .filter(|(f, ..)| fig1.contains(f))
        .map(|(f, label, family, _)| {
            (
                *f,
                format!(
                    "{label}: normalized return vs fine-tune epoch, {family} learners; 95% bands (crossed tasks × seeds)"
                ),
            )
        });
    let sweep_figs = [
        (
            "fig2a_dataset_size",
            "Fig. 2a: effect of the fine-tune dataset size",
        ),
        (
            "fig2b_train_tasks",
            "Fig. 2b: effect of the number of meta-train tasks (0 = random init)",
        ),
        (
            "fig2c_aoi_power",
            "Fig. 2c: AoI vs transmit power as λ changes, one point per λ of the sweep",
        ),
    ]
    .into_iter()
    .filter(|_| sweeps)
    .map(|(f, c)| (f, c.to_string()));
    for (f, cap) in panels.chain(sweep_figs) {
        let _ = writeln!(
            r,
            "![{cap}](figures/{f}.png)\n\n{cap} ([SVG](figures/{f}.svg)).\n"
        );
    }
    r
}

/// The report's section on the λ sweep.
pub fn sweep_section(res: &Results, sweep: &[SweepPoint], rule: Rule) -> String {
    let p = &res.config;
    let f = &p.figures;
    let mut r = format!(
        "### Fig. 2c: the λ sweep\n\nNumbers: [fig2c_lambda.csv](fig2c_lambda.csv). The first {} test layout(s) (device cells, risk region) with λ set to each of {:?}; datasets collected as for the test tasks (`{}`, {} + {} transitions, the same per-layout seeds), then M-CTDE-CQR (meta-learned θ) and CTDE-CQR (random init) fine-tuned {} epochs, {} episodes, {} seed(s). Mean ± 95% CI over the layout × seed evaluations (n per point below).\n\n",
        f.lambda_tasks,
        f.lambdas,
        p.data.behaviour,
        p.data.support,
        p.data.query,
        f.fig2_epochs,
        p.meta_test.episodes,
        p.meta_test.seeds,
    );
    r.push_str(&sweep_md(sweep));
    let _ = writeln!(r, "\n{}\n", sweep_trend(sweep, rule));
    r
}

/// Writes Fig. 1 (the fine-tune curves) under `figures/`: a panel for each family of
/// learners the run evaluates (independent, CTDE), none for a family it leaves out. Returns
/// the stems of the panels written.
pub fn write_curves(out: &Path, res: &Results, rule: Rule) -> Result<Vec<&'static str>> {
    let figs = out.join("figures");
    std::fs::create_dir_all(&figs)?;

    // Each panel: its curves (each cell's time to its own threshold is judged in the
    // claims; a common line would not show it). The baselines are drawn in both.
    let group = |independent: bool| -> (Vec<Series>, bool) {
        let outs: Vec<_> = res
            .main
            .iter()
            .filter(|o| match o.config.algo {
                EvalAlgo::Baseline(_) => true,
                EvalAlgo::External => false,
                EvalAlgo::Learned(a) => (a.mixer() == cqr_learn::Mixer::Independent) == independent,
            })
            .filter(|o| o.table.algo == o.config.algo.label())
            .collect();
        let learners = outs
            .iter()
            .any(|o| matches!(o.config.algo, EvalAlgo::Learned(_)));
        (outs.into_iter().map(|o| curve(o, rule)).collect(), learners)
    };
    let band = "mean, 95% band: crossed tasks × seeds";
    let mut written = Vec::new();
    for (stem, label, family, independent) in FIG1 {
        let (series, learners) = group(independent);
        if !learners {
            continue;
        }
        line_chart(
            &figs.join(stem),
            &format!("{label}: meta-test, {family}"),
            "fine-tune epoch",
            &format!("normalized return ({band})"),
            &series,
            false,
        )?;
        written.push(stem);
    }
    Ok(written)
}

/// Writes the figures (PNG and SVG under `figures/`) and `fig2c_lambda.csv`; returns the
/// Fig. 1 panels written and the sweep's points for the report.
pub fn write_figures(
    out: &Path,
    res: &Results,
    rule: Rule,
) -> Result<(Vec<&'static str>, Vec<SweepPoint>)> {
    let p = &res.config;
    let fig1 = write_curves(out, res, rule)?;
    let figs = out.join("figures");
    // ---- Fig. 2a: dataset size ----
    let e2 = p.figures.fig2_epochs;
    let mut fig2a = Vec::new();
    for label in SWEEP_PAIR {
        let mut ser = Series::new(label);
        for (r, outs) in &res.sizes {
            if let Some(o) = outs.iter().find(|o| o.config.algo.label() == label) {
                ser.push(
                    *r as f64,
                    agg(&rows_at(o, e2), Metric::NormalizedReturn, rule),
                );
            }
        }
        if let Some(o) = find(&res.main, label) {
            ser.push(
                p.full_rows() as f64,
                agg(&rows_at(o, e2), Metric::NormalizedReturn, rule),
            );
        }
        fig2a.push(ser);
    }
    line_chart(
        &figs.join("fig2a_dataset_size"),
        "Fig. 2a: dataset size",
        "fine-tune transitions per test task",
        &format!("normalized return after {e2} epochs"),
        &fig2a,
        true,
    )?;

    // ---- Fig. 2b: number of train tasks ----
    let mut pts: Vec<(usize, Summary)> = Vec::new();
    if p.figures.task_counts.contains(&0)
        && let Some(o) = find(&res.main, SWEEP_PAIR[1])
    {
        pts.push((0, agg(&rows_at(o, e2), Metric::NormalizedReturn, rule)));
    }
    for (n, o) in &res.task_counts {
        pts.push((*n, agg(&rows_at(o, e2), Metric::NormalizedReturn, rule)));
    }
    if p.figures.task_counts.contains(&p.data.train_tasks)
        && let Some(o) = find(&res.main, SWEEP_PAIR[0])
    {
        pts.push((
            p.data.train_tasks,
            agg(&rows_at(o, e2), Metric::NormalizedReturn, rule),
        ));
    }
    pts.sort_by_key(|(n, _)| *n);
    let mut fig2b = Series::new(&format!("{} (0 = random init)", SWEEP_PAIR[0]));
    for (n, s) in &pts {
        fig2b.push(*n as f64, *s);
    }
    line_chart(
        &figs.join("fig2b_train_tasks"),
        "Fig. 2b: number of train tasks",
        "train tasks (0 = random init)",
        &format!("normalized return after {e2} epochs"),
        std::slice::from_ref(&fig2b),
        true,
    )?;

    // ---- Fig. 2c: AoI vs power as λ changes (the λ sweep) ----
    let sweep = sweep_points(res, rule);
    write_atomic(&out.join("fig2c_lambda.csv"), sweep_csv(&sweep).as_bytes())?;
    let mut fig2c = Vec::new();
    for label in SWEEP_PAIR {
        let maml = is_meta_label(label);
        let mut ser = XySeries::new(&format!(
            "{label} ({})",
            if maml { "with MAML" } else { "without MAML" }
        ));
        ser.dashed = !maml;
        for q in sweep.iter().filter(|q| q.algo == label) {
            ser.push(q.aoi, q.power_dbm, &format!("λ={}", q.lambda));
        }
        fig2c.push(ser);
    }
    xy_chart(
        &figs.join("fig2c_aoi_power"),
        "Fig. 2c: AoI vs power as λ changes",
        &format!("AoI (mean ± 95% CI over test layouts × seeds, epoch {e2})"),
        "transmit power (dBm)",
        &fig2c,
    )?;

    Ok((fig1, sweep))
}

/// One point of the Fig. 2c λ sweep: one method at one λ, at its last fine-tune epoch.
#[derive(Debug, Clone)]
pub struct SweepPoint {
    /// Algorithm label (`M-CTDE-CQR`).
    pub algo: String,
    /// Meta-learned initialisation (with MAML).
    pub maml: bool,
    /// λ.
    pub lambda: f64,
    /// The fine-tune epoch summarised.
    pub epoch: usize,
    /// Distinct test layouts.
    pub tasks: usize,
    /// Distinct seeds.
    pub seeds: usize,
    /// AoI over task × seed evaluations.
    pub aoi: Summary,
    /// Power dBm over the evaluations that transmitted.
    pub power_dbm: Summary,
    /// Normalized return.
    pub normalized_return: Summary,
    /// The evaluations behind the point, for paired comparisons across λ.
    pub evals: Vec<Eval>,
}

/// One (layout, seed) evaluation of a sweep point.
#[derive(Debug, Clone, Copy)]
pub struct Eval {
    /// Test layout index.
    pub task: usize,
    /// Seed index.
    pub seed: usize,
    /// AoI.
    pub aoi: f64,
    /// Power dBm (NaN when it never transmitted).
    pub power_dbm: f64,
}

/// The sweep's points, by method (M-CTDE-CQR first) then increasing λ. Intervals: the
/// crossed rule over the layout × seed evaluations at the last fine-tune epoch.
pub fn sweep_points(res: &Results, rule: Rule) -> Vec<SweepPoint> {
    let mut pts = Vec::new();
    for label in SWEEP_PAIR {
        let mut by_lambda: Vec<SweepPoint> = res
            .lambdas
            .iter()
            .filter_map(|(l, outs)| {
                let o = outs.iter().find(|o| o.config.algo.label() == label)?;
                let epoch = o.config.finetune_epochs;
                let rows: Vec<&ScoreRow> = o.rows.iter().filter(|r| r.epoch == epoch).collect();
                let pooled = |m: Metric| agg(&rows, m, rule);
                let distinct = |f: &dyn Fn(&ScoreRow) -> usize| {
                    let mut v: Vec<usize> = rows.iter().map(|r| f(r)).collect();
                    v.sort_unstable();
                    v.dedup();
                    v.len()
                };
                Some(SweepPoint {
                    algo: label.into(),
                    maml: is_meta_label(label),
                    lambda: *l,
                    epoch,
                    tasks: distinct(&|r| r.task_index),
                    seeds: distinct(&|r| r.seed),
                    aoi: pooled(Metric::Aoi),
                    power_dbm: pooled(Metric::PowerDbm),
                    normalized_return: pooled(Metric::NormalizedReturn),
                    evals: rows
                        .iter()
                        .map(|r| Eval {
                            task: r.task_index,
                            seed: r.seed,
                            aoi: r.scores.aoi,
                            power_dbm: r.scores.power_dbm.unwrap_or(f64::NAN),
                        })
                        .collect(),
                })
            })
            .collect();
        by_lambda.sort_by(|a, b| a.lambda.total_cmp(&b.lambda));
        pts.extend(by_lambda);
    }
    pts
}

fn csv_num(v: f64) -> String {
    if v.is_finite() {
        format!("{v}")
    } else {
        String::new()
    }
}

/// `fig2c_lambda.csv`: one line per method and λ.
fn sweep_csv(pts: &[SweepPoint]) -> String {
    let mut s = String::from(
        "algorithm,maml,lambda,epoch,tasks,seeds,n,aoi_mean,aoi_ci95,power_dbm_n,power_dbm_mean,power_dbm_ci95,return_mean,return_ci95\n",
    );
    for q in pts {
        writeln!(
            s,
            "{},{},{},{},{},{},{},{},{},{},{},{},{},{}",
            q.algo,
            q.maml,
            q.lambda,
            q.epoch,
            q.tasks,
            q.seeds,
            q.aoi.n,
            csv_num(q.aoi.mean),
            csv_num(q.aoi.ci95),
            q.power_dbm.n,
            csv_num(q.power_dbm.mean),
            csv_num(q.power_dbm.ci95),
            csv_num(q.normalized_return.mean),
            csv_num(q.normalized_return.ci95)
        )
        .unwrap();
    }
    s
}

/// The sweep as a markdown table.
fn sweep_md(pts: &[SweepPoint]) -> String {
    let mut s = String::from(
        "| Alg. | λ | AoI | Pwr (dBm) | Avg. return (÷1000) | n |\n|---|---:|---:|---:|---:|---:|\n",
    );
    for q in pts {
        writeln!(
            s,
            "| {} | {} | {} | {} | {} | {} |",
            q.algo,
            q.lambda,
            q.aoi.fmt(2),
            q.power_dbm.fmt(2),
            q.normalized_return.fmt(2),
            q.aoi.n
        )
        .unwrap();
    }
    s
}

/// Direction of a change from `a` to `b` in words.
fn direction(a: f64, b: f64) -> &'static str {
    if b < a {
        "falls"
    } else if b > a {
        "rises"
    } else {
        "does not change"
    }
}

/// Whether the means move the same way at every step (strictly).
fn monotone(means: &[f64]) -> bool {
    means.windows(2).all(|w| w[1] < w[0]) || means.windows(2).all(|w| w[1] > w[0])
}

/// Paired change from `a` to `b` of one metric: the difference at each (layout, seed)
/// evaluated at both, summarised. The layouts and seeds are the same at every λ, so this
/// removes the spread between layouts that dominates the CIs of the points themselves.
fn paired_change(a: &SweepPoint, b: &SweepPoint, f: fn(&Eval) -> f64, rule: Rule) -> Summary {
    let cells = |p: &SweepPoint| -> Vec<((usize, usize), f64)> {
        p.evals.iter().map(|e| ((e.task, e.seed), f(e))).collect()
    };
    crate::stats::paired(&cells(b), &cells(a), rule)
}

/// `+0.72 ± 0.30 (95% CI excludes 0)`.
fn change_text(c: &Summary, unit: &str) -> String {
    let sign = if c.mean > 0.0 { "+" } else { "" };
    let ci = if !c.ci95.is_finite() {
        String::new()
    } else if c.lo() > 0.0 || c.hi() < 0.0 {
        " (95% CI excludes 0)".into()
    } else {
        " (95% CI includes 0)".into()
    };
    if c.mean.is_finite() {
        format!("{sign}{}{unit}{ci}", c.fmt(2))
    } else {
        "n/a".into()
    }
}

/// The report's sentences on the observed λ trend of each method (point estimates at
/// the smallest and largest λ, monotonicity over all, and the paired change between the
/// two ends) and on MAML vs no MAML, from the measured numbers. `pts` as
/// [`sweep_points`] orders them.
fn sweep_trend(pts: &[SweepPoint], rule: Rule) -> String {
    let mut out = Vec::new();
    for label in SWEEP_PAIR {
        let m: Vec<&SweepPoint> = pts.iter().filter(|q| q.algo == label).collect();
        let with = if is_meta_label(label) {
            "with MAML"
        } else {
            "without MAML"
        };
        if m.len() < 2 {
            out.push(format!(
                "{label} ({with}): {} λ value(s), so no trend.",
                m.len()
            ));
            continue;
        }
        let (a, b) = (m[0], m[m.len() - 1]);
        let ends = |f: fn(&SweepPoint) -> Summary, unit: &str| {
            let means: Vec<f64> = m.iter().map(|q| f(q).mean).collect();
            let mono = if m.len() > 2 {
                if monotone(&means) {
                    ", monotonically"
                } else {
                    ", not monotonically"
                }
            } else {
                ""
            };
            format!(
                "{} → {}{unit} ({}{mono})",
                f(a).fmt(2),
                f(b).fmt(2),
                direction(f(a).mean, f(b).mean)
            )
        };
        let dp = paired_change(a, b, |e| e.power_dbm, rule);
        let da = paired_change(a, b, |e| e.aoi, rule);
        let excl = |c: &Summary| c.ci95.is_finite() && (c.lo() > 0.0 || c.hi() < 0.0);
        // Each direction: agrees with the expectation in the point estimate, and whether
        // its paired 95% CI excludes 0 (decisive either way).
        let (pw_ok, pw_dec) = (dp.mean < 0.0, excl(&dp));
        let (aoi_ok, aoi_dec) = (da.mean > 0.0, excl(&da));
        let mut against = Vec::new();
        if !pw_ok && pw_dec {
            against.push("power rises");
        }
        if !aoi_ok && aoi_dec {
            against.push("AoI falls");
        }
        // The verdict of design §5.1 on each direction's paired change: the trade-off is
        // supported when both CIs exclude 0 the expected way, contradicted when either
        // excludes 0 the other way, inconclusive otherwise.
        let verdict = if !against.is_empty() {
            format!(
                "**contradicted**: {} (paired 95% CI excludes 0)",
                against.join(" and ")
            )
        } else if pw_ok && aoi_ok && pw_dec && aoi_dec {
            "**supported** (both paired 95% CIs exclude 0)".to_string()
        } else {
            "**inconclusive** (a paired 95% CI includes 0)".to_string()
        };
        out.push(format!(
            "{label} ({with}), λ {} → {}: power {}, AoI {}; paired over the {} layout × seed evaluations, power changes by {} and AoI by {}. Expected trade-off (power falls and AoI rises as λ grows): {verdict}.",
            a.lambda,
            b.lambda,
            ends(|q| q.power_dbm, " dBm"),
            ends(|q| q.aoi, ""),
            da.n,
            change_text(&dp, " dBm"),
            change_text(&da, ""),
        ));
    }
    // MAML vs no MAML at each λ (paper: with MAML, lower AoI and power).
    let mut lower_aoi = 0;
    let mut lower_pw = 0;
    let mut both = 0;
    for q in pts.iter().filter(|q| q.maml) {
        if let Some(r) = pts.iter().find(|r| !r.maml && r.lambda == q.lambda) {
            both += 1;
            lower_aoi += usize::from(q.aoi.mean < r.aoi.mean);
            lower_pw += usize::from(q.power_dbm.mean < r.power_dbm.mean);
        }
    }
    if both > 0 {
        out.push(format!(
            "With MAML vs without (paper: M-CTDE-CQR has lower AoI and power): lower mean AoI at {lower_aoi} of {both} λ values, lower mean power at {lower_pw} of {both}."
        ));
    }
    out.join("\n\n")
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A sweep point of `algo` at `lambda` from (aoi, power) per (layout, seed).
    fn point(algo: &str, lambda: f64, evals: &[(f64, f64)]) -> SweepPoint {
        let evals: Vec<Eval> = evals
            .iter()
            .enumerate()
            .map(|(k, &(aoi, power_dbm))| Eval {
                task: k / 2,
                seed: k % 2,
                aoi,
                power_dbm,
            })
            .collect();
        let of = |f: fn(&Eval) -> f64| {
            Summary::of_units(
                &evals
                    .iter()
                    .map(|e| ((e.task, e.seed), f(e)))
                    .collect::<Vec<_>>(),
                Rule::default(),
            )
        };
        SweepPoint {
            algo: algo.into(),
            maml: is_meta_label(algo),
            lambda,
            epoch: 20,
            tasks: evals.len().div_ceil(2),
            seeds: 2,
            aoi: of(|e| e.aoi),
            power_dbm: of(|e| e.power_dbm),
            normalized_return: Summary::empty(),
            evals,
        }
    }

    #[test]
    fn sweep_trend_reports_the_measured_direction() {
        // Layouts differ a lot (wide pooled CIs), but every pair moves the same way:
        // with MAML power falls and AoI rises by about the same amount everywhere.
        let pts = vec![
            point(
                "M-CTDE-CQR",
                100.0,
                &[(3.0, 9.0), (5.0, 5.0), (4.0, 7.0), (6.0, 3.0)],
            ),
            point(
                "M-CTDE-CQR",
                500.0,
                &[(3.1, 8.5), (5.2, 4.4), (4.1, 6.4), (6.2, 2.5)],
            ),
            point(
                "M-CTDE-CQR",
                1000.0,
                &[(3.3, 8.0), (5.31, 4.0), (4.3, 6.1), (6.31, 2.05)],
            ),
            // Without MAML power rises; AoI is unchanged at one λ in between.
            point(
                "CTDE-CQR",
                100.0,
                &[(3.0, 6.0), (5.0, 6.0), (4.0, 6.0), (6.0, 6.0)],
            ),
            point(
                "CTDE-CQR",
                500.0,
                &[(3.5, 6.5), (5.0, 6.0), (4.0, 6.0), (6.0, 6.0)],
            ),
            point(
                "CTDE-CQR",
                1000.0,
                &[(3.0, 7.0), (5.0, 7.0), (4.0, 7.1), (6.0, 7.1)],
            ),
        ];
        let t = sweep_trend(&pts, Rule::default());
        let (maml, rest) = t.split_once("\n\n").unwrap();
        assert!(
            maml.starts_with("M-CTDE-CQR (with MAML), λ 100 → 1000"),
            "{t}"
        );
        assert!(maml.contains("(falls, monotonically)"), "{t}");
        assert!(maml.contains("(rises, monotonically)"), "{t}");
        assert!(
            maml.contains("paired over the 4 layout × seed evaluations"),
            "{t}"
        );
        assert!(
            maml.contains("power changes by -0.96 ± 0.48 dBm (95% CI excludes 0)"),
            "{t}"
        );
        assert!(
            maml.contains("**supported** (both paired 95% CIs exclude 0)"),
            "{t}"
        );
        let (plain, maml_vs) = rest.split_once("\n\n").unwrap();
        assert!(plain.contains("power 6.00 ± 0.00 → 7.05 ± "), "{t}");
        assert!(plain.contains("dBm (rises, monotonically)"), "{t}");
        assert!(plain.contains("AoI 4.50 ± "), "{t}");
        assert!(
            plain.contains("(does not change, not monotonically)"),
            "{t}"
        );
        assert!(plain.contains("AoI by 0.00"), "{t}");
        assert!(
            plain.contains("**contradicted**: power rises (paired 95% CI excludes 0)"),
            "{t}"
        );
        // λ 100: MAML AoI 4.5 vs 4.5 (not lower), power 6 vs 6 (not lower); 500 and
        // 1000: MAML AoI higher, power lower.
        assert!(
            maml_vs.contains("lower mean AoI at 0 of 3 λ values, lower mean power at 2 of 3"),
            "{t}"
        );
    }

    #[test]
    fn sweep_trend_with_one_lambda_claims_nothing() {
        let pts = vec![
            point("M-CTDE-CQR", 100.0, &[(3.0, 9.0), (5.0, 5.0)]),
            point("CTDE-CQR", 100.0, &[(3.0, 9.0), (5.0, 5.0)]),
        ];
        let t = sweep_trend(&pts, Rule::default());
        assert!(
            t.contains("M-CTDE-CQR (with MAML): 1 λ value(s), so no trend."),
            "{t}"
        );
        assert!(
            !t.contains("supported") && !t.contains("contradicted"),
            "{t}"
        );
    }

    #[test]
    fn sweep_csv_leaves_undefined_numbers_empty() {
        let q = point("CTDE-CQR", 100.0, &[(3.0, f64::NAN)]);
        let csv = sweep_csv(&[q]);
        let line = csv.lines().nth(1).unwrap();
        assert_eq!(line, "CTDE-CQR,false,100,20,1,2,1,3,,0,,,,");
    }
}
