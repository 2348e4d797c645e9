//! The cost model of a plan: each job's estimated seconds on one core of the reference
//! machine, from its spec.
//!
//! A collection task costs its simulated steps times the per-step cost of its behaviour
//! (online DQN: 1.12 ms per env step with its gradient step; cheap behaviours 2 µs per
//! transition); a meta-training seed its epochs × tasks per epoch × 64-row minibatches of
//! support + query × the cost of one gradient step of its loss (CQR 2.8 ms, DQN/CQL 1.3 ms
//! for the paper network and 2 UAVs, scaled by the network's multiply-adds and the number
//! of UAVs) × 2 for the finite-difference HVP; an evaluation seed per test task its
//! fine-tune epochs × minibatches × step cost plus its evaluated epochs × episodes × steps
//! × 6.5 µs per greedy action; every job 0.2 s of start-up. Good enough to start the
//! longest chains first, not a prediction: `plan.json` records these costs, and the order
//! they give the jobs is all they do there.
//!
//! **Predictions** ([`Calibration`]): the same model split into its parts ([`breakdown`]:
//! collection, meta-training, fine-tuning and episodes, the last three by network head,
//! quantile or scalar) with one factor per part, fitted on the thread-CPU seconds that a
//! finished run's jobs recorded in their profiles ([`Calibration::fit`]), for the CPU kind
//! that run named. The factors only rescale predictions; the plan's costs stay as above.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use cqr_learn::Algorithm;
use cqr_learn::maml::{MetaBudget, MetaConfig, MetaGradMode};
use uav_env::{Behaviour, EnvConfig};

use super::graph::{Job, Plan};
use crate::collect::{CollectPlan, Collection};
use crate::config::ExperimentConfig;
use crate::meta_test::{EvalAlgo, EvalConfig};
use crate::spec::{JobKind, JobSpec};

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

/// Estimated seconds of the job `spec` of a plan of `c` whose main collection has
/// environment `env`.
pub(crate) fn cost(
    c: &ExperimentConfig,
    env: &EnvConfig,
    colls: &[Collection],
    spec: &JobSpec,
) -> f64 {
    match spec {
        JobSpec::CollectTask { collection, .. } => colls
            .get(*collection)
            .map_or(JOB_BASE_S, |k| collect_cost(&k.plan)),
        JobSpec::CollectManifest { collection } => {
            JOB_BASE_S
                + 0.02
                    * colls
                        .get(*collection)
                        .map_or(0, |k| k.plan.entries().count()) as f64
        }
        JobSpec::MetaTrain(j) => meta_cost(c, env, &j.config),
        JobSpec::Eval(j) => {
            let tasks = colls
                .iter()
                .find(|k| k.dir == j.eval.data)
                .map_or(c.data.test_tasks, |k| k.plan.test.len());
            eval_cost(c, env, &j.eval, tasks)
        }
        JobSpec::Report(_) => JOB_BASE_S + 2.0,
    }
}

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
    JOB_BASE_S + collect_work(plan)
}

