//! The reproduction as a plan of deterministic jobs (`plan.json`), and the job runner.
//!
//! A [`Plan`] is the whole reproduction of a config as a job graph. Each job covers one
//! unit of work whose outputs depend on its inputs only:
//!
//! | kind | id | does | writes |
//! |---|---|---|---|
//! | [`JobKind::CollectTask`] | `collect/train-003`, `collect/lambda-100/test-000` | one task's dataset | `data/train/train-003.mcap` |
//! | [`JobKind::CollectManifest`] | `collect/manifest`, `collect/lambda-100/manifest` | checks every task file, records its SHA-256, writes the manifest last | `data/tasks.json`, `data/stage.json` |
//! | [`JobKind::MetaTrain`] | `meta/m-ctde-cqr/seed-1`, `meta/tasks-2/m-ctde-cqr/seed-0` | one MAML meta-training seed | `runs/m-ctde-cqr/seed-1/` |
//! | [`JobKind::Eval`] | `eval/main/i-cqr/seed-0`, `eval/lambda-100/ctde-cqr/seed-1` | fine-tune + episodes of one (algorithm, task set, seed) on every test task | `eval/main/i-cqr/seed-0/rows.json` |
//! | [`JobKind::Report`] | `report` | merges each evaluation's seeds, Table I, figures, report | `table1.csv`, `report.md`, … |
//!
//! For each job the plan gives its inputs, outputs, dependencies (ids), an estimated cost
//! in seconds ([`Plan::build`] documents the model; it orders ready jobs longest first)
//! and the cores it uses (`num_cpus`, 1: every job is single-threaded). Paths are relative
//! to the plan's directory (the reproduction's output), so a plan runs anywhere that
//! directory is mounted.
//!
//! A job is idempotent: it is skipped when its outputs are finished and verified (a
//! dataset reads back with the plan's settings; otherwise its `stage.json` marker holds
//! its settings and the SHA-256 of every output, and both must match), and every file is
//! written atomically, so a job killed at any point and run again gives the same bytes.
//! Every seed of a job derives from the plan's config and the job's own indices, never
//! from which process or machine runs it or in which order: the same plan run by
//! [`Executor::run_all`] (`mcqr-cli reproduce`), job by job (`mcqr-cli job`) in any order
//! the dependencies allow, or on a Ray cluster gives byte-identical datasets, metrics and
//! tables.
//!
//! `plan.json` records the crate version and the config with its SHA-256; a plan of
//! another version, an edited config or jobs this version would not build from it is
//! refused ([`Plan::load`]).

use std::collections::{BTreeMap, HashMap};
use std::ops::ControlFlow;
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, Result, bail};
use cqr_learn::Algorithm;
use cqr_learn::maml::{EpochMetrics, RunHooks, RunOptions, meta_train};
use serde::{Deserialize, Serialize};
use uav_env::{Behaviour, EnvConfig, Manifest, ScoreRow, Task};

use crate::collect::{
    CollectPlan, TaskSource, finish_manifest, finished_file, plan as collect_plan,
};
use crate::config::ExperimentConfig;
use crate::hooks::{Bar, Progress};
use crate::io::write_atomic;
use crate::meta_test::{
    EvalAlgo, EvalOutput, Init, evaluate_seed, merge_seeds, open_eval_tasks, units,
};
use crate::pipeline::{
    EvalJob, Layout, MetaRun, Results, Stages, collect_settings, extra_rows, lambda_data_dir,
    load_train_tasks, meta_config, meta_key, split_by_label, stages,
};

/// `format` of `plan.json`.
pub const PLAN_FORMAT: &str = "mcqr-plan";
/// Version of the `plan.json` layout.
pub const PLAN_VERSION: u32 = 1;
/// The plan's file name in its directory.
pub const PLAN_FILE: &str = "plan.json";
/// A stage's marker file, written last into its directory.
const MARKER: &str = "stage.json";

/// What a job does (see the module table).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum JobKind {
    /// One task's dataset.
    CollectTask,
    /// A collection's verified manifest, after all its task files.
    CollectManifest,
    /// One meta-training seed.
    MetaTrain,
    /// One (algorithm, task set, seed) fine-tune + evaluation.
    Eval,
    /// The merged evaluations, Table I, figures and report.
    Report,
}

/// One job of a plan.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Job {
    /// Stable, human-readable id (`collect/train-003`, `meta/m-ctde-cqr/seed-1`,
    /// `eval/main/i-cqr/seed-0`, `report`).
    pub id: String,
    /// What it does.
    pub kind: JobKind,
    /// Its name in the log.
    pub label: String,
    /// Files and directories it reads (relative to the plan's directory, or absolute).
    pub inputs: Vec<PathBuf>,
    /// Files and directories it writes.
    pub outputs: Vec<PathBuf>,
    /// Ids of the jobs that must finish first.
    pub deps: Vec<String>,
    /// Estimated seconds on one core of the reference machine ([`Plan::build`]).
    pub cost_s: f64,
    /// Cores it uses.
    pub num_cpus: usize,
}

/// The reproduction of a config as a job graph (`plan.json`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Plan {
    /// [`PLAN_FORMAT`].
    pub format: String,
    /// [`PLAN_VERSION`].
    pub version: u32,
    /// Version of the crate that built it; a job runs only under the same version.
    pub crate_version: String,
    /// SHA-256 of the config's TOML ([`ExperimentConfig::to_toml`]).
    pub config_sha256: String,
    /// The resolved config.
    pub config: ExperimentConfig,
    /// Extra Table I rows files (absolute paths), read by the report.
    pub extra_rows: Vec<PathBuf>,
    /// Where the stages live, relative to the plan's directory unless absolute.
    pub layout: Layout,
    /// The jobs, dependencies before dependents.
    pub jobs: Vec<Job>,
}

