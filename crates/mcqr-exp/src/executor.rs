//! The local executor of a plan: one job by id (`mcqr-cli job`), or every job on a pool
//! of threads in dependency order (`mcqr-cli reproduce`), each through its spec's
//! [`StageJob`]. Nothing here rebuilds the plan.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, Result, bail};

use crate::config::ExperimentConfig;
use crate::hooks::Progress;
use crate::io::remove_stale_temps_under;
use crate::job::{JobCtx, StageJob};
use crate::pipeline::{Layout, Results};
use crate::plan::{Job, Plan};
use crate::spec::JobSpec;

/// What running a job did.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Outcome {
    /// It ran, for this many seconds.
    Ran(f64),
    /// Its outputs were already finished and verified.
    Reused,
}

impl Outcome {
    /// The line executors read: `{"id": …, "outcome": "ran" | "reused", "seconds": …}`.
    pub fn json(&self, id: &str) -> serde_json::Value {
        match self {
            Outcome::Ran(s) => serde_json::json!({"id": id, "outcome": "ran", "seconds": s}),
            Outcome::Reused => serde_json::json!({"id": id, "outcome": "reused", "seconds": 0.0}),
        }
    }
}

/// Runs the jobs of one plan in one directory.
pub struct Executor<'a> {
    plan: &'a Plan,
    cx: JobCtx,
}

impl<'a> Executor<'a> {
    /// An executor of `plan` whose relative paths are under `root`.
    pub fn new(plan: &'a Plan, root: &Path) -> Self {
        Self {
            plan,
            cx: JobCtx::new(root),
        }
    }

    fn stage(&self, i: usize) -> Result<Box<dyn StageJob + 'a>> {
        self.plan.jobs[i].spec.stage(&self.plan.collections)
    }

    fn index(&self, id: &str) -> Result<usize> {
        let job = self.plan.job(id)?;
        Ok(self
            .plan
            .jobs
            .iter()
            .position(|j| j.id == job.id)
            .expect("the job is in the plan"))
    }

    /// Runs job `id` after checking that its dependencies are finished (an unfinished
    /// one is an error naming it); skips it when it is finished already.
    pub fn run_job(&self, id: &str, progress: &dyn Progress) -> Result<Outcome> {
        let i = self.index(id)?;
        for d in &self.plan.jobs[i].deps {
            if !self.stage(self.index(d)?)?.is_done(&self.cx)? {
                bail!(
                    "job {id} needs job {d}, which is not finished: run `mcqr-cli job --id {d}` first (or the jobs of the earlier waves, `mcqr-cli plan --print-waves`)"
                );
            }
        }
        self.run_index(i, progress)
    }

    /// Temporary files an earlier, killed attempt at `job` left beside its outputs (and in
    /// a collection's `profile/`), whether or not that attempt finished the job's outputs;
    /// only those of dead processes are removed.
    fn remove_dead_temps(&self, job: &Job) -> Result<()> {
        for o in &job.outputs {
            if let Some(dir) = self.cx.at(o).parent() {
                remove_stale_temps_under(dir)?;
                if let Some(up) = dir.parent() {
                    crate::io::remove_stale_temps(up.join("profile"))?;
                }
            }
        }
        Ok(())
    }

    /// Job `i` unless finished, reported to `progress`.
    fn run_index(&self, i: usize, progress: &dyn Progress) -> Result<Outcome> {
        let job = &self.plan.jobs[i];
        let stage = self.stage(i)?;
        let reused = || -> Result<Outcome> {
            self.remove_dead_temps(job)?;
            progress.stage_done(&job.label, true, 0.0);
            Ok(Outcome::Reused)
        };
        if stage.is_done(&self.cx)? {
            return reused();
        }
        let _lock = self.lock(job)?;
        // Another process may have finished it while this one waited for the lock.
        if stage.is_done(&self.cx)? {
            return reused();
        }
        self.remove_dead_temps(job)?;
        let t = Instant::now();
        stage
            .run(&self.cx, &job.label, progress)
            .with_context(|| format!("job {}", job.id))?;
        let secs = t.elapsed().as_secs_f64();
        progress.stage_done(&job.label, false, secs);
        Ok(Outcome::Ran(secs))
    }

    /// An exclusive lock on `job` while it runs (`OUT/.locks/<id>.lock`, released when the
    /// process ends, even by a kill). A second process started on the same job (a
    /// resubmitted Slurm task, a Ray retry beside a dying worker's child) waits for it,
    /// then finds the job finished instead of racing it.
    fn lock(&self, job: &Job) -> Result<std::fs::File> {
        let dir = self.cx.at(&self.plan.layout.out).join(".locks");
        std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
        let path = dir.join(format!("{}.lock", job.id.replace('/', "__")));
        let file = std::fs::OpenOptions::new()
            .create(true)
            .truncate(false)
            .write(true)
            .open(&path)
            .with_context(|| format!("opening {}", path.display()))?;
        file.lock()
            .with_context(|| format!("locking {}", path.display()))?;
        Ok(file)
    }

    /// Every job on `threads` threads, each job once its dependencies are done, the ready
    /// job of highest priority (the longest chain of estimated costs ahead of it) first.
    /// Finished jobs are skipped; the first error stops the hand-out of new jobs and is
    /// returned.
    pub fn run_all(&self, threads: usize, progress: &dyn Progress) -> Result<()> {
        let deps = self.plan.dep_indices();
        let priority: Vec<f64> = self.plan.jobs.iter().map(|j| j.priority_s).collect();
        crate::parallel::parallel_dag(&deps, &priority, threads, |i| {
            self.run_index(i, progress).map(|_| ())
        })
    }

    /// The results of the finished evaluations (what the report shows), without writing.
    pub fn results(&self) -> Result<Results> {
        match self.plan.jobs.last().map(|j| &j.spec) {
            Some(JobSpec::Report(r)) => r.results(&self.cx, false),
            _ => bail!("the plan does not end with its report"),
        }
    }
}

