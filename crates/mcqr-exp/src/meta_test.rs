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
//! (task, seed) jobs run on a pool of worker threads; every job's seeds derive from its
//! indices only, so the numbers do not depend on the thread count.

use std::borrow::Cow;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use cqr_learn::loss::{LossConvention, TdLoss};
use cqr_learn::{Algorithm, Checkpoint, Learner, LearnerConfig, Risk};
use serde::{Deserialize, Serialize};
use uav_env::{Baseline, BatchEnv, EnvConfig, Task};

use crate::cost::{Cost, write_profile};
use crate::finetune::{FinetuneOptimiser, FinetuneRows, FinetuneTarget};
use crate::hooks::{Bar, Progress};
use crate::io::write_atomic;
use crate::job::{
    JobCtx, MARKER, StageJob, finished, marker_key, marker_text, seed_dir, write_marker,
};
use crate::parallel::parallel_try_map;
use crate::stats::Summary;

/// What is evaluated: a learner or a baseline.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum EvalAlgo {
    /// One of the ten algorithms.
    Learned(Algorithm),
    /// RW or det.
    Baseline(BaselineName),
    /// Rows scored elsewhere on the same episodes (a Python baseline's rows file); their
    /// rows carry their own label.
    External,
}

/// The baselines by name (serializable mirror of [`Baseline`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum BaselineName {
    /// Random walk.
    Rw,
    /// Deterministic shortest path.
    Det,
}

impl EvalAlgo {
    /// Parses `random`/`rw`/`det` or an algorithm name.
    pub fn parse(s: &str) -> Result<Self> {
        match s.trim().to_ascii_lowercase().as_str() {
            "random" | "rw" => Ok(EvalAlgo::Baseline(BaselineName::Rw)),
            "det" => Ok(EvalAlgo::Baseline(BaselineName::Det)),
            other => Ok(EvalAlgo::Learned(other.parse::<Algorithm>().map_err(
                |e| anyhow::anyhow!("--algo {s}: {e}; or a baseline: random (RW), det"),
            )?)),
        }
    }

    /// Display name as in the paper: `M-CTDE-CQR`, `RW`, `det`.
    pub fn label(self) -> String {
        match self {
            EvalAlgo::Learned(a) => a.name().to_ascii_uppercase(),
            EvalAlgo::Baseline(BaselineName::Rw) => "RW".into(),
            EvalAlgo::Baseline(BaselineName::Det) => "det".into(),
            EvalAlgo::External => "external".into(),
        }
    }

    /// File-system name: `m-ctde-cqr`, `rw`, `det`.
    pub fn slug(self) -> String {
        match self {
            EvalAlgo::Learned(a) => a.name().into(),
            EvalAlgo::Baseline(BaselineName::Rw) => "rw".into(),
            EvalAlgo::Baseline(BaselineName::Det) => "det".into(),
            EvalAlgo::External => "external".into(),
        }
    }
}

/// Where the networks start.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Init {
    /// Fresh random weights (seeded per task and seed).
    Random,
    /// A meta-train run directory or a checkpoint file.
    Run(PathBuf),
}

/// The resolved settings of an evaluation (written to `metrics.json`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EvalConfig {
    /// Collection directory.
    pub data: PathBuf,
    /// Initialisation.
    pub init: Init,
    /// Algorithm or baseline.
    pub algo: EvalAlgo,
    /// Fine-tune epochs (0 for the baselines).
    pub finetune_epochs: usize,
    /// Episodes per evaluation.
    pub episodes: usize,
    /// Acting rule.
    pub risk: Risk,
    /// Seeds 0..seeds.
    pub seeds: usize,
    /// Base seed.
    pub seed: u64,
    /// First N test tasks only.
    pub max_tasks: Option<usize>,
    /// First N rows of each fine-tune dataset only.
    pub max_rows: Option<usize>,
    /// CVaR level of returns.
    pub alpha: f64,
    /// Hidden widths for random init.
    pub hidden: Vec<usize>,
    /// Quantile-loss convention of the fine-tune (design §4).
    #[serde(default)]
    pub convention: LossConvention,
    /// Conservative weight α of the fine-tune loss.
    #[serde(default = "one")]
    pub cql_alpha: f64,
    /// TD loss of DQN / CQL fine-tunes.
    #[serde(default)]
    pub td_loss: TdLoss,
    /// The fine-tune's Adam: one for the fine-tune, or a new one every minibatch.
    #[serde(default, skip_serializing_if = "FinetuneOptimiser::is_default")]
    pub finetune_optimiser: FinetuneOptimiser,
    /// The fine-tune's target network at step 0: a copy of the online network, or
    /// independent of it.
    #[serde(default, skip_serializing_if = "FinetuneTarget::is_default")]
    pub finetune_target: FinetuneTarget,
    /// The rows of each test task the fine-tune trains on: support + query, or support.
    #[serde(default, skip_serializing_if = "FinetuneRows::is_default")]
    pub finetune_rows: FinetuneRows,
    /// Further acting rules evaluated on the same fine-tuned networks at
    /// `extra_risks_epoch` (e.g. the CVaR rows of Table I); their rows carry the label
    /// [`risk_label`] of the algorithm and the rule.
    #[serde(default)]
    pub extra_risks: Vec<Risk>,
    /// The epoch at which `extra_risks` are evaluated.
    #[serde(default)]
    pub extra_risks_epoch: usize,
    /// Evaluate only after these fine-tune epochs (always also 0 and the last); `None`:
    /// after every epoch.
    #[serde(default)]
    pub eval_epochs: Option<Vec<usize>>,
    /// Use an `--init` run's checkpoint even when its `status.json` says it is running,
    /// killed mid-way or diverged (`eval --allow-unfinished`; recorded in metrics.json
    /// when set).
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub allow_unfinished: bool,
    /// Worker threads (does not change results; not recorded: 1 when read back).
    #[serde(skip, default = "one_thread")]
    pub jobs: usize,
    /// Rollout recording.
    pub record: Option<PathBuf>,
    /// Episodes to record.
    pub record_episodes: usize,
}

