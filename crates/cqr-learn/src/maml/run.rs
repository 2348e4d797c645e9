//! Run plumbing shared by meta-training and multi-task training: the run directory, its
//! checkpoints, `metrics.jsonl`, and resuming. Nothing here is part of the algorithm.
//!
//! A run directory holds:
//!
//! | file | content |
//! |---|---|
//! | `config.json` | the resolved config, the train task names and the data's identity, [`RunOptions::data`] (written first) |
//! | `status.json` | `{"state": "running" \| "finished" \| "diverged", "epoch": N, "epochs": M}` |
//! | `profile.json` | this invocation's epochs, their FLOPs ([`crate::thread_flops`]), thread CPU seconds and matrix kernel (the stage profile; written when it ends) |
//! | `metrics.jsonl` | one [`EpochMetrics`] per line, epoch 1 first |
//! | `last.ckpt` | θ after the latest epoch ([`crate::Checkpoint`]) |
//! | `best.ckpt` | θ of the epoch with the lowest query loss so far |
//! | `state/LATEST` | name of the newest complete state directory |
//! | `state/epoch-NNNNNN/` | `nets.ckpt` (θ, and θ̂ for `train`), `optim.bin` (Adam), `state.json` (epoch, RNG, best) |
//!
//! `status.json` is rewritten at the start, after every epoch and at the end: `epoch` is the
//! number of epochs done (for `diverged`, the epoch that diverged, whose files are not
//! written), `epochs` the run's total. A run stopped by a hook or killed stays `running`
//! (it can be resumed). A diverged run returns [`Error::Diverged`].
//!
//! Every file is written to a temporary name and renamed; a state directory only counts
//! once `LATEST` names it, so an interrupted run resumes from its last complete epoch, and
//! because every random draw comes from the saved RNG, the resumed run is bit for bit the
//! uninterrupted one (metrics lines of epochs after the state are dropped and recomputed).
//! Temporary files are named `.NAME.tmp-PID` ([`uav_env::temp_path`]); those of a killed
//! run are removed when the next one starts.

use std::io::Write;
use std::ops::ControlFlow;
use std::path::{Path, PathBuf};

use burn::prelude::*;
use serde::{Deserialize, Serialize};
use uav_env::textfile::MAX_TEXT_BYTES;

pub use super::run_dir::{MAX_METRICS_BYTES, MAX_RUN_STATE_BYTES, holds_run_remains};
use super::run_dir::{
    STATE_DIR, io_err, json_err, load_state, prune_states, read_run_file, remove_stale_temps,
    resolved_config, save_state, truncate_metrics, write_atomic,
};
use crate::algorithm::Algorithm;
use crate::checkpoint::{fnv1a, save_nets};
use crate::error::{Error, Result};
use crate::maml::meta_learner::MetaLearner;
use crate::maml::multitask::{MultiTaskLearner, TrainConfig};
pub use crate::maml::state::EpochMetrics;
use crate::maml::state::TrainState;
use crate::maml::{MetaConfig, TaskData};
use crate::qnet::AgentNets;

/// Callbacks of a run (progress bars, early stop). Every method has a default, and `()`
/// is the no-op.
pub trait RunHooks {
    /// Called once before the first epoch runs: epochs already done (resume), and total.
    fn on_start(&mut self, _done: usize, _total: usize) {}
    /// Called after every epoch, once its files are written. `Break` stops the run there
    /// (as an interruption would; it can be resumed).
    fn on_epoch(&mut self, _metrics: &EpochMetrics) -> ControlFlow<()> {
        ControlFlow::Continue(())
    }
}

impl RunHooks for () {}

/// Where a run writes, and whether it continues an earlier one.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RunOptions {
    /// The run directory (created if missing).
    pub out: PathBuf,
    /// Continue the run in `out` from its last complete epoch. Without it, `out` must be
    /// new or empty.
    pub resume: bool,
    /// The identity of the train data (e.g. the SHA-256 of the collection's `tasks.json`),
    /// recorded in `config.json`: a resume on other data is refused. `None` records none.
    pub data: Option<String>,
}

