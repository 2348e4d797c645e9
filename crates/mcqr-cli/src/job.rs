//! `mcqr-cli job`: runs one job of a plan (`mcqr-cli plan`), idempotently: a job whose
//! outputs are finished and verified is skipped, and every file is written atomically.

use crate::out::outln;
use std::path::{Path, PathBuf};

use anyhow::Result;
use clap::Args;
use mcqr_exp::executor::{Executor, Outcome};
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
        for j in &plan.jobs {
            if args.json {
                outln!(
                    "{}",
                    serde_json::json!({"id": j.id, "kind": j.kind().name(), "cost_s": j.cost_s,
                        "priority_s": j.priority_s, "num_cpus": j.num_cpus, "deps": j.deps})
                );
            } else {
                outln!(
                    "{:<40} {:<16} {:>9.1} s  priority {:>9.1} s  {} cpu  <- {}",
                    j.id,
                    j.kind().name(),
                    j.cost_s,
                    j.priority_s,
                    j.num_cpus,
                    j.deps.join(" ")
                );
            }
        }
        return Ok(());
    };
    let job = plan.job(&id)?;
    // Temporary files that killed writers of this job left (those of live writers stay).
    for o in &job.outputs {
        let p = root.join(o);
        for dir in [Some(p.as_path()), p.parent()].into_iter().flatten() {
            if dir.is_dir() {
                mcqr_exp::io::remove_stale_temps(dir)?;
            }
        }
    }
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
        return Ok(());
    }
    match outcome {
        Outcome::Ran(s) => outln!("job {id}: ran {s:.3} s"),
        Outcome::Reused => outln!("job {id}: reused (outputs finished and verified)"),
        Outcome::Adopted => outln!(
            "job {id}: adopted from --rows-from (its recorded inputs hash the same as this run's)"
        ),
    }
    Ok(())
}
