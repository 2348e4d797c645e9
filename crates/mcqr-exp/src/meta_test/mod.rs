//! Meta-test (design §5): fine-tune on unseen test tasks, then greedy episodes.
//!
//! For every test task of a collection (`DIR/tasks.json`, `DIR/test/*.mcap`) and every
//! seed: start from the meta-learned networks of a run directory or from a random
//! initialisation, fine-tune offline on the task's dataset (support + query) with the
//! algorithm's loss, and after every fine-tune epoch (and once before the first) run
//! greedy episodes of the task side by side ([`uav_env::evaluate`]). The RW and det
//! baselines go through the same path without fine-tuning. Writes per-task, per-epoch
//! metrics (`metrics.csv`, `metrics.json`) and the design §2 table (`summary.json`, printed).
//!
//! (task, seed) units run on a pool of worker threads; every unit's seeds derive from its
//! indices only, so the numbers do not depend on the thread count.

mod config;
mod init;
mod output;
mod record;
mod request;
mod runner;
mod seed_job;

pub use crate::parallel::default_jobs;
pub use config::{BaselineName, EvalAlgo, EvalConfig, Init, check_eval, risk_label, units};
pub use init::{check_run_health, resolve_checkpoint, run_health, unfinished_inits};
pub use output::{EvalCost, EvalOutput, TableRow, format_table, rows_csv, table_row, write_output};
pub(crate) use output::{metric_columns, metric_fields};
pub use record::record_rollouts;
pub use request::Ready;
pub use runner::{
    NetPolicy, TaskSet, evaluate_seed, evaluate_tasks, merge_seeds, open_eval_tasks,
    open_test_tasks, with_finetune_target,
};
pub use seed_job::{EvalSeedJob, EvalSpec, ROWS_JSON, read_seed_rows};
pub use uav_env::ScoreRow;
pub use uav_env::manifest::TestTask;

#[cfg(test)]
mod tests;
