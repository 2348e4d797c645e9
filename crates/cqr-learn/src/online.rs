//! The online behaviour policy of design §3: independent DQN per UAV on the global state,
//! trained online, whose experience in a window of steps becomes the offline dataset.
//!
//! As the authors' `Online/DQN_Online.py`: each UAV has its own Q-network over the *global*
//! state (x₁, y₁, …, x_I, y_I, A₁, …, A_D) and its own target network, picks ε-greedy
//! actions with ε annealed linearly from 1 to 0.01 over 10⁴ steps, and after every
//! environment step takes one gradient step on a minibatch of 32 drawn from a replay of the
//! last 10⁵ transitions (Adam 1e-4, soft target τ = 1e-3, γ = 0.99). The replay is first
//! filled with 500 uniformly random steps that are not part of the recorded experience.
//! Steps 22,000–25,000 of the recorded experience are kept as the support set and
//! 25,000–28,000 as the query set (their "final 10 %").
//!
//! Where we differ: the recorded rows hold each UAV's *observation* (own cell + AoIs, the
//! offline learners' input) and the step info of design §1, rather than the global state; the
//! joint transition is stored once and each UAV samples its own minibatch from it, which is
//! what the authors' identical per-UAV buffers amount to.

use std::ops::Range;

use rand::{RngExt, SeedableRng};
use rand_pcg::Pcg64;
use serde::{Deserialize, Serialize};
use uav_env::{Env, EnvConfig, Task, Transitions, splitmix64};

use crate::algorithm::Algorithm;
use crate::batch::Batch;
use crate::error::{Error, Result};
use crate::loss::{LossConfig, LossKind, Mixer};
use crate::optim::OptimConfig;
use crate::policy::{Policy, Risk};
use crate::qnet::{AgentNets, QNetConfig};
use crate::trainer::{Learner, LearnerConfig};

/// Settings of the online DQN behaviour trainer. [`Default`] is design §3 (the authors').
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct OnlineDqnConfig {
    /// Episodes to run.
    pub episodes: usize,
    /// Hidden widths of each UAV's network.
    pub hidden: Vec<usize>,
    /// ε at the start.
    pub eps_start: f64,
    /// ε floor.
    pub eps_end: f64,
    /// Steps over which ε falls linearly from `eps_start` to `eps_end`.
    pub eps_steps: u64,
    /// Minibatch size of each gradient step.
    pub batch_size: usize,
    /// Replay capacity (oldest transitions dropped first).
    pub replay_capacity: usize,
    /// Uniformly random steps put in the replay before training (not recorded).
    pub prefill_random: usize,
    /// Adam and clipping.
    pub optim: OptimConfig,
    /// Soft target rate τ.
    pub target_tau: f64,
    /// Discount γ.
    pub gamma: f64,
    /// Rows of the recorded experience (step counter from 0) kept as the support set.
    pub support: Range<usize>,
    /// Rows kept as the query set.
    pub query: Range<usize>,
    /// Seed of the networks, ε draws, minibatches and episode resets.
    pub seed: u64,
}

impl Default for OnlineDqnConfig {
    fn default() -> Self {
        Self {
            episodes: 300,
            hidden: vec![256, 256],
            eps_start: 1.0,
            eps_end: 0.01,
            eps_steps: 10_000,
            batch_size: 32,
            replay_capacity: 100_000,
            prefill_random: 500,
            optim: OptimConfig::default(),
            target_tau: 1e-3,
            gamma: 0.99,
            support: 22_000..25_000,
            query: 25_000..28_000,
            seed: 0,
        }
    }
}

impl OnlineDqnConfig {
    /// Checks ranges, and that the kept windows fit in `episodes × episode_len` steps.
    pub fn validate(&self, episode_len: usize) -> Result<()> {
        if self.episodes == 0 {
            return Err(Error::config("episodes", 0, "an integer ≥ 1"));
        }
        if !(0.0..=1.0).contains(&self.eps_start) || !(0.0..=1.0).contains(&self.eps_end) {
            return Err(Error::config(
                "eps_start/eps_end",
                format!("{}/{}", self.eps_start, self.eps_end),
                "numbers in [0, 1]",
            ));
        }
        if self.batch_size == 0 {
            return Err(Error::config("batch_size", 0, "an integer ≥ 1"));
        }
        if self.replay_capacity < self.batch_size {
            return Err(Error::config(
                "replay_capacity",
                self.replay_capacity,
                format!("≥ batch_size ({})", self.batch_size),
            ));
        }
        if !(self.gamma >= 0.0 && self.gamma <= 1.0) {
            return Err(Error::config("gamma", self.gamma, "a number in [0, 1]"));
        }
        if !(self.target_tau > 0.0 && self.target_tau <= 1.0) {
            return Err(Error::config(
                "target_tau",
                self.target_tau,
                "a number in (0, 1]",
            ));
        }
        self.optim.validate()?;
        let total = self.episodes * episode_len;
        for (field, r) in [("support", &self.support), ("query", &self.query)] {
            if r.start >= r.end || r.end > total {
                return Err(Error::config(
                    field,
                    format!("{}..{}", r.start, r.end),
                    format!(
                        "a non-empty range within the {total} recorded steps ({} episodes × {episode_len})",
                        self.episodes
                    ),
                ));
            }
        }
        Ok(())
    }

