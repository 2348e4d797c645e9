//! Fig. 1 judged on the curves, not on one epoch: each (test task, seed) cell's
//! normalized-return curve over the fine-tune epochs, reduced to one value per cell so
//! that two learners compare by the crossed rule of [`crate::stats`].
//!
//! - **Area under the curve** ([`curve_mean_over`]): the cell's mean return over the
//!   evaluated fine-tune epochs of a window — the analysis plan's early window (1–5) and
//!   its area (1–20; up to the last epoch when the curves are shorter).
//! - **Epochs to a common threshold** ([`Threshold`], [`epochs_to`]): the threshold lies 95%
//!   of the way from the plain learner's epoch-0 level (its random initialisation; the
//!   mean over its cells) to its plateau (the mean of its curve over its last 10 evaluated
//!   epochs); both learners are timed against the same value. A cell's time is the first
//!   evaluated epoch (0 included) whose return is at or beyond the threshold, in the
//!   direction from the epoch-0 level to the plateau; a curve that never gets there is
//!   **censored at the last epoch + 1**, and the report says how many were.

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};
use uav_env::Metric;

use super::{agg, rows_at, value};
use crate::meta_test::EvalOutput;
use crate::stats::Unit;

/// The last epoch of the area under the curve.
pub const AUC_LAST: usize = 20;
/// How many of the last evaluated epochs make the plateau.
pub const PLATEAU_EPOCHS: usize = 10;
/// How far from the epoch-0 level to the plateau the threshold lies.
pub const THRESHOLD_SHARE: f64 = 0.95;

/// The evaluated fine-tune epochs of an evaluation, in order.
pub fn epochs(o: &EvalOutput) -> Vec<usize> {
    let mut e: Vec<usize> = o.rows.iter().map(|r| r.epoch).collect();
    e.sort_unstable();
    e.dedup();
    e
}

/// Each cell's normalized-return curve: (epoch, value) in epoch order.
pub fn cell_curves(o: &EvalOutput) -> BTreeMap<Unit, Vec<(usize, f64)>> {
    let mut m: BTreeMap<Unit, Vec<(usize, f64)>> = BTreeMap::new();
    for r in &o.rows {
        m.entry((r.task_index, r.seed))
            .or_default()
            .push((r.epoch, value(r, Metric::NormalizedReturn)));
    }
    for c in m.values_mut() {
        c.sort_by_key(|(e, _)| *e);
    }
    m
}

/// Each cell's mean normalized return over the evaluated epochs in `1..=AUC_LAST` (the
/// finite ones), and those epochs.
pub fn curve_mean(o: &EvalOutput) -> (Vec<(Unit, f64)>, Vec<usize>) {
    curve_mean_over(o, 1, AUC_LAST)
}

/// Each cell's mean normalized return over the evaluated epochs in `first..=last` (a cell
/// without a finite value at every one of them is NaN), and those epochs.
pub fn curve_mean_over(
    o: &EvalOutput,
    first: usize,
    last: usize,
) -> (Vec<(Unit, f64)>, Vec<usize>) {
    let used: Vec<usize> = epochs(o)
        .into_iter()
        .filter(|&e| (first..=last).contains(&e))
        .collect();
    let cells = cell_curves(o)
        .into_iter()
        .map(|(u, c)| {
            let v: Vec<f64> = c
                .iter()
                .filter(|(e, x)| used.contains(e) && x.is_finite())
                .map(|(_, x)| *x)
                .collect();
            let mean = if v.len() == used.len() && !v.is_empty() {
                v.iter().sum::<f64>() / v.len() as f64
            } else {
                // A cell without every epoch would not average the same epochs as the
                // others: left out (the interval counts it as dropped).
                f64::NAN
            };
            (u, mean)
        })
        .collect();
    (cells, used)
}

