//! `mcqr-cli collect`: offline datasets for a set of train and test tasks.
//!
//! Writes `OUT/train/train-NNN.mcap`, `OUT/test/test-NNN.mcap` (one self-describing MCAP
//! file per task, design §3) and, last, `OUT/tasks.json`: the manifest with the resolved
//! settings, every task and its file, so a collection can be repeated (`--tasks-file
//! OUT/tasks.json`) and a missing manifest means an incomplete collection.

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::Instant;

use anyhow::{Context, Result, bail};
use cqr_learn::{OnlineDqnConfig, record_behaviour};
use serde::{Deserialize, Serialize};
use uav_env::{
    Behaviour, Dataset, DatasetMeta, EnvConfig, Manifest, ManifestEntry, SplitSizes, Task, TaskList,
};

use crate::cost::{Cost, write_profile};
use crate::hooks::Progress;
use crate::job::{JobCtx, MARKER, StageJob, finished, write_marker};
use crate::parallel::parallel_try_map;

/// Where the tasks of a collection come from.
#[derive(Debug, Clone, PartialEq)]
pub enum TaskSource {
    /// Sampled from the task distribution with the collection's seed.
    Sampled,
    /// A tasks list (`{"tasks": [...]}`, .json or .toml) or the tasks.json of an earlier
    /// collection.
    File(PathBuf),
    /// Given in memory (e.g. the λ sweep's layouts), with a label for the manifest.
    Given {
        /// Train tasks.
        train: Vec<Task>,
        /// Test tasks.
        test: Vec<Task>,
        /// What the manifest records as their source.
        label: String,
    },
}

/// Which rows of the online DQN's experience a `dqn` collection keeps as its support and
/// query sets (the other behaviours have no experience to choose from).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum DataWindow {
    /// The authors' rows: the window ends 1/15 of the run before its end (their 22,000 to
    /// 28,000 of 30,000 steps). Default.
    #[default]
    Authors,
    /// The paper's "final" rows read literally: the last support + query transitions of
    /// the experience.
    Final,
}

impl DataWindow {
    /// The values.
    pub const ALL: [DataWindow; 2] = [DataWindow::Authors, DataWindow::Final];

    /// The config name: `authors` or `final`.
    pub fn name(self) -> &'static str {
        match self {
            DataWindow::Authors => "authors",
            DataWindow::Final => "final",
        }
    }

    /// The experience row where the kept support window starts, of `total` recorded rows
    /// and `keep` kept ones.
    pub fn keep_from(self, total: usize, keep: usize) -> usize {
        match self {
            DataWindow::Authors => total.saturating_sub(keep + total / 15),
            DataWindow::Final => total.saturating_sub(keep),
        }
    }
}

impl std::fmt::Display for DataWindow {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

impl std::str::FromStr for DataWindow {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        let key = s.trim().to_ascii_lowercase();
        DataWindow::ALL
            .into_iter()
            .find(|w| w.name() == key)
            .ok_or_else(|| format!("unknown data window {s:?}: allowed authors, final"))
    }
}

/// The settings of a collection (what `mcqr-cli collect`'s flags become).
#[derive(Debug, Clone, PartialEq)]
pub struct CollectSettings {
    /// Number of train tasks (default: the file's, or 10).
    pub train_tasks: Option<usize>,
    /// Number of test tasks (default: the file's, or 100).
    pub test_tasks: Option<usize>,
    /// Seed of everything random.
    pub seed: u64,
    /// Behaviour policy.
    pub behaviour: Behaviour,
    /// Transitions per split.
    pub sizes: SplitSizes,
    /// With `dqn`: online episodes per task.
    pub dqn_episodes: usize,
    /// With `dqn`: experience row where the kept support window starts (default: the
    /// window ends 1/15 of the run before its end, as the authors' 22,000–28,000 of 30,000).
    pub dqn_keep_from: Option<usize>,
    /// With `dqn` and no `dqn_keep_from`: which rows of the experience are kept.
    pub window: DataWindow,
    /// Where the tasks come from.
    pub tasks: TaskSource,
    /// Environment config (default: the paper's, or the tasks file's).
    pub config: Option<EnvConfig>,
    /// Risk penalty of the collection's rewards when not the env's (authors: 1100).
    pub collection_penalty: Option<f64>,
    /// Worker threads (the data do not depend on it).
    pub jobs: usize,
}

