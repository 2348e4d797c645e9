//! The staged reproduction (paper §IV): collect → meta-train → meta-test → table/figures.
//!
//! Stages, each in its own directory of the output and each reused when already finished
//! there (a stage whose marker is missing or differs runs again — meta-training continues
//! from its last complete epoch):
//!
//! 1. `data/`: the train and test tasks' datasets ([`crate::collect`]).
//! 2. `runs/<algo>/seed-K/`: MAML meta-training of the four meta algorithms on the train
//!    tasks; `runs/tasks-N/m-ctde-cqr/seed-K/` for Fig. 2b (first N train tasks).
//! 3. `eval/main/<algo>/`: meta-test of all ten algorithms plus RW and det, with the extra
//!    CVaR rows of the CQR learners; `eval/size-R/…` (Fig. 2a), `eval/tasks-N/…` (Fig. 2b).
//!    Each seed's rows are in `seed-K/rows.json`; the report merges them into the
//!    evaluation's `metrics.json`, `metrics.csv` and `summary.json`.
//! 4. The λ sweep of Fig. 2c: `data-lambda/lambda-L/` holds the datasets of the first
//!    `lambda_tasks` test layouts with λ set to L (same behaviour, sizes and per-task
//!    seeds); `eval/lambda-L/<algo>/` the meta-test of M-CTDE-CQR and CTDE-CQR on them.
//! 5. `table1.md`, `table1.csv`, `fig2c_lambda.csv`, `figures/*`, `report.md`.
//!
//! [`job_specs`] turns a config into the typed specs of its jobs (one dataset task, one
//! meta-training seed, one evaluation seed, the report; [`crate::spec`]); the plan
//! ([`crate::plan`]) costs and orders them, and the local executor ([`crate::executor`]),
//! `mcqr-cli job` and the Ray executor run them.
//! A job is reused when its marker (`stage.json`: its settings and the SHA-256 of its
//! outputs, written last) matches. A meta-training run's key also holds the SHA-256 of its
//! collection's `tasks.json`, and an evaluation's the marker of its collection and of the
//! run it starts from, so re-collected data or a re-run meta-training invalidate them.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use cqr_learn::loss::LossSettings;
use cqr_learn::maml::MetaConfig;
use cqr_learn::{Algorithm, Risk};
use serde::{Deserialize, Serialize};
use uav_env::manifest::Manifest;
use uav_env::{EnvConfig, SplitSizes, Task};

use crate::collect::{CollectSettings, Collection, TaskSource, plan as collect_plan};
use crate::config::{ExperimentConfig, TrainTaskDraw};
use crate::finetune::FinetuneTarget;
use crate::job::seed_dir;
use crate::meta_test::{BaselineName, EvalAlgo, EvalConfig, EvalSpec, Init};
use crate::meta_train::MetaTrainJob;
use crate::report::ReportJob;
use crate::spec::JobSpec;

pub use crate::report::{Results, check_extra_rows, extra_rows, is_builtin_row, read_extra_rows};

/// Salt of the meta-training seeds (`seed ^ SALT ^ (seed index << 16) ^ train tasks`),
/// named with the protocol's other salts.
const SEED_META_TRAIN: u64 = uav_env::protocol::salt::META_TRAIN;

/// The algorithms of the main evaluation, in Table I order.
pub fn main_algos() -> Vec<EvalAlgo> {
    let mut v = vec![
        EvalAlgo::Baseline(BaselineName::Rw),
        EvalAlgo::Baseline(BaselineName::Det),
    ];
    v.extend(Algorithm::ALL.iter().map(|&a| EvalAlgo::Learned(a)));
    v
}

/// The algorithms that get the extra risk-averse (CVaR) rows: the CQR learners.
pub fn cvar_algos() -> [Algorithm; 4] {
    [
        Algorithm::ICqr,
        Algorithm::MICqr,
        Algorithm::CtdeCqr,
        Algorithm::MCtdeCqr,
    ]
}

