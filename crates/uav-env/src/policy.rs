//! Policies that act on observations, and the paper's two baselines.

use crate::config::EnvConfig;
use crate::env::encode_action;
use crate::error::{Error, Result};
use crate::rng::EnvRng;
use crate::task::Task;

/// Anything that chooses actions for a batch of environments from their observations.
///
/// `obs` holds n × I × obs_dim values (env-major, then agent), `actions` n × I.
pub trait Policy {
    /// Fills `actions` for every environment and agent.
    fn act(&mut self, obs: &[f32], actions: &mut [u32]);
}

/// Baseline "RW": every UAV picks a uniformly random action.
#[derive(Debug, Clone)]
pub struct RandomPolicy {
    num_actions: u64,
    rng: EnvRng,
}

impl RandomPolicy {
    /// Uniform over `cfg`'s actions, seeded.
    pub fn new(cfg: &EnvConfig, seed: u64) -> Self {
        RandomPolicy {
            num_actions: cfg.num_actions() as u64,
            rng: EnvRng::seed_from(seed),
        }
    }
}

impl Policy for RandomPolicy {
    fn act(&mut self, _obs: &[f32], actions: &mut [u32]) {
        for a in actions.iter_mut() {
            *a = self.rng.below(self.num_actions) as u32;
        }
    }
}

/// Baseline "det" (paper §IV): the devices are split among the UAVs by area — the grid is
/// cut into I vertical strips of equal width and UAV i owns the devices in strip i (a UAV
/// whose strip has no device shares all devices). Each step a UAV targets its device with
/// the largest AoI (lowest index on ties), schedules it, and makes the move that brings
/// it closest to that device (hovering once there). It ignores the risk region.
#[derive(Debug, Clone)]
pub struct DetPolicy {
    agents: usize,
    obs_dim: usize,
    grid: i64,
    mv: i64,
    devices: Vec<[i64; 2]>,
    owned: Vec<Vec<u32>>,
}

impl DetPolicy {
    /// The det policy for `task` under `cfg`.
    pub fn new(cfg: &EnvConfig, task: &Task) -> Result<Self> {
        task.validate(cfg)?;
        let agents = cfg.uavs as usize;
        let mut owned = vec![Vec::new(); agents];
        for (d, c) in task.devices.iter().enumerate() {
            let strip = (c[0] as usize * agents) / cfg.grid as usize;
            owned[strip.min(agents - 1)].push(d as u32);
        }
        let all: Vec<u32> = (0..cfg.devices).collect();
        for o in owned.iter_mut().filter(|o| o.is_empty()) {
            o.clone_from(&all);
        }
        Ok(DetPolicy {
            agents,
            obs_dim: cfg.obs_dim(),
            grid: cfg.grid as i64,
            mv: cfg.move_cells as i64,
            devices: task
                .devices
                .iter()
                .map(|c| [c[0] as i64, c[1] as i64])
                .collect(),
            owned,
        })
    }

    fn act_one(&self, agent: usize, obs: &[f32]) -> u32 {
        let (x, y) = (obs[0] as i64, obs[1] as i64);
        let aoi = &obs[2..];
        let mut target = self.owned[agent][0];
        for &d in &self.owned[agent] {
            if aoi[d as usize] > aoi[target as usize] {
                target = d;
            }
        }
        let [tx, ty] = self.devices[target as usize];
        let last = self.grid - 1;
        let moves = [
            (x, y),
            ((x + self.mv).min(last), y),
            ((x - self.mv).max(0), y),
            (x, (y + self.mv).min(last)),
            (x, (y - self.mv).max(0)),
        ];
        let mut best = 0;
        let mut best_d = i64::MAX;
        for (w, (nx, ny)) in moves.iter().enumerate() {
            let d = (nx - tx).pow(2) + (ny - ty).pow(2);
            if d < best_d {
                best_d = d;
                best = w;
            }
        }
        encode_action(target, best as u32)
    }
}

impl Policy for DetPolicy {
    fn act(&mut self, obs: &[f32], actions: &mut [u32]) {
        for (k, a) in actions.iter_mut().enumerate() {
            let agent = k % self.agents;
            *a = self.act_one(agent, &obs[k * self.obs_dim..(k + 1) * self.obs_dim]);
        }
    }
}

/// The named baselines.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Baseline {
    /// Uniform random actions ("RW").
    Random,
    /// The deterministic shortest-path scheduler ("det").
    Det,
}

impl std::str::FromStr for Baseline {
    type Err = Error;
    fn from_str(s: &str) -> Result<Self> {
        match s {
            "random" | "rw" => Ok(Baseline::Random),
            "det" => Ok(Baseline::Det),
            other => Err(Error::config("policy", other, "one of: random, det")),
        }
    }
}

impl Baseline {
    /// The policy for `task`, seeded where it is random.
    pub fn build(self, cfg: &EnvConfig, task: &Task, seed: u64) -> Result<Box<dyn Policy + Send>> {
        Ok(match self {
            Baseline::Random => Box::new(RandomPolicy::new(cfg, seed)),
            Baseline::Det => Box::new(DetPolicy::new(cfg, task)?),
        })
    }
}