    /// ε after `steps` environment steps: linear from `eps_start` to `eps_end`, then flat.
    pub fn epsilon(&self, steps: u64) -> f64 {
        let frac = (steps as f64 / self.eps_steps.max(1) as f64).min(1.0);
        (self.eps_start - (self.eps_start - self.eps_end) * frac)
            .max(self.eps_end.min(self.eps_start))
    }
}

/// One finished episode, for progress reporting.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct EpisodeReport {
    /// Episode index from 0.
    pub episode: usize,
    /// Σ_t r_t.
    pub ret: f64,
    /// ε at its end.
    pub epsilon: f64,
    /// Recorded steps so far.
    pub steps: u64,
}

/// What [`train_behaviour`] returns.
#[derive(Debug)]
pub struct BehaviourRun {
    /// Rows `config.support` of the experience.
    pub support: Transitions,
    /// Rows `config.query` of the experience.
    pub query: Transitions,
    /// Return of every episode.
    pub returns: Vec<f64>,
    /// The trained UAV networks (input: the global state).
    pub nets: AgentNets,
}

/// Joint replay: global states, actions, reward, done.
struct Replay {
    cap: usize,
    state_dim: usize,
    agents: usize,
    state: Vec<f32>,
    next: Vec<f32>,
    actions: Vec<u32>,
    reward: Vec<f32>,
    done: Vec<u8>,
    len: usize,
    head: usize,
}

impl Replay {
    fn new(cap: usize, state_dim: usize, agents: usize) -> Self {
        Self {
            cap,
            state_dim,
            agents,
            state: vec![0.0; cap * state_dim],
            next: vec![0.0; cap * state_dim],
            actions: vec![0; cap * agents],
            reward: vec![0.0; cap],
            done: vec![0; cap],
            len: 0,
            head: 0,
        }
    }

    fn push(&mut self, s: &[f32], a: &[u32], r: f32, s2: &[f32], d: bool) {
        let (k, sd, ag) = (self.head, self.state_dim, self.agents);
        self.state[k * sd..(k + 1) * sd].copy_from_slice(s);
        self.next[k * sd..(k + 1) * sd].copy_from_slice(s2);
        self.actions[k * ag..(k + 1) * ag].copy_from_slice(a);
        self.reward[k] = r;
        self.done[k] = u8::from(d);
        self.head = (self.head + 1) % self.cap;
        self.len = (self.len + 1).min(self.cap);
    }

    /// A one-agent batch for `agent`: `b` distinct rows (as Python's `random.sample`).
    fn sample(&self, agent: usize, b: usize, rng: &mut Pcg64) -> Transitions {
        let sd = self.state_dim;
        let mut t = Transitions::with_capacity(1, sd, b);
        let mut chosen = Vec::with_capacity(b);
        while chosen.len() < b {
            let k = rng.random_range(0..self.len);
            if !chosen.contains(&k) {
                chosen.push(k);
            }
        }
        for k in chosen {
            t.obs.extend_from_slice(&self.state[k * sd..(k + 1) * sd]);
            t.next_obs
                .extend_from_slice(&self.next[k * sd..(k + 1) * sd]);
            t.actions.push(self.actions[k * self.agents + agent]);
            t.reward.push(self.reward[k]);
            t.done.push(self.done[k]);
        }
        t
    }
}

/// Trains the behaviour policy on `task` for all `config.episodes` and returns the kept
/// support/query windows of its experience, every episode's return and the final networks.
/// `progress` is called after every episode.
pub fn train_behaviour(
    env_cfg: &EnvConfig,
    task: &Task,
    cfg: &OnlineDqnConfig,
    progress: impl FnMut(&EpisodeReport),
) -> Result<BehaviourRun> {
    run_behaviour(env_cfg, task, cfg, Until::AllEpisodes, progress)
}