fn one_thread() -> usize {
    1
}

impl EvalConfig {
    /// Defaults for `algo` on `data`: random init, 20 epochs, 100 episodes, mean policy.
    pub fn new(data: PathBuf, algo: EvalAlgo) -> Self {
        Self {
            data,
            init: Init::Random,
            algo,
            finetune_epochs: 20,
            episodes: 100,
            risk: Risk::Mean,
            seeds: 1,
            seed: 0,
            max_tasks: None,
            max_rows: None,
            alpha: 0.15,
            hidden: vec![256, 256],
            convention: LossConvention::default(),
            cql_alpha: 1.0,
            td_loss: TdLoss::default(),
            finetune_optimiser: FinetuneOptimiser::default(),
            finetune_target: FinetuneTarget::default(),
            finetune_rows: FinetuneRows::default(),
            eval_epochs: None,
            allow_unfinished: false,
            extra_risks: Vec::new(),
            extra_risks_epoch: 20,
            jobs: default_jobs(),
            record: None,
            record_episodes: 3,
        }
    }
}

fn one() -> f64 {
    1.0
}

pub use crate::parallel::default_jobs;

pub use uav_env::ScoreRow;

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

/// Summary of the rows at `epoch`.
pub fn table_row(algo: &str, rows: &[ScoreRow], epoch: usize) -> TableRow {
    let at: Vec<&ScoreRow> = rows.iter().filter(|r| r.epoch == epoch).collect();
    let col = |f: &dyn Fn(&ScoreRow) -> f64| {
        Summary::of_units(
            &at.iter()
                .map(|r| ((r.task_index, r.seed), f(r)))
                .collect::<Vec<_>>(),
        )
    };
    TableRow {
        algo: algo.into(),
        epoch,
        mean_return: col(&|r| r.mean_return),
        normalized_return: col(&|r| r.normalized_return),
        cvar: col(&|r| r.cvar),
        normalized_cvar: col(&|r| r.normalized_cvar),
        aoi: col(&|r| r.aoi),
        power_dbm: col(&|r| r.power_dbm.unwrap_or(f64::NAN)),
        violation_pct: col(&|r| r.violation_pct),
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
    /// (task, seed) jobs run.
    pub jobs: usize,
    /// Fine-tune epochs run, over all jobs.
    pub epochs: usize,
    /// The fine-tune epochs.
    pub finetune: Cost,
    /// Evaluation episodes run, over all jobs and evaluated epochs.
    pub episodes: usize,
    /// The episodes.
    pub act: Cost,
}

impl std::ops::AddAssign for EvalCost {
    fn add_assign(&mut self, o: EvalCost) {
        self.jobs += o.jobs;
        self.epochs += o.epochs;
        self.finetune += o.finetune;
        self.episodes += o.episodes;
        self.act += o.act;
    }
}

pub use uav_env::manifest::TestTask;

/// What a run directory's `status.json` says when the run is not finished (still running,
/// killed mid-way, or diverged): `Some(description)`, naming the state, the epoch and the
/// file; `None` for a finished run, or a directory without the file (a checkpoint
/// directory made by hand).
pub fn run_health(dir: &Path) -> Result<Option<String>> {
    let path = dir.join("status.json");
    let Ok(text) = std::fs::read_to_string(&path) else {
        return Ok(None);
    };
    let v: serde_json::Value = serde_json::from_str(&text)
        .with_context(|| format!("--init: {} is not valid JSON", path.display()))?;
    let state = v.get("state").and_then(|s| s.as_str()).unwrap_or("unknown");
    if state == "finished" {
        return Ok(None);
    }
    Ok(Some(format!(
        "--init {}: the run is {state} (epoch {} of {}, {})",
        dir.display(),
        v.get("epoch").map_or("?".into(), |e| e.to_string()),
        v.get("epochs").map_or("?".into(), |e| e.to_string()),
        path.display()
    )))
}

/// Refuses a run directory that [`run_health`] finds unfinished, unless
/// `allow_unfinished` (`eval --allow-unfinished`), naming what it found.
pub fn check_run_health(dir: &Path, allow_unfinished: bool) -> Result<()> {
    match run_health(dir)? {
        Some(found) if !allow_unfinished => bail!(
            "{found}; only a finished run initialises an evaluation (pass --allow-unfinished to use its checkpoint anyway)"
        ),
        _ => Ok(()),
    }
}

/// The run directories (`DIR/seed-K/`, or `DIR` itself) an evaluation's `--init` reads,
/// one per seed, with what [`run_health`] finds in each unfinished one.
pub fn unfinished_inits(cfg: &EvalConfig) -> Result<Vec<String>> {
    let Init::Run(run) = &cfg.init else {
        return Ok(Vec::new());
    };
    let mut found = Vec::new();
    for s in 0..cfg.seeds {
        let per_seed = seed_dir(run, s);
        let dir = if run.is_file() {
            run_dir_of_file(run)
        } else if per_seed.is_dir() {
            per_seed
        } else {
            run.clone()
        };
        if let Some(f) = run_health(&dir)?
            && !found.contains(&f)
        {
            found.push(f);
        }
    }
    Ok(found)
}

/// The directory whose `status.json` speaks for checkpoint file `file`: its own.
fn run_dir_of_file(file: &Path) -> PathBuf {
    match file.parent() {
        Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
        _ => PathBuf::from("."),
    }
}

/// The checkpoint file of a run directory for seed `seed`: `DIR/seed-K/` if it exists,
/// then the first of `meta.ckpt`, `last.ckpt` (a meta-train run's final θ), `final.ckpt`, `model.ckpt`, `checkpoint.ckpt`, or the only
/// `*.ckpt` in it. A file path is used as is.
pub fn resolve_checkpoint(run: &Path, seed: usize, allow_unfinished: bool) -> Result<PathBuf> {
    if run.is_file() {
        // A checkpoint file of a run directory gets the run's health check.
        check_run_health(&run_dir_of_file(run), allow_unfinished)?;
        return Ok(run.to_path_buf());
    }
    if !run.is_dir() {
        bail!(
            "--init {}: neither a run directory, a checkpoint file, nor `random`",
            run.display()
        );
    }
    let per_seed = seed_dir(run, seed);
    let dir = if per_seed.is_dir() {
        per_seed
    } else {
        run.to_path_buf()
    };
    check_run_health(&dir, allow_unfinished)?;
    for name in [
        "meta.ckpt",
        "last.ckpt",
        "final.ckpt",
        "model.ckpt",
        "checkpoint.ckpt",
    ] {
        let p = dir.join(name);
        if p.is_file() {
            return Ok(p);
        }
    }
    let mut found: Vec<PathBuf> = std::fs::read_dir(&dir)
        .with_context(|| format!("reading {}", dir.display()))?
        .flatten()
        .map(|e| e.path())
        .filter(|p| p.extension().is_some_and(|x| x == "ckpt"))
        .collect();
    found.sort();
    match found.len() {
        1 => Ok(found.remove(0)),
        0 => bail!(
            "--init {}: no *.ckpt checkpoint in {}",
            run.display(),
            dir.display()
        ),
        _ => bail!(
            "--init {}: several checkpoints in {} and none named meta.ckpt/final.ckpt: {:?}",
            run.display(),
            dir.display(),
            found
        ),
    }
}

/// Greedy acting of a `cqr_learn::Policy` through the env's batched `Policy` trait.
pub struct NetPolicy(pub cqr_learn::Policy);

impl uav_env::Policy for NetPolicy {
    fn act(&mut self, obs: &[f32], actions: &mut [u32]) {
        let n = actions.len() / self.0.agents();
        // The env hands n × I × obs_dim observations, the shape the networks were built for.
        let a = self
            .0
            .act(obs, n)
            .expect("observation shape matches the networks");
        actions.copy_from_slice(&a);
    }
}

fn row_of(
    cfg: &EvalConfig,
    t: &TestTask,
    k: usize,
    s: usize,
    epoch: usize,
    loss: Option<f64>,
    m: &uav_env::EvalMetrics,
) -> ScoreRow {
    ScoreRow::from_metrics(
        &cfg.algo.label(),
        &t.name,
        k,
        t.task.lambda,
        s,
        epoch,
        loss,
        m,
    )
}

/// Initial networks of `seeds` (host copies, shared by the worker threads), in that order.
fn load_inits(cfg: &EvalConfig, seeds: &[usize]) -> Result<Vec<Option<Checkpoint>>> {
    match (&cfg.init, cfg.algo) {
        (Init::Random, _) | (_, EvalAlgo::Baseline(_) | EvalAlgo::External) => {
            Ok(vec![None; seeds.len()])
        }
        (Init::Run(run), EvalAlgo::Learned(_)) => seeds
            .iter()
            .map(|&s| {
                let p = resolve_checkpoint(run, s, cfg.allow_unfinished)?;
                let ck = Checkpoint::load(&p)
                    .with_context(|| format!("--init: loading {}", p.display()))?;
                if let EvalAlgo::Learned(a) = cfg.algo
                    && let Some(found) = ck.header.algorithm
                    && found != a
                {
                    bail!(
                        "--init {}: the checkpoint was trained by {}, but --algo is {}; evaluate it with --algo {}",
                        p.display(),
                        found.name(),
                        a.name(),
                        found.name()
                    );
                }
                Ok(Some(ck))
            })
            .collect(),
    }
}

/// One (task, seed) job: fine-tune and evaluate after every epoch.
fn run_job(
    cfg: &EvalConfig,
    env: &EnvConfig,
    t: &TestTask,
    k: usize,
    s: usize,
    init: Option<&Checkpoint>,
    bar: &dyn Bar,
) -> Result<(Vec<ScoreRow>, EvalCost)> {
    let mut cost = EvalCost {
        jobs: 1,
        ..EvalCost::default()
    };
    let seeds = uav_env::job_seeds(cfg.seed, k, s);
    let (train_seed, eval_seed) = (seeds.train, seeds.episodes);
    let agents = env.uavs as usize;
    let mut rows = Vec::new();
    let algo = match cfg.algo {
        EvalAlgo::Baseline(b) => {
            let b = match b {
                BaselineName::Rw => Baseline::Random,
                BaselineName::Det => Baseline::Det,
            };
            let mut p = b.build(env, &t.task, train_seed)?;
            let (m, c) = Cost::measure(|| {
                uav_env::evaluate(env, &t.task, p.as_mut(), cfg.episodes, eval_seed, cfg.alpha)
            });
            (cost.act, cost.episodes) = (c, cfg.episodes);
            rows.push(row_of(cfg, t, k, s, 0, None, &m?));
            if k == 0
                && s == 0
                && let Some(path) = &cfg.record
            {
                let mut p = b.build(env, &t.task, train_seed)?;
                record_rollouts(
                    env,
                    &t.task,
                    p.as_mut(),
                    cfg.record_episodes,
                    eval_seed,
                    path,
                )?;
            }
            bar.inc(1);
            return Ok((rows, cost));
        }
        EvalAlgo::Learned(a) => a,
        EvalAlgo::External => bail!("external rows are scored outside; nothing to evaluate"),
    };
    let mut lcfg = LearnerConfig::paper(algo, agents, env.obs_dim(), env.num_actions());
    lcfg.seed = train_seed;
    lcfg.loss.convention = cfg.convention;
    lcfg.loss.alpha = cfg.cql_alpha;
    lcfg.loss.td_loss = cfg.td_loss;
    lcfg.adam_scope = cfg.finetune_optimiser.scope(algo);
    let learner = match init {
        None => {
            lcfg.net.hidden = cfg.hidden.clone();
            Learner::new(lcfg)?
        }
        Some(ck) => {
            // Hidden widths come from the checkpoint; everything else must match the env.
            let mut expected = lcfg.net.clone();
            expected.hidden = ck.header.net.hidden.clone();
            ck.check_shape(&expected, agents, Path::new("--init"))?;
            lcfg.net = ck.header.net.clone();
            let nets = ck.online_nets(&cqr_learn::train_device())?;
            Learner::with_nets(lcfg, nets)?
        }
    };
    let mut learner = with_finetune_target(learner, cfg.finetune_target, init, train_seed)?;
    // The episodes of the policy `risk` acts by, counted in `cost`.
    let episodes = |learner: &Learner, risk: Risk, cost: &mut EvalCost| {
        let (m, c) = Cost::measure(|| -> Result<uav_env::EvalMetrics> {
            let mut p = NetPolicy(cqr_learn::Policy::new(learner.online(), risk)?);
            Ok(uav_env::evaluate(
                env,
                &t.task,
                &mut p,
                cfg.episodes,
                eval_seed,
                cfg.alpha,
            )?)
        });
        cost.act += c;
        cost.episodes += cfg.episodes;
        m
    };
    let eval = |learner: &Learner, cost: &mut EvalCost| episodes(learner, cfg.risk, cost);
    let extra = |learner: &Learner,
                 epoch: usize,
                 loss: Option<f64>,
                 rows: &mut Vec<ScoreRow>,
                 cost: &mut EvalCost|
     -> Result<()> {
        if epoch != cfg.extra_risks_epoch {
            return Ok(());
        }
        for &risk in &cfg.extra_risks {
            let m = episodes(learner, risk, cost)?;
            let mut row = row_of(cfg, t, k, s, epoch, loss, &m);
            row.algo = risk_label(&cfg.algo.label(), risk);
            rows.push(row);
        }
        Ok(())
    };
    rows.push(row_of(cfg, t, k, s, 0, None, &eval(&learner, &mut cost)?));
    extra(&learner, 0, None, &mut rows, &mut cost)?;
    bar.inc(1);
    for epoch in 1..=cfg.finetune_epochs {
        let (st, c) = Cost::measure(|| learner.train_epoch(&t.data));
        cost.finetune += c;
        cost.epochs += 1;
        let loss = Some(st?.loss.total as f64);
        extra(&learner, epoch, loss, &mut rows, &mut cost)?;
        if !cfg.evaluates_at(epoch) {
            continue;
        }
        rows.push(row_of(
            cfg,
            t,
            k,
            s,
            epoch,
            loss,
            &eval(&learner, &mut cost)?,
        ));
        bar.inc(1);
    }
    if k == 0
        && s == 0
        && let Some(path) = &cfg.record
    {
        let mut p = NetPolicy(cqr_learn::Policy::new(learner.online(), cfg.risk)?);
        record_rollouts(env, &t.task, &mut p, cfg.record_episodes, eval_seed, path)?;
    }
    Ok((rows, cost))
}

/// The fine-tune's target network at step 0 under `target` (see [`FinetuneTarget`]): the
/// learner's own copy of its online network, or an independent one — a random init drawn
/// from the job's named target seed for a random init, the checkpoint's target networks for
/// a run that saved them, and θ itself for a meta-training (which bootstraps from
/// stop-gradient θ and saves no other target).
pub fn with_finetune_target(
    mut learner: Learner,
    target: FinetuneTarget,
    init: Option<&Checkpoint>,
    train_seed: u64,
) -> Result<Learner> {
    if target == FinetuneTarget::Copy {
        return Ok(learner);
    }
    let device = cqr_learn::train_device();
    let nets = match init {
        None => Some(cqr_learn::AgentNets::init(
            &learner.config().net,
            learner.config().agents,
            uav_env::splitmix64(train_seed ^ uav_env::protocol::salt::FINETUNE_TARGET),
            &device,
        )?),
        Some(ck) => ck.target_nets(&device)?,
    };
    if let Some(t) = nets {
        learner.set_target(t);
    }
    Ok(learner)
}

/// The row label of `algo` acting by `risk`: `M-CTDE-CQR` for the mean, `M-CTDE-CQR
/// (CVaR 0.15)` for CVaR_β.
pub fn risk_label(algo: &str, risk: Risk) -> String {
    match risk {
        Risk::Mean => algo.to_string(),
        Risk::Cvar { beta } => format!("{algo} (CVaR {beta})"),
    }
}

impl EvalConfig {
    /// Whether the policy is evaluated after `epoch` fine-tune epochs.
    pub fn evaluates_at(&self, epoch: usize) -> bool {
        epoch == 0
            || epoch == self.finetune_epochs
            || self.eval_epochs.as_ref().is_none_or(|v| v.contains(&epoch))
    }

    /// The evaluated epochs, in order.
    pub fn evaluated_epochs(&self) -> Vec<usize> {
        (0..=self.finetune_epochs)
            .filter(|&e| self.evaluates_at(e))
            .collect()
    }
}

/// Progress units of an evaluation (one per evaluated epoch).
pub fn units(cfg: &EvalConfig, tasks: usize) -> u64 {
    let per = match cfg.algo {
        EvalAlgo::Baseline(_) | EvalAlgo::External => 1,
        EvalAlgo::Learned(_) => cfg.evaluated_epochs().len(),
    };
    (tasks * cfg.seeds * per) as u64
}

/// Checks the settings [`evaluate_tasks`] checks, so a front can check them first.
pub fn check_eval(cfg: &EvalConfig) -> Result<()> {
    if cfg.seeds == 0 {
        bail!("--seeds 0: must be ≥ 1");
    }
    if !(cfg.alpha > 0.0 && cfg.alpha <= 1.0) {
        bail!("--alpha {}: must be in (0, 1]", cfg.alpha);
    }
    Ok(())
}

/// The rows of the (task, seed) jobs of `seeds` on every task, on `cfg.jobs` threads,
/// ordered by task, then seed (in `seeds` order), then epoch. Every job's numbers depend
/// on its task, its seed and the seed's init only.
/// The test tasks of an evaluation: loaded already (`[TestTask]`), or a verified collection
/// read one task per (task, seed) unit when the unit starts ([`uav_env::TestTasks`]), so
/// the memory of an evaluation does not grow with its number of tasks.
pub trait TaskSet: Sync {
    /// How many tasks.
    fn count(&self) -> usize;
    /// The name of task `k`.
    fn name(&self, k: usize) -> &str;
    /// Task `k` with its data.
    fn task(&self, k: usize) -> Result<Cow<'_, TestTask>>;
}

impl TaskSet for [TestTask] {
    fn count(&self) -> usize {
        self.len()
    }
    fn name(&self, k: usize) -> &str {
        &self[k].name
    }
    fn task(&self, k: usize) -> Result<Cow<'_, TestTask>> {
        Ok(Cow::Borrowed(&self[k]))
    }
}

