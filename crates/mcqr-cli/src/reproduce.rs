//! `mcqr-cli reproduce`: from nothing to the paper's Table I and figures in one command.
//!
//! Stages, each in its own directory of `--out` and each reused when already finished
//! there (a `stage.json` marker holding the stage's resolved settings is written last,
//! through a temporary file and a rename; a stage whose marker is missing or differs runs
//! again — meta-training continues from its last complete epoch):
//!
//! 1. `data/`: `collect` train and test tasks (its `tasks.json` is its marker).
//! 2. `runs/<algo>/seed-K/`: MAML meta-training of the four meta algorithms on the train
//!    tasks; `runs/tasks-N/m-ctde-cqr/seed-K/` for Fig. 2b (first N train tasks).
//! 3. `eval/main/<algo>/`: meta-test of all ten algorithms plus RW and det: fine-tune
//!    every test task from the meta-learned θ (meta algorithms) or a random init (the six
//!    others, SPEC §5) for `curve_epochs` epochs, evaluating after each; `eval/size-R/…`
//!    (Fig. 2a) and `eval/tasks-N/…` (Fig. 2b) likewise.
//! 4. The λ sweep of Fig. 2c: for each λ of the preset, `data-lambda/lambda-L/` holds the
//!    datasets of the first `lambda_tasks` test layouts (device cells, risk region) with λ
//!    set to L, collected like the test tasks (same behaviour, sizes and per-task seeds,
//!    through `collect --tasks-file`); `eval/lambda-L/<algo>/` holds the meta-test of
//!    M-CTDE-CQR (meta-learned θ) and CTDE-CQR (random init) on them, `fig2_epochs`
//!    epochs. Layouts and seeds are shared across λ, so the points differ in λ only.
//! 5. `table1.md`, `table1.csv`, `fig2c_lambda.csv`, `figures/*.png|svg`, `report.md`
//!    (always rewritten, cheap).
//!
//! An evaluation's marker also holds the marker of its collection and of the runs it
//! starts from, so re-collected data or a re-run meta-training invalidate it.

use std::ops::ControlFlow;
use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::Instant;

use anyhow::{Context, Result, bail};
use clap::{Args, Parser};
use cqr_learn::Algorithm;
use cqr_learn::maml::{EpochMetrics, MetaConfig, RunHooks, RunOptions, TaskData, meta_train};
use indicatif::{MultiProgress, ProgressBar};
use serde::{Deserialize, Serialize};
use uav_env::{Dataset, EnvConfig, Task, TaskList};

use crate::collect::CollectPlan;
use crate::eval::{
    EvalAlgo, EvalConfig, EvalOutput, Init, TestTask, evaluate_tasks, load_test_tasks,
    progress_bar, units, write_atomic, write_output,
};
use crate::presets::Preset;

/// Flags of `mcqr-cli reproduce`.
#[derive(Debug, Args)]
pub struct ReproduceArgs {
    /// Scale: `tiny` (seconds; a smoke test), `quick` (≤ 15 min on 2 cores), `medium` (the
    /// paper's data, episodes and seeds on 10 test tasks; ≈ 34 min) or `paper`
    /// (SPEC §5: 10 train tasks, 100 test tasks × 100 episodes, 100 meta-epochs).
    #[arg(long, value_name = "NAME", default_value = "quick")]
    preset: String,
    /// Seeds (overrides the preset's).
    #[arg(long, value_name = "N")]
    seeds: Option<usize>,
    /// Output directory (finished stages in it are reused).
    #[arg(long, value_name = "DIR", default_value = "reproduce-out")]
    out: PathBuf,
    /// Worker threads (results do not depend on it). Default: the number of cores.
    #[arg(long, value_name = "N")]
    jobs: Option<usize>,
}

