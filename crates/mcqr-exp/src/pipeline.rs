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
//! Each stage is split into the jobs of a [`Plan`] (one dataset task, one meta-training
//! seed, one evaluation seed, the report; [`crate::plan`]), and [`reproduce`] is the local
//! executor of that plan: the same jobs that `mcqr-cli job` and the Ray executor run.
//! A job is reused when its marker (`stage.json`: its settings and the SHA-256 of its
//! outputs, written last) matches. A meta-training run's key also holds the SHA-256 of its
//! collection's `tasks.json`, and an evaluation's the marker of its collection and of the
//! run it starts from, so re-collected data or a re-run meta-training invalidate them.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, Result};
use cqr_learn::loss::{LossConvention, LossKind, TdLoss};
use cqr_learn::maml::{MetaConfig, TaskData};
use cqr_learn::{Algorithm, Risk};
use serde::{Deserialize, Serialize};
use uav_env::{EnvConfig, SplitSizes};

use crate::collect::CollectSettings;
use crate::config::ExperimentConfig;
use crate::finetune::FinetuneTarget;
use crate::hooks::Progress;
use crate::io::remove_stale_temps_under;
use crate::meta_test::{BaselineName, EvalAlgo, EvalConfig, EvalOutput, Init};
use crate::plan::{Executor, Plan};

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
pub fn collect_settings(c: &ExperimentConfig, jobs: usize) -> Result<CollectSettings> {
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
    s.jobs = jobs;
    Ok(s)
}

/// The train tasks of a finished collection, through its verified manifest.
pub fn load_train_tasks(data: &Path) -> Result<Vec<TaskData>> {
    let (_, sets) = uav_env::Manifest::load_train(data)
        .map_err(|e| anyhow::anyhow!("--data {}: {e}", data.display()))?;
    Ok(sets.into_iter().map(TaskData::from).collect())
}

/// One meta-training run to do.
#[derive(Debug, Clone)]
pub struct MetaRun {
    /// The meta algorithm.
    pub algo: Algorithm,
    /// Seed index.
    pub seed: usize,
    /// The first `tasks` train tasks.
    pub tasks: usize,
    /// Run directory.
    pub dir: PathBuf,
}

/// The loss settings of `algo` under `c`, with those its loss does not read at their
/// defaults (DQN reads neither α nor the quantile convention, CQL not the convention, CQR
/// not the TD loss of DQN/CQL), so that configurations differing only in a setting an
/// algorithm ignores share its stages, and a run's recorded config says what it used.
pub fn loss_settings(c: &ExperimentConfig, algo: Algorithm) -> (LossConvention, f64, TdLoss) {
    let l = &c.learner;
    match algo.loss_kind() {
        LossKind::Dqn => (LossConvention::default(), 1.0, l.td_loss),
        LossKind::Cql => (LossConvention::default(), l.alpha, l.td_loss),
        LossKind::QrDqn => (l.convention, 1.0, TdLoss::default()),
        LossKind::Cqr => (l.convention, l.alpha, TdLoss::default()),
    }
}

/// The meta-training settings of a run under a config.
pub fn meta_config(c: &ExperimentConfig, env: &EnvConfig, r: &MetaRun) -> MetaConfig {
    let mut cfg = MetaConfig::paper(r.algo, env.uavs as usize, env.obs_dim(), env.num_actions());
    cfg.learner.net.hidden = c.learner.hidden.clone();
    let (convention, alpha, td_loss) = loss_settings(c, r.algo);
    cfg.learner.loss.convention = convention;
    cfg.learner.loss.alpha = alpha;
    cfg.learner.loss.td_loss = td_loss;
    cfg.learner.seed =
        uav_env::splitmix64(c.seed ^ SEED_META_TRAIN ^ ((r.seed as u64) << 16) ^ r.tasks as u64);
    cfg.epochs = c.meta.epochs;
    cfg.tasks_per_epoch = c.meta.tasks_per_epoch.min(r.tasks);
    cfg.mode = c.meta.mode;
    cfg.budget = c.meta.budget;
    cfg.outer_loss = c.meta.outer_loss;
    cfg
}

/// The marker key of a meta-training run: its settings and its data (the SHA-256 of the
/// collection's `tasks.json`).
pub(crate) fn meta_key(cfg: &MetaConfig, data_sha256: &str) -> serde_json::Value {
    serde_json::json!({"meta": cfg, "data": data_sha256})
}

/// One evaluation to do.
#[derive(Debug, Clone)]
pub struct EvalJob {
    /// Its name in the log.
    pub name: String,
    /// Which evaluation of the protocol: `main`, `size-R`, `tasks-N` or `lambda-L`.
    pub variant: String,
    /// File-system name of the algorithm (`m-ctde-cqr`, `rw`).
    pub slug: String,
    /// Its output directory.
    pub dir: PathBuf,
    /// Its settings.
    pub cfg: EvalConfig,
}

