//! Making datasets with the cheap behaviours (`random`, `det`, `eps-det:ε`), and cutting
//! a dataset out of any behaviour's experience stream (what the DQN behaviour does).

use serde::{Deserialize, Serialize};

use super::Dataset;
use super::metadata::{Behaviour, DatasetMeta};
use crate::config::EnvConfig;
use crate::env::Env;
use crate::error::{Error, Result};
use crate::policy::{DetPolicy, Policy, RandomPolicy};
use crate::rng::{EnvRng, splitmix64};
use crate::task::Task;
use crate::transitions::Transitions;

/// Number of transitions in each split of a task's dataset (design §3: 3 000 + 3 000).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct SplitSizes {
    /// Support rows (MAML inner loop).
    pub support: usize,
    /// Query rows (MAML outer loop).
    pub query: usize,
}

impl Default for SplitSizes {
    fn default() -> Self {
        SplitSizes {
            support: 3000,
            query: 3000,
        }
    }
}

impl SplitSizes {
    /// Both sizes must be ≥ 1.
    pub fn validate(&self) -> Result<()> {
        for (field, v) in [("support", self.support), ("query", self.query)] {
            if v == 0 {
                return Err(Error::config(field, v, "must be ≥ 1 transition"));
            }
        }
        Ok(())
    }

    /// Support plus query.
    pub fn total(&self) -> usize {
        self.support + self.query
    }
}

/// Seeds derived from a collection seed, one per purpose, so that e.g. the random
/// policy's stream does not depend on how many env resets happened.
const STREAM_RESET: u64 = 0x7265_7365_7400_0000; // "reset"
const STREAM_POLICY: u64 = 0x706f_6c69_6379_0000; // "policy"
const STREAM_MIX: u64 = 0x6d69_7800_0000_0000; // "mix"

/// The env seed of episode `episode` of a collection seeded `seed`.
pub fn episode_seed(seed: u64, episode: u64) -> u64 {
    EnvRng::stream(seed ^ STREAM_RESET, episode).next_u64()
}

/// ε-mixture of `det` and uniform random, independently per UAV and step.
#[derive(Debug, Clone)]
pub struct EpsDetPolicy {
    det: DetPolicy,
    random: RandomPolicy,
    epsilon: f64,
    coin: EnvRng,
    random_actions: Vec<u32>,
}

impl EpsDetPolicy {
    /// The mixture for `task`, seeded; ε in [0, 1].
    pub fn new(cfg: &EnvConfig, task: &Task, epsilon: f64, seed: u64) -> Result<Self> {
        Behaviour::EpsDet { epsilon }.validate()?;
        Ok(EpsDetPolicy {
            det: DetPolicy::new(cfg, task)?,
            random: RandomPolicy::new(cfg, splitmix64(seed ^ STREAM_POLICY)),
            epsilon,
            coin: EnvRng::seed_from(splitmix64(seed ^ STREAM_MIX)),
            random_actions: Vec::new(),
        })
    }
}

impl Policy for EpsDetPolicy {
    fn act(&mut self, obs: &[f32], actions: &mut [u32]) {
        self.det.act(obs, actions);
        self.random_actions.resize(actions.len(), 0);
        // Always draw the random action and the coin, so the streams do not depend on ε.
        self.random.act(obs, &mut self.random_actions);
        for (a, &r) in actions.iter_mut().zip(&self.random_actions) {
            if self.coin.bernoulli(self.epsilon) {
                *a = r;
            }
        }
    }
}

/// The policy of a cheap behaviour; `dqn` is not one (it is trained by `cqr-learn`).
pub fn behaviour_policy(
    behaviour: &Behaviour,
    cfg: &EnvConfig,
    task: &Task,
    seed: u64,
) -> Result<Box<dyn Policy + Send>> {
    behaviour.validate()?;
    Ok(match behaviour {
        Behaviour::Random => Box::new(RandomPolicy::new(cfg, splitmix64(seed ^ STREAM_POLICY))),
        Behaviour::Det => Box::new(DetPolicy::new(cfg, task)?),
        Behaviour::EpsDet { epsilon } => Box::new(EpsDetPolicy::new(cfg, task, *epsilon, seed)?),
        Behaviour::Dqn { .. } => {
            return Err(Error::config(
                "behaviour",
                "dqn",
                "the DQN behaviour is trained online by cqr-learn (use `mcqr-cli collect --behaviour dqn`); here use one of: random, det, eps-det:ε",
            ));
        }
    })
}