impl CollectSettings {
    /// design §3 defaults with `behaviour`: 3,000 + 3,000 transitions, 300 DQN episodes,
    /// sampled tasks, seed 0, all cores.
    pub fn new(behaviour: Behaviour) -> Self {
        Self {
            train_tasks: None,
            test_tasks: None,
            seed: 0,
            behaviour,
            sizes: SplitSizes {
                support: 3000,
                query: 3000,
            },
            dqn_episodes: 300,
            dqn_keep_from: None,
            window: DataWindow::Authors,
            tasks: TaskSource::Sampled,
            config: None,
            collection_penalty: None,
            jobs: crate::parallel::default_jobs(),
        }
    }
}

/// The plan of a collection is its manifest before any file is written ([`Manifest::plan`]:
/// names, files and per-task seeds); [`collect`] records each file's SHA-256 and size in
/// it and writes it last.
pub type CollectPlan = Manifest;

/// One task of a collection.
pub type TaskEntry = ManifestEntry;

/// Manifest as read back by `--tasks-file`: the parts it needs (any version).
#[derive(Debug, Deserialize)]
struct ManifestTasks {
    config: EnvConfig,
    train: Vec<TaskOnly>,
    test: Vec<TaskOnly>,
}

#[derive(Debug, Deserialize)]
struct TaskOnly {
    name: String,
    task: Task,
}

/// Turns the flags into a plan: config, tasks, seeds, file names.
pub fn plan(args: &CollectSettings) -> Result<CollectPlan> {
    let mut config = args.config.clone().unwrap_or_else(EnvConfig::paper);
    args.behaviour.validate().context("--behaviour")?;
    if let Some(p) = args.collection_penalty
        && !(p.is_finite() && p >= 0.0)
    {
        bail!(
            "--collection-penalty {p}: must be a finite number ≥ 0 (the env's is {})",
            config.penalty
        );
    }
    let sizes = args.sizes;
    let behaviour = match &args.behaviour {
        Behaviour::Dqn { .. } => Behaviour::Dqn {
            settings: serde_json::to_value(dqn_settings(args, &config, sizes)?)
                .context("serializing the DQN settings")?,
        },
        b => b.clone(),
    };
    let (train, test, source) = match &args.tasks {
        TaskSource::Sampled => {
            let n = args.train_tasks.unwrap_or(10);
            let m = args.test_tasks.unwrap_or(100);
            check_task_count("--train-tasks", n)?;
            check_task_count("--test-tasks", m)?;
            let (train, test) = Manifest::sample_tasks(&config, n, m, args.seed);
            (train, test, "sampled".to_string())
        }
        TaskSource::File(path) => {
            let (train, test, cfg) = tasks_from_file(path, &config, args)?;
            if args.config.is_none() {
                config = cfg;
            }
            (train, test, path.display().to_string())
        }
        TaskSource::Given { train, test, label } => {
            for (k, t) in train.iter().chain(test).enumerate() {
                t.validate(&config)
                    .with_context(|| format!("task {k} of {label}"))?;
            }
            (train.clone(), test.clone(), label.clone())
        }
    };
    if train.is_empty() && test.is_empty() {
        bail!(
            "nothing to collect: --train-tasks and --test-tasks are both 0 (each must be ≥ 0, together ≥ 1)"
        );
    }
    if let Some(p) = args.collection_penalty {
        // The rewards are computed under it: they must be finite too.
        let mut c = config.clone();
        c.penalty = p;
        c.validate()
            .map_err(|e| anyhow::anyhow!("--collection-penalty {p}: {e}"))?;
    }
    let mut m = Manifest::plan(args.seed, behaviour, sizes, source, config, train, test);
    m.collection_penalty = args.collection_penalty;
    Ok(m)
}

/// Largest number of tasks of one split a collection may have (checked before anything
/// is allocated).
pub const MAX_TASKS: usize = 100_000;

fn check_task_count(flag: &str, n: usize) -> Result<()> {
    if n > MAX_TASKS {
        bail!("{flag} {n}: must be in 0..={MAX_TASKS}");
    }
    Ok(())
}

