//! [`BatchEnv`]: many environments stepped in one call into flat, contiguous arrays.

use crate::config::EnvConfig;
use crate::env::{Env, check_actions};
use crate::error::{Error, Result};
use crate::kernel::{Dynamics, InfoSink, StateMut, TaskView, UavRecord, write_obs, write_state};
use crate::rng::EnvRng;
use crate::task::Task;

/// `n` environments, each with its own task and generator, stepped together.
///
/// All state lives in flat arrays (cells, AoIs, generators, task constants of every
/// environment side by side), and the step rule is the one [`Env`] runs, so a batch of n
/// equals n single environments bit for bit while touching memory contiguously.
/// Outputs are owned by the batch and overwritten by each [`BatchEnv::step`] (no
/// allocation per step). Environment `k`'s rows are:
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
    cfg: EnvConfig,
    tasks: Vec<Task>,
    dynamics: Dynamics,
    n: usize,
    agents: usize,
    n_dev: usize,
    obs_dim: usize,
    // Task constants, env-major.
    devices: Vec<[i32; 2]>,
    risk: Vec<[i32; 4]>,
    lambda: Vec<f64>,
    weights: Option<Vec<f64>>,
    weighted: Vec<bool>,
    // State, env-major.
    t: Vec<u32>,
    cells: Vec<[u32; 2]>,
    aoi: Vec<u32>,
    rngs: Vec<EnvRng>,
    // Outputs.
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

/// Writes one environment's step diagnostics straight into the batch's output rows.
struct RowSink<'a> {
    power_w: &'a mut [f64],
    in_risk: &'a mut [u8],
    penalty: &'a mut [u8],
    served: &'a mut [i32],
    aoi_mean: &'a mut f64,
}

/// After one environment's step: where its episode `ended`, its final observation into
/// `final_obs` and a fresh episode; then its observation into `obs`.
fn observe_after_step(
    dynamics: &Dynamics,
    risk: &[i32; 4],
    ended: bool,
    st: StateMut<'_>,
    (obs, final_obs): (&mut [f32], &mut [f32]),
) {
    if ended {
        write_obs(st.cells, st.aoi, final_obs);
        let next = StateMut {
            t: st.t,
            cells: &mut *st.cells,
            aoi: &mut *st.aoi,
            rng: st.rng,
        };
        dynamics.reset(risk, next);
    }
    write_obs(st.cells, st.aoi, obs);
}

impl InfoSink for RowSink<'_> {
    #[inline]
    fn record(&mut self, uav: usize, r: UavRecord) {
        self.power_w[uav] = r.power_w;
        self.in_risk[uav] = r.in_risk as u8;
        self.penalty[uav] = r.penalty as u8;
        self.served[uav] = r.served.map_or(-1, |d| d as i32);
    }
    #[inline]
    fn aoi_mean(&mut self, mean: f64) {
        *self.aoi_mean = mean;
    }
}

impl BatchEnv {
    /// One environment per task, all under `cfg`, reset with `seed`.
    pub fn new(cfg: &EnvConfig, tasks: &[Task], seed: u64) -> Result<Self> {
        if tasks.is_empty() {
            return Err(Error::Shape(
                "a batch needs at least one task (n ≥ 1)".into(),
            ));
        }
        cfg.validate()?;
        for (k, t) in tasks.iter().enumerate() {
            t.validate(cfg)
                .map_err(|e| Error::Shape(format!("task of env {k}: {e}")))?;
        }
        let dynamics = Dynamics::new(cfg);
        let (n, agents, n_dev, obs_dim) = (
            tasks.len(),
            cfg.uavs as usize,
            cfg.devices as usize,
            cfg.obs_dim(),
        );
        let weights = tasks.iter().any(|t| t.weights.is_some()).then(|| {
            tasks
                .iter()
                .flat_map(|t| {
                    t.weights
                        .clone()
                        .unwrap_or_else(|| vec![1.0 / n_dev as f64; n_dev])
                })
                .collect()
        });
        let mut batch = BatchEnv {
            devices: tasks
                .iter()
                .flat_map(|t| t.devices.iter().map(|c| [c[0] as i32, c[1] as i32]))
                .collect(),
            risk: tasks.iter().map(|t| dynamics.risk_rect(t)).collect(),
            lambda: tasks.iter().map(|t| t.lambda).collect(),
            weights,
            weighted: tasks.iter().map(|t| t.weights.is_some()).collect(),
            t: vec![0; n],
            cells: vec![[0, 0]; n * agents],
            aoi: vec![1; n * n_dev],
            rngs: vec![EnvRng::seed_from(0); n],
            obs: vec![0.0; n * agents * obs_dim],
            final_obs: vec![0.0; n * agents * obs_dim],
            rewards: vec![0.0; n],
            dones: vec![0; n],
            power_w: vec![0.0; n * agents],
            in_risk: vec![0; n * agents],
            penalty: vec![0; n * agents],
            served: vec![-1; n * agents],
            aoi_mean: vec![0.0; n],
            cfg: cfg.clone(),
            tasks: tasks.to_vec(),
            dynamics,
            n,
            agents,
            n_dev,
            obs_dim,
        };
        batch.reset(seed);
        Ok(batch)
    }