impl TaskSet for uav_env::TestTasks {
    fn count(&self) -> usize {
        self.len()
    }
    fn name(&self, k: usize) -> &str {
        uav_env::TestTasks::name(self, k)
    }
    fn task(&self, k: usize) -> Result<Cow<'_, TestTask>> {
        Ok(Cow::Owned(self.load(k)?))
    }
}

/// The env config and test tasks of an evaluation: [`open_test_tasks`] of its collection,
/// with the rows its fine-tune trains on (`finetune_rows`: support + query, or the first
/// `support` rows of each task, which are its support split).
pub fn open_eval_tasks(cfg: &EvalConfig) -> Result<(EnvConfig, uav_env::TestTasks)> {
    let max_rows = match cfg.finetune_rows {
        FinetuneRows::SupportQuery => cfg.max_rows,
        FinetuneRows::Support => {
            let m = uav_env::Manifest::read(&cfg.data)
                .map_err(|e| anyhow::anyhow!("--data {}: {e}", cfg.data.display()))?;
            if let Some(r) = cfg.max_rows
                && r > m.sizes.total()
            {
                // Let the collection's own check name the limit.
                return open_test_tasks(&cfg.data, cfg.max_tasks, Some(r));
            }
            cfg.finetune_rows.max_rows(cfg.max_rows, m.sizes.support)
        }
    };
    open_test_tasks(&cfg.data, cfg.max_tasks, max_rows)
}

