//! How a plan is built from a config, loaded and checked, installed in its directory, and
//! listed: every method of [`Plan`] but its fields' types (`graph.rs`) and its cost model
//! (`estimate.rs`).

use std::collections::{HashMap, HashSet};
use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};

use crate::collect::Collection;
use crate::config::ExperimentConfig;
use crate::io::write_atomic;
use crate::pipeline::{Layout, job_specs};
use crate::setting::{Advice, Setting};
use crate::{refusal, refuse};

use super::estimate;
use super::graph::{Job, PLAN_FORMAT, PLAN_VERSION, Plan};
use crate::job::PLAN_FILE;
use crate::spec::{JobKind, JobSpec};

/// Writes the analysis plan `plan` registers into `dir/analysis.toml` before any stage runs:
/// nothing to do when the file already holds those bytes; a file holding another plan is
/// refused (its run registered that one: re-judge with `mcqr-cli report --analysis`, or
/// choose another `--out`), naming both SHA-256.
pub fn register_analysis(dir: &Path, plan: &Plan) -> Result<()> {
    let path = dir.join(crate::report::analysis::FILE);
    if path.exists() {
        let old = uav_env::textfile::read_bytes_bounded(
            &path,
            "analysis plan",
            uav_env::textfile::MAX_TEXT_BYTES,
        )?;
        if old == plan.analysis.as_bytes() {
            return Ok(());
        }
        refuse!(
            format!(
                "{}: registers another analysis plan (SHA-256 {}) than this run's (SHA-256 {}): a run's plan is fixed before its results; ",
                path.display(),
                crate::report::analysis::sha256_hex(&old),
                plan.analysis_sha256
            ),
            Advice::Rejudge,
            ", or choose another ",
            Setting::Out
        );
    }
    write_atomic(&path, plan.analysis.as_bytes())
}

/// SHA-256 of the JSON of a plan's collections and jobs.
fn jobs_sha256(collections: &[Collection], jobs: &[Job]) -> Result<String> {
    let text = serde_json::to_string(&(collections, jobs)).context("serializing the jobs")?;
    Ok(uav_env::manifest::sha256_hex(text.as_bytes()))
}

impl Plan {
    /// The plan of a reproduction of `c` laid out by `layout` (paths as given: relative
    /// ones are relative to the directory the plan runs in), with `extra` Table I rows
    /// files (made absolute). Costs come from [`estimate`].
    pub fn build(c: &ExperimentConfig, layout: &Layout, extra: &[PathBuf]) -> Result<Plan> {
        let extra_rows = extra
            .iter()
            .map(|p| {
                std::path::absolute(p).map_err(|e| {
                    refusal!(Setting::ExtraRows, format!(" {}", p.display()))
                        .caused_by(e)
                        .into()
                })
            })
            .collect::<Result<Vec<_>>>()?;
        let (collections, drafts) = job_specs(c, layout, &extra_rows)?;
        let env = collections[0].plan.config.clone();
        let mut jobs = Vec::with_capacity(drafts.len());
        for d in drafts {
            let outputs = d.spec.stage(&collections)?.outputs();
            jobs.push(Job {
                cost_s: estimate::cost(c, &env, &collections, &d.spec),
                priority_s: 0.0,
                id: d.id,
                label: d.label,
                inputs: d.inputs,
                outputs,
                deps: d.deps,
                num_cpus: 1,
                spec: d.spec,
            });
        }
        let levels = bottom_levels(&jobs)?;
        for (j, level) in jobs.iter_mut().zip(levels) {
            j.priority_s = level;
        }
        let jobs_sha256 = jobs_sha256(&collections, &jobs)?;
        let analysis = crate::report::analysis::AnalysisPlan::default().to_toml();
        Ok(Plan {
            analysis_sha256: crate::report::analysis::sha256_hex(analysis.as_bytes()),
            analysis,
            format: PLAN_FORMAT.into(),
            version: PLAN_VERSION,
            crate_version: env!("CARGO_PKG_VERSION").into(),
            config_sha256: uav_env::manifest::sha256_hex(c.to_toml().as_bytes()),
            config: c.clone(),
            extra_rows,
            layout: layout.clone(),
            collections,
            jobs,
            jobs_sha256,
        })
    }