/// The collection settings of a config (train and test tasks sampled from its seed).
pub fn collect_settings(c: &ExperimentConfig, threads: usize) -> Result<CollectSettings> {
    let mut s = CollectSettings::new(c.behaviour()?);
    s.train_tasks = Some(c.data.train_tasks);
    s.test_tasks = Some(c.data.test_tasks);
    s.seed = c.seed;
    s.sizes = SplitSizes {
        support: c.data.support,
        query: c.data.query,
    };
    s.dqn_episodes = c.data.dqn_episodes;
    s.window = c.data.window;
    s.collection_penalty = c.data.collection_penalty;
    if c.data.fading != uav_env::Fading::None {
        s.config = Some(EnvConfig {
            fading: c.data.fading,
            ..EnvConfig::paper()
        });
    }
    s.threads = threads;
    Ok(s)
}

pub use crate::meta_train::load_train_tasks;

/// One meta-training run to do.
#[derive(Debug, Clone)]
pub struct MetaRun {
    /// The meta algorithm.
    pub algo: Algorithm,
    /// Seed index.
    pub seed: usize,
    /// The first `tasks` train tasks.
    pub tasks: usize,
    /// The collection whose train tasks it reads: the main one, or under `meta.train_tasks
    /// = "per-seed"` its seed's own ([`seed_data_dir`]).
    pub data: PathBuf,
    /// Run directory.
    pub dir: PathBuf,
}

/// The collection of seed `seed`'s own train tasks (`meta.train_tasks = "per-seed"`): the
/// main collection's directory name with `-seed-K` appended (`data-seed-0/` beside `data/`).
pub fn seed_data_dir(layout: &Layout, seed: usize) -> PathBuf {
    let name = layout
        .data
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| "data".into());
    layout.data.with_file_name(format!("{name}-seed-{seed}"))
}

/// The collection meta-training seed `seed` reads its train tasks from under `c`.
fn train_data_dir(c: &ExperimentConfig, layout: &Layout, seed: usize) -> PathBuf {
    match c.meta.train_tasks {
        TrainTaskDraw::Shared => layout.data.clone(),
        TrainTaskDraw::PerSeed => seed_data_dir(layout, seed),
    }
}

/// The loss settings of `algo` under `c`, with those its loss does not read at their
/// defaults ([`LossSettings::for_kind`]), so that configurations differing only in a setting
/// an algorithm ignores share its stages, and a run's recorded config says what it used.
pub fn loss_settings(c: &ExperimentConfig, algo: Algorithm) -> LossSettings {
    c.learner.loss.for_kind(algo.loss_kind())
}

/// The meta-training settings of a run under a config.
pub fn meta_config(c: &ExperimentConfig, env: &EnvConfig, r: &MetaRun) -> MetaConfig {
    let mut cfg = MetaConfig::paper(r.algo, env.uavs as usize, env.obs_dim(), env.num_actions());
    cfg.learner.net.hidden = c.learner.hidden.clone();
    cfg.learner.loss.set_settings(loss_settings(c, r.algo));
    cfg.learner.seed =
        uav_env::splitmix64(c.seed ^ SEED_META_TRAIN ^ ((r.seed as u64) << 16) ^ r.tasks as u64);
    cfg.epochs = c.meta.epochs;
    cfg.tasks_per_epoch = c.meta.tasks_per_epoch.min(r.tasks);
    cfg.mode = c.meta.mode;
    cfg.budget = c.meta.budget;
    cfg.outer_loss = c.meta.outer_loss;
    cfg
}

/// One evaluation to do: its name in the log and its spec.
#[derive(Debug, Clone)]
pub struct EvalJob {
    /// Its name in the log.
    pub name: String,
    /// What it is: id `eval/<variant>/<algo>` (variant `main`, `size-R`, `tasks-N` or
    /// `lambda-L`; the algorithm's file-system name, `m-ctde-cqr`, `rw`), directory and
    /// settings.
    pub spec: EvalSpec,
}

