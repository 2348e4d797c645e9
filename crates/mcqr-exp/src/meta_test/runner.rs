//! The fine-tune and evaluation of (task, seed) units on a pool of threads.

use std::borrow::Cow;
use std::path::Path;

use anyhow::{Context, Result, bail};
use cqr_learn::Algorithm;
use cqr_learn::{Checkpoint, Learner, LearnerConfig, Risk};
use uav_env::ScoreRow;
use uav_env::manifest::TestTask;
use uav_env::{Baseline, EnvConfig};

use super::config::{BaselineName, EvalAlgo, EvalConfig, check_eval, risk_label};
use super::init::load_inits;
use super::output::{EvalCost, EvalOutput};
use super::record::record_rollouts;
use crate::cost::Cost;
use crate::finetune::{FinetuneRows, FinetuneTarget};
use crate::hooks::Bar;
use crate::parallel::parallel_try_map;
use crate::refusal;
use crate::setting::Setting;

/// Greedy acting of a `cqr_learn::Policy` through the env's batched `Policy` trait.
pub struct NetPolicy(pub cqr_learn::Policy);

impl uav_env::Policy for NetPolicy {
    fn act(&mut self, obs: &[f32], actions: &mut [u32]) {
        let n = actions.len() / self.0.agents();
        // The env hands n × I × obs_dim observations, the shape the networks were built for.
        let a = self
            .0
            .act(obs, n)
            .expect("observation shape matches the networks");
        actions.copy_from_slice(&a);
    }
}

pub(crate) fn row_of(
    cfg: &EvalConfig,
    t: &TestTask,
    k: usize,
    s: usize,
    epoch: usize,
    loss: Option<f64>,
    m: &uav_env::EvalMetrics,
) -> ScoreRow {
    ScoreRow::from_metrics(
        &cfg.algo.label(),
        &t.name,
        k,
        t.task.lambda,
        s,
        epoch,
        loss,
        m,
    )
}

/// One (task, seed) unit: fine-tune and evaluate after every epoch.
pub(crate) fn run_job(
    cfg: &EvalConfig,
    env: &EnvConfig,
    t: &TestTask,
    k: usize,
    s: usize,
    init: Option<&Checkpoint>,
    bar: &dyn Bar,
) -> Result<(Vec<ScoreRow>, EvalCost)> {
    let mut cost = EvalCost {
        units: 1,
        ..EvalCost::default()
    };
    let seeds = uav_env::job_seeds(cfg.seed, k, s);
    let (train_seed, eval_seed) = (seeds.train, seeds.episodes);
    let mut rows = Vec::new();
    let algo = match cfg.algo {
        EvalAlgo::Baseline(b) => {
            let rows = vec![baseline_job(cfg, env, t, (k, s), b, &mut cost)?];
            bar.inc(1);
            return Ok((rows, cost));
        }
        EvalAlgo::Learned(a) => a,
        EvalAlgo::External => bail!("external rows are scored outside; nothing to evaluate"),
    };
    let mut learner = finetune_learner(cfg, env, algo, init, train_seed)?;
    // The episodes of the policy `risk` acts by, counted in `cost`.
    let episodes = |learner: &Learner, risk: Risk, cost: &mut EvalCost| {
        let (m, c) = Cost::measure(|| -> Result<uav_env::EvalMetrics> {
            let mut p = NetPolicy(cqr_learn::Policy::new(learner.online(), risk)?);
            Ok(uav_env::evaluate(
                env,
                &t.task,
                &mut p,
                cfg.episodes,
                eval_seed,
                cfg.cvar_level,
            )?)
        });
        cost.act += c;
        cost.episodes += cfg.episodes;
        m
    };
    let eval = |learner: &Learner, cost: &mut EvalCost| episodes(learner, cfg.risk, cost);
    let extra = |learner: &Learner,
                 epoch: usize,
                 loss: Option<f64>,
                 rows: &mut Vec<ScoreRow>,
                 cost: &mut EvalCost|
     -> Result<()> {
        if epoch != cfg.extra_risks_epoch {
            return Ok(());
        }
        for &risk in &cfg.extra_risks {
            let m = episodes(learner, risk, cost)?;
            let mut row = row_of(cfg, t, k, s, epoch, loss, &m);
            row.algo = risk_label(&cfg.algo.label(), risk);
            rows.push(row);
        }
        Ok(())
    };
    rows.push(row_of(cfg, t, k, s, 0, None, &eval(&learner, &mut cost)?));
    extra(&learner, 0, None, &mut rows, &mut cost)?;
    bar.inc(1);
    for epoch in 1..=cfg.finetune_epochs {
        let (st, c) = Cost::measure(|| learner.train_epoch(&t.data));
        cost.finetune += c;
        cost.epochs += 1;
        let loss = Some(st?.loss.total as f64);
        extra(&learner, epoch, loss, &mut rows, &mut cost)?;
        if !cfg.evaluates_at(epoch) {
            continue;
        }
        rows.push(row_of(
            cfg,
            t,
            k,
            s,
            epoch,
            loss,
            &eval(&learner, &mut cost)?,
        ));
        bar.inc(1);
    }
    if k == 0
        && s == 0
        && let Some(path) = &cfg.record
    {
        let mut p = NetPolicy(cqr_learn::Policy::new(learner.online(), cfg.risk)?);
        record_rollouts(env, &t.task, &mut p, cfg.record_episodes, eval_seed, path)?;
    }
    Ok((rows, cost))
}