/// What running a job did.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Outcome {
    /// It ran, for this many seconds.
    Ran(f64),
    /// Its outputs were already finished and verified.
    Reused,
}

/// One collection of the plan (the main one or a λ sweep's).
struct Collection {
    /// Id prefix (`collect`, `collect/lambda-100`).
    prefix: String,
    /// Log label (`collect`, `collect λ = 100`).
    label: String,
    /// Its directory.
    dir: PathBuf,
    /// Its tasks and settings.
    plan: CollectPlan,
}

/// What a job runs, by index into the typed stages.
#[derive(Debug, Clone, Copy)]
enum Work {
    CollectTask { coll: usize, entry: usize },
    CollectManifest { coll: usize },
    MetaTrain { run: usize },
    Eval { eval: usize, seed: usize },
    Report,
}

/// A plan's jobs with the typed settings they run, rebuilt from its config.
struct Built {
    jobs: Vec<Job>,
    works: Vec<Work>,
    colls: Vec<Collection>,
    stages: Stages,
}

// ---------------------------------------------------------------- cost model

/// Seconds of one gradient step of CTDE-CQR on a 64-row minibatch, two agents, the
/// paper's 256-256 network (README, Performance: 2.74–2.92 ms).
const STEP_CQR_S: f64 = 2.8e-3;
/// The same for DQN / CQL (one quantile: 1.27 ms).
const STEP_CQL_S: f64 = 1.3e-3;
/// Seconds of one greedy action of the paper network per environment step of an
/// evaluation (README: 6.7 ms for 1,024 observations of 2 UAVs).
const ACT_S: f64 = 6.5e-6;
/// Seconds of one behaviour-DQN environment step with its gradient step (README: 1.12 ms).
const DQN_STEP_S: f64 = 1.12e-3;
/// Seconds per transition of a cheap behaviour (env step, observation, MCAP write).
const CHEAP_ROW_S: f64 = 2e-6;
/// Fixed seconds of a job (process start, loading and verifying its inputs).
const JOB_BASE_S: f64 = 0.2;

/// Multiply-adds of an MLP with these widths relative to the paper's 256-256 (at least
/// 2%: small networks are bound by per-step overheads, not arithmetic).
fn net_scale(hidden: &[usize], obs: usize, out: usize) -> f64 {
    let macs = |h: &[usize]| -> f64 {
        let mut prev = obs;
        let mut m = 0.0;
        for &w in h.iter().chain([out].iter()) {
            m += (prev * w) as f64;
            prev = w;
        }
        m
    };
    (macs(hidden) / macs(&[256, 256])).max(0.02)
}

/// Seconds of one 64-row gradient step of `algo` under `c`.
fn step_s(c: &ExperimentConfig, env: &EnvConfig, algo: Algorithm) -> f64 {
    let quantiles = matches!(
        algo.loss_kind(),
        cqr_learn::loss::LossKind::QrDqn | cqr_learn::loss::LossKind::Cqr
    );
    let base = if quantiles { STEP_CQR_S } else { STEP_CQL_S };
    let n = if quantiles { 8 } else { 1 };
    base * net_scale(&c.learner.hidden, env.obs_dim(), env.num_actions() * n)
        * (env.uavs as f64 / 2.0)
}

fn collect_cost(plan: &CollectPlan) -> f64 {
    JOB_BASE_S
        + match &plan.behaviour {
            Behaviour::Dqn { settings } => {
                let episodes = settings
                    .get("episodes")
                    .and_then(|v| v.as_u64())
                    .unwrap_or(300) as f64;
                episodes * plan.config.episode_len as f64 * DQN_STEP_S
            }
            _ => plan.sizes.total() as f64 * CHEAP_ROW_S,
        }
}

fn meta_cost(c: &ExperimentConfig, env: &EnvConfig, r: &MetaRun) -> f64 {
    let cfg = meta_config(c, env, r);
    let rows = match cfg.budget {
        cqr_learn::maml::MetaBudget::Minibatch => 128.0,
        _ => (c.data.support + c.data.query) as f64,
    };
    let hvp = match cfg.mode {
        cqr_learn::maml::MetaGradMode::FirstOrder => 1.0,
        _ => 2.0,
    };
    JOB_BASE_S
        + cfg.epochs as f64
            * cfg.tasks_per_epoch as f64
            * (rows / 64.0)
            * step_s(c, env, r.algo)
            * hvp
}

fn eval_cost(c: &ExperimentConfig, env: &EnvConfig, e: &EvalJob) -> f64 {
    let cfg = &e.cfg;
    let tasks = if e.variant.starts_with("lambda-") {
        c.figures.lambda_tasks.min(c.data.test_tasks)
    } else {
        c.data.test_tasks
    } as f64;
    let rows = cfg
        .finetune_rows
        .max_rows(cfg.max_rows, c.data.support)
        .unwrap_or(c.full_rows()) as f64;
    let steps = (cfg.episodes * env.episode_len as usize) as f64;
    let per_task = match cfg.algo {
        EvalAlgo::Learned(a) => {
            let evals = cfg.evaluated_epochs().len() + cfg.extra_risks.len();
            let act = ACT_S * net_scale(&cfg.hidden, env.obs_dim(), env.num_actions() * 8);
            cfg.finetune_epochs as f64 * (rows / 64.0) * step_s(c, env, a)
                + evals as f64 * steps * act
        }
        _ => steps * 1e-6,
    };
    JOB_BASE_S + tasks * per_task
}

// ---------------------------------------------------------------- building

fn rel_files(dir: &Path, names: &[&str]) -> Vec<PathBuf> {
    names.iter().map(|n| dir.join(n)).collect()
}

