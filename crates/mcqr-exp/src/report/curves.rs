//! Fig. 1 judged on the curves, not on one epoch: each (test task, seed) cell's
//! normalized-return curve over the fine-tune epochs, reduced to one value per cell so
//! that two learners compare by the crossed rule of [`crate::stats`].
//!
//! - **Area under the curve** ([`curve_mean_over`]): the cell's mean return over the
//!   evaluated fine-tune epochs of a window — the analysis plan's early window (1–5) and
//!   its area (1–20; up to the last epoch when the curves are shorter).
//! - **Epochs to the cell's own threshold** ([`own_threshold_times`]): the threshold lies
//!   95% of the way from the cell's epoch-0 return to its plateau (the mean of its last 10
//!   evaluated epochs); the time is the first evaluated epoch (0 included) at or beyond it.
//!   It measures speed on the cell's own range, so a low plateau does not read as slow,
//!   and no time is censored: every curve reaches its own threshold by its last epoch.
//! - **The share of late cells** ([`LATE_EPOCHS`]): the cells whose time is more than 50
//!   epochs, measured on curves of at least [`LATE_MEASURABLE`] epochs: the paper's "> 50
//!   epochs without meta-learning", tested directly.

use std::collections::BTreeMap;

use uav_env::Metric;

use super::value;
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

/// Each cell's time to its own threshold: the cells' times, and the epochs they come from.
#[derive(Debug, Clone, PartialEq)]
pub struct CellTimes {
    /// (cell, epochs to its own threshold), in cell order.
    pub times: Vec<(Unit, f64)>,
    /// The plateau epochs (the last evaluated ones, at most [`PLATEAU_EPOCHS`], never 0).
    pub plateau_epochs: Vec<usize>,
    /// The last evaluated epoch.
    pub last_epoch: usize,
}

/// Each cell's epochs to **its own** threshold, 95% of the way from its epoch-0 return
/// to its plateau (the mean of its last [`PLATEAU_EPOCHS`] evaluated epochs after 0): the
/// first evaluated epoch (0 included) at or beyond it, in the direction from epoch 0 to
/// the plateau. Measured against the cell's own range, the time says how fast a curve
/// gets where it is going, whatever level it goes to (a common threshold would time a
/// low-plateau cell as never arriving). **No time is censored, by construction**: the
/// threshold lies between the epoch-0 return and the plateau, and some plateau epoch is
/// at least its mean (at most, for a falling curve), so every curve reaches it by its
/// last epoch. Needs epoch 0 and two later epochs (with one, the plateau is that epoch
/// and the time can only be 0 or it); or says why not.
pub fn own_threshold_times(o: &EvalOutput) -> std::result::Result<CellTimes, String> {
    let ep = epochs(o);
    let who = &o.table.algo;
    if ep.first() != Some(&0) || ep.len() < 3 {
        return Err(format!(
            "{who}'s curve is evaluated only at epochs {ep:?}, and a plateau and the time to reach it need epoch 0 and two epochs after it"
        ));
    }
    let later = &ep[1..];
    let plateau_epochs = later[later.len().saturating_sub(PLATEAU_EPOCHS)..].to_vec();
    let mut times = Vec::new();
    for (u, c) in cell_curves(o) {
        let at = |e: usize| c.iter().find(|(x, _)| *x == e).map(|(_, v)| *v);
        let (Some(start), Some(plateau)) = (
            at(0),
            plateau_epochs
                .iter()
                .map(|&e| at(e))
                .sum::<Option<f64>>()
                .map(|s| s / plateau_epochs.len() as f64),
        ) else {
            return Err(format!(
                "{who}'s cell (task {}, seed {}) is not evaluated at every epoch of {plateau_epochs:?} and 0",
                u.0, u.1
            ));
        };
        let thr = start + THRESHOLD_SHARE * (plateau - start);
        let rising = plateau >= start;
        let hit = c
            .iter()
            .find(|(_, x)| if rising { *x >= thr } else { *x <= thr })
            .map(|(e, _)| *e);
        let Some(t) = hit else {
            return Err(format!(
                "{who}'s cell (task {}, seed {}) has a return that is not finite",
                u.0, u.1
            ));
        };
        times.push((u, t as f64));
    }
    Ok(CellTimes {
        times,
        plateau_epochs,
        last_epoch: *ep.last().unwrap_or(&0),
    })
}