/// [`collect_cost`] less the job's fixed start-up.
fn collect_work(plan: &CollectPlan) -> f64 {
    match &plan.behaviour {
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

fn meta_cost(c: &ExperimentConfig, env: &EnvConfig, cfg: &MetaConfig) -> f64 {
    JOB_BASE_S + meta_work(c, env, cfg)
}

/// [`meta_cost`] less the job's fixed start-up.
fn meta_work(c: &ExperimentConfig, env: &EnvConfig, cfg: &MetaConfig) -> f64 {
    let rows = match cfg.budget {
        MetaBudget::Minibatch => 128.0,
        _ => (c.data.support + c.data.query) as f64,
    };
    let hvp = match cfg.mode {
        MetaGradMode::FirstOrder => 1.0,
        _ => 2.0,
    };
    cfg.epochs as f64
        * cfg.tasks_per_epoch as f64
        * (rows / 64.0)
        * step_s(c, env, cfg.learner.algorithm)
        * hvp
}

fn eval_cost(c: &ExperimentConfig, env: &EnvConfig, cfg: &EvalConfig, tasks: usize) -> f64 {
    let per_task = match eval_per_task(c, env, cfg) {
        EvalPerTask::Learned {
            finetune, episodes, ..
        } => finetune + episodes,
        EvalPerTask::Baseline(s) => s,
    };
    JOB_BASE_S + tasks as f64 * per_task
}

/// Seconds per test task of an evaluation seed.
enum EvalPerTask {
    /// A learner: its fine-tune and its evaluated epochs' episodes.
    Learned {
        finetune: f64,
        episodes: f64,
        head: Head,
    },
    /// A baseline's episodes.
    Baseline(f64),
}

fn eval_per_task(c: &ExperimentConfig, env: &EnvConfig, cfg: &EvalConfig) -> EvalPerTask {
    let rows = cfg
        .finetune_rows
        .max_rows(cfg.max_rows, c.data.support)
        .unwrap_or(c.full_rows()) as f64;
    let steps = (cfg.episodes * env.episode_len as usize) as f64;
    match cfg.algo {
        EvalAlgo::Learned(a) => {
            let evals = cfg.evaluated_epochs().len() + cfg.extra_risks.len();
            let act = ACT_S * net_scale(&cfg.hidden, env.obs_dim(), env.num_actions() * 8);
            EvalPerTask::Learned {
                finetune: cfg.finetune_epochs as f64 * (rows / 64.0) * step_s(c, env, a),
                episodes: evals as f64 * steps * act,
                head: Head::of(a),
            }
        }
        _ => EvalPerTask::Baseline(steps * 1e-6),
    }
}

/// The network head of a learner: quantiles (QR-DQN, CQR: 8 per action) or one value per
/// action (DQN, CQL).
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum Head {
    /// 8 quantiles per action (the CQR learners).
    Quantile,
    /// One value per action (DQN, CQL).
    Scalar,
}

impl Head {
    fn of(a: Algorithm) -> Head {
        if matches!(
            a.loss_kind(),
            cqr_learn::loss::LossKind::QrDqn | cqr_learn::loss::LossKind::Cqr
        ) {
            Head::Quantile
        } else {
            Head::Scalar
        }
    }

    fn word(self) -> &'static str {
        match self {
            Head::Quantile => "quantile head",
            Head::Scalar => "scalar head",
        }
    }
}

/// A part of a job's cost, each with its own calibration factor.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum Part {
    /// Collecting one task's dataset (its behaviour's steps).
    Collect,
    /// A meta-training seed's steps.
    MetaTrain(Head),
    /// The fine-tune epochs of an evaluation seed.
    Finetune(Head),
    /// The greedy episodes of an evaluation seed's evaluated epochs.
    Episodes(Head),
    /// A baseline's (RW, det) episodes.
    Baseline,
    /// Start-up of a job, manifests and the report: not in any profile, never rescaled.
    Fixed,
}

impl Part {
    /// Every part, in the order they are printed.
    pub const ALL: [Part; 8] = [
        Part::Collect,
        Part::MetaTrain(Head::Quantile),
        Part::MetaTrain(Head::Scalar),
        Part::Finetune(Head::Quantile),
        Part::Finetune(Head::Scalar),
        Part::Episodes(Head::Quantile),
        Part::Episodes(Head::Scalar),
        Part::Baseline,
    ];

    /// How a table names it.
    pub fn name(self) -> String {
        match self {
            Part::Collect => "collection".into(),
            Part::MetaTrain(h) => format!("meta-training, {}", h.word()),
            Part::Finetune(h) => format!("fine-tuning, {}", h.word()),
            Part::Episodes(h) => format!("episodes, {}", h.word()),
            Part::Baseline => "baseline episodes".into(),
            Part::Fixed => "job start-up, manifests, report".into(),
        }
    }
}

