//! What a collection is asked for (tasks, behaviour, sizes, window) and the plan it
//! resolves to.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use cqr_learn::OnlineDqnConfig;
use serde::{Deserialize, Serialize};
use uav_env::{Behaviour, EnvConfig, Manifest, ManifestEntry, SplitSizes, Task, TaskList};

use crate::setting::Setting;
use crate::{refusal, refuse};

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

crate::finetune::by_name!(DataWindow: "data window");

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
    pub threads: usize,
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
            threads: crate::parallel::default_jobs(),
        }
    }
}

/// The plan of a collection is its manifest before any file is written ([`Manifest::plan`]:
/// names, files and per-task seeds); [`collect`](super::collect) records each file's SHA-256 and size in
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
    crate::parallel::checked_threads(args.threads)?;
    args.behaviour
        .validate()
        .map_err(|e| refusal!(Setting::Behaviour).caused_by(e))?;
    if let Some(p) = args.collection_penalty
        && !(p.is_finite() && p >= 0.0)
    {
        refuse!(
            Setting::CollectionPenalty,
            format!(
                " {p}: must be a finite number ≥ 0 (the env's is {})",
                config.penalty
            )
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
    let mut file_sha256 = None;
    let (train, test, source) = match &args.tasks {
        TaskSource::Sampled => {
            let n = args.train_tasks.unwrap_or(10);
            let m = args.test_tasks.unwrap_or(100);
            check_task_count(Setting::TrainTasks, n)?;
            check_task_count(Setting::TestTasks, m)?;
            let (train, test) = Manifest::sample_tasks(&config, n, m, args.seed);
            (train, test, "sampled".to_string())
        }
        TaskSource::File(path) => {
            let t = tasks_from_file(path, &config, args)?;
            if args.config.is_none() {
                config = t.config;
            }
            file_sha256 = Some(t.sha256);
            (t.train, t.test, path.display().to_string())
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
        refuse!(
            "nothing to collect: ",
            Setting::TrainTasks,
            " and ",
            Setting::TestTasks,
            " are both 0 (each must be ≥ 0, together ≥ 1)"
        );
    }
    if let Some(p) = args.collection_penalty {
        // The rewards are computed under it: they must be finite too.
        let mut c = config.clone();
        c.penalty = p;
        c.validate()
            .map_err(|e| refusal!(Setting::CollectionPenalty, format!(" {p}: {e}")))?;
    }
    let mut m = Manifest::plan(args.seed, behaviour, sizes, source, config, train, test);
    m.collection_penalty = args.collection_penalty;
    m.tasks_file_sha256 = file_sha256;
    // What reading the manifest back will check, checked before anything is collected.
    if let Some(problem) = m.tasks_source_problem() {
        anyhow::bail!("the collection's tasks: {problem}");
    }
    Ok(m)
}

/// Largest number of tasks of one split a collection may have (checked before anything
/// is allocated).
pub const MAX_TASKS: usize = 100_000;

pub(crate) fn check_task_count(setting: Setting, n: usize) -> Result<()> {
    if n > MAX_TASKS {
        refuse!(setting, format!(" {n}: must be in 0..={MAX_TASKS}"));
    }
    Ok(())
}

/// The tasks `--tasks-file` gives.
pub(crate) struct FileTasks {
    pub train: Vec<Task>,
    pub test: Vec<Task>,
    /// The config they fit: a manifest's (unless a config is given), or the given one.
    pub config: EnvConfig,
    /// SHA-256 of the file's bytes, recorded as the manifest's `tasks_file_sha256`.
    pub sha256: String,
}

/// The train and test tasks of a tasks file: a tasks list or an earlier collection's
/// manifest (not a generic collection's).
pub(crate) fn tasks_from_file(
    path: &Path,
    config: &EnvConfig,
    args: &CollectSettings,
) -> Result<FileTasks> {
    let text =
        uav_env::textfile::read_bounded(path, "tasks file", uav_env::textfile::MAX_TEXT_BYTES)
            .map_err(|e| {
                refusal!(
                    Setting::TasksFile,
                    format!(" {}: cannot read", path.display())
                )
                .caused_by(e)
            })?;
    let sha256 = uav_env::manifest::sha256_hex(text.as_bytes());
    let parsed = serde_json::from_str::<serde_json::Value>(&text).ok();
    let is_manifest = parsed
        .as_ref()
        .and_then(|v| v.get("format").and_then(|f| f.as_str().map(str::to_owned)))
        .is_some_and(|f| f == uav_env::manifest::MANIFEST_FORMAT);
    if let Some(v) = &parsed
        && v.get("origin").and_then(|o| o.as_str()) == Some(uav_env::dataset::ORIGIN_GENERIC)
    {
        refuse!(
            Setting::TasksFile,
            format!(
                " {}: the manifest of a generic collection (env `{}`); collect works on the UAV network only (its tasks are UAV tasks)",
                path.display(),
                v.get("env").and_then(|e| e.as_str()).unwrap_or("?")
            )
        );
    }
    let (train, test, config) = if is_manifest {
        tasks_of_manifest(path, &text, config, args)?
    } else {
        tasks_of_list(path, &text, config, args)?
    };
    Ok(FileTasks {
        train,
        test,
        config,
        sha256,
    })
}

/// The first `--train-tasks`/`--test-tasks` of an earlier collection's manifest, and its
/// config unless one is given.
fn tasks_of_manifest(
    path: &Path,
    text: &str,
    config: &EnvConfig,
    args: &CollectSettings,
) -> Result<(Vec<Task>, Vec<Task>, EnvConfig)> {
    let m: ManifestTasks = serde_json::from_str(text).map_err(|e| {
        refusal!(
            Setting::TasksFile,
            format!(" {}: bad tasks.json manifest", path.display())
        )
        .caused_by(e)
    })?;
    let cfg = if args.config.is_some() {
        config.clone()
    } else {
        m.config
    };
    for (k, e) in m.train.iter().chain(&m.test).enumerate() {
        e.task.validate(&cfg).map_err(|err| {
            refusal!(
                Setting::TasksFile,
                format!(" {}: task {k} ({})", path.display(), e.name)
            )
            .caused_by(err)
        })?;
    }
    let take = |mut v: Vec<Task>, n: Option<usize>, what: &str, setting: Setting| {
        if let Some(n) = n {
            if n > v.len() {
                refuse!(
                    setting,
                    format!(" {n}: "),
                    Setting::TasksFile,
                    format!(" {} holds only {} {what} tasks", path.display(), v.len())
                );
            }
            v.truncate(n);
        }
        Ok::<_, anyhow::Error>(v)
    };
    let train = take(
        m.train.into_iter().map(|e| e.task).collect(),
        args.train_tasks,
        "train",
        Setting::TrainTasks,
    )?;
    let test = take(
        m.test.into_iter().map(|e| e.task).collect(),
        args.test_tasks,
        "test",
        Setting::TestTasks,
    )?;
    Ok((train, test, cfg))
}

/// A tasks list's first `--train-tasks` (default: up to 10) as train tasks and the next
/// `--test-tasks` (default: the rest) as test tasks.
fn tasks_of_list(
    path: &Path,
    text: &str,
    config: &EnvConfig,
    args: &CollectSettings,
) -> Result<(Vec<Task>, Vec<Task>, EnvConfig)> {
    let all = TaskList::from_text(text, path, config)
        .map_err(|e| refusal!(Setting::TasksFile, format!(" {}", path.display())).caused_by(e))?;
    let n = args.train_tasks.unwrap_or(all.len().min(10));
    let m = args.test_tasks.unwrap_or(all.len().saturating_sub(n));
    if n + m > all.len() {
        refuse!(
            Setting::TrainTasks,
            format!(" {n} + "),
            Setting::TestTasks,
            format!(" {m} = {} tasks, but ", n + m),
            Setting::TasksFile,
            format!(" {} holds {}", path.display(), all.len())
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

/// The online DQN settings of the flags: design §3 defaults, `--dqn-episodes`, and kept
/// windows of `--support` + `--query` rows from `--dqn-keep-from`. The per-task seed is
/// filled in per task.
pub(crate) fn dqn_settings(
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
        refuse!(
            Setting::DqnKeepFrom,
            format!(" {from} + "),
            Setting::Support,
            format!(" {} + ", sizes.support),
            Setting::Query,
            format!(" {} = {} rows, but ", sizes.query, from + keep),
            Setting::DqnEpisodes,
            format!(
                " {episodes} × episode_len {} records only {total}",
                config.episode_len
            )
        );
    }
    let cfg = OnlineDqnConfig {
        episodes,
        support: from..from + sizes.support,
        query: from + sizes.support..from + keep,
        ..OnlineDqnConfig::default()
    };
    cfg.validate(config.episode_len as usize)
        .map_err(|e| refusal!(Setting::Behaviour, " dqn settings").caused_by(e))?;
    Ok(cfg)
}
