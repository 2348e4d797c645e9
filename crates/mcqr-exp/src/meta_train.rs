//! Meta-training (paper §III-C): one MAML seed of a meta algorithm on the train tasks of a
//! collection, as a job of a plan ([`MetaTrainJob`]).
//!
//! The run directory holds the learner's checkpoints and its `status.json`; its marker
//! (`stage.json`, [`crate::job`]) records the run's settings, the SHA-256 of its
//! collection's `tasks.json` and of every file, so re-collected data invalidate it and a
//! damaged finished run is recomputed. A run killed mid-way continues from its last
//! complete epoch.

use std::ops::ControlFlow;
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, Result};
use cqr_learn::Algorithm;
use cqr_learn::maml::run::holds_run_remains;
use cqr_learn::maml::{EpochMetrics, MetaConfig, RunHooks, RunOptions, TaskData, meta_train};
use serde::{Deserialize, Serialize};
use uav_env::{Collection, DatasetShape, Manifest};

use crate::hooks::{Bar, Progress};
use crate::job::{JobCtx, MARKER, StageJob, damaged_output, files_in, finished, write_marker};
use crate::setting::Setting;
use crate::{refusal, refuse};

/// The train tasks of a finished collection, through its verified manifest.
pub fn load_train_tasks(data: &Path) -> Result<Vec<TaskData>> {
    Ok(load_train(data, None)?.0)
}

/// The train tasks of a collection of either kind, UAV or generic (the first `limit`),
/// through its verified manifest (every file's size, SHA-256 and metadata checked), and
/// the shape of their rows (what the networks are built for).
pub fn load_train(dir: &Path, limit: Option<usize>) -> Result<(Vec<TaskData>, DatasetShape)> {
    let (m, mut sets) = Collection::load_train(dir)
        .map_err(|e| refusal!(Setting::Data, format!(" {}: {e}", dir.display())))?;
    if let Some(n) = limit {
        if n == 0 || n > sets.len() {
            refuse!(
                Setting::Tasks,
                format!(
                    " {n}: allowed 1..={} (train tasks of {})",
                    sets.len(),
                    dir.display()
                )
            );
        }
        sets.truncate(n);
    }
    Ok((sets.into_iter().map(TaskData::from).collect(), m.shape()))
}

/// The marker key of a meta-training run: its settings and its data (the SHA-256 of the
/// collection's `tasks.json`).
pub(crate) fn meta_key(cfg: &MetaConfig, data_sha256: &str) -> serde_json::Value {
    serde_json::json!({"meta": cfg, "data": data_sha256})
}

/// One meta-training seed: everything it needs, resolved.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MetaTrainJob {
    /// The meta algorithm.
    pub algo: Algorithm,
    /// Seed index.
    pub seed: usize,
    /// It trains on the first `tasks` train tasks.
    pub tasks: usize,
    /// The collection it reads (relative to the plan's directory).
    pub data: PathBuf,
    /// Its run directory (`runs/<algo>/seed-K`).
    pub dir: PathBuf,
    /// Its settings (seed included).
    pub config: MetaConfig,
}

impl MetaTrainJob {
    fn data_sha256(&self, cx: &JobCtx) -> Option<String> {
        Manifest::read_with_sha256(&cx.at(&self.data))
            .ok()
            .map(|(_, s)| s)
    }
}

impl StageJob for MetaTrainJob {
    fn outputs(&self) -> Vec<PathBuf> {
        vec![self.dir.clone()]
    }

    fn key(&self, cx: &JobCtx) -> Result<serde_json::Value> {
        Ok(meta_key(
            &self.config,
            &self.data_sha256(cx).unwrap_or_default(),
        ))
    }

    fn is_done(&self, cx: &JobCtx) -> Result<bool> {
        Ok(finished(&cx.at(&self.dir), &self.key(cx)?))
    }

    fn run(&self, cx: &JobCtx, label: &str, progress: &dyn Progress) -> Result<()> {
        let t = Instant::now();
        let dir = cx.at(&self.dir);
        let data = cx.at(&self.data);
        let train = load_train_tasks(&data)?;
        let (_, data_sha256) =
            Manifest::read_with_sha256(&data).map_err(|e| anyhow::anyhow!("{e}"))?;
        let tasks = train.get(..self.tasks).with_context(|| {
            format!(
                "{}: {} train tasks, but the run trains on {}",
                data.display(),
                train.len(),
                self.tasks
            )
        })?;
        let key = meta_key(&self.config, &data_sha256);
        if let Some(file) = damaged_output(&dir, &key) {
            // A finished run of these settings whose files are no longer the bytes it
            // recorded: resuming would keep (and re-record) the damage. The run is
            // deterministic, so it is recomputed from the start.
            progress.line(&format!(
                "{}: {file} differs from its recorded SHA-256; recomputing the run",
                dir.display()
            ));
            clear_run(&dir)?;
        }
        let resume = dir.join("config.json").is_file();
        if !resume && holds_run_remains(&dir, &[MARKER]) {
            // A run's files but no config.json: what a clear cut short leaves (the files it
            // had not reached yet), never a run that can resume. The directory is this job's
            // alone (its lock is held), so it is cleared and the run computed from the start.
            // A directory holding anything else is left for the run to refuse, naming it.
            progress.line(&format!(
                "{}: no config.json (a run whose clearing was cut short); recomputing the run",
                dir.display()
            ));
            clear_run(&dir)?;
        }
        let bar = progress.bar(self.config.epochs as u64, label);
        let mut hooks = BarHooks(bar.as_ref());
        let opts = RunOptions::new(&dir).with_data(&data_sha256);
        let first = meta_train(
            &self.config,
            tasks,
            &opts.clone().resuming(resume),
            &mut hooks,
        );
        match first {
            // A run of other settings or other data, which the learner names: start it
            // over. Any other error (IO, a full disk, a divergence) stops the job and
            // leaves the run as it was.
            Err(cqr_learn::Error::Config {
                field: "resume", ..
            }) if resume => {
                clear_run(&dir)?;
                meta_train(&self.config, tasks, &opts, &mut hooks)?;
            }
            other => {
                other?;
            }
        }
        bar.finish();
        write_marker(&dir, &key, t.elapsed().as_secs_f64(), &files_in(&dir)?)
    }
}

/// Removes the run directory `dir` and everything in it.
fn clear_run(dir: &Path) -> Result<()> {
    std::fs::remove_dir_all(dir).with_context(|| format!("clearing {}", dir.display()))
}

/// Advances a bar once per meta-training epoch.
struct BarHooks<'a>(&'a dyn Bar);

impl RunHooks for BarHooks<'_> {
    fn on_start(&mut self, done: usize, _total: usize) {
        self.0.inc(done as u64);
    }
    fn on_epoch(&mut self, _m: &EpochMetrics) -> ControlFlow<()> {
        self.0.inc(1);
        ControlFlow::Continue(())
    }
}
