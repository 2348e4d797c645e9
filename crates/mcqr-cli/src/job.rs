//! `mcqr-cli job`: runs one job of a plan (`mcqr-cli plan`), idempotently: a job whose
//! outputs are finished and verified is skipped, and every file is written atomically.

use crate::out::{out, outln};
use std::path::{Path, PathBuf};

use anyhow::Result;
use clap::Args;
use mcqr_exp::executor::Executor;
use mcqr_exp::plan::Plan;

use crate::progress::Bars;

/// Flags of `mcqr-cli job`.
#[derive(Debug, Args)]
pub struct JobArgs {
    /// The plan, `DIR/plan.json` of `mcqr-cli plan`; its paths are relative to `DIR`.
    #[arg(long, value_name = "FILE")]
    plan: PathBuf,
    /// Id of the job to run (`--list` shows them), e.g. `collect/train-003`.
    #[arg(long, value_name = "ID", required_unless_present = "list")]
    id: Option<String>,
    /// List the plan's jobs (id, kind, estimated seconds, priority, cores, dependencies)
    /// and exit.
    #[arg(long, conflicts_with = "id")]
    list: bool,
    /// End with one JSON line for executors, `{"id", "outcome": "ran" | "reused" | "adopted",
    /// "seconds"}`, instead of the text line; with `--list`, one JSON line per job.
    #[arg(long)]
    json: bool,
    #[command(flatten)]
    carry: crate::reproduce::CarryArgs,
}

/// Runs `mcqr-cli job`.
pub fn run(args: JobArgs) -> Result<()> {
    let plan = Plan::load(&args.plan)?;
    let root = args.plan.parent().unwrap_or(Path::new(""));
    let Some(id) = args.id else {
        out!("{}", plan.listing(args.json));
        return Ok(());
    };
    plan.remove_stale_temps(&id, root)?;
    let carry = args.carry.resolve()?;
    let exec = Executor::new(&plan, root)
        .rows_from(carry.from.as_deref())
        .rows_to(carry.to.as_deref());
    let bars = Bars::new(&id);
    mcqr_exp::hooks::Progress::stages(&bars, 1);
    let outcome = exec.run_job(&id, &bars)?;
    bars.finish();
    // The last line is for executors: they read the job's own time from it.
    if args.json {
        outln!("{}", outcome.json(&id));
    } else {
        outln!("{}", outcome.line(&id, &crate::said::Cli));
    }
    Ok(())
}
