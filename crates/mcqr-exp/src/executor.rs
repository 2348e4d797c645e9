//! The local executor of a plan: one job by id (`mcqr-cli job`), or every job on a pool
//! of threads in dependency order (`mcqr-cli reproduce`), each through its spec's
//! [`StageJob`]. Nothing here rebuilds the plan.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, Result, bail};
use serde::{Deserialize, Serialize};

use crate::config::ExperimentConfig;
use crate::hooks::Progress;
use crate::io::remove_stale_temps_under;
use crate::io::write_atomic;
use crate::job::{self, JobCtx, MARKER, StageJob};
use crate::pipeline::{Layout, Results};
use crate::plan::{Job, Plan};
use crate::setting::{Advice, Setting};
use crate::spec::JobSpec;
use crate::{refusal, refuse};

/// What running a job did.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Outcome {
    /// It ran, for this many seconds.
    Ran(f64),
    /// Its outputs were already finished and verified.
    Reused,
    /// Its outputs were copied from a record of the same job (`--rows-from`) whose inputs
    /// hash the same as this run's.
    Adopted,
}

impl Outcome {
    /// The line a front end prints for job `id` (the setting records were adopted from said
    /// by `say`).
    pub fn line(&self, id: &str, say: &dyn crate::setting::Voice) -> String {
        match self {
            Outcome::Ran(s) => format!("job {id}: ran {s:.3} s"),
            Outcome::Reused => format!("job {id}: reused (outputs finished and verified)"),
            Outcome::Adopted => format!(
                "job {id}: adopted from {} (its recorded inputs hash the same as this run's)",
                say.setting(Setting::RowsFrom)
            ),
        }
    }

    /// The line executors read: `{"id": …, "outcome": "ran" | "reused", "seconds": …}`.
    pub fn json(&self, id: &str) -> serde_json::Value {
        match self {
            Outcome::Ran(s) => serde_json::json!({"id": id, "outcome": "ran", "seconds": s}),
            Outcome::Reused => serde_json::json!({"id": id, "outcome": "reused", "seconds": 0.0}),
            Outcome::Adopted => {
                serde_json::json!({"id": id, "outcome": "adopted", "seconds": 0.0})
            }
        }
    }
}

/// Runs the jobs of one plan in one directory.
///
/// An evaluation seed's outputs (its rows and its marker, a few hundred kB) are small
/// enough to commit, and its marker's key holds the SHA-256 of every input it read. So a
/// run that cannot finish on one machine can go on elsewhere: [`Executor::rows_to`]
/// copies each finished evaluation seed's outputs into a directory as it finishes, and
/// [`Executor::rows_from`] reuses such a record in another run once that run has
/// recomputed the seed's inputs and their SHA-256 equal the recorded ones; a record of
/// other inputs is named and the seed runs.
pub struct Executor<'a> {
    plan: &'a Plan,
    cx: JobCtx,
    rows_from: Option<PathBuf>,
    rows_to: Option<PathBuf>,
}

/// Whether a job's outputs are carried by `--rows-to` / `--rows-from`: an evaluation seed's.
fn portable(job: &Job) -> bool {
    matches!(job.spec, JobSpec::Eval(_))
}

impl<'a> Executor<'a> {
    /// An executor of `plan` whose relative paths are under `root`.
    pub fn new(plan: &'a Plan, root: &Path) -> Self {
        Self {
            plan,
            cx: JobCtx::new(root),
            rows_from: None,
            rows_to: None,
        }
    }

    /// Reuses the outputs of evaluation seeds recorded under `dir` (laid out as the plan's
    /// directory: a run directory, or a copy of one made by [`Executor::rows_to`]) when
    /// the recorded key equals this run's, inputs included.
    pub fn rows_from(mut self, dir: Option<&Path>) -> Self {
        self.rows_from = dir.map(Path::to_path_buf);
        self
    }

    /// Copies each finished evaluation seed's outputs under `dir` (at their paths in the
    /// plan) as it finishes or is found finished.
    pub fn rows_to(mut self, dir: Option<&Path>) -> Self {
        self.rows_to = dir.map(Path::to_path_buf);
        self
    }