/// The estimated seconds of `job` of `plan`, by part: their sum is the job's `cost_s` (up
/// to rounding).
pub fn breakdown(plan: &Plan, job: &Job) -> Vec<(Part, f64)> {
    let c = &plan.config;
    let colls = &plan.collections;
    let Some(env) = colls.first().map(|k| &k.plan.config) else {
        return vec![(Part::Fixed, job.cost_s)];
    };
    match &job.spec {
        JobSpec::CollectTask { collection, .. } => match colls.get(*collection) {
            Some(k) => vec![
                (Part::Fixed, JOB_BASE_S),
                (Part::Collect, collect_work(&k.plan)),
            ],
            None => vec![(Part::Fixed, JOB_BASE_S)],
        },
        JobSpec::MetaTrain(j) => vec![
            (Part::Fixed, JOB_BASE_S),
            (
                Part::MetaTrain(Head::of(j.config.learner.algorithm)),
                meta_work(c, env, &j.config),
            ),
        ],
        JobSpec::Eval(j) => {
            let tasks = colls
                .iter()
                .find(|k| k.dir == j.eval.data)
                .map_or(c.data.test_tasks, |k| k.plan.test.len()) as f64;
            let mut v = vec![(Part::Fixed, JOB_BASE_S)];
            match eval_per_task(c, env, &j.eval) {
                EvalPerTask::Learned {
                    finetune,
                    episodes,
                    head,
                } => {
                    v.push((Part::Finetune(head), tasks * finetune));
                    v.push((Part::Episodes(head), tasks * episodes));
                }
                EvalPerTask::Baseline(s) => v.push((Part::Baseline, tasks * s)),
            }
            v
        }
        JobSpec::CollectManifest { .. } | JobSpec::Report(_) => vec![(Part::Fixed, job.cost_s)],
    }
}

/// Where a job of a plan keeps its profile, relative to the run's directory (a committed
/// copy of a run keeps the same layout under its `profiles/`).
pub fn profile_path(plan: &Plan, job: &Job) -> Option<PathBuf> {
    match &job.spec {
        JobSpec::CollectTask { collection, .. } => {
            let k = plan.collections.get(*collection)?;
            let task = job.id.strip_prefix(&format!("{}/", k.prefix))?;
            Some(k.dir.join("profile").join(format!("{task}.json")))
        }
        JobSpec::MetaTrain(j) => Some(j.dir.join("profile.json")),
        JobSpec::Eval(j) => Some(j.seed_dir().join("profile.json")),
        _ => None,
    }
}

/// The thread-CPU seconds a job's profile records, by part (None for a job without one).
fn measured(plan: &Plan, job: &Job, root: &Path) -> Result<Option<Vec<(Part, f64)>>> {
    let Some(rel) = profile_path(plan, job) else {
        return Ok(None);
    };
    let path = root.join(&rel);
    if !path.is_file() {
        return Ok(None);
    }
    let text = crate::io::read_text(&path, "job profile", crate::io::MAX_TEXT_BYTES)
        .with_context(|| format!("reading {}", path.display()))?;
    let v: serde_json::Value = serde_json::from_str(&text)
        .with_context(|| format!("{}: not a job profile (JSON)", path.display()))?;
    let secs = |p: &[&str]| -> Result<f64> {
        let mut x = &v["cost"];
        for k in p {
            x = &x[*k];
        }
        x.as_f64()
            .filter(|s| s.is_finite() && *s >= 0.0)
            .with_context(|| {
                format!(
                    "{}: no `cost.{}` (thread-CPU seconds) in this profile",
                    path.display(),
                    p.join(".")
                )
            })
    };
    let parts = match breakdown(plan, job).iter().find(|(p, _)| *p != Part::Fixed) {
        Some((Part::Collect, _)) => vec![(Part::Collect, secs(&["cpu_s"])?)],
        Some((Part::MetaTrain(h), _)) => vec![(Part::MetaTrain(*h), secs(&["cpu_s"])?)],
        Some((Part::Finetune(h), _)) => vec![
            (Part::Finetune(*h), secs(&["finetune", "cpu_s"])?),
            (Part::Episodes(*h), secs(&["act", "cpu_s"])?),
        ],
        Some((Part::Baseline, _)) => vec![(Part::Baseline, secs(&["act", "cpu_s"])?)],
        _ => return Ok(None),
    };
    Ok(Some(parts))
}

