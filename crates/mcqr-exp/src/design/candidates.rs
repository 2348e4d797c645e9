//! The candidate designs: learner sets, evaluated curves, their shapes and costs, and the run that sizes them.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};

use super::claims::{ClaimSpec, deltas_of};
use super::pilot::{Pilot, read_run};
use super::predict::{Prediction, predict};
use crate::config::ExperimentConfig;
use crate::pipeline::Layout;
use crate::plan::Plan;
use crate::plan::estimate::{self, Calibration};
use crate::refuse;
use crate::report::analysis::AnalysisPlan;
use crate::setting::Setting;
use crate::stats::Rule;

/// Which learners a candidate runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum Learners {
    /// Every algorithm the base configuration evaluates.
    All,
    /// The four CQR learners.
    Cqr,
    /// M-CTDE-CQR and CTDE-CQR.
    CtdePair,
    /// The centralised learners the claims compare (M-CTDE-CQR, CTDE-CQR, CTDE-CQL, CTDE-DQN)
    /// and the baselines: the CTDE side of the offline-RL and meta claims.
    Ctde,
}

impl Learners {
    /// Every set.
    pub const ALL: [Learners; 4] = [
        Learners::All,
        Learners::Cqr,
        Learners::CtdePair,
        Learners::Ctde,
    ];

    /// Its name on the command line.
    pub fn name(self) -> &'static str {
        match self {
            Learners::All => "all",
            Learners::Cqr => "cqr",
            Learners::CtdePair => "ctde-pair",
            Learners::Ctde => "ctde",
        }
    }

    /// The set named `name`, or an error naming the setting `learners` and the allowed
    /// names.
    pub fn parse(name: &str) -> Result<Learners> {
        name.parse()
            .map_err(|e| crate::refusal!(Setting::Learners, format!(": {e}")).into())
    }

    pub(super) fn keeps(self, slug: &str) -> bool {
        match self {
            Learners::All => true,
            Learners::Cqr => ["i-cqr", "ctde-cqr", "m-i-cqr", "m-ctde-cqr"].contains(&slug),
            Learners::CtdePair => ["ctde-cqr", "m-ctde-cqr"].contains(&slug),
            Learners::Ctde => {
                ["ctde-dqn", "ctde-cql", "ctde-cqr", "m-ctde-cqr"].contains(&slug)
                    || uav_env::BASELINES.contains(&slug)
            }
        }
    }
}

/// Which fine-tune epochs a candidate evaluates (its curves run to the base's last epoch).
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum Curves {
    /// Epoch 0, the read-out epoch and the last (`meta_test.curve_points = []`).
    Readout,
    /// Those and the early window, epochs 1–5.
    Early,
    /// Every epoch up to the area's last (1–20), then the base's points.
    Window,
    /// As the base configuration.
    Base,
}

impl Curves {
    /// Every schedule.
    pub const ALL: [Curves; 4] = [Curves::Readout, Curves::Early, Curves::Window, Curves::Base];

    /// Its name on the command line.
    pub fn name(self) -> &'static str {
        match self {
            Curves::Readout => "readout",
            Curves::Early => "early",
            Curves::Window => "window",
            Curves::Base => "base",
        }
    }

    /// The schedule named `name`, or an error naming the setting `curves` and the allowed
    /// names.
    pub fn parse(name: &str) -> Result<Curves> {
        name.parse()
            .map_err(|e| crate::refusal!(Setting::Curves, format!(": {e}")).into())
    }
}

crate::finetune::by_name!(Learners: "learner set", Curves: "curve schedule");

/// One point of the grid of candidate designs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub struct Shape {
    /// Test tasks T.
    pub tasks: usize,
    /// Seeds S.
    pub seeds: usize,
    /// Episodes per evaluation.
    pub episodes: usize,
    /// Learners.
    pub learners: Learners,
    /// Evaluated curve epochs.
    pub curves: Curves,
}

/// A candidate design and what it predicts.
#[derive(Debug, Clone, PartialEq)]
pub struct Candidate {
    /// Its shape.
    pub shape: Shape,
    /// Its evaluated fine-tune epochs.
    pub epochs: Vec<usize>,
    /// Predicted thread-CPU seconds.
    pub cpu_s: f64,
    /// Predicted wall seconds on the cores asked for.
    pub wall_s: f64,
    /// Per claim (in the order asked): its prediction, None where the design cannot
    /// judge it (a learner or epoch missing, or too few seeds) or the pilot lacks it.
    pub claims: Vec<Option<Prediction>>,
}

