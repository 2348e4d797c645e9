//! A plan's collections and their jobs: one per task's dataset, one for the manifest.

use std::path::PathBuf;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::Instant;

use anyhow::{Result, bail};
use serde::{Deserialize, Serialize};
use uav_env::{Behaviour, Manifest};

use super::run::{collect_task, finish_manifest, finished_file};
use super::settings::{CollectPlan, TaskEntry};
use crate::hooks::Progress;
use crate::job::{JobCtx, MARKER, StageJob, finished, write_marker};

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