/// The algorithms whose meta-test the main evaluation runs, in Table I order.
fn main_algos() -> Vec<EvalAlgo> {
    let mut v = vec![
        EvalAlgo::Baseline(crate::eval::BaselineName::Rw),
        EvalAlgo::Baseline(crate::eval::BaselineName::Det),
    ];
    v.extend(Algorithm::ALL.iter().map(|&a| EvalAlgo::Learned(a)));
    v
}

/// Marker of a finished stage: its settings, written last.
#[derive(Debug, Serialize, Deserialize)]
struct StageMarker {
    key: serde_json::Value,
    seconds: f64,
}

/// The key of the finished stage in `dir`, if any.
fn marker_key(dir: &Path) -> Option<serde_json::Value> {
    std::fs::read_to_string(dir.join("stage.json"))
        .ok()
        .and_then(|t| serde_json::from_str::<StageMarker>(&t).ok())
        .map(|m| m.key)
}

fn marker_matches(dir: &Path, key: &serde_json::Value) -> bool {
    marker_key(dir).is_some_and(|k| &k == key)
}

fn write_marker(dir: &Path, key: &serde_json::Value, seconds: f64) -> Result<()> {
    let m = StageMarker {
        key: key.clone(),
        seconds,
    };
    write_atomic(
        &dir.join("stage.json"),
        serde_json::to_string_pretty(&m)?.as_bytes(),
    )
}

/// The run's log: stage lines above the progress bars.
struct Log {
    bars: MultiProgress,
    overall: ProgressBar,
    reused: AtomicUsize,
    ran: AtomicUsize,
}

impl Log {
    fn line(&self, s: String) {
        // Printed through the bars so they are not torn; also to stdout when hidden.
        if self.bars.is_hidden() {
            println!("{s}");
        } else {
            let _ = self.bars.println(s);
        }
    }
    fn stage_done(&self, what: &str, reused: bool, secs: f64) {
        if reused {
            self.reused.fetch_add(1, Ordering::Relaxed);
        } else {
            self.ran.fetch_add(1, Ordering::Relaxed);
        }
        self.overall.inc(1);
        self.line(format!(
            "[{}/{}] {what}: {}",
            self.overall.position(),
            self.overall.length().unwrap_or(0),
            if reused {
                "reused".to_string()
            } else {
                format!("{secs:.1} s")
            }
        ));
    }
    fn bar(&self, len: u64, prefix: &str) -> ProgressBar {
        self.bars.add(progress_bar(len, prefix))
    }
}

/// Clap wrapper to build `collect`'s flags the way the command line does.
#[derive(Parser)]
struct CollectCli {
    #[command(flatten)]
    args: crate::collect::CollectArgs,
}

/// Stage 1: the datasets.
fn stage_collect(p: &Preset, out: &Path, jobs: usize, log: &Log) -> Result<()> {
    let dir = out.join("data");
    let key = serde_json::json!({"train": p.train_tasks, "test": p.test_tasks, "support": p.support,
        "query": p.query, "behaviour": p.behaviour, "seed": p.seed});
    if dir.join("tasks.json").is_file() && marker_matches(&dir, &key) {
        log.stage_done("collect", true, 0.0);
        return Ok(());
    }
    let t = Instant::now();
    run_collect(p, &dir, p.train_tasks, p.test_tasks, &[], jobs).context("stage collect")?;
    write_marker(&dir, &key, t.elapsed().as_secs_f64())?;
    log.stage_done("collect", false, t.elapsed().as_secs_f64());
    Ok(())
}