impl Candidate {
    /// Claims it decides ([`Prediction::decides`]).
    pub fn decided(&self, delta_only: bool) -> usize {
        self.claims
            .iter()
            .flatten()
            .filter(|p| p.decides(delta_only))
            .count()
    }

    /// Claims whose paper's size it tells apart from no effect
    /// ([`Prediction::answers_paper`]).
    pub fn paper_answers(&self) -> usize {
        self.claims
            .iter()
            .flatten()
            .filter(|p| p.answers_paper())
            .count()
    }

    /// What a candidate is ranked by: claims decided, then paper's sizes answered.
    pub fn score(&self, delta_only: bool) -> (usize, usize) {
        (self.decided(delta_only), self.paper_answers())
    }
}

/// What `design` is asked.
#[derive(Debug, Clone)]
pub struct Request {
    /// Runs with rows to estimate the components from, in order of preference.
    pub from: Vec<PathBuf>,
    /// The base configuration the candidates vary.
    pub base: ExperimentConfig,
    /// Where the base came from, for the header.
    pub base_source: String,
    /// The claims.
    pub claims: Vec<&'static ClaimSpec>,
    /// The analysis plan: its rule, read-out epoch, windows and δ per metric.
    pub plan: AnalysisPlan,
    /// Where the plan came from, as the header cites it.
    pub plan_cite: String,
    /// The grid.
    pub tasks: Vec<usize>,
    /// Seeds.
    pub seeds: Vec<usize>,
    /// Episodes.
    pub episodes: Vec<usize>,
    /// Learner sets.
    pub learners: Vec<Learners>,
    /// Curve schedules.
    pub curves: Vec<Curves>,
    /// Cores of the wall time.
    pub cores: usize,
    /// The calibration of the cost model.
    pub calibration: Calibration,
    /// Count a claim decided only by its power at δ or its equivalence, not by its power
    /// at the run's own lower bound.
    pub delta_only: bool,
}

/// `design`'s answer.
#[derive(Debug, Clone)]
pub struct Answer {
    /// The rule the half-widths follow.
    pub rule: Rule,
    /// Per claim asked: its components (None: no run of `from` has its cells).
    pub pilots: Vec<Option<Pilot>>,
    /// Every candidate, cheapest first.
    pub candidates: Vec<Candidate>,
    /// As the request's.
    pub delta_only: bool,
}

/// The base with the shape's sizes and curve schedule set, no Fig. 2 sweeps.
fn configure(
    base: &ExperimentConfig,
    shape: &Shape,
    plan: &AnalysisPlan,
) -> Result<ExperimentConfig> {
    let mut c = base.clone();
    c.data.test_tasks = shape.tasks;
    c.meta_test.seeds = shape.seeds;
    c.meta_test.episodes = shape.episodes;
    c.figures.enabled = false;
    let last = c.meta_test.curve_epochs;
    let upto = |n: usize| (1..=n.min(last)).collect::<Vec<_>>();
    match shape.curves {
        Curves::Readout => c.meta_test.curve_points = Some(Vec::new()),
        Curves::Early => c.meta_test.curve_points = Some(upto(plan.early_window[1])),
        Curves::Window => {
            let mut v = upto(plan.area_window[1]);
            if let Some(pts) = &base.meta_test.curve_points {
                v.extend(pts.iter().copied().filter(|&e| e > plan.area_window[1]));
            }
            c.meta_test.curve_points = if v.len() == last { None } else { Some(v) };
        }
        Curves::Base => {}
    }
    c.validate().with_context(|| {
        format!(
            "the base configuration `{}` with {} tasks × {} seeds × {} episodes, curves `{}`",
            base.name,
            shape.tasks,
            shape.seeds,
            shape.episodes,
            shape.curves.name()
        )
    })?;
    Ok(c)
}

/// The algorithm of a meta-training or evaluation job id (`meta/ALGO/seed-K`,
/// `eval/PLACE/ALGO/seed-K`).
fn job_algo(id: &str) -> Option<&str> {
    let parts: Vec<&str> = id.split('/').collect();
    match parts.as_slice() {
        ["meta", a, ..] => Some(a),
        ["eval", _, a, ..] => Some(a),
        _ => None,
    }
}

