//! The variance components of a claim's paired differences, read from a finished run's rows.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use anyhow::Result;
use statrs::distribution::{ChiSquared, ContinuousCDF};
use uav_env::Metric;

use super::claims::ClaimSpec;
use crate::report::analysis::AnalysisPlan;
use crate::report::{Results, find, rows_at, units_of};
use crate::setting::Setting;
use crate::stats::{Summary, Unit, paired_differences};
use crate::{refusal, refuse};

/// One claim's variance components, from one run's cells.
#[derive(Debug, Clone, PartialEq)]
pub struct Pilot {
    /// The run they come from.
    pub run: PathBuf,
    /// Its tasks T and seeds S (the complete rectangle of the paired cells).
    pub tasks: usize,
    /// S.
    pub seeds: usize,
    /// Episodes of its evaluations (e₀).
    pub episodes: usize,
    /// The observed mean difference.
    pub mean: f64,
    /// The lower end of its 95% interval under the rule (the smallest effect the run
    /// allows the claimed way).
    pub lower: f64,
    /// (MS_T, MS_S, MS_E).
    pub ms: (f64, f64, f64),
    /// σ̂²_task.
    pub task: f64,
    /// σ̂²_seed, the point estimate (not used for predictions).
    pub seed_point: f64,
    /// The upper 95% bound of σ²_seed (used).
    pub seed_upper: f64,
    /// σ̂²_res.
    pub residual: f64,
}

/// The paired cells of `spec` in `res`, when it has every epoch the claim reads.
fn cells(res: &Results, spec: &ClaimSpec, plan: &AnalysisPlan) -> Option<Vec<(Unit, f64)>> {
    let (oa, ob) = (find(&res.main, spec.a)?, find(&res.main, spec.b)?);
    let per_cell = |o: &crate::meta_test::EvalOutput| -> Option<Vec<(Unit, f64)>> {
        let mut sum: BTreeMap<Unit, (f64, usize)> = BTreeMap::new();
        let epochs = spec.read.epochs(plan);
        for &e in &epochs {
            let at: Vec<_> = rows_at(o, e).into_iter().filter(|r| r.epoch == e).collect();
            if at.is_empty() {
                return None;
            }
            for (u, x) in units_of(&at, Metric::NormalizedReturn) {
                let s = sum.entry(u).or_insert((0.0, 0));
                s.0 += x;
                s.1 += 1;
            }
        }
        Some(
            sum.into_iter()
                .map(|(u, (s, n))| {
                    (
                        u,
                        if n == epochs.len() {
                            s / n as f64
                        } else {
                            f64::NAN
                        },
                    )
                })
                .collect(),
        )
    };
    Some(paired_differences(&per_cell(oa)?, &per_cell(ob)?))
}

/// The lower `p` quantile of χ² with `df` degrees of freedom.
fn chi2_quantile(p: f64, df: f64) -> f64 {
    ChiSquared::new(df).map_or(f64::NAN, |c| c.inverse_cdf(p))
}

impl Pilot {
    /// The components of `spec` in the run `dir` read as `res`; None when the run lacks
    /// one of its learners or epochs, or has fewer than 2 tasks or seeds.
    pub fn of(dir: &Path, res: &Results, spec: &ClaimSpec, plan: &AnalysisPlan) -> Option<Pilot> {
        let d = cells(res, spec, plan)?;
        let s = Summary::of_units(&d, plan.rule);
        if s.design != crate::stats::Design::TwoWay {
            return None;
        }
        let c = s.components;
        let (t, sd) = (s.tasks as f64, s.seeds as f64);
        let chi = chi2_quantile(0.025, sd - 1.0);
        let seed_upper = (((sd - 1.0) * c.ms_seed / chi - c.ms_residual) / t).max(0.0);
        let episodes = [spec.a, spec.b]
            .iter()
            .filter_map(|l| find(&res.main, l))
            .map(|o| o.config.episodes)
            .min()
            .unwrap_or(0);
        Some(Pilot {
            run: dir.to_path_buf(),
            tasks: s.tasks,
            seeds: s.seeds,
            episodes,
            mean: s.mean,
            lower: s.lo(),
            ms: (c.ms_task, c.ms_seed, c.ms_residual),
            task: c.task,
            seed_point: c.seed,
            seed_upper,
            residual: c.residual,
        })
    }

    /// σ²_res with `episodes` episodes per evaluation (conservative both ways: see the
    /// module's notes).
    pub fn residual_at(&self, episodes: usize) -> f64 {
        if episodes > 0 && episodes < self.episodes {
            self.residual * self.episodes as f64 / episodes as f64
        } else {
            self.residual
        }
    }
}

/// Refuses `dir` (given by `flag`) unless it holds a finished run's rows: `config.toml`,
/// `rows.csv`, `evals.json`.
pub fn check_run_dir(dir: &Path, setting: Setting) -> Result<()> {
    if !dir.is_dir() {
        refuse!(
            setting,
            format!(
                " {}: no such directory (a finished run with rows, e.g. docs/results/paper-table1)",
                dir.display()
            )
        );
    }
    for f in [
        "config.toml",
        crate::report::rows::ROWS_FILE,
        crate::report::rows::EVALS_FILE,
    ] {
        if !dir.join(f).is_file() {
            refuse!(
                setting,
                format!(
                    " {}: no {f}; design needs a finished run with rows (config.toml, rows.csv, evals.json), e.g. docs/results/paper-table1",
                    dir.display()
                )
            );
        }
    }
    Ok(())
}

/// Reads the rows of the run in `dir` (its `config.toml`, `rows.csv`, `evals.json`).
pub fn read_run(dir: &Path, setting: Setting) -> Result<Results> {
    check_run_dir(dir, setting)?;
    crate::report::read_run(dir).map_err(|e| {
        refusal!(setting, format!(" {}", dir.display()))
            .caused_by(e)
            .into()
    })
}
