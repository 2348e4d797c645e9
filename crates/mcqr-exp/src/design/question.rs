//! `design`'s question as a front end gives it — names, lists and paths, unchecked — and the
//! [`Request`] it builds: every value checked, the analysis plan, the base configuration and
//! the cost model's calibration read; each error names its setting.

use std::path::{Path, PathBuf};

use anyhow::Result;

use super::candidates::{Curves, Learners, Request};
use super::claims::{DEFAULT_CLAIMS, claim};
use super::pilot::check_run_dir;
use crate::config::ExperimentConfig;
use crate::pipeline::Layout;
use crate::plan::Plan;
use crate::plan::estimate::Calibration;
use crate::report::analysis::{CitedPlan, Deltas, Judging};
use crate::setting::Setting;
use crate::{refusal, refuse};

/// What `design` is asked.
#[derive(Debug, Clone)]
pub struct Question {
    /// Runs with rows to estimate the components from, in order of preference (≥ 1).
    pub from: Vec<PathBuf>,
    /// The claims to size by id (empty: [`DEFAULT_CLAIMS`]).
    pub claims: Vec<String>,
    /// δ of metrics over the plan's, `METRIC=VALUE`.
    pub delta: Vec<String>,
    /// The analysis plan file (None: the first run's registered plan).
    pub analysis: Option<PathBuf>,
    /// The base configuration as a preset name …
    pub preset: Option<String>,
    /// … or a TOML file (neither: the first run's `config.toml`).
    pub config: Option<PathBuf>,
    /// The run whose job profiles calibrate the cost model (None: the first run that has
    /// them).
    pub profiles_from: Option<PathBuf>,
    /// Test tasks of the candidates.
    pub tasks: Vec<usize>,
    /// Seeds of the candidates.
    pub seeds: Vec<usize>,
    /// Episodes per evaluation of the candidates.
    pub episodes: Vec<usize>,
    /// Learner sets by name.
    pub learners: Vec<String>,
    /// Curve schedules by name.
    pub curves: Vec<String>,
    /// Cores of the wall time.
    pub cores: usize,
    /// The CPU-hours a design may cost, if any.
    pub budget: Option<f64>,
    /// Count a claim decided only by its power at δ or its equivalence.
    pub at_delta_only: bool,
}

/// Refuses an empty list, or the first value `ok` refuses, naming `setting`.
fn list<T: std::fmt::Debug>(
    setting: Setting,
    v: &[T],
    ok: impl Fn(&T) -> bool,
    allowed: &str,
) -> Result<()> {
    if v.is_empty() {
        refuse!(setting, format!(": give at least one value ({allowed})"));
    }
    if let Some(bad) = v.iter().find(|x| !ok(x)) {
        refuse!(setting, format!(" {bad:?}: allowed {allowed}"));
    }
    Ok(())
}

impl Question {
    /// The request this question asks, every value checked.
    pub fn request(&self) -> Result<Request> {
        if let Some(b) = self.budget
            && !(b.is_finite() && b > 0.0)
        {
            refuse!(
                Setting::Budget,
                format!(" {b}: CPU-hours must be a finite number > 0")
            );
        }
        if self.cores == 0 {
            refuse!(Setting::Cores, " 0: allowed 1 or more");
        }
        if self.from.is_empty() {
            refuse!(Setting::From, ": give at least one run with rows");
        }
        list(
            Setting::Tasks,
            &self.tasks,
            |&t| (2..=10_000).contains(&t),
            "2..=10000 tasks",
        )?;
        list(
            Setting::Seeds,
            &self.seeds,
            |&s| (2..=1000).contains(&s),
            "2..=1000 seeds",
        )?;
        list(
            Setting::Episodes,
            &self.episodes,
            |&e| (1..=100_000).contains(&e),
            "1..=100000 episodes",
        )?;
        let learners = self
            .learners
            .iter()
            .map(|l| Learners::parse(l))
            .collect::<Result<Vec<_>>>()?;
        let curves = self
            .curves
            .iter()
            .map(|c| Curves::parse(c))
            .collect::<Result<Vec<_>>>()?;
        let claims = if self.claims.is_empty() {
            DEFAULT_CLAIMS
                .iter()
                .map(|c| claim(c))
                .collect::<Result<Vec<_>>>()?
        } else {
            self.claims
                .iter()
                .map(|c| claim(c.trim()))
                .collect::<Result<Vec<_>>>()?
        };
        for dir in &self.from {
            check_run_dir(dir, Setting::From)?;
        }
        let cited = match &self.analysis {
            Some(f) => CitedPlan::read(f).map_err(|e| {
                refusal!(Setting::Analysis, format!(" {}", f.display())).caused_by(e)
            })?,
            None => {
                Judging::of_run(&self.from[0])
                    .map_err(|e| self.from_error(e))?
                    .used
            }
        };
        let mut plan = cited.plan.clone();
        apply_deltas(&mut plan.delta, &self.delta)?;
        let (base, base_source) = self.base_config()?;
        let run = self.profiled_run()?;
        let profiled = ExperimentConfig::from_file(&run.join("config.toml")).map_err(|e| {
            refusal!(Setting::ProfilesFrom, format!(" {}", run.display())).caused_by(e)
        })?;
        let profiled_plan = Plan::build(&profiled, &Layout::single(Path::new("")), &[])?;
        let calibration = Calibration::fit(&profiled_plan, &run.join("profiles"))
            .map_err(|e| e.context(format!("calibrating the cost model on {}", run.display())))?;
        Ok(Request {
            from: self.from.clone(),
            base,
            base_source,
            claims,
            plan,
            plan_cite: cited.cite(),
            tasks: self.tasks.clone(),
            seeds: self.seeds.clone(),
            episodes: self.episodes.clone(),
            learners,
            curves,
            cores: self.cores,
            calibration,
            delta_only: self.at_delta_only,
        })
    }