/// The support/query windows of [`train_behaviour`]'s experience, the same rows bit for bit,
/// without the training that follows the last kept row: nothing after it reaches either
/// window (by default the windows end `episodes / 15` episodes before the end, so a
/// collection task saves that share of its steps). `progress` is called after every
/// finished episode; the episode cut short at the last kept row is not reported.
pub fn record_behaviour(
    env_cfg: &EnvConfig,
    task: &Task,
    cfg: &OnlineDqnConfig,
    progress: impl FnMut(&EpisodeReport),
) -> Result<(Transitions, Transitions)> {
    let run = run_behaviour(env_cfg, task, cfg, Until::WindowsRecorded, progress)?;
    Ok((run.support, run.query))
}

/// How long [`run_behaviour`] trains.
#[derive(Clone, Copy, PartialEq, Eq)]
enum Until {
    AllEpisodes,
    WindowsRecorded,
}

/// One independent DQN learner per UAV over the global state (`sd` wide, `na` actions).
fn behaviour_learners(
    cfg: &OnlineDqnConfig,
    agents: usize,
    sd: usize,
    na: usize,
) -> Result<Vec<Learner>> {
    (0..agents)
        .map(|i| {
            let mut lc = LearnerConfig::paper(Algorithm::IDqn, 1, sd, na);
            lc.net = QNetConfig {
                obs_dim: sd,
                num_actions: na,
                quantiles: 1,
                hidden: cfg.hidden.clone(),
            };
            lc.loss = LossConfig {
                gamma: cfg.gamma,
                ..LossConfig::new(LossKind::Dqn, Mixer::Independent)
            };
            lc.optim = cfg.optim.clone();
            lc.target_tau = cfg.target_tau;
            lc.batch_size = cfg.batch_size;
            lc.seed = splitmix64(cfg.seed ^ (i as u64 + 1));
            Learner::new(lc)
        })
        .collect()
}

/// The behaviour run's episode seeds: each reset draws the next of a splitmix64 chain.
struct Resets {
    seed: u64,
}

impl Resets {
    fn reset(&mut self, env: &mut Env) {
        self.seed = splitmix64(self.seed);
        env.reset(self.seed);
    }
}

/// Fills the replay with `steps` uniformly random joint actions from a fresh episode (the
/// authors' `collect_random(num_samples=500)`), resetting where an episode ends.
fn prefill(
    env: &mut Env,
    resets: &mut Resets,
    replay: &mut Replay,
    rng: &mut Pcg64,
    steps: usize,
) -> Result<()> {
    let na = env.config().num_actions() as u32;
    let mut state = vec![0f32; replay.state_dim];
    let mut next_state = vec![0f32; replay.state_dim];
    let mut actions = vec![0u32; replay.agents];
    resets.reset(env);
    for _ in 0..steps {
        env.state_into(&mut state);
        actions
            .iter_mut()
            .for_each(|a| *a = rng.random_range(0..na));
        let step = env.step(&actions)?;
        env.state_into(&mut next_state);
        replay.push(&state, &actions, step.reward as f32, &next_state, step.done);
        if step.done {
            resets.reset(env);
        }
    }
    Ok(())
}

/// Each UAV's action: greedy on the global state with probability 1 − ε, else uniform
/// (one uniform draw per UAV decides, then one more where it explores).
fn epsilon_greedy(
    learners: &mut [Learner],
    state: &[f32],
    (eps, na): (f64, u32),
    rng: &mut Pcg64,
    actions: &mut [u32],
) -> Result<()> {
    for (i, l) in learners.iter_mut().enumerate() {
        actions[i] = if rng.random::<f64>() > eps {
            greedy(l, state)?
        } else {
            rng.random_range(0..na)
        };
    }
    Ok(())
}

/// One gradient step of each UAV's learner on its own batch from the replay.
fn train_each(learners: &mut [Learner], replay: &Replay, batch_size: usize, rng: &mut Pcg64) {
    for (i, l) in learners.iter_mut().enumerate() {
        let t = replay.sample(i, batch_size, rng);
        let batch = Batch::all(&t, l.device());
        l.train_step(&batch);
    }
}

