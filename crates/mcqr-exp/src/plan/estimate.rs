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
//! longest chains first, not a prediction.

use cqr_learn::Algorithm;
use cqr_learn::maml::{MetaBudget, MetaConfig, MetaGradMode};
use uav_env::{Behaviour, EnvConfig};

use crate::collect::{CollectPlan, Collection};
use crate::config::ExperimentConfig;
use crate::meta_test::{EvalAlgo, EvalConfig};
use crate::spec::JobSpec;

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

fn meta_cost(c: &ExperimentConfig, env: &EnvConfig, cfg: &MetaConfig) -> f64 {
    let rows = match cfg.budget {
        MetaBudget::Minibatch => 128.0,
        _ => (c.data.support + c.data.query) as f64,
    };
    let hvp = match cfg.mode {
        MetaGradMode::FirstOrder => 1.0,
        _ => 2.0,
    };
    JOB_BASE_S
        + cfg.epochs as f64
            * cfg.tasks_per_epoch as f64
            * (rows / 64.0)
            * step_s(c, env, cfg.learner.algorithm)
            * hvp
}

fn eval_cost(c: &ExperimentConfig, env: &EnvConfig, cfg: &EvalConfig, tasks: usize) -> f64 {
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
    JOB_BASE_S + tasks as f64 * per_task
}
