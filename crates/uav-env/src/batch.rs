//! [`BatchEnv`]: many environments stepped in one call into flat, contiguous arrays.

use crate::config::EnvConfig;
use crate::env::Env;
use crate::error::{Error, Result};
use crate::rng::EnvRng;
use crate::task::Task;

/// `n` environments, each with its own task and generator, stepped together.
///
/// Outputs live in flat arrays owned by the batch and overwritten by each
/// [`BatchEnv::step`]: no allocation per step. Environment `k`'s rows are:
///
/// | array | shape | meaning |
/// |---|---|---|
/// | [`obs`](BatchEnv::obs) | (n, I, obs_dim) | observations after the step (after auto-reset for finished envs) |
/// | [`final_obs`](BatchEnv::final_obs) | (n, I, obs_dim) | for envs with `done`, the last observation before the reset |
/// | [`rewards`](BatchEnv::rewards) | (n) | shared reward |
/// | [`dones`](BatchEnv::dones) | (n) | 1 where the episode ended this step (then auto-reset) |
/// | [`power_w`](BatchEnv::power_w) | (n, I) | transmit power, W, without λ |
/// | [`in_risk`](BatchEnv::in_risk), [`penalty`](BatchEnv::penalty) | (n, I) | risk flags, 0/1 |
/// | [`served`](BatchEnv::served) | (n, I) | device served, −1 for none |
/// | [`aoi_mean`](BatchEnv::aoi_mean) | (n) | mean AoI after serving |
///
/// Finished environments reset themselves from their own stream, so a batch run is
/// deterministic for its seed whatever the step count.
#[derive(Debug, Clone)]
pub struct BatchEnv {
    envs: Vec<Env>,
    agents: usize,
    obs_dim: usize,
    obs: Vec<f32>,
    final_obs: Vec<f32>,
    rewards: Vec<f64>,
    dones: Vec<u8>,
    power_w: Vec<f64>,
    in_risk: Vec<u8>,
    penalty: Vec<u8>,
    served: Vec<i32>,
    aoi_mean: Vec<f64>,
}

impl BatchEnv {
    /// One environment per task, all under `cfg`, reset with `seed`.
    pub fn new(cfg: &EnvConfig, tasks: &[Task], seed: u64) -> Result<Self> {
        if tasks.is_empty() {
            return Err(Error::Shape(
                "a batch needs at least one task (n ≥ 1)".into(),
            ));
        }
        let envs = tasks
            .iter()
            .map(|t| Env::new(cfg.clone(), t.clone()))
            .collect::<Result<Vec<_>>>()?;
        let agents = cfg.uavs as usize;
        let obs_dim = cfg.obs_dim();
        let n = envs.len();
        let mut batch = BatchEnv {
            envs,
            agents,
            obs_dim,
            obs: vec![0.0; n * agents * obs_dim],
            final_obs: vec![0.0; n * agents * obs_dim],
            rewards: vec![0.0; n],
            dones: vec![0; n],
            power_w: vec![0.0; n * agents],
            in_risk: vec![0; n * agents],
            penalty: vec![0; n * agents],
            served: vec![-1; n * agents],
            aoi_mean: vec![0.0; n],
        };
        batch.reset(seed);
        Ok(batch)
    }

    /// `n` copies of one task.
    pub fn replicate(cfg: &EnvConfig, task: &Task, n: usize, seed: u64) -> Result<Self> {
        Self::new(cfg, &vec![task.clone(); n], seed)
    }

    /// Resets every environment; environment k uses stream k of `seed`.
    pub fn reset(&mut self, seed: u64) {
        let per_env = self.agents * self.obs_dim;
        for (k, env) in self.envs.iter_mut().enumerate() {
            env.reset(EnvRng::stream(seed, k as u64).next_u64());
            env.observe_all(&mut self.obs[k * per_env..(k + 1) * per_env]);
        }
        self.final_obs.fill(0.0);
        self.rewards.fill(0.0);
        self.dones.fill(0);
        self.power_w.fill(0.0);
        self.in_risk.fill(0);
        self.penalty.fill(0);
        self.served.fill(-1);
        self.aoi_mean.fill(0.0);
    }