/// A collection's env config and its test tasks, opened and every file verified, but
/// read one at a time by the evaluation ([`TaskSet`]).
pub fn open_test_tasks(
    dir: &Path,
    max_tasks: Option<usize>,
    max_rows: Option<usize>,
) -> Result<(EnvConfig, uav_env::TestTasks)> {
    let opened = uav_env::TestTasks::open(dir, max_tasks, max_rows)
        .and_then(|t| t.verify().map(|()| t))
        .map_err(|e| anyhow::anyhow!("--data {}: {e}", dir.display()))?;
    Ok((opened.manifest().config.clone(), opened))
}

fn rows_of_seeds(
    cfg: &EvalConfig,
    env: &EnvConfig,
    tasks: &dyn TaskSet,
    seeds: &[usize],
    bar: &dyn Bar,
) -> Result<(Vec<ScoreRow>, EvalCost)> {
    check_eval(cfg)?;
    let inits = load_inits(cfg, seeds)?;
    let jobs: Vec<(usize, usize)> = (0..tasks.count())
        .flat_map(|k| (0..seeds.len()).map(move |i| (k, i)))
        .collect();
    let mut cost = EvalCost::default();
    let mut rows = Vec::new();
    for (r, c) in parallel_try_map(&jobs, cfg.jobs, |_, &(k, i)| {
        let s = seeds[i];
        let what = || format!("{} on {} seed {s}", cfg.algo.label(), tasks.name(k));
        let task = tasks.task(k).with_context(what)?;
        run_job(cfg, env, &task, k, s, inits[i].as_ref(), bar).with_context(what)
    })? {
        rows.extend(r);
        cost += c;
    }
    Ok((rows, cost))
}

