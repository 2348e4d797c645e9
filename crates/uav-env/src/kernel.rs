//! The step rule of design §1, written once over slices so that [`crate::Env`] (its own
//! vectors) and [`crate::BatchEnv`] (flat arrays of all environments, for cache-friendly
//! batched stepping) run the very same code.

use crate::config::{EnvConfig, Fading};
use crate::rng::EnvRng;
use crate::step::{Step, decode_action};
use crate::task::Task;

/// Config-derived constants, converted once.
#[derive(Debug, Clone)]
pub(crate) struct Dynamics {
    pub grid: i32,
    pub mv: i32,
    pub cell_m2: f64,
    pub h2: f64,
    pub power_factor: f64,
    pub aoi_max: u32,
    pub episode_len: u32,
    pub p_risk: f64,
    pub penalty: f64,
    pub fading: Fading,
    pub p_max_w: f64,
    pub num_actions: u32,
    pub risk_w: i32,
    pub risk_h: i32,
}

/// Task-derived constants of one environment.
#[derive(Debug, Clone, Copy)]
pub(crate) struct TaskView<'a> {
    pub devices: &'a [[i32; 2]],
    /// x0, x1 (exclusive), y0, y1 (exclusive) of the risk region.
    pub risk: [i32; 4],
    pub lambda: f64,
    pub weights: Option<&'a [f64]>,
}

/// The mutable state of one environment.
pub(crate) struct StateMut<'a> {
    pub t: &'a mut u32,
    pub cells: &'a mut [[u32; 2]],
    pub aoi: &'a mut [u32],
    pub rng: &'a mut EnvRng,
}

/// One UAV's diagnostics of a step.
#[derive(Debug, Clone, Copy)]
pub(crate) struct UavRecord {
    /// Transmit power, W (0 without a transmission).
    pub power_w: f64,
    /// Inside the risk region.
    pub in_risk: bool,
    /// Penalised (the risk region or a wasted action).
    pub penalty: bool,
    /// The device it served.
    pub served: Option<u32>,
    /// Its transmission was lost to fading.
    pub lost: bool,
}

/// Where a step writes its per-UAV diagnostics.
pub(crate) trait InfoSink {
    fn record(&mut self, uav: usize, r: UavRecord);
    fn aoi_mean(&mut self, mean: f64);
}

#[inline]
pub(crate) fn in_risk(risk: &[i32; 4], x: i32, y: i32) -> bool {
    x >= risk[0] && x < risk[1] && y >= risk[2] && y < risk[3]
}

impl Dynamics {
    pub fn new(cfg: &EnvConfig) -> Self {
        Dynamics {
            grid: cfg.grid as i32,
            mv: cfg.move_cells as i32,
            cell_m2: cfg.cell_m * cfg.cell_m,
            h2: cfg.altitude_m * cfg.altitude_m,
            power_factor: cfg.power_factor(),
            aoi_max: cfg.aoi_max,
            episode_len: cfg.episode_len,
            p_risk: cfg.p_risk,
            penalty: cfg.penalty,
            fading: cfg.fading,
            p_max_w: cfg.p_max_w,
            num_actions: cfg.num_actions() as u32,
            risk_w: cfg.risk_w as i32,
            risk_h: cfg.risk_h as i32,
        }
    }

    /// The risk rectangle of a task.
    pub fn risk_rect(&self, task: &Task) -> [i32; 4] {
        let [i, j] = task.risk_origin;
        [
            i as i32,
            i as i32 + self.risk_w,
            j as i32,
            j as i32 + self.risk_h,
        ]
    }

    /// New episode: UAVs uniform over the cells outside the risk region (by rejection; the
    /// config guarantees such cells exist), AoI 1, t = 0.
    pub fn reset(&self, risk: &[i32; 4], st: StateMut<'_>) {
        let l = self.grid as u64;
        for cell in st.cells.iter_mut() {
            *cell = loop {
                let c = st.rng.below(l * l);
                let (x, y) = ((c % l) as i32, (c / l) as i32);
                if !in_risk(risk, x, y) {
                    break [x as u32, y as u32];
                }
            };
        }
        st.aoi.fill(1);
        *st.t = 0;
    }

