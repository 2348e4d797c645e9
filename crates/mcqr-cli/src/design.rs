//! `mcqr-cli design`: candidate designs sized from a finished run's rows and the
//! calibrated cost model ([`mcqr_exp::design`]): per claim the expected half-width, power
//! at δ and at the paper's size and the probability of equivalence; per design the CPU and
//! wall time; with `--budget`, the design that decides the most claims within it.

use crate::out::outln;
use std::path::PathBuf;

use anyhow::Result;
use clap::Args;
use mcqr_exp::design::{self, Question};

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

/// Runs `mcqr-cli design`.
pub fn run(args: DesignArgs) -> Result<()> {
    let q = Question {
        from: args.from,
        claims: args.claims,
        delta: args.delta,
        analysis: args.analysis,
        preset: args.preset,
        config: args.config,
        profiles_from: args.profiles_from,
        tasks: args.tasks,
        seeds: args.seeds,
        episodes: args.episodes,
        learners: args.learners,
        curves: args.curves,
        cores: args.cores,
        budget: args.budget,
        at_delta_only: args.at_delta_only,
    };
    let mut req = q.request()?;
    if !q.delta.is_empty() {
        req.plan_cite
            .push_str(&format!(" with --delta {}", q.delta.join(",")));
    }
    let answer = design::run(&req)?;
    outln!("{}", answer.text(&req, q.budget, args.all));
    Ok(())
}