/// Train and test tasks from `--tasks-file`, and the config they come with (a manifest's
/// config, or `config` for a plain list).
fn tasks_from_file(
    path: &Path,
    config: &EnvConfig,
    args: &CollectSettings,
) -> Result<(Vec<Task>, Vec<Task>, EnvConfig)> {
    let text =
        uav_env::textfile::read_bounded(path, "tasks file", uav_env::textfile::MAX_TEXT_BYTES)
            .with_context(|| format!("--tasks-file {}: cannot read", path.display()))?;
    let is_manifest = serde_json::from_str::<serde_json::Value>(&text)
        .ok()
        .and_then(|v| v.get("format").and_then(|f| f.as_str().map(str::to_owned)))
        .is_some_and(|f| f == uav_env::manifest::MANIFEST_FORMAT);
    let take = |mut v: Vec<Task>, n: Option<usize>, what: &str, flag: &str| -> Result<Vec<Task>> {
        if let Some(n) = n {
            if n > v.len() {
                bail!(
                    "{flag} {n}: --tasks-file {} holds only {} {what} tasks",
                    path.display(),
                    v.len()
                );
            }
            v.truncate(n);
        }
        Ok(v)
    };
    if is_manifest {
        let m: ManifestTasks = serde_json::from_str(&text)
            .with_context(|| format!("--tasks-file {}: bad tasks.json manifest", path.display()))?;
        let cfg = if args.config.is_some() {
            config.clone()
        } else {
            m.config
        };
        for (k, e) in m.train.iter().chain(&m.test).enumerate() {
            e.task.validate(&cfg).with_context(|| {
                format!("--tasks-file {}: task {k} ({})", path.display(), e.name)
            })?;
        }
        let train = take(
            m.train.into_iter().map(|e| e.task).collect(),
            args.train_tasks,
            "train",
            "--train-tasks",
        )?;
        let test = take(
            m.test.into_iter().map(|e| e.task).collect(),
            args.test_tasks,
            "test",
            "--test-tasks",
        )?;
        return Ok((train, test, cfg));
    }
    let all = TaskList::from_file(path, config)
        .with_context(|| format!("--tasks-file {}", path.display()))?;
    let n = args.train_tasks.unwrap_or(all.len().min(10));
    let m = args.test_tasks.unwrap_or(all.len().saturating_sub(n));
    if n + m > all.len() {
        bail!(
            "--train-tasks {n} + --test-tasks {m} = {} tasks, but --tasks-file {} holds {}",
            n + m,
            path.display(),
            all.len()
        );
    }
    Ok((all[..n].to_vec(), all[n..n + m].to_vec(), config.clone()))
}

/// Existing outputs of a collection in `out`.
pub fn existing_collection(out: &Path) -> Vec<PathBuf> {
    let mut found = Vec::new();
    let manifest = out.join("tasks.json");
    if manifest.exists() {
        found.push(manifest);
    }
    for split in ["train", "test"] {
        if let Ok(dir) = std::fs::read_dir(out.join(split)) {
            for e in dir.flatten() {
                let p = e.path();
                let name = e.file_name().to_string_lossy().into_owned();
                if name.ends_with(".mcap") || (name.starts_with('.') && name.contains(".mcap.tmp-"))
                {
                    found.push(p);
                }
            }
        }
    }
    found.sort();
    found
}

/// What a collection will do, as lines of text (`collect --dry-run`).
pub fn plan_text(plan: &CollectPlan, out: &Path, jobs: usize) -> String {
    let mut t = String::new();
    macro_rules! println {
        ($($a:tt)*) => {{ t.push_str(&format!($($a)*)); t.push('\n'); }};
    }
    let s = plan.sizes;
    println!(
        "collect {} train + {} test tasks into {}",
        plan.train.len(),
        plan.test.len(),
        out.display()
    );
    println!(
        "  behaviour {} | support {} + query {} transitions per task | seed {} | tasks {} | {} worker thread(s)",
        plan.behaviour, s.support, s.query, plan.seed, plan.tasks_source, jobs
    );
    let c = &plan.config;
    println!(
        "  env: {}×{} grid, {} devices, {} UAVs, episode {} steps, p_risk {}, fading {}",
        c.grid, c.grid, c.devices, c.uavs, c.episode_len, c.p_risk, c.fading
    );
    for e in plan.train.iter().chain(&plan.test) {
        println!(
            "  {:<12} λ = {:<6} risk origin ({}, {})  seed {:>20}  -> {}",
            e.name, e.task.lambda, e.task.risk_origin[0], e.task.risk_origin[1], e.seed, e.file
        );
    }
    let (per_task, total) = memory_estimate(plan, jobs);
    println!(
        "  memory: ≈ {:.1} MB per task being collected, ≈ {:.1} MB at once with {} worker thread(s) (estimate: the task's transitions{})",
        per_task / 1e6,
        total / 1e6,
        jobs.min(plan.train.len() + plan.test.len()).max(1),
        if matches!(plan.behaviour, Behaviour::Dqn { .. }) {
            ", the online DQN's whole recorded experience and its replay"
        } else {
            ""
        }
    );
    if let Err(e) = check_memory(plan, jobs) {
        println!("  refused: {e}");
    }
    println!("  then tasks.json");
    t
}

