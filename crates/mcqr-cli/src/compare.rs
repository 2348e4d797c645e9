//! `mcqr-cli compare BASE OTHER…`: does a change of settings change meta − plain? The paired
//! difference-in-differences of other runs against a base run on their shared (task, seed)
//! cells ([`mcqr_exp::report::did`]), with Benjamini–Hochberg over the rows and an omnibus
//! test; never one run's interval against another's.

use std::path::PathBuf;

use anyhow::Result;
use clap::Args;
use mcqr_exp::report::analysis::{CitedPlan, Judging};

use crate::out::outln;

/// Flags of `mcqr-cli compare`.
#[derive(Debug, Args)]
pub struct CompareArgs {
    /// The base run (a finished run with rows: `config.toml`, `rows.csv`, `evals.json`).
    base: PathBuf,
    /// The other runs, each compared with the base on the cells both have.
    #[arg(required = true)]
    others: Vec<PathBuf>,
    /// The analysis plan (rule, read-out epoch, early window); default: the base run's
    /// registered plan, else the built-in one.
    #[arg(long, value_name = "FILE")]
    analysis: Option<PathBuf>,
    /// Also write the table (markdown) and the rows (JSON, `FILE.json`) here.
    #[arg(long, value_name = "FILE.md")]
    out: Option<PathBuf>,
    /// Replace an existing --out file (and its .json) that holds something else.
    #[arg(long)]
    force: bool,
}

/// Runs `mcqr-cli compare`.
pub fn run(args: CompareArgs) -> Result<()> {
    let plan = match &args.analysis {
        Some(f) => CitedPlan::read(f).map_err(|e| anyhow::anyhow!("--analysis: {e:#}"))?,
        None => Judging::of_run(&args.base)?.used,
    };
    let others: Vec<&std::path::Path> = args.others.iter().map(PathBuf::as_path).collect();
    let did = mcqr_exp::report::did::compare(&args.base, &others, &plan.plan)?;
    let text = did.text(&plan);
    if let Some(out) = &args.out {
        did.write(&text, out, args.force)?;
    }
    outln!("{text}");
    Ok(())
}