    /// The same plan registering the analysis plan `analysis` instead of the default.
    pub fn with_analysis(mut self, analysis: &crate::report::analysis::AnalysisPlan) -> Plan {
        self.analysis = analysis.to_toml();
        self.analysis_sha256 = crate::report::analysis::sha256_hex(self.analysis.as_bytes());
        self
    }

    /// The same plan registering the analysis plan of the file `path` (when given) instead
    /// of the default.
    pub fn with_analysis_file(self, path: Option<&Path>) -> Result<Plan> {
        let Some(path) = path else {
            return Ok(self);
        };
        let named = |e: anyhow::Error| {
            refusal!(Setting::Analysis, format!(" {}", path.display())).caused_by(e)
        };
        let text = uav_env::textfile::read_bounded(
            path,
            "analysis plan",
            uav_env::textfile::MAX_TEXT_BYTES,
        )
        .map_err(|e| named(e.into()))?;
        let a = crate::report::analysis::AnalysisPlan::from_toml(&text).map_err(named)?;
        Ok(self.with_analysis(&a))
    }

    /// Writes the plan into `dir` as its run: `config.toml` of `config`, the registered
    /// `analysis.toml` and `plan.json`. A `plan.json` there of another config, or one this
    /// binary does not accept, is replaced only with `force`.
    pub fn install(&self, dir: &Path, config: &ExperimentConfig, force: bool) -> Result<()> {
        let path = dir.join(PLAN_FILE);
        if !force && path.exists() {
            match Plan::load(&path) {
                Ok(old) if old == *self => {}
                Ok(old) => refuse!(
                    Setting::Out,
                    format!(
                        " {}: holds the plan of another config (config SHA-256 {}, `{}`; this one {}, `{}`); choose another ",
                        dir.display(),
                        old.config_sha256,
                        old.config.name,
                        self.config_sha256,
                        self.config.name
                    ),
                    Setting::Out,
                    ", or pass ",
                    Setting::Force,
                    " to replace it"
                ),
                Err(e) => {
                    return Err(refusal!(
                        Setting::Out,
                        format!(
                            " {}: holds a plan this binary does not accept; pass ",
                            dir.display()
                        ),
                        Setting::Force,
                        " to replace it"
                    )
                    .caused_by(e)
                    .into());
                }
            }
        }
        write_atomic(&dir.join("config.toml"), config.to_toml().as_bytes())?;
        register_analysis(dir, self)?;
        self.write(dir)
    }

    /// What the plan holds, in a line: its jobs of each kind, waves, estimated work and
    /// critical path (`path`: where it is written).
    pub fn summary(&self, path: &Path) -> String {
        let count = |k: JobKind| self.jobs.iter().filter(|j| j.kind() == k).count();
        let work: f64 = self.jobs.iter().map(|j| j.cost_s).sum();
        format!(
            "{}: {} jobs ({} collect tasks, {} manifests, {} meta-training seeds, {} evaluation seeds, 1 report) in {} waves; estimated {:.0} s of work on one core, critical path {:.0} s",
            path.display(),
            self.jobs.len(),
            count(JobKind::CollectTask),
            count(JobKind::CollectManifest),
            count(JobKind::MetaTrain),
            count(JobKind::Eval),
            self.waves().len(),
            work,
            self.critical_path_s()
        )
    }

    /// One line per job: id, kind, cost, priority, CPUs and dependencies, as text or as
    /// JSON objects (`json`).
    pub fn listing(&self, json: bool) -> String {
        let mut t = String::new();
        for j in &self.jobs {
            let line = if json {
                serde_json::json!({"id": j.id, "kind": j.kind().name(), "cost_s": j.cost_s,
                    "priority_s": j.priority_s, "num_cpus": j.num_cpus, "deps": j.deps})
                .to_string()
            } else {
                format!(
                    "{:<40} {:<16} {:>9.1} s  priority {:>9.1} s  {} cpu  <- {}",
                    j.id,
                    j.kind().name(),
                    j.cost_s,
                    j.priority_s,
                    j.num_cpus,
                    j.deps.join(" ")
                )
            };
            t.push_str(&line);
            t.push('\n');
        }
        t
    }

    /// Removes the temporary files that killed writers of job `id` left in its outputs
    /// under `root` (those of live writers stay).
    pub fn remove_stale_temps(&self, id: &str, root: &Path) -> Result<()> {
        for o in &self.job(id)?.outputs {
            let p = root.join(o);
            for dir in [Some(p.as_path()), p.parent()].into_iter().flatten() {
                if dir.is_dir() {
                    crate::io::remove_stale_temps(dir)?;
                }
            }
        }
        Ok(())
    }

