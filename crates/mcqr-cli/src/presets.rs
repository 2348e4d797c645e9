//! The scales `mcqr-cli reproduce` runs at: `tiny` (CI smoke test, seconds), `quick` (the
//! default: the shape of the results in ≤ 15 min on 2 cores), `medium` (the paper's data,
//! episodes and seeds on 10 test tasks, ≈ 34 min) and `paper` (SPEC §5).

use anyhow::{Result, bail};
use cqr_learn::maml::MetaGradMode;
use serde::{Deserialize, Serialize};

/// Everything that sets the size of a reproduction.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Preset {
    /// `tiny`, `quick` or `paper`.
    pub name: String,
    /// Train tasks (paper 10).
    pub train_tasks: usize,
    /// Unseen test tasks (paper 100).
    pub test_tasks: usize,
    /// Support transitions per task (paper 3,000).
    pub support: usize,
    /// Query transitions per task (paper 3,000).
    pub query: usize,
    /// Behaviour policy of the datasets (`mcqr-cli collect --behaviour`).
    pub behaviour: String,
    /// Hidden widths of the Q-networks (paper 256, 256).
    pub hidden: Vec<usize>,
    /// Meta-epochs (paper 100).
    pub meta_epochs: usize,
    /// Tasks sampled per meta-epoch (paper 5).
    pub tasks_per_epoch: usize,
    /// Meta-gradient mode.
    pub meta_mode: MetaGradMode,
    /// Fine-tune epochs of the curves (Fig. 1; paper 50).
    pub curve_epochs: usize,
    /// The epoch Table I reports (paper 20).
    pub table_epoch: usize,
    /// Greedy episodes per evaluation (paper 100).
    pub episodes: usize,
    /// Seeds (independent meta-trainings, inits, fine-tunes and episode draws).
    pub seeds: usize,
    /// Fig. 2a: fine-tune dataset sizes (support + query rows of each test task).
    pub sizes: Vec<usize>,
    /// Fig. 2b: numbers of train tasks for meta-training (0 = random init).
    pub task_counts: Vec<usize>,
    /// Fine-tune epochs of the Fig. 2 points (paper 50).
    pub fig2_epochs: usize,
    /// Fig. 2c: the λ values of the sweep. Each is applied to the same test layouts
    /// (device cells, risk region), so the points differ in λ only.
    pub lambdas: Vec<f64>,
    /// Fig. 2c: test layouts per λ (the first `lambda_tasks` test tasks).
    pub lambda_tasks: usize,
    /// Base seed.
    pub seed: u64,
}

impl Preset {
    /// The named preset.
    pub fn named(name: &str) -> Result<Preset> {
        Ok(match name {
            // A few seconds: every stage and output exists, numbers mean nothing.
            "tiny" => Preset {
                name: name.into(),
                train_tasks: 2,
                test_tasks: 2,
                support: 100,
                query: 100,
                behaviour: "eps-det:0.3".into(),
                hidden: vec![16, 16],
                meta_epochs: 2,
                tasks_per_epoch: 2,
                meta_mode: MetaGradMode::FdHvp,
                curve_epochs: 2,
                table_epoch: 2,
                episodes: 3,
                seeds: 2,
                sizes: vec![100, 200],
                task_counts: vec![0, 1, 2],
                fig2_epochs: 2,
                lambdas: vec![100.0, 1000.0],
                lambda_tasks: 1,
                seed: 0,
            },
            // ≤ 15 min on 2 cores: paper networks and meta-training, fewer and smaller
            // test tasks, fewer episodes, curves to 25 epochs, reduced Fig. 2 sweeps
            // (measured: 30 epochs and one more point in each sweep took 15.4 min).
            "quick" => Preset {
                name: name.into(),
                train_tasks: 10,
                test_tasks: 6,
                support: 1000,
                query: 1000,
                behaviour: "eps-det:0.3".into(),
                hidden: vec![256, 256],
                meta_epochs: 100,
                tasks_per_epoch: 5,
                meta_mode: MetaGradMode::FdHvp,
                curve_epochs: 25,
                table_epoch: 20,
                episodes: 50,
                seeds: 2,
                sizes: vec![500, 2000],
                task_counts: vec![0, 2, 10],
                fig2_epochs: 20,
                // 3 λ × 3 layouts × 2 methods × 2 seeds: about a fifth of the main
                // meta-test's fine-tune work.
                lambdas: vec![100.0, 400.0, 1000.0],
                lambda_tasks: 3,
                seed: 0,
            },
            // The paper's data sizes, networks, meta-training, episodes and seeds on 10 test
            // tasks, curves to 30 epochs, reduced Fig. 2 sweeps: the largest run that fits
            // in about 34 min on 2 cores (the paper preset needs ≈ 13 h there).
            "medium" => Preset {
                name: name.into(),
                train_tasks: 10,
                test_tasks: 10,
                support: 3000,
                query: 3000,
                behaviour: "eps-det:0.3".into(),
                hidden: vec![256, 256],
                meta_epochs: 100,
                tasks_per_epoch: 5,
                meta_mode: MetaGradMode::FdHvp,
                curve_epochs: 30,
                table_epoch: 20,
                episodes: 100,
                seeds: 3,
                sizes: vec![1500, 6000],
                task_counts: vec![0, 2, 10],
                fig2_epochs: 20,
                lambdas: vec![100.0, 400.0, 1000.0],
                lambda_tasks: 3,
                seed: 0,
            },
            // SPEC §5.
            "paper" => Preset {
                name: name.into(),
                train_tasks: 10,
                test_tasks: 100,
                support: 3000,
                query: 3000,
                behaviour: "eps-det:0.3".into(),
                hidden: vec![256, 256],
                meta_epochs: 100,
                tasks_per_epoch: 5,
                meta_mode: MetaGradMode::FdHvp,
                curve_epochs: 50,
                table_epoch: 20,
                episodes: 100,
                seeds: 3,
                sizes: vec![1000, 2500, 5000, 6000],
                task_counts: vec![0, 2, 5, 10],
                fig2_epochs: 50,
                lambdas: vec![100.0, 250.0, 500.0, 750.0, 1000.0],
                lambda_tasks: 10,
                seed: 0,
            },
            other => bail!("--preset {other}: one of tiny, quick, medium, paper"),
        })
    }