impl RunOptions {
    /// A fresh run into `out`.
    pub fn new(out: impl Into<PathBuf>) -> Self {
        Self {
            out: out.into(),
            resume: false,
            data: None,
        }
    }

    /// The same, resuming.
    pub fn resuming(mut self, resume: bool) -> Self {
        self.resume = resume;
        self
    }

    /// The same, recording the train data's identity ([`RunOptions::data`]).
    pub fn with_data(mut self, id: impl Into<String>) -> Self {
        self.data = Some(id.into());
        self
    }
}

/// What a run ended with.
#[derive(Debug)]
pub struct RunSummary {
    /// Epochs done (including those of earlier, resumed parts).
    pub epochs: usize,
    /// Epoch of `best.ckpt` (0 if no epoch ran).
    pub best_epoch: usize,
    /// Its query loss (NaN if no epoch ran).
    pub best_query_loss: f32,
    /// θ after the last epoch (plain device).
    pub nets: AgentNets,
    /// True when a hook stopped the run before `epochs` of the config.
    pub stopped: bool,
    /// The run directory.
    pub out: PathBuf,
}

/// What the run loop drives: a meta-learner or a multi-task learner.
trait Trainee {
    fn algorithm(&self) -> Algorithm;
    fn epoch(&self) -> usize;
    fn run_epoch(&mut self) -> Result<EpochMetrics>;
    fn online(&self) -> &AgentNets;
    fn snapshot(&self) -> Result<TrainState>;
    fn restore(&mut self, s: TrainState) -> Result<()>;
}

impl Trainee for MetaLearner<'_> {
    fn algorithm(&self) -> Algorithm {
        self.config().learner.algorithm
    }
    fn epoch(&self) -> usize {
        MetaLearner::epoch(self)
    }
    fn run_epoch(&mut self) -> Result<EpochMetrics> {
        let s = self.meta_epoch()?;
        Ok(EpochMetrics {
            epoch: MetaLearner::epoch(self),
            tasks: s.tasks,
            support: s.support,
            query: s.query,
            grad_norm: s.grad_norm,
            steps: MetaLearner::steps(self),
        })
    }
    fn online(&self) -> &AgentNets {
        self.params()
    }
    fn snapshot(&self) -> Result<TrainState> {
        MetaLearner::snapshot(self)
    }
    fn restore(&mut self, s: TrainState) -> Result<()> {
        MetaLearner::restore(self, s)
    }
}

impl Trainee for MultiTaskLearner {
    fn algorithm(&self) -> Algorithm {
        self.config().learner.algorithm
    }
    fn epoch(&self) -> usize {
        MultiTaskLearner::epoch(self)
    }
    fn run_epoch(&mut self) -> Result<EpochMetrics> {
        self.train_epoch()
    }
    fn online(&self) -> &AgentNets {
        MultiTaskLearner::online(self)
    }
    fn snapshot(&self) -> Result<TrainState> {
        MultiTaskLearner::snapshot(self)
    }
    fn restore(&mut self, s: TrainState) -> Result<()> {
        MultiTaskLearner::restore(self, s)
    }
}

/// Meta-trains θ with MAML (Algorithm 1) on `tasks`, writing the run into `opts.out`
/// (see the module docs). The entry point of `mcqr-cli meta-train` and of `reproduce`.
pub fn meta_train(
    cfg: &MetaConfig,
    tasks: &[TaskData],
    opts: &RunOptions,
    hooks: &mut dyn RunHooks,
) -> Result<RunSummary> {
    let mut learner = MetaLearner::new(cfg.clone(), tasks)?;
    let resolved = resolved_config("meta-train", cfg, tasks)?;
    drive(&mut learner, resolved, cfg.epochs, opts, hooks)
}

