//! The outputs of `reproduce`: Table I (`table1.md`, `table1.csv`), the figures and
//! `report.md`, which checks every claim of the paper against our numbers.
//!
//! Spread: with ≥ 2 seeds, each seed's mean over the test tasks is one value and the 95% CI
//! is over seeds; with one seed, over the test tasks.

use std::fmt::Write as _;
use std::path::Path;

use anyhow::Result;

use crate::eval::{EpochRow, EvalAlgo, EvalOutput, write_atomic};
use crate::plots::{Series, line_chart};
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

    // ---- Fig. 2c: AoI vs power as λ changes ----
    let mut fig2c = Vec::new();
    let mut lambdas_seen = Vec::new();
    for label in ["M-CTDE-CQR", "CTDE-CQR", "M-I-CQR", "I-CQR"] {
        let Some(o) = find(&res.main, label) else {
            continue;
        };
        let rows = rows_at(o, p.table_epoch);
        let mut ls: Vec<f64> = rows.iter().map(|r| r.lambda).collect();
        ls.sort_by(f64::total_cmp);
        ls.dedup();
        let mut ser = Series::new(&format!(
            "{label} ({})",
            if label.starts_with("M-") {
                "MAML"
            } else {
                "no MAML"
            }
        ));
        for &l in &ls {
            let at: Vec<&EpochRow> = rows.iter().copied().filter(|r| r.lambda == l).collect();
            let pw = agg(&at, "power_dbm");
            let aoi = agg(&at, "aoi");
            if pw.mean.is_finite() {
                ser.push(
                    pw.mean,
                    Summary {
                        ci95: f64::NAN,
                        ..aoi
                    },
                );
            }
        }
        // One point per λ: a scatter (the test tasks differ in more than λ, so joining
        // the points in λ order draws no trade-off curve).
        ser.line = false;
        lambdas_seen = ls;
        fig2c.push(ser);
    }
    line_chart(
        &figs.join("fig2c_aoi_power"),
        "Fig. 2c: AoI vs power as λ changes",
        "transmit power (dBm)",
        "AoI",
        &fig2c,
        true,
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
            "- Reduced scale: this is not the paper's scale (SPEC §5: 100 test tasks × 100 episodes, 3,000 + 3,000 transitions, curves to 50 epochs). Fig. 2 sweeps are reduced: dataset sizes {:?} (+ the full {}), train-task counts {:?}.",
            p.sizes,
            p.full_rows(),
            p.task_counts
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
            "Fig. 2c: AoI vs transmit power, one point per test-task λ",
        ),
    ] {
        writeln!(
            r,
            "![{cap}](figures/{f}.png)\n\n{cap} ([SVG](figures/{f}.svg)).\n"
        )?;
    }
    writeln!(
        r,
        "Fig. 2c uses the λ of the test tasks themselves (λ ∈ {:?} here), not a separate λ sweep: each point is the mean over the test tasks with that λ.\n",
        lambdas_seen
    )?;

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
        "## Files\n\n- [table1.md](table1.md), [table1.csv](table1.csv)\n- `figures/`: PNG and SVG of every figure\n- `eval/<variant>/<algo>/metrics.csv|json`: every task × seed × epoch evaluation; `summary.json` its last-epoch table\n- `runs/`: meta-training runs (checkpoints, `metrics.jsonl`)\n- `data/`: the MCAP datasets and `tasks.json`"
    )?;
    write_atomic(&out.join("report.md"), r.as_bytes())?;
    Ok(())
}
