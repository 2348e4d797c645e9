//! Tasks (one network layout of the meta-learning distribution) and their distribution.

use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::config::{EnvConfig, is_json, read_text};
use crate::error::{Error, Result};
use crate::rng::EnvRng;

/// One environment of the task distribution: where the devices are, where the risk region
/// is, and how much transmit power costs (λ).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Task {
    /// Cell (x, y) of each device; two devices may share a cell.
    pub devices: Vec<[u32; 2]>,
    /// Origin (i, j) of the risk region: it covers x ∈ [i, i + risk_w − 1], y ∈ [j, j + risk_h − 1].
    pub risk_origin: [u32; 2],
    /// λ: weight of transmit power in the reward.
    pub lambda: f64,
    /// Optional per-device AoI weights δ_d (default 1/D each).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub weights: Option<Vec<f64>>,
}

impl Task {
    /// Checks the task against a config: device count and cells, risk region inside the
    /// grid, λ and weights non-negative.
    pub fn validate(&self, cfg: &EnvConfig) -> Result<()> {
        let l = cfg.grid;
        if self.devices.len() != cfg.devices as usize {
            return Err(Error::task(
                "devices",
                format!("{} cells", self.devices.len()),
                format!("the config has devices = {}", cfg.devices),
            ));
        }
        for (d, cell) in self.devices.iter().enumerate() {
            if cell[0] >= l || cell[1] >= l {
                return Err(Error::task(
                    "devices",
                    format!("device {d} at ({}, {})", cell[0], cell[1]),
                    format!("cells must satisfy 0 ≤ x, y < grid = {l}"),
                ));
            }
        }
        let [i, j] = self.risk_origin;
        if i > l - cfg.risk_w || j > l - cfg.risk_h {
            return Err(Error::task(
                "risk_origin",
                format!("({i}, {j})"),
                format!(
                    "the {}×{} region must lie inside the grid: i in 0..={}, j in 0..={}",
                    cfg.risk_w,
                    cfg.risk_h,
                    l - cfg.risk_w,
                    l - cfg.risk_h
                ),
            ));
        }
        if !(self.lambda.is_finite() && self.lambda >= 0.0) {
            return Err(Error::task(
                "lambda",
                self.lambda,
                "must be a finite number ≥ 0",
            ));
        }
        let cost = cfg.max_step_cost(self.lambda);
        if !(cost.is_finite() && cost <= f64::from(f32::MAX)) {
            return Err(Error::task(
                "lambda",
                self.lambda,
                format!(
                    "must keep the worst step's cost uavs·(penalty + lambda·max power) + aoi_max a finite f32 (it is {cost:e}; max power {:e} W)",
                    cfg.max_power_w()
                ),
            ));
        }
        if let Some(w) = &self.weights {
            if w.len() != cfg.devices as usize {
                return Err(Error::task(
                    "weights",
                    format!("{} values", w.len()),
                    format!("one weight per device ({})", cfg.devices),
                ));
            }
            if let Some(bad) = w.iter().find(|v| !(v.is_finite() && **v >= 0.0)) {
                return Err(Error::task(
                    "weights",
                    bad,
                    "each weight must be a finite number ≥ 0",
                ));
            }
            // The AoI term is Σ_d δ_d·AoI_d ≤ aoi_max·Σ δ (aoi_max with the default 1/D
            // each): the worst step's cost must stay a finite f32 with these weights too.
            let sum: f64 = w.iter().sum();
            let cost = cost - f64::from(cfg.aoi_max) + f64::from(cfg.aoi_max) * sum;
            if !(cost.is_finite() && cost <= f64::from(f32::MAX)) {
                return Err(Error::task(
                    "weights",
                    format!("sum {sum:e}"),
                    format!(
                        "must keep the worst step's cost uavs·(penalty + lambda·max power) + aoi_max·Σ weights a finite f32 (it is {cost:e}); the default is 1/{} each",
                        cfg.devices
                    ),
                ));
            }
        }
        Ok(())
    }

