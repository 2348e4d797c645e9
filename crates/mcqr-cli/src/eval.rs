//! `mcqr-cli eval`: meta-test evaluation (SPEC §5).
//!
//! For every test task of a collection (`DIR/tasks.json`, `DIR/test/*.mcap`) and every
//! seed: start from the meta-learned networks of a run directory or from a random
//! initialisation, fine-tune offline on the task's dataset (support + query) with the
//! algorithm's loss, and after every fine-tune epoch (and once before the first) run
//! greedy episodes of the task side by side ([`uav_env::evaluate`]). The RW and det
//! baselines go through the same path without fine-tuning. Writes per-task, per-epoch
//! metrics (`metrics.csv`, `metrics.json`) and the SPEC §2 table (`summary.json`, printed).
//!
//! (task, seed) jobs run on a pool of worker threads; every job's seeds derive from its
//! indices only, so the numbers do not depend on the thread count.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};

use anyhow::{Context, Result, bail};
use clap::Args;
use cqr_learn::{Algorithm, Checkpoint, Learner, LearnerConfig, Risk};
use indicatif::ProgressBar;
use serde::{Deserialize, Serialize};
use uav_env::{Baseline, BatchEnv, Dataset, EnvConfig, EnvRng, Task, Transitions, splitmix64};

use crate::collect::CollectPlan;
use crate::stats::Summary;

/// Flags of `mcqr-cli eval`.
#[derive(Debug, Args)]
pub struct EvalArgs {
    /// Collection directory made by `mcqr-cli collect` (tasks.json, test/*.mcap).
    #[arg(long, value_name = "DIR")]
    data: PathBuf,
    /// Initialisation: a meta-train run directory (or a checkpoint file), or `random`.
    /// A run directory with `seed-K/` subdirectories gives seed K its own networks.
    #[arg(long, value_name = "RUN_DIR|random", default_value = "random")]
    init: String,
    /// Algorithm: one of the ten (i-dqn … m-ctde-cqr; meta ones fine-tune with their base
    /// loss), or a baseline `random` (RW) / `det` (no fine-tuning).
    #[arg(long, value_name = "ALGO")]
    algo: String,
    /// Offline fine-tune epochs on each test task's dataset (paper: 20 for Table I).
    #[arg(long, value_name = "N", default_value_t = 20)]
    finetune_epochs: usize,
    /// Greedy online episodes per evaluation (paper: 100).
    #[arg(long, value_name = "N", default_value_t = 100,
          value_parser = clap::value_parser!(u64).range(1..=100_000))]
    episodes: u64,
    /// Acting rule: `mean` (greedy on the mean of the quantiles) or `cvar:β`.
    #[arg(long, value_name = "mean|cvar:β", default_value = "mean", value_parser = parse_risk)]
    policy: Risk,
    /// Number of seeds (fine-tune shuffles, random inits and episode draws differ per seed).
    #[arg(long, value_name = "N", default_value_t = 1,
          value_parser = clap::value_parser!(u64).range(1..=1000))]
    seeds: u64,
    /// Base seed.
    #[arg(long, value_name = "S", default_value_t = 0)]
    seed: u64,
    /// Evaluate only the first N test tasks.
    #[arg(long, value_name = "N")]
    max_tasks: Option<usize>,
    /// Use only the first N transitions of each task's fine-tune data (support + query).
    #[arg(long, value_name = "N")]
    max_rows: Option<usize>,
    /// CVaR level α of the returns (SPEC §2: 0.15).
    #[arg(long, value_name = "α", default_value_t = 0.15)]
    alpha: f64,
    /// Hidden layer widths of randomly initialised networks, comma-separated (paper:
    /// 256,256). Networks from a run directory keep their own shape.
    #[arg(
        long,
        value_name = "W,W",
        default_value = "256,256",
        value_delimiter = ','
    )]
    hidden: Vec<usize>,
    /// Worker threads across (task, seed) jobs; results do not depend on it. Default:
    /// the number of cores.
    #[arg(long, value_name = "N")]
    jobs: Option<usize>,
    /// Output directory for metrics.csv, metrics.json, summary.json.
    #[arg(long, value_name = "DIR")]
    out: Option<PathBuf>,
    /// Also record per-step rollouts of the first test task (seed 0, final policy) as an
    /// MCAP file Foxglove plays back (topics /uav/rollout and /uav/task, JSON).
    #[arg(long, value_name = "FILE.mcap")]
    record: Option<PathBuf>,
    /// Episodes to record with --record.
    #[arg(long, value_name = "N", default_value_t = 3)]
    record_episodes: usize,
}

