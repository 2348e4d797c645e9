//! The typed spec of a job: what `plan.json` records of each job, resolved, so that a
//! job runs from its spec alone, without rebuilding the plan from its config.

use anyhow::{Context, Result};
use serde::{Deserialize, Serialize};

use crate::collect::Collection;
use crate::job::StageJob;
use crate::meta_test::EvalSeedJob;
use crate::meta_train::MetaTrainJob;
use crate::report::ReportJob;

/// What a job does, with everything it needs. Collections are held once by the plan
/// (their task lists are long); their jobs name them by index.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case")]
pub enum JobSpec {
    /// One task's dataset: entry `entry` of collection `collection`.
    CollectTask {
        /// Index into the plan's collections.
        collection: usize,
        /// Index of the task among the collection's entries (train, then test).
        entry: usize,
    },
    /// A collection's verified manifest, after all its task files.
    CollectManifest {
        /// Index into the plan's collections.
        collection: usize,
    },
    /// One meta-training seed.
    MetaTrain(MetaTrainJob),
    /// One (algorithm, task set, seed) fine-tune + evaluation.
    Eval(EvalSeedJob),
    /// The merged evaluations, Table I, figures and report.
    Report(Box<ReportJob>),
}

/// What a job does, by name (see [`JobSpec`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum JobKind {
    /// One task's dataset.
    CollectTask,
    /// A collection's verified manifest.
    CollectManifest,
    /// One meta-training seed.
    MetaTrain,
    /// One evaluation seed.
    Eval,
    /// The report.
    Report,
}

impl JobKind {
    /// Its name in `plan.json` and `job --list`.
    pub fn name(self) -> &'static str {
        match self {
            JobKind::CollectTask => "collect-task",
            JobKind::CollectManifest => "collect-manifest",
            JobKind::MetaTrain => "meta-train",
            JobKind::Eval => "eval",
            JobKind::Report => "report",
        }
    }
}

impl JobSpec {
    /// Its kind.
    pub fn kind(&self) -> JobKind {
        match self {
            JobSpec::CollectTask { .. } => JobKind::CollectTask,
            JobSpec::CollectManifest { .. } => JobKind::CollectManifest,
            JobSpec::MetaTrain(_) => JobKind::MetaTrain,
            JobSpec::Eval(_) => JobKind::Eval,
            JobSpec::Report(_) => JobKind::Report,
        }
    }

    /// The job it runs, with the plan's `collections`.
    pub fn stage<'a>(&'a self, collections: &'a [Collection]) -> Result<Box<dyn StageJob + 'a>> {
        let coll = |i: usize| {
            collections.get(i).with_context(|| {
                format!(
                    "collection {i} of a job: the plan has {} collections",
                    collections.len()
                )
            })
        };
        Ok(match self {
            JobSpec::CollectTask { collection, entry } => {
                Box::new(coll(*collection)?.task_job(*entry)?)
            }
            JobSpec::CollectManifest { collection } => Box::new(coll(*collection)?.manifest_job()),
            JobSpec::MetaTrain(j) => Box::new(j),
            JobSpec::Eval(j) => Box::new(j),
            JobSpec::Report(j) => Box::new(j.as_ref()),
        })
    }
}