fn run_behaviour(
    env_cfg: &EnvConfig,
    task: &Task,
    cfg: &OnlineDqnConfig,
    until: Until,
    mut progress: impl FnMut(&EpisodeReport),
) -> Result<BehaviourRun> {
    let episode_len = env_cfg.episode_len as usize;
    cfg.validate(episode_len)?;
    let mut env = Env::new(env_cfg.clone(), task.clone())?;
    let agents = env.num_agents();
    let (sd, od, na) = (
        env_cfg.state_dim(),
        env_cfg.obs_dim(),
        env_cfg.num_actions(),
    );

    let mut learners = behaviour_learners(cfg, agents, sd, na)?;
    let mut rng = Pcg64::seed_from_u64(splitmix64(cfg.seed));
    let mut replay = Replay::new(cfg.replay_capacity, sd, agents);
    let keep_end = cfg.support.end.max(cfg.query.end);
    let mut recorded = Transitions::with_capacity(agents, od, keep_end);

    let mut state = vec![0f32; sd];
    let mut next_state = vec![0f32; sd];
    let mut obs = vec![0f32; agents * od];
    let mut next_obs = vec![0f32; agents * od];
    let mut actions = vec![0u32; agents];
    let mut resets = Resets {
        seed: splitmix64(cfg.seed ^ 0xe915_0de5),
    };
    prefill(
        &mut env,
        &mut resets,
        &mut replay,
        &mut rng,
        cfg.prefill_random,
    )?;

    let mut steps: u64 = 0;
    let mut returns = Vec::with_capacity(cfg.episodes);
    'episodes: for episode in 0..cfg.episodes {
        resets.reset(&mut env);
        let mut ret = 0.0;
        loop {
            env.state_into(&mut state);
            env.observe_all(&mut obs);
            let explore = (cfg.epsilon(steps), na as u32);
            epsilon_greedy(&mut learners, &state, explore, &mut rng, &mut actions)?;
            let step = env.step(&actions)?;
            steps += 1;
            ret += step.reward;
            env.state_into(&mut next_state);
            env.observe_all(&mut next_obs);
            replay.push(&state, &actions, step.reward as f32, &next_state, step.done);
            if recorded.len() < keep_end {
                record(
                    &mut recorded,
                    &obs,
                    &actions,
                    step.reward,
                    &next_obs,
                    step.done,
                    env.info(),
                );
                if until == Until::WindowsRecorded && recorded.len() == keep_end {
                    break 'episodes;
                }
            }
            // One gradient step per UAV per environment step.
            if replay.len >= cfg.batch_size {
                train_each(&mut learners, &replay, cfg.batch_size, &mut rng);
            }
            if step.done {
                break;
            }
        }
        returns.push(ret);
        progress(&EpisodeReport {
            episode,
            ret,
            epsilon: cfg.epsilon(steps),
            steps,
        });
    }
    let nets = AgentNets {
        nets: learners
            .iter()
            .map(|l| l.online().nets[0].clone())
            .collect(),
    };
    Ok(BehaviourRun {
        support: recorded.slice(cfg.support.clone()),
        query: recorded.slice(cfg.query.clone()),
        returns,
        nets,
    })
}

/// Greedy action of one UAV network on the global state (first maximum wins ties, as
/// numpy's argmax). A one-row forward on the host kernels of training (the same bits on
/// every machine), on the weights taken out of the learner's module without a copy (the
/// learner trains them in place between two actions).
fn greedy(learner: &mut Learner, state: &[f32]) -> Result<u32> {
    use crate::host_step::{mlp_forward, with_host_layers};
    let mut outs = Vec::new();
    let net = &mut learner.online_mut().nets[0];
    with_host_layers(net, |layers| mlp_forward(layers, state, 1, &mut outs))
        .ok_or_else(|| Error::shape("behaviour network", "a layer without bias", "biases"))?;
    let q = outs.pop().expect("at least one layer");
    let mut best = 0;
    for (a, &v) in q.iter().enumerate().skip(1) {
        if v > q[best] {
            best = a;
        }
    }
    Ok(best as u32)
}

fn record(
    t: &mut Transitions,
    obs: &[f32],
    actions: &[u32],
    reward: f64,
    next_obs: &[f32],
    done: bool,
    info: &uav_env::StepInfo,
) {
    t.obs.extend_from_slice(obs);
    t.actions.extend_from_slice(actions);
    t.reward.push(reward as f32);
    t.next_obs.extend_from_slice(next_obs);
    t.done.push(u8::from(done));
    for i in 0..actions.len() {
        t.power_w.push(info.power_w[i] as f32);
        t.in_risk.push(u8::from(info.in_risk[i]));
        t.penalty.push(u8::from(info.penalty[i]));
        t.served.push(info.served[i].map_or(-1, |d| d as i32));
    }
}

/// A greedy [`Policy`] over the trained behaviour networks (they take the global state).
pub fn behaviour_policy(b: &BehaviourRun) -> Result<Policy> {
    Policy::new(&b.nets, Risk::Mean)
}