    /// Writes `DIR/plan.json` atomically.
    pub fn write(&self, dir: &Path) -> Result<()> {
        let text = serde_json::to_string_pretty(self).context("serializing the plan")?;
        write_atomic(&dir.join(PLAN_FILE), (text + "\n").as_bytes())
    }

    /// Reads a `plan.json` and checks it without rebuilding it: its format, version and
    /// crate version; its config against its SHA-256; its collections and jobs against
    /// theirs; that every dependency names an earlier job; that each job's outputs are
    /// its spec's; and that every path a job reads or writes stays inside the plan's
    /// directory (the extra rows files aside, which are read-only inputs). Each mismatch
    /// is an error that says how to rebuild the plan.
    pub fn load(path: &Path) -> Result<Plan> {
        let text = uav_env::textfile::read_bounded(path, "plan", uav_env::textfile::MAX_TEXT_BYTES)
            .map_err(|e| {
                refusal!(Setting::Plan, format!(" {}: cannot read", path.display())).caused_by(e)
            })?;
        let v: serde_json::Value = serde_json::from_str(&text).map_err(|e| {
            refusal!(Setting::Plan, format!(" {}: not JSON", path.display())).caused_by(e)
        })?;
        let field = |k: &str| v.get(k).map_or("(missing)".to_string(), |x| x.to_string());
        if v.get("format").and_then(|f| f.as_str()) != Some(PLAN_FORMAT) {
            refuse!(
                Setting::Plan,
                format!(
                    " {}: format {} is not {PLAN_FORMAT:?}: not a plan written by `mcqr-cli plan`",
                    path.display(),
                    field("format")
                )
            );
        }
        let here = env!("CARGO_PKG_VERSION");
        let dir_text = path
            .parent()
            .map_or(".".into(), |p| p.display().to_string());
        if v.get("version").and_then(|f| f.as_u64()) != Some(PLAN_VERSION as u64)
            || v.get("crate_version").and_then(|f| f.as_str()) != Some(here)
        {
            refuse!(
                Setting::Plan,
                format!(
                    " {}: written by mcqr-cli {} (plan version {}), but this is mcqr-cli {here} (plan version {PLAN_VERSION}); ",
                    path.display(),
                    field("crate_version"),
                    field("version"),
                ),
                Advice::RebuildPlan { dir: dir_text },
                " (finished jobs are still reused where they match)"
            );
        }
        let plan: Plan = serde_json::from_value(v).map_err(|e| {
            refusal!(Setting::Plan, format!(" {}: bad plan", path.display())).caused_by(e)
        })?;
        let dir = path.parent().unwrap_or(Path::new(""));
        plan.check(dir)
            .map_err(|e| refusal!(Setting::Plan, format!(" {}", path.display())).caused_by(e))?;
        Ok(plan)
    }