/// Runs `mcqr-cli collect` into `dir` with the preset's sizes, behaviour and seed, as
/// the command line would (`extra`: further flags).
fn run_collect(
    p: &Preset,
    dir: &Path,
    train: usize,
    test: usize,
    extra: &[String],
    jobs: usize,
) -> Result<()> {
    let mut argv: Vec<String> = [
        "collect",
        "--train-tasks",
        &train.to_string(),
        "--test-tasks",
        &test.to_string(),
        "--support",
        &p.support.to_string(),
        "--query",
        &p.query.to_string(),
        "--behaviour",
        &p.behaviour,
        "--seed",
        &p.seed.to_string(),
        "--jobs",
        &jobs.to_string(),
        "--out",
        &dir.display().to_string(),
        // An interrupted or outdated collection is replaced.
        "--force",
    ]
    .iter()
    .map(|s| s.to_string())
    .collect();
    argv.extend(extra.iter().cloned());
    let cli = CollectCli::try_parse_from(&argv).context("building collect's flags")?;
    crate::collect::run(cli.args)
}

/// Directory of the λ sweep's datasets for `lambda`.
fn lambda_data_dir(out: &Path, lambda: f64) -> PathBuf {
    out.join("data-lambda").join(format!("lambda-{lambda}"))
}

/// Stage 4a: the datasets of one λ of the sweep: the first `lambda_tasks` test tasks of
/// the main collection with λ replaced. `collect --tasks-file` derives each task's data
/// seed from `--seed` and the task's index exactly as the main collection does, so with a
/// behaviour that ignores λ the datasets differ from the test tasks' in their rewards only.
fn stage_collect_lambda(
    p: &Preset,
    plan: &CollectPlan,
    lambda: f64,
    dir: &Path,
    jobs: usize,
    log: &Log,
) -> Result<()> {
    let what = format!("collect λ = {lambda}");
    let Some(layouts) = plan.test.get(..p.lambda_tasks) else {
        bail!(
            "preset {}: lambda_tasks {} > the {} test tasks of the collection",
            p.name,
            p.lambda_tasks,
            plan.test.len()
        );
    };
    let tasks: Vec<Task> = layouts
        .iter()
        .map(|e| Task {
            lambda,
            ..e.task.clone()
        })
        .collect();
    let key = serde_json::json!({"lambda": lambda, "tasks": tasks, "config": plan.config,
        "support": p.support, "query": p.query, "behaviour": p.behaviour, "seed": p.seed});
    if dir.join("tasks.json").is_file() && marker_matches(dir, &key) {
        log.stage_done(&what, true, 0.0);
        return Ok(());
    }
    let t = Instant::now();
    // The tasks and the collection's env config, as the files `collect` reads.
    let tasks_file = dir.join("sweep-tasks.json");
    let config_file = dir.join("sweep-env.json");
    write_atomic(
        &tasks_file,
        serde_json::to_string_pretty(&TaskList { tasks })?.as_bytes(),
    )?;
    write_atomic(&config_file, plan.config.to_json_string().as_bytes())?;
    let extra = [
        "--tasks-file".to_string(),
        tasks_file.display().to_string(),
        "--config".to_string(),
        config_file.display().to_string(),
    ];
    run_collect(p, dir, 0, p.lambda_tasks, &extra, jobs).with_context(|| what.clone())?;
    write_marker(dir, &key, t.elapsed().as_secs_f64())?;
    log.stage_done(&what, false, t.elapsed().as_secs_f64());
    Ok(())
}

fn read_plan(data: &Path) -> Result<CollectPlan> {
    let manifest = data.join("tasks.json");
    serde_json::from_str(
        &std::fs::read_to_string(&manifest)
            .with_context(|| format!("reading {}", manifest.display()))?,
    )
    .with_context(|| format!("parsing {}", manifest.display()))
}

fn load_train_tasks(data: &Path) -> Result<(EnvConfig, Vec<TaskData>)> {
    let plan = read_plan(data)?;
    let tasks = plan
        .train
        .iter()
        .map(|e| {
            let path = data.join(&e.file);
            Dataset::read(&path)
                .with_context(|| format!("reading {}", path.display()))
                .map(TaskData::from)
        })
        .collect::<Result<Vec<_>>>()?;
    Ok((plan.config, tasks))
}

/// One meta-training run to do.
#[derive(Debug, Clone)]
struct MetaRun {
    algo: Algorithm,
    seed: usize,
    tasks: usize,
    dir: PathBuf,
}