/// The collections of `c` under `layout`: the main one, then one per λ of the sweep.
fn collections(c: &ExperimentConfig, layout: &Layout) -> Result<Vec<Collection>> {
    let settings = collect_settings(c, 1)?;
    let main = collect_plan(&settings).context("the collection of the config")?;
    let mut v = Vec::new();
    if c.figures.enabled {
        let k = c.figures.lambda_tasks.min(main.test.len());
        for &l in &c.figures.lambdas {
            let tasks: Vec<Task> = main.test[..k]
                .iter()
                .map(|e| Task {
                    lambda: l,
                    ..e.task.clone()
                })
                .collect();
            let mut s = settings.clone();
            s.train_tasks = Some(0);
            s.test_tasks = Some(k);
            s.config = Some(main.config.clone());
            s.tasks = TaskSource::Given {
                train: Vec::new(),
                test: tasks,
                label: format!("the first {k} test layouts with λ = {l}"),
            };
            v.push(Collection {
                prefix: format!("collect/lambda-{l}"),
                label: format!("collect λ = {l}"),
                dir: lambda_data_dir(&layout.lambda_data, l),
                plan: collect_plan(&s).with_context(|| format!("the λ = {l} collection"))?,
            });
        }
    }
    v.insert(
        0,
        Collection {
            prefix: "collect".into(),
            label: "collect".into(),
            dir: layout.data.clone(),
            plan: main,
        },
    );
    Ok(v)
}

/// The id of a meta-training run: `meta/<algo>/seed-K`, `meta/tasks-N/<algo>/seed-K`.
fn meta_id(c: &ExperimentConfig, r: &MetaRun) -> String {
    if r.tasks == c.data.train_tasks {
        format!("meta/{}/seed-{}", r.algo.name(), r.seed)
    } else {
        format!("meta/tasks-{}/{}/seed-{}", r.tasks, r.algo.name(), r.seed)
    }
}

fn build(c: &ExperimentConfig, layout: &Layout) -> Result<Built> {
    c.validate()?;
    let colls = collections(c, layout)?;
    let st = stages(c, layout)?;
    let env = colls[0].plan.config.clone();
    let mut jobs = Vec::new();
    let mut works = Vec::new();
    for (ci, coll) in colls.iter().enumerate() {
        let cost = collect_cost(&coll.plan);
        let mut ids = Vec::new();
        for (ei, e) in coll.plan.entries().enumerate() {
            let id = format!("{}/{}", coll.prefix, e.name);
            jobs.push(Job {
                id: id.clone(),
                kind: JobKind::CollectTask,
                label: format!("{} {}", coll.label, e.name),
                inputs: Vec::new(),
                outputs: vec![coll.dir.join(&e.file)],
                deps: Vec::new(),
                cost_s: cost,
                num_cpus: 1,
            });
            works.push(Work::CollectTask {
                coll: ci,
                entry: ei,
            });
            ids.push(id);
        }
        jobs.push(Job {
            id: format!("{}/manifest", coll.prefix),
            kind: JobKind::CollectManifest,
            label: coll.label.clone(),
            inputs: coll
                .plan
                .entries()
                .map(|e| coll.dir.join(&e.file))
                .collect(),
            outputs: rel_files(&coll.dir, &["tasks.json", MARKER]),
            deps: ids,
            cost_s: JOB_BASE_S + 0.02 * coll.plan.entries().count() as f64,
            num_cpus: 1,
        });
        works.push(Work::CollectManifest { coll: ci });
    }
    let manifest_of = |dir: &Path| -> Result<String> {
        colls
            .iter()
            .find(|c| c.dir == dir)
            .map(|c| format!("{}/manifest", c.prefix))
            .with_context(|| format!("no collection of the plan is in {}", dir.display()))
    };
    for (ri, r) in st.runs.iter().enumerate() {
        jobs.push(Job {
            id: meta_id(c, r),
            kind: JobKind::MetaTrain,
            label: format!("meta-train {} seed {} ({} tasks)", r.algo, r.seed, r.tasks),
            inputs: vec![layout.data.join("tasks.json")],
            outputs: vec![r.dir.clone()],
            deps: vec![manifest_of(&layout.data)?],
            cost_s: meta_cost(c, &env, r),
            num_cpus: 1,
        });
        works.push(Work::MetaTrain { run: ri });
    }
    let mut report_deps = Vec::new();
    let mut report_inputs = Vec::new();
    for (ei, e) in st.evals().enumerate() {
        for s in 0..e.cfg.seeds {
            let id = format!("eval/{}/{}/seed-{s}", e.variant, e.slug);
            let mut deps = vec![manifest_of(&e.cfg.data)?];
            let mut inputs = vec![e.cfg.data.join("tasks.json")];
            if let (Init::Run(root), EvalAlgo::Learned(_)) = (&e.cfg.init, e.cfg.algo) {
                let dir = root.join(format!("seed-{s}"));
                let r = st.runs.iter().find(|r| r.dir == dir).with_context(|| {
                    format!("{id}: no meta-training run writes {}", dir.display())
                })?;
                deps.push(meta_id(c, r));
                inputs.push(dir);
            }
            let rows = e.dir.join(format!("seed-{s}")).join("rows.json");
            jobs.push(Job {
                id: id.clone(),
                kind: JobKind::Eval,
                label: format!("{} seed {s}", e.name),
                inputs,
                outputs: vec![rows.clone(), e.dir.join(format!("seed-{s}")).join(MARKER)],
                deps,
                cost_s: eval_cost(c, &env, e),
                num_cpus: 1,
            });
            works.push(Work::Eval { eval: ei, seed: s });
            report_deps.push(id);
            report_inputs.push(rows);
        }
    }
    let mut outputs = rel_files(
        &layout.out,
        &[
            "config.toml",
            "table1.csv",
            "table1.md",
            "claims.json",
            "report.md",
            crate::report::rows::ROWS_FILE,
            crate::report::rows::EVALS_FILE,
            "figures",
            MARKER,
        ],
    );
    if c.figures.enabled {
        outputs.push(layout.out.join("fig2c_lambda.csv"));
    }
    outputs.extend(st.evals().map(|e| e.dir.join("metrics.json")));
    jobs.push(Job {
        id: "report".into(),
        kind: JobKind::Report,
        label: "table1, figures, report".into(),
        inputs: report_inputs,
        outputs,
        deps: report_deps,
        cost_s: JOB_BASE_S + 2.0,
        num_cpus: 1,
    });
    works.push(Work::Report);
    Ok(Built {
        jobs,
        works,
        colls,
        stages: st,
    })
}

