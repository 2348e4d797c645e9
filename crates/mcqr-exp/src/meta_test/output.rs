//! What an evaluation produces: its rows, its Table I row, its cost, and their files.

use std::path::Path;

use anyhow::Result;
use serde::{Deserialize, Serialize};
use uav_env::{ScoreRow, Scores};

use super::config::EvalConfig;
use crate::cost::{Cost, write_profile};
use crate::io::write_atomic;
use crate::refuse;
use crate::setting::Setting;
use crate::stats::{Rule, Summary};

/// The design §2 table of one evaluation at one epoch: spread over tasks × seeds.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct TableRow {
    /// Algorithm label.
    pub algo: String,
    /// The epoch summarised.
    pub epoch: usize,
    /// Mean return.
    pub mean_return: Summary,
    /// Normalized return.
    pub normalized_return: Summary,
    /// CVaR_α.
    pub cvar: Summary,
    /// Normalized CVaR.
    pub normalized_cvar: Summary,
    /// AoI.
    pub aoi: Summary,
    /// Power dBm.
    pub power_dbm: Summary,
    /// Violation %.
    pub violation_pct: Summary,
}

/// Summary of the rows at `epoch`: an evaluation's own, under the default rule (a report
/// recomputes every interval it shows under its analysis plan's rule).
pub fn table_row(algo: &str, rows: &[ScoreRow], epoch: usize) -> TableRow {
    let at: Vec<&ScoreRow> = rows.iter().filter(|r| r.epoch == epoch).collect();
    let col = |f: &dyn Fn(&ScoreRow) -> f64| {
        Summary::of_units(
            &at.iter()
                .map(|r| ((r.task_index, r.seed), f(r)))
                .collect::<Vec<_>>(),
            Rule::default(),
        )
    };
    TableRow {
        algo: algo.into(),
        epoch,
        mean_return: col(&|r| r.scores.mean_return),
        normalized_return: col(&|r| r.scores.normalized_return),
        cvar: col(&|r| r.scores.cvar),
        normalized_cvar: col(&|r| r.scores.normalized_cvar),
        aoi: col(&|r| r.scores.aoi),
        power_dbm: col(&|r| r.scores.power_dbm.unwrap_or(f64::NAN)),
        violation_pct: col(&|r| r.scores.violation_pct),
    }
}

/// Everything an evaluation produces.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct EvalOutput {
    /// Resolved settings.
    pub config: EvalConfig,
    /// One row per task × seed × epoch, ordered by task, seed, epoch.
    pub rows: Vec<ScoreRow>,
    /// The table at the last epoch.
    pub table: TableRow,
    /// What the evaluation cost (not stored in metrics.json; `profile.json` holds it).
    #[serde(skip)]
    pub cost: EvalCost,
}

/// What an evaluation cost: its fine-tune epochs and its episodes (acting and env steps).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct EvalCost {
    /// (task, seed) units run (`jobs` in files of earlier versions).
    #[serde(alias = "jobs")]
    pub units: usize,
    /// Fine-tune epochs run, over all units.
    pub epochs: usize,
    /// The fine-tune epochs.
    pub finetune: Cost,
    /// Evaluation episodes run, over all units and evaluated epochs.
    pub episodes: usize,
    /// The episodes.
    pub act: Cost,
}

impl std::ops::AddAssign for EvalCost {
    fn add_assign(&mut self, o: EvalCost) {
        self.units += o.units;
        self.epochs += o.epochs;
        self.finetune += o.finetune;
        self.episodes += o.episodes;
        self.act += o.act;
    }
}

impl EvalOutput {
    /// The output of `cfg` with `rows` (ordered by task, seed, epoch): the table of its
    /// own label at the last evaluated epoch.
    pub(crate) fn of_rows(cfg: &EvalConfig, rows: Vec<ScoreRow>) -> Self {
        let label = cfg.algo.label();
        let main: Vec<ScoreRow> = rows.iter().filter(|r| r.algo == label).cloned().collect();
        let last = main.iter().map(|r| r.epoch).max().unwrap_or(0);
        let table = table_row(&label, &main, last);
        EvalOutput {
            config: cfg.clone(),
            rows,
            table,
            cost: EvalCost::default(),
        }
    }
}

fn opt(x: Option<f64>) -> String {
    x.map_or(String::new(), |v| format!("{v}"))
}

/// The columns of a row after its labels, from `task_index` to the last score, comma
/// separated (`metrics.csv` and a report's `rows.csv` both end with them; the scores'
/// columns are [`Scores::KEYS`]).
pub(crate) fn metric_fields(r: &ScoreRow) -> String {
    let mut s = format!(
        "{},{},{},{},{}",
        r.task_index,
        r.lambda,
        r.seed,
        r.epoch,
        opt(r.loss)
    );
    for v in r.scores.values() {
        s.push(',');
        s.push_str(&opt(v));
    }
    s
}