    /// True when cell (x, y) is inside this task's risk region under `cfg`.
    #[inline]
    pub fn in_risk(&self, cfg: &EnvConfig, x: u32, y: u32) -> bool {
        let [i, j] = self.risk_origin;
        x >= i && x < i + cfg.risk_w && y >= j && y < j + cfg.risk_h
    }

    /// Reads one task (`.json` or `.toml`) and validates it against `cfg`.
    pub fn from_file(path: impl AsRef<Path>, cfg: &EnvConfig) -> Result<Self> {
        let path = path.as_ref();
        let text = read_text(path)?;
        let task: Task = parse(path, &text, "task")?;
        task.validate(cfg)?;
        Ok(task)
    }

    /// JSON text of this task.
    pub fn to_json_string(&self) -> String {
        serde_json::to_string_pretty(self).expect("Task always serializes to JSON")
    }
}

/// A list of tasks as stored in a tasks file (`{"tasks": [...]}`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TaskList {
    /// The tasks.
    pub tasks: Vec<Task>,
}

impl TaskList {
    /// Reads a tasks file (`.json` or `.toml`) and validates every task against `cfg`.
    pub fn from_file(path: impl AsRef<Path>, cfg: &EnvConfig) -> Result<Vec<Task>> {
        let path = path.as_ref();
        Self::from_text(&read_text(path)?, path, cfg)
    }

    /// [`TaskList::from_file`] of the text already read from `path`.
    pub fn from_text(text: &str, path: &Path, cfg: &EnvConfig) -> Result<Vec<Task>> {
        let list: TaskList = parse(path, text, "tasks")?;
        for (k, t) in list.tasks.iter().enumerate() {
            t.validate(cfg).map_err(|e| Error::Parse {
                what: "tasks",
                path: path.display().to_string(),
                message: format!("task {k}: {e}"),
            })?;
        }
        Ok(list.tasks)
    }
}

fn parse<T: for<'de> Deserialize<'de>>(path: &Path, text: &str, what: &'static str) -> Result<T> {
    let r = if is_json(path) {
        crate::textfile::json_object(text)
    } else {
        toml::from_str(text).map_err(|e| crate::textfile::short(e.to_string()))
    };
    r.map_err(|message| Error::Parse {
        what,
        path: path.display().to_string(),
        message,
    })
}

/// The paper's task distribution: device cells uniform over the grid (with replacement),
/// risk origin i uniform in [0, L − risk_w], j uniform in [0, L − risk_h], λ uniform over
/// `lambdas` (default {100, 200, …, 1000}).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TaskDistribution {
    /// The configuration tasks are drawn for.
    pub config: EnvConfig,
    /// The λ values to draw from, uniformly.
    pub lambdas: Vec<f64>,
}

impl TaskDistribution {
    /// The paper's distribution for `config`.
    pub fn new(config: &EnvConfig) -> Self {
        TaskDistribution {
            config: config.clone(),
            lambdas: (1..=10).map(|k| 100.0 * k as f64).collect(),
        }
    }

    /// Draws one task from a seed.
    pub fn sample(&self, seed: u64) -> Task {
        let mut rng = EnvRng::seed_from(seed);
        self.sample_with(&mut rng)
    }

    /// Draws `n` tasks, task k from stream k of `seed` (so the first k tasks do not depend on n).
    pub fn sample_n(&self, n: usize, seed: u64) -> Vec<Task> {
        (0..n)
            .map(|k| self.sample_with(&mut EnvRng::stream(seed, k as u64)))
            .collect()
    }

