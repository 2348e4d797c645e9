//! What the report reads: every evaluation's outputs by purpose, and the extra rows files
//! (Python baselines) beside them.

use std::path::{Path, PathBuf};

use anyhow::Result;

use crate::config::ExperimentConfig;
use crate::meta_test::{EvalAlgo, EvalConfig, EvalOutput, table_row};
use crate::setting::Setting;
use crate::{refusal, refuse};

/// All outputs of the evaluations, by purpose.
#[derive(Debug, Clone)]
pub struct Results {
    /// The configuration.
    pub config: ExperimentConfig,
    /// Main meta-test of every algorithm and baseline, Table I order; then the CVaR
    /// rows of the CQR learners (their rows split out of the same evaluations), then any
    /// extra rows (Python baselines).
    pub main: Vec<EvalOutput>,
    /// Fig. 2a: (rows, outputs of M-CTDE-CQR and CTDE-CQR).
    pub sizes: Vec<(usize, Vec<EvalOutput>)>,
    /// Fig. 2b: (train tasks, output; 0 = random init CTDE-CQR).
    pub task_counts: Vec<(usize, EvalOutput)>,
    /// Fig. 2c: (λ, outputs of M-CTDE-CQR and CTDE-CQR), in the config's λ order.
    pub lambdas: Vec<(f64, Vec<EvalOutput>)>,
    /// Wall seconds of this invocation.
    pub wall_s: f64,
}

impl Results {
    /// Rows of every evaluation it holds: Table I's and the figures'.
    pub fn row_count(&self) -> usize {
        self.main
            .iter()
            .chain(self.sizes.iter().flat_map(|(_, v)| v))
            .chain(self.task_counts.iter().map(|(_, o)| o))
            .chain(self.lambdas.iter().flat_map(|(_, v)| v))
            .map(|o| o.rows.len())
            .sum()
    }
}

/// Splits an evaluation with extra acting rules into one output per label (the main one
/// first), each with its own table at its own last epoch.
pub(crate) fn split_by_label(o: EvalOutput) -> Vec<EvalOutput> {
    let mut labels: Vec<String> = Vec::new();
    for r in &o.rows {
        if !labels.contains(&r.algo) {
            labels.push(r.algo.clone());
        }
    }
    if labels.len() <= 1 {
        return vec![o];
    }
    labels
        .iter()
        .map(|l| {
            let rows: Vec<_> = o.rows.iter().filter(|r| &r.algo == l).cloned().collect();
            let last = rows.iter().map(|r| r.epoch).max().unwrap_or(0);
            EvalOutput {
                config: o.config.clone(),
                table: table_row(l, &rows, last),
                rows,
                cost: Default::default(),
            }
        })
        .collect()
}

/// Whether `name` is (case-insensitively) the label of a built-in Table I row: one of the
/// ten algorithms, a baseline (`RW`, `random`, `det`), either acting by CVaR
/// (`M-CTDE-CQR (CVaR 0.15)`).
pub fn is_builtin_row(name: &str) -> bool {
    let base = name.trim();
    let base = base
        .split_once(" (")
        .map_or(base, |(b, _)| b)
        .trim()
        .to_ascii_lowercase();
    ["rw", "random", "det", "external"].contains(&base.as_str())
        || cqr_learn::Algorithm::ALL.iter().any(|a| a.name() == base)
}

/// A rows file given with `--extra-rows`, read and checked: it exists, is one, and its
/// algorithm's name is not a built-in row's (the table would hold two rows of one name).
pub fn read_extra_rows(path: &Path) -> Result<uav_env::RowsFile> {
    let f = uav_env::RowsFile::read(path)
        .map_err(|e| refusal!(Setting::ExtraRows, format!(" {}: {e}", path.display())))?;
    if is_builtin_row(&f.algo) {
        refuse!(
            Setting::ExtraRows,
            format!(
                " {}: its rows are named {:?}, the name of a built-in row; score them under another name (mcqr_env.score_policy(…, algo=\"py-…\"))",
                path.display(),
                uav_env::textfile::short(f.algo.clone())
            )
        );
    }
    Ok(f)
}

/// Checks every `--extra-rows` file before anything is planned or run
/// ([`read_extra_rows`]); two files of one row name are refused too.
pub fn check_extra_rows(paths: &[PathBuf]) -> Result<()> {
    let mut names: Vec<String> = Vec::new();
    for p in paths {
        let f = read_extra_rows(p)?;
        let name = f.algo.to_ascii_lowercase();
        if names.contains(&name) {
            refuse!(
                Setting::ExtraRows,
                format!(" {}: a second rows file named {:?}", p.display(), f.algo)
            );
        }
        names.push(name);
    }
    Ok(())
}

/// Table I rows from a rows file (`mcqr-score-rows`, e.g. a Python baseline scored with
/// `mcqr_env.score_policy`): refused unless it was scored on the collection in `data`
/// (the SHA-256 of its `tasks.json`), so its rows pair with ours unit by unit.
pub fn extra_rows(path: &Path, data: &Path, c: &ExperimentConfig) -> Result<EvalOutput> {
    let f = read_extra_rows(path)?;
    let (_, sha) = uav_env::Manifest::read_with_sha256(data).map_err(|e| anyhow::anyhow!("{e}"))?;
    if f.data_manifest_sha256 != sha {
        refuse!(
            Setting::ExtraRows,
            format!(
                " {}: scored on the collection whose tasks.json has SHA-256 {}, but this run's {} has {sha}; score it on this run's data (mcqr_env.score_policy(…, \"{}\"))",
                path.display(),
                f.data_manifest_sha256,
                data.join("tasks.json").display(),
                data.display()
            )
        );
    }
    if let Some(r) = f.rows.iter().find(|r| r.epoch != 0) {
        refuse!(
            Setting::ExtraRows,
            format!(
                " {}: row of task {} seed {} has epoch {}; extra rows are scored without fine-tuning (epoch 0)",
                path.display(),
                r.task,
                r.seed,
                r.epoch
            )
        );
    }
    let mut cfg = EvalConfig::new(data.to_path_buf(), EvalAlgo::External);
    cfg.finetune_epochs = 0;
    cfg.seeds = c.meta_test.seeds;
    cfg.episodes = c.meta_test.episodes;
    Ok(EvalOutput {
        config: cfg,
        table: table_row(&f.algo, &f.rows, 0),
        rows: f.rows,
        cost: Default::default(),
    })
}
