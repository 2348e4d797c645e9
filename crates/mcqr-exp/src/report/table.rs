//! Table I (`table1.md`, `table1.csv`), the zero-shot row and the power readings.

use std::fmt::Write as _;

use cqr_learn::Algorithm;
use uav_env::Metric;

use super::{agg, find, rows_at};
use crate::report::Results;
use crate::stats::{Rule, Summary};

/// The paper's Table I (Eldeeb & Alves, Table I): normalized average return, normalized
/// CVaR 15%, AoI, power dBm, violation %, for the four algorithms it lists.
pub const PAPER_TABLE1: [(&str, [f64; 5]); 4] = [
    (Algorithm::ICqr.label(), [-2.4, -2.9, 18.845, 5.94, 13.34]),
    (Algorithm::MICqr.label(), [-1.8, -2.1, 10.87, 3.79, 4.24]),
    (Algorithm::CtdeCqr.label(), [-2.3, -2.6, 16.26, 4.89, 12.20]),
    (Algorithm::MCtdeCqr.label(), [-1.7, -2.1, 8.32, 2.87, 3.79]),
];

/// The five Table I columns: metric, heading, decimals, `table1.csv` name.
pub const COLUMNS: [(Metric, &str, usize, &str); 5] = [
    (Metric::NormalizedReturn, "Avg. return (÷1000)", 2, "return"),
    (Metric::NormalizedCvar, "CVaR 15% (÷1000)", 2, "cvar"),
    (Metric::Aoi, "AoI", 2, "aoi"),
    (Metric::PowerDbm, "Pwr (dBm)", 2, "power_dbm"),
    (Metric::ViolationPct, "Viol. (%)", 2, "violation_pct"),
];

fn num(v: f64) -> String {
    // Round-trip formatting: the shortest text that reads back to the same f64, so a
    // rerun over the same rows writes the same bytes.
    if v.is_finite() {
        format!("{v}")
    } else {
        String::new()
    }
}

/// `table1.csv`: one line per row of Table I.
pub fn csv(res: &Results, rule: Rule) -> String {
    let e = res.config.meta_test.table_epoch;
    let mut s = String::from("algorithm,epoch,n,tasks,seeds,interval");
    for (_, _, _, m) in COLUMNS {
        write!(s, ",{m}_mean,{m}_ci95,{m}_df").unwrap();
    }
    for (_, _, _, m) in COLUMNS {
        write!(s, ",paper_{m}").unwrap();
    }
    s.push('\n');
    for o in &res.main {
        let rows = rows_at(o, e);
        let label = &o.table.algo;
        let sums: Vec<Summary> = COLUMNS
            .iter()
            .map(|(m, _, _, _)| agg(&rows, *m, rule))
            .collect();
        write!(
            s,
            "{label},{},{},{},{},{}",
            rows.first().map_or(0, |r| r.epoch),
            sums[0].n,
            sums[0].tasks,
            sums[0].seeds,
            serde_json::to_value(sums[0].design)
                .ok()
                .and_then(|v| v.as_str().map(str::to_string))
                .unwrap_or_default()
        )
        .unwrap();
        for x in &sums {
            write!(s, ",{},{},{}", num(x.mean), num(x.ci95), num(x.df)).unwrap();
        }
        let paper = PAPER_TABLE1.iter().find(|(n, _)| n == label);
        for k in 0..COLUMNS.len() {
            match paper {
                Some((_, v)) => write!(s, ",{}", v[k]).unwrap(),
                None => s.push(','),
            }
        }
        s.push('\n');
    }
    s
}

/// The markdown table of Table I (without a heading).
pub fn body(res: &Results, rule: Rule) -> String {
    let p = &res.config;
    let mut s = String::from("| Alg. |");
    for (_, h, _, _) in COLUMNS {
        write!(s, " {h} | paper |").unwrap();
    }
    s.push_str("\n|---|");
    for _ in COLUMNS {
        s.push_str("---:|---:|");
    }
    s.push('\n');
    for o in &res.main {
        let rows = rows_at(o, p.meta_test.table_epoch);
        let label = &o.table.algo;
        let paper = PAPER_TABLE1.iter().find(|(n, _)| n == label);
        write!(s, "| {label} |").unwrap();
        for (k, (m, _, d, _)) in COLUMNS.iter().enumerate() {
            let pv = paper.map_or(String::new(), |(_, v)| format!("{}", v[k]));
            write!(s, " {} | {pv} |", agg(&rows, *m, rule).fmt(*d)).unwrap();
        }
        s.push('\n');
    }
    s
}