/// An evaluation's settings under a config: `algo` from `init` on `data` (on each task's
/// first `max_rows` rows when set), fine-tuned for `epochs`.
fn eval_cfg(
    c: &ExperimentConfig,
    data: &Path,
    algo: EvalAlgo,
    init: Init,
    (epochs, max_rows): (usize, Option<usize>),
    threads: usize,
) -> Result<EvalConfig> {
    let mut e = EvalConfig::new(data.to_path_buf(), algo);
    e.init = init;
    e.max_rows = max_rows;
    e.finetune_epochs = if !matches!(algo, EvalAlgo::Learned(_)) {
        0
    } else {
        epochs
    };
    e.episodes = c.meta_test.episodes;
    e.seeds = c.meta_test.seeds;
    e.seed = c.seed;
    e.hidden = c.learner.hidden.clone();
    match algo {
        EvalAlgo::Learned(a) => {
            e.risk = c.acting()?;
            e.loss = loss_settings(c, a);
            let t = &c.meta_test;
            // Each setting as it applies to `a`, so that an evaluation it does not change
            // keeps the default's settings (and its stage): `per-minibatch-ctde` is one
            // Adam for an independent learner, and a meta-training saves no target network
            // other than θ, so `independent` is a copy for a learner initialised from one.
            e.finetune_optimiser = t.finetune_optimiser.for_algorithm(a);
            e.finetune_target = match e.init {
                Init::Run(_) if a.is_meta() => FinetuneTarget::Copy,
                _ => t.finetune_target,
            };
            e.finetune_rows = t.finetune_rows;
        }
        // The baselines neither learn nor read an acting rule.
        _ => e.hidden = vec![256, 256],
    }
    if c.meta_test.curve_points.is_some() {
        e.eval_epochs = Some(c.eval_epochs());
    }
    e.threads = threads;
    Ok(e)
}

/// Directory of the λ sweep's datasets for `lambda`.
pub(crate) fn lambda_data_dir(root: &Path, lambda: f64) -> PathBuf {
    root.join(format!("lambda-{lambda}"))
}

/// Where a reproduction keeps its stages. One directory holds all of them by default;
/// an ablation points several configurations at shared data and run directories (the
/// stage markers keep a stage that belongs to other settings from being reused).
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Layout {
    /// Table, figures, report, `config.toml` and `eval/`.
    pub out: PathBuf,
    /// The main collection.
    pub data: PathBuf,
    /// The λ sweep's collections (`lambda-L/` under it).
    pub lambda_data: PathBuf,
    /// Meta-training runs.
    pub runs: PathBuf,
    /// Meta-training runs keyed by their settings (`runs/<algo>-<key>/seed-K/`) instead
    /// of `runs/<algo>/seed-K/`: configurations that share a run share its directory.
    pub keyed_runs: bool,
    /// Where evaluations live: `None` — `out/eval/<variant>/<algo>/`; `Some(root)` —
    /// `root/<variant>-<algo>-<key>/`, keyed by the evaluation's whole settings (which
    /// name its data and init directories), so configurations that share an evaluation
    /// share its directory.
    pub shared_eval: Option<PathBuf>,
}

impl Layout {
    /// Everything under `out`: `data/`, `data-lambda/`, `runs/`, `eval/`.
    pub fn single(out: &Path) -> Self {
        Self {
            out: out.to_path_buf(),
            data: out.join("data"),
            lambda_data: out.join("data-lambda"),
            runs: out.join("runs"),
            keyed_runs: false,
            shared_eval: None,
        }
    }

    /// The directory of evaluation `variant`/`slug` with settings `cfg`.
    fn eval_dir(&self, variant: &str, slug: &str, cfg: &EvalConfig) -> PathBuf {
        match &self.shared_eval {
            None => self.out.join("eval").join(variant).join(slug),
            Some(root) => root.join(format!("{variant}-{slug}-{}", short_key(cfg))),
        }
    }