/// All outputs of the evaluations, by purpose.
#[derive(Debug, Clone)]
pub struct Results {
    /// The configuration.
    pub config: ExperimentConfig,
    /// Main meta-test of every algorithm and baseline, Table I order; then the CVaR
    /// rows of the CQR learners (their rows split out of the same evaluations), then any
    /// extra rows (Python baselines).
    pub main: Vec<EvalOutput>,
    /// Fig. 2a: (rows, outputs of M-CTDE-CQR and CTDE-CQR).
    pub sizes: Vec<(usize, Vec<EvalOutput>)>,
    /// Fig. 2b: (train tasks, output; 0 = random init CTDE-CQR).
    pub task_counts: Vec<(usize, EvalOutput)>,
    /// Fig. 2c: (λ, outputs of M-CTDE-CQR and CTDE-CQR), in the config's λ order.
    pub lambdas: Vec<(f64, Vec<EvalOutput>)>,
    /// Wall seconds of this invocation.
    pub wall_s: f64,
}

/// An evaluation's settings under a config.
fn eval_cfg(
    c: &ExperimentConfig,
    data: &Path,
    algo: EvalAlgo,
    init: Init,
    epochs: usize,
    jobs: usize,
) -> Result<EvalConfig> {
    let mut e = EvalConfig::new(data.to_path_buf(), algo);
    e.init = init;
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
            (e.convention, e.cql_alpha, e.td_loss) = loss_settings(c, a);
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
    e.jobs = jobs;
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
}