    /// Draws one task from a generator.
    pub fn sample_with(&self, rng: &mut EnvRng) -> Task {
        let c = &self.config;
        let l = c.grid as u64;
        let devices = (0..c.devices)
            .map(|_| [rng.below(l) as u32, rng.below(l) as u32])
            .collect();
        let i = rng.below(l - c.risk_w as u64 + 1) as u32;
        let j = rng.below(l - c.risk_h as u64 + 1) as u32;
        let lambda = if self.lambdas.is_empty() {
            0.0
        } else {
            self.lambdas[rng.below(self.lambdas.len() as u64) as usize]
        };
        Task {
            devices,
            risk_origin: [i, j],
            lambda,
            weights: None,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sampled_tasks_are_valid_and_deterministic() {
        let cfg = EnvConfig::paper();
        let dist = TaskDistribution::new(&cfg);
        let tasks = dist.sample_n(200, 3);
        for t in &tasks {
            t.validate(&cfg).unwrap();
            assert!(dist.lambdas.contains(&t.lambda));
        }
        assert_eq!(tasks, dist.sample_n(200, 3));
        assert_eq!(tasks[..5], dist.sample_n(5, 3)[..]);
        assert_ne!(tasks[0], tasks[1]);
        // The whole origin range is reached: i up to L − 4 = 6, j up to L − 5 = 5.
        assert_eq!(tasks.iter().map(|t| t.risk_origin[0]).max(), Some(6));
        assert_eq!(tasks.iter().map(|t| t.risk_origin[1]).max(), Some(5));
    }

    #[test]
    fn task_round_trips_through_json_and_toml_files() {
        let cfg = EnvConfig::paper();
        let mut t = TaskDistribution::new(&cfg).sample(9);
        t.weights = Some(vec![0.1; 10]);
        let dir = tempfile::tempdir().unwrap();
        let pj = dir.path().join("t.json");
        std::fs::write(&pj, t.to_json_string()).unwrap();
        assert_eq!(Task::from_file(&pj, &cfg).unwrap(), t);
        let pt = dir.path().join("t.toml");
        std::fs::write(&pt, toml::to_string(&t).unwrap()).unwrap();
        assert_eq!(Task::from_file(&pt, &cfg).unwrap(), t);
        let pl = dir.path().join("list.json");
        std::fs::write(
            &pl,
            serde_json::to_string(&TaskList {
                tasks: vec![t.clone(), t.clone()],
            })
            .unwrap(),
        )
        .unwrap();
        assert_eq!(TaskList::from_file(&pl, &cfg).unwrap().len(), 2);
    }

    #[test]
    fn task_validation_names_fields() {
        let cfg = EnvConfig::paper();
        let good = TaskDistribution::new(&cfg).sample(1);
        let field = |t: &Task| match t.validate(&cfg).unwrap_err() {
            Error::Task { field, .. } => field,
            e => panic!("{e}"),
        };
        let mut t = good.clone();
        t.devices.pop();
        assert_eq!(field(&t), "devices");
        let mut t = good.clone();
        t.devices[3] = [10, 0];
        assert_eq!(field(&t), "devices");
        let mut t = good.clone();
        t.risk_origin = [7, 0];
        assert_eq!(field(&t), "risk_origin");
        let mut t = good.clone();
        t.risk_origin = [0, 6];
        assert_eq!(field(&t), "risk_origin");
        let mut t = good.clone();
        t.lambda = -1.0;
        assert_eq!(field(&t), "lambda");
        let mut t = good.clone();
        t.weights = Some(vec![1.0; 3]);
        assert_eq!(field(&t), "weights");
        let mut t = good.clone();
        t.weights = Some(vec![-1.0; 10]);
        assert_eq!(field(&t), "weights");
        // Finite weights whose AoI term overflows an f32 reward (it read "-inf" in the
        // dataset's statistics); large but representable ones are kept.
        let mut t = good.clone();
        t.weights = Some(vec![1e39; 10]);
        assert_eq!(field(&t), "weights");
        let e = t.validate(&cfg).unwrap_err().to_string();
        assert!(e.contains("finite f32") && e.contains("1/10"), "{e}");
        let mut t = good;
        t.weights = Some(vec![1e3; 10]);
        assert!(t.validate(&cfg).is_ok());
    }
}
