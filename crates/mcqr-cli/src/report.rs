//! `mcqr-cli report DIR`: rebuilds a finished reproduction's table, claims, figures and
//! report from its per-cell rows (`rows.csv`, `evals.json`) and `config.toml` alone
//! ([`mcqr_exp::report::rebuild`]); no stage runs.

use crate::out::outln;
use std::path::PathBuf;

use anyhow::{Result, bail};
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
    #[arg(long, value_name = "OUT")]
    out: Option<PathBuf>,
    /// The interval rule of every mean and comparison: `banerjee` (the default:
    /// Banerjee's conservative t²-weighted sum of the task and seed parts, each with its
    /// own t quantile, without any floor), `satterthwaite` (one ν by Satterthwaite's
    /// approximation; under-covers with few seeds) or `quadrature` (the earlier default:
    /// Banerjee's sum with the seeds' part floored at the residual's share). The report
    /// shows every claim under the other rules too.
    #[arg(long, value_name = "RULE", default_value = "banerjee", value_parser = ["banerjee", "satterthwaite", "quadrature"])]
    interval: String,
}

/// Runs `mcqr-cli report`.
pub fn run(args: ReportArgs) -> Result<()> {
    if !args.dir.is_dir() {
        bail!("report {}: not a directory", args.dir.display());
    }
    let out = args.out.unwrap_or_else(|| args.dir.clone());
    let rule = mcqr_exp::stats::Rule::from_name(&args.interval).ok_or_else(|| {
        anyhow::anyhow!(
            "--interval: `{}` is not a rule (banerjee, satterthwaite, quadrature)",
            args.interval
        )
    })?;
    let res = mcqr_exp::stats::with_rule(rule, || mcqr_exp::report::rebuild(&args.dir, &out))?;
    let rows: usize = res.main.iter().map(|o| o.rows.len()).sum::<usize>()
        + res
            .sizes
            .iter()
            .flat_map(|(_, v)| v)
            .chain(res.task_counts.iter().map(|(_, o)| o))
            .chain(res.lambdas.iter().flat_map(|(_, v)| v))
            .map(|o| o.rows.len())
            .sum::<usize>();
    outln!(
        "report `{}`: {rows} rows of {}; see {}/report.md",
        res.config.name,
        args.dir.display(),
        out.display()
    );
    Ok(())
}