fn parse_risk(s: &str) -> Result<Risk, String> {
    s.parse::<Risk>().map_err(|e| e.to_string())
}

/// What is evaluated: a learner or a baseline.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum EvalAlgo {
    /// One of the ten algorithms.
    Learned(Algorithm),
    /// RW or det.
    Baseline(BaselineName),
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
        }
    }

    /// File-system name: `m-ctde-cqr`, `rw`, `det`.
    pub fn slug(self) -> String {
        match self {
            EvalAlgo::Learned(a) => a.name().into(),
            EvalAlgo::Baseline(BaselineName::Rw) => "rw".into(),
            EvalAlgo::Baseline(BaselineName::Det) => "det".into(),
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
#[derive(Debug, Clone, Serialize, Deserialize)]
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
    /// Worker threads (does not change results).
    #[serde(skip)]
    pub jobs: usize,
    /// Rollout recording.
    pub record: Option<PathBuf>,
    /// Episodes to record.
    pub record_episodes: usize,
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
            jobs: default_jobs(),
            record: None,
            record_episodes: 3,
        }
    }
}

/// Number of cores.
pub fn default_jobs() -> usize {
    std::thread::available_parallelism().map_or(1, |n| n.get())
}

/// One evaluation: one task, one seed, one epoch.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EpochRow {
    /// Algorithm label (`M-CTDE-CQR`, `RW`, …).
    pub algo: String,
    /// Test task name (`test-003`).
    pub task: String,
    /// Index of the task in the collection's test list.
    pub task_index: usize,
    /// λ of the task.
    pub lambda: f64,
    /// Seed index 0..seeds.
    pub seed: usize,
    /// Fine-tune epochs done before this evaluation (0 = the initialisation).
    pub epoch: usize,
    /// Mean total loss of that epoch (none for epoch 0 and baselines).
    pub loss: Option<f64>,
    /// Mean return.
    pub mean_return: f64,
    /// Mean return / 1000.
    pub normalized_return: f64,
    /// CVaR_α of the episode returns.
    pub cvar: f64,
    /// CVaR / 1000.
    pub normalized_cvar: f64,
    /// Mean AoI.
    pub aoi: f64,
    /// Mean transmit power per transmission, dBm (none if it never transmitted).
    pub power_dbm: Option<f64>,
    /// Share of UAV-steps in the risk region, %.
    pub violation_pct: f64,
}

/// The SPEC §2 table of one evaluation at one epoch: spread over tasks × seeds.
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
pub fn table_row(algo: &str, rows: &[EpochRow], epoch: usize) -> TableRow {
    let at: Vec<&EpochRow> = rows.iter().filter(|r| r.epoch == epoch).collect();
    let col =
        |f: &dyn Fn(&EpochRow) -> f64| Summary::of(&at.iter().map(|r| f(r)).collect::<Vec<_>>());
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
    pub rows: Vec<EpochRow>,
    /// The table at the last epoch.
    pub table: TableRow,
}

/// One test task: its name, task and fine-tune data.
pub struct TestTask {
    /// Name (`test-003`).
    pub name: String,
    /// The task.
    pub task: Task,
    /// Support + query transitions.
    pub data: Transitions,
}

/// Reads a collection's env config and test tasks with their datasets.
pub fn load_test_tasks(
    dir: &Path,
    max_tasks: Option<usize>,
    max_rows: Option<usize>,
) -> Result<(EnvConfig, Vec<TestTask>)> {
    let manifest = dir.join("tasks.json");
    let text = std::fs::read_to_string(&manifest).with_context(|| {
        format!(
            "--data {}: no tasks.json (not a finished `mcqr-cli collect` output)",
            dir.display()
        )
    })?;
    let plan: CollectPlan = serde_json::from_str(&text)
        .with_context(|| format!("{}: bad tasks.json manifest", manifest.display()))?;
    if plan.test.is_empty() {
        bail!("--data {}: the collection has no test tasks", dir.display());
    }
    let n = max_tasks.unwrap_or(plan.test.len()).min(plan.test.len());
    let mut tasks = Vec::with_capacity(n);
    for e in &plan.test[..n] {
        let path = dir.join(&e.file);
        let ds = Dataset::read(&path).with_context(|| format!("reading {}", path.display()))?;
        let mut data = ds.support.clone();
        data.extend_from(&ds.query)
            .with_context(|| format!("{}: support and query differ in shape", path.display()))?;
        if let Some(m) = max_rows {
            if m == 0 {
                bail!("--max-rows 0: must be ≥ 1");
            }
            data = data.slice(0..m.min(data.len()));
        }
        tasks.push(TestTask {
            name: e.name.clone(),
            task: e.task.clone(),
            data,
        });
    }
    Ok((plan.config, tasks))
}