/// Trains a plain algorithm on the pooled train tasks (see [`MultiTaskLearner`]), writing
/// the run into `opts.out`. The entry point of `mcqr-cli train`.
pub fn train(
    cfg: &TrainConfig,
    tasks: &[TaskData],
    opts: &RunOptions,
    hooks: &mut dyn RunHooks,
) -> Result<RunSummary> {
    let mut learner = MultiTaskLearner::new(cfg.clone(), tasks)?;
    let resolved = resolved_config("train", cfg, tasks)?;
    drive(&mut learner, resolved, cfg.epochs, opts, hooks)
}

/// `status.json` of a run directory (see the module docs).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum RunState {
    /// Started, not finished (or stopped, or killed).
    Running,
    /// Every epoch done.
    Finished,
    /// Stopped by a non-finite loss, gradient or parameter.
    Diverged,
}

/// The content of `status.json`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct RunStatus {
    /// Where the run is.
    pub state: RunState,
    /// Epochs done (for `diverged`: the epoch that diverged).
    pub epoch: usize,
    /// The run's total epochs.
    pub epochs: usize,
}

impl RunStatus {
    /// Reads `status.json` of the run directory `out`.
    pub fn read(out: &Path) -> Result<Self> {
        let path = out.join(STATUS);
        let bytes = read_run_file(&path, STATUS, MAX_RUN_STATE_BYTES)?;
        serde_json::from_slice(&bytes).map_err(json_err("status.json"))
    }

    fn write(&self, out: &Path) -> Result<()> {
        let json = serde_json::to_vec(self).map_err(json_err("run status"))?;
        write_atomic(&out.join(STATUS), &json)
    }
}

const STATUS: &str = "status.json";

/// The first place where two JSON values differ, as a path (`config.inner_lr`).
fn first_difference(a: &serde_json::Value, b: &serde_json::Value, at: &str) -> Option<String> {
    use serde_json::Value;
    match (a, b) {
        (Value::Object(x), Value::Object(y)) => {
            for (k, va) in x {
                let p = if at.is_empty() {
                    k.clone()
                } else {
                    format!("{at}.{k}")
                };
                match y.get(k) {
                    Some(vb) => {
                        if let Some(d) = first_difference(va, vb, &p) {
                            return Some(d);
                        }
                    }
                    None => return Some(p),
                }
            }
            y.keys().find(|k| !x.contains_key(*k)).map(|k| {
                if at.is_empty() {
                    k.clone()
                } else {
                    format!("{at}.{k}")
                }
            })
        }
        _ if a == b => None,
        _ => Some(at.to_string()),
    }
}

/// The resolved config with `epochs` blanked: resuming may extend a run, nothing else.
fn comparable(v: &serde_json::Value) -> serde_json::Value {
    let mut v = v.clone();
    if let Some(c) = v.get_mut("config").and_then(|c| c.as_object_mut()) {
        c.remove("epochs");
    }
    v
}