    /// The evaluation `name` (in the log) of `slug` in `variant` under `cfg`, in its
    /// directory.
    fn eval_job(&self, name: String, variant: &str, slug: &str, cfg: EvalConfig) -> EvalJob {
        let spec = EvalSpec {
            id: format!("eval/{variant}/{slug}"),
            dir: self.eval_dir(variant, slug, &cfg),
            eval: cfg,
        };
        EvalJob { name, spec }
    }
}

/// A short stable key of a value's JSON (64-bit FNV-1a, hex): names directories of
/// shared stages.
pub fn short_key<T: Serialize>(v: &T) -> String {
    let text = serde_json::to_string(v).expect("serializable");
    format!("{:016x}", uav_env::fnv1a64(text.as_bytes()))
}

/// The meta-training runs and evaluations of a reproduction, with their typed settings
/// (what the jobs of its [`crate::plan::Plan`] run).
pub(crate) struct Stages {
    /// Meta-training runs: the four meta algorithms per seed, then Fig. 2b's.
    pub(crate) runs: Vec<MetaRun>,
    /// The main evaluations, Table I order.
    pub(crate) main: Vec<EvalJob>,
    /// Fig. 2a: (rows, evaluation).
    pub(crate) sizes: Vec<(usize, EvalJob)>,
    /// Fig. 2b: (train tasks, evaluation).
    pub(crate) counts: Vec<(usize, EvalJob)>,
    /// Fig. 2c: (λ, evaluation).
    pub(crate) lambdas: Vec<(f64, EvalJob)>,
}

impl Stages {
    /// Every evaluation, in report order.
    pub(crate) fn evals(&self) -> impl Iterator<Item = &EvalJob> {
        self.main
            .iter()
            .chain(self.sizes.iter().map(|(_, j)| j))
            .chain(self.counts.iter().map(|(_, j)| j))
            .chain(self.lambdas.iter().map(|(_, j)| j))
    }
}

/// The runs and evaluations of `c` laid out by `layout`.
pub(crate) fn stages(c: &ExperimentConfig, layout: &Layout) -> Result<Stages> {
    let jobs = 1;
    let data = layout.data.clone();
    let seeds = c.meta_test.seeds;
    let mut runs = Vec::new();
    let run_root = |a: Algorithm, n: usize| run_root(c, layout, a, n);
    for &a in Algorithm::ALL
        .iter()
        .filter(|a| a.is_meta() && c.evaluates(a.name()))
    {
        for s in 0..seeds {
            runs.push(MetaRun {
                algo: a,
                seed: s,
                tasks: c.data.train_tasks,
                data: train_data_dir(c, layout, s),
                dir: seed_dir(&run_root(a, c.data.train_tasks), s),
            });
        }
    }
    let f = &c.figures;
    let fig2b_counts: Vec<usize> = if f.enabled {
        f.task_counts
            .iter()
            .copied()
            .filter(|&n| n > 0 && n != c.data.train_tasks)
            .collect()
    } else {
        Vec::new()
    };
    let tasks_dir = |n: usize| run_root(Algorithm::MCtdeCqr, n);
    for &n in &fig2b_counts {
        for s in 0..seeds {
            runs.push(MetaRun {
                algo: Algorithm::MCtdeCqr,
                seed: s,
                tasks: n,
                data: train_data_dir(c, layout, s),
                dir: seed_dir(&tasks_dir(n), s),
            });
        }
    }
    let run_dir = |a: Algorithm| run_root(a, c.data.train_tasks);
    let init_of = |a: Algorithm| {
        if a.is_meta() {
            Init::Run(run_dir(a))
        } else {
            Init::Random
        }
    };
    let main = main_evals(c, layout, &data, &init_of, jobs)?;
    // An evaluation of Fig. 2: `a` from `init` on `data` (its first `rows` rows of each
    // task when set), evaluated after `fig2_epochs` only.
    let fig2 = |data: &Path,
                a: Algorithm,
                init: Init,
                rows: Option<usize>,
                name: String,
                variant: String|
     -> Result<EvalJob> {
        let learned = EvalAlgo::Learned(a);
        let mut cfg = eval_cfg(c, data, learned, init, (f.fig2_epochs, rows), jobs)?;
        cfg.eval_epochs = Some(vec![f.fig2_epochs]);
        Ok(layout.eval_job(name, &variant, a.name(), cfg))
    };
    let fig2a_algos = [Algorithm::MCtdeCqr, Algorithm::CtdeCqr];
    let mut sizes = Vec::new();
    let mut counts = Vec::new();
    let mut lambdas = Vec::new();
    if f.enabled {
        for &r in f.sizes.iter().filter(|&&r| r < c.full_rows()) {
            for &a in &fig2a_algos {
                let name = format!("eval {} on {r} rows", a.name().to_uppercase());
                let job = fig2(&data, a, init_of(a), Some(r), name, format!("size-{r}"))?;
                sizes.push((r, job));
            }
        }
        for &n in &fig2b_counts {
            let (a, init) = (Algorithm::MCtdeCqr, Init::Run(tasks_dir(n)));
            let name = format!("eval M-CTDE-CQR from {n} train tasks");
            counts.push((n, fig2(&data, a, init, None, name, format!("tasks-{n}"))?));
        }
        for &l in &f.lambdas {
            let ldata = lambda_data_dir(&layout.lambda_data, l);
            for &a in &fig2a_algos {
                let name = format!("eval {} at λ = {l}", a.name().to_uppercase());
                let job = fig2(&ldata, a, init_of(a), None, name, format!("lambda-{l}"))?;
                lambdas.push((l, job));
            }
        }
    }
    Ok(Stages {
        runs,
        main,
        sizes,
        counts,
        lambdas,
    })
}

