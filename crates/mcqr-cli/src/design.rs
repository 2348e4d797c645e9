//! `mcqr-cli design`: candidate designs sized from a finished run's rows and the
//! calibrated cost model ([`mcqr_exp::design`]): per claim the expected half-width, power
//! at δ and at the paper's size and the probability of equivalence; per design the CPU and
//! wall time; with `--budget`, the design that decides the most claims within it.

use crate::out::outln;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use clap::Args;
use mcqr_exp::config::ExperimentConfig;
use mcqr_exp::design::{self, Curves, Learners, Request};
use mcqr_exp::pipeline::Layout;
use mcqr_exp::plan::Plan;
use mcqr_exp::plan::estimate::Calibration;
use mcqr_exp::report::analysis::{CitedPlan, Judging};

/// Flags of `mcqr-cli design`.
#[derive(Debug, Args)]
pub struct DesignArgs {
    /// A finished run with rows (`config.toml`, `rows.csv`, `evals.json`; e.g.
    /// docs/results/paper-table1) to estimate the variance components from. Repeat it: a
    /// claim takes its components from the first run that has its cells (e.g. a run with
    /// the early window's epochs).
    #[arg(long, value_name = "DIR", required = true)]
    from: Vec<PathBuf>,
    /// The claims to size, comma-separated: meta-return-ctde, meta-return-i,
    /// meta-early-ctde, meta-early-i, meta-area-ctde, meta-area-i, cqr-cql-ctde,
    /// cqr-cql-i, cql-dqn-ctde, cql-dqn-i (default: all but the meta-area ones).
    #[arg(long, value_name = "IDS", value_delimiter = ',')]
    claims: Vec<String>,
    /// δ of a metric over the analysis plan's, `METRIC=VALUE`, comma-separated (return,
    /// cvar, violations, aoi, power, epochs, area; the default plan's: return 0.05, cvar
    /// 0.05, violations 1, aoi 0.5, power 0.5, epochs 2, area 0.05).
    #[arg(long, value_name = "METRIC=VALUE", value_delimiter = ',')]
    delta: Vec<String>,
    /// The analysis plan (`analysis.toml`: rule, read-out epoch, windows, δ per metric;
    /// default: the first --from run's registered plan, else the built-in default).
    #[arg(long, value_name = "FILE")]
    analysis: Option<PathBuf>,
    /// The configuration the candidates vary: a preset name (default: the first --from
    /// run's config.toml).
    #[arg(long, value_name = "NAME", conflicts_with = "config")]
    preset: Option<String>,
    /// The configuration the candidates vary, as a TOML file.
    #[arg(long, value_name = "FILE.toml")]
    config: Option<PathBuf>,
    /// A finished run whose job profiles (`RUN/profiles/`, in the run's layout) calibrate
    /// the cost model (default: the first --from run that has them).
    #[arg(long, value_name = "RUN")]
    profiles_from: Option<PathBuf>,
    /// Test tasks of the candidates, comma-separated (each ≥ 2).
    #[arg(long, value_name = "T,…", value_delimiter = ',', default_values_t = [10usize, 20, 30, 50, 100])]
    tasks: Vec<usize>,
    /// Seeds of the candidates, comma-separated (each ≥ 2; meta claims need ≥ 3).
    #[arg(long, value_name = "S,…", value_delimiter = ',', default_values_t = [3usize, 5, 10, 15, 20, 30])]
    seeds: Vec<usize>,
    /// Episodes per evaluation of the candidates, comma-separated (each ≥ 1).
    #[arg(long, value_name = "E,…", value_delimiter = ',', default_values_t = [50usize, 100])]
    episodes: Vec<usize>,
    /// Learner sets, comma-separated: all (every algorithm the configuration evaluates),
    /// cqr (the four CQR learners), ctde-pair (M-CTDE-CQR and CTDE-CQR), ctde (M-CTDE-CQR,
    /// CTDE-CQR, CTDE-CQL, CTDE-DQN and the baselines).
    #[arg(long, value_name = "SET,…", value_delimiter = ',', default_values_t = ["all".to_string(), "cqr".into(), "ctde-pair".into(), "ctde".into()])]
    learners: Vec<String>,
    /// Evaluated curve epochs, comma-separated: readout (0, the read-out epoch and the
    /// last), early (and the early window 1–5), window (every epoch to 20, then the
    /// configuration's points), base (as the configuration).
    #[arg(long, value_name = "SCHEDULE,…", value_delimiter = ',', default_values_t = ["readout".to_string(), "early".into(), "base".into()])]
    curves: Vec<String>,
    /// Cores of the wall time.
    #[arg(long, value_name = "N", default_value_t = 2)]
    cores: usize,
    /// Prints the design that decides the most claims within this many CPU-hours (thread
    /// CPU of every job; > 0), and only candidates within it.
    #[arg(long, value_name = "CPU-HOURS")]
    budget: Option<f64>,
    /// Prints every candidate, not only the cheapest for each number of decided claims.
    #[arg(long)]
    all: bool,
    /// Counts a claim decided only by its power at δ or its probability of equivalence
    /// (by default also by its power at the run's own lower 95% bound, where that lies
    /// beyond δ).
    #[arg(long)]
    at_delta_only: bool,
}