/// Fig. 1's "> 50 epochs without meta-learning": a cell is late when its time to its own
/// threshold is more than this.
pub const LATE_EPOCHS: usize = 50;

/// The shortest curve on which lateness is measured: [`LATE_EPOCHS`] plus a plateau after
/// it ([`PLATEAU_EPOCHS`]), so that a time beyond 50 epochs can be seen and is not the
/// plateau itself.
pub const LATE_MEASURABLE: usize = LATE_EPOCHS + PLATEAU_EPOCHS;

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
        assert!(
            c.notes
                .iter()
                .any(|n| n.contains("no epochs to own threshold"))
        );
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
                // The scores a curve reads; the others take their defaults.
                scores: uav_env::Scores::from_pairs([
                    ("mean_return", Some(x * 1000.0)),
                    ("normalized_return", Some(x)),
                    ("cvar", Some(x * 1000.0)),
                    ("normalized_cvar", Some(x)),
                    ("aoi", Some(5.0)),
                    ("power_dbm", None),
                    ("violation_pct", Some(0.0)),
                ])
                .expect("the scores without a default"),
            }
        }
    }

    #[test]
    fn own_threshold_times_are_never_censored() {
        // Plain: −3 at epoch 0, rising by 0.1 per epoch up to −2 at epoch 10, then flat to
        // epoch 30: plateau −2 (last 10 epochs), own threshold −2.05 → epoch 10 in every
        // cell.
        let plain = eval("ctde-cqr", 30, |_, _, e| -3.0 + 0.1 * e.min(10) as f64);
        let t = own_threshold_times(&plain).unwrap();
        assert_eq!(t.plateau_epochs, (21..=30).collect::<Vec<_>>());
        assert_eq!(t.last_epoch, 30);
        assert!(t.times.iter().all(|(_, e)| *e == 10.0), "{:?}", t.times);
        // Meta: cell (1, 1) stays at −2.5 (a low plateau, reached at once: a common
        // threshold would have censored it); the others jump from −2.8 to −2 at epoch 2.
        let meta = eval("m-ctde-cqr", 30, |t, s, e| {
            if (t, s) == (1, 1) {
                -2.5
            } else if e >= 2 {
                -2.0
            } else {
                -2.8
            }
        });
        let t = own_threshold_times(&meta).unwrap();
        assert_eq!(
            t.times,
            vec![((0, 0), 2.0), ((0, 1), 2.0), ((1, 0), 2.0), ((1, 1), 0.0)]
        );
        // A noisy curve whose plateau mean is above every but one plateau epoch still
        // reaches its own threshold (at the highest plateau epoch at the latest).
        let spiky = eval("i-cqr", 20, |_, _, e| if e == 20 { 9.0 } else { 0.0 });
        let t = own_threshold_times(&spiky).unwrap();
        assert!(t.times.iter().all(|(_, e)| *e == 20.0), "{:?}", t.times);
        // A falling curve: reached going down.
        let falling = eval("i-cqr", 12, |_, _, e| -1.0 - 0.1 * e as f64);
        let t = own_threshold_times(&falling).unwrap();
        assert!(t.times.iter().all(|(_, e)| *e > 0.0));
        // Area over epochs 1..=20: every cell's mean of those epochs.
        let (auc, used) = curve_mean(&plain);
        assert_eq!(used, (1..=20).collect::<Vec<_>>());
        let want = (1..=20).map(|e| -3.0 + 0.1 * e.min(10) as f64).sum::<f64>() / 20.0;
        assert!(auc.iter().all(|(_, x)| (x - want).abs() < 1e-12));
        // Epoch 0 and one later epoch, or no epoch 0: no times, and the reason says which
        // epochs there are.
        let two = eval_at("i-cqr", &[0, 20], |_, _, e| -1.0 - 0.1 * e as f64);
        let why = own_threshold_times(&two).unwrap_err();
        assert!(why.contains("[0, 20]"), "{why}");
        let late = eval_at("i-cqr", &[5, 10, 20], |_, _, e| -1.0 - 0.1 * e as f64);
        assert!(own_threshold_times(&late).is_err());
        assert!(own_threshold_times(&eval_at("i-cqr", &[0, 10, 20], |_, _, _| -1.0)).is_ok());
    }

    #[test]
    fn table_claims_are_read_again_at_the_last_epoch() {
        // Curves to 30: the claims read at epoch 20 are read again at 30, on the same
        // cells; the zero-shot claim (epoch 0) and the curve claim are not.
        let claims = |epochs: &[usize]| {
            let curve = |gain: f64| {
                move |t: usize, s: usize, e: usize| {
                    -3.0 + (0.1 + gain) * e.min(10) as f64 + 0.01 * (t + 2 * s) as f64
                }
            };
            let res = crate::report::Results {
                config: ExperimentConfig::preset("quick").unwrap(),
                main: vec![
                    eval_at("i-cqr", epochs, curve(0.0)),
                    eval_at("m-i-cqr", epochs, curve(0.02)),
                ],
                sizes: Vec::new(),
                task_counts: Vec::new(),
                lambdas: Vec::new(),
                wall_s: 0.0,
            };
            crate::report::claims::judge(&res)
        };
        let long = claims(&(0..=30).collect::<Vec<_>>());
        let by_id = |cs: &[crate::report::claims::Claim], id: &str| {
            cs.iter().find(|c| c.id == id).unwrap().readout.clone()
        };
        let r = by_id(&long, "meta-beats-plain").expect("read again at 30");
        assert_eq!(r.epoch, 30);
        assert!(by_id(&long, "meta-zero-shot").is_none());
        assert!(by_id(&long, "meta-adapts-faster").is_none());
        // Curves that end at the read-out: nothing to read again.
        let short = claims(&(0..=20).collect::<Vec<_>>());
        assert!(short.iter().all(|c| c.readout.is_none()));
    }

    #[test]
    fn late_share_is_measured_on_long_curves_and_sizes_the_paper() {
        // Plain cells reach their plateau at epoch 30 (task 0) or 55 (task 1) of 70:
        // half of them are late; meta cells at epoch 5.
        let ramp = |stop: usize| move |e: usize| e.min(stop) as f64 / stop as f64;
        let main = vec![
            eval("i-cqr", 70, move |t, s, e| {
                ramp(if t == 0 { 30 } else { 55 })(e) + 0.01 * s as f64
            }),
            eval("m-i-cqr", 70, move |_, s, e| ramp(5)(e) + 0.01 * s as f64),
        ];
        let res = crate::report::Results {
            config: ExperimentConfig::preset("quick").unwrap(),
            main,
            sizes: Vec::new(),
            task_counts: Vec::new(),
            lambdas: Vec::new(),
            wall_s: 0.0,
        };
        let c = crate::report::claims::judge(&res)
            .into_iter()
            .find(|c| c.id == "meta-adapts-faster")
            .unwrap();
        assert_eq!(c.late_shares.len(), 1, "{:?}", c.notes);
        let l = &c.late_shares[0];
        assert_eq!((l.learner.as_str(), l.cells, l.late), ("I-CQR", 4, 2));
        assert!((l.share.mean - 0.5).abs() < 1e-12);
        let t = c
            .parts
            .iter()
            .find(|p| p.measure.name() == "epochs to own threshold")
            .unwrap();
        assert!(t.paper.is_some(), "sized on curves of 70 epochs");
        // On curves of 20 epochs neither is sized nor measured, and a note says why.
        let short = fig1_claim(&(0..=20).collect::<Vec<_>>());
        assert!(short.late_shares.is_empty());
        assert!(short.parts.iter().all(|p| p.paper.is_none()));
        assert!(
            short.notes.iter().any(|n| n.contains("not sized")),
            "{:?}",
            short.notes
        );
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