    /// Number of environments.
    pub fn len(&self) -> usize {
        self.envs.len()
    }

    /// Always false: a batch has at least one environment.
    pub fn is_empty(&self) -> bool {
        self.envs.is_empty()
    }

    /// Agents per environment.
    pub fn num_agents(&self) -> usize {
        self.agents
    }

    /// Observation length per agent.
    pub fn obs_dim(&self) -> usize {
        self.obs_dim
    }

    /// The environments.
    pub fn envs(&self) -> &[Env] {
        &self.envs
    }

    /// Steps every environment with `actions` (n × I, env-major). All actions are checked
    /// before any environment moves, so a bad action leaves the batch untouched.
    pub fn step(&mut self, actions: &[u32]) -> Result<()> {
        let (n, a) = (self.envs.len(), self.agents);
        if actions.len() != n * a {
            return Err(Error::Action(format!(
                "{} actions given, expected n × uavs = {n} × {a} = {}",
                actions.len(),
                n * a
            )));
        }
        for (k, (env, acts)) in self.envs.iter().zip(actions.chunks_exact(a)).enumerate() {
            env.check_actions(acts)
                .map_err(|e| Error::Action(format!("env {k}: {e}")))?;
        }
        let per_env = a * self.obs_dim;
        for (k, (env, acts)) in self
            .envs
            .iter_mut()
            .zip(actions.chunks_exact(a))
            .enumerate()
        {
            let step = env.step_unchecked(acts);
            self.rewards[k] = step.reward;
            self.dones[k] = step.done as u8;
            let info = env.info();
            self.aoi_mean[k] = info.aoi_mean;
            for i in 0..a {
                let j = k * a + i;
                self.power_w[j] = info.power_w[i];
                self.in_risk[j] = info.in_risk[i] as u8;
                self.penalty[j] = info.penalty[i] as u8;
                self.served[j] = info.served[i].map_or(-1, |d| d as i32);
            }
            let rows = k * per_env..(k + 1) * per_env;
            if step.done {
                env.observe_all(&mut self.final_obs[rows.clone()]);
                env.reset_continue();
            }
            env.observe_all(&mut self.obs[rows]);
        }
        Ok(())
    }

    /// Writes every environment's global state into `out` (n × state_dim).
    pub fn states_into(&self, out: &mut [f32]) {
        let sd = 2 * self.agents + self.obs_dim - 2;
        for (env, chunk) in self.envs.iter().zip(out.chunks_exact_mut(sd)) {
            env.state_into(chunk);
        }
    }

    /// Observations (n, I, obs_dim).
    pub fn obs(&self) -> &[f32] {
        &self.obs
    }
    /// Last observations before auto-reset, valid where `dones` is 1.
    pub fn final_obs(&self) -> &[f32] {
        &self.final_obs
    }
    /// Shared rewards (n).
    pub fn rewards(&self) -> &[f64] {
        &self.rewards
    }
    /// Episode ends (n).
    pub fn dones(&self) -> &[u8] {
        &self.dones
    }
    /// Transmit powers (n, I), W.
    pub fn power_w(&self) -> &[f64] {
        &self.power_w
    }
    /// In-risk flags (n, I).
    pub fn in_risk(&self) -> &[u8] {
        &self.in_risk
    }
    /// Penalty flags (n, I).
    pub fn penalty(&self) -> &[u8] {
        &self.penalty
    }
    /// Served device (n, I), −1 for none.
    pub fn served(&self) -> &[i32] {
        &self.served
    }
    /// Mean AoI after serving (n).
    pub fn aoi_mean(&self) -> &[f64] {
        &self.aoi_mean
    }
}