struct BarHooks<'a>(&'a ProgressBar);

impl RunHooks for BarHooks<'_> {
    fn on_start(&mut self, done: usize, _total: usize) {
        self.0.inc(done as u64);
    }
    fn on_epoch(&mut self, _m: &EpochMetrics) -> ControlFlow<()> {
        self.0.inc(1);
        ControlFlow::Continue(())
    }
}

fn meta_config(p: &Preset, env: &EnvConfig, r: &MetaRun) -> MetaConfig {
    let mut cfg = MetaConfig::paper(r.algo, env.uavs as usize, env.obs_dim(), env.num_actions());
    cfg.learner.net.hidden = p.hidden.clone();
    cfg.learner.seed =
        uav_env::splitmix64(p.seed ^ 0x6d65_7461 ^ ((r.seed as u64) << 16) ^ r.tasks as u64);
    cfg.epochs = p.meta_epochs;
    cfg.tasks_per_epoch = p.tasks_per_epoch.min(r.tasks);
    cfg.mode = p.meta_mode;
    cfg
}

/// Stage 2: every meta-training run, on worker threads (each run is single-threaded).
fn stage_meta(
    p: &Preset,
    env: &EnvConfig,
    train: &[TaskData],
    runs: &[MetaRun],
    jobs: usize,
    log: &Log,
) -> Result<()> {
    let todo: Vec<&MetaRun> = runs
        .iter()
        .filter(|r| {
            let key = serde_json::to_value(meta_config(p, env, r)).expect("serializable");
            let done = marker_matches(&r.dir, &key);
            if done {
                log.stage_done(
                    &format!("meta-train {} seed {} ({} tasks)", r.algo, r.seed, r.tasks),
                    true,
                    0.0,
                );
            }
            !done
        })
        .collect();
    if todo.is_empty() {
        return Ok(());
    }
    let bar = log.bar((todo.len() * p.meta_epochs) as u64, "meta-train");
    let next = AtomicUsize::new(0);
    let first_error: Mutex<Option<anyhow::Error>> = Mutex::new(None);
    std::thread::scope(|s| {
        for _ in 0..jobs.min(todo.len()) {
            s.spawn(|| {
                loop {
                    let k = next.fetch_add(1, Ordering::Relaxed);
                    let Some(r) = todo.get(k) else { break };
                    if first_error.lock().expect("no panic holds it").is_some() {
                        break;
                    }
                    let t = Instant::now();
                    let cfg = meta_config(p, env, r);
                    let what = format!("meta-train {} seed {} ({} tasks)", r.algo, r.seed, r.tasks);
                    let res = (|| -> Result<()> {
                        let tasks = &train[..r.tasks];
                        let resume = r.dir.join("config.json").is_file();
                        let mut hooks = BarHooks(&bar);
                        let first = meta_train(
                            &cfg,
                            tasks,
                            &RunOptions::new(&r.dir).resuming(resume),
                            &mut hooks,
                        );
                        if first.is_err() && resume {
                            // A run of other settings: start it over.
                            std::fs::remove_dir_all(&r.dir)
                                .with_context(|| format!("clearing {}", r.dir.display()))?;
                            meta_train(&cfg, tasks, &RunOptions::new(&r.dir), &mut hooks)?;
                        } else {
                            first?;
                        }
                        write_marker(
                            &r.dir,
                            &serde_json::to_value(&cfg)?,
                            t.elapsed().as_secs_f64(),
                        )
                    })()
                    .with_context(|| what.clone());
                    match res {
                        Ok(()) => log.stage_done(&what, false, t.elapsed().as_secs_f64()),
                        Err(e) => {
                            first_error
                                .lock()
                                .expect("no panic holds it")
                                .get_or_insert(e);
                            break;
                        }
                    }
                }
            });
        }
    });
    bar.finish_and_clear();
    match first_error.into_inner().expect("no panic holds it") {
        Some(e) => Err(e),
        None => Ok(()),
    }
}

