//! Collecting the datasets of a plan: each task by its behaviour, then the manifest.

use std::path::Path;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::Instant;

use anyhow::{Context, Result, bail};
use cqr_learn::{OnlineDqnConfig, record_behaviour};
use uav_env::{Behaviour, Dataset, DatasetMeta, EnvConfig};

use super::memory::check_memory;
use super::settings::{CollectPlan, TaskEntry, existing_collection};
use crate::cost::{Cost, write_profile};
use crate::hooks::Progress;
use crate::parallel::parallel_try_map;
use crate::setting::Setting;
use crate::{refusal, refuse};

/// The env config the rewards of a collection are computed under: the plan's, with the
/// collection-time penalty when one is set.
pub(crate) fn collection_config(plan: &CollectPlan) -> EnvConfig {
    let mut c = plan.config.clone();
    if let Some(p) = plan.collection_penalty {
        c.penalty = p;
    }
    c
}

/// Makes one task's dataset with the plan's behaviour. Its metadata holds the evaluation
/// env config and, when set, the collection-time penalty its rewards were computed with.
pub(crate) fn collect_one(
    plan: &CollectPlan,
    e: &TaskEntry,
    on_episode: &dyn Fn(usize),
) -> Result<Dataset> {
    let cfg = collection_config(plan);
    let mut ds = match &plan.behaviour {
        Behaviour::Dqn { .. } => dqn_dataset(plan, &cfg, e, on_episode)?,
        b => Dataset::collect(&e.name, &cfg, &e.task, b, e.seed, plan.sizes)?,
    };
    if let Some(u) = ds.meta.uav_mut() {
        u.config = plan.config.clone();
        u.collection_penalty = plan.collection_penalty;
    }
    Ok(ds)
}

/// The paper's online DQN behaviour (design §3): trains per-UAV DQNs online on the task and
/// keeps the configured windows of their experience.
pub(crate) fn dqn_dataset(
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

impl CollectSummary {
    /// The line a front end prints when a collection into `out` finished.
    pub fn line(&self, out: &Path) -> String {
        format!(
            "collected {} train + {} test datasets ({} of them now, {} transitions, behaviour {}) into {} in {:.1} s",
            self.plan.train.len(),
            self.plan.test.len(),
            self.collected,
            self.rows,
            self.plan.behaviour,
            out.display(),
            self.seconds
        )
    }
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

impl Existing {
    /// What the front end's `resume` and `force` ask for (at most one of them is given).
    pub fn of(resume: bool, force: bool) -> Existing {
        match (resume, force) {
            (true, _) => Existing::Resume,
            (false, true) => Existing::Replace,
            (false, false) => Existing::Refuse,
        }
    }
}

/// Whether the dataset file of `e` is finished and belongs to this plan: it reads back,
/// and its name, task, seed, env config, behaviour, split sizes and collection penalty are
/// the plan's. (Task files are written atomically, so a file that exists is complete.)
pub fn finished_file(plan: &CollectPlan, out: &Path, e: &TaskEntry) -> bool {
    let Ok(ds) = Dataset::read(out.join(&e.file)) else {
        return false;
    };
    let Some(m) = ds.meta.uav() else {
        return false;
    };
    ds.meta.name == e.name
        && m.task == e.task
        && ds.meta.seed == e.seed
        && m.config == plan.config
        && m.behaviour.same_settings(&plan.behaviour)
        && m.collection_penalty == plan.collection_penalty
        && ds.support.len() == plan.sizes.support
        && ds.query.len() == plan.sizes.query
}

/// An exclusive lock on a collection directory, held while a collection writes into it
/// (the one the Python writers take too).
pub(crate) fn lock_dir(out: &Path) -> Result<uav_env::lock::CollectLock> {
    Ok(uav_env::lock::CollectLock::acquire(
        out,
        "collection directory",
    )?)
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
        Existing::Refuse if !found.is_empty() => refuse!(
            Setting::Out,
            format!(
                " {} already holds a collection ({} file(s), e.g. {}); pass ",
                out.display(),
                found.len(),
                found[0].display()
            ),
            Setting::Force,
            " to overwrite it or ",
            Setting::Resume,
            " to complete it"
        ),
        Existing::Replace => {
            for p in &found {
                std::fs::remove_file(p).map_err(|e| {
                    refusal!(Setting::Force, format!(": removing {}", p.display())).caused_by(e)
                })?;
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