/// The directory of algorithm `a`'s runs on the first `n` train tasks of `c` (its seed-K/
/// below it): keyed by the settings that make them under a keyed layout.
fn run_root(c: &ExperimentConfig, layout: &Layout, a: Algorithm, n: usize) -> PathBuf {
    let name = if n == c.data.train_tasks {
        a.name().to_string()
    } else {
        format!("tasks-{n}/{}", a.name())
    };
    if layout.keyed_runs {
        let l = loss_settings(c, a);
        let key = short_key(&(
            &c.data,
            c.seed,
            &c.learner.hidden,
            (l.convention, l.cql_weight, l.td_loss),
            &c.meta,
            n,
        ));
        layout
            .runs
            .join(format!("{}-{key}", name.replace('/', "-")))
    } else {
        layout.runs.join(name)
    }
}

/// The main evaluations of `c`: every evaluated algorithm of Table I from its init (a meta
/// run's θ or a random one), the CQR learners with their CVaR rows where the config asks.
fn main_evals(
    c: &ExperimentConfig,
    layout: &Layout,
    data: &Path,
    init_of: &dyn Fn(Algorithm) -> Init,
    jobs: usize,
) -> Result<Vec<EvalJob>> {
    let cvar: Vec<Risk> = c
        .meta_test
        .cvar_rows_beta
        .map(|beta| Risk::Cvar { beta })
        .into_iter()
        .collect();
    let mut main = Vec::new();
    for algo in main_algos().into_iter().filter(|a| c.evaluates(&a.slug())) {
        let init = match algo {
            EvalAlgo::Learned(a) => init_of(a),
            _ => Init::Random,
        };
        let mut cfg = eval_cfg(c, data, algo, init, (c.meta_test.curve_epochs, None), jobs)?;
        if let EvalAlgo::Learned(a) = algo
            && cvar_algos().contains(&a)
        {
            cfg.extra_risks = cvar.clone();
            cfg.extra_risks_epoch = c.meta_test.table_epoch;
        }
        main.push(layout.eval_job(format!("eval {}", algo.label()), "main", &algo.slug(), cfg));
    }
    Ok(main)
}