    /// An error reading the first run, said as about it.
    fn from_error(&self, e: anyhow::Error) -> anyhow::Error {
        refusal!(Setting::From, format!(" {}", self.from[0].display()))
            .caused_by(e)
            .into()
    }

    /// The configuration the candidates vary, and where it came from.
    fn base_config(&self) -> Result<(ExperimentConfig, String)> {
        Ok(match (&self.preset, &self.config) {
            (Some(p), _) => (
                ExperimentConfig::preset(p).map_err(|e| refusal!(Setting::Preset).caused_by(e))?,
                format!("preset `{p}`"),
            ),
            (None, Some(f)) => (
                ExperimentConfig::from_file(f).map_err(|e| {
                    refusal!(Setting::Config, format!(" {}", f.display())).caused_by(e)
                })?,
                f.display().to_string(),
            ),
            (None, None) => {
                let f = self.from[0].join("config.toml");
                (
                    ExperimentConfig::from_file(&f).map_err(|e| self.from_error(e))?,
                    f.display().to_string(),
                )
            }
        })
    }

    /// The run whose profiles calibrate the cost model.
    fn profiled_run(&self) -> Result<PathBuf> {
        let has_profiles =
            |d: &Path| d.join("profiles").is_dir() && d.join("config.toml").is_file();
        if let Some(run) = &self.profiles_from {
            if !has_profiles(run) {
                refuse!(
                    Setting::ProfilesFrom,
                    format!(
                        " {}: needs a finished run's config.toml and its profiles/ directory (e.g. docs/results/paper-table1)",
                        run.display()
                    )
                );
            }
            return Ok(run.clone());
        }
        match self.from.iter().find(|d| has_profiles(d)) {
            Some(d) => Ok(d.clone()),
            None => {
                let runs: Vec<String> = self.from.iter().map(|p| p.display().to_string()).collect();
                refuse!(
                    Setting::From,
                    format!(
                        " {}: no run has job profiles (profiles/) to calibrate the cost model; pass ",
                        runs.join(", ")
                    ),
                    Setting::ProfilesFrom,
                    " RUN (e.g. docs/results/paper-table1)"
                )
            }
        }
    }
}

/// `METRIC=VALUE` over the analysis plan's δ, each value checked.
fn apply_deltas(t: &mut Deltas, deltas: &[String]) -> Result<()> {
    for d in deltas {
        let Some((k, v)) = d.split_once('=') else {
            refuse!(
                Setting::Delta,
                format!(" {d:?}: write METRIC=VALUE, e.g. return=0.05")
            );
        };
        let Some(v) = v
            .trim()
            .parse()
            .ok()
            .filter(|v: &f64| v.is_finite() && *v > 0.0)
        else {
            refuse!(
                Setting::Delta,
                format!(" {d:?}: δ must be a finite number > 0")
            );
        };
        let slot = match k.trim() {
            "return" => &mut t.ret,
            "cvar" => &mut t.cvar,
            "violations" => &mut t.violations,
            "aoi" => &mut t.aoi,
            "power" => &mut t.power,
            "epochs" => &mut t.epochs,
            "area" => &mut t.area,
            other => refuse!(
                Setting::Delta,
                format!(
                    " {d:?}: unknown metric {other:?}; allowed return, cvar, violations, aoi, power, epochs, area"
                )
            ),
        };
        *slot = v;
    }
    Ok(())
}