/// Runs an evaluation on already loaded tasks; `bar` advances once per evaluated epoch.
pub fn evaluate_tasks(
    cfg: &EvalConfig,
    env: &EnvConfig,
    tasks: &dyn TaskSet,
    bar: &dyn Bar,
) -> Result<EvalOutput> {
    let seeds: Vec<usize> = (0..cfg.seeds).collect();
    let (rows, cost) = rows_of_seeds(cfg, env, tasks, &seeds, bar)?;
    Ok(EvalOutput {
        cost,
        ..EvalOutput::of_rows(cfg, rows)
    })
}

/// The rows of one seed of an evaluation: every task fine-tuned and evaluated with seed
/// `seed` (one job of a plan, [`crate::plan`]). [`merge_seeds`] of every seed's rows is
/// [`evaluate_tasks`]'s output, bit for bit.
pub fn evaluate_seed(
    cfg: &EvalConfig,
    env: &EnvConfig,
    tasks: &dyn TaskSet,
    seed: usize,
    bar: &dyn Bar,
) -> Result<(Vec<ScoreRow>, EvalCost)> {
    if seed >= cfg.seeds {
        bail!(
            "seed {seed}: must be in 0..{} (the evaluation's seeds)",
            cfg.seeds
        );
    }
    rows_of_seeds(cfg, env, tasks, &[seed], bar)
}