/// The one evaluation of baseline `b` on task `t` (index and seed `(k, s)`), its cost in
/// `cost`; with `cfg.record`, job (0, 0) also records its rollouts.
fn baseline_job(
    cfg: &EvalConfig,
    env: &EnvConfig,
    t: &TestTask,
    (k, s): (usize, usize),
    b: BaselineName,
    cost: &mut EvalCost,
) -> Result<ScoreRow> {
    let seeds = uav_env::job_seeds(cfg.seed, k, s);
    let (train_seed, eval_seed) = (seeds.train, seeds.episodes);
    let b = match b {
        BaselineName::Rw => Baseline::Random,
        BaselineName::Det => Baseline::Det,
    };
    let mut p = b.build(env, &t.task, train_seed)?;
    let (m, c) = Cost::measure(|| {
        uav_env::evaluate(
            env,
            &t.task,
            p.as_mut(),
            cfg.episodes,
            eval_seed,
            cfg.cvar_level,
        )
    });
    (cost.act, cost.episodes) = (c, cfg.episodes);
    let row = row_of(cfg, t, k, s, 0, None, &m?);
    if k == 0
        && s == 0
        && let Some(path) = &cfg.record
    {
        let mut p = b.build(env, &t.task, train_seed)?;
        record_rollouts(
            env,
            &t.task,
            p.as_mut(),
            cfg.record_episodes,
            eval_seed,
            path,
        )?;
    }
    Ok(row)
}

/// The learner a job fine-tunes: `algo` under the evaluation's loss and optimiser settings,
/// from `init` (its shape checked against the env) or a random init of seed `train_seed`,
/// with its target network as `cfg.finetune_target` says.
fn finetune_learner(
    cfg: &EvalConfig,
    env: &EnvConfig,
    algo: Algorithm,
    init: Option<&Checkpoint>,
    train_seed: u64,
) -> Result<Learner> {
    let agents = env.uavs as usize;
    let mut lcfg = LearnerConfig::paper(algo, agents, env.obs_dim(), env.num_actions());
    lcfg.seed = train_seed;
    lcfg.loss.set_settings(cfg.loss);
    lcfg.adam_scope = cfg.finetune_optimiser.scope(algo);
    let learner = match init {
        None => {
            lcfg.net.hidden = cfg.hidden.clone();
            Learner::new(lcfg)?
        }
        Some(ck) => {
            // Hidden widths come from the checkpoint; everything else must match the env.
            let mut expected = lcfg.net.clone();
            expected.hidden = ck.header.net.hidden.clone();
            ck.check_shape(&expected, agents, Path::new("checkpoint"))
                .map_err(|e| refusal!(Setting::Init).caused_by(e))?;
            lcfg.net = ck.header.net.clone();
            let nets = ck.online_nets(&cqr_learn::train_device())?;
            Learner::with_nets(lcfg, nets)?
        }
    };
    with_finetune_target(learner, cfg.finetune_target, init, train_seed)
}