/// Every stage of a reproduction of `c` laid out by `layout`: (what, directory), in run
/// order (collections, meta-trainings, evaluations). Shows where a configuration's
/// stages live and which it shares (`ablation --list`).
pub fn stage_dirs(c: &ExperimentConfig, layout: &Layout) -> Result<Vec<(String, PathBuf)>> {
    let plan = stages(c, layout)?;
    let mut v = vec![("collect".to_string(), layout.data.clone())];
    if c.meta.train_tasks == TrainTaskDraw::PerSeed {
        for s in 0..c.meta_test.seeds {
            v.push((
                format!("collect seed {s}'s train tasks"),
                seed_data_dir(layout, s),
            ));
        }
    }
    if c.figures.enabled {
        for &l in &c.figures.lambdas {
            v.push((
                format!("collect λ = {l}"),
                lambda_data_dir(&layout.lambda_data, l),
            ));
        }
    }
    for r in &plan.runs {
        v.push((
            format!("meta-train {} seed {} ({} tasks)", r.algo, r.seed, r.tasks),
            r.dir.clone(),
        ));
    }
    for j in plan.evals() {
        v.push((j.name.clone(), j.spec.dir.clone()));
    }
    Ok(v)
}

// ---------------------------------------------------------------- config → job specs

/// One job of a reproduction as its config gives it, before the plan costs it.
#[derive(Debug, Clone)]
pub struct JobDraft {
    /// Stable, human-readable id (`collect/train-003`, `meta/m-ctde-cqr/seed-1`,
    /// `eval/main/i-cqr/seed-0`, `report`).
    pub id: String,
    /// Its name in the log.
    pub label: String,
    /// Files and directories it reads.
    pub inputs: Vec<PathBuf>,
    /// Ids of the jobs that must finish first (earlier in the list).
    pub deps: Vec<String>,
    /// What it runs.
    pub spec: JobSpec,
}