/// Runs `policy` on `task` for `rows` environment steps (episodes back to back, episode k
/// reset with [`episode_seed`]`(seed, k)`) and records every step.
pub fn rollout(
    cfg: &EnvConfig,
    task: &Task,
    policy: &mut dyn Policy,
    rows: usize,
    seed: u64,
) -> Result<Transitions> {
    let mut env = Env::new(cfg.clone(), task.clone())?;
    let a = env.num_agents();
    let od = cfg.obs_dim();
    let mut t = Transitions::with_capacity(a, od, rows);
    let mut obs = vec![0f32; a * od];
    let mut actions = vec![0u32; a];
    let mut episode = 0u64;
    env.reset(episode_seed(seed, episode));
    for _ in 0..rows {
        env.observe_all(&mut obs);
        policy.act(&obs, &mut actions);
        let step = env.step(&actions)?;
        t.obs.extend_from_slice(&obs);
        t.actions.extend_from_slice(&actions);
        t.reward.push(step.reward as f32);
        env.observe_all(&mut obs);
        t.next_obs.extend_from_slice(&obs);
        t.done.push(step.done as u8);
        let info = env.info();
        t.power_w.extend(info.power_w.iter().map(|&p| p as f32));
        t.in_risk.extend(info.in_risk.iter().map(|&b| b as u8));
        t.penalty.extend(info.penalty.iter().map(|&b| b as u8));
        t.served
            .extend(info.served.iter().map(|s| s.map_or(-1, |d| d as i32)));
        if step.done {
            episode += 1;
            env.reset(episode_seed(seed, episode));
        }
    }
    Ok(t)
}

impl Dataset {
    /// Collects a task's dataset with a cheap behaviour (`random`, `det`, `eps-det:ε`):
    /// `sizes.total()` steps of experience, the first `support` rows the support split
    /// and the rest the query split. Deterministic in (`cfg`, `task`, `behaviour`, `seed`).
    pub fn collect(
        name: impl Into<String>,
        cfg: &EnvConfig,
        task: &Task,
        behaviour: &Behaviour,
        seed: u64,
        sizes: SplitSizes,
    ) -> Result<Dataset> {
        cfg.validate()?;
        task.validate(cfg)?;
        sizes.validate()?;
        let mut policy = behaviour_policy(behaviour, cfg, task, seed)?;
        let experience = rollout(cfg, task, policy.as_mut(), sizes.total(), seed)?;
        let meta = DatasetMeta::new(name, cfg.clone(), task.clone(), behaviour.clone(), seed);
        Dataset::from_experience(meta, &experience, 0, sizes)
    }

    /// Cuts a dataset out of a behaviour's experience stream: support = rows
    /// `support_start .. support_start + support`, query = the `query` rows right after
    /// (the authors keep 22 000–25 000 and 25 000–28 000 of their DQN's experience).
    pub fn from_experience(
        mut meta: DatasetMeta,
        experience: &Transitions,
        support_start: usize,
        sizes: SplitSizes,
    ) -> Result<Dataset> {
        sizes.validate()?;
        experience.validate()?;
        let end = support_start + sizes.total();
        if end > experience.len() {
            return Err(Error::config(
                "support_start",
                support_start,
                format!(
                    "support_start + support + query = {end} rows, but the experience holds {} rows",
                    experience.len()
                ),
            ));
        }
        let query_start = support_start + sizes.support;
        meta.support_start = support_start as u64;
        meta.query_start = query_start as u64;
        Ok(Dataset {
            meta,
            support: experience.slice(support_start..query_start),
            query: experience.slice(query_start..end),
        })
    }
}