/// `table1.md`.
pub fn markdown(res: &Results, rule: Rule) -> String {
    let p = &res.config;
    format!(
        "# Table I (`{}`)\n\n{} unseen test tasks × {} episodes, after {} fine-tune epochs; mean ± 95% interval over the test task × seed evaluations ({} seed(s)) by the crossed two-way random-effects rule `{}` (with one seed, the one-way interval over tasks); returns ÷ 1000 as in the paper; CVaR at α = 15%. *Paper* columns: the published Table I (only four algorithms listed there).\n\n{}",
        p.name,
        p.data.test_tasks,
        p.meta_test.episodes,
        p.meta_test.table_epoch,
        p.meta_test.seeds,
        rule.name(),
        body(res, rule)
    )
}

/// The zero-shot table: every learner's return at fine-tune epoch 0 (the meta-learned θ
/// or a random init) beside its return at the table epoch.
pub fn zero_shot(res: &Results, rule: Rule) -> String {
    let e = res.config.meta_test.table_epoch;
    let mut s = format!(
        "| Alg. | init | return at epoch 0 (÷1000) | return at epoch {e} |\n|---|---|---:|---:|\n"
    );
    for o in res.main.iter().filter(|o| o.config.finetune_epochs > 0) {
        let init = match &o.config.init {
            crate::meta_test::Init::Random => "random",
            crate::meta_test::Init::Run(_) => "meta-learned θ",
        };
        let zero = rows_at(o, 0);
        if zero.is_empty() {
            continue;
        }
        writeln!(
            s,
            "| {} | {init} | {} | {} |",
            o.table.algo,
            agg(&zero, Metric::NormalizedReturn, rule).fmt(2),
            agg(&rows_at(o, e), Metric::NormalizedReturn, rule).fmt(2)
        )
        .unwrap();
    }
    s
}

/// Power under its three plausible readings, and transmissions per UAV-step.
pub fn power_readings(res: &Results, rule: Rule) -> String {
    let e = res.config.meta_test.table_epoch;
    let mut s = String::from(
        "design §2 takes the dBm of the mean watts per transmission (Table I's column). The other readings: the mean of each transmission's dBm, and the dBm of the mean power over all UAV-steps with the silent steps as 0 W.\n\n| Alg. | dBm of mean W per tx (design) | mean of per-tx dBm | dBm of mean W over all steps | tx per UAV-step | paper |\n|---|---:|---:|---:|---:|---:|\n",
    );
    let mut dist = [0.0f64; 3];
    let mut count = 0usize;
    for o in &res.main {
        let rows = rows_at(o, e);
        let label = &o.table.algo;
        let vals = [
            agg(&rows, Metric::PowerDbm, rule),
            agg(&rows, Metric::PowerDbmMeanOfTx, rule),
            agg(&rows, Metric::PowerDbmAllSteps, rule),
        ];
        let paper = PAPER_TABLE1
            .iter()
            .find(|(n, _)| n == label)
            .map(|(_, v)| v[3]);
        if let Some(pv) = paper {
            for (d, v) in dist.iter_mut().zip(&vals) {
                *d += (v.mean - pv).abs();
            }
            count += 1;
        }
        writeln!(
            s,
            "| {label} | {} | {} | {} | {} | {} |",
            vals[0].fmt(2),
            vals[1].fmt(2),
            vals[2].fmt(2),
            agg(&rows, Metric::TxPerStep, rule).fmt(3),
            paper.map_or(String::new(), |v| format!("{v}"))
        )
        .unwrap();
    }
    if count > 0 {
        let names = [
            "dBm of mean W per tx",
            "mean of per-tx dBm",
            "dBm of mean W over all steps",
        ];
        let best = (0..3)
            .filter(|&k| dist[k].is_finite())
            .min_by(|&a, &b| dist[a].total_cmp(&dist[b]));
        if let Some(k) = best {
            writeln!(
                s,
                "\nClosest to the paper's power column (mean absolute gap over the {count} algorithms it lists): **{}** ({:.2} dB; the others {}).",
                names[k],
                dist[k] / count as f64,
                (0..3)
                    .filter(|&j| j != k)
                    .map(|j| format!("{} {:.2} dB", names[j], dist[j] / count as f64))
                    .collect::<Vec<_>>()
                    .join(", ")
            )
            .unwrap();
        }
    }
    let _ = find;
    s
}