impl Plan {
    /// The plan of a reproduction of `c` laid out by `layout` (paths as given: relative
    /// ones are relative to the directory the plan runs in), with `extra` Table I rows
    /// files (made absolute).
    ///
    /// Cost model (`cost_s`, seconds on one core of the reference machine, README
    /// "Performance"): a collection task costs its simulated steps times the per-step cost
    /// of its behaviour (online DQN: 1.12 ms per env step with its gradient step; cheap
    /// behaviours 2 µs per transition); a meta-training seed its epochs × tasks per epoch ×
    /// 64-row minibatches of support + query × the cost of one gradient step of its loss
    /// (CQR 2.8 ms, DQN/CQL 1.3 ms for the paper network and 2 UAVs, scaled by the
    /// network's multiply-adds and the number of UAVs) × 2 for the finite-difference HVP;
    /// an evaluation seed per test task its fine-tune epochs × minibatches × step cost plus
    /// its evaluated epochs × episodes × steps × 6.5 µs per greedy action; every job 0.2 s
    /// of start-up. Good enough to start the longest chains first, not a prediction.
    pub fn build(c: &ExperimentConfig, layout: &Layout, extra: &[PathBuf]) -> Result<Plan> {
        let built = build(c, layout)?;
        let extra_rows = extra
            .iter()
            .map(|p| {
                std::path::absolute(p).with_context(|| format!("--extra-rows {}", p.display()))
            })
            .collect::<Result<Vec<_>>>()?;
        let mut jobs = built.jobs;
        if let Some(report) = jobs.iter_mut().find(|j| j.kind == JobKind::Report) {
            report.inputs.extend(extra_rows.iter().cloned());
        }
        Ok(Plan {
            format: PLAN_FORMAT.into(),
            version: PLAN_VERSION,
            crate_version: env!("CARGO_PKG_VERSION").into(),
            config_sha256: uav_env::manifest::sha256_hex(c.to_toml().as_bytes()),
            config: c.clone(),
            extra_rows,
            layout: layout.clone(),
            jobs,
        })
    }

    /// Writes `DIR/plan.json` atomically.
    pub fn write(&self, dir: &Path) -> Result<()> {
        let text = serde_json::to_string_pretty(self).context("serializing the plan")?;
        write_atomic(&dir.join(PLAN_FILE), (text + "\n").as_bytes())
    }

    /// Reads a `plan.json` and checks that this version would build exactly it: its format,
    /// version and crate version, its config against its SHA-256, and its jobs against
    /// the jobs of its config. Each mismatch is an error that says how to rebuild it.
    pub fn load(path: &Path) -> Result<Plan> {
        let text = uav_env::textfile::read_bounded(path, "plan", uav_env::textfile::MAX_TEXT_BYTES)
            .with_context(|| format!("--plan {}: cannot read", path.display()))?;
        let v: serde_json::Value = serde_json::from_str(&text)
            .with_context(|| format!("--plan {}: not JSON", path.display()))?;
        let field = |k: &str| v.get(k).map_or("(missing)".to_string(), |x| x.to_string());
        if v.get("format").and_then(|f| f.as_str()) != Some(PLAN_FORMAT) {
            bail!(
                "--plan {}: format {} is not {PLAN_FORMAT:?}: not a plan written by `mcqr-cli plan`",
                path.display(),
                field("format")
            );
        }
        let here = env!("CARGO_PKG_VERSION");
        if v.get("version").and_then(|f| f.as_u64()) != Some(PLAN_VERSION as u64)
            || v.get("crate_version").and_then(|f| f.as_str()) != Some(here)
        {
            bail!(
                "--plan {}: written by mcqr-cli {} (plan version {}), but this is mcqr-cli {here} (plan version {PLAN_VERSION}); rebuild it with this binary: `mcqr-cli plan --config {}/config.toml --out {} --force` (finished jobs are still reused where they match)",
                path.display(),
                field("crate_version"),
                field("version"),
                path.parent()
                    .map_or(".".into(), |p| p.display().to_string()),
                path.parent()
                    .map_or(".".into(), |p| p.display().to_string()),
            );
        }
        let plan: Plan = serde_json::from_value(v)
            .with_context(|| format!("--plan {}: bad plan", path.display()))?;
        // Its jobs read and write under the layout's directories: each must stay inside
        // the plan's directory.
        let dir = path.parent().unwrap_or(Path::new(""));
        let l = &plan.layout;
        for (what, p) in [
            ("layout.out", Some(&l.out)),
            ("layout.data", Some(&l.data)),
            ("layout.lambda_data", Some(&l.lambda_data)),
            ("layout.runs", Some(&l.runs)),
            ("layout.shared_eval", l.shared_eval.as_ref()),
        ] {
            let Some(p) = p.filter(|p| !p.as_os_str().is_empty()) else {
                continue;
            };
            uav_env::paths::inside(dir, &p.to_string_lossy(), what)
                .map_err(|e| anyhow::anyhow!("--plan {}: {e}", path.display()))?;
        }
        let sha = uav_env::manifest::sha256_hex(plan.config.to_toml().as_bytes());
        if sha != plan.config_sha256 {
            bail!(
                "--plan {}: its config has SHA-256 {sha}, but the plan was built for {}: the config was edited after planning; rebuild the plan with `mcqr-cli plan`",
                path.display(),
                plan.config_sha256
            );
        }
        let want = Plan::build(&plan.config, &plan.layout, &plan.extra_rows)?;
        if want.jobs != plan.jobs {
            let first = plan
                .jobs
                .iter()
                .zip(&want.jobs)
                .find(|(a, b)| a != b)
                .map_or_else(
                    || format!("{} jobs instead of {}", plan.jobs.len(), want.jobs.len()),
                    |(a, _)| format!("job {} differs", a.id),
                );
            bail!(
                "--plan {}: its jobs are not the ones mcqr-cli {here} builds from its config ({first}); rebuild it with `mcqr-cli plan`",
                path.display()
            );
        }
        Ok(plan)
    }