/// The run whose profiles calibrate the cost model.
fn profiled_run(args: &DesignArgs) -> Result<PathBuf> {
    if let Some(run) = &args.profiles_from {
        if !run.join("profiles").is_dir() || !run.join("config.toml").is_file() {
            bail!(
                "--profiles-from {}: needs a finished run's config.toml and its profiles/ directory (e.g. docs/results/paper-table1)",
                run.display()
            );
        }
        return Ok(run.clone());
    }
    args.from
        .iter()
        .find(|d| d.join("profiles").is_dir() && d.join("config.toml").is_file())
        .cloned()
        .with_context(|| {
            format!(
                "--from {}: no run has job profiles (profiles/) to calibrate the cost model; pass --profiles-from RUN (e.g. docs/results/paper-table1)",
                args.from.iter().map(|p| p.display().to_string()).collect::<Vec<_>>().join(", ")
            )
        })
}

fn list<T>(flag: &str, v: &[T], ok: impl Fn(&T) -> bool, allowed: &str) -> Result<()>
where
    T: std::fmt::Debug,
{
    if v.is_empty() {
        bail!("{flag}: give at least one value ({allowed})");
    }
    if let Some(bad) = v.iter().find(|x| !ok(x)) {
        bail!("{flag} {bad:?}: allowed {allowed}");
    }
    Ok(())
}