    /// One step in design §1 order; the caller has checked the actions and that t < T.
    #[inline]
    pub fn step<S: InfoSink>(
        &self,
        task: TaskView<'_>,
        st: StateMut<'_>,
        actions: &[u32],
        sink: &mut S,
    ) -> Step {
        // 1. Every device ages by one slot, up to the cap.
        age(st.aoi, self.aoi_max);
        // 2. UAVs in order: move (clamped), risk, then power and serving.
        let n_dev = task.devices.len() as u32;
        let last = self.grid - 1;
        let mut cost = 0.0;
        for (i, (&action, cell)) in actions.iter().zip(st.cells.iter_mut()).enumerate() {
            let (device, direction) = decode_action(action);
            let (mut x, mut y) = (cell[0] as i32, cell[1] as i32);
            match direction {
                1 => x = (x + self.mv).min(last),
                2 => x = (x - self.mv).max(0),
                3 => y = (y + self.mv).min(last),
                4 => y = (y - self.mv).max(0),
                _ => {}
            }
            *cell = [x as u32, y as u32];
            let inside = in_risk(&task.risk, x, y);
            // The draw happens only inside the region, so p_risk ∈ {0, 1} leaves no
            // randomness after reset (the reference trajectories rely on it).
            let penalty = inside && st.rng.bernoulli(self.p_risk);
            if penalty {
                cost += self.penalty;
            }
            let (mut power_w, mut served, mut lost) = (0.0, None, false);
            if device < n_dev {
                let [dx, dy] = task.devices[device as usize];
                let (ex, ey) = (x - dx, y - dy);
                let mut power =
                    (self.cell_m2 * (ex * ex + ey * ey) as f64 + self.h2) * self.power_factor;
                let delivered = match self.fading {
                    Fading::None => true,
                    Fading::Rayleigh => {
                        power /= st.rng.exp1();
                        power <= self.p_max_w
                    }
                };
                if delivered {
                    cost += task.lambda * power;
                    st.aoi[device as usize] = 1;
                    power_w = power;
                    served = Some(device);
                } else {
                    lost = true;
                }
            }
            sink.record(
                i,
                UavRecord {
                    power_w,
                    in_risk: inside,
                    penalty,
                    served,
                    lost,
                },
            );
        }
        // 3. Shared reward, on the AoI after serving.
        // AoI ≤ aoi_max (u32), summed in u64 so no device count can overflow.
        let aoi_sum = sum(st.aoi);
        let aoi_mean = aoi_sum as f64 / n_dev as f64;
        let aoi_term = match task.weights {
            None => aoi_mean,
            Some(w) => w
                .iter()
                .zip(st.aoi.iter())
                .map(|(w, &a)| w * a as f64)
                .sum(),
        };
        sink.aoi_mean(aoi_mean);
        // 4. Time.
        *st.t += 1;
        Step {
            reward: -cost - aoi_term,
            done: *st.t == self.episode_len,
        }
    }
}

// The per-device loops below work in fixed blocks of 8 lanes plus a remainder: with the
// device count only known at run time, this is the shape LLVM reliably vectorises.
const LANES: usize = 8;

/// A ← min(A + 1, cap) for every device.
#[inline(always)]
fn age(aoi: &mut [u32], cap: u32) {
    let (blocks, rest) = aoi.as_chunks_mut::<LANES>();
    for b in blocks {
        for a in b.iter_mut() {
            *a = (*a + 1).min(cap);
        }
    }
    for a in rest {
        *a = (*a + 1).min(cap);
    }
}

/// Σ_d A_d, exact (AoI ≤ 10⁶ and at most 10⁴ devices fit in u64 many times over).
#[inline(always)]
fn sum(aoi: &[u32]) -> u64 {
    let (blocks, rest) = aoi.as_chunks::<LANES>();
    let mut acc = [0u64; LANES];
    for b in blocks {
        for j in 0..LANES {
            acc[j] += b[j] as u64;
        }
    }
    acc.iter().sum::<u64>() + rest.iter().map(|&a| a as u64).sum::<u64>()
}

/// AoIs as f32 (through i32: exact for AoI ≤ 10⁶, and the signed conversion vectorises on
/// every x86-64 while u32 → f32 does not). `out` has the length of `aoi`.
#[inline(always)]
fn aoi_to_f32(aoi: &[u32], out: &mut [f32]) {
    let (o_blocks, o_rest) = out.as_chunks_mut::<LANES>();
    let (a_blocks, a_rest) = aoi.as_chunks::<LANES>();
    for (o, a) in o_blocks.iter_mut().zip(a_blocks) {
        *o = a.map(|v| v as i32 as f32);
    }
    for (o, &a) in o_rest.iter_mut().zip(a_rest) {
        *o = a as i32 as f32;
    }
}

/// Writes the per-UAV observations (x_i, y_i, A_1..A_D) of one environment.
#[inline(always)]
pub(crate) fn write_obs(cells: &[[u32; 2]], aoi: &[u32], out: &mut [f32]) {
    let od = 2 + aoi.len();
    for (cell, o) in cells.iter().zip(out.chunks_exact_mut(od)) {
        o[0] = cell[0] as i32 as f32;
        o[1] = cell[1] as i32 as f32;
        aoi_to_f32(aoi, &mut o[2..]);
    }
}

/// Writes the global state (x_1, y_1, …, x_I, y_I, A_1..A_D) of one environment.
#[inline]
pub(crate) fn write_state(cells: &[[u32; 2]], aoi: &[u32], out: &mut [f32]) {
    let (xy, rest) = out.split_at_mut(2 * cells.len());
    for (c, o) in cells.iter().zip(xy.chunks_exact_mut(2)) {
        o[0] = c[0] as i32 as f32;
        o[1] = c[1] as i32 as f32;
    }
    aoi_to_f32(aoi, &mut rest[..aoi.len()]);
}
