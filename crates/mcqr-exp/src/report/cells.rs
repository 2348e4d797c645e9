//! The ground of the report: a row's value of a metric, the rows of an epoch, their
//! aggregate and units, and an evaluation by its label.

use cqr_learn::Algorithm::{CtdeCqr, ICqr, MCtdeCqr, MICqr};
use uav_env::Metric;

use crate::meta_test::{EvalAlgo, EvalOutput, ScoreRow};
use crate::stats::{Rule, Summary, Unit};

/// The value of `m` in a row (NaN where it is undefined, e.g. the power of a policy that
/// never transmitted).
pub fn value(r: &ScoreRow, m: Metric) -> f64 {
    r.metric(m).unwrap_or(f64::NAN)
}

/// Rows of `o` at `epoch` (the baselines have only epoch 0; an epoch past the last
/// fine-tune epoch means the last).
pub fn rows_at(o: &EvalOutput, epoch: usize) -> Vec<&ScoreRow> {
    let e = if matches!(o.config.algo, EvalAlgo::Baseline(_)) {
        0
    } else {
        epoch.min(o.config.finetune_epochs)
    };
    o.rows.iter().filter(|r| r.epoch == e).collect()
}

/// Mean and 95% interval of `m` over the (task, seed) cells of `rows`, by the crossed
/// design of [`crate::stats`] under `rule`.
pub fn agg(rows: &[&ScoreRow], m: Metric, rule: Rule) -> Summary {
    Summary::of_units(&units_of(rows, m), rule)
}

/// The (unit, value) pairs of `m` in `rows`, for paired comparisons.
pub fn units_of(rows: &[&ScoreRow], m: Metric) -> Vec<(Unit, f64)> {
    rows.iter()
        .map(|r| ((r.task_index, r.seed), value(r, m)))
        .collect()
}

/// The evaluations of Fig. 1, of Table I's meta claims and of `compare`: (meta, plain).
pub const META_PAIRS: [(&str, &str); 2] = [
    (MICqr.label(), ICqr.label()),
    (MCtdeCqr.label(), CtdeCqr.label()),
];

/// The evaluations of Fig. 2's sweeps: M-CTDE-CQR (with MAML), then CTDE-CQR (without).
pub const SWEEP_PAIR: [&str; 2] = [MCtdeCqr.label(), CtdeCqr.label()];

/// Whether the evaluation labelled `label` is a meta learner's (MAML); a baseline or an
/// outside policy is not.
pub fn is_meta_label(label: &str) -> bool {
    cqr_learn::Algorithm::of_label(label).is_some_and(cqr_learn::Algorithm::is_meta)
}

/// The evaluation whose rows carry `label`.
pub fn find<'a>(main: &'a [EvalOutput], label: &str) -> Option<&'a EvalOutput> {
    main.iter().find(|o| o.table.algo == label)
}