/// Runs `mcqr-cli design`.
pub fn run(args: DesignArgs) -> Result<()> {
    if let Some(b) = args.budget
        && !(b.is_finite() && b > 0.0)
    {
        bail!("--budget {b}: CPU-hours must be a finite number > 0");
    }
    if args.cores == 0 {
        bail!("--cores 0: allowed 1 or more");
    }
    list(
        "--tasks",
        &args.tasks,
        |&t| (2..=10_000).contains(&t),
        "2..=10000 tasks",
    )?;
    list(
        "--seeds",
        &args.seeds,
        |&s| (2..=1000).contains(&s),
        "2..=1000 seeds",
    )?;
    list(
        "--episodes",
        &args.episodes,
        |&e| (1..=100_000).contains(&e),
        "1..=100000 episodes",
    )?;
    let learners = args
        .learners
        .iter()
        .map(|l| Learners::parse(l, "--learners"))
        .collect::<Result<Vec<_>>>()?;
    let curves = args
        .curves
        .iter()
        .map(|c| Curves::parse(c, "--curves"))
        .collect::<Result<Vec<_>>>()?;
    let claims = if args.claims.is_empty() {
        design::DEFAULT_CLAIMS
            .iter()
            .map(|c| design::claim(c, "--claims"))
            .collect::<Result<Vec<_>>>()?
    } else {
        args.claims
            .iter()
            .map(|c| design::claim(c.trim(), "--claims"))
            .collect::<Result<Vec<_>>>()?
    };
    for dir in &args.from {
        design::check_run_dir(dir, mcqr_exp::setting::Setting::From)?;
    }
    let cited = match &args.analysis {
        Some(f) => CitedPlan::read(f).with_context(|| format!("--analysis {}", f.display()))?,
        None => {
            Judging::of_run(&args.from[0])
                .with_context(|| format!("--from {}", args.from[0].display()))?
                .used
        }
    };
    let mut plan = cited.plan.clone();
    let mut cite = cited.cite();
    apply_deltas(&mut plan.delta, &args.delta)?;
    if !args.delta.is_empty() {
        cite.push_str(&format!(" with --delta {}", args.delta.join(",")));
    }
    let (base, base_source) = base_config(&args)?;
    let run = profiled_run(&args)?;
    let profiled = ExperimentConfig::from_file(&run.join("config.toml"))
        .with_context(|| format!("--profiles-from {}", run.display()))?;
    let profiled_plan = Plan::build(&profiled, &Layout::single(Path::new("")), &[])?;
    let calibration = Calibration::fit(&profiled_plan, &run.join("profiles"))
        .with_context(|| format!("calibrating the cost model on {}", run.display()))?;
    let req = Request {
        from: args.from.clone(),
        base,
        base_source,
        claims,
        plan,
        plan_cite: cite,
        tasks: args.tasks.clone(),
        seeds: args.seeds.clone(),
        episodes: args.episodes.clone(),
        learners,
        curves,
        cores: args.cores,
        calibration,
        delta_only: args.at_delta_only,
    };
    let answer = design::run(&req)?;
    outln!("{}", answer.text(&req, args.budget, args.all));
    Ok(())
}

/// `--delta METRIC=VALUE,…` over the analysis plan's δ.
fn apply_deltas(t: &mut mcqr_exp::report::analysis::Deltas, deltas: &[String]) -> Result<()> {
    for d in deltas {
        let (k, v) = d
            .split_once('=')
            .with_context(|| format!("--delta {d:?}: write METRIC=VALUE, e.g. return=0.05"))?;
        let v: f64 = v
            .trim()
            .parse()
            .ok()
            .filter(|v: &f64| v.is_finite() && *v > 0.0)
            .with_context(|| format!("--delta {d:?}: δ must be a finite number > 0"))?;
        let slot = match k.trim() {
            "return" => &mut t.ret,
            "cvar" => &mut t.cvar,
            "violations" => &mut t.violations,
            "aoi" => &mut t.aoi,
            "power" => &mut t.power,
            "epochs" => &mut t.epochs,
            "area" => &mut t.area,
            other => bail!(
                "--delta {d:?}: unknown metric {other:?}; allowed return, cvar, violations, aoi, power, epochs, area"
            ),
        };
        *slot = v;
    }
    Ok(())
}

/// The configuration the candidates vary: `--preset`, `--config`, or the first `--from`
/// run's, and where it came from.
fn base_config(args: &DesignArgs) -> Result<(ExperimentConfig, String)> {
    Ok(match (&args.preset, &args.config) {
        (Some(p), _) => (
            ExperimentConfig::preset(p).context("--preset")?,
            format!("preset `{p}`"),
        ),
        (None, Some(f)) => (
            ExperimentConfig::from_file(f).with_context(|| format!("--config {}", f.display()))?,
            f.display().to_string(),
        ),
        (None, None) => {
            let f = args.from[0].join("config.toml");
            (
                ExperimentConfig::from_file(&f)
                    .with_context(|| format!("--from {}", args.from[0].display()))?,
                f.display().to_string(),
            )
        }
    })
}