/// Bytes of one stored transition of `plan`'s env: observations and next observations
/// (f32), actions (u32), and the reward, done and per-UAV step info (f64 / bytes).
fn transition_bytes(c: &EnvConfig) -> f64 {
    let agents = c.uavs as f64;
    let obs = c.obs_dim() as f64;
    2.0 * agents * obs * 4.0 + agents * 4.0 + 8.0 + 1.0 + agents * (8.0 + 8.0 + 2.0)
}

/// Estimated memory of a collection: (bytes per task being collected, bytes with `jobs`
/// tasks at once). A `dqn` task holds its whole online run (episodes × steps transitions)
/// and its replay of global states.
pub fn memory_estimate(plan: &CollectPlan, jobs: usize) -> (f64, f64) {
    let c = &plan.config;
    let per = transition_bytes(c);
    let rows = match &plan.behaviour {
        Behaviour::Dqn { settings } => {
            let episodes = settings
                .get("episodes")
                .and_then(|v| v.as_u64())
                .unwrap_or(300);
            let replay = settings
                .get("replay_capacity")
                .and_then(|v| v.as_u64())
                .unwrap_or(100_000);
            (episodes * c.episode_len as u64 + replay) as f64
        }
        _ => plan.sizes.total() as f64,
    };
    let per_task = rows * per;
    let at_once = jobs.min(plan.train.len() + plan.test.len()).max(1) as f64;
    (per_task, per_task * at_once)
}

/// The memory a run may use, in bytes: `MCQR_MEMORY_LIMIT` (bytes) when set, else the
/// smaller of this machine's memory (`MemTotal` in /proc/meminfo) and the cgroup's
/// `memory.max`; `None` where neither can be read (no bound is then applied).
pub fn memory_limit() -> Result<Option<f64>> {
    if let Ok(v) = std::env::var("MCQR_MEMORY_LIMIT") {
        let b: u64 = v.trim().parse().map_err(|_| {
            anyhow::anyhow!(
                "MCQR_MEMORY_LIMIT={v}: must be a number of bytes in 1..={}",
                u64::MAX
            )
        })?;
        if b == 0 {
            bail!(
                "MCQR_MEMORY_LIMIT=0: must be a number of bytes in 1..={}",
                u64::MAX
            );
        }
        return Ok(Some(b as f64));
    }
    let total = std::fs::read_to_string("/proc/meminfo").ok().and_then(|t| {
        t.lines()
            .find_map(|l| l.strip_prefix("MemTotal:"))
            .and_then(|v| v.trim().trim_end_matches("kB").trim().parse::<f64>().ok())
            .map(|kb| kb * 1024.0)
    });
    let cgroup = std::fs::read_to_string("/sys/fs/cgroup/memory.max")
        .ok()
        .and_then(|t| t.trim().parse::<f64>().ok());
    Ok(match (total, cgroup) {
        (Some(a), Some(b)) => Some(a.min(b)),
        (a, b) => a.or(b),
    })
}