/// The file beside a run's job profiles that names the CPU they were measured on.
pub const MACHINE_FILE: &str = "machine.json";

/// Predicted against measured thread-CPU seconds of one group of a run's profiled jobs.
#[derive(Debug, Clone, PartialEq)]
pub struct Check {
    /// The group: a job kind (`collect-task`, `meta-train`, `eval`), or a kind and an
    /// algorithm (`eval m-ctde-cqr`).
    pub group: String,
    /// Jobs in it.
    pub jobs: usize,
    /// Their recorded thread-CPU seconds.
    pub measured_s: f64,
    /// The model's seconds before calibration (start-up left out: profiles do not hold it).
    pub model_s: f64,
    /// The calibrated model's seconds.
    pub predicted_s: f64,
}

impl Check {
    /// Calibrated prediction over measurement.
    pub fn ratio(&self) -> f64 {
        self.predicted_s / self.measured_s
    }
}

/// The cost model's factors per part for one CPU kind, fitted on a run's job profiles.
#[derive(Debug, Clone, PartialEq)]
pub struct Calibration {
    /// The CPU kind the profiles were measured on (from [`MACHINE_FILE`]).
    pub cpu_kind: String,
    /// Where the profiles are.
    pub source: PathBuf,
    /// Measured over modelled seconds per part (1 for a part no profile measures).
    pub factors: BTreeMap<Part, f64>,
    /// Parts no profile measured (their factor is 1).
    pub unmeasured: Vec<Part>,
    /// The calibrated model against the profiles it was fitted on: per job kind, then per
    /// kind and algorithm.
    pub checks: Vec<Check>,
}

/// A profiled job: the job, its modelled and its measured seconds per part.
type Profiled<'a> = (&'a Job, Vec<(Part, f64)>, Vec<(Part, f64)>);

/// The CPU kind `profiles/machine.json` names (`{"cpu": "…"}`), or that it is unrecorded.
fn recorded_cpu_kind(profiles: &Path) -> Result<String> {
    let file = profiles.join(MACHINE_FILE);
    let Ok(text) = crate::io::read_text(&file, MACHINE_FILE, crate::io::MAX_TEXT_BYTES) else {
        return Ok(format!(
            "unrecorded (no {MACHINE_FILE} beside the profiles)"
        ));
    };
    let v: serde_json::Value =
        serde_json::from_str(&text).with_context(|| format!("{}: not JSON", file.display()))?;
    Ok(v["cpu"]
        .as_str()
        .with_context(|| format!("{}: no string `cpu` naming the CPU kind", file.display()))?
        .to_string())
}

impl Calibration {
    /// No calibration: every factor 1 (the reference machine of the model's constants).
    pub fn none() -> Calibration {
        Calibration {
            cpu_kind: "the cost model's reference machine (uncalibrated)".into(),
            source: PathBuf::new(),
            factors: Part::ALL.iter().map(|p| (*p, 1.0)).collect(),
            unmeasured: Part::ALL.to_vec(),
            checks: Vec::new(),
        }
    }

