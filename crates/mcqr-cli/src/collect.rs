//! `mcqr-cli collect`: offline datasets for a set of train and test tasks.
//!
//! Writes `OUT/train/train-NNN.mcap`, `OUT/test/test-NNN.mcap` (one self-describing MCAP
//! file per task, SPEC §3) and, last, `OUT/tasks.json`: the manifest with the resolved
//! settings, every task and its file, so a collection can be repeated (`--tasks-file
//! OUT/tasks.json`) and a missing manifest means an incomplete collection.

use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::time::Instant;

use anyhow::{Context, Result, bail};
use clap::Args;
use cqr_learn::{OnlineDqnConfig, train_behaviour};
use indicatif::{MultiProgress, ProgressBar, ProgressStyle};
use serde::{Deserialize, Serialize};
use uav_env::{
    Behaviour, Dataset, DatasetMeta, EnvConfig, EnvRng, SplitSizes, Task, TaskDistribution,
    TaskList, splitmix64,
};

/// Flags of `mcqr-cli collect`.
#[derive(Debug, Args)]
pub struct CollectArgs {
    /// Number of train tasks (paper: 10). With --tasks-file: take the first N tasks of
    /// the file as train tasks (default: the manifest's train tasks, or 10).
    #[arg(long, value_name = "N", allow_negative_numbers = true)]
    train_tasks: Option<usize>,
    /// Number of test tasks (paper: 100). With --tasks-file: the M tasks after the train
    /// tasks (default: the manifest's test tasks, or the rest of the list).
    #[arg(long, value_name = "M", allow_negative_numbers = true)]
    test_tasks: Option<usize>,
    /// Seed of everything random: task sampling, env resets, risk draws, behaviour actions.
    #[arg(long, value_name = "S", default_value_t = 0)]
    seed: u64,
    /// Output directory; gets train/*.mcap, test/*.mcap and tasks.json.
    #[arg(long, value_name = "DIR")]
    out: PathBuf,
    /// Behaviour policy: random, det, eps-det:ε (ε-mixture of det and random, ε in [0, 1]),
    /// or dqn (the paper's online DQN, keeping its late experience).
    #[arg(long, value_name = "POLICY", default_value = "eps-det:0.3", value_parser = parse_behaviour)]
    behaviour: Behaviour,
    /// Transitions in each task's support split.
    #[arg(long, value_name = "N", default_value_t = 3000, allow_negative_numbers = true,
          value_parser = clap::value_parser!(i64).range(1..=100_000_000))]
    support: i64,
    /// Transitions in each task's query split.
    #[arg(long, value_name = "N", default_value_t = 3000, allow_negative_numbers = true,
          value_parser = clap::value_parser!(i64).range(1..=100_000_000))]
    query: i64,
    /// With --behaviour dqn: episodes of online DQN training per task (paper: 300).
    #[arg(long, value_name = "N", default_value_t = 300, allow_negative_numbers = true,
          value_parser = clap::value_parser!(i64).range(1..=1_000_000))]
    dqn_episodes: i64,
    /// With --behaviour dqn: experience row where the kept support window starts (the
    /// query window follows it). Default: the window ends 1/15 of the run before its end,
    /// as the authors' 22,000–28,000 of 30,000 steps.
    #[arg(long, value_name = "ROW", allow_negative_numbers = true,
          value_parser = clap::value_parser!(i64).range(0..))]
    dqn_keep_from: Option<i64>,
    /// Read the tasks from a file instead of sampling them: a tasks list
    /// (`{"tasks": [...]}`, .json or .toml) or the tasks.json of an earlier collect.
    #[arg(long, value_name = "F")]
    tasks_file: Option<PathBuf>,
    /// Environment config file (.json or .toml; fields not given keep the paper's values).
    #[arg(long, value_name = "F")]
    config: Option<PathBuf>,
    /// Worker threads (tasks run in parallel; the data do not depend on this). Default:
    /// the number of cores.
    #[arg(long, value_name = "N", allow_negative_numbers = true,
          value_parser = clap::value_parser!(i64).range(1..=1024))]
    jobs: Option<i64>,
    /// Print what would be collected, write nothing.
    #[arg(long)]
    dry_run: bool,
    /// Overwrite an existing collection in --out (its *.mcap files and tasks.json).
    #[arg(long)]
    force: bool,
}

