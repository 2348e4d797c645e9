//! `mcqr-cli report DIR`: rebuilds a finished reproduction's table, claims, figures and
//! report from its per-cell rows (`rows.csv`, `evals.json`) and `config.toml` alone
//! ([`mcqr_exp::report::rebuild`]); no stage runs.

use crate::out::outln;
use std::path::PathBuf;

use anyhow::Result;
use clap::Args;

/// Flags of `mcqr-cli report`.
#[derive(Debug, Args)]
pub struct ReportArgs {
    /// A reproduction's output directory: it must hold `config.toml`, `rows.csv` and
    /// `evals.json`.
    #[arg(value_name = "DIR")]
    dir: PathBuf,
    /// Where to write the rebuilt report (default: DIR itself). A directory other than DIR
    /// also gets a copy of the rows and `config.toml`, so it can be rebuilt in turn.
    #[arg(long, value_name = "OUT", value_parser = crate::args::parse_out_dir)]
    out: Option<PathBuf>,
    /// The interval rule of every mean and comparison, instead of the analysis plan's:
    /// `banerjee` (the default plan's: Banerjee's conservative t²-weighted sum of the task
    /// and seed parts, each with its own t quantile, without any floor), `satterthwaite`
    /// (one ν by Satterthwaite's approximation; under-covers with few seeds) or
    /// `quadrature` (Banerjee's sum with the seeds' part floored at the residual's share).
    /// A rule other than the plan's re-judges the run, and the report says so; every
    /// report shows each claim under the other rules too.
    #[arg(long, value_name = "RULE", value_parser = ["banerjee", "satterthwaite", "quadrature"])]
    interval: Option<String>,
    /// Judge under the analysis plan in FILE (an `analysis.toml`) instead of the run's
    /// registered one (or, for a run that predates its plan, the built-in default); the
    /// report says "re-judged under plan X, registered plan Y" with both SHA-256s.
    #[arg(long, value_name = "FILE")]
    analysis: Option<PathBuf>,
}

/// Runs `mcqr-cli report DIR`.
pub fn run(args: ReportArgs) -> Result<()> {
    use mcqr_exp::report::analysis::{CitedPlan, Judging};
    let out = args.out.unwrap_or_else(|| args.dir.clone());
    let mut judging = Judging::of_run(&args.dir)?;
    if let Some(file) = &args.analysis {
        judging.used = CitedPlan::read(file).map_err(|e| anyhow::anyhow!("--analysis: {e:#}"))?;
    }
    if let Some(name) = &args.interval {
        judging = judging.with_rule_named(name, &crate::said::Cli)?;
    }
    let res = mcqr_exp::report::rebuild_with(&args.dir, &out, &judging)?;
    outln!(
        "report `{}`: {} rows of {}; see {}/report.md",
        res.config.name,
        res.row_count(),
        args.dir.display(),
        out.display()
    );
    Ok(())
}