/// The checkpoint file of a run directory for seed `seed`: `DIR/seed-K/` if it exists,
/// then the first of `meta.ckpt`, `last.ckpt` (a meta-train run's final θ), `final.ckpt`, `model.ckpt`, `checkpoint.ckpt`, or the only
/// `*.ckpt` in it. A file path is used as is.
pub fn resolve_checkpoint(run: &Path, seed: usize) -> Result<PathBuf> {
    if run.is_file() {
        return Ok(run.to_path_buf());
    }
    if !run.is_dir() {
        bail!(
            "--init {}: neither a run directory, a checkpoint file, nor `random`",
            run.display()
        );
    }
    let per_seed = run.join(format!("seed-{seed}"));
    let dir = if per_seed.is_dir() {
        per_seed
    } else {
        run.to_path_buf()
    };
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

/// Seeds of one (task, seed) job, from the indices only.
fn job_seeds(base: u64, task: usize, seed: usize) -> (u64, u64) {
    let root = splitmix64(base ^ 0x6576_616c_0000_0000 ^ ((seed as u64) << 32) ^ task as u64);
    let mut r = EnvRng::seed_from(root);
    (r.next_u64(), r.next_u64())
}

fn row_of(
    cfg: &EvalConfig,
    t: &TestTask,
    k: usize,
    s: usize,
    epoch: usize,
    loss: Option<f64>,
    m: &uav_env::EvalMetrics,
) -> EpochRow {
    EpochRow {
        algo: cfg.algo.label(),
        task: t.name.clone(),
        task_index: k,
        lambda: t.task.lambda,
        seed: s,
        epoch,
        loss,
        mean_return: m.mean_return,
        normalized_return: m.normalized_return,
        cvar: m.cvar,
        normalized_cvar: m.normalized_cvar,
        aoi: m.aoi,
        power_dbm: m.power_dbm,
        violation_pct: m.violation_pct,
    }
}

/// Initial networks per seed (host copies, shared by the worker threads).
fn load_inits(cfg: &EvalConfig) -> Result<Vec<Option<Checkpoint>>> {
    match (&cfg.init, cfg.algo) {
        (Init::Random, _) | (_, EvalAlgo::Baseline(_)) => Ok(vec![None; cfg.seeds]),
        (Init::Run(run), EvalAlgo::Learned(_)) => (0..cfg.seeds)
            .map(|s| {
                let p = resolve_checkpoint(run, s)?;
                Checkpoint::load(&p)
                    .with_context(|| format!("--init: loading {}", p.display()))
                    .map(Some)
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
    bar: &ProgressBar,
) -> Result<Vec<EpochRow>> {
    let (train_seed, eval_seed) = job_seeds(cfg.seed, k, s);
    let agents = env.uavs as usize;
    let mut rows = Vec::new();
    let algo = match cfg.algo {
        EvalAlgo::Baseline(b) => {
            let b = match b {
                BaselineName::Rw => Baseline::Random,
                BaselineName::Det => Baseline::Det,
            };
            let mut p = b.build(env, &t.task, train_seed)?;
            let m =
                uav_env::evaluate(env, &t.task, p.as_mut(), cfg.episodes, eval_seed, cfg.alpha)?;
            rows.push(row_of(cfg, t, k, s, 0, None, &m));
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
            return Ok(rows);
        }
        EvalAlgo::Learned(a) => a,
    };
    let mut lcfg = LearnerConfig::paper(algo, agents, env.obs_dim(), env.num_actions());
    lcfg.seed = train_seed;
    let mut learner = match init {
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
    let eval = |learner: &Learner| -> Result<uav_env::EvalMetrics> {
        let mut p = NetPolicy(cqr_learn::Policy::new(learner.online(), cfg.risk)?);
        Ok(uav_env::evaluate(
            env,
            &t.task,
            &mut p,
            cfg.episodes,
            eval_seed,
            cfg.alpha,
        )?)
    };
    rows.push(row_of(cfg, t, k, s, 0, None, &eval(&learner)?));
    bar.inc(1);
    for epoch in 1..=cfg.finetune_epochs {
        let st = learner.train_epoch(&t.data)?;
        rows.push(row_of(
            cfg,
            t,
            k,
            s,
            epoch,
            Some(st.loss.total as f64),
            &eval(&learner)?,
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
    Ok(rows)
}

/// Progress units of an evaluation (one per evaluated epoch).
pub fn units(cfg: &EvalConfig, tasks: usize) -> u64 {
    let per = match cfg.algo {
        EvalAlgo::Baseline(_) => 1,
        EvalAlgo::Learned(_) => cfg.finetune_epochs + 1,
    };
    (tasks * cfg.seeds * per) as u64
}

/// Runs an evaluation on already loaded tasks; `bar` advances once per evaluated epoch.
pub fn evaluate_tasks(
    cfg: &EvalConfig,
    env: &EnvConfig,
    tasks: &[TestTask],
    bar: &ProgressBar,
) -> Result<EvalOutput> {
    if cfg.seeds == 0 {
        bail!("--seeds 0: must be ≥ 1");
    }
    if !(cfg.alpha > 0.0 && cfg.alpha <= 1.0) {
        bail!("--alpha {}: must be in (0, 1]", cfg.alpha);
    }
    let inits = load_inits(cfg)?;
    let jobs: Vec<(usize, usize)> = (0..tasks.len())
        .flat_map(|k| (0..cfg.seeds).map(move |s| (k, s)))
        .collect();
    let results: Vec<Mutex<Option<Vec<EpochRow>>>> =
        jobs.iter().map(|_| Mutex::new(None)).collect();
    let next = AtomicUsize::new(0);
    let failed = AtomicBool::new(false);
    let first_error: Mutex<Option<anyhow::Error>> = Mutex::new(None);
    std::thread::scope(|sc| {
        for _ in 0..cfg.jobs.max(1).min(jobs.len()) {
            sc.spawn(|| {
                loop {
                    if failed.load(Ordering::Relaxed) {
                        break;
                    }
                    let j = next.fetch_add(1, Ordering::Relaxed);
                    let Some(&(k, s)) = jobs.get(j) else { break };
                    match run_job(cfg, env, &tasks[k], k, s, inits[s].as_ref(), bar).with_context(
                        || format!("{} on {} seed {s}", cfg.algo.label(), tasks[k].name),
                    ) {
                        Ok(rows) => *results[j].lock().expect("no panic holds it") = Some(rows),
                        Err(e) => {
                            failed.store(true, Ordering::Relaxed);
                            first_error
                                .lock()
                                .expect("no panic holds it")
                                .get_or_insert(e);
                            break;
                        }
                    }
                }
            });
        }
    });
    if let Some(e) = first_error.into_inner().expect("no panic holds it") {
        return Err(e);
    }
    let rows: Vec<EpochRow> = results
        .into_iter()
        .flat_map(|m| {
            m.into_inner()
                .expect("no panic holds it")
                .unwrap_or_default()
        })
        .collect();
    let last = rows.iter().map(|r| r.epoch).max().unwrap_or(0);
    let table = table_row(&cfg.algo.label(), &rows, last);
    Ok(EvalOutput {
        config: cfg.clone(),
        rows,
        table,
    })
}

/// Writes `bytes` to `path` atomically (temporary file in the same directory, then rename).
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    let mut name = path.file_name().unwrap_or_default().to_os_string();
    name.push(format!(".tmp-{}", std::process::id()));
    let tmp = path.with_file_name(name);
    let res = (|| -> std::io::Result<()> {
        let mut f = std::fs::File::create(&tmp)?;
        f.write_all(bytes)?;
        f.sync_all()?;
        std::fs::rename(&tmp, path)
    })();
    if res.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    res.with_context(|| format!("writing {}", path.display()))
}

fn opt(x: Option<f64>) -> String {
    x.map_or(String::new(), |v| format!("{v}"))
}

/// `metrics.csv`: one line per task × seed × epoch.
pub fn rows_csv(rows: &[EpochRow]) -> String {
    let mut s = String::from(
        "algo,task,task_index,lambda,seed,epoch,loss,mean_return,normalized_return,cvar,normalized_cvar,aoi,power_dbm,violation_pct\n",
    );
    for r in rows {
        s.push_str(&format!(
            "{},{},{},{},{},{},{},{},{},{},{},{},{},{}\n",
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
            r.violation_pct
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
    // metrics.json last: it holds everything and marks a finished evaluation.
    write_atomic(
        &out.join("metrics.json"),
        serde_json::to_string(o)?.as_bytes(),
    )?;
    Ok(())
}

/// The SPEC §2 table as text.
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

/// A progress bar with elapsed time and ETA.
pub fn progress_bar(len: u64, prefix: &str) -> ProgressBar {
    let bar = ProgressBar::new(len);
    bar.set_style(
        indicatif::ProgressStyle::with_template(
            "{prefix:<24} [{bar:30}] {pos}/{len} {elapsed_precise} (eta {eta}) {msg}",
        )
        .expect("valid template")
        .progress_chars("=> "),
    );
    bar.set_prefix(prefix.to_string());
    bar
}

fn config_of(args: EvalArgs) -> Result<EvalConfig> {
    let algo = EvalAlgo::parse(&args.algo)?;
    let init = if args.init.eq_ignore_ascii_case("random") {
        Init::Random
    } else {
        Init::Run(PathBuf::from(&args.init))
    };
    if matches!(algo, EvalAlgo::Baseline(_)) && init != Init::Random {
        bail!(
            "--init {}: the baselines (random, det) have no networks; leave --init out",
            args.init
        );
    }
    if args.record_episodes == 0 {
        bail!("--record-episodes 0: must be ≥ 1");
    }
    if args.hidden.is_empty() || args.hidden.contains(&0) {
        bail!("--hidden {:?}: widths must be ≥ 1", args.hidden);
    }
    if args.jobs == Some(0) {
        bail!("--jobs 0: must be ≥ 1");
    }
    Ok(EvalConfig {
        data: args.data,
        init,
        algo,
        finetune_epochs: if matches!(algo, EvalAlgo::Baseline(_)) {
            0
        } else {
            args.finetune_epochs
        },
        episodes: args.episodes as usize,
        risk: args.policy,
        seeds: args.seeds as usize,
        seed: args.seed,
        max_tasks: args.max_tasks,
        max_rows: args.max_rows,
        alpha: args.alpha,
        hidden: args.hidden,
        jobs: args.jobs.unwrap_or_else(default_jobs),
        record: args.record,
        record_episodes: args.record_episodes,
    })
}

/// Runs `mcqr-cli eval`.
pub fn run(args: EvalArgs) -> Result<()> {
    let out = args.out.clone();
    let cfg = config_of(args)?;
    let (env, tasks) = load_test_tasks(&cfg.data, cfg.max_tasks, cfg.max_rows)?;
    let bar = progress_bar(
        units(&cfg, tasks.len()),
        &format!("eval {}", cfg.algo.label()),
    );
    let o = evaluate_tasks(&cfg, &env, &tasks, &bar)?;
    bar.finish_and_clear();
    if let Some(out) = &out {
        write_output(out, &o)?;
    }
    println!(
        "{} on {} test task(s) × {} seed(s), {} episodes each, after {} fine-tune epoch(s) (mean ± 95% CI over tasks × seeds):",
        cfg.algo.label(),
        tasks.len(),
        cfg.seeds,
        cfg.episodes,
        o.table.epoch
    );
    print!("{}", format_table(std::slice::from_ref(&o.table)));
    if let Some(out) = &out {
        println!(
            "wrote {}/metrics.csv, metrics.json, summary.json",
            out.display()
        );
    }
    if let Some(r) = &cfg.record {
        println!(
            "recorded {} episode(s) of {} into {}",
            cfg.record_episodes,
            tasks[0].name,
            r.display()
        );
    }
    Ok(())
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
                            "power_dbm": if info.power_w[u] > 0.0 { Some(crate::stats::dbm(info.power_w[u])) } else { None },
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
