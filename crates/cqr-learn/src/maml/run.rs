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
use rand_pcg::Pcg64;
use serde::{Deserialize, Serialize};
use uav_env::textfile::MAX_TEXT_BYTES;

use crate::algorithm::Algorithm;
use crate::checkpoint::{Checkpoint, MAX_CHECKPOINT_BYTES, fnv1a, save_nets};
use crate::error::{Error, Result};
use crate::maml::meta_learner::MetaLearner;
use crate::maml::multitask::{MultiTaskLearner, TrainConfig};
pub use crate::maml::state::EpochMetrics;
use crate::maml::state::TrainState;
use crate::maml::{MetaConfig, TaskData};
use crate::qnet::AgentNets;
use crate::trainer::train_device;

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

fn json_err(what: &str) -> impl FnOnce(serde_json::Error) -> Error + '_ {
    move |source| Error::Json {
        what: what.to_string(),
        source,
    }
}

fn resolved_config<C: Serialize>(
    command: &str,
    cfg: &C,
    tasks: &[TaskData],
) -> Result<serde_json::Value> {
    Ok(serde_json::json!({
        "command": command,
        "config": serde_json::to_value(cfg).map_err(json_err("run config"))?,
        "tasks": tasks.iter().map(|t| t.name.clone()).collect::<Vec<_>>(),
    }))
}

/// The largest `status.json` or `state.json` of a run read (1 MiB; they hold a few
/// counters, an RNG state and two checksums: ≈ 0.3 KB).
pub const MAX_RUN_STATE_BYTES: u64 = 1 << 20;

/// The largest `metrics.jsonl` of a run read (4 GiB; it is read again at every epoch's
/// state): one line per epoch of ≈ 0.3 KB at the paper's 5 tasks per epoch (its 100 epochs
/// ≈ 30 KB) and ≈ 6 bytes more per further task, so 100,000 epochs of 1,000 tasks each
/// ≈ 0.6 GB.
pub const MAX_METRICS_BYTES: u64 = 4 << 30;

/// The run's own file `path` (`what` in errors), read by the bounded reader (only a
/// regular file, at most `limit` bytes); a missing or unreadable file stays
/// [`Error::Io`].
fn read_run_file(path: &Path, what: &str, limit: u64) -> Result<Vec<u8>> {
    uav_env::textfile::read_bytes_bounded(path, what, limit).map_err(|e| match e {
        uav_env::Error::Io { source, .. } => Error::Io {
            path: path.to_path_buf(),
            source,
        },
        e => Error::config(
            "out",
            e,
            "a run directory written by this tool (its files regular and of their usual size)",
        ),
    })
}

fn io_err(path: &Path) -> impl FnOnce(std::io::Error) -> Error + '_ {
    move |source| Error::Io {
        path: path.to_path_buf(),
        source,
    }
}

/// Writes `bytes` to `path` through the project's one atomic write
/// ([`uav_env::write_atomic`]: temporary file, fsync, rename).
fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    Ok(uav_env::write_atomic(path, bytes)?)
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

/// `state.json` of a state directory.
#[derive(Debug, Serialize, Deserialize)]
struct StateFile {
    epoch: usize,
    steps: u64,
    rng: Pcg64,
    best: Option<(usize, f32)>,
    /// FNV-1a of `optim.bin` (absent in states written before it existed).
    #[serde(default)]
    optim_fnv: Option<u64>,
    /// FNV-1a of `metrics.jsonl` as it was when this state was saved (its epochs 1 …
    /// `epoch`).
    #[serde(default)]
    metrics_fnv: Option<u64>,
    /// FNV-1a of this state's `nets.ckpt` (absent in states written before it existed):
    /// networks put in its place (another run's) are refused on resume.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    nets_fnv: Option<u64>,
}

const STATE_DIR: &str = "state";
const LATEST: &str = "LATEST";

/// The entries of a run directory (the table of the module docs).
const RUN_ENTRIES: [&str; 7] = [
    "config.json",
    "status.json",
    "profile.json",
    "metrics.jsonl",
    "last.ckpt",
    "best.ckpt",
    STATE_DIR,
];

/// Whether `dir` holds something, and nothing but entries a run writes (the module docs'
/// table, their temporary files) and the names in `beside`: a run directory, or what is
/// left of one whose removal was cut short. False for an empty or unreadable directory and
/// for one with any other entry.
pub fn holds_run_remains(dir: &Path, beside: &[&str]) -> bool {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return false;
    };
    let mut any = false;
    for e in entries {
        let Ok(e) = e else { return false };
        let name = e.file_name();
        let name = name.to_string_lossy();
        let ours = RUN_ENTRIES.contains(&&*name)
            || beside.contains(&&*name)
            || (name.starts_with('.') && name.contains(".tmp-"));
        if !ours {
            return false;
        }
        any = true;
    }
    any
}

fn save_state(
    out: &Path,
    s: &TrainState,
    algorithm: Algorithm,
    best: Option<(usize, f32)>,
    metrics: &Path,
) -> Result<()> {
    let root = out.join(STATE_DIR);
    let name = format!("epoch-{:06}", s.epoch);
    let dir = root.join(&name);
    std::fs::create_dir_all(&dir).map_err(io_err(&dir))?;
    let nets = Checkpoint::from_nets(
        &s.online,
        s.target.as_ref(),
        Some(algorithm),
        serde_json::json!({ "epoch": s.epoch }),
    )?
    .to_bytes()?;
    write_atomic(&dir.join("nets.ckpt"), &nets)?;
    write_atomic(&dir.join("optim.bin"), &s.optim)?;
    let metrics_bytes = read_run_file(metrics, "metrics.jsonl of the run", MAX_METRICS_BYTES)?;
    let file = StateFile {
        epoch: s.epoch,
        steps: s.steps,
        rng: s.rng.clone(),
        best,
        optim_fnv: Some(fnv1a(&s.optim)),
        metrics_fnv: Some(fnv1a(&metrics_bytes)),
        nets_fnv: Some(fnv1a(&nets)),
    };
    let json = serde_json::to_vec_pretty(&file).map_err(json_err("run state"))?;
    write_atomic(&dir.join("state.json"), &json)?;
    // The state counts from here on.
    write_atomic(&root.join(LATEST), name.as_bytes())?;
    prune_states(&root);
    Ok(())
}