    /// `n` copies of one task.
    pub fn replicate(cfg: &EnvConfig, task: &Task, n: usize, seed: u64) -> Result<Self> {
        Self::new(cfg, &vec![task.clone(); n], seed)
    }

    /// The seed environment `k` of a batch reset with `seed` is reset with (so that
    /// `Env::reset(BatchEnv::env_seed(seed, k))` reproduces it).
    pub fn env_seed(seed: u64, k: usize) -> u64 {
        EnvRng::stream(seed, k as u64).next_u64()
    }

    /// Resets every environment; environment k is seeded with [`BatchEnv::env_seed`].
    pub fn reset(&mut self, seed: u64) {
        for k in 0..self.n {
            self.rngs[k] = EnvRng::seed_from(Self::env_seed(seed, k));
            self.reset_env(k);
            self.write_obs_of(k);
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

    fn reset_env(&mut self, k: usize) {
        let (a, d) = (self.agents, self.n_dev);
        let st = StateMut {
            t: &mut self.t[k],
            cells: &mut self.cells[k * a..(k + 1) * a],
            aoi: &mut self.aoi[k * d..(k + 1) * d],
            rng: &mut self.rngs[k],
        };
        self.dynamics.reset(&self.risk[k], st);
    }

    fn write_obs_of(&mut self, k: usize) {
        let (a, d, per_env) = (self.agents, self.n_dev, self.agents * self.obs_dim);
        write_obs(
            &self.cells[k * a..(k + 1) * a],
            &self.aoi[k * d..(k + 1) * d],
            &mut self.obs[k * per_env..(k + 1) * per_env],
        );
    }

    /// Number of environments.
    pub fn len(&self) -> usize {
        self.n
    }

    /// Always false: a batch has at least one environment.
    pub fn is_empty(&self) -> bool {
        self.n == 0
    }

    /// Agents per environment.
    pub fn num_agents(&self) -> usize {
        self.agents
    }

    /// Observation length per agent.
    pub fn obs_dim(&self) -> usize {
        self.obs_dim
    }

    /// The configuration.
    pub fn config(&self) -> &EnvConfig {
        &self.cfg
    }

    /// The task of every environment.
    pub fn tasks(&self) -> &[Task] {
        &self.tasks
    }

    /// Steps taken in the current episode of every environment.
    pub fn t(&self) -> &[u32] {
        &self.t
    }

    /// A standalone [`Env`] in the current state of environment `k` (for inspection).
    pub fn env(&self, k: usize) -> Result<Env> {
        if k >= self.n {
            return Err(Error::Shape(format!(
                "env index {k} out of range 0..{}",
                self.n
            )));
        }
        let mut env = Env::new(self.cfg.clone(), self.tasks[k].clone())?;
        let (a, d) = (self.agents, self.n_dev);
        env.restore(&crate::EnvState {
            t: self.t[k],
            uav_cells: self.cells[k * a..(k + 1) * a].to_vec(),
            aoi: self.aoi[k * d..(k + 1) * d].to_vec(),
            rng: self.rngs[k].clone(),
        })?;
        Ok(env)
    }

    /// Steps every environment with `actions` (n × I, env-major). All actions are checked
    /// before any environment moves, so a bad action leaves the batch untouched.
    pub fn step(&mut self, actions: &[u32]) -> Result<()> {
        self.check_step_actions(actions)?;
        let (a, d) = (self.agents, self.n_dev);
        let per_env = a * self.obs_dim;
        let dynamics = &self.dynamics;
        let weights = self.weights.as_deref();
        // One pass over all environments, walking every array in lock-step with chunk
        // iterators (no per-row index arithmetic or bounds checks on the hot path).
        let rows = self
            .cells
            .chunks_exact_mut(a)
            .zip(self.aoi.chunks_exact_mut(d))
            .zip(self.devices.chunks_exact(d))
            .zip(self.t.iter_mut().zip(self.rngs.iter_mut()))
            .zip(
                self.risk
                    .iter()
                    .zip(self.lambda.iter())
                    .zip(self.weighted.iter()),
            )
            .zip(
                self.power_w
                    .chunks_exact_mut(a)
                    .zip(self.in_risk.chunks_exact_mut(a)),
            )
            .zip(
                self.penalty
                    .chunks_exact_mut(a)
                    .zip(self.served.chunks_exact_mut(a)),
            )
            .zip(
                self.rewards
                    .iter_mut()
                    .zip(self.dones.iter_mut())
                    .zip(self.aoi_mean.iter_mut()),
            )
            .zip(
                self.obs
                    .chunks_exact_mut(per_env)
                    .zip(self.final_obs.chunks_exact_mut(per_env)),
            )
            .zip(actions.chunks_exact(a))
            .enumerate();
        for (k, row) in rows {
            let (
                (
                    (
                        (
                            (
                                ((((cells, aoi), devices), (t, rng)), ((risk, lambda), weighted)),
                                (power_w, in_risk),
                            ),
                            (penalty, served),
                        ),
                        ((reward, done), aoi_mean),
                    ),
                    (obs, final_obs),
                ),
                acts,
            ) = row;
            let task = TaskView {
                devices,
                risk: *risk,
                lambda: *lambda,
                // Unweighted tasks take the plain mean, exactly as `Env` does.
                weights: weights
                    .filter(|_| *weighted)
                    .map(|w| &w[k * d..(k + 1) * d]),
            };
            let mut sink = RowSink {
                power_w,
                in_risk,
                penalty,
                served,
                aoi_mean,
            };
            let step = dynamics.step(
                task,
                StateMut {
                    t: &mut *t,
                    cells: &mut *cells,
                    aoi: &mut *aoi,
                    rng: &mut *rng,
                },
                acts,
                &mut sink,
            );
            *reward = step.reward;
            *done = step.done as u8;
            let st = StateMut { t, cells, aoi, rng };
            observe_after_step(dynamics, risk, step.done, st, (obs, final_obs));
        }
        Ok(())
    }

    /// Refuses a step's actions unless there are n × I of them, each below the action count,
    /// naming the first bad environment.
    fn check_step_actions(&self, actions: &[u32]) -> Result<()> {
        let (n, a) = (self.n, self.agents);
        if actions.len() != n * a {
            return Err(Error::Action(format!(
                "{} actions given, expected n × uavs = {n} × {a} = {}",
                actions.len(),
                n * a
            )));
        }
        let limit = self.dynamics.num_actions;
        if actions.iter().any(|&x| x >= limit) {
            for (k, acts) in actions.chunks_exact(a).enumerate() {
                check_actions(acts, a, limit)
                    .map_err(|e| Error::Action(format!("env {k}: {e}")))?;
            }
        }
        Ok(())
    }

    /// Writes every environment's global state into `out` (n × state_dim).
    pub fn states_into(&self, out: &mut [f32]) {
        let (a, d) = (self.agents, self.n_dev);
        let rows = self.cells.chunks_exact(a).zip(self.aoi.chunks_exact(d));
        for ((cells, aoi), chunk) in rows.zip(out.chunks_exact_mut(2 * a + d)) {
            write_state(cells, aoi, chunk);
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