/// One evaluation to do.
struct EvalJob {
    name: String,
    dir: PathBuf,
    cfg: EvalConfig,
}

/// Stage 3: one evaluation (all cores across its tasks × seeds), or its finished output.
fn stage_eval(job: &EvalJob, env: &EnvConfig, tasks: &[TestTask], log: &Log) -> Result<EvalOutput> {
    // The markers of the runs it starts from are part of its key: a re-run meta-training
    // invalidates the evaluations of its networks.
    let inits: Vec<Option<String>> = match &job.cfg.init {
        Init::Random => Vec::new(),
        Init::Run(dir) => (0..job.cfg.seeds)
            .map(|s| std::fs::read_to_string(dir.join(format!("seed-{s}")).join("stage.json")).ok())
            .collect(),
    };
    let key = serde_json::json!({"eval": serde_json::to_value(&job.cfg)?, "inits": inits,
        "data": marker_key(&job.cfg.data)});
    if marker_matches(&job.dir, &key)
        && let Ok(text) = std::fs::read_to_string(job.dir.join("metrics.json"))
        && let Ok(o) = serde_json::from_str::<EvalOutput>(&text)
    {
        log.stage_done(&job.name, true, 0.0);
        return Ok(o);
    }
    let t = Instant::now();
    let bar = log.bar(units(&job.cfg, tasks.len()), &job.name);
    let o = evaluate_tasks(&job.cfg, env, tasks, &bar).with_context(|| job.name.clone())?;
    bar.finish_and_clear();
    write_output(&job.dir, &o)?;
    write_marker(&job.dir, &key, t.elapsed().as_secs_f64())?;
    log.stage_done(&job.name, false, t.elapsed().as_secs_f64());
    Ok(o)
}

/// All outputs of the evaluations, by purpose.
pub struct Results {
    /// The preset.
    pub preset: Preset,
    /// Main meta-test of every algorithm and baseline, Table I order.
    pub main: Vec<EvalOutput>,
    /// Fig. 2a: (rows, outputs of M-CTDE-CQR and CTDE-CQR).
    pub sizes: Vec<(usize, Vec<EvalOutput>)>,
    /// Fig. 2b: (train tasks, output; 0 = random init CTDE-CQR).
    pub task_counts: Vec<(usize, EvalOutput)>,
    /// Fig. 2c: (λ, outputs of M-CTDE-CQR and CTDE-CQR), in the preset's λ order.
    pub lambdas: Vec<(f64, Vec<EvalOutput>)>,
}

fn eval_cfg(
    p: &Preset,
    data: &Path,
    algo: EvalAlgo,
    init: Init,
    epochs: usize,
    jobs: usize,
) -> EvalConfig {
    let mut c = EvalConfig::new(data.to_path_buf(), algo);
    c.init = init;
    c.finetune_epochs = if matches!(algo, EvalAlgo::Baseline(_)) {
        0
    } else {
        epochs
    };
    c.episodes = p.episodes;
    c.seeds = p.seeds;
    c.seed = p.seed;
    c.hidden = p.hidden.clone();
    c.jobs = jobs;
    c
}