fn drive(
    trainee: &mut dyn Trainee,
    mut resolved: serde_json::Value,
    total: usize,
    opts: &RunOptions,
    hooks: &mut dyn RunHooks,
) -> Result<RunSummary> {
    let out = opts.out.as_path();
    // Resuming needs a run to resume: a new or empty directory is an error, not a fresh
    // start under a flag that says otherwise (checked before anything is created).
    if opts.resume
        && !out.join("config.json").exists()
        && std::fs::read_dir(out).map_or(true, |mut d| d.next().is_none())
    {
        return Err(Error::config(
            "resume",
            out.display(),
            "a directory holding a run to resume (this one is new or empty: leave out --resume to start the run)",
        ));
    }
    std::fs::create_dir_all(out).map_err(io_err(out))?;
    remove_stale_temps(out)?;
    if let Some(id) = &opts.data {
        resolved["data"] = serde_json::Value::String(id.clone());
    }
    let metrics_path = out.join("metrics.jsonl");
    check_run_dir(out, &resolved, opts)?;
    let mut best = open_run(trainee, &resolved, total, opts, &metrics_path)?;

    hooks.on_start(trainee.epoch(), total);
    let status = |state, epoch| RunStatus {
        state,
        epoch,
        epochs: total,
    };
    status(RunState::Running, trainee.epoch()).write(out)?;
    let mut stopped = false;
    let (flops, cpu) = (crate::thread_flops(), cpu_time::ThreadTime::now());
    let first_epoch = trainee.epoch();
    while trainee.epoch() < total {
        let m = match trainee.run_epoch() {
            Ok(m) => m,
            Err(e) => {
                if let Error::Diverged { epoch, .. } = &e {
                    status(RunState::Diverged, *epoch).write(out)?;
                }
                return Err(e);
            }
        };
        record_epoch(trainee, &m, &mut best, out, &metrics_path)?;
        status(RunState::Running, trainee.epoch()).write(out)?;
        if hooks.on_epoch(&m).is_break() {
            stopped = trainee.epoch() < total;
            break;
        }
    }
    let cost = (crate::thread_flops() - flops, cpu.elapsed().as_secs_f64());
    write_profile(out, trainee, trainee.epoch() - first_epoch, cost)?;
    if trainee.epoch() >= total {
        status(RunState::Finished, trainee.epoch()).write(out)?;
    }
    let (best_epoch, best_query_loss) = best.unwrap_or((0, f32::NAN));
    Ok(RunSummary {
        epochs: trainee.epoch(),
        best_epoch,
        best_query_loss,
        nets: trainee.online().valid(),
        stopped,
        out: out.to_path_buf(),
    })
}

/// Checks that `out` may hold the run of config `resolved`: a new or empty directory, or
/// with `opts.resume` a run of the same config (its number of epochs aside).
fn check_run_dir(out: &Path, resolved: &serde_json::Value, opts: &RunOptions) -> Result<()> {
    let config_path = out.join("config.json");
    if config_path.exists() {
        if !opts.resume {
            return Err(Error::config(
                "out",
                out.display(),
                "a new or empty directory (it holds a run; resume it or pick another)",
            ));
        }
        let bytes = read_run_file(&config_path, "config.json of the run", MAX_TEXT_BYTES)?;
        let saved: serde_json::Value =
            serde_json::from_slice(&bytes).map_err(json_err("config.json of the run"))?;
        if let Some(field) = first_difference(&comparable(&saved), &comparable(resolved), "") {
            if field == "data" {
                return Err(Error::config(
                    "resume",
                    format!(
                        "train data {} (recorded in {}: {})",
                        resolved.get("data").unwrap_or(&serde_json::Value::Null),
                        config_path.display(),
                        saved.get("data").unwrap_or(&serde_json::Value::Null)
                    ),
                    "the data the run was trained on (re-collected or other data: start a new run)",
                ));
            }
            return Err(Error::config(
                "resume",
                format!("`{field}` differs from {}", config_path.display()),
                "the run's own settings (only the number of epochs may change)",
            ));
        }
    } else if std::fs::read_dir(out)
        .map_err(io_err(out))?
        .next()
        .is_some()
    {
        return Err(if opts.resume {
            // Files but no config.json: not a run this build can resume with the same
            // settings; starting afresh would overwrite its checkpoints.
            Error::config(
                "resume",
                format!("{} has no config.json", out.display()),
                "a run directory with its config.json (or a new, empty directory)",
            )
        } else {
            Error::config("out", out.display(), "a new or empty directory")
        });
    }
    Ok(())
}

