//! The UAV network environment ([`Env`]): design §1 dynamics, step for step.

use serde::{Deserialize, Serialize};

use crate::config::EnvConfig;
use crate::error::{Error, Result};
use crate::kernel::{
    Dynamics, InfoSink, StateMut, TaskView, UavRecord, in_risk, write_obs, write_state,
};
use crate::rng::EnvRng;
use crate::task::Task;

pub use crate::step::{DIRECTIONS, Step, decode_action, encode_action};

/// Per-step diagnostics of every UAV (design §1), overwritten by each step.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct StepInfo {
    /// Transmit power of the device each UAV served, W, without λ (0 when none).
    pub power_w: Vec<f64>,
    /// The UAV's cell after moving is inside the risk region (one violation).
    pub in_risk: Vec<bool>,
    /// The risk penalty fired for this UAV.
    pub penalty: Vec<bool>,
    /// The device each UAV served, if any.
    pub served: Vec<Option<u32>>,
    /// With Rayleigh fading: the scheduled packet was lost (required power above `p_max_w`).
    pub lost: Vec<bool>,
    /// Mean AoI over devices after serving (unweighted).
    pub aoi_mean: f64,
}

impl StepInfo {
    fn new(uavs: usize) -> Self {
        StepInfo {
            power_w: vec![0.0; uavs],
            in_risk: vec![false; uavs],
            penalty: vec![false; uavs],
            served: vec![None; uavs],
            lost: vec![false; uavs],
            aoi_mean: 0.0,
        }
    }

    fn clear(&mut self) {
        self.power_w.fill(0.0);
        self.in_risk.fill(false);
        self.penalty.fill(false);
        self.served.fill(None);
        self.lost.fill(false);
        self.aoi_mean = 0.0;
    }
}

/// Everything that changes during an episode: a plain, serializable snapshot.
/// [`Env::restore`] of a snapshot followed by steps equals never having saved.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EnvState {
    /// Steps taken in this episode.
    pub t: u32,
    /// Cell (x, y) of every UAV.
    pub uav_cells: Vec<[u32; 2]>,
    /// AoI of every device.
    pub aoi: Vec<u32>,
    /// The environment's generator.
    pub rng: EnvRng,
}

/// The UAV-assisted IoT network of Eldeeb & Alves (design §1).
///
/// | | |
/// |---|---|
/// | agents | I UAVs, `uav_0` … `uav_{I−1}` (paper: 2) |
/// | action | one integer in [0, 5(D+1)) per UAV: device d = a div 5 (d = D: none), move w = a mod 5 ∈ {hover, +x, −x, +y, −y} |
/// | observation | (x_i, y_i, A_1, …, A_D) as f32, per UAV |
/// | global state | (x_1, y_1, …, x_I, y_I, A_1, …, A_D) |
/// | reward | shared: r = −P − Σ_d δ_d A_d |
/// | episode | T steps (paper: 100), then `done` |
///
/// **Reward, worked example** (first step of the authors' reference episode 0, λ = 300):
/// UAV 1 hovers at (5, 0) and serves device 5 at (3, 5): squared distance 29 cells =
/// 290 000 m², plus h² = 10 000 m², times (2⁵ − 1)·10⁻¹²/10⁻³ gives p = 9.3 mW. UAV 2 at
/// (3, 3) serves device 9 at (0, 7): p = 8.06 mW. The AoIs are 2 except the two just
/// served (1): mean 1.8. So r = −300·(0.0093 + 0.00806) − 1.8 = −7.008.
#[derive(Debug, Clone)]
pub struct Env {
    cfg: EnvConfig,
    task: Task,
    dynamics: Dynamics,
    devices: Vec<[i32; 2]>,
    risk: [i32; 4],
    state: EnvState,
    info: StepInfo,
}

impl InfoSink for StepInfo {
    #[inline]
    fn record(&mut self, uav: usize, r: UavRecord) {
        self.power_w[uav] = r.power_w;
        self.in_risk[uav] = r.in_risk;
        self.penalty[uav] = r.penalty;
        self.served[uav] = r.served;
        self.lost[uav] = r.lost;
    }
    #[inline]
    fn aoi_mean(&mut self, mean: f64) {
        self.aoi_mean = mean;
    }
}