    /// Checks the sizes are consistent.
    pub fn validate(&self) -> Result<()> {
        if self.train_tasks == 0 || self.test_tasks == 0 {
            bail!(
                "preset {}: train_tasks and test_tasks must be ≥ 1",
                self.name
            );
        }
        if self.seeds == 0 {
            bail!("--seeds 0: must be ≥ 1");
        }
        if self.table_epoch > self.curve_epochs {
            bail!(
                "preset {}: table_epoch {} > curve_epochs {}",
                self.name,
                self.table_epoch,
                self.curve_epochs
            );
        }
        if self.fig2_epochs > self.curve_epochs {
            bail!(
                "preset {}: fig2_epochs {} > curve_epochs {}",
                self.name,
                self.fig2_epochs,
                self.curve_epochs
            );
        }
        if self.tasks_per_epoch > self.train_tasks {
            bail!(
                "preset {}: tasks_per_epoch {} > train_tasks {}",
                self.name,
                self.tasks_per_epoch,
                self.train_tasks
            );
        }
        if let Some(&n) = self.task_counts.iter().find(|&&n| n > self.train_tasks) {
            bail!(
                "preset {}: task count {n} > train_tasks {}",
                self.name,
                self.train_tasks
            );
        }
        self.validate_lambda_sweep()
    }

    /// Checks the Fig. 2c sweep: at least one λ, each finite and ≥ 0 (what a task accepts,
    /// `uav_env::Task::validate`; the paper's tasks draw λ from {100, 200, …, 1000}), no
    /// value twice, and 1 ≤ `lambda_tasks` ≤ `test_tasks` (the sweep reuses test layouts).
    pub fn validate_lambda_sweep(&self) -> Result<()> {
        if self.lambdas.is_empty() {
            bail!(
                "preset {}: lambdas is empty; give at least one λ (finite, ≥ 0; the paper's tasks use 100, 200, …, 1000)",
                self.name
            );
        }
        if let Some(l) = self.lambdas.iter().find(|l| !(l.is_finite() && **l >= 0.0)) {
            bail!(
                "preset {}: lambdas holds {l}; each λ must be a finite number ≥ 0 (the paper's tasks use 100, 200, …, 1000)",
                self.name
            );
        }
        for (k, l) in self.lambdas.iter().enumerate() {
            if self.lambdas[..k].contains(l) {
                bail!(
                    "preset {}: lambdas holds {l} twice; each λ of the sweep must be distinct",
                    self.name
                );
            }
        }
        if self.lambda_tasks == 0 || self.lambda_tasks > self.test_tasks {
            bail!(
                "preset {}: lambda_tasks {} must be in 1..={} (test_tasks: the sweep reuses the test layouts)",
                self.name,
                self.lambda_tasks,
                self.test_tasks
            );
        }
        Ok(())
    }

    /// Rows of each test task's fine-tune data (support + query).
    pub fn full_rows(&self) -> usize {
        self.support + self.query
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn presets_validate() {
        for name in ["tiny", "quick", "medium", "paper"] {
            Preset::named(name).unwrap().validate().unwrap();
        }
        assert!(Preset::named("huge").is_err());
    }

    fn err_of(p: &Preset) -> String {
        format!("{:#}", p.validate().unwrap_err())
    }

    #[test]
    fn lambda_sweep_errors_name_the_field() {
        let base = Preset::named("tiny").unwrap();

        let mut p = base.clone();
        p.lambdas.clear();
        let e = err_of(&p);
        assert!(e.contains("lambdas is empty"), "{e}");

        for bad in [-1.0, f64::NAN, f64::INFINITY] {
            let mut p = base.clone();
            p.lambdas = vec![100.0, bad];
            let e = err_of(&p);
            assert!(
                e.contains("lambdas holds") && e.contains("finite number ≥ 0"),
                "{e}"
            );
        }

        let mut p = base.clone();
        p.lambdas = vec![100.0, 500.0, 100.0];
        let e = err_of(&p);
        assert!(e.contains("lambdas holds 100 twice"), "{e}");

        let mut p = base.clone();
        p.lambda_tasks = 0;
        let e = err_of(&p);
        assert!(e.contains("lambda_tasks 0 must be in 1..=2"), "{e}");

        let mut p = base.clone();
        p.lambda_tasks = p.test_tasks + 1;
        let e = err_of(&p);
        assert!(e.contains("lambda_tasks 3 must be in 1..=2"), "{e}");

        // λ = 0 is a valid task (no power cost), so it is a valid sweep point.
        let mut p = base;
        p.lambdas = vec![0.0, 1000.0];
        p.validate().unwrap();
    }
}