/// The output of an evaluation from its per-seed rows (`per_seed[s]`: [`evaluate_seed`]
/// of seed s): rows reordered by task, then seed, as [`evaluate_tasks`] orders them.
pub fn merge_seeds(cfg: &EvalConfig, per_seed: Vec<Vec<ScoreRow>>) -> EvalOutput {
    let tasks = per_seed
        .iter()
        .flatten()
        .map(|r| r.task_index + 1)
        .max()
        .unwrap_or(0);
    let mut rows = Vec::with_capacity(per_seed.iter().map(Vec::len).sum());
    for k in 0..tasks {
        for seed_rows in &per_seed {
            rows.extend(seed_rows.iter().filter(|r| r.task_index == k).cloned());
        }
    }
    EvalOutput::of_rows(cfg, rows)
}

/// One seed of an evaluation as a job of a plan: every test task fine-tuned and evaluated
/// with that seed, its rows written to `DIR/seed-K/rows.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EvalSeedJob {
    /// The evaluation's settings (its paths relative to the plan's directory).
    pub eval: EvalConfig,
    /// The evaluation's directory (its seeds' directories are below it).
    pub dir: PathBuf,
    /// The seed it runs.
    pub seed: usize,
    /// Worker threads (does not change results).
    pub threads: usize,
}

impl EvalSeedJob {
    /// Its own directory, `DIR/seed-K`.
    pub fn seed_dir(&self) -> PathBuf {
        seed_dir(&self.dir, self.seed)
    }
}

impl StageJob for EvalSeedJob {
    fn outputs(&self) -> Vec<PathBuf> {
        let d = self.seed_dir();
        vec![d.join(ROWS_JSON), d.join(MARKER)]
    }

    /// Its settings, its seed, and the markers of the run it starts from and of its
    /// collection, so a re-run meta-training or re-collected data invalidate it.
    fn key(&self, cx: &JobCtx) -> Result<serde_json::Value> {
        let init = match &self.eval.init {
            Init::Random => None,
            Init::Run(dir) => marker_text(&seed_dir(&cx.at(dir), self.seed)),
        };
        Ok(
            serde_json::json!({"eval": serde_json::to_value(&self.eval)?, "seed": self.seed,
            "init": init, "data": marker_key(&cx.at(&self.eval.data))}),
        )
    }

    fn is_done(&self, cx: &JobCtx) -> Result<bool> {
        Ok(finished(&cx.at(&self.seed_dir()), &self.key(cx)?))
    }

    fn run(&self, cx: &JobCtx, label: &str, progress: &dyn Progress) -> Result<()> {
        let t = std::time::Instant::now();
        let key = self.key(cx)?;
        let mut cfg = self.eval.clone();
        cfg.data = cx.at(&cfg.data);
        if let Init::Run(d) = &cfg.init {
            cfg.init = Init::Run(cx.at(d));
        }
        cfg.jobs = self.threads.max(1);
        let (env, tasks) = open_eval_tasks(&cfg)?;
        let bar = progress.bar(units(&cfg, tasks.len()) / cfg.seeds as u64, label);
        let (rows, cost) = evaluate_seed(&cfg, &env, &tasks, self.seed, bar.as_ref())?;
        bar.finish();
        let dir = cx.at(&self.seed_dir());
        write_profile(
            &dir,
            "profile",
            &serde_json::json!({"stage": "eval", "algo": cfg.algo.label(), "cost": cost}),
        )?;
        write_atomic(
            &dir.join(ROWS_JSON),
            serde_json::to_string(&rows)?.as_bytes(),
        )?;
        write_marker(&dir, &key, t.elapsed().as_secs_f64(), &[ROWS_JSON.into()])
    }
}

/// One seed's rows file of an evaluation (`DIR/seed-K/rows.json`).
pub const ROWS_JSON: &str = "rows.json";

/// The rows of evaluation `cfg` in `dir` from its seeds' rows files, merged
/// ([`merge_seeds`]); `id` names the evaluation's jobs in the error of a missing one.
pub fn read_seed_rows(cfg: &EvalConfig, dir: &Path, id: &str) -> Result<EvalOutput> {
    let per_seed = (0..cfg.seeds)
        .map(|s| {
            let p = seed_dir(dir, s).join(ROWS_JSON);
            let text = std::fs::read_to_string(&p).with_context(|| {
                format!("reading {} (run the job {id}/seed-{s} first)", p.display())
            })?;
            serde_json::from_str::<Vec<ScoreRow>>(&text)
                .with_context(|| format!("{}: bad rows", p.display()))
        })
        .collect::<Result<Vec<_>>>()?;
    Ok(merge_seeds(cfg, per_seed))
}