/// The fine-tune's target network at step 0 under `target` (see [`FinetuneTarget`]): the
/// learner's own copy of its online network, or an independent one — a random init drawn
/// from the job's named target seed for a random init, the checkpoint's target networks for
/// a run that saved them, and θ itself for a meta-training (which bootstraps from
/// stop-gradient θ and saves no other target).
pub fn with_finetune_target(
    mut learner: Learner,
    target: FinetuneTarget,
    init: Option<&Checkpoint>,
    train_seed: u64,
) -> Result<Learner> {
    if target == FinetuneTarget::Copy {
        return Ok(learner);
    }
    let device = cqr_learn::train_device();
    let nets = match init {
        None => Some(cqr_learn::AgentNets::init(
            &learner.config().net,
            learner.config().agents,
            uav_env::splitmix64(train_seed ^ uav_env::protocol::salt::FINETUNE_TARGET),
            &device,
        )?),
        Some(ck) => ck.target_nets(&device)?,
    };
    if let Some(t) = nets {
        learner.set_target(t);
    }
    Ok(learner)
}

/// The rows of the (task, seed) units of `seeds` on every task, on `cfg.threads` threads,
/// ordered by task, then seed (in `seeds` order), then epoch. Every job's numbers depend
/// on its task, its seed and the seed's init only.
/// The test tasks of an evaluation: loaded already (`[TestTask]`), or a verified collection
/// read one task per (task, seed) unit when the unit starts ([`uav_env::TestTasks`]), so
/// the memory of an evaluation does not grow with its number of tasks.
pub trait TaskSet: Sync {
    /// How many tasks.
    fn count(&self) -> usize;
    /// The name of task `k`.
    fn name(&self, k: usize) -> &str;
    /// Task `k` with its data.
    fn task(&self, k: usize) -> Result<Cow<'_, TestTask>>;
}

impl TaskSet for [TestTask] {
    fn count(&self) -> usize {
        self.len()
    }
    fn name(&self, k: usize) -> &str {
        &self[k].name
    }
    fn task(&self, k: usize) -> Result<Cow<'_, TestTask>> {
        Ok(Cow::Borrowed(&self[k]))
    }
}

impl TaskSet for uav_env::TestTasks {
    fn count(&self) -> usize {
        self.len()
    }
    fn name(&self, k: usize) -> &str {
        uav_env::TestTasks::name(self, k)
    }
    fn task(&self, k: usize) -> Result<Cow<'_, TestTask>> {
        Ok(Cow::Owned(self.load(k)?))
    }
}

/// The env config and test tasks of an evaluation: [`open_test_tasks`] of its collection,
/// with the rows its fine-tune trains on (`finetune_rows`: support + query, or the first
/// `support` rows of each task, which are its support split).
pub fn open_eval_tasks(cfg: &EvalConfig) -> Result<(EnvConfig, uav_env::TestTasks)> {
    let max_rows = match cfg.finetune_rows {
        FinetuneRows::SupportQuery => cfg.max_rows,
        FinetuneRows::Support => {
            let m = uav_env::Manifest::read(&cfg.data)
                .map_err(|e| refusal!(Setting::Data, format!(" {}: {e}", cfg.data.display())))?;
            if let Some(r) = cfg.max_rows
                && r > m.sizes.total()
            {
                // Let the collection's own check name the limit.
                return open_test_tasks(&cfg.data, cfg.max_tasks, Some(r));
            }
            cfg.finetune_rows.max_rows(cfg.max_rows, m.sizes.support)
        }
    };
    open_test_tasks(&cfg.data, cfg.max_tasks, max_rows)
}