    /// Fits one factor per part, Σ measured / Σ modelled over the jobs of `plan` (the plan
    /// of the profiled run's `config.toml`) whose profile is under `profiles`, and checks
    /// the calibrated model against them. The CPU kind comes from `profiles/machine.json`
    /// (`{"cpu": "…"}`); without it the kind is stated as unrecorded.
    pub fn fit(plan: &Plan, profiles: &Path) -> Result<Calibration> {
        if !profiles.is_dir() {
            bail!(
                "{}: no such directory of job profiles (a run's `profiles/`, e.g. docs/results/paper-table1/profiles)",
                profiles.display()
            );
        }
        let cpu_kind = recorded_cpu_kind(profiles)?;
        let mut rows: Vec<Profiled<'_>> = Vec::new();
        for job in &plan.jobs {
            if let Some(m) = measured(plan, job, profiles)? {
                let model: Vec<(Part, f64)> = breakdown(plan, job)
                    .into_iter()
                    .filter(|(p, _)| *p != Part::Fixed)
                    .collect();
                rows.push((job, model, m));
            }
        }
        if rows.is_empty() {
            bail!(
                "{}: no job profile of the plan of `{}` (expected e.g. data/profile/TASK.json, runs/ALGO/seed-K/profile.json, eval/main/ALGO/seed-K/profile.json)",
                profiles.display(),
                plan.config.name
            );
        }
        let mut model_sum: BTreeMap<Part, f64> = BTreeMap::new();
        let mut meas_sum: BTreeMap<Part, f64> = BTreeMap::new();
        for (_, model, m) in &rows {
            for (p, s) in model {
                *model_sum.entry(*p).or_default() += s;
            }
            for (p, s) in m {
                *meas_sum.entry(*p).or_default() += s;
            }
        }
        let mut factors = BTreeMap::new();
        let mut unmeasured = Vec::new();
        for p in Part::ALL {
            match (model_sum.get(&p), meas_sum.get(&p)) {
                (Some(&m), Some(&x)) if m > 0.0 && x > 0.0 => {
                    factors.insert(p, x / m);
                }
                _ => {
                    factors.insert(p, 1.0);
                    unmeasured.push(p);
                }
            }
        }
        let mut cal = Calibration {
            cpu_kind,
            source: profiles.to_path_buf(),
            factors,
            unmeasured,
            checks: Vec::new(),
        };
        cal.checks = cal.checks_of(&rows);
        Ok(cal)
    }

    /// The calibrated model against the profiled jobs: per kind, then per kind and
    /// algorithm (the job id's second field).
    fn checks_of(&self, rows: &[Profiled<'_>]) -> Vec<Check> {
        let mut groups: BTreeMap<(usize, String), Check> = BTreeMap::new();
        for (job, model, m) in rows {
            let kind = job.kind().name().to_string();
            let algo = match job.kind() {
                JobKind::MetaTrain => job.id.split('/').nth(1),
                JobKind::Eval => job.id.split('/').nth(2),
                _ => None,
            };
            let mut keys = vec![(0, kind.clone())];
            if let Some(a) = algo {
                keys.push((1, format!("{kind} {a}")));
            }
            let model_s: f64 = model.iter().map(|(_, s)| s).sum();
            let predicted_s: f64 = model.iter().map(|(p, s)| self.factor(*p) * s).sum();
            let measured_s: f64 = m.iter().map(|(_, s)| s).sum();
            for key in keys {
                let g = groups.entry(key.clone()).or_insert_with(|| Check {
                    group: key.1.clone(),
                    jobs: 0,
                    measured_s: 0.0,
                    model_s: 0.0,
                    predicted_s: 0.0,
                });
                g.jobs += 1;
                g.measured_s += measured_s;
                g.model_s += model_s;
                g.predicted_s += predicted_s;
            }
        }
        groups.into_values().collect()
    }

    /// The factor of `part` (1 for [`Part::Fixed`]).
    pub fn factor(&self, part: Part) -> f64 {
        self.factors.get(&part).copied().unwrap_or(1.0)
    }

    /// The predicted thread-CPU seconds of `job` of `plan` on this CPU kind.
    pub fn job_s(&self, plan: &Plan, job: &Job) -> f64 {
        breakdown(plan, job)
            .iter()
            .map(|(p, s)| self.factor(*p) * s)
            .sum()
    }
}

/// The wall seconds of `jobs` (indices into `plan.jobs`, every dependency among them or
/// outside the set and then taken as done) on `cores` cores, each job taking `secs[i]`:
/// the executor's rule, a ready job with the highest `priority_s` first whenever a core is
/// free.
pub fn wall_s(plan: &Plan, keep: &[bool], secs: &[f64], cores: usize) -> f64 {
    let n = plan.jobs.len();
    let index: std::collections::HashMap<&str, usize> = plan
        .jobs
        .iter()
        .enumerate()
        .map(|(i, j)| (j.id.as_str(), i))
        .collect();
    let mut waiting = vec![0usize; n];
    let mut dependents: Vec<Vec<usize>> = vec![Vec::new(); n];
    for (i, j) in plan.jobs.iter().enumerate() {
        if !keep[i] {
            continue;
        }
        for d in &j.deps {
            if let Some(&k) = index.get(d.as_str())
                && keep[k]
            {
                waiting[i] += 1;
                dependents[k].push(i);
            }
        }
    }
    let mut ready: Vec<usize> = (0..n).filter(|&i| keep[i] && waiting[i] == 0).collect();
    // Running jobs: (finish time, index).
    let mut running: Vec<(f64, usize)> = Vec::new();
    let mut now = 0.0f64;
    let cores = cores.max(1);
    loop {
        while running.len() < cores && !ready.is_empty() {
            // Highest priority first; ties: plan order.
            let (pos, _) = ready
                .iter()
                .enumerate()
                .max_by(|(_, a), (_, b)| {
                    plan.jobs[**a]
                        .priority_s
                        .total_cmp(&plan.jobs[**b].priority_s)
                        .then(b.cmp(a))
                })
                .expect("ready is not empty");
            let i = ready.swap_remove(pos);
            running.push((now + secs[i], i));
        }
        if running.is_empty() {
            break;
        }
        let (pos, _) = running
            .iter()
            .enumerate()
            .min_by(|(_, a), (_, b)| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)))
            .expect("running is not empty");
        let (t, i) = running.swap_remove(pos);
        now = t;
        for &k in &dependents[i] {
            waiting[k] -= 1;
            if waiting[k] == 0 {
                ready.push(k);
            }
        }
    }
    now
}