/// The common threshold of a meta-vs-plain comparison, from the plain learner's curve.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Threshold {
    /// The learner it is built from (the plain one).
    pub from: String,
    /// Its mean return at epoch 0 (its random initialisation).
    pub start: f64,
    /// Its plateau: the mean of its mean curve over `plateau_epochs`.
    pub plateau: f64,
    /// The epochs of the plateau (its last evaluated ones, at most [`PLATEAU_EPOCHS`],
    /// never epoch 0).
    pub plateau_epochs: Vec<usize>,
    /// start + 0.95 · (plateau − start).
    pub value: f64,
    /// A curve reaches it going up (plateau ≥ start) or down.
    pub rising: bool,
}

impl Threshold {
    /// The threshold of `plain`'s curve, or why there is none: it needs epoch 0 and two
    /// later epochs (with one, the plateau is that epoch and the time to 95% of the way
    /// there can only be 0, that epoch or censored), and a finite start and plateau.
    pub fn of(plain: &EvalOutput) -> std::result::Result<Threshold, String> {
        let ep = epochs(plain);
        let who = &plain.table.algo;
        if ep.first() != Some(&0) || ep.len() < 3 {
            return Err(format!(
                "{who}'s curve is evaluated only at epochs {ep:?}, and a plateau and the time to reach it need epoch 0 and two epochs after it"
            ));
        }
        let start = agg(&rows_at(plain, 0), Metric::NormalizedReturn).mean;
        let later = &ep[1..];
        let plateau_epochs = later[later.len().saturating_sub(PLATEAU_EPOCHS)..].to_vec();
        let means: Vec<f64> = plateau_epochs
            .iter()
            .map(|&e| agg(&rows_at(plain, e), Metric::NormalizedReturn).mean)
            .collect();
        let plateau = means.iter().sum::<f64>() / means.len() as f64;
        if !(start.is_finite() && plateau.is_finite()) {
            return Err(format!(
                "{who}'s epoch-0 level ({start}) or plateau ({plateau}) is not finite"
            ));
        }
        Ok(Threshold {
            from: plain.table.algo.clone(),
            start,
            plateau,
            value: start + THRESHOLD_SHARE * (plateau - start),
            rising: plateau >= start,
            plateau_epochs,
        })
    }

    /// Whether a return is at or beyond the threshold.
    pub fn reached(&self, x: f64) -> bool {
        if self.rising {
            x >= self.value
        } else {
            x <= self.value
        }
    }
}