/// Refuses a collection whose memory estimate ([`memory_estimate`]) exceeds
/// [`memory_limit`], naming the sizes to lower, before anything is allocated or written.
pub fn check_memory(plan: &CollectPlan, jobs: usize) -> Result<()> {
    let (per_task, total) = memory_estimate(plan, jobs);
    if let Some(limit) = memory_limit()?
        && total > limit
    {
        bail!(
            "--support {} / --query {}: a collection needs ≈ {:.1} MB per task ({:.1} MB with {} worker thread(s)), more than the {:.1} MB this machine has (MemTotal, cgroup memory.max or MCQR_MEMORY_LIMIT); lower --support/--query (or --dqn-episodes) or --jobs",
            plan.sizes.support,
            plan.sizes.query,
            per_task / 1e6,
            total / 1e6,
            jobs.min(plan.train.len() + plan.test.len()).max(1),
            limit / 1e6
        );
    }
    Ok(())
}

/// The env config the rewards of a collection are computed under: the plan's, with the
/// collection-time penalty when one is set.
fn collection_config(plan: &CollectPlan) -> EnvConfig {
    let mut c = plan.config.clone();
    if let Some(p) = plan.collection_penalty {
        c.penalty = p;
    }
    c
}

/// Makes one task's dataset with the plan's behaviour. Its metadata holds the evaluation
/// env config and, when set, the collection-time penalty its rewards were computed with.
fn collect_one(plan: &CollectPlan, e: &TaskEntry, on_episode: &dyn Fn(usize)) -> Result<Dataset> {
    let cfg = collection_config(plan);
    let mut ds = match &plan.behaviour {
        Behaviour::Dqn { .. } => dqn_dataset(plan, &cfg, e, on_episode)?,
        b => Dataset::collect(&e.name, &cfg, &e.task, b, e.seed, plan.sizes)?,
    };
    ds.meta.config = plan.config.clone();
    ds.meta.collection_penalty = plan.collection_penalty;
    Ok(ds)
}

/// The online DQN settings of the flags: design §3 defaults, `--dqn-episodes`, and kept
/// windows of `--support` + `--query` rows from `--dqn-keep-from`. The per-task seed is
/// filled in per task.
fn dqn_settings(
    args: &CollectSettings,
    config: &EnvConfig,
    sizes: SplitSizes,
) -> Result<OnlineDqnConfig> {
    let episodes = args.dqn_episodes;
    let total = episodes * config.episode_len as usize;
    let keep = sizes.total();
    let from = match args.dqn_keep_from {
        Some(r) => r,
        None => args.window.keep_from(total, keep),
    };
    if from + keep > total {
        bail!(
            "--dqn-keep-from {from} + --support {} + --query {} = {} rows, but --dqn-episodes {episodes} × episode_len {} records only {total}",
            sizes.support,
            sizes.query,
            from + keep,
            config.episode_len
        );
    }
    let cfg = OnlineDqnConfig {
        episodes,
        support: from..from + sizes.support,
        query: from + sizes.support..from + keep,
        ..OnlineDqnConfig::default()
    };
    cfg.validate(config.episode_len as usize)
        .context("--behaviour dqn settings")?;
    Ok(cfg)
}

/// The paper's online DQN behaviour (design §3): trains per-UAV DQNs online on the task and
/// keeps the configured windows of their experience.
fn dqn_dataset(
    plan: &CollectPlan,
    env: &EnvConfig,
    e: &TaskEntry,
    on_episode: &dyn Fn(usize),
) -> Result<Dataset> {
    let Behaviour::Dqn { settings } = &plan.behaviour else {
        bail!("dqn_dataset called for the {} behaviour", plan.behaviour)
    };
    let mut cfg: OnlineDqnConfig =
        serde_json::from_value(settings.clone()).context("the plan's DQN settings")?;
    cfg.seed = e.seed;
    // Only the windows are kept: the training stops at their last row (the same rows).
    let (support, query) = record_behaviour(env, &e.task, &cfg, |r| on_episode(r.episode + 1))?;
    on_episode(cfg.episodes);
    let mut meta = DatasetMeta::new(
        &e.name,
        env.clone(),
        e.task.clone(),
        Behaviour::Dqn {
            settings: serde_json::to_value(&cfg).context("serializing the DQN settings")?,
        },
        e.seed,
    );
    meta.support_start = cfg.support.start as u64;
    meta.query_start = cfg.query.start as u64;
    Ok(Dataset {
        meta,
        support,
        query,
    })
}