    /// The job with id `id`, or an error that says how to list the ids.
    pub fn job(&self, id: &str) -> Result<&Job> {
        self.jobs.iter().find(|j| j.id == id).with_context(|| {
            let near: Vec<&str> = self
                .jobs
                .iter()
                .map(|j| j.id.as_str())
                .filter(|j| j.split('/').next() == id.split('/').next())
                .take(4)
                .collect();
            format!(
                "--id {id}: no such job in this plan ({} jobs{}); list them with `mcqr-cli job --plan PLAN --list`",
                self.jobs.len(),
                if near.is_empty() {
                    String::new()
                } else {
                    format!(", e.g. {}", near.join(", "))
                }
            )
        })
    }

    /// Dependency waves: wave 0 holds the jobs without dependencies, wave k the jobs whose
    /// last dependency is in wave k − 1. Every job of a wave can run once the waves before
    /// it are done (a Slurm job array per wave).
    pub fn waves(&self) -> Vec<Vec<&Job>> {
        let index: HashMap<&str, usize> = self
            .jobs
            .iter()
            .enumerate()
            .map(|(i, j)| (j.id.as_str(), i))
            .collect();
        let mut wave = vec![0usize; self.jobs.len()];
        // Jobs come dependencies first, so one pass suffices.
        for (i, j) in self.jobs.iter().enumerate() {
            wave[i] = j
                .deps
                .iter()
                .map(|d| wave[index[d.as_str()]] + 1)
                .max()
                .unwrap_or(0);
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
        bottom_levels(self).into_iter().fold(0.0, f64::max)
    }
}

/// Per job, its cost plus the longest chain of its dependents' costs.
fn bottom_levels(plan: &Plan) -> Vec<f64> {
    let index: HashMap<&str, usize> = plan
        .jobs
        .iter()
        .enumerate()
        .map(|(i, j)| (j.id.as_str(), i))
        .collect();
    let mut level: Vec<f64> = plan.jobs.iter().map(|j| j.cost_s).collect();
    for (i, j) in plan.jobs.iter().enumerate().rev() {
        for d in &j.deps {
            let k = index[d.as_str()];
            level[k] = level[k].max(plan.jobs[k].cost_s + level[i]);
        }
    }
    level
}

// ---------------------------------------------------------------- markers

/// Marker of a finished stage: its settings and its outputs' SHA-256, written last.
#[derive(Debug, Serialize, Deserialize)]
struct StageMarker {
    key: serde_json::Value,
    seconds: f64,
    /// SHA-256 of each output, by path relative to the marker's directory.
    #[serde(default)]
    outputs: BTreeMap<String, String>,
}

fn read_marker(dir: &Path) -> Option<StageMarker> {
    std::fs::read_to_string(dir.join(MARKER))
        .ok()
        .and_then(|t| serde_json::from_str::<StageMarker>(&t).ok())
}

/// The key of the finished stage in `dir`, if any.
fn marker_key(dir: &Path) -> Option<serde_json::Value> {
    read_marker(dir).map(|m| m.key)
}

fn sha256_of(path: &Path) -> Option<String> {
    Manifest::file_sha256(path).ok().map(|(sha, _)| sha)
}

/// Whether `dir` holds a finished stage of `key` whose outputs are the recorded bytes.
fn finished(dir: &Path, key: &serde_json::Value) -> bool {
    read_marker(dir).is_some_and(|m| &m.key == key && changed_output(&m, dir).is_none())
}

/// The first output of `m` in `dir` whose bytes are not the recorded ones.
fn changed_output(m: &StageMarker, dir: &Path) -> Option<String> {
    m.outputs
        .iter()
        .find(|(rel, sha)| sha256_of(&dir.join(rel)).as_ref() != Some(*sha))
        .map(|(rel, _)| rel.clone())
}

/// The first output of the finished stage of `key` in `dir` whose bytes are no longer
/// the recorded ones (None when there is no such stage, or every output is intact).
fn damaged_output(dir: &Path, key: &serde_json::Value) -> Option<String> {
    read_marker(dir)
        .filter(|m| &m.key == key)
        .and_then(|m| changed_output(&m, dir))
}

/// Writes the marker of a finished stage into `dir`: its key, its seconds and the
/// SHA-256 of each of `outputs` (relative to `dir`).
fn write_marker(
    dir: &Path,
    key: &serde_json::Value,
    seconds: f64,
    outputs: &[String],
) -> Result<()> {
    let mut o = BTreeMap::new();
    for rel in outputs {
        let (sha, _) = Manifest::file_sha256(&dir.join(rel))?;
        o.insert(rel.clone(), sha);
    }
    let m = StageMarker {
        key: key.clone(),
        seconds,
        outputs: o,
    };
    write_atomic(
        &dir.join(MARKER),
        serde_json::to_string_pretty(&m)?.as_bytes(),
    )
}

/// The plain files directly in `dir` (not the marker, not temporary files), sorted.
fn files_in(dir: &Path) -> Result<Vec<String>> {
    let mut v: Vec<String> = std::fs::read_dir(dir)
        .with_context(|| format!("reading {}", dir.display()))?
        .flatten()
        .filter(|e| e.file_type().is_ok_and(|t| t.is_file()))
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| n != MARKER && !n.starts_with('.'))
        .collect();
    v.sort();
    Ok(v)
}