    /// Adopts the record of `job` under `--rows-from` if it is one of this run's inputs:
    /// its key (settings and inputs' SHA-256) is this job's and its outputs are the bytes
    /// it recorded. A record of other inputs or damaged bytes is named on `progress` and
    /// left; the job then runs.
    fn adopt(&self, job: &Job, stage: &dyn StageJob, progress: &dyn Progress) -> Result<bool> {
        let Some(from) = self.rows_from.as_deref().filter(|_| portable(job)) else {
            return Ok(false);
        };
        let Some(marker) = job
            .outputs
            .iter()
            .find(|o| o.file_name() == Some(MARKER.as_ref()))
        else {
            return Ok(false);
        };
        let src = from.join(marker.parent().unwrap_or(Path::new("")));
        if !src.join(MARKER).exists() {
            return Ok(false);
        }
        let key = stage.key(&self.cx)?;
        let skip = |why: String| {
            progress.line(&format!(
                "{}: {} {why}; running the job",
                job.id,
                src.display()
            ));
            Ok(false)
        };
        match job::marker_key(&src) {
            None => return skip(format!("has an unreadable {MARKER}")),
            Some(k) if k != key => {
                return skip(format!("recorded other {}", differing_fields(&k, &key)));
            }
            Some(_) => {}
        }
        if let Some(f) = job::damaged_output(&src, &key) {
            return skip(format!(
                "holds a {f} that differs from its recorded SHA-256"
            ));
        }
        copy_outputs(job, from, self.cx.at(Path::new("")).as_path())?;
        if !stage.is_done(&self.cx)? {
            bail!(
                "job {}: the outputs copied from {} are not a finished job here",
                job.id,
                src.display()
            );
        }
        Ok(true)
    }