/// Collects task `e` of `plan` into its file under `out` (written atomically), reporting
/// finished online episodes to `on_episode`; returns the transitions written. The file
/// depends on the plan's settings and the entry's task and seed only, so one task
/// collected alone is byte-identical to the same task in a whole collection.
pub fn collect_task(
    plan: &CollectPlan,
    out: &Path,
    e: &TaskEntry,
    on_episode: &dyn Fn(usize),
) -> Result<usize> {
    let t = Instant::now();
    let (ds, cost) = Cost::measure(|| collect_one(plan, e, on_episode));
    let ds = ds.with_context(|| format!("collecting {}", e.name))?;
    let path = out.join(&e.file);
    crate::io::create_parent(&path)?;
    ds.write(&path)
        .with_context(|| format!("writing {}", path.display()))?;
    // The stage profile's record of this task (outside train/ and test/, not in tasks.json).
    write_profile(
        &out.join("profile"),
        &e.name,
        &serde_json::json!({"stage": "collect", "behaviour": plan.behaviour.to_string(),
            "task": e.name, "cost": cost, "wall_s": t.elapsed().as_secs_f64()}),
    )?;
    Ok(ds.support.len() + ds.query.len())
}

/// Records the SHA-256 and size of every task file of `plan` in `out` and writes
/// `tasks.json` last: its presence marks a complete collection. A task whose file is
/// missing or belongs to other settings is an error naming it (nothing is written then).
pub fn finish_manifest(plan: &CollectPlan, out: &Path) -> Result<CollectPlan> {
    if let Some(e) = plan.entries().find(|e| !finished_file(plan, out, e)) {
        bail!(
            "{}: the dataset of task {} is missing or of other settings; collect it first (tasks.json not written)",
            out.join(&e.file).display(),
            e.name
        );
    }
    let mut done = plan.clone();
    for e in done.train.iter_mut().chain(done.test.iter_mut()) {
        e.record(out)?;
    }
    done.write(out)?;
    Ok(done)
}

/// What a finished collection did.
#[derive(Debug, Clone)]
pub struct CollectSummary {
    /// The manifest, as `tasks.json` records it (with every file's SHA-256).
    pub plan: CollectPlan,
    /// Task files written (the others were kept by a resume).
    pub collected: usize,
    /// Transitions written.
    pub rows: usize,
    /// Wall seconds.
    pub seconds: f64,
}

/// What [`collect`] does with a collection already in its output directory.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Existing {
    /// Refuse to touch it (the default of `mcqr-cli collect`).
    Refuse,
    /// Remove it and collect everything again (`--force`).
    Replace,
    /// Keep every finished task file that matches the plan, collect only the rest
    /// (`--resume`): the result is byte-identical to an uninterrupted run, since each
    /// task's data depend on its own seed only.
    Resume,
}

/// Whether the dataset file of `e` is finished and belongs to this plan: it reads back,
/// and its name, task, seed, env config, behaviour, split sizes and collection penalty are
/// the plan's. (Task files are written atomically, so a file that exists is complete.)
pub fn finished_file(plan: &CollectPlan, out: &Path, e: &TaskEntry) -> bool {
    let Ok(ds) = Dataset::read(out.join(&e.file)) else {
        return false;
    };
    let m = &ds.meta;
    m.name == e.name
        && m.task == e.task
        && m.seed == e.seed
        && m.config == plan.config
        && m.behaviour.same_settings(&plan.behaviour)
        && m.collection_penalty == plan.collection_penalty
        && ds.support.len() == plan.sizes.support
        && ds.query.len() == plan.sizes.query
}

/// An exclusive lock on a collection directory, held while a collection writes into it
/// (the one the Python writers take too).
fn lock_dir(out: &Path) -> Result<uav_env::lock::CollectLock> {
    Ok(uav_env::lock::CollectLock::acquire(out, "--out")?)
}