// ---------------------------------------------------------------- running

/// Advances a bar once per meta-training epoch.
struct BarHooks<'a>(&'a dyn Bar);

impl RunHooks for BarHooks<'_> {
    fn on_start(&mut self, done: usize, _total: usize) {
        self.0.inc(done as u64);
    }
    fn on_epoch(&mut self, _m: &EpochMetrics) -> ControlFlow<()> {
        self.0.inc(1);
        ControlFlow::Continue(())
    }
}

/// Runs the jobs of one plan in one directory.
pub struct Executor<'a> {
    plan: &'a Plan,
    root: PathBuf,
    built: Built,
}

impl<'a> Executor<'a> {
    /// An executor of `plan` whose relative paths are under `root`.
    pub fn new(plan: &'a Plan, root: &Path) -> Result<Self> {
        let built = build(&plan.config, &plan.layout)?;
        if built.jobs.len() != plan.jobs.len()
            || built.jobs.iter().zip(&plan.jobs).any(|(a, b)| a.id != b.id)
        {
            bail!(
                "the plan's jobs are not the ones its config builds; rebuild it with `mcqr-cli plan`"
            );
        }
        Ok(Self {
            plan,
            root: root.to_path_buf(),
            built,
        })
    }

    fn at(&self, p: &Path) -> PathBuf {
        self.root.join(p)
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
            if !self.is_done(self.index(d)?)? {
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
            if let Some(dir) = self.at(o).parent() {
                crate::io::remove_stale_temps_under(dir)?;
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
        if self.is_done(i)? {
            self.remove_dead_temps(job)?;
            progress.stage_done(&job.label, true, 0.0);
            return Ok(Outcome::Reused);
        }
        let _lock = self.lock(job)?;
        // Another process may have finished it while this one waited for the lock.
        if self.is_done(i)? {
            self.remove_dead_temps(job)?;
            progress.stage_done(&job.label, true, 0.0);
            return Ok(Outcome::Reused);
        }
        self.remove_dead_temps(job)?;
        let t = Instant::now();
        self.work(i, progress)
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
        let dir = self.at(&self.plan.layout.out).join(".locks");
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
    /// job with the longest chain of estimated costs ahead of it first. Finished jobs are
    /// skipped; the first error stops the hand-out of new jobs and is returned.
    pub fn run_all(&self, threads: usize, progress: &dyn Progress) -> Result<()> {
        let index: HashMap<&str, usize> = self
            .plan
            .jobs
            .iter()
            .enumerate()
            .map(|(i, j)| (j.id.as_str(), i))
            .collect();
        let deps: Vec<Vec<usize>> = self
            .plan
            .jobs
            .iter()
            .map(|j| j.deps.iter().map(|d| index[d.as_str()]).collect())
            .collect();
        let priority = bottom_levels(self.plan);
        crate::parallel::parallel_dag(&deps, &priority, threads, |i| {
            self.run_index(i, progress).map(|_| ())
        })
    }

    /// The key of a stage that depends on files of earlier jobs (computed when checked).
    fn eval_key(&self, e: &EvalJob, seed: usize) -> Result<serde_json::Value> {
        let init = match &e.cfg.init {
            Init::Random => None,
            Init::Run(dir) => {
                std::fs::read_to_string(self.at(dir).join(format!("seed-{seed}")).join(MARKER)).ok()
            }
        };
        Ok(
            serde_json::json!({"eval": serde_json::to_value(&e.cfg)?, "seed": seed,
            "init": init, "data": marker_key(&self.at(&e.cfg.data))}),
        )
    }

    fn meta_key_of(&self, r: &MetaRun) -> Result<serde_json::Value> {
        let data = self.at(&self.plan.layout.data);
        let sha = Manifest::read_with_sha256(&data)
            .map(|(_, s)| s)
            .unwrap_or_default();
        Ok(meta_key(
            &meta_config(&self.plan.config, &self.built.colls[0].plan.config, r),
            &sha,
        ))
    }

    fn report_key(&self) -> Result<serde_json::Value> {
        let job = self.plan.jobs.last().expect("a plan ends with its report");
        let inputs: BTreeMap<String, Option<String>> = job
            .inputs
            .iter()
            .map(|p| (p.display().to_string(), sha256_of(&self.at(p))))
            .collect();
        let data = sha256_of(&self.at(&self.plan.layout.data.join("tasks.json")));
        Ok(serde_json::json!({"report": self.plan.config_sha256, "inputs": inputs, "data": data}))
    }

    /// Whether job `i`'s outputs are finished and verified.
    fn is_done(&self, i: usize) -> Result<bool> {
        let b = &self.built;
        Ok(match b.works[i] {
            Work::CollectTask { coll, entry } => {
                let c = &b.colls[coll];
                let e = c.plan.entries().nth(entry).expect("entry of the plan");
                finished_file(&c.plan, &self.at(&c.dir), e)
            }
            Work::CollectManifest { coll } => {
                let c = &b.colls[coll];
                let dir = self.at(&c.dir);
                finished(&dir, &serde_json::to_value(&c.plan)?)
                    && Manifest::read(&dir).is_ok_and(|m| m.verify(&dir).is_ok())
            }
            Work::MetaTrain { run } => {
                let r = &b.stages.runs[run];
                finished(&self.at(&r.dir), &self.meta_key_of(r)?)
            }
            Work::Eval { eval, seed } => {
                let e = b.stages.evals().nth(eval).expect("evaluation of the plan");
                finished(
                    &self.at(&e.dir.join(format!("seed-{seed}"))),
                    &self.eval_key(e, seed)?,
                )
            }
            Work::Report => finished(&self.at(&self.plan.layout.out), &self.report_key()?),
        })
    }

    /// Runs job `i` (its outputs are not finished).
    fn work(&self, i: usize, progress: &dyn Progress) -> Result<()> {
        let b = &self.built;
        let c = &self.plan.config;
        let t = Instant::now();
        match b.works[i] {
            Work::CollectTask { coll, entry } => {
                let col = &b.colls[coll];
                let dir = self.at(&col.dir);
                let e = col.plan.entries().nth(entry).expect("entry of the plan");
                // A collection being changed is not complete: its manifest goes first.
                if !finished(&dir, &serde_json::to_value(&col.plan)?) {
                    for f in ["tasks.json", MARKER] {
                        let p = dir.join(f);
                        // Another task job of the collection may have removed it first.
                        match std::fs::remove_file(&p) {
                            Err(e) if e.kind() != std::io::ErrorKind::NotFound => {
                                return Err(anyhow::Error::new(e)
                                    .context(format!("removing {}", p.display())));
                            }
                            _ => {}
                        }
                    }
                }
                let episodes = match &col.plan.behaviour {
                    Behaviour::Dqn { settings } => settings
                        .get("episodes")
                        .and_then(|v| v.as_u64())
                        .unwrap_or(1),
                    _ => 1,
                };
                let bar = progress.bar(episodes, &self.plan.jobs[i].label);
                let seen = std::sync::atomic::AtomicUsize::new(0);
                let on_episode = |n: usize| {
                    let before = seen.swap(n, std::sync::atomic::Ordering::Relaxed);
                    bar.inc(n.saturating_sub(before) as u64);
                };
                crate::collect::collect_task(&col.plan, &dir, e, &on_episode)?;
                bar.finish();
            }
            Work::CollectManifest { coll } => {
                let col = &b.colls[coll];
                let dir = self.at(&col.dir);
                finish_manifest(&col.plan, &dir)?;
                write_marker(
                    &dir,
                    &serde_json::to_value(&col.plan)?,
                    t.elapsed().as_secs_f64(),
                    &[],
                )?;
            }
            Work::MetaTrain { run } => {
                let r = &b.stages.runs[run];
                let dir = self.at(&r.dir);
                let data = self.at(&self.plan.layout.data);
                let train = load_train_tasks(&data)?;
                let (_, data_sha256) =
                    Manifest::read_with_sha256(&data).map_err(|e| anyhow::anyhow!("{e}"))?;
                let cfg = meta_config(c, &b.colls[0].plan.config, r);
                let tasks = &train[..r.tasks];
                let key = meta_key(&cfg, &data_sha256);
                if let Some(file) = damaged_output(&dir, &key) {
                    // A finished run of these settings whose files are no longer the bytes it
                    // recorded: resuming would keep (and re-record) the damage. The run is
                    // deterministic, so it is recomputed from the start.
                    progress.line(&format!(
                        "{}: {file} differs from its recorded SHA-256; recomputing the run",
                        dir.display()
                    ));
                    std::fs::remove_dir_all(&dir)
                        .with_context(|| format!("clearing {}", dir.display()))?;
                }
                let resume = dir.join("config.json").is_file();
                let bar = progress.bar(c.meta.epochs as u64, &self.plan.jobs[i].label);
                let mut hooks = BarHooks(bar.as_ref());
                let opts = RunOptions::new(&dir).with_data(&data_sha256);
                let first = meta_train(&cfg, tasks, &opts.clone().resuming(resume), &mut hooks);
                match first {
                    // A run of other settings or other data, which the learner names: start
                    // it over. Any other error (IO, a full disk, a divergence) stops the job
                    // and leaves the run as it was.
                    Err(cqr_learn::Error::Config {
                        field: "resume", ..
                    }) if resume => {
                        std::fs::remove_dir_all(&dir)
                            .with_context(|| format!("clearing {}", dir.display()))?;
                        meta_train(&cfg, tasks, &opts, &mut hooks)?;
                    }
                    other => {
                        other?;
                    }
                }
                bar.finish();
                write_marker(&dir, &key, t.elapsed().as_secs_f64(), &files_in(&dir)?)?;
            }
            Work::Eval { eval, seed } => {
                let e = b.stages.evals().nth(eval).expect("evaluation of the plan");
                let key = self.eval_key(e, seed)?;
                let mut cfg = e.cfg.clone();
                cfg.data = self.at(&cfg.data);
                if let Init::Run(d) = &cfg.init {
                    cfg.init = Init::Run(self.at(d));
                }
                cfg.jobs = self.plan.jobs[i].num_cpus;
                let (env, tasks) = open_eval_tasks(&cfg)?;
                let bar = progress.bar(
                    units(&cfg, tasks.len()) / cfg.seeds as u64,
                    &self.plan.jobs[i].label,
                );
                let (rows, cost) = evaluate_seed(&cfg, &env, &tasks, seed, bar.as_ref())?;
                bar.finish();
                let dir = self.at(&e.dir.join(format!("seed-{seed}")));
                crate::cost::write_profile(
                    &dir,
                    "profile",
                    &serde_json::json!({"stage": "eval", "algo": cfg.algo.label(), "cost": cost}),
                )?;
                write_atomic(
                    &dir.join("rows.json"),
                    serde_json::to_string(&rows)?.as_bytes(),
                )?;
                write_marker(&dir, &key, t.elapsed().as_secs_f64(), &["rows.json".into()])?;
            }
            Work::Report => {
                let key = self.report_key()?;
                let out = self.at(&self.plan.layout.out);
                let res = self.results_writing(true)?;
                write_atomic(&out.join("config.toml"), c.to_toml().as_bytes())?;
                crate::report::write_all(&out, &res)?;
                let mut outputs = files_in(&out)?;
                outputs.retain(|f| f != PLAN_FILE);
                let figures = out.join("figures");
                if figures.is_dir() {
                    outputs.extend(
                        files_in(&figures)?
                            .into_iter()
                            .map(|f| format!("figures/{f}")),
                    );
                }
                for e in b.stages.evals() {
                    for f in ["metrics.json", "metrics.csv", "summary.json"] {
                        if let Ok(rel) = self.at(&e.dir.join(f)).strip_prefix(&out) {
                            outputs.push(rel.display().to_string());
                        }
                    }
                }
                write_marker(&out, &key, t.elapsed().as_secs_f64(), &outputs)?;
            }
        }
        Ok(())
    }

    /// The merged output of evaluation `e` from its seeds' rows files.
    fn merged(&self, e: &EvalJob) -> Result<EvalOutput> {
        let per_seed = (0..e.cfg.seeds)
            .map(|s| {
                let p = self.at(&e.dir.join(format!("seed-{s}")).join("rows.json"));
                let text = std::fs::read_to_string(&p).with_context(|| {
                    format!(
                        "reading {} (run the job eval/{}/{}/seed-{s} first)",
                        p.display(),
                        e.variant,
                        e.slug
                    )
                })?;
                serde_json::from_str::<Vec<ScoreRow>>(&text)
                    .with_context(|| format!("{}: bad rows", p.display()))
            })
            .collect::<Result<Vec<_>>>()?;
        Ok(merge_seeds(&e.cfg, per_seed))
    }

    /// The results of the finished evaluations (what the report shows), without writing.
    pub fn results(&self) -> Result<Results> {
        self.results_writing(false)
    }

    /// The results; with `write`, each evaluation's merged `metrics.json`, `metrics.csv`
    /// and `summary.json` are written into its directory.
    fn results_writing(&self, write: bool) -> Result<Results> {
        let st = &self.built.stages;
        let merged = |e: &EvalJob| -> Result<EvalOutput> {
            let o = self.merged(e)?;
            if write {
                crate::meta_test::write_output(&self.at(&e.dir), &o)?;
            }
            Ok(o)
        };
        let mut main = Vec::new();
        let mut risk_rows = Vec::new();
        for j in &st.main {
            let mut outs = split_by_label(merged(j)?).into_iter();
            main.extend(outs.next());
            risk_rows.extend(outs);
        }
        main.extend(risk_rows);
        let data = self.at(&self.plan.layout.data);
        for p in &self.plan.extra_rows {
            main.push(extra_rows(p, &data, &self.plan.config)?);
        }
        let mut sizes: Vec<(usize, Vec<EvalOutput>)> = Vec::new();
        for (r, j) in &st.sizes {
            let o = merged(j)?;
            match sizes.iter_mut().find(|(rr, _)| rr == r) {
                Some((_, v)) => v.push(o),
                None => sizes.push((*r, vec![o])),
            }
        }
        let mut task_counts = Vec::new();
        for (n, j) in &st.counts {
            task_counts.push((*n, merged(j)?));
        }
        let mut lambdas: Vec<(f64, Vec<EvalOutput>)> = Vec::new();
        let sweep = if self.plan.config.figures.enabled {
            self.plan.config.figures.lambdas.clone()
        } else {
            Vec::new()
        };
        for l in sweep {
            let mut outs = Vec::new();
            for (_, j) in st.lambdas.iter().filter(|(ll, _)| *ll == l) {
                outs.push(merged(j)?);
            }
            lambdas.push((l, outs));
        }
        Ok(Results {
            config: self.plan.config.clone(),
            main,
            sizes,
            task_counts,
            lambdas,
            wall_s: 0.0,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tiny() -> Plan {
        let c = ExperimentConfig::preset("tiny").unwrap();
        Plan::build(&c, &Layout::single(Path::new("")), &[]).unwrap()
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
        }
        // tiny: 2 + 2 tasks, 2 λ collections of 1 task, each with a manifest.
        let count = |k: JobKind| p.jobs.iter().filter(|j| j.kind == k).count();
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
    }

    #[test]
    fn unknown_id_says_how_to_list() {
        let e = tiny().job("eval/main/nope/seed-0").unwrap_err().to_string();
        assert!(e.contains("--id eval/main/nope/seed-0: no such job"), "{e}");
        assert!(e.contains("mcqr-cli job --plan PLAN --list"), "{e}");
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
    }

    #[test]
    fn load_refuses_other_versions_edited_configs_and_foreign_jobs() {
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
            Plan::load(&bad).unwrap_err().to_string()
        };
        let e = edit(&|v| v["crate_version"] = "0.0.0-other".into());
        assert!(e.contains("written by mcqr-cli \"0.0.0-other\""), "{e}");
        let e = edit(&|v| v["config"]["meta"]["epochs"] = 3.into());
        assert!(e.contains("the config was edited after planning"), "{e}");
        let e = edit(&|v| v["jobs"][0]["cost_s"] = 1e9.into());
        assert!(e.contains("job collect/train-000 differs"), "{e}");
        let e = edit(&|v| v["format"] = "other".into());
        assert!(e.contains("not a plan written by `mcqr-cli plan`"), "{e}");
    }
}
