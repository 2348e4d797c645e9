//! The outputs of `reproduce`: Table I (`table1.md`, `table1.csv`), the figures, the λ
//! sweep of Fig. 2c (`fig2c_lambda.csv`) and `report.md`, which checks every claim of the
//! paper against our numbers.
//!
//! Spread: with ≥ 2 seeds, each seed's mean over the test tasks is one value and the 95% CI
//! is over seeds; with one seed, over the test tasks. The λ sweep pools its few layouts
//! and seeds instead: its 95% CI is over the task × seed evaluations.

use std::fmt::Write as _;
use std::path::Path;

use anyhow::Result;

use crate::eval::{EpochRow, EvalAlgo, EvalOutput, write_atomic};
use crate::plots::{Series, XySeries, line_chart, xy_chart};
use crate::reproduce::Results;
use crate::stats::{Summary, group_means};

/// The paper's Table I (Eldeeb & Alves, Table I): normalized average return, normalized
/// CVaR 15%, AoI, power dBm, violation %, for the four algorithms it lists.
pub const PAPER_TABLE1: [(&str, [f64; 5]); 4] = [
    ("I-CQR", [-2.4, -2.9, 18.845, 5.94, 13.34]),
    ("M-I-CQR", [-1.8, -2.1, 10.87, 3.79, 4.24]),
    ("CTDE-CQR", [-2.3, -2.6, 16.26, 4.89, 12.20]),
    ("M-CTDE-CQR", [-1.7, -2.1, 8.32, 2.87, 3.79]),
];

/// The five Table I columns.
const METRICS: [(&str, &str, usize); 5] = [
    ("return", "Avg. return (÷1000)", 2),
    ("cvar", "CVaR 15% (÷1000)", 2),
    ("aoi", "AoI", 2),
    ("power_dbm", "Pwr (dBm)", 2),
    ("violation_pct", "Viol. (%)", 2),
];

fn metric(r: &EpochRow, name: &str) -> f64 {
    match name {
        "return" => r.normalized_return,
        "cvar" => r.normalized_cvar,
        "aoi" => r.aoi,
        "power_dbm" => r.power_dbm.unwrap_or(f64::NAN),
        "violation_pct" => r.violation_pct,
        _ => unreachable!("known metric"),
    }
}

/// Rows of `o` at `epoch` (the baselines have only epoch 0).
fn rows_at(o: &EvalOutput, epoch: usize) -> Vec<&EpochRow> {
    let e = if matches!(o.config.algo, EvalAlgo::Baseline(_)) {
        0
    } else {
        epoch.min(o.config.finetune_epochs)
    };
    o.rows.iter().filter(|r| r.epoch == e).collect()
}

/// Mean and CI of `name` over seeds (≥ 2 seeds) or tasks (1 seed).
pub fn agg(rows: &[&EpochRow], name: &str) -> Summary {
    let vals: Vec<f64> = rows.iter().map(|r| metric(r, name)).collect();
    let seeds: Vec<u64> = rows.iter().map(|r| r.seed as u64).collect();
    let mut distinct = seeds.clone();
    distinct.sort_unstable();
    distinct.dedup();
    if distinct.len() >= 2 {
        Summary::of(&group_means(&seeds, &vals))
    } else {
        Summary::of(&vals)
    }
}

fn spread_label(seeds: usize) -> &'static str {
    if seeds >= 2 { "seeds" } else { "test tasks" }
}

fn find<'a>(main: &'a [EvalOutput], label: &str) -> Option<&'a EvalOutput> {
    main.iter().find(|o| o.config.algo.label() == label)
}