    /// Copies the finished outputs of `job` under `--rows-to` (unchanged files are left),
    /// once the directory is this run's ([`claim_records`]).
    fn export(&self, job: &Job) -> Result<()> {
        let Some(to) = self.rows_to.as_deref().filter(|_| portable(job)) else {
            return Ok(());
        };
        claim_records(to, self.plan)?;
        copy_outputs(job, self.cx.at(Path::new("")).as_path(), to)?;
        Ok(())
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
                refuse!(
                    format!("job {id} needs job {d}, which is not finished: "),
                    Advice::RunFirst { id: d.clone() }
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
            self.export(job)?;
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
        if self.adopt(job, stage.as_ref(), progress)? {
            self.export(job)?;
            progress.line(&format!(
                "{}: rows adopted from the records (the recorded inputs hash the same)",
                job.label
            ));
            progress.stage_done(&job.label, true, 0.0);
            return Ok(Outcome::Adopted);
        }
        let t = Instant::now();
        stage
            .run(&self.cx, &job.label, progress)
            .with_context(|| format!("job {}", job.id))?;
        let secs = t.elapsed().as_secs_f64();
        self.export(job)?;
        progress.stage_done(&job.label, false, secs);
        Ok(Outcome::Ran(secs))
    }

    /// An exclusive lock on `job` while it runs (`OUT/.locks/<id>.lock`, released when the
    /// process ends, even by a kill). A second process started on the same job (a
    /// resubmitted Slurm task, a Ray retry beside a dying worker's child) waits for it,
    /// then finds the job finished instead of racing it.
    fn lock(&self, job: &Job) -> Result<std::fs::File> {
        let dir = self.cx.at(&self.plan.layout.out).join(".locks");
        if std::fs::symlink_metadata(&dir).is_ok_and(|m| !m.is_dir()) {
            bail!(
                "{}: exists and is not a directory; it holds the plan's job locks, and nothing else is kept there: remove it (no job of this plan may be running) and run the job again",
                dir.display()
            );
        }
        std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
        let path = dir.join(format!("{}.lock", job.id.replace('/', "__")));
        let file = uav_env::textfile::open_lock(&path, "job lock file")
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

/// The file that names the run whose records a `--rows-to` directory holds.
pub const RECORDS_FILE: &str = "records.json";

/// What [`RECORDS_FILE`] says.
#[derive(Debug, Serialize, Deserialize)]
struct RecordsOf {
    format: String,
    config: String,
    config_sha256: String,
}

const RECORDS_FORMAT: &str = "mcqr-records";

/// Makes `dir` the `--rows-to` directory of `plan`'s run, or checks it already is: a new or
/// empty directory gets [`RECORDS_FILE`] naming the run (its config and the config's
/// SHA-256); a directory naming this run is used; one naming another run, or holding files
/// without naming a run, is refused with nothing written (its records are another run's).
fn claim_records(dir: &Path, plan: &Plan) -> Result<()> {
    let path = dir.join(RECORDS_FILE);
    let ours = RecordsOf {
        format: RECORDS_FORMAT.into(),
        config: plan.config.name.clone(),
        config_sha256: plan.config_sha256.clone(),
    };
    if path.exists() {
        let text = uav_env::textfile::read_bounded(&path, "records file", 1 << 20)
            .map_err(|e| refusal!(Setting::RowsTo, format!(" {}", dir.display())).caused_by(e))?;
        let theirs: RecordsOf = serde_json::from_str(&text).map_err(|e| {
            refusal!(
                Setting::RowsTo,
                format!(" {}: {RECORDS_FILE} is not a records file", dir.display())
            )
            .caused_by(e)
        })?;
        if theirs.format != RECORDS_FORMAT || theirs.config_sha256 != ours.config_sha256 {
            refuse!(
                Setting::RowsTo,
                format!(
                    " {}: holds the records of another run (`{}`, config SHA-256 {}; this run is `{}`, {}); choose another directory",
                    dir.display(),
                    theirs.config,
                    theirs.config_sha256,
                    ours.config,
                    ours.config_sha256
                )
            );
        }
        return Ok(());
    }
    // Hidden files aside: another process of this run may be writing the records file.
    if let Ok(entries) = std::fs::read_dir(dir)
        && let Some(e) = entries
            .flatten()
            .find(|e| !e.file_name().to_string_lossy().starts_with('.'))
    {
        refuse!(
            Setting::RowsTo,
            format!(
                " {}: not empty ({} and maybe more) and names no run ({RECORDS_FILE}): records of another run are not written over; choose a new or empty directory",
                dir.display(),
                e.file_name().to_string_lossy()
            )
        );
    }
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    let text = serde_json::to_string_pretty(&ours).context("serializing the records file")?;
    write_atomic(&path, (text + "\n").as_bytes())
}

/// Copies the outputs of `job` from under `from` to under `to`, the marker last (a copy
/// cut short is not taken for a finished job); a file already holding the bytes is left.
fn copy_outputs(job: &Job, from: &Path, to: &Path) -> Result<()> {
    use crate::io::MAX_OUTPUT_BYTES;
    let mut outputs: Vec<&PathBuf> = job.outputs.iter().collect();
    outputs.sort_by_key(|o| o.file_name() == Some(MARKER.as_ref()));
    for o in outputs {
        let (from_file, to_file) = (from.join(o), to.join(o));
        let bytes = crate::io::read_bytes(&from_file, "recorded job output", MAX_OUTPUT_BYTES)
            .with_context(|| format!("reading {}", from_file.display()))?;
        let same = crate::io::read_bytes(&to_file, "job output", MAX_OUTPUT_BYTES);
        if same.is_ok_and(|b| b == bytes) {
            continue;
        }
        if let Some(dir) = to_file.parent() {
            std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
        }
        write_atomic(&to_file, &bytes)?;
    }
    Ok(())
}

/// The top-level fields in which two keys differ, named for a reader: `init` is the
/// checkpoint a job starts from, `data` its collection's manifest.
fn differing_fields(a: &serde_json::Value, b: &serde_json::Value) -> String {
    let (Some(a), Some(b)) = (a.as_object(), b.as_object()) else {
        return "settings".into();
    };
    let mut names: Vec<&str> = a.keys().chain(b.keys()).map(String::as_str).collect();
    names.sort_unstable();
    names.dedup();
    let differ: Vec<&str> = names
        .into_iter()
        .filter(|n| a.get(*n) != b.get(*n))
        .map(|n| match n {
            "init" => "initial checkpoint (its SHA-256)",
            "data" => "data (its manifest's SHA-256)",
            "eval" => "evaluation settings",
            other => other,
        })
        .collect();
    if differ.is_empty() {
        "settings".into()
    } else {
        differ.join(", ")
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
    run_locally_carrying(plan, root, threads, &Carry::default(), progress)
}

/// Where evaluation seeds' records come from and go ([`Executor::rows_from`],
/// [`Executor::rows_to`]).
#[derive(Debug, Clone, Default)]
pub struct Carry {
    /// Records to reuse when their inputs hash the same as this run's.
    pub from: Option<PathBuf>,
    /// Where each finished seed's record is copied.
    pub to: Option<PathBuf>,
}

impl Carry {
    /// The carry of records from `from` (which must be a directory) to `to` (a directory, or
    /// nothing yet).
    pub fn checked(from: Option<PathBuf>, to: Option<PathBuf>) -> Result<Carry> {
        if let Some(d) = &from
            && !d.is_dir()
        {
            refuse!(
                Setting::RowsFrom,
                format!(" {}: not a directory", d.display())
            );
        }
        if let Some(d) = &to
            && d.exists()
            && !d.is_dir()
        {
            refuse!(
                Setting::RowsTo,
                format!(" {}: exists and is not a directory", d.display())
            );
        }
        Ok(Carry { from, to })
    }
}

/// [`run_locally`] with evaluation records carried in and out as `carry` says.
pub fn run_locally_carrying(
    plan: &Plan,
    root: &Path,
    threads: usize,
    carry: &Carry,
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
    let exec = Executor::new(plan, root)
        .rows_from(carry.from.as_deref())
        .rows_to(carry.to.as_deref());
    crate::plan::register_analysis(&out, plan)?;
    plan.write(&out)?;
    progress.stages(plan.jobs.len());
    progress.line(&format!(
        "reproduce `{}` ({} train / {} test tasks, {}+{} transitions of `{}`, {} meta-epochs ({}, {}), loss convention {}, α {}, {} fine-tune epochs, {} episodes, {} seed(s)) into {}: {} jobs",
        c.name, c.data.train_tasks, c.data.test_tasks, c.data.support, c.data.query, c.data.behaviour,
        c.meta.epochs, c.meta.mode, c.meta.budget, c.learner.loss.convention, c.learner.loss.cql_weight,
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