impl EvalOutput {
    /// The output of `cfg` with `rows` (ordered by task, seed, epoch): the table of its
    /// own label at the last evaluated epoch.
    fn of_rows(cfg: &EvalConfig, rows: Vec<ScoreRow>) -> Self {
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

/// `metrics.csv`: one line per task × seed × epoch.
pub fn rows_csv(rows: &[ScoreRow]) -> String {
    let mut s = String::from(
        "algo,task,task_index,lambda,seed,epoch,loss,mean_return,normalized_return,cvar,normalized_cvar,aoi,power_dbm,violation_pct,power_dbm_mean_of_tx,power_dbm_all_steps,tx_per_step\n",
    );
    for r in rows {
        s.push_str(&format!(
            "{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{}\n",
            r.algo,
            r.task,
            r.task_index,
            r.lambda,
            r.seed,
            r.epoch,
            opt(r.loss),
            r.mean_return,
            r.normalized_return,
            r.cvar,
            r.normalized_cvar,
            r.aoi,
            opt(r.power_dbm),
            r.violation_pct,
            opt(r.power_dbm_mean_of_tx),
            opt(r.power_dbm_all_steps),
            r.tx_per_step
        ));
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
    if o.cost.jobs > 0 {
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

/// Records `episodes` episodes of `policy` on `task` step by step into an MCAP file:
/// topic `/uav/task` (one message: devices, risk region, λ) and `/uav/rollout` (one
/// message per step: UAV cells, AoI, served devices, power, penalty, reward), JSON with a
/// JSON schema, log time 0.1 s per step. Episode k uses the seed `evaluate` gives episode k.
pub fn record_rollouts(
    env_cfg: &EnvConfig,
    task: &Task,
    policy: &mut dyn uav_env::Policy,
    episodes: usize,
    seed: u64,
    path: &Path,
) -> Result<()> {
    use std::collections::BTreeMap;
    let mut env = uav_env::Env::new(env_cfg.clone(), task.clone())?;
    let agents = env.num_agents();
    let mut buf = std::io::Cursor::new(Vec::new());
    {
        let mut w = mcap::WriteOptions::new()
            .compression(Some(mcap::Compression::Zstd))
            .compression_threads(0)
            .profile("")
            .create(&mut buf)?;
        let task_schema =
            w.add_schema("mcqr.rollout.Task", "jsonschema", TASK_SCHEMA.as_bytes())?;
        let step_schema =
            w.add_schema("mcqr.rollout.Step", "jsonschema", STEP_SCHEMA.as_bytes())?;
        let task_ch = w.add_channel(task_schema, "/uav/task", "json", &BTreeMap::new())?;
        let step_ch = w.add_channel(step_schema, "/uav/rollout", "json", &BTreeMap::new())?;
        let [i, j] = task.risk_origin;
        let task_msg = serde_json::json!({
            "grid": env_cfg.grid,
            "devices": task.devices.iter().map(|c| serde_json::json!({"x": c[0], "y": c[1]})).collect::<Vec<_>>(),
            "risk_region": {"x0": i, "y0": j, "x1": i + env_cfg.risk_w - 1, "y1": j + env_cfg.risk_h - 1},
            "lambda": task.lambda,
            "episodes": episodes,
            "episode_len": env_cfg.episode_len,
        });
        w.write_to_known_channel(
            &mcap::records::MessageHeader {
                channel_id: task_ch,
                sequence: 0,
                log_time: 0,
                publish_time: 0,
            },
            serde_json::to_string(&task_msg)?.as_bytes(),
        )?;
        let mut obs = vec![0f32; agents * env_cfg.obs_dim()];
        let mut actions = vec![0u32; agents];
        let mut seq = 0u32;
        for ep in 0..episodes {
            env.reset(BatchEnv::env_seed(seed, ep));
            let mut ret = 0.0;
            let mut t = 0u64;
            loop {
                env.observe_all(&mut obs);
                policy.act(&obs, &mut actions);
                let step = env.step(&actions)?;
                ret += step.reward;
                t += 1;
                let info = env.info();
                let uavs: Vec<serde_json::Value> = (0..agents)
                    .map(|u| {
                        let c = env.uav_cells()[u];
                        serde_json::json!({
                            "x": c[0], "y": c[1],
                            "action": actions[u],
                            "served": info.served[u].map_or(-1, |d| d as i64),
                            "power_w": info.power_w[u],
                            "power_dbm": if info.power_w[u] > 0.0 { Some(uav_env::dbm(info.power_w[u])) } else { None },
                            "in_risk": info.in_risk[u],
                            "penalty": info.penalty[u],
                        })
                    })
                    .collect();
                let msg = serde_json::json!({
                    "episode": ep, "t": t, "reward": step.reward, "return": ret,
                    "aoi": env.aoi(), "aoi_mean": info.aoi_mean, "uavs": uavs,
                });
                let time = ((ep as u64) * (env_cfg.episode_len as u64 + 1) + t)
                    * uav_env::dataset::STEP_NS;
                w.write_to_known_channel(
                    &mcap::records::MessageHeader {
                        channel_id: step_ch,
                        sequence: seq,
                        log_time: time,
                        publish_time: time,
                    },
                    serde_json::to_string(&msg)?.as_bytes(),
                )?;
                seq += 1;
                if step.done {
                    break;
                }
            }
        }
        w.finish()?;
    }
    write_atomic(path, &buf.into_inner())
}

const TASK_SCHEMA: &str = r#"{"type":"object","title":"mcqr.rollout.Task","properties":{"grid":{"type":"integer"},"devices":{"type":"array","items":{"type":"object","properties":{"x":{"type":"integer"},"y":{"type":"integer"}}}},"risk_region":{"type":"object","properties":{"x0":{"type":"integer"},"y0":{"type":"integer"},"x1":{"type":"integer"},"y1":{"type":"integer"}}},"lambda":{"type":"number"},"episodes":{"type":"integer"},"episode_len":{"type":"integer"}}}"#;

const STEP_SCHEMA: &str = r#"{"type":"object","title":"mcqr.rollout.Step","properties":{"episode":{"type":"integer"},"t":{"type":"integer"},"reward":{"type":"number"},"return":{"type":"number"},"aoi":{"type":"array","items":{"type":"integer"}},"aoi_mean":{"type":"number"},"uavs":{"type":"array","items":{"type":"object","properties":{"x":{"type":"integer"},"y":{"type":"integer"},"action":{"type":"integer"},"served":{"type":"integer","description":"device served, -1 for none"},"power_w":{"type":"number"},"power_dbm":{"type":["number","null"]},"in_risk":{"type":"boolean"},"penalty":{"type":"boolean"}}}}}}"#;

#[cfg(test)]
mod tests {
    use super::*;
    use crate::collect::{CollectSettings, Existing, collect, plan};
    use crate::hooks::Quiet;
    use cqr_learn::AgentNets;
    use cqr_learn::maml::{MetaConfig, RunOptions, TaskData, meta_train};
    use uav_env::{Behaviour, SplitSizes};

    /// Weights of every agent, flattened.
    fn weights(n: &AgentNets) -> Vec<f32> {
        n.nets
            .iter()
            .flat_map(|q| q.parameters())
            .flat_map(|(w, b)| w.into_iter().chain(b))
            .collect()
    }

    fn small_learner(algo: Algorithm, seed: u64) -> Learner {
        let env = EnvConfig::paper();
        let mut cfg = LearnerConfig::paper(algo, 2, env.obs_dim(), env.num_actions());
        cfg.net.hidden = vec![8];
        cfg.seed = seed;
        Learner::new(cfg).unwrap()
    }

    /// `finetune_target = "independent"`: a random init's target differs from its online
    /// network at step 0 (drawn from its own seed, the same on every run); a meta learner's
    /// is the meta-training's target, θ; the default is a copy.
    #[test]
    fn an_independent_target_is_not_a_copy_of_the_online_network() {
        let l = small_learner(Algorithm::CtdeCqr, 5);
        assert_eq!(weights(l.target()), weights(l.online()));
        let l = with_finetune_target(l, FinetuneTarget::Copy, None, 9).unwrap();
        assert_eq!(weights(l.target()), weights(l.online()));
        let l = with_finetune_target(l, FinetuneTarget::Independent, None, 9).unwrap();
        let (t, o) = (weights(l.target()), weights(l.online()));
        assert_eq!(t.len(), o.len());
        let differ = t.iter().zip(&o).filter(|(a, b)| a != b).count();
        assert!(
            differ > t.len() / 2,
            "{differ} of {} weights differ",
            t.len()
        );
        let again = small_learner(Algorithm::CtdeCqr, 5);
        let again = with_finetune_target(again, FinetuneTarget::Independent, None, 9).unwrap();
        assert_eq!(weights(again.target()), t);

        // A meta-training's checkpoint: bootstrapped from stop-gradient θ, it saves no other
        // target, so the fine-tune's target is θ.
        let dir = tempfile::tempdir().unwrap();
        let env = EnvConfig::paper();
        let task = uav_env::TaskDistribution::new(&env).sample(1);
        let sizes = SplitSizes {
            support: 32,
            query: 32,
        };
        let ds = uav_env::Dataset::collect(
            "train-000",
            &env,
            &task,
            &Behaviour::EpsDet { epsilon: 0.3 },
            3,
            sizes,
        )
        .unwrap();
        let mut mc = MetaConfig::paper(
            Algorithm::MCtdeCqr,
            env.uavs as usize,
            env.obs_dim(),
            env.num_actions(),
        );
        mc.learner.net.hidden = vec![8];
        mc.epochs = 2;
        mc.tasks_per_epoch = 1;
        let run = dir.path().join("run");
        meta_train(&mc, &[TaskData::from(ds)], &RunOptions::new(&run), &mut ()).unwrap();
        let ck = Checkpoint::load(resolve_checkpoint(&run, 0, false).unwrap()).unwrap();
        assert!(!ck.header.has_target);
        let theta = ck.online_nets(&cqr_learn::train_device()).unwrap();
        let mut lc = LearnerConfig::paper(
            Algorithm::MCtdeCqr,
            env.uavs as usize,
            env.obs_dim(),
            env.num_actions(),
        );
        lc.net = ck.header.net.clone();
        let l = Learner::with_nets(lc, theta.clone()).unwrap();
        let l = with_finetune_target(l, FinetuneTarget::Independent, Some(&ck), 9).unwrap();
        assert_eq!(weights(l.target()), weights(&theta));
        assert_eq!(weights(l.online()), weights(&theta));
        // A checkpoint that stores targets gives those.
        let other = small_learner(Algorithm::CtdeCqr, 6);
        let ck2 = Checkpoint::from_nets(
            l.online(),
            Some(other.online()),
            None,
            serde_json::Value::Null,
        )
        .unwrap();
        let l = with_finetune_target(l, FinetuneTarget::Independent, Some(&ck2), 9).unwrap();
        assert_eq!(weights(l.target()), weights(other.online()));
    }

    /// `finetune_rows = "support"`: each test task's fine-tune data are its support split
    /// (capped by a row limit); the default is support then query.
    #[test]
    fn support_only_fine_tunes_see_only_the_support_rows() {
        let dir = tempfile::tempdir().unwrap();
        let mut s = CollectSettings::new(Behaviour::EpsDet { epsilon: 0.3 });
        s.train_tasks = Some(1);
        s.test_tasks = Some(2);
        s.sizes = SplitSizes {
            support: 40,
            query: 30,
        };
        s.jobs = 1;
        let p = plan(&s).unwrap();
        collect(&p, dir.path(), 1, Existing::Refuse, &Quiet).unwrap();
        let mut cfg = EvalConfig::new(dir.path().to_path_buf(), EvalAlgo::Learned(Algorithm::ICqr));
        let (_, all) = open_eval_tasks(&cfg).unwrap();
        cfg.finetune_rows = FinetuneRows::Support;
        let (_, support) = open_eval_tasks(&cfg).unwrap();
        cfg.max_rows = Some(25);
        let (_, first) = open_eval_tasks(&cfg).unwrap();
        cfg.max_rows = Some(60);
        let (_, capped) = open_eval_tasks(&cfg).unwrap();
        for k in 0..2 {
            let file = dir.path().join(&p.test[k].file);
            let ds = uav_env::Dataset::read(&file).unwrap();
            assert_eq!(all.load(k).unwrap().data.len(), 70);
            assert_eq!(support.load(k).unwrap().data, ds.support, "task {k}");
            assert_eq!(capped.load(k).unwrap().data, ds.support, "task {k}");
            let f = first.load(k).unwrap().data;
            assert_eq!(f.len(), 25);
            assert_eq!(f.reward[..], ds.support.reward[..25]);
        }
        // A limit beyond the collection is still the collection's error.
        cfg.max_rows = Some(71);
        let e = format!("{:#}", open_eval_tasks(&cfg).unwrap_err());
        assert!(e.contains("max_rows"), "{e}");
    }
}