/// Each cell's epochs to `thr`: the first evaluated epoch whose return reaches it, else
/// the last evaluated epoch + 1 (censored); and how many cells were censored.
pub fn epochs_to(o: &EvalOutput, thr: &Threshold) -> (Vec<(Unit, f64)>, usize) {
    let last = epochs(o).last().copied().unwrap_or(0);
    let mut censored = 0;
    let cells = cell_curves(o)
        .into_iter()
        .map(|(u, c)| {
            let hit = c
                .iter()
                .find(|(_, x)| x.is_finite() && thr.reached(*x))
                .map(|(e, _)| *e);
            if hit.is_none() {
                censored += 1;
            }
            (u, hit.unwrap_or(last + 1) as f64)
        })
        .collect();
    (cells, censored)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::ExperimentConfig;
    use crate::meta_test::{EvalAlgo, EvalConfig, table_row};
    use crate::stats::Verdict;

    /// An evaluation of `label` on 2 tasks × 2 seeds whose cell (t, s) has return
    /// `f(t, s, epoch)` at epochs 0..=last.
    fn eval(label: &str, last: usize, f: impl Fn(usize, usize, usize) -> f64) -> EvalOutput {
        let epochs: Vec<usize> = (0..=last).collect();
        eval_at(label, &epochs, f)
    }

    /// As [`eval`], evaluated only at `epochs` (the last is the table's).
    fn eval_at(
        label: &str,
        epochs: &[usize],
        f: impl Fn(usize, usize, usize) -> f64,
    ) -> EvalOutput {
        let algo = EvalAlgo::parse(label).unwrap();
        let last = *epochs.last().unwrap();
        let mut cfg = EvalConfig::new("data".into(), algo);
        cfg.finetune_epochs = last;
        let mut rows = Vec::new();
        for t in 0..2 {
            for s in 0..2 {
                for &e in epochs {
                    let x = f(t, s, e);
                    rows.push(ScoreRowLike::row(label, t, s, e, x));
                }
            }
        }
        EvalOutput {
            table: table_row(&algo.label(), &rows, last),
            config: cfg,
            rows,
            cost: Default::default(),
        }
    }

    /// The Fig. 1 claim of a run whose four CQR learners are evaluated at `epochs`.
    fn fig1_claim(epochs: &[usize]) -> crate::report::claims::Claim {
        let curve = |gain: f64| {
            move |t: usize, s: usize, e: usize| {
                -3.0 + (0.1 + gain) * e.min(10) as f64 + 0.01 * (t + 2 * s) as f64
            }
        };
        let main = vec![
            eval_at("i-cqr", epochs, curve(0.0)),
            eval_at("ctde-cqr", epochs, curve(0.0)),
            eval_at("m-i-cqr", epochs, curve(0.02)),
            eval_at("m-ctde-cqr", epochs, curve(0.02)),
        ];
        let res = crate::report::Results {
            config: ExperimentConfig::preset("quick").unwrap(),
            main,
            sizes: Vec::new(),
            task_counts: Vec::new(),
            lambdas: Vec::new(),
            wall_s: 0.0,
        };
        let claims = crate::report::claims::judge(&res);
        claims
            .into_iter()
            .find(|c| c.id == "meta-adapts-faster")
            .unwrap()
    }

    #[test]
    fn fig1_is_judged_only_on_a_curve() {
        // Every epoch to 20: the area and the threshold of both meta pairs.
        // Every epoch to 20: the early window, the area and the threshold of both meta
        // pairs.
        let every: Vec<usize> = (0..=20).collect();
        let c = fig1_claim(&every);
        assert_eq!(c.parts.len(), 6, "{:?}", c.notes);
        // Epochs 0 and 20 only: no early window, the "area" would be epoch 20 (Table I's
        // comparison) and the time to threshold 0, 20 or censored, so none is made, and
        // the notes say why.
        let c = fig1_claim(&[0, 20]);
        assert!(c.parts.is_empty(), "{:?}", c.parts);
        assert_eq!(c.verdict, Verdict::Inconclusive);
        assert_eq!(c.notes.len(), 6, "{:?}", c.notes);
        assert!(c.notes.iter().any(|n| n.contains("no early window")));
        assert!(c.notes.iter().any(|n| n.contains("no area")));
        assert!(c.notes.iter().any(|n| n.contains("no epochs to threshold")));
        // Two epochs after 0: a (coarse) curve, judged on its area; the early window
        // holds none of them.
        let c = fig1_claim(&[0, 10, 20]);
        assert_eq!(c.parts.len(), 4, "{:?}", c.notes);
    }

    struct ScoreRowLike;
    impl ScoreRowLike {
        fn row(label: &str, t: usize, s: usize, e: usize, x: f64) -> crate::meta_test::ScoreRow {
            crate::meta_test::ScoreRow {
                algo: label.to_uppercase(),
                task: format!("test-{t:03}"),
                task_index: t,
                lambda: 500.0,
                seed: s,
                epoch: e,
                loss: (e > 0).then_some(1.0),
                mean_return: x * 1000.0,
                normalized_return: x,
                cvar: x * 1000.0,
                normalized_cvar: x,
                aoi: 5.0,
                power_dbm: None,
                violation_pct: 0.0,
                power_dbm_mean_of_tx: None,
                power_dbm_all_steps: None,
                tx_per_step: 0.0,
            }
        }
    }

    #[test]
    fn threshold_and_censoring() {
        // Plain: −3 at epoch 0, rising by 0.1 per epoch up to −2 at epoch 10, then flat to
        // epoch 30: plateau −2 (last 10 epochs), threshold −3 + 0.95 = −2.05 → reached at
        // epoch 10 in every cell.
        let plain = eval("ctde-cqr", 30, |_, _, e| -3.0 + 0.1 * e.min(10) as f64);
        let thr = Threshold::of(&plain).unwrap();
        assert_eq!(thr.plateau_epochs, (21..=30).collect::<Vec<_>>());
        assert!((thr.plateau + 2.0).abs() < 1e-12 && (thr.start + 3.0).abs() < 1e-12);
        assert!((thr.value + 2.05).abs() < 1e-12 && thr.rising);
        let (tp, cp) = epochs_to(&plain, &thr);
        assert_eq!(cp, 0);
        assert!(tp.iter().all(|(_, e)| *e == 10.0), "{tp:?}");
        // Meta: at −2 from epoch 2 on, except cell (1, 1), which never gets there:
        // censored at the last epoch + 1 = 31.
        let meta = eval("m-ctde-cqr", 30, |t, s, e| {
            if (t, s) == (1, 1) {
                -2.5
            } else if e >= 2 {
                -2.0
            } else {
                -2.8
            }
        });
        let (tm, cm) = epochs_to(&meta, &thr);
        assert_eq!(cm, 1);
        assert_eq!(
            tm,
            vec![((0, 0), 2.0), ((0, 1), 2.0), ((1, 0), 2.0), ((1, 1), 31.0)]
        );
        // Area over epochs 1..=20: every cell's mean of those epochs.
        let (auc, used) = curve_mean(&plain);
        assert_eq!(used, (1..=20).collect::<Vec<_>>());
        let want = (1..=20).map(|e| -3.0 + 0.1 * e.min(10) as f64).sum::<f64>() / 20.0;
        assert!(auc.iter().all(|(_, x)| (x - want).abs() < 1e-12));
        // A falling plain curve: the threshold is reached going down.
        let falling = eval("i-cqr", 12, |_, _, e| -1.0 - 0.1 * e as f64);
        let thr = Threshold::of(&falling).unwrap();
        assert!(!thr.rising && thr.reached(-5.0) && !thr.reached(-1.0));
        // Epoch 0 and one later epoch, or no epoch 0: no threshold, and the reason says
        // which epochs there are.
        let two = eval_at("i-cqr", &[0, 20], |_, _, e| -1.0 - 0.1 * e as f64);
        let why = Threshold::of(&two).unwrap_err();
        assert!(why.contains("[0, 20]"), "{why}");
        let late = eval_at("i-cqr", &[5, 10, 20], |_, _, e| -1.0 - 0.1 * e as f64);
        assert!(Threshold::of(&late).is_err());
        assert!(Threshold::of(&eval_at("i-cqr", &[0, 10, 20], |_, _, _| -1.0)).is_ok());
    }

    #[test]
    fn presets_evaluate_curves_long_enough_for_fig1() {
        for (name, min) in [("quick", 30), ("medium", 60), ("paper", 60)] {
            let c = ExperimentConfig::preset(name).unwrap();
            assert!(c.meta_test.curve_epochs >= min, "{name}");
            let e = c.eval_epochs();
            for k in 0..=10 {
                assert!(e.contains(&k), "{name}: epoch {k} is not evaluated");
            }
            // The plateau's last 10 epochs and the area's 1..=20 are all evaluated.
            for k in c.meta_test.curve_epochs - PLATEAU_EPOCHS + 1..=c.meta_test.curve_epochs {
                assert!(e.contains(&k), "{name}: epoch {k}");
            }
            assert!((1..=AUC_LAST).all(|k| e.contains(&k)), "{name}");
        }
    }
}