impl Env {
    /// A new environment for `task` under `cfg` (both validated), reset with seed 0.
    pub fn new(cfg: EnvConfig, task: Task) -> Result<Self> {
        cfg.validate()?;
        task.validate(&cfg)?;
        let uavs = cfg.uavs as usize;
        let dynamics = Dynamics::new(&cfg);
        let mut env = Env {
            devices: task
                .devices
                .iter()
                .map(|c| [c[0] as i32, c[1] as i32])
                .collect(),
            risk: dynamics.risk_rect(&task),
            dynamics,
            state: EnvState {
                t: 0,
                uav_cells: vec![[0, 0]; uavs],
                aoi: vec![1; cfg.devices as usize],
                rng: EnvRng::seed_from(0),
            },
            info: StepInfo::new(uavs),
            cfg,
            task,
        };
        env.reset(0);
        Ok(env)
    }

    /// The configuration.
    pub fn config(&self) -> &EnvConfig {
        &self.cfg
    }

    /// The task.
    pub fn task(&self) -> &Task {
        &self.task
    }

    /// Number of UAVs (agents).
    pub fn num_agents(&self) -> usize {
        self.cfg.uavs as usize
    }

    /// Steps taken in this episode.
    pub fn t(&self) -> u32 {
        self.state.t
    }

    /// Cells of the UAVs.
    pub fn uav_cells(&self) -> &[[u32; 2]] {
        &self.state.uav_cells
    }

    /// AoI of the devices.
    pub fn aoi(&self) -> &[u32] {
        &self.state.aoi
    }

    /// Diagnostics of the last step.
    pub fn info(&self) -> &StepInfo {
        &self.info
    }

    /// True when the episode has reached T steps.
    pub fn is_done(&self) -> bool {
        self.state.t >= self.cfg.episode_len
    }

    /// Starts a new episode, seeding the environment's generator with `seed`.
    pub fn reset(&mut self, seed: u64) {
        self.state.rng = EnvRng::seed_from(seed);
        self.reset_continue();
    }

    /// Starts a new episode drawing from the generator's current stream (no reseed): what
    /// batched environments do on auto-reset.
    pub fn reset_continue(&mut self) {
        let st = StateMut {
            t: &mut self.state.t,
            cells: &mut self.state.uav_cells,
            aoi: &mut self.state.aoi,
            rng: &mut self.state.rng,
        };
        self.dynamics.reset(&self.risk, st);
        self.info.clear();
    }

    /// Starts a new episode with the UAVs at given cells (e.g. to replay a recorded
    /// trajectory); the cells must be in the grid and outside the risk region.
    pub fn reset_to(&mut self, seed: u64, cells: &[[u32; 2]]) -> Result<()> {
        if cells.len() != self.num_agents() {
            return Err(Error::Shape(format!(
                "{} start cells given, expected one per UAV ({})",
                cells.len(),
                self.num_agents()
            )));
        }
        for (i, c) in cells.iter().enumerate() {
            if c[0] >= self.cfg.grid || c[1] >= self.cfg.grid {
                return Err(Error::Shape(format!(
                    "start cell of uav {i} ({}, {}) is outside the {g}×{g} grid",
                    c[0],
                    c[1],
                    g = self.cfg.grid
                )));
            }
            if in_risk(&self.risk, c[0] as i32, c[1] as i32) {
                return Err(Error::Shape(format!(
                    "start cell of uav {i} ({}, {}) is inside the risk region; UAVs start outside it",
                    c[0], c[1]
                )));
            }
        }
        self.state.rng = EnvRng::seed_from(seed);
        self.state.uav_cells.copy_from_slice(cells);
        self.state.t = 0;
        self.state.aoi.fill(1);
        self.info.clear();
        Ok(())
    }