/// A collection's env config and its test tasks, opened and every file verified, but
/// read one at a time by the evaluation ([`TaskSet`]).
pub fn open_test_tasks(
    dir: &Path,
    max_tasks: Option<usize>,
    max_rows: Option<usize>,
) -> Result<(EnvConfig, uav_env::TestTasks)> {
    let opened = uav_env::TestTasks::open(dir, max_tasks, max_rows)
        .and_then(|t| t.verify().map(|()| t))
        .map_err(|e| refusal!(Setting::Data, format!(" {}: {e}", dir.display())))?;
    Ok((opened.manifest().config.clone(), opened))
}

pub(crate) fn rows_of_seeds(
    cfg: &EvalConfig,
    env: &EnvConfig,
    tasks: &dyn TaskSet,
    seeds: &[usize],
    bar: &dyn Bar,
) -> Result<(Vec<ScoreRow>, EvalCost)> {
    check_eval(cfg)?;
    let inits = load_inits(cfg, seeds)?;
    let jobs: Vec<(usize, usize)> = (0..tasks.count())
        .flat_map(|k| (0..seeds.len()).map(move |i| (k, i)))
        .collect();
    let mut cost = EvalCost::default();
    let mut rows = Vec::new();
    for (r, c) in parallel_try_map(&jobs, cfg.threads, |_, &(k, i)| {
        let s = seeds[i];
        let what = || format!("{} on {} seed {s}", cfg.algo.label(), tasks.name(k));
        let task = tasks.task(k).with_context(what)?;
        run_job(cfg, env, &task, k, s, inits[i].as_ref(), bar).with_context(what)
    })? {
        rows.extend(r);
        cost += c;
    }
    Ok((rows, cost))
}

/// Runs an evaluation on already loaded tasks; `bar` advances once per evaluated epoch.
pub fn evaluate_tasks(
    cfg: &EvalConfig,
    env: &EnvConfig,
    tasks: &dyn TaskSet,
    bar: &dyn Bar,
) -> Result<EvalOutput> {
    let seeds: Vec<usize> = (0..cfg.seeds).collect();
    let (rows, cost) = rows_of_seeds(cfg, env, tasks, &seeds, bar)?;
    Ok(EvalOutput {
        cost,
        ..EvalOutput::of_rows(cfg, rows)
    })
}

/// The rows of one seed of an evaluation: every task fine-tuned and evaluated with seed
/// `seed` (one job of a plan, [`crate::plan`]). [`merge_seeds`] of every seed's rows is
/// [`evaluate_tasks`]'s output, bit for bit.
pub fn evaluate_seed(
    cfg: &EvalConfig,
    env: &EnvConfig,
    tasks: &dyn TaskSet,
    seed: usize,
    bar: &dyn Bar,
) -> Result<(Vec<ScoreRow>, EvalCost)> {
    if seed >= cfg.seeds {
        bail!(
            "seed {seed}: must be in 0..{} (the evaluation's seeds)",
            cfg.seeds
        );
    }
    rows_of_seeds(cfg, env, tasks, &[seed], bar)
}

/// The output of an evaluation from its per-seed rows (`per_seed[s]`: [`evaluate_seed`]
/// of seed s): rows reordered by task, then seed, as [`evaluate_tasks`] orders them.
pub fn merge_seeds(cfg: &EvalConfig, per_seed: Vec<Vec<ScoreRow>>) -> EvalOutput {
    let tasks = per_seed
        .iter()
        .flatten()
        .map(|r| r.task_index + 1)
        .max()
        .unwrap_or(0);
    let mut rows = Vec::with_capacity(per_seed.iter().map(Vec::len).sum());
    for k in 0..tasks {
        for seed_rows in &per_seed {
            rows.extend(seed_rows.iter().filter(|r| r.task_index == k).cloned());
        }
    }
    EvalOutput::of_rows(cfg, rows)
}