/// Runs `mcqr-cli reproduce`.
pub fn run(args: ReproduceArgs) -> Result<()> {
    let mut p = Preset::named(&args.preset)?;
    if let Some(s) = args.seeds {
        p.seeds = s;
    }
    p.validate()?;
    let jobs = match args.jobs {
        Some(0) => bail!("--jobs 0: must be ≥ 1"),
        Some(j) => j,
        None => crate::eval::default_jobs(),
    };
    let out = args.out;
    std::fs::create_dir_all(&out).with_context(|| format!("creating {}", out.display()))?;
    write_atomic(
        &out.join("config.json"),
        serde_json::to_string_pretty(&p)?.as_bytes(),
    )?;
    let started = Instant::now();

    // ---- plan every stage, so the overall bar knows its length ----
    let data = out.join("data");
    let meta_algos: Vec<Algorithm> = Algorithm::ALL
        .iter()
        .copied()
        .filter(|a| a.is_meta())
        .collect();
    let mut runs = Vec::new();
    for &a in &meta_algos {
        for s in 0..p.seeds {
            runs.push(MetaRun {
                algo: a,
                seed: s,
                tasks: p.train_tasks,
                dir: out.join("runs").join(a.name()).join(format!("seed-{s}")),
            });
        }
    }
    let fig2b_counts: Vec<usize> = p
        .task_counts
        .iter()
        .copied()
        .filter(|&n| n > 0 && n != p.train_tasks)
        .collect();
    for &n in &fig2b_counts {
        for s in 0..p.seeds {
            runs.push(MetaRun {
                algo: Algorithm::MCtdeCqr,
                seed: s,
                tasks: n,
                dir: out
                    .join("runs")
                    .join(format!("tasks-{n}"))
                    .join(Algorithm::MCtdeCqr.name())
                    .join(format!("seed-{s}")),
            });
        }
    }
    let run_dir = |a: Algorithm| out.join("runs").join(a.name());
    let mut main_jobs = Vec::new();
    for algo in main_algos() {
        let init = match algo {
            EvalAlgo::Learned(a) if a.is_meta() => Init::Run(run_dir(a)),
            _ => Init::Random,
        };
        main_jobs.push(EvalJob {
            name: format!("eval {}", algo.label()),
            dir: out.join("eval").join("main").join(algo.slug()),
            cfg: eval_cfg(&p, &data, algo, init, p.curve_epochs, jobs),
        });
    }
    let fig2a_algos = [Algorithm::MCtdeCqr, Algorithm::CtdeCqr];
    let sizes: Vec<usize> = p
        .sizes
        .iter()
        .copied()
        .filter(|&r| r < p.full_rows())
        .collect();
    let mut size_jobs = Vec::new();
    for &r in &sizes {
        for &a in &fig2a_algos {
            let init = if a.is_meta() {
                Init::Run(run_dir(a))
            } else {
                Init::Random
            };
            let mut cfg = eval_cfg(&p, &data, EvalAlgo::Learned(a), init, p.fig2_epochs, jobs);
            cfg.max_rows = Some(r);
            size_jobs.push((
                r,
                EvalJob {
                    name: format!("eval {} on {r} rows", a.name().to_uppercase()),
                    dir: out.join("eval").join(format!("size-{r}")).join(a.name()),
                    cfg,
                },
            ));
        }
    }
    let mut count_jobs = Vec::new();
    for &n in &fig2b_counts {
        let init = Init::Run(
            out.join("runs")
                .join(format!("tasks-{n}"))
                .join(Algorithm::MCtdeCqr.name()),
        );
        count_jobs.push((
            n,
            EvalJob {
                name: format!("eval M-CTDE-CQR from {n} train tasks"),
                dir: out
                    .join("eval")
                    .join(format!("tasks-{n}"))
                    .join(Algorithm::MCtdeCqr.name()),
                cfg: eval_cfg(
                    &p,
                    &data,
                    EvalAlgo::Learned(Algorithm::MCtdeCqr),
                    init,
                    p.fig2_epochs,
                    jobs,
                ),
            },
        ));
    }
    // Fig. 2c: per λ one collection and the two methods of Fig. 2a on it.
    let mut lambda_jobs = Vec::new();
    for &l in &p.lambdas {
        let ldata = lambda_data_dir(&out, l);
        for &a in &fig2a_algos {
            let init = if a.is_meta() {
                Init::Run(run_dir(a))
            } else {
                Init::Random
            };
            lambda_jobs.push((
                l,
                EvalJob {
                    name: format!("eval {} at λ = {l}", a.name().to_uppercase()),
                    dir: out.join("eval").join(format!("lambda-{l}")).join(a.name()),
                    cfg: eval_cfg(&p, &ldata, EvalAlgo::Learned(a), init, p.fig2_epochs, jobs),
                },
            ));
        }
    }
    let total = 1
        + runs.len()
        + main_jobs.len()
        + size_jobs.len()
        + count_jobs.len()
        + p.lambdas.len()
        + lambda_jobs.len()
        + 1;
    let bars = MultiProgress::new();
    let overall = bars.add(progress_bar(total as u64, &format!("reproduce {}", p.name)));
    let log = Log {
        bars,
        overall,
        reused: AtomicUsize::new(0),
        ran: AtomicUsize::new(0),
    };
    log.line(format!(
        "reproduce --preset {} ({} train / {} test tasks, {}+{} transitions, {} meta-epochs, {} fine-tune epochs, {} episodes, {} seed(s), λ sweep {:?} × {} layout(s)) into {}",
        p.name, p.train_tasks, p.test_tasks, p.support, p.query, p.meta_epochs, p.curve_epochs, p.episodes, p.seeds, p.lambdas, p.lambda_tasks, out.display()
    ));

    // ---- 1. collect (and the λ sweep's datasets, cheap next to the rest) ----
    stage_collect(&p, &out, jobs, &log)?;
    let plan = read_plan(&data)?;
    for &l in &p.lambdas {
        stage_collect_lambda(&p, &plan, l, &lambda_data_dir(&out, l), jobs, &log)?;
    }
    drop(plan);
    let (env, train) = load_train_tasks(&data)?;

    // ---- 2. meta-train ----
    stage_meta(&p, &env, &train, &runs, jobs, &log)?;
    drop(train);

    // ---- 3. meta-test ----
    let (env, tasks) = load_test_tasks(&data, None, None)?;
    let main = main_jobs
        .iter()
        .map(|j| stage_eval(j, &env, &tasks, &log))
        .collect::<Result<Vec<_>>>()?;
    let mut by_size: Vec<(usize, Vec<EvalOutput>)> = Vec::new();
    for &r in &sizes {
        let (_, t) = load_test_tasks(&data, None, Some(r))?;
        let outs = size_jobs
            .iter()
            .filter(|(rr, _)| *rr == r)
            .map(|(_, j)| stage_eval(j, &env, &t, &log))
            .collect::<Result<Vec<_>>>()?;
        by_size.push((r, outs));
    }
    let mut task_counts = Vec::new();
    for (n, j) in &count_jobs {
        task_counts.push((*n, stage_eval(j, &env, &tasks, &log)?));
    }
    drop(tasks);
    let mut by_lambda: Vec<(f64, Vec<EvalOutput>)> = Vec::new();
    for &l in &p.lambdas {
        let (lenv, t) = load_test_tasks(&lambda_data_dir(&out, l), None, None)?;
        let outs = lambda_jobs
            .iter()
            .filter(|(ll, _)| *ll == l)
            .map(|(_, j)| stage_eval(j, &lenv, &t, &log))
            .collect::<Result<Vec<_>>>()?;
        by_lambda.push((l, outs));
    }

    // ---- 5. table, figures, report ----
    let t = Instant::now();
    let results = Results {
        preset: p.clone(),
        main,
        sizes: by_size,
        task_counts,
        lambdas: by_lambda,
    };
    crate::report::write_all(&out, &results, started.elapsed().as_secs_f64())?;
    log.stage_done("table1, figures, report", false, t.elapsed().as_secs_f64());
    log.overall.finish_and_clear();
    println!(
        "reproduce --preset {}: {} stage(s) ran, {} reused, {:.1} s; see {}/report.md",
        p.name,
        log.ran.load(Ordering::Relaxed),
        log.reused.load(Ordering::Relaxed),
        started.elapsed().as_secs_f64(),
        out.display()
    );
    Ok(())
}