/// Writes the run's config.json and, with `opts.resume`, restores the saved state of the
/// run in `out` (if it has one) into `trainee`, after checking that it is not longer than
/// `total` epochs and that its metrics history is intact. Returns the best (epoch, query
/// loss) so far.
fn open_run(
    trainee: &mut dyn Trainee,
    resolved: &serde_json::Value,
    total: usize,
    opts: &RunOptions,
    metrics_path: &Path,
) -> Result<Option<(usize, f32)>> {
    let out = opts.out.as_path();
    let mut best = None;
    // Resume from the last complete epoch, if there is one. A run is extended, never
    // shortened: its checkpoints hold `epoch` epochs, and config.json must say as many.
    let saved = if opts.resume { load_state(out)? } else { None };
    if let Some((state, _, _)) = &saved
        && state.epoch > total
    {
        return Err(Error::config(
            "epochs",
            total,
            format!(
                "at least {} (the run in {} has done {} epochs; resuming may extend a run, not shorten it)",
                state.epoch,
                out.display(),
                state.epoch
            ),
        ));
    }
    let json = serde_json::to_vec_pretty(&resolved).map_err(json_err("run config"))?;
    write_atomic(&out.join("config.json"), &json)?;
    if opts.resume {
        let mut metrics_fnv = None;
        if let Some((state, saved_best, fnv)) = saved {
            trainee.restore(state)?;
            best = saved_best;
            metrics_fnv = fnv;
        }
        prune_states(&out.join(STATE_DIR));
        truncate_metrics(metrics_path, trainee.epoch())?;
        // The history the state was saved with must still be there, whole.
        if let Some(want) = metrics_fnv {
            let kept =
                match read_run_file(metrics_path, "metrics.jsonl of the run", MAX_METRICS_BYTES) {
                    Ok(bytes) => bytes,
                    Err(Error::Io { .. }) => Vec::new(),
                    Err(e) => return Err(e),
                };
            if fnv1a(&kept) != want {
                return Err(Error::config(
                    "resume",
                    format!(
                        "{}: its epochs 1…{} differ from those saved with the state (truncated or edited)",
                        metrics_path.display(),
                        trainee.epoch()
                    ),
                    "the run's intact metrics history; start a new run",
                ));
            }
        }
    }
    Ok(best)
}

/// Saves epoch `m` of the run in `out`: the last checkpoint, the best one when its query
/// loss is the lowest so far (updating `best`), its metrics line and the resumable state.
fn record_epoch(
    trainee: &dyn Trainee,
    m: &EpochMetrics,
    best: &mut Option<(usize, f32)>,
    out: &Path,
    metrics_path: &Path,
) -> Result<()> {
    let extra = serde_json::json!({
        "epoch": m.epoch,
        "support": m.support,
        "query": m.query,
    });
    save_nets(
        out.join("last.ckpt"),
        trainee.online(),
        None,
        Some(trainee.algorithm()),
        extra.clone(),
    )?;
    if best.is_none_or(|(_, b)| m.query.total < b) {
        save_nets(
            out.join("best.ckpt"),
            trainee.online(),
            None,
            Some(trainee.algorithm()),
            extra,
        )?;
        *best = Some((m.epoch, m.query.total));
    }
    let mut line = serde_json::to_string(m).map_err(json_err("metrics"))?;
    line.push('\n');
    let mut f = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(metrics_path)
        .map_err(io_err(metrics_path))?;
    f.write_all(line.as_bytes())
        .and_then(|()| f.flush())
        .map_err(io_err(metrics_path))?;
    save_state(
        out,
        &trainee.snapshot()?,
        trainee.algorithm(),
        *best,
        metrics_path,
    )?;
    Ok(())
}

/// Writes the run's `profile.json`: its stage, algorithm, epochs run by this call, their
/// cost (`flops` of the matrix kernels, `cpu_s` of this thread) and the kernel that ran them.
fn write_profile(
    out: &Path,
    trainee: &dyn Trainee,
    epochs_run: usize,
    (flops, cpu_s): (u64, f64),
) -> Result<()> {
    let profile = serde_json::json!({
        "stage": if trainee.algorithm().is_meta() { "meta-train" } else { "train" },
        "algorithm": trainee.algorithm(),
        "epochs_run": epochs_run,
        "cost": {"flops": flops, "cpu_s": cpu_s},
        "kernel": crate::matmul::Kernel::detected().name(),
    });
    let json = serde_json::to_vec_pretty(&profile).map_err(json_err("run profile"))?;
    write_atomic(&out.join("profile.json"), &json)?;
    Ok(())
}