/// Removes every state directory of `root` but the one `LATEST` names (all of them when
/// there is no `LATEST`): older states, a later one whose writing was cut short, and the
/// remains of a removal that was itself cut short. Called after a state is saved and when a
/// run is resumed, so a run killed mid-way leaves no stale state once it has finished.
fn prune_states(root: &Path) {
    let keep = uav_env::textfile::read_bounded(&root.join(LATEST), "state/LATEST", 4096).ok();
    let keep = keep.as_deref().map(str::trim);
    let Ok(entries) = std::fs::read_dir(root) else {
        return;
    };
    for e in entries.flatten() {
        let n = e.file_name();
        let n = n.to_string_lossy();
        if n.starts_with("epoch-") && Some(&*n) != keep {
            // A directory that cannot be removed is left; it is never read.
            let _ = std::fs::remove_dir_all(e.path());
        }
    }
}

/// A saved run state, its best epoch so far (epoch, score) if any, and the checksum of
/// `metrics.jsonl` at that state.
type Saved = (TrainState, Option<(usize, f32)>, Option<u64>);

fn load_state(out: &Path) -> Result<Option<Saved>> {
    let root = out.join(STATE_DIR);
    let latest = root.join(LATEST);
    if !latest.exists() {
        return Ok(None);
    }
    let name = uav_env::textfile::read_bounded(&latest, "state/LATEST", 4096).map_err(|e| {
        Error::config(
            "resume",
            e.to_string(),
            "a run's own state/LATEST; start a new run",
        )
    })?;
    // The name comes from a file: it must stay inside state/ (no `..`, no absolute path,
    // no symlink out).
    let dir = uav_env::paths::inside(&root, name.trim(), "state/LATEST").map_err(|e| {
        Error::config(
            "resume",
            e.to_string(),
            "a run's own state/LATEST; start a new run",
        )
    })?;
    let sf = dir.join("state.json");
    let bytes = read_run_file(&sf, "state.json of the run", MAX_RUN_STATE_BYTES)?;
    let file: StateFile = serde_json::from_slice(&bytes).map_err(json_err("run state"))?;
    let np = dir.join("nets.ckpt");
    let nets = read_run_file(&np, "nets.ckpt of the run's state", MAX_CHECKPOINT_BYTES)?;
    if let Some(want) = file.nets_fnv
        && fnv1a(&nets) != want
    {
        return Err(Error::config(
            "resume",
            format!(
                "{}: checksum mismatch (changed, damaged or another run's networks)",
                np.display()
            ),
            "the networks this run saved with its state: this run cannot resume exactly; start a new run",
        ));
    }
    let ck = Checkpoint::from_bytes(&nets, &np)?;
    let online = ck.online_nets(&train_device())?;
    let target = ck.target_nets(&Device::flex())?;
    let op = dir.join("optim.bin");
    // Two moments per parameter: as large as a checkpoint with its target networks.
    let optim = read_run_file(&op, "optim.bin of the run", MAX_CHECKPOINT_BYTES)?;
    if let Some(want) = file.optim_fnv
        && fnv1a(&optim) != want
    {
        return Err(Error::config(
            "resume",
            format!("{}: checksum mismatch (changed or damaged)", op.display()),
            "an intact optimiser state: this run cannot resume exactly; start a new run",
        ));
    }
    Ok(Some((
        TrainState {
            epoch: file.epoch,
            steps: file.steps,
            rng: file.rng,
            online,
            target,
            optim,
        },
        file.best,
        file.metrics_fnv,
    )))
}

/// Keeps the metrics lines of epochs 1 … `done` (dropping those of an epoch whose state
/// was never completed, and any torn last line).
fn truncate_metrics(path: &Path, done: usize) -> Result<()> {
    // A missing (or unreadable, or non-UTF-8) history is left as it is: the check of its
    // checksum that follows names it.
    let text = match read_run_file(path, "metrics.jsonl of the run", MAX_METRICS_BYTES) {
        Ok(bytes) => match String::from_utf8(bytes) {
            Ok(text) => text,
            Err(_) => return Ok(()),
        },
        Err(Error::Io { .. }) => return Ok(()),
        Err(e) => return Err(e),
    };
    let mut kept = String::new();
    for line in text.lines() {
        match serde_json::from_str::<EpochMetrics>(line) {
            Ok(m) if m.epoch <= done => {
                kept.push_str(line);
                kept.push('\n');
            }
            _ => {}
        }
    }
    write_atomic(path, kept.as_bytes())
}

/// Removes the temporary files a killed run left in the run directory and its state
/// directories (those of live processes stay).
fn remove_stale_temps(out: &Path) -> Result<()> {
    let state = out.join(STATE_DIR);
    let mut dirs = vec![out.to_path_buf(), state.clone()];
    if let Ok(entries) = std::fs::read_dir(&state) {
        dirs.extend(entries.flatten().map(|e| e.path()).filter(|p| p.is_dir()));
    }
    for d in dirs {
        uav_env::remove_stale_temps(&d)?;
    }
    Ok(())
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