/// This machine's CPU kind, as a profile's [`MACHINE_FILE`] names it: the model name and,
/// for AMD and Intel, family and model (with AMD's Zen generation where known), and the
/// matrix kernel the libraries run on it.
pub fn this_cpu() -> String {
    let info = std::fs::read_to_string("/proc/cpuinfo").unwrap_or_default();
    let field = |name: &str| {
        info.lines()
            .find(|l| l.split(':').next().is_some_and(|k| k.trim() == name))
            .and_then(|l| l.split_once(':'))
            .map(|(_, v)| v.trim().to_string())
    };
    let kernel = cqr_learn::matmul::Kernel::detected().name();
    let model_name = field("model name").unwrap_or_else(|| std::env::consts::ARCH.to_string());
    let (family, model) = (
        field("cpu family").and_then(|v| v.parse::<u32>().ok()),
        field("model").and_then(|v| v.parse::<u32>().ok()),
    );
    let zen = match (field("vendor_id").as_deref(), family, model) {
        (Some("AuthenticAMD"), Some(23), Some(m)) if m < 0x30 => Some("Zen / Zen+"),
        (Some("AuthenticAMD"), Some(23), Some(_)) => Some("Zen 2"),
        (Some("AuthenticAMD"), Some(25), Some(m)) if m < 0x10 || (0x20..0x60).contains(&m) => {
            Some("Zen 3")
        }
        (Some("AuthenticAMD"), Some(25), Some(_)) => Some("Zen 4"),
        (Some("AuthenticAMD"), Some(26), Some(_)) => Some("Zen 5"),
        _ => None,
    };
    let mut s = model_name;
    if let (Some(f), Some(m)) = (family, model) {
        s.push_str(&format!(" (family {f}, model {m}"));
        if let Some(z) = zen {
            s.push_str(&format!(": {z}"));
        }
        s.push(')');
    }
    s.push_str(&format!(", matrix kernel {kernel}"));
    s
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pipeline::Layout;

    fn repo() -> PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
    }

    fn plan_of(dir: &Path) -> Plan {
        let c = ExperimentConfig::from_file(&dir.join("config.toml")).unwrap();
        Plan::build(&c, &Layout::single(Path::new("")), &[]).unwrap()
    }

    /// The parts of every job add up to its `cost_s`, so a calibration of 1 everywhere is
    /// the plan's own model.
    #[test]
    fn the_parts_add_up_to_the_plan_cost() {
        for p in [
            Plan::build(
                &ExperimentConfig::preset("tiny").unwrap(),
                &Layout::single(Path::new("")),
                &[],
            )
            .unwrap(),
            plan_of(&repo().join("docs/results/paper-table1")),
        ] {
            let none = Calibration::none();
            for j in &p.jobs {
                let sum: f64 = breakdown(&p, j).iter().map(|(_, s)| s).sum();
                assert!(
                    (sum - j.cost_s).abs() <= 1e-9 * j.cost_s.max(1.0),
                    "{}: {sum} vs {}",
                    j.id,
                    j.cost_s
                );
                assert!((none.job_s(&p, j) - j.cost_s).abs() <= 1e-9 * j.cost_s.max(1.0));
            }
        }
    }

    /// The calibrated model predicts the thread-CPU seconds paper-table1's jobs recorded
    /// (Zen 3) within 15%, per job kind and per kind and algorithm.
    #[test]
    fn the_calibration_predicts_paper_table1s_profiles_within_15_percent() {
        let dir = repo().join("docs/results/paper-table1");
        let plan = plan_of(&dir);
        let cal = Calibration::fit(&plan, &dir.join("profiles")).unwrap();
        assert!(cal.cpu_kind.contains("Zen 3"), "{}", cal.cpu_kind);
        assert!(cal.unmeasured.is_empty(), "{:?}", cal.unmeasured);
        let kinds: Vec<&str> = cal.checks.iter().map(|c| c.group.as_str()).collect();
        for k in ["collect-task", "meta-train", "eval"] {
            assert!(kinds.contains(&k), "{kinds:?}");
        }
        for c in &cal.checks {
            eprintln!(
                "{:<24} {:>4} jobs  measured {:>9.1} s  model {:>9.1} s ({:.2}×)  calibrated {:>9.1} s ({:.3}×)",
                c.group,
                c.jobs,
                c.measured_s,
                c.model_s,
                c.measured_s / c.model_s,
                c.predicted_s,
                c.ratio()
            );
            // The baselines' episodes are well under a second in all: their ratio is noise.
            if c.measured_s > 10.0 {
                assert!((c.ratio() - 1.0).abs() <= 0.15, "{c:?}");
            }
        }
        for (p, f) in &cal.factors {
            eprintln!("{:<32} × {f:.3}", p.name());
        }
    }

    #[test]
    fn a_directory_without_profiles_is_refused() {
        let plan = plan_of(&repo().join("docs/results/paper-table1"));
        let dir = tempfile::tempdir().unwrap();
        let e = Calibration::fit(&plan, dir.path()).unwrap_err();
        assert!(format!("{e:#}").contains("no job profile"), "{e:#}");
        let e = Calibration::fit(&plan, &dir.path().join("missing")).unwrap_err();
        assert!(format!("{e:#}").contains("no such directory"), "{e:#}");
    }

    #[test]
    fn the_wall_time_lies_between_the_critical_path_and_the_work() {
        let plan = plan_of(&repo().join("docs/results/paper-table1"));
        let keep = vec![true; plan.jobs.len()];
        let secs: Vec<f64> = plan.jobs.iter().map(|j| j.cost_s).collect();
        let work: f64 = secs.iter().sum();
        let one = wall_s(&plan, &keep, &secs, 1);
        assert!((one - work).abs() < 1e-6 * work, "{one} vs {work}");
        let two = wall_s(&plan, &keep, &secs, 2);
        assert!(two >= work / 2.0 - 1e-6 && two >= plan.critical_path_s() - 1e-6);
        assert!(two <= work / 2.0 + plan.critical_path_s());
        let many = wall_s(&plan, &keep, &secs, 1000);
        assert!(
            (many - plan.critical_path_s()).abs() < 1e-6 * many,
            "{many}"
        );
    }
}