/// A short stable key of a value's JSON (64-bit FNV-1a, hex): names directories of
/// shared stages.
pub fn short_key<T: Serialize>(v: &T) -> String {
    let text = serde_json::to_string(v).expect("serializable");
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for b in text.bytes() {
        h ^= b as u64;
        h = h.wrapping_mul(0x0100_0000_01b3);
    }
    format!("{h:016x}")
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
    // The directory of algorithm `a`'s runs on the first `n` train tasks (its seed-K/
    // below it).
    let run_root = |a: Algorithm, n: usize| -> PathBuf {
        let name = if n == c.data.train_tasks {
            a.name().to_string()
        } else {
            format!("tasks-{n}/{}", a.name())
        };
        if layout.keyed_runs {
            let key = short_key(&(
                &c.data,
                c.seed,
                &c.learner.hidden,
                loss_settings(c, a),
                &c.meta,
                n,
            ));
            layout
                .runs
                .join(format!("{}-{key}", name.replace('/', "-")))
        } else {
            layout.runs.join(name)
        }
    };
    for &a in Algorithm::ALL.iter().filter(|a| a.is_meta()) {
        for s in 0..seeds {
            runs.push(MetaRun {
                algo: a,
                seed: s,
                tasks: c.data.train_tasks,
                dir: run_root(a, c.data.train_tasks).join(format!("seed-{s}")),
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
                dir: tasks_dir(n).join(format!("seed-{s}")),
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
    let cvar: Vec<Risk> = c
        .meta_test
        .cvar_rows_beta
        .map(|beta| Risk::Cvar { beta })
        .into_iter()
        .collect();
    let mut main = Vec::new();
    for algo in main_algos() {
        let init = match algo {
            EvalAlgo::Learned(a) => init_of(a),
            _ => Init::Random,
        };
        let mut cfg = eval_cfg(c, &data, algo, init, c.meta_test.curve_epochs, jobs)?;
        if let EvalAlgo::Learned(a) = algo
            && cvar_algos().contains(&a)
        {
            cfg.extra_risks = cvar.clone();
            cfg.extra_risks_epoch = c.meta_test.table_epoch;
        }
        main.push(EvalJob {
            name: format!("eval {}", algo.label()),
            variant: "main".into(),
            slug: algo.slug(),
            dir: layout.eval_dir("main", &algo.slug(), &cfg),
            cfg,
        });
    }
    let fig2a_algos = [Algorithm::MCtdeCqr, Algorithm::CtdeCqr];
    let mut sizes = Vec::new();
    let mut counts = Vec::new();
    let mut lambdas = Vec::new();
    if f.enabled {
        for &r in f.sizes.iter().filter(|&&r| r < c.full_rows()) {
            for &a in &fig2a_algos {
                let mut cfg = eval_cfg(
                    c,
                    &data,
                    EvalAlgo::Learned(a),
                    init_of(a),
                    f.fig2_epochs,
                    jobs,
                )?;
                cfg.max_rows = Some(r);
                cfg.eval_epochs = Some(vec![f.fig2_epochs]);
                sizes.push((
                    r,
                    EvalJob {
                        name: format!("eval {} on {r} rows", a.name().to_uppercase()),
                        variant: format!("size-{r}"),
                        slug: a.name().into(),
                        dir: layout.eval_dir(&format!("size-{r}"), a.name(), &cfg),
                        cfg,
                    },
                ));
            }
        }
        for &n in &fig2b_counts {
            let mut cfg = eval_cfg(
                c,
                &data,
                EvalAlgo::Learned(Algorithm::MCtdeCqr),
                Init::Run(tasks_dir(n)),
                f.fig2_epochs,
                jobs,
            )?;
            cfg.eval_epochs = Some(vec![f.fig2_epochs]);
            counts.push((
                n,
                EvalJob {
                    name: format!("eval M-CTDE-CQR from {n} train tasks"),
                    variant: format!("tasks-{n}"),
                    slug: Algorithm::MCtdeCqr.name().into(),
                    dir: layout.eval_dir(&format!("tasks-{n}"), Algorithm::MCtdeCqr.name(), &cfg),
                    cfg,
                },
            ));
        }
        for &l in &f.lambdas {
            let ldata = lambda_data_dir(&layout.lambda_data, l);
            for &a in &fig2a_algos {
                let mut cfg = eval_cfg(
                    c,
                    &ldata,
                    EvalAlgo::Learned(a),
                    init_of(a),
                    f.fig2_epochs,
                    jobs,
                )?;
                cfg.eval_epochs = Some(vec![f.fig2_epochs]);
                lambdas.push((
                    l,
                    EvalJob {
                        name: format!("eval {} at λ = {l}", a.name().to_uppercase()),
                        variant: format!("lambda-{l}"),
                        slug: a.name().into(),
                        dir: layout.eval_dir(&format!("lambda-{l}"), a.name(), &cfg),
                        cfg,
                    },
                ));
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

/// Every stage of a reproduction of `c` laid out by `layout`: (what, directory), in run
/// order (collections, meta-trainings, evaluations). Shows where a configuration's
/// stages live and which it shares (`ablation --list`).
pub fn stage_dirs(c: &ExperimentConfig, layout: &Layout) -> Result<Vec<(String, PathBuf)>> {
    let plan = stages(c, layout)?;
    let mut v = vec![("collect".to_string(), layout.data.clone())];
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
        v.push((j.name.clone(), j.dir.clone()));
    }
    Ok(v)
}

/// Splits an evaluation with extra acting rules into one output per label (the main one
/// first), each with its own table at its own last epoch.
pub(crate) fn split_by_label(o: EvalOutput) -> Vec<EvalOutput> {
    let mut labels: Vec<String> = Vec::new();
    for r in &o.rows {
        if !labels.contains(&r.algo) {
            labels.push(r.algo.clone());
        }
    }
    if labels.len() <= 1 {
        return vec![o];
    }
    labels
        .iter()
        .map(|l| {
            let rows: Vec<_> = o.rows.iter().filter(|r| &r.algo == l).cloned().collect();
            let last = rows.iter().map(|r| r.epoch).max().unwrap_or(0);
            EvalOutput {
                config: o.config.clone(),
                table: crate::meta_test::table_row(l, &rows, last),
                rows,
                cost: Default::default(),
            }
        })
        .collect()
}

/// Runs the reproduction of `c` into `out` on `jobs` threads and writes its table,
/// figures and report: the plan of `c` ([`Plan::build`], paths relative to `out`) run by
/// the local executor [`run_locally`]. `extra` are further Table I rows (e.g. Python baselines scored on
/// the same episodes), shown after ours.
pub fn reproduce(
    c: &ExperimentConfig,
    out: &Path,
    jobs: usize,
    extra: &[PathBuf],
    progress: &dyn Progress,
) -> Result<Results> {
    let plan = Plan::build(c, &Layout::single(Path::new("")), extra)?;
    run_locally(&plan, out, jobs, progress)
}

/// Whether `name` is (case-insensitively) the label of a built-in Table I row: one of the
/// ten algorithms, a baseline (`RW`, `random`, `det`), either acting by CVaR
/// (`M-CTDE-CQR (CVaR 0.15)`).
pub fn is_builtin_row(name: &str) -> bool {
    let base = name.trim();
    let base = base
        .split_once(" (")
        .map_or(base, |(b, _)| b)
        .trim()
        .to_ascii_lowercase();
    ["rw", "random", "det", "external"].contains(&base.as_str())
        || cqr_learn::Algorithm::ALL.iter().any(|a| a.name() == base)
}

/// A rows file given with `--extra-rows`, read and checked: it exists, is one, and its
/// algorithm's name is not a built-in row's (the table would hold two rows of one name).
pub fn read_extra_rows(path: &Path) -> Result<uav_env::RowsFile> {
    let f = uav_env::RowsFile::read(path)
        .map_err(|e| anyhow::anyhow!("--extra-rows {}: {e}", path.display()))?;
    if is_builtin_row(&f.algo) {
        anyhow::bail!(
            "--extra-rows {}: its rows are named {:?}, the name of a built-in row; score them under another name (mcqr_env.score_policy(…, algo=\"py-…\"))",
            path.display(),
            uav_env::textfile::short(f.algo.clone())
        );
    }
    Ok(f)
}

/// Checks every `--extra-rows` file before anything is planned or run
/// ([`read_extra_rows`]); two files of one row name are refused too.
pub fn check_extra_rows(paths: &[PathBuf]) -> Result<()> {
    let mut names: Vec<String> = Vec::new();
    for p in paths {
        let f = read_extra_rows(p)?;
        let name = f.algo.to_ascii_lowercase();
        if names.contains(&name) {
            anyhow::bail!(
                "--extra-rows {}: a second rows file named {:?}",
                p.display(),
                f.algo
            );
        }
        names.push(name);
    }
    Ok(())
}

/// Table I rows from a rows file (`mcqr-score-rows`, e.g. a Python baseline scored with
/// `mcqr_env.score_policy`): refused unless it was scored on the collection in `data`
/// (the SHA-256 of its `tasks.json`), so its rows pair with ours unit by unit.
pub fn extra_rows(path: &Path, data: &Path, c: &ExperimentConfig) -> Result<EvalOutput> {
    let f = read_extra_rows(path)?;
    let (_, sha) = uav_env::Manifest::read_with_sha256(data).map_err(|e| anyhow::anyhow!("{e}"))?;
    if f.data_manifest_sha256 != sha {
        anyhow::bail!(
            "--extra-rows {}: scored on the collection whose tasks.json has SHA-256 {}, but this run's {} has {sha}; score it on this run's data (mcqr_env.score_policy(…, \"{}\"))",
            path.display(),
            f.data_manifest_sha256,
            data.join("tasks.json").display(),
            data.display()
        );
    }
    if let Some(r) = f.rows.iter().find(|r| r.epoch != 0) {
        anyhow::bail!(
            "--extra-rows {}: row of task {} seed {} has epoch {}; extra rows are scored without fine-tuning (epoch 0)",
            path.display(),
            r.task,
            r.seed,
            r.epoch
        );
    }
    let mut cfg = EvalConfig::new(data.to_path_buf(), EvalAlgo::External);
    cfg.finetune_epochs = 0;
    cfg.seeds = c.meta_test.seeds;
    cfg.episodes = c.meta_test.episodes;
    Ok(EvalOutput {
        config: cfg,
        table: crate::meta_test::table_row(&f.algo, &f.rows, 0),
        rows: f.rows,
        cost: Default::default(),
    })
}

/// [`reproduce`] with the stages where `layout` says (paths as given, relative to the
/// working directory).
pub fn reproduce_in(
    c: &ExperimentConfig,
    layout: &Layout,
    jobs: usize,
    extra: &[PathBuf],
    progress: &dyn Progress,
) -> Result<Results> {
    let plan = Plan::build(c, layout, extra)?;
    run_locally(&plan, Path::new(""), jobs, progress)
}

/// The local executor: every job of `plan` (paths under `root`) on `jobs` threads in
/// dependency order, finished jobs skipped, then the results. It first removes the
/// temporary files killed writers left in the plan's directories and writes `plan.json`
/// into the output directory, so the same plan can be continued job by job.
pub fn run_locally(
    plan: &Plan,
    root: &Path,
    jobs: usize,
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
    let exec = Executor::new(plan, root)?;
    plan.write(&out)?;
    progress.stages(plan.jobs.len());
    progress.line(&format!(
        "reproduce `{}` ({} train / {} test tasks, {}+{} transitions of `{}`, {} meta-epochs ({}, {}), loss convention {}, α {}, {} fine-tune epochs, {} episodes, {} seed(s)) into {}: {} jobs",
        c.name, c.data.train_tasks, c.data.test_tasks, c.data.support, c.data.query, c.data.behaviour,
        c.meta.epochs, c.meta.mode, c.meta.budget, c.learner.convention, c.learner.alpha,
        c.meta_test.curve_epochs, c.meta_test.episodes, c.meta_test.seeds, out.display(), plan.jobs.len()
    ));
    exec.run_all(jobs, progress)?;
    let mut res = exec.results()?;
    res.wall_s = started.elapsed().as_secs_f64();
    Ok(res)
}
