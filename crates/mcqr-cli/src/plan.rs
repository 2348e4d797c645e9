//! `mcqr-cli plan`: the reproduction as a job graph, `DIR/plan.json` ([`mcqr_exp::plan`]),
//! for `mcqr-cli job`, the Ray executor (`python -m mcqr_env.ray`) or a Slurm job array.

use crate::out::{errln, outln};
use std::path::PathBuf;

use anyhow::Result;
use clap::Args;
use mcqr_exp::plan::PLAN_FILE;

use crate::reproduce::PlanSource;

/// Flags of `mcqr-cli plan`.
#[derive(Debug, Args)]
pub struct PlanArgs {
    #[command(flatten)]
    source: PlanSource,
    /// Output directory of the reproduction: `plan.json` and `config.toml` are written
    /// into it, and every path of the plan is relative to it.
    #[arg(long, value_name = "DIR", default_value = "reproduce-out", value_parser = crate::args::parse_out_dir)]
    out: PathBuf,
    /// Also print the dependency waves on stdout, one line per wave holding its job ids
    /// separated by spaces: every job of a line can run once the lines above are done
    /// (one Slurm job array per line).
    #[arg(long)]
    print_waves: bool,
    /// Replace a plan of another config or version in `--out` (its finished jobs are
    /// still reused where they match).
    #[arg(long)]
    force: bool,
}

/// Runs `mcqr-cli plan`.
pub fn run(args: PlanArgs) -> Result<()> {
    let c = args.source.config()?;
    let plan = args.source.plan(&c)?;
    plan.install(&args.out, &c, args.force)?;
    errln!("{}", plan.summary(&args.out.join(PLAN_FILE)));
    if args.print_waves {
        for w in &plan.waves() {
            let ids: Vec<&str> = w.iter().map(|j| j.id.as_str()).collect();
            outln!("{}", ids.join(" "));
        }
    }
    Ok(())
}