/// The names of [`metric_fields`]' columns.
pub(crate) fn metric_columns() -> impl Iterator<Item = &'static str> {
    let keys = Scores::KEYS.iter().map(|k| k.key);
    ["task_index", "lambda", "seed", "epoch", "loss"]
        .into_iter()
        .chain(keys)
}

/// `metrics.csv`: one line per task × seed × epoch.
pub fn rows_csv(rows: &[ScoreRow]) -> String {
    let columns: Vec<&str> = ["algo", "task"]
        .into_iter()
        .chain(metric_columns())
        .collect();
    let mut s = format!("{}\n", columns.join(","));
    for r in rows {
        s.push_str(&format!("{},{},{}\n", r.algo, r.task, metric_fields(r)));
    }
    s
}

/// Writes metrics.csv, metrics.json and summary.json into `out`.
pub fn write_output(out: &Path, o: &EvalOutput) -> Result<()> {
    write_atomic(&out.join("metrics.csv"), rows_csv(&o.rows).as_bytes())?;
    write_atomic(
        &out.join("summary.json"),
        serde_json::to_string_pretty(&o.table)?.as_bytes(),
    )?;
    if o.cost.units > 0 {
        write_profile(
            out,
            "profile",
            &serde_json::json!({"stage": "eval", "algo": o.config.algo.label(), "cost": o.cost}),
        )?;
    }
    // metrics.json last: it holds everything and marks a finished evaluation.
    write_atomic(
        &out.join("metrics.json"),
        serde_json::to_string(o)?.as_bytes(),
    )?;
    Ok(())
}

/// The design §2 table as text.
pub fn format_table(rows: &[TableRow]) -> String {
    let mut s = format!(
        "{:<12} {:>5} {:>18} {:>14} {:>14} {:>16} {:>14} {:>14}\n",
        "algorithm",
        "epoch",
        "avg return",
        "norm. return",
        "CVaR (norm.)",
        "AoI",
        "power dBm",
        "violation %"
    );
    for r in rows {
        s.push_str(&format!(
            "{:<12} {:>5} {:>18} {:>14} {:>14} {:>16} {:>14} {:>14}\n",
            r.algo,
            r.epoch,
            r.mean_return.fmt(1),
            r.normalized_return.fmt(2),
            r.normalized_cvar.fmt(2),
            r.aoi.fmt(2),
            r.power_dbm.fmt(2),
            r.violation_pct.fmt(2)
        ));
    }
    s
}

/// Files that mark a directory as a collection (`tasks.json`, its lock), a train or
/// meta-train run (`config.json`, its checkpoints, status, metrics and state) or a plan.
const FOREIGN_MARKERS: [&str; 10] = [
    "tasks.json",
    ".collect.lock",
    "config.json",
    "status.json",
    "last.ckpt",
    "best.ckpt",
    "metrics.jsonl",
    "state",
    "plan.json",
    "config.toml",
];

/// No silent overwrite by an evaluation: it never writes into a collection, a training run
/// or a plan (`out`); an earlier evaluation in `out`, or any existing `record` path, needs
/// `force`; and `record` is never written over something that is not a regular file.
pub(super) fn check_outputs(out: Option<&Path>, record: Option<&Path>, force: bool) -> Result<()> {
    if let Some(out) = out
        && let Some(marker) = FOREIGN_MARKERS.iter().find(|f| out.join(f).exists())
    {
        refuse!(
            Setting::Out,
            format!(
                " {}: holds {marker}, the mark of a collection, a training run or a plan; an evaluation never writes into one (not even with ",
                out.display()
            ),
            Setting::Force,
            "): give a directory of its own"
        );
    }
    if let Some(out) = out
        && !force
        && ["metrics.json", "metrics.csv", "summary.json"]
            .iter()
            .any(|f| out.join(f).exists())
    {
        refuse!(
            Setting::Out,
            format!(
                " {}: holds an earlier evaluation (metrics.json); pass ",
                out.display()
            ),
            Setting::Force,
            " to overwrite it"
        );
    }
    if let Some(r) = record
        && let Ok(m) = std::fs::symlink_metadata(r)
    {
        if !m.file_type().is_file() {
            refuse!(
                Setting::Record,
                format!(
                    " {}: exists and is not a regular file; give a new .mcap path",
                    r.display()
                )
            );
        }
        if !force {
            refuse!(
                Setting::Record,
                format!(" {}: the file exists; pass ", r.display()),
                Setting::Force,
                " to overwrite it"
            );
        }
    }
    Ok(())
}