/// Collects every task of `plan` into `out` on `jobs` threads and writes `tasks.json` last,
/// holding an exclusive lock on `out`. What happens to a collection already there is
/// `existing`'s choice.
pub fn collect(
    plan: &CollectPlan,
    out: &Path,
    jobs: usize,
    existing: Existing,
    progress: &dyn Progress,
) -> Result<CollectSummary> {
    check_memory(plan, jobs)?;
    let _lock = lock_dir(out)?;
    // Temporary files of killed writers (a collection's files are written atomically, so
    // nothing else can be half-written): a directory holding only those is empty.
    for dir in [
        out.to_path_buf(),
        out.join("train"),
        out.join("test"),
        out.join("profile"),
    ] {
        crate::io::remove_stale_temps(&dir)?;
    }
    let found = existing_collection(out);
    let manifest = out.join("tasks.json");
    match existing {
        Existing::Refuse if !found.is_empty() => bail!(
            "--out {} already holds a collection ({} file(s), e.g. {}); pass --force to overwrite it or --resume to complete it",
            out.display(),
            found.len(),
            found[0].display()
        ),
        Existing::Replace => {
            for p in &found {
                std::fs::remove_file(p)
                    .with_context(|| format!("--force: removing {}", p.display()))?;
            }
        }
        _ => {
            // The manifest goes first: a collection being completed is not finished.
            if manifest.exists() {
                std::fs::remove_file(&manifest)
                    .with_context(|| format!("removing {}", manifest.display()))?;
            }
            // Temporary files of a killed run.
            for p in found.iter().filter(|p| {
                p.file_name()
                    .is_some_and(|n| n.to_string_lossy().contains(".tmp-"))
            }) {
                let _ = std::fs::remove_file(p);
            }
        }
    }
    for split in ["train", "test"] {
        let dir = out.join(split);
        std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    let started = Instant::now();
    let work: Vec<&TaskEntry> = plan
        .train
        .iter()
        .chain(&plan.test)
        .filter(|e| existing != Existing::Resume || !finished_file(plan, out, e))
        .collect();
    let per_task = match &plan.behaviour {
        Behaviour::Dqn { settings } => settings
            .get("episodes")
            .and_then(|v| v.as_u64())
            .unwrap_or(1),
        _ => 1,
    };
    let bar = progress.bar(work.len() as u64 * per_task, "collect");
    let rows = AtomicUsize::new(0);
    parallel_try_map(&work, jobs, |_, e| {
        let done = AtomicUsize::new(0);
        let on_episode = |n: usize| {
            let before = done.swap(n, Ordering::Relaxed);
            bar.inc(n.saturating_sub(before) as u64);
        };
        let n = collect_task(plan, out, e, &on_episode)?;
        if per_task == 1 {
            bar.inc(1);
        }
        rows.fetch_add(n, Ordering::Relaxed);
        Ok(())
    })
    .context("collect failed; tasks.json was not written, so this collection is incomplete")?;
    bar.finish();
    let done = finish_manifest(plan, out)?;
    Ok(CollectSummary {
        plan: done,
        collected: work.len(),
        rows: rows.into_inner(),
        seconds: started.elapsed().as_secs_f64(),
    })
}

// ---------------------------------------------------------------- jobs of a plan

/// One collection of a plan (the main one or a λ sweep's): its tasks and settings and
/// where it lives. A plan holds each once; its jobs name it by index.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Collection {
    /// Job id prefix (`collect`, `collect/lambda-100`).
    pub prefix: String,
    /// Log label (`collect`, `collect λ = 100`).
    pub label: String,
    /// Its directory (relative to the plan's).
    pub dir: PathBuf,
    /// Its tasks and settings.
    pub plan: CollectPlan,
}

impl Collection {
    /// The job of its task `entry`.
    pub fn task_job(&self, entry: usize) -> Result<TaskJob<'_>> {
        let n = self.plan.entries().count();
        if entry >= n {
            bail!(
                "entry {entry} of collection {}: it has {n} tasks",
                self.prefix
            );
        }
        Ok(TaskJob { coll: self, entry })
    }

    /// The job of its manifest.
    pub fn manifest_job(&self) -> ManifestJob<'_> {
        ManifestJob { coll: self }
    }

    /// Its marker key: the whole plan of the collection.
    fn key(&self) -> Result<serde_json::Value> {
        Ok(serde_json::to_value(&self.plan)?)
    }
}

/// The job of one task's dataset.
pub struct TaskJob<'a> {
    coll: &'a Collection,
    entry: usize,
}

impl TaskJob<'_> {
    fn entry(&self) -> &TaskEntry {
        self.coll
            .plan
            .entries()
            .nth(self.entry)
            .expect("checked by Collection::task_job")
    }
}