    /// The checks of [`Plan::load`] on a plan in directory `dir`.
    fn check(&self, dir: &Path) -> Result<()> {
        let rebuild = "rebuild the plan with `mcqr-cli plan`";
        let sha = crate::report::analysis::sha256_hex(self.analysis.as_bytes());
        if sha != self.analysis_sha256 {
            bail!(
                "its analysis plan has SHA-256 {sha}, but the plan recorded {}: it was edited after planning; {rebuild}",
                self.analysis_sha256
            );
        }
        crate::report::analysis::AnalysisPlan::from_toml(&self.analysis)
            .context("its analysis plan")?;
        let inside = |what: &str, p: &Path| -> Result<()> {
            if p.as_os_str().is_empty() {
                return Ok(());
            }
            uav_env::paths::inside(dir, &p.to_string_lossy(), what)
                .map(|_| ())
                .map_err(|e| anyhow::anyhow!("{e}"))
        };
        // Its jobs read and write under the layout's directories: each must stay inside
        // the plan's directory.
        let l = &self.layout;
        for (what, p) in [
            ("layout.out", Some(&l.out)),
            ("layout.data", Some(&l.data)),
            ("layout.lambda_data", Some(&l.lambda_data)),
            ("layout.runs", Some(&l.runs)),
            ("layout.shared_eval", l.shared_eval.as_ref()),
        ] {
            if let Some(p) = p {
                inside(what, p)?;
            }
        }
        let sha = uav_env::manifest::sha256_hex(self.config.to_toml().as_bytes());
        if sha != self.config_sha256 {
            bail!(
                "its config has SHA-256 {sha}, but the plan was built for {}: the config was edited after planning; {rebuild}",
                self.config_sha256
            );
        }
        let sha = jobs_sha256(&self.collections, &self.jobs)?;
        if sha != self.jobs_sha256 {
            bail!(
                "its collections and jobs have SHA-256 {sha}, but the plan recorded {}: they were edited after planning; {rebuild}",
                self.jobs_sha256
            );
        }
        let mut seen = HashSet::new();
        for j in &self.jobs {
            for d in &j.deps {
                if !seen.contains(d.as_str()) {
                    bail!(
                        "job {} depends on {d}, which is not an earlier job of the plan; {rebuild}",
                        j.id
                    );
                }
            }
            if !seen.insert(j.id.as_str()) {
                bail!("two jobs have the id {}; {rebuild}", j.id);
            }
            let stage = j
                .spec
                .stage(&self.collections)
                .with_context(|| format!("job {}", j.id))?;
            if stage.outputs() != j.outputs {
                bail!("job {}: its outputs are not its spec's; {rebuild}", j.id);
            }
            for p in &j.outputs {
                inside(&format!("job {} output", j.id), p)?;
            }
            for p in j.inputs.iter().filter(|p| !self.extra_rows.contains(p)) {
                inside(&format!("job {} input", j.id), p)?;
            }
        }
        for c in &self.collections {
            inside(&format!("collection {}", c.prefix), &c.dir)?;
        }
        match self.jobs.last().map(|j| &j.spec) {
            Some(JobSpec::Report(r)) if r.extra_rows != self.extra_rows => bail!(
                "its `extra_rows` {:?} are not its report job's {:?}: edited after planning; {rebuild}",
                self.extra_rows,
                r.extra_rows
            ),
            Some(JobSpec::Report(_)) => {}
            _ => bail!("its last job is not the report; {rebuild}"),
        }
        Ok(())
    }

    /// The job with id `id`, or an error that says how to list the ids.
    pub fn job(&self, id: &str) -> Result<&Job> {
        self.jobs.iter().find(|j| j.id == id).ok_or_else(|| {
            let near: Vec<&str> = self
                .jobs
                .iter()
                .map(|j| j.id.as_str())
                .filter(|j| j.split('/').next() == id.split('/').next())
                .take(4)
                .collect();
            refusal!(
                Setting::Id,
                format!(
                    " {id}: no such job in this plan ({} jobs{}); ",
                    self.jobs.len(),
                    if near.is_empty() {
                        String::new()
                    } else {
                        format!(", e.g. {}", near.join(", "))
                    }
                ),
                Advice::ListJobs
            )
            .into()
        })
    }

    /// The index of each job's dependencies in `jobs`.
    pub fn dep_indices(&self) -> Vec<Vec<usize>> {
        let index: HashMap<&str, usize> = self
            .jobs
            .iter()
            .enumerate()
            .map(|(i, j)| (j.id.as_str(), i))
            .collect();
        self.jobs
            .iter()
            .map(|j| j.deps.iter().map(|d| index[d.as_str()]).collect())
            .collect()
    }

    /// Dependency waves: wave 0 holds the jobs without dependencies, wave k the jobs whose
    /// last dependency is in wave k − 1. Every job of a wave can run once the waves before
    /// it are done (a Slurm job array per wave).
    pub fn waves(&self) -> Vec<Vec<&Job>> {
        let deps = self.dep_indices();
        let mut wave = vec![0usize; self.jobs.len()];
        // Jobs come dependencies first, so one pass suffices.
        for i in 0..self.jobs.len() {
            wave[i] = deps[i].iter().map(|&d| wave[d] + 1).max().unwrap_or(0);
        }
        let n = wave.iter().max().map_or(0, |m| m + 1);
        let mut v: Vec<Vec<&Job>> = vec![Vec::new(); n];
        for (i, j) in self.jobs.iter().enumerate() {
            v[wave[i]].push(j);
        }
        v
    }