fn parse_behaviour(s: &str) -> Result<Behaviour, String> {
    s.parse::<Behaviour>().map_err(|e| e.to_string())
}

/// Purposes of seeds derived from `--seed`.
const SEED_TRAIN_TASKS: u64 = 0x7472_6169_6e00_0001;
const SEED_TEST_TASKS: u64 = 0x7465_7374_0000_0002;
const SEED_TRAIN_DATA: u64 = 0x7472_6169_6e00_0003;
const SEED_TEST_DATA: u64 = 0x7465_7374_0000_0004;

/// Manifest format name and version (`OUT/tasks.json`).
const MANIFEST_FORMAT: &str = "mcqr-tasks";
const MANIFEST_VERSION: u32 = 1;

/// One dataset to make.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct TaskEntry {
    /// Dataset name, e.g. `train-003`.
    pub name: String,
    /// File, relative to the output directory.
    pub file: String,
    /// Collection seed of this task's dataset.
    pub seed: u64,
    /// The task.
    pub task: Task,
}

/// The resolved settings of a collection: what `tasks.json` records.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct CollectPlan {
    /// Always `mcqr-tasks`.
    pub format: String,
    /// Manifest version.
    pub version: u32,
    /// The `--seed`.
    pub seed: u64,
    /// Behaviour policy.
    pub behaviour: Behaviour,
    /// Split sizes.
    pub sizes: SplitSizes,
    /// Where the tasks came from: `sampled` or the tasks file.
    pub tasks_source: String,
    /// Environment config.
    pub config: EnvConfig,
    /// Train tasks.
    pub train: Vec<TaskEntry>,
    /// Test tasks.
    pub test: Vec<TaskEntry>,
    /// Version of the tool.
    pub crate_version: String,
}

/// Manifest as read back: the parts `--tasks-file` needs.
#[derive(Debug, Deserialize)]
struct ManifestTasks {
    format: String,
    config: EnvConfig,
    train: Vec<TaskEntry>,
    test: Vec<TaskEntry>,
}

/// Turns the flags into a plan: config, tasks, seeds, file names.
fn plan(args: &CollectArgs) -> Result<CollectPlan> {
    let mut config = match &args.config {
        Some(p) => EnvConfig::from_file(p).with_context(|| format!("--config {}", p.display()))?,
        None => EnvConfig::paper(),
    };
    args.behaviour.validate().context("--behaviour")?;
    let sizes = SplitSizes {
        support: args.support as usize,
        query: args.query as usize,
    };
    let behaviour = match &args.behaviour {
        Behaviour::Dqn { .. } => Behaviour::Dqn {
            settings: serde_json::to_value(dqn_settings(args, &config, sizes)?)
                .context("serializing the DQN settings")?,
        },
        b => b.clone(),
    };
    let (train, test, source) = match &args.tasks_file {
        None => {
            let n = args.train_tasks.unwrap_or(10);
            let m = args.test_tasks.unwrap_or(100);
            let dist = TaskDistribution::new(&config);
            (
                dist.sample_n(n, splitmix64(args.seed ^ SEED_TRAIN_TASKS)),
                dist.sample_n(m, splitmix64(args.seed ^ SEED_TEST_TASKS)),
                "sampled".to_string(),
            )
        }
        Some(path) => {
            let (train, test, cfg) = tasks_from_file(path, &config, args)?;
            if args.config.is_none() {
                config = cfg;
            }
            (train, test, path.display().to_string())
        }
    };
    if train.is_empty() && test.is_empty() {
        bail!(
            "nothing to collect: --train-tasks and --test-tasks are both 0 (each must be ≥ 0, together ≥ 1)"
        );
    }
    let width = 3.max((train.len().max(test.len()).max(1) - 1).to_string().len());
    let entries = |tasks: Vec<Task>, split: &str, salt: u64| -> Vec<TaskEntry> {
        tasks
            .into_iter()
            .enumerate()
            .map(|(k, task)| {
                let name = format!("{split}-{k:0width$}");
                TaskEntry {
                    file: format!("{split}/{name}.mcap"),
                    name,
                    seed: EnvRng::stream(splitmix64(args.seed ^ salt), k as u64).next_u64(),
                    task,
                }
            })
            .collect()
    };
    Ok(CollectPlan {
        format: MANIFEST_FORMAT.into(),
        version: MANIFEST_VERSION,
        seed: args.seed,
        behaviour,
        sizes,
        tasks_source: source,
        train: entries(train, "train", SEED_TRAIN_DATA),
        test: entries(test, "test", SEED_TEST_DATA),
        config,
        crate_version: env!("CARGO_PKG_VERSION").into(),
    })
}