impl StageJob for TaskJob<'_> {
    fn outputs(&self) -> Vec<PathBuf> {
        vec![self.coll.dir.join(&self.entry().file)]
    }

    fn key(&self, _cx: &JobCtx) -> Result<serde_json::Value> {
        Ok(serde_json::json!({"collection": self.coll.key()?, "task": self.entry().name}))
    }

    fn is_done(&self, cx: &JobCtx) -> Result<bool> {
        Ok(finished_file(
            &self.coll.plan,
            &cx.at(&self.coll.dir),
            self.entry(),
        ))
    }

    fn run(&self, cx: &JobCtx, label: &str, progress: &dyn Progress) -> Result<()> {
        let plan = &self.coll.plan;
        let dir = cx.at(&self.coll.dir);
        // A collection being changed is not complete: its manifest goes first.
        if !finished(&dir, &self.coll.key()?) {
            for f in ["tasks.json", MARKER] {
                let p = dir.join(f);
                // Another task job of the collection may have removed it first.
                match std::fs::remove_file(&p) {
                    Err(e) if e.kind() != std::io::ErrorKind::NotFound => {
                        return Err(
                            anyhow::Error::new(e).context(format!("removing {}", p.display()))
                        );
                    }
                    _ => {}
                }
            }
        }
        let episodes = match &plan.behaviour {
            Behaviour::Dqn { settings } => settings
                .get("episodes")
                .and_then(|v| v.as_u64())
                .unwrap_or(1),
            _ => 1,
        };
        let bar = progress.bar(episodes, label);
        let seen = AtomicUsize::new(0);
        let on_episode = |n: usize| {
            let before = seen.swap(n, Ordering::Relaxed);
            bar.inc(n.saturating_sub(before) as u64);
        };
        collect_task(plan, &dir, self.entry(), &on_episode)?;
        bar.finish();
        Ok(())
    }
}

/// The job of a collection's verified manifest, after all its task files.
pub struct ManifestJob<'a> {
    coll: &'a Collection,
}

impl StageJob for ManifestJob<'_> {
    fn outputs(&self) -> Vec<PathBuf> {
        ["tasks.json", MARKER]
            .iter()
            .map(|f| self.coll.dir.join(f))
            .collect()
    }

    fn key(&self, _cx: &JobCtx) -> Result<serde_json::Value> {
        self.coll.key()
    }

    fn is_done(&self, cx: &JobCtx) -> Result<bool> {
        let dir = cx.at(&self.coll.dir);
        Ok(finished(&dir, &self.key(cx)?)
            && Manifest::read(&dir).is_ok_and(|m| m.verify(&dir).is_ok()))
    }

    fn run(&self, cx: &JobCtx, _label: &str, _progress: &dyn Progress) -> Result<()> {
        let t = Instant::now();
        let dir = cx.at(&self.coll.dir);
        finish_manifest(&self.coll.plan, &dir)?;
        write_marker(&dir, &self.key(cx)?, t.elapsed().as_secs_f64(), &[])
    }
}

#[cfg(test)]
mod window_tests {
    use super::*;

    /// The authors' window keeps 22,000–28,000 of 30,000 rows; the final one the last 6,000.
    #[test]
    fn windows_keep_the_authors_or_the_last_rows() {
        let config = EnvConfig::paper();
        let mut s = CollectSettings::new(Behaviour::Dqn {
            settings: serde_json::Value::Null,
        });
        let cfg = dqn_settings(&s, &config, s.sizes).unwrap();
        assert_eq!((cfg.support, cfg.query), (22_000..25_000, 25_000..28_000));
        s.window = DataWindow::Final;
        let cfg = dqn_settings(&s, &config, s.sizes).unwrap();
        assert_eq!((cfg.support, cfg.query), (24_000..27_000, 27_000..30_000));
        // An explicit start wins over the window.
        s.dqn_keep_from = Some(100);
        let cfg = dqn_settings(&s, &config, s.sizes).unwrap();
        assert_eq!(cfg.support.start, 100);
        assert_eq!("final".parse::<DataWindow>(), Ok(DataWindow::Final));
        assert!(
            "last"
                .parse::<DataWindow>()
                .unwrap_err()
                .contains("authors, final")
        );
    }
}