    /// Checks an action vector: one action per UAV, each in [0, 5(D+1)).
    pub fn check_actions(&self, actions: &[u32]) -> Result<()> {
        check_actions(actions, self.num_agents(), self.dynamics.num_actions)
    }

    /// One step with the UAVs' actions (design §1 order: AoI increment; per UAV move, risk,
    /// power and serve; reward after serving; done at T).
    pub fn step(&mut self, actions: &[u32]) -> Result<Step> {
        self.check_actions(actions)?;
        if self.is_done() {
            return Err(Error::EpisodeOver { t: self.state.t });
        }
        let task = TaskView {
            devices: &self.devices,
            risk: self.risk,
            lambda: self.task.lambda,
            weights: self.task.weights.as_deref(),
        };
        let st = StateMut {
            t: &mut self.state.t,
            cells: &mut self.state.uav_cells,
            aoi: &mut self.state.aoi,
            rng: &mut self.state.rng,
        };
        Ok(self.dynamics.step(task, st, actions, &mut self.info))
    }

    /// Writes the observation of UAV `agent`, (x, y, A_1..A_D), into `out` (length obs_dim).
    #[inline]
    pub fn observe(&self, agent: usize, out: &mut [f32]) {
        write_obs(
            &self.state.uav_cells[agent..agent + 1],
            &self.state.aoi,
            out,
        );
    }

    /// Writes every UAV's observation into `out` (length uavs × obs_dim, agent-major).
    #[inline]
    pub fn observe_all(&self, out: &mut [f32]) {
        write_obs(&self.state.uav_cells, &self.state.aoi, out);
    }

    /// Observations of every UAV as a new vector.
    pub fn observations(&self) -> Vec<f32> {
        let mut v = vec![0.0; self.num_agents() * self.cfg.obs_dim()];
        self.observe_all(&mut v);
        v
    }

    /// Writes the global state (x_1, y_1, …, x_I, y_I, A_1..A_D) into `out` (length state_dim).
    pub fn state_into(&self, out: &mut [f32]) {
        write_state(&self.state.uav_cells, &self.state.aoi, out);
    }

    /// The global state as a new vector.
    pub fn state(&self) -> Vec<f32> {
        let mut v = vec![0.0; self.cfg.state_dim()];
        self.state_into(&mut v);
        v
    }

    /// A snapshot of everything that changes during an episode.
    pub fn snapshot(&self) -> EnvState {
        self.state.clone()
    }

    /// Restores a snapshot taken from an environment of the same config and task.
    pub fn restore(&mut self, state: &EnvState) -> Result<()> {
        if state.uav_cells.len() != self.num_agents() || state.aoi.len() != self.devices.len() {
            return Err(Error::Shape(format!(
                "snapshot has {} UAVs and {} devices, this environment {} and {}",
                state.uav_cells.len(),
                state.aoi.len(),
                self.num_agents(),
                self.devices.len()
            )));
        }
        if state.t > self.cfg.episode_len
            || state
                .uav_cells
                .iter()
                .any(|c| c[0] >= self.cfg.grid || c[1] >= self.cfg.grid)
            || state.aoi.iter().any(|&a| a == 0 || a > self.cfg.aoi_max)
        {
            return Err(Error::Shape(
                "snapshot does not fit this config (t, cells or AoI out of range)".into(),
            ));
        }
        self.state = state.clone();
        self.info.clear();
        Ok(())
    }
}

/// Checks one environment's action vector: `agents` actions, each below `num_actions`.
pub(crate) fn check_actions(actions: &[u32], agents: usize, num_actions: u32) -> Result<()> {
    if actions.len() != agents {
        return Err(Error::Action(format!(
            "{} actions given, expected one per UAV ({agents})",
            actions.len()
        )));
    }
    if let Some((i, a)) = actions.iter().enumerate().find(|(_, a)| **a >= num_actions) {
        return Err(Error::Action(format!(
            "action {a} of uav {i} is out of range: allowed 0..{num_actions} (5 × (devices + 1))"
        )));
    }
    Ok(())
}