/// The collections of `c` under `layout`: the main one, then under `meta.train_tasks =
/// "per-seed"` one of each seed's own train tasks (the main one then holds the test tasks
/// only), then one per λ of the sweep.
fn collections(c: &ExperimentConfig, layout: &Layout) -> Result<Vec<Collection>> {
    let mut settings = collect_settings(c, 1)?;
    let per_seed = c.meta.train_tasks == TrainTaskDraw::PerSeed;
    if per_seed {
        settings.train_tasks = Some(0);
    }
    let main = collect_plan(&settings).context("the collection of the config")?;
    let mut v = Vec::new();
    if per_seed {
        for s in 0..c.meta_test.seeds {
            let mut own = collect_settings(c, 1)?;
            own.seed = uav_env::protocol::seed_train_collection_seed(c.seed, s);
            own.test_tasks = Some(0);
            v.push(Collection {
                prefix: format!("collect/seed-{s}"),
                label: format!("collect seed {s}"),
                dir: seed_data_dir(layout, s),
                plan: collect_plan(&own)
                    .with_context(|| format!("the collection of seed {s}'s train tasks"))?,
            });
        }
    }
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
                label: Manifest::lambda_source(k, l),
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

/// The collections and jobs of a reproduction of `c` laid out by `layout`, dependencies
/// before dependents, with `extra` Table I rows files (absolute paths) read by the report.
pub fn job_specs(
    c: &ExperimentConfig,
    layout: &Layout,
    extra: &[PathBuf],
) -> Result<(Vec<Collection>, Vec<JobDraft>)> {
    c.validate()?;
    let colls = collections(c, layout)?;
    let st = stages(c, layout)?;
    let env = colls[0].plan.config.clone();
    let mut jobs = collection_jobs(&colls);
    let manifest_of = |dir: &Path| -> Result<String> {
        colls
            .iter()
            .find(|c| c.dir == dir)
            .map(|c| format!("{}/manifest", c.prefix))
            .with_context(|| format!("no collection of the plan is in {}", dir.display()))
    };
    for r in &st.runs {
        jobs.push(JobDraft {
            id: meta_id(c, r),
            label: format!("meta-train {} seed {} ({} tasks)", r.algo, r.seed, r.tasks),
            inputs: vec![r.data.join("tasks.json")],
            deps: vec![manifest_of(&r.data)?],
            spec: JobSpec::MetaTrain(MetaTrainJob {
                algo: r.algo,
                seed: r.seed,
                tasks: r.tasks,
                data: r.data.clone(),
                dir: r.dir.clone(),
                config: meta_config(c, &env, r),
            }),
        });
    }
    let mut report_deps = Vec::new();
    let mut report_inputs = Vec::new();
    for e in st.evals() {
        let (spec, cfg) = (&e.spec, &e.spec.eval);
        for s in 0..cfg.seeds {
            let id = spec.seed_job_id(s);
            let mut deps = vec![manifest_of(&cfg.data)?];
            let mut inputs = vec![cfg.data.join("tasks.json")];
            if let (Init::Run(root), EvalAlgo::Learned(_)) = (&cfg.init, cfg.algo) {
                let dir = seed_dir(root, s);
                let r = st.runs.iter().find(|r| r.dir == dir).with_context(|| {
                    format!("{id}: no meta-training run writes {}", dir.display())
                })?;
                deps.push(meta_id(c, r));
                inputs.push(dir);
            }
            let job = spec.seed_job(s);
            report_inputs.push(job.seed_dir().join(crate::meta_test::ROWS_JSON));
            jobs.push(JobDraft {
                id: id.clone(),
                label: format!("{} seed {s}", e.name),
                inputs,
                deps,
                spec: JobSpec::Eval(job),
            });
            report_deps.push(id);
        }
    }
    let eval_ref = |e: &EvalJob| e.spec.clone();
    report_inputs.extend(extra.iter().cloned());
    let report = ReportJob {
        config: c.clone(),
        config_sha256: uav_env::manifest::sha256_hex(c.to_toml().as_bytes()),
        out: layout.out.clone(),
        data: layout.data.clone(),
        main: st.main.iter().map(eval_ref).collect(),
        sizes: st.sizes.iter().map(|(r, e)| (*r, eval_ref(e))).collect(),
        counts: st.counts.iter().map(|(n, e)| (*n, eval_ref(e))).collect(),
        lambdas: st.lambdas.iter().map(|(l, e)| (*l, eval_ref(e))).collect(),
        extra_rows: extra.to_vec(),
        inputs: report_inputs.clone(),
    };
    jobs.push(JobDraft {
        id: "report".into(),
        label: "table1, figures, report".into(),
        inputs: report_inputs,
        deps: report_deps,
        spec: JobSpec::Report(Box::new(report)),
    });
    Ok((colls, jobs))
}

/// The jobs of the collections: one per task, then each collection's manifest after its
/// tasks.
fn collection_jobs(colls: &[Collection]) -> Vec<JobDraft> {
    let mut jobs = Vec::new();
    for (ci, coll) in colls.iter().enumerate() {
        let mut ids = Vec::new();
        for (ei, e) in coll.plan.entries().enumerate() {
            let id = format!("{}/{}", coll.prefix, e.name);
            jobs.push(JobDraft {
                id: id.clone(),
                label: format!("{} {}", coll.label, e.name),
                inputs: Vec::new(),
                deps: Vec::new(),
                spec: JobSpec::CollectTask {
                    collection: ci,
                    entry: ei,
                },
            });
            ids.push(id);
        }
        jobs.push(JobDraft {
            id: format!("{}/manifest", coll.prefix),
            label: coll.label.clone(),
            inputs: coll
                .plan
                .entries()
                .map(|e| coll.dir.join(&e.file))
                .collect(),
            deps: ids,
            spec: JobSpec::CollectManifest { collection: ci },
        });
    }
    jobs
}