/// Train and test tasks from `--tasks-file`, and the config they come with (a manifest's
/// config, or `config` for a plain list).
fn tasks_from_file(
    path: &Path,
    config: &EnvConfig,
    args: &CollectArgs,
) -> Result<(Vec<Task>, Vec<Task>, EnvConfig)> {
    let text = std::fs::read_to_string(path)
        .with_context(|| format!("--tasks-file {}: cannot read", path.display()))?;
    let is_manifest = serde_json::from_str::<serde_json::Value>(&text)
        .ok()
        .and_then(|v| v.get("format").and_then(|f| f.as_str().map(str::to_owned)))
        .is_some_and(|f| f == MANIFEST_FORMAT);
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
        debug_assert_eq!(m.format, MANIFEST_FORMAT);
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
fn existing_outputs(out: &Path) -> Vec<PathBuf> {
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

fn print_plan(plan: &CollectPlan, out: &Path, jobs: usize) {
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
    println!("  then tasks.json");
}

/// Makes one task's dataset with the plan's behaviour.
fn collect_one(plan: &CollectPlan, e: &TaskEntry, progress: &ProgressBar) -> Result<Dataset> {
    match &plan.behaviour {
        Behaviour::Dqn { .. } => dqn_dataset(plan, e, progress),
        b => Ok(Dataset::collect(
            &e.name,
            &plan.config,
            &e.task,
            b,
            e.seed,
            plan.sizes,
        )?),
    }
}

/// The online DQN settings of the flags: SPEC §3 defaults, `--dqn-episodes`, and kept
/// windows of `--support` + `--query` rows from `--dqn-keep-from`. The per-task seed is
/// filled in per task.
fn dqn_settings(
    args: &CollectArgs,
    config: &EnvConfig,
    sizes: SplitSizes,
) -> Result<OnlineDqnConfig> {
    let episodes = args.dqn_episodes as usize;
    let total = episodes * config.episode_len as usize;
    let keep = sizes.total();
    let from = match args.dqn_keep_from {
        Some(r) => r as usize,
        None => total.saturating_sub(keep + total / 15),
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

/// The paper's online DQN behaviour (SPEC §3): trains per-UAV DQNs online on the task and
/// keeps the configured windows of their experience.
fn dqn_dataset(plan: &CollectPlan, e: &TaskEntry, progress: &ProgressBar) -> Result<Dataset> {
    let Behaviour::Dqn { settings } = &plan.behaviour else {
        unreachable!("dqn_dataset is only called for the dqn behaviour")
    };
    let mut cfg: OnlineDqnConfig =
        serde_json::from_value(settings.clone()).context("the plan's DQN settings")?;
    cfg.seed = e.seed;
    progress.set_style(
        ProgressStyle::with_template("  {spinner} dqn [{bar:20}] {pos}/{len} episodes {msg}")
            .expect("valid template")
            .progress_chars("=> "),
    );
    progress.set_length(cfg.episodes as u64);
    progress.set_position(0);
    let run = train_behaviour(&plan.config, &e.task, &cfg, |r| {
        progress.set_position(r.episode as u64 + 1);
        progress.set_message(format!("{} return {:.0} ε {:.2}", e.name, r.ret, r.epsilon));
    })?;
    let mut meta = DatasetMeta::new(
        &e.name,
        plan.config.clone(),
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
        support: run.support,
        query: run.query,
    })
}

/// Runs `mcqr-cli collect`.
pub fn run(args: CollectArgs) -> Result<()> {
    let plan = plan(&args)?;
    let jobs = args
        .jobs
        .map(|j| j as usize)
        .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()));
    let out = &args.out;
    if args.dry_run {
        print_plan(&plan, out, jobs);
        let existing = existing_outputs(out);
        if !existing.is_empty() && !args.force {
            println!(
                "note: {} already holds {} collection file(s); a real run needs --force",
                out.display(),
                existing.len()
            );
        }
        return Ok(());
    }
    let existing = existing_outputs(out);
    if !existing.is_empty() {
        if !args.force {
            bail!(
                "--out {} already holds a collection ({} file(s), e.g. {}); pass --force to overwrite it",
                out.display(),
                existing.len(),
                existing[0].display()
            );
        }
        for p in &existing {
            std::fs::remove_file(p)
                .with_context(|| format!("--force: removing {}", p.display()))?;
        }
    }
    for split in ["train", "test"] {
        let dir = out.join(split);
        std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
    }

    let started = Instant::now();
    let work: Vec<&TaskEntry> = plan.train.iter().chain(&plan.test).collect();
    let bars = MultiProgress::new();
    let total = bars.add(ProgressBar::new(work.len() as u64));
    total.set_style(
        ProgressStyle::with_template(
            "{prefix} [{bar:30}] {pos}/{len} tasks {elapsed_precise} (eta {eta}) {msg}",
        )
        .expect("valid template")
        .progress_chars("=> "),
    );
    total.set_prefix("collect");
    let next = AtomicUsize::new(0);
    let failed = AtomicBool::new(false);
    let first_error: Mutex<Option<anyhow::Error>> = Mutex::new(None);
    let rows = AtomicUsize::new(0);
    std::thread::scope(|s| {
        for _ in 0..jobs.min(work.len()) {
            s.spawn(|| {
                let task_bar = bars.add(ProgressBar::new_spinner());
                task_bar.enable_steady_tick(std::time::Duration::from_millis(250));
                loop {
                    if failed.load(Ordering::Relaxed) {
                        break;
                    }
                    let k = next.fetch_add(1, Ordering::Relaxed);
                    let Some(e) = work.get(k) else { break };
                    task_bar.set_message(e.name.clone());
                    let result = collect_one(&plan, e, &task_bar)
                        .and_then(|ds| {
                            let path = out.join(&e.file);
                            ds.write(&path)
                                .with_context(|| format!("writing {}", path.display()))?;
                            Ok(ds.support.len() + ds.query.len())
                        })
                        .with_context(|| format!("collecting {}", e.name));
                    match result {
                        Ok(n) => {
                            rows.fetch_add(n, Ordering::Relaxed);
                            total.inc(1);
                        }
                        Err(err) => {
                            failed.store(true, Ordering::Relaxed);
                            first_error
                                .lock()
                                .expect("no panics hold this lock")
                                .get_or_insert(err);
                            break;
                        }
                    }
                }
                task_bar.finish_and_clear();
            });
        }
    });
    if let Some(err) = first_error.into_inner().expect("no panics hold this lock") {
        total.abandon_with_message("failed");
        return Err(err.context(
            "collect failed; tasks.json was not written, so this collection is incomplete",
        ));
    }
    total.finish_and_clear();

    // The manifest last: its presence marks a complete collection.
    let manifest = out.join("tasks.json");
    let tmp = out.join(".tasks.json.tmp");
    let text = serde_json::to_string_pretty(&plan).context("serializing tasks.json")?;
    std::fs::write(&tmp, text + "\n").with_context(|| format!("writing {}", tmp.display()))?;
    std::fs::rename(&tmp, &manifest).with_context(|| format!("writing {}", manifest.display()))?;
    println!(
        "collected {} train + {} test datasets ({} transitions, behaviour {}) into {} in {:.1} s",
        plan.train.len(),
        plan.test.len(),
        rows.load(Ordering::Relaxed),
        plan.behaviour,
        out.display(),
        started.elapsed().as_secs_f64()
    );
    Ok(())
}