/// Runs the reproduction of `c` into `out` on `threads` threads and writes its table,
/// figures and report: the plan of `c` ([`Plan::build`], paths relative to `out`) run by
/// [`run_locally`]. `extra` are further Table I rows (e.g. Python baselines scored on the
/// same episodes), shown after ours.
pub fn reproduce(
    c: &ExperimentConfig,
    out: &Path,
    threads: usize,
    extra: &[PathBuf],
    progress: &dyn Progress,
) -> Result<Results> {
    let plan = Plan::build(c, &Layout::single(Path::new("")), extra)?;
    run_locally(&plan, out, threads, progress)
}

/// [`reproduce`] with the stages where `layout` says (paths as given, relative to the
/// working directory).
pub fn reproduce_in(
    c: &ExperimentConfig,
    layout: &Layout,
    threads: usize,
    extra: &[PathBuf],
    progress: &dyn Progress,
) -> Result<Results> {
    let plan = Plan::build(c, layout, extra)?;
    run_locally(&plan, Path::new(""), threads, progress)
}

/// Every job of `plan` (paths under `root`) on `threads` threads in dependency order,
/// finished jobs skipped, then the results. It first removes the temporary files killed
/// writers left in the plan's directories and writes `plan.json` into the output
/// directory, so the same plan can be continued job by job.
pub fn run_locally(
    plan: &Plan,
    root: &Path,
    threads: usize,
    progress: &dyn Progress,
) -> Result<Results> {
    let started = Instant::now();
    let c = &plan.config;
    let l = &plan.layout;
    let out = root.join(&l.out);
    std::fs::create_dir_all(&out).with_context(|| format!("creating {}", out.display()))?;
    // What a killed reproduction left half-written (the stages' own files are written
    // atomically, so only temporary files can be left over).
    for dir in [&l.out, &l.data, &l.lambda_data, &l.runs] {
        remove_stale_temps_under(&root.join(dir))?;
    }
    let exec = Executor::new(plan, root);
    plan.write(&out)?;
    progress.stages(plan.jobs.len());
    progress.line(&format!(
        "reproduce `{}` ({} train / {} test tasks, {}+{} transitions of `{}`, {} meta-epochs ({}, {}), loss convention {}, α {}, {} fine-tune epochs, {} episodes, {} seed(s)) into {}: {} jobs",
        c.name, c.data.train_tasks, c.data.test_tasks, c.data.support, c.data.query, c.data.behaviour,
        c.meta.epochs, c.meta.mode, c.meta.budget, c.learner.convention, c.learner.alpha,
        c.meta_test.curve_epochs, c.meta_test.episodes, c.meta_test.seeds, out.display(), plan.jobs.len()
    ));
    exec.run_all(threads, progress)?;
    let mut res = exec.results()?;
    res.wall_s = started.elapsed().as_secs_f64();
    Ok(res)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::hooks::Quiet;

    /// The executor runs each job from its spec: a plan whose config no longer builds any
    /// plan (0 train tasks is refused by `ExperimentConfig::validate`) still runs, job by
    /// job, and gives the outputs of the plan it was built as.
    #[test]
    fn jobs_run_from_their_specs_without_rebuilding_the_plan() {
        let c = ExperimentConfig::preset("tiny").unwrap();
        let layout = Layout::single(Path::new(""));
        let mut plan = Plan::build(&c, &layout, &[]).unwrap();
        plan.config.data.train_tasks = 0;
        assert!(Plan::build(&plan.config, &layout, &[]).is_err());
        let dir = tempfile::tempdir().unwrap();
        let exec = Executor::new(&plan, dir.path());
        for id in ["collect/train-000", "collect/train-001", "collect/test-000"] {
            assert!(matches!(exec.run_job(id, &Quiet).unwrap(), Outcome::Ran(_)));
        }
        let e = exec.run_job("collect/manifest", &Quiet).unwrap_err();
        assert!(
            format!("{e:#}").contains("needs job collect/test-001, which is not finished"),
            "{e:#}"
        );
        exec.run_job("collect/test-001", &Quiet).unwrap();
        exec.run_job("collect/manifest", &Quiet).unwrap();
        assert!(dir.path().join("data/tasks.json").is_file());
        assert_eq!(
            exec.run_job("collect/train-000", &Quiet).unwrap(),
            Outcome::Reused
        );
        assert_eq!(
            Outcome::Ran(1.5).json("x"),
            serde_json::json!({"id": "x", "outcome": "ran", "seconds": 1.5})
        );
    }
}