    /// Seconds of the longest chain of dependent jobs by their estimated costs: the least
    /// wall time any number of cores can give.
    pub fn critical_path_s(&self) -> f64 {
        self.jobs.iter().map(|j| j.priority_s).fold(0.0, f64::max)
    }
}

/// Per job, its cost plus the longest chain of its dependents' costs (jobs come
/// dependencies first).
fn bottom_levels(jobs: &[Job]) -> Result<Vec<f64>> {
    let index: HashMap<&str, usize> = jobs
        .iter()
        .enumerate()
        .map(|(i, j)| (j.id.as_str(), i))
        .collect();
    let mut level: Vec<f64> = jobs.iter().map(|j| j.cost_s).collect();
    for (i, j) in jobs.iter().enumerate().rev() {
        for d in &j.deps {
            let k = *index
                .get(d.as_str())
                .with_context(|| format!("job {} depends on unknown job {d}", j.id))?;
            level[k] = level[k].max(jobs[k].cost_s + level[i]);
        }
    }
    Ok(level)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tiny() -> Plan {
        let c = ExperimentConfig::preset("tiny").unwrap();
        Plan::build(&c, &Layout::single(Path::new("")), &[]).unwrap()
    }

    /// `meta.train_tasks = "per-seed"`: each seed's meta-trainings read their own
    /// collection (one per seed, shared by the seed's learners), seeds draw different train
    /// tasks, and the main collection keeps only the test tasks, the same as `shared`'s.
    #[test]
    fn per_seed_train_tasks_are_drawn_and_collected_once_per_seed() {
        let shared = tiny();
        let mut c = ExperimentConfig::preset("tiny").unwrap();
        c.meta.train_tasks = crate::config::TrainTaskDraw::PerSeed;
        c.validate().unwrap();
        let p = Plan::build(&c, &Layout::single(Path::new("")), &[]).unwrap();
        let coll = |prefix: &str| {
            p.collections
                .iter()
                .find(|c| c.prefix == prefix)
                .unwrap_or_else(|| panic!("no collection {prefix}"))
        };
        let (main, s0, s1) = (
            coll("collect"),
            coll("collect/seed-0"),
            coll("collect/seed-1"),
        );
        assert!(main.plan.train.is_empty());
        assert_eq!(
            serde_json::to_value(&main.plan.test).unwrap(),
            serde_json::to_value(&shared.collections[0].plan.test).unwrap(),
            "the test tasks do not depend on how the train tasks are drawn"
        );
        assert_eq!(s0.dir, Path::new("data-seed-0"));
        assert!(s0.plan.test.is_empty() && s0.plan.train.len() == c.data.train_tasks);
        let tasks = |c: &crate::collect::Collection| {
            c.plan
                .train
                .iter()
                .map(|e| serde_json::to_string(&e.task).unwrap())
                .collect::<Vec<_>>()
        };
        let shared_tasks = tasks(&shared.collections[0]);
        for (a, b) in [
            (tasks(s0), tasks(s1)),
            (tasks(s0), shared_tasks.clone()),
            (tasks(s1), shared_tasks),
        ] {
            assert!(
                a.iter().all(|t| !b.contains(t)),
                "two draws share a train task"
            );
        }
        // Every meta-training of seed s reads seed s's collection, after its manifest.
        let metas: Vec<_> = p
            .jobs
            .iter()
            .filter(|j| j.kind() == JobKind::MetaTrain)
            .collect();
        assert_eq!(metas.len(), 10);
        for j in metas {
            let JobSpec::MetaTrain(m) = &j.spec else {
                panic!("{j:?}")
            };
            assert_eq!(
                m.data,
                Path::new(&format!("data-seed-{}", m.seed)),
                "{}",
                j.id
            );
            assert_eq!(
                j.deps,
                [format!("collect/seed-{}/manifest", m.seed)],
                "{}",
                j.id
            );
        }
        // The same config gives the same plan.
        let again = Plan::build(&c, &Layout::single(Path::new("")), &[]).unwrap();
        assert_eq!(again.jobs_sha256, p.jobs_sha256);
    }

    /// `meta_test.algorithms` evaluates (and meta-trains) only the algorithms it lists.
    #[test]
    fn an_algorithm_list_keeps_only_its_evaluations_and_meta_trainings() {
        let mut c = ExperimentConfig::preset("tiny").unwrap();
        c.figures.enabled = false;
        c.meta_test.algorithms = Some(vec!["i-cqr".into(), "m-ctde-cqr".into()]);
        c.validate().unwrap();
        let p = Plan::build(&c, &Layout::single(Path::new("")), &[]).unwrap();
        let mut evals: Vec<&str> = p
            .jobs
            .iter()
            .filter(|j| j.kind() == JobKind::Eval)
            .map(|j| j.id.as_str())
            .collect();
        evals.sort();
        assert_eq!(
            evals,
            [
                "eval/main/i-cqr/seed-0",
                "eval/main/i-cqr/seed-1",
                "eval/main/m-ctde-cqr/seed-0",
                "eval/main/m-ctde-cqr/seed-1"
            ]
        );
        let metas = p
            .jobs
            .iter()
            .filter(|j| j.kind() == JobKind::MetaTrain)
            .count();
        assert_eq!(metas, 2);
        for (bad, says) in [
            (vec![], "at least one"),
            (
                vec!["i-cqr".to_string(), "x".into()],
                "meta_test.algorithms[1]",
            ),
            (vec!["i-cqr".to_string(), "i-cqr".into()], "listed twice"),
        ] {
            c.meta_test.algorithms = Some(bad);
            let e = format!("{:#}", c.validate().unwrap_err());
            assert!(
                e.contains(says) && e.contains("meta_test.algorithms"),
                "{e}"
            );
        }
        c.figures.enabled = true;
        c.meta_test.algorithms = Some(vec!["i-cqr".into()]);
        let e = format!("{:#}", c.validate().unwrap_err());
        assert!(e.contains("figures.enabled"), "{e}");
    }

    #[test]
    fn ids_are_unique_and_dependencies_come_first() {
        let p = tiny();
        let mut seen = std::collections::HashSet::new();
        for j in &p.jobs {
            for d in &j.deps {
                assert!(seen.contains(d.as_str()), "{} depends on later {d}", j.id);
            }
            assert!(seen.insert(j.id.as_str()), "duplicate id {}", j.id);
            assert!(j.cost_s > 0.0 && j.num_cpus == 1, "{j:?}");
            assert!(j.priority_s >= j.cost_s, "{j:?}");
        }
        // tiny: 2 + 2 tasks, 2 λ collections of 1 task, each with a manifest.
        let count = |k: JobKind| p.jobs.iter().filter(|j| j.kind() == k).count();
        assert_eq!(count(JobKind::CollectTask), 6);
        assert_eq!(count(JobKind::CollectManifest), 3);
        // 4 meta algorithms × 2 seeds, Fig. 2b's one task count × 2 seeds.
        assert_eq!(count(JobKind::MetaTrain), 10);
        assert_eq!(count(JobKind::Report), 1);
        assert!(p.job("eval/main/m-ctde-cqr/seed-1").is_ok());
        assert!(p.job("meta/tasks-1/m-ctde-cqr/seed-0").is_ok());
        let e = p.job("eval/lambda-100/ctde-cqr/seed-0").unwrap();
        assert_eq!(e.deps, ["collect/lambda-100/manifest"]);
        let e = p.job("eval/main/m-i-cqr/seed-1").unwrap();
        assert_eq!(e.deps, ["collect/manifest", "meta/m-i-cqr/seed-1"]);
        assert_eq!(
            e.outputs,
            [
                Path::new("eval/main/m-i-cqr/seed-1/rows.json"),
                Path::new("eval/main/m-i-cqr/seed-1/stage.json")
            ]
        );
        let JobSpec::Eval(spec) = &e.spec else {
            panic!("{e:?}")
        };
        assert_eq!(spec.seed, 1);
        assert_eq!(
            spec.eval.init,
            crate::meta_test::Init::Run("runs/m-i-cqr".into())
        );
    }

    #[test]
    fn unknown_id_says_how_to_list() {
        let e = tiny().job("eval/main/nope/seed-0").unwrap_err().to_string();
        assert!(e.contains("`id` eval/main/nope/seed-0: no such job"), "{e}");
        // the library's own words; the CLI says it as the command line (its `said` tests)
        assert!(e.contains("; list the plan's jobs"), "{e}");
        assert!(e.contains("e.g. eval/"), "{e}");
    }

    #[test]
    fn waves_respect_dependencies_and_the_critical_path_bounds_them() {
        let p = tiny();
        let waves = p.waves();
        let wave_of: HashMap<&str, usize> = waves
            .iter()
            .enumerate()
            .flat_map(|(w, js)| js.iter().map(move |j| (j.id.as_str(), w)))
            .collect();
        assert_eq!(wave_of.len(), p.jobs.len());
        for j in &p.jobs {
            for d in &j.deps {
                assert!(wave_of[d.as_str()] < wave_of[j.id.as_str()]);
            }
        }
        // collect tasks → manifest → meta → eval → report.
        assert_eq!(waves.len(), 5);
        assert_eq!(waves[4].len(), 1);
        let total: f64 = p.jobs.iter().map(|j| j.cost_s).sum();
        let cp = p.critical_path_s();
        assert!(cp > 0.0 && cp < total, "{cp} of {total}");
        // A job's priority is its cost plus its heaviest dependent's priority.
        let report = p.jobs.last().unwrap();
        assert_eq!(report.priority_s, report.cost_s);
        for j in &p.jobs {
            let heaviest = p
                .jobs
                .iter()
                .filter(|k| k.deps.contains(&j.id))
                .map(|k| k.priority_s)
                .fold(0.0, f64::max);
            assert_eq!(j.priority_s, j.cost_s + heaviest, "{}", j.id);
        }
    }

    #[test]
    fn load_refuses_other_versions_edited_configs_and_jobs_and_paths_outside() {
        let dir = tempfile::tempdir().unwrap();
        let p = tiny();
        p.write(dir.path()).unwrap();
        let path = dir.path().join(PLAN_FILE);
        assert_eq!(Plan::load(&path).unwrap(), p);
        let edit = |f: &dyn Fn(&mut serde_json::Value)| {
            let mut v: serde_json::Value =
                serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
            f(&mut v);
            let bad = dir.path().join("bad.json");
            std::fs::write(&bad, serde_json::to_string(&v).unwrap()).unwrap();
            format!("{:#}", Plan::load(&bad).unwrap_err())
        };
        // Recomputes the jobs' SHA-256 after an edit: the checks behind it still hold.
        let resealed = |v: &mut serde_json::Value| {
            let colls: Vec<Collection> = serde_json::from_value(v["collections"].clone()).unwrap();
            let jobs: Vec<Job> = serde_json::from_value(v["jobs"].clone()).unwrap();
            v["jobs_sha256"] = jobs_sha256(&colls, &jobs).unwrap().into();
        };
        let e = edit(&|v| v["crate_version"] = "0.0.0-other".into());
        assert!(e.contains("written by mcqr-cli \"0.0.0-other\""), "{e}");
        let e = edit(&|v| v["config"]["meta"]["epochs"] = 3.into());
        assert!(e.contains("the config was edited after planning"), "{e}");
        let e = edit(&|v| v["jobs"][0]["cost_s"] = 1e9.into());
        assert!(e.contains("they were edited after planning"), "{e}");
        let e = edit(&|v| v["format"] = "other".into());
        assert!(e.contains("not a plan written by `mcqr-cli plan`"), "{e}");
        let e = edit(&|v| {
            v["jobs"][0]["deps"] = serde_json::json!(["report"]);
            resealed(v);
        });
        assert!(
            e.contains("depends on report, which is not an earlier job"),
            "{e}"
        );
        let e = edit(&|v| {
            v["jobs"][0]["outputs"] = serde_json::json!(["../elsewhere.mcap"]);
            resealed(v);
        });
        assert!(e.contains("its outputs are not its spec's"), "{e}");
        let e = edit(&|v| {
            v["collections"][0]["dir"] = "../elsewhere".into();
            let n = v["jobs"].as_array().unwrap().len();
            for k in 0..n {
                if v["jobs"][k]["spec"]["collection"] == 0 {
                    let outs = v["jobs"][k]["outputs"].as_array().unwrap().clone();
                    let moved: Vec<String> = outs
                        .iter()
                        .map(|o| o.as_str().unwrap().replacen("data", "../elsewhere", 1))
                        .collect();
                    v["jobs"][k]["outputs"] = serde_json::json!(moved);
                }
            }
            resealed(v);
        });
        assert!(e.contains("output") && e.contains("elsewhere"), "{e}");
        let e = edit(&|v| {
            v["jobs"][0]["spec"]["collection"] = 99.into();
            resealed(v);
        });
        assert!(e.contains("collection 99 of a job: the plan has 3"), "{e}");
    }
}