/// Runs `design`: the components of every claim, then every candidate of the grid.
pub fn run(req: &Request) -> Result<Answer> {
    if req.claims.is_empty() {
        refuse!(Setting::Claims, ": name at least one claim");
    }
    let rule = req.plan.rule;
    if req.base.meta_test.table_epoch != req.plan.readout_epoch {
        bail!(
            "the base configuration `{}` reads Table I at epoch {} (meta_test.table_epoch), the analysis plan `{}` at epoch {} (readout_epoch): make them agree",
            req.base.name,
            req.base.meta_test.table_epoch,
            req.plan.name,
            req.plan.readout_epoch
        );
    }
    let deltas = deltas_of(&req.plan);
    let pilots = pilots_of(req)?;
    let mut candidates = Vec::new();
    for &tasks in &req.tasks {
        for &seeds in &req.seeds {
            for &episodes in &req.episodes {
                for &curves in &req.curves {
                    let shape = Shape {
                        tasks,
                        seeds,
                        episodes,
                        learners: Learners::All,
                        curves,
                    };
                    let c = configure(&req.base, &shape, &req.plan)?;
                    let plan = Plan::build(&c, &Layout::single(Path::new("")), &[])?;
                    candidates.extend(of_plan(req, &plan, shape, &pilots, &deltas));
                }
            }
        }
    }
    candidates.sort_by(|a, b| a.cpu_s.total_cmp(&b.cpu_s).then(a.shape.cmp(&b.shape)));
    Ok(Answer {
        rule,
        pilots,
        candidates,
        delta_only: req.delta_only,
    })
}

/// Each claim's pilot: its components from the first `--from` run holding its paired
/// cells (refused when no run holds any).
fn pilots_of(req: &Request) -> Result<Vec<Option<Pilot>>> {
    let mut runs = Vec::new();
    for dir in &req.from {
        runs.push((dir.clone(), read_run(dir, Setting::From)?));
    }
    let pilots: Vec<Option<Pilot>> = req
        .claims
        .iter()
        .map(|spec| {
            runs.iter()
                .find_map(|(d, r)| Pilot::of(d, r, spec, &req.plan))
        })
        .collect();
    if pilots.iter().all(Option::is_none) {
        refuse!(
            Setting::From,
            format!(
                " {}: no run holds the paired cells of any claim asked ({}): it needs both learners of a claim with ≥ 2 tasks and ≥ 2 seeds",
                req.from
                    .iter()
                    .map(|p| p.display().to_string())
                    .collect::<Vec<_>>()
                    .join(", "),
                req.claims
                    .iter()
                    .map(|c| c.id)
                    .collect::<Vec<_>>()
                    .join(", ")
            )
        );
    }
    Ok(pilots)
}

/// The candidates of one plan (tasks × seeds × episodes × curves of `shape0`), one per
/// learner set that evaluates a learner: its cost and each claim's prediction.
fn of_plan(
    req: &Request,
    plan: &Plan,
    shape0: Shape,
    pilots: &[Option<Pilot>],
    deltas: &BTreeMap<String, f64>,
) -> Vec<Candidate> {
    let secs: Vec<f64> = plan
        .jobs
        .iter()
        .map(|j| req.calibration.job_s(plan, j))
        .collect();
    let epochs = plan.config.eval_epochs();
    let evaluated: Vec<String> = plan
        .jobs
        .iter()
        .filter_map(|j| job_algo(&j.id).filter(|_| j.id.starts_with("eval/")))
        .map(str::to_string)
        .collect();
    let mut candidates = Vec::new();
    for &learners in &req.learners {
        let keep: Vec<bool> = plan
            .jobs
            .iter()
            .map(|j| job_algo(&j.id).is_none_or(|a| learners.keeps(a)))
            .collect();
        if !plan
            .jobs
            .iter()
            .zip(&keep)
            .any(|(j, k)| *k && j.id.starts_with("eval/"))
        {
            continue;
        }
        let cpu_s: f64 = secs
            .iter()
            .zip(&keep)
            .filter(|(_, k)| **k)
            .map(|(s, _)| s)
            .sum();
        let wall_s = estimate::wall_s(plan, &keep, &secs, req.cores);
        let claims = req
            .claims
            .iter()
            .zip(pilots)
            .map(|(spec, pilot)| {
                let pilot = pilot.as_ref()?;
                let has = spec
                    .slugs()
                    .iter()
                    .all(|s| learners.keeps(s) && evaluated.iter().any(|e| e == s));
                let epochs_ok = spec
                    .read
                    .epochs(&req.plan)
                    .iter()
                    .all(|e| epochs.contains(e));
                if !(has && epochs_ok) {
                    return None;
                }
                let delta = *deltas.get(spec.delta_key)?;
                predict(
                    pilot,
                    spec,
                    shape0.tasks,
                    shape0.seeds,
                    shape0.episodes,
                    delta,
                    req.plan.rule,
                )
            })
            .collect();
        candidates.push(Candidate {
            shape: Shape { learners, ..shape0 },
            epochs: epochs.clone(),
            cpu_s,
            wall_s,
            claims,
        });
    }
    candidates
}