/// `table1.csv`.
fn table_csv(res: &Results) -> String {
    let e = res.preset.table_epoch;
    let mut s = String::from("algorithm,epoch,n,spread_over");
    for (m, _, _) in METRICS {
        write!(s, ",{m}_mean,{m}_ci95").unwrap();
    }
    for (m, _, _) in METRICS {
        write!(s, ",paper_{m}").unwrap();
    }
    s.push('\n');
    for o in &res.main {
        let rows = rows_at(o, e);
        let label = o.config.algo.label();
        let sums: Vec<Summary> = METRICS.iter().map(|(m, _, _)| agg(&rows, m)).collect();
        write!(
            s,
            "{label},{},{},{}",
            rows.first().map_or(0, |r| r.epoch),
            sums[0].n,
            spread_label(res.preset.seeds)
        )
        .unwrap();
        for x in &sums {
            let f = |v: f64| {
                if v.is_finite() {
                    format!("{v}")
                } else {
                    String::new()
                }
            };
            write!(s, ",{},{}", f(x.mean), f(x.ci95)).unwrap();
        }
        let paper = PAPER_TABLE1.iter().find(|(n, _)| *n == label);
        for k in 0..5 {
            match paper {
                Some((_, v)) => write!(s, ",{}", v[k]).unwrap(),
                None => s.push(','),
            }
        }
        s.push('\n');
    }
    s
}

/// `table1.md`.
fn table_md(res: &Results) -> String {
    let p = &res.preset;
    let mut s = format!(
        "# Table I (preset `{}`)\n\n{} unseen test tasks × {} episodes, after {} fine-tune epochs; \
         mean ± 95% CI over {} ({} seed(s)); returns ÷ 1000 as in the paper; CVaR at α = 15%. \
         *Paper* columns: the published Table I (only four algorithms listed there).\n\n",
        p.name,
        p.test_tasks,
        p.episodes,
        p.table_epoch,
        spread_label(p.seeds),
        p.seeds
    );
    s.push_str("| Alg. |");
    for (_, h, _) in METRICS {
        write!(s, " {h} | paper |").unwrap();
    }
    s.push_str("\n|---|");
    for _ in METRICS {
        s.push_str("---:|---:|");
    }
    s.push('\n');
    for o in &res.main {
        let rows = rows_at(o, p.table_epoch);
        let label = o.config.algo.label();
        let paper = PAPER_TABLE1.iter().find(|(n, _)| *n == label);
        write!(s, "| {label} |").unwrap();
        for (k, (m, _, d)) in METRICS.iter().enumerate() {
            let pv = paper.map_or("".to_string(), |(_, v)| format!("{}", v[k]));
            write!(s, " {} | {pv} |", agg(&rows, m).fmt(*d)).unwrap();
        }
        s.push('\n');
    }
    s
}

/// Normalized-return curve of one evaluation over fine-tune epochs.
fn curve(o: &EvalOutput, epochs: usize) -> Series {
    let mut ser = Series::new(&o.config.algo.label());
    for e in 0..=epochs {
        let rows = rows_at(o, e);
        let a = agg(&rows, "return");
        ser.push(e as f64, a);
    }
    ser.dashed = matches!(o.config.algo, EvalAlgo::Baseline(_));
    ser
}

/// First epoch whose mean is within 10% of the curve's range of its maximum.
pub fn convergence_epoch(means: &[f64]) -> usize {
    let max = means.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let min = means.iter().copied().fold(f64::INFINITY, f64::min);
    let thr = max - 0.1 * (max - min);
    means.iter().position(|&m| m >= thr).unwrap_or(0)
}

fn overlap(a: &Summary, b: &Summary) -> bool {
    a.ci95.is_finite() && b.ci95.is_finite() && a.lo() <= b.hi() && b.lo() <= a.hi()
}

/// "a ≥ b" verdict with its numbers.
fn cmp_line(
    an: &str,
    a: &Summary,
    bn: &str,
    b: &Summary,
    higher_better: bool,
    d: usize,
) -> ((bool, bool), String) {
    let ok = if higher_better {
        a.mean >= b.mean
    } else {
        a.mean <= b.mean
    };
    let note = if overlap(a, b) {
        " (95% CIs overlap)"
    } else {
        ""
    };
    (
        (ok, !overlap(a, b)),
        format!("{an} {} vs {bn} {}{note}", a.fmt(d), b.fmt(d)),
    )
}

/// The verdict on a claim from its comparisons, each (agrees with the claim, decisive:
/// the 95% CIs do not overlap). A claim whose every comparison agrees only in the point
/// estimates is not called supported.
fn verdict(oks: &[(bool, bool)]) -> &'static str {
    if oks.is_empty() {
        "not evaluated"
    } else if oks.iter().all(|&(ok, decisive)| ok && decisive) {
        "**supported**"
    } else if oks.iter().all(|&(ok, _)| ok) {
        "**supported by the point estimates only** (not every 95% CI is separated)"
    } else if oks.iter().any(|&(ok, _)| ok) {
        "**partly supported**"
    } else {
        "**not supported**"
    }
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

/// The sweep's points, by method (M-CTDE-CQR first) then increasing λ. Spread: pooled
/// over the task × seed evaluations at the last fine-tune epoch.
pub fn sweep_points(res: &Results) -> Vec<SweepPoint> {
    let mut pts = Vec::new();
    for label in ["M-CTDE-CQR", "CTDE-CQR"] {
        let mut by_lambda: Vec<SweepPoint> = res
            .lambdas
            .iter()
            .filter_map(|(l, outs)| {
                let o = outs.iter().find(|o| o.config.algo.label() == label)?;
                let epoch = o.config.finetune_epochs;
                let rows: Vec<&EpochRow> = o.rows.iter().filter(|r| r.epoch == epoch).collect();
                let pooled =
                    |m: &str| Summary::of(&rows.iter().map(|r| metric(r, m)).collect::<Vec<_>>());
                let distinct = |f: &dyn Fn(&EpochRow) -> usize| {
                    let mut v: Vec<usize> = rows.iter().map(|r| f(r)).collect();
                    v.sort_unstable();
                    v.dedup();
                    v.len()
                };
                Some(SweepPoint {
                    algo: label.into(),
                    maml: label.starts_with("M-"),
                    lambda: *l,
                    epoch,
                    tasks: distinct(&|r| r.task_index),
                    seeds: distinct(&|r| r.seed),
                    aoi: pooled("aoi"),
                    power_dbm: pooled("power_dbm"),
                    normalized_return: pooled("return"),
                    evals: rows
                        .iter()
                        .map(|r| Eval {
                            task: r.task_index,
                            seed: r.seed,
                            aoi: r.aoi,
                            power_dbm: r.power_dbm.unwrap_or(f64::NAN),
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
fn paired_change(a: &SweepPoint, b: &SweepPoint, f: fn(&Eval) -> f64) -> Summary {
    let d: Vec<f64> = b
        .evals
        .iter()
        .filter_map(|eb| {
            let ea = a
                .evals
                .iter()
                .find(|ea| (ea.task, ea.seed) == (eb.task, eb.seed))?;
            Some(f(eb) - f(ea))
        })
        .collect();
    Summary::of(&d)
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
fn sweep_trend(pts: &[SweepPoint]) -> String {
    let mut out = Vec::new();
    for label in ["M-CTDE-CQR", "CTDE-CQR"] {
        let m: Vec<&SweepPoint> = pts.iter().filter(|q| q.algo == label).collect();
        let with = if label.starts_with("M-") {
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
        let dp = paired_change(a, b, |e| e.power_dbm);
        let da = paired_change(a, b, |e| e.aoi);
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
        let verdict = if !against.is_empty() {
            format!(
                "**not seen**: {} (paired 95% CI excludes 0)",
                against.join(" and ")
            )
        } else if pw_ok && aoi_ok && pw_dec && aoi_dec {
            "**seen** (both paired 95% CIs exclude 0)".to_string()
        } else if pw_ok && aoi_ok {
            "**seen in the point estimates only** (a paired 95% CI includes 0)".to_string()
        } else if pw_ok || aoi_ok {
            format!(
                "**partly seen**, in the point estimates only ({})",
                if pw_ok {
                    "power falls, AoI does not rise"
                } else {
                    "AoI rises, power does not fall"
                }
            )
        } else {
            "**not seen** (power does not fall and AoI does not rise)".to_string()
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

/// Writes table1.md/csv, the figures and report.md into `out`.
pub fn write_all(out: &Path, res: &Results, wall_s: f64) -> Result<()> {
    let p = &res.preset;
    write_atomic(&out.join("table1.csv"), table_csv(res).as_bytes())?;
    write_atomic(&out.join("table1.md"), table_md(res).as_bytes())?;
    let figs = out.join("figures");
    std::fs::create_dir_all(&figs)?;

    // ---- Fig. 1: curves ----
    let group = |independent: bool| -> Vec<Series> {
        res.main
            .iter()
            .filter(|o| match o.config.algo {
                EvalAlgo::Baseline(_) => true,
                EvalAlgo::Learned(a) => (a.mixer() == cqr_learn::Mixer::Independent) == independent,
            })
            .map(|o| curve(o, p.curve_epochs))
            .collect()
    };
    let band = format!("mean ± 95% CI over {}", spread_label(p.seeds));
    line_chart(
        &figs.join("fig1a_independent"),
        "Fig. 1a: meta-test, independent",
        "fine-tune epoch",
        &format!("normalized return ({band})"),
        &group(true),
        false,
    )?;
    line_chart(
        &figs.join("fig1b_ctde"),
        "Fig. 1b: meta-test, CTDE",
        "fine-tune epoch",
        &format!("normalized return ({band})"),
        &group(false),
        false,
    )?;

    // ---- Fig. 2a: dataset size ----
    let e2 = p.fig2_epochs;
    let mut fig2a = Vec::new();
    for label in ["M-CTDE-CQR", "CTDE-CQR"] {
        let mut ser = Series::new(label);
        for (r, outs) in &res.sizes {
            if let Some(o) = outs.iter().find(|o| o.config.algo.label() == label) {
                ser.push(*r as f64, agg(&rows_at(o, e2), "return"));
            }
        }
        if let Some(o) = find(&res.main, label) {
            ser.push(p.full_rows() as f64, agg(&rows_at(o, e2), "return"));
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
    if p.task_counts.contains(&0)
        && let Some(o) = find(&res.main, "CTDE-CQR")
    {
        pts.push((0, agg(&rows_at(o, e2), "return")));
    }
    for (n, o) in &res.task_counts {
        pts.push((*n, agg(&rows_at(o, e2), "return")));
    }
    if p.task_counts.contains(&p.train_tasks)
        && let Some(o) = find(&res.main, "M-CTDE-CQR")
    {
        pts.push((p.train_tasks, agg(&rows_at(o, e2), "return")));
    }
    pts.sort_by_key(|(n, _)| *n);
    let mut fig2b = Series::new("M-CTDE-CQR (0 = random init)");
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
    let sweep = sweep_points(res);
    write_atomic(&out.join("fig2c_lambda.csv"), sweep_csv(&sweep).as_bytes())?;
    let mut fig2c = Vec::new();
    for label in ["M-CTDE-CQR", "CTDE-CQR"] {
        let maml = label.starts_with("M-");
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

    // ---- report.md ----
    let mut r = String::new();
    writeln!(r, "# M-CQR reproduction report (preset `{}`)\n", p.name)?;
    writeln!(
        r,
        "Produced by `mcqr-cli reproduce --preset {} --seeds {}` in {:.0} s of wall time (this invocation; reused stages cost nothing). Settings: `config.json`.\n",
        p.name, p.seeds, wall_s
    )?;
    writeln!(
        r,
        "- {} train tasks, {} unseen test tasks, {} + {} transitions per task (behaviour `{}`), Q-networks {:?}, {} meta-epochs ({} tasks per epoch, {}), fine-tune {} epochs (Table I at epoch {}), {} greedy episodes per evaluation, {} seed(s).",
        p.train_tasks,
        p.test_tasks,
        p.support,
        p.query,
        p.behaviour,
        p.hidden,
        p.meta_epochs,
        p.tasks_per_epoch,
        p.meta_mode,
        p.curve_epochs,
        p.table_epoch,
        p.episodes,
        p.seeds
    )?;
    writeln!(
        r,
        "- Spread: mean ± 95% CI (Student t) over {}.",
        spread_label(p.seeds)
    )?;
    writeln!(
        r,
        "- Non-meta algorithms start fine-tuning from a random initialisation, meta algorithms from their meta-learned θ (SPEC §5)."
    )?;
    if p.name != "paper" {
        writeln!(
            r,
            "- Reduced scale: this is not the paper's scale (SPEC §5: 100 test tasks × 100 episodes, 3,000 + 3,000 transitions, curves to 50 epochs). Fig. 2 sweeps are reduced: dataset sizes {:?} (+ the full {}), train-task counts {:?}, λ values {:?} on {} test layout(s) each.",
            p.sizes,
            p.full_rows(),
            p.task_counts,
            p.lambdas,
            p.lambda_tasks
        )?;
    }
    writeln!(
        r,
        "- Datasets come from the `{}` behaviour, not the paper's online-DQN experience, so absolute numbers differ from the paper's.\n",
        p.behaviour
    )?;
    writeln!(
        r,
        "## Table I\n\nSee [table1.md](table1.md) ([csv](table1.csv)).\n"
    )?;
    r.push_str(&table_md(res).lines().skip(2).collect::<Vec<_>>().join("\n"));
    r.push_str("\n\n## Figures\n\n");
    for (f, cap) in [
        (
            "fig1a_independent",
            "Fig. 1a: normalized return vs fine-tune epoch, independent learners",
        ),
        (
            "fig1b_ctde",
            "Fig. 1b: normalized return vs fine-tune epoch, CTDE learners",
        ),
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
    ] {
        writeln!(
            r,
            "![{cap}](figures/{f}.png)\n\n{cap} ([SVG](figures/{f}.svg)).\n"
        )?;
    }
    writeln!(
        r,
        "### Fig. 2c: the λ sweep\n\nNumbers: [fig2c_lambda.csv](fig2c_lambda.csv). The first {} test layout(s) (device cells, risk region) with λ set to each of {:?}; datasets collected as for the test tasks (`{}`, {} + {} transitions, the same per-layout seeds), then M-CTDE-CQR (meta-learned θ) and CTDE-CQR (random init) fine-tuned {} epochs, {} episodes, {} seed(s). Values at epoch {}; mean ± 95% CI over the layout × seed evaluations (n per point below).{}\n",
        p.lambda_tasks,
        p.lambdas,
        p.behaviour,
        p.support,
        p.query,
        e2,
        p.episodes,
        p.seeds,
        e2,
        if p.behaviour.starts_with("dqn") {
            ""
        } else {
            " This behaviour does not look at λ, so at every λ the datasets hold the same states and actions and differ in their rewards only; the evaluation episodes and the random inits use the same seeds at every λ, so the points are paired."
        }
    )?;
    r.push_str(&sweep_md(&sweep));
    writeln!(r, "\n{}\n", sweep_trend(&sweep))?;

    // ---- claims ----
    r.push_str("## The paper's claims against this run\n\n");
    let te = p.table_epoch;
    let get = |l: &str, m: &str, e: usize| find(&res.main, l).map(|o| agg(&rows_at(o, e), m));
    // 1. Meta converges faster.
    {
        let mut oks = Vec::new();
        let mut lines = Vec::new();
        for (m, b) in [("M-I-CQR", "I-CQR"), ("M-CTDE-CQR", "CTDE-CQR")] {
            let (Some(mo), Some(bo)) = (find(&res.main, m), find(&res.main, b)) else {
                continue;
            };
            let mc = curve(mo, p.curve_epochs);
            let bc = curve(bo, p.curve_epochs);
            let (ce_m, ce_b) = (convergence_epoch(&mc.mean), convergence_epoch(&bc.mean));
            let (sm, sb) = (get(m, "return", te).unwrap(), get(b, "return", te).unwrap());
            let ok = ce_m <= ce_b && sm.mean >= sb.mean;
            oks.push((ok, !overlap(&sm, &sb)));
            lines.push(format!(
                "{m} reaches 90% of its curve's range at epoch {ce_m}, {b} at epoch {ce_b}; at epoch {te}: {m} {} vs {b} {}{}; at epoch 0 (the initialisation): {m} {:.2} vs {b} {:.2}.",
                sm.fmt(2), sb.fmt(2), if overlap(&sm, &sb) { " (95% CIs overlap)" } else { "" },
                mc.mean[0], bc.mean[0]
            ));
        }
        writeln!(
            r,
            "1. *Meta-learning converges within ≈ 20 fine-tune epochs, the non-meta versions need > 50* — {}. {} (Curves run to {} epochs here.)\n",
            verdict(&oks),
            lines.join(" "),
            p.curve_epochs
        )?;
    }
    // 2. CTDE ≥ independent.
    {
        let mut oks = Vec::new();
        let mut lines = Vec::new();
        for (c, i) in [
            ("M-CTDE-CQR", "M-I-CQR"),
            ("CTDE-CQR", "I-CQR"),
            ("CTDE-CQL", "I-CQL"),
        ] {
            if let (Some(a), Some(b)) = (get(c, "return", te), get(i, "return", te)) {
                let (ok, l) = cmp_line(c, &a, i, &b, true, 2);
                oks.push(ok);
                lines.push(l);
            }
        }
        writeln!(
            r,
            "2. *CTDE ≥ independent (normalized return at epoch {te})* — {}: {}.\n",
            verdict(&oks),
            lines.join("; ")
        )?;
    }
    // 3. CQR lowers violations.
    {
        let mut oks = Vec::new();
        let mut lines = Vec::new();
        for (q, c) in [
            ("I-CQR", "I-CQL"),
            ("CTDE-CQR", "CTDE-CQL"),
            ("M-I-CQR", "M-I-CQL"),
            ("M-CTDE-CQR", "M-CTDE-CQL"),
        ] {
            if let (Some(a), Some(b)) = (get(q, "violation_pct", te), get(c, "violation_pct", te)) {
                let (ok, l) = cmp_line(q, &a, c, &b, false, 2);
                oks.push(ok);
                lines.push(l);
            }
        }
        let (m, ct) = (
            get("M-CTDE-CQR", "violation_pct", te),
            get("CTDE-CQR", "violation_pct", te),
        );
        writeln!(
            r,
            "3. *CQR lowers risk-region violations (paper: 3.79% for M-CTDE-CQR vs 12.20% for CTDE-CQR)* — {} (violation %, CQR vs CQL): {}. M-CTDE-CQR {} vs CTDE-CQR {}.\n",
            verdict(&oks),
            lines.join("; "),
            m.map_or("n/a".into(), |s| s.fmt(2)),
            ct.map_or("n/a".into(), |s| s.fmt(2))
        )?;
    }
    // 4. DQN fails offline.
    {
        let mut oks = Vec::new();
        let mut lines = Vec::new();
        for (d, c) in [
            ("I-DQN", "I-CQR"),
            ("CTDE-DQN", "CTDE-CQR"),
            ("I-DQN", "I-CQL"),
            ("CTDE-DQN", "CTDE-CQL"),
        ] {
            if let (Some(a), Some(b)) = (get(d, "return", te), get(c, "return", te)) {
                let (ok, l) = cmp_line(c, &b, d, &a, true, 2);
                oks.push(ok);
                lines.push(l);
            }
        }
        writeln!(
            r,
            "4. *DQN fails offline (distributional shift): the conservative learners beat it* — {}: {}.\n",
            verdict(&oks),
            lines.join("; ")
        )?;
    }
    // 5. M-CTDE-CQR best.
    {
        let best = |m: &str, higher: bool| -> Option<(String, Summary)> {
            res.main
                .iter()
                .map(|o| (o.config.algo.label(), agg(&rows_at(o, te), m)))
                .filter(|(_, s)| s.mean.is_finite())
                .max_by(|a, b| {
                    let c = a.1.mean.total_cmp(&b.1.mean);
                    if higher { c } else { c.reverse() }
                })
        };
        let mut oks = Vec::new();
        let mut lines = Vec::new();
        for (m, name, higher) in [
            ("return", "average return", true),
            ("cvar", "CVaR 15%", true),
            ("aoi", "AoI", false),
            ("power_dbm", "power", false),
        ] {
            if let Some((l, s)) = best(m, higher) {
                oks.push((l == "M-CTDE-CQR", true));
                lines.push(format!("best {name}: {l} {}", s.fmt(2)));
            }
        }
        writeln!(
            r,
            "5. *M-CTDE-CQR has the best average return, CVaR, AoI and power of all (Table I)* — {}: {}.\n",
            verdict(&oks),
            lines.join("; ")
        )?;
    }
    writeln!(
        r,
        "## Files\n\n- [table1.md](table1.md), [table1.csv](table1.csv), [fig2c_lambda.csv](fig2c_lambda.csv)\n- `figures/`: PNG and SVG of every figure\n- `eval/<variant>/<algo>/metrics.csv|json`: every task × seed × epoch evaluation (`eval/lambda-L/`: the λ sweep); `summary.json` its last-epoch table\n- `runs/`: meta-training runs (checkpoints, `metrics.jsonl`)\n- `data/`: the MCAP datasets and `tasks.json`; `data-lambda/lambda-L/`: the λ sweep's"
    )?;
    write_atomic(&out.join("report.md"), r.as_bytes())?;
    Ok(())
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
        let of = |f: fn(&Eval) -> f64| Summary::of(&evals.iter().map(f).collect::<Vec<_>>());
        SweepPoint {
            algo: algo.into(),
            maml: algo.starts_with("M-"),
            lambda,
            epoch: 20,
            tasks: evals.len().div_ceil(2),
            seeds: 2,
            aoi: of(|e| e.aoi),
            power_dbm: of(|e| e.power_dbm),
            normalized_return: Summary::of(&[]),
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
                &[(3.3, 8.0), (5.3, 4.1), (4.2, 6.1), (6.4, 2.0)],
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
                &[(3.0, 7.0), (5.0, 7.0), (4.0, 7.1), (6.0, 7.3)],
            ),
        ];
        let t = sweep_trend(&pts);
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
            maml.contains("power changes by -0.95 ± 0.09 dBm (95% CI excludes 0)"),
            "{t}"
        );
        assert!(
            maml.contains("**seen** (both paired 95% CIs exclude 0)"),
            "{t}"
        );
        let (plain, maml_vs) = rest.split_once("\n\n").unwrap();
        assert!(plain.contains("power 6.00 ± 0.00 → 7.10 ± "), "{t}");
        assert!(plain.contains("dBm (rises, monotonically)"), "{t}");
        assert!(plain.contains("AoI 4.50 ± "), "{t}");
        assert!(
            plain.contains("(does not change, not monotonically)"),
            "{t}"
        );
        assert!(plain.contains("AoI by 0.00"), "{t}");
        assert!(
            plain.contains("**not seen**: power rises (paired 95% CI excludes 0)"),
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
        let t = sweep_trend(&pts);
        assert!(
            t.contains("M-CTDE-CQR (with MAML): 1 λ value(s), so no trend."),
            "{t}"
        );
        assert!(!t.contains("seen"), "{t}");
    }

    #[test]
    fn sweep_csv_leaves_undefined_numbers_empty() {
        let q = point("CTDE-CQR", 100.0, &[(3.0, f64::NAN)]);
        let csv = sweep_csv(&[q]);
        let line = csv.lines().nth(1).unwrap();
        assert_eq!(line, "CTDE-CQR,false,100,20,1,2,1,3,,0,,,,");
    }
}
