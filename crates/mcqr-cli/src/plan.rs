//! `mcqr-cli plan`: the reproduction as a job graph, `DIR/plan.json` ([`mcqr_exp::plan`]),
//! for `mcqr-cli job`, the Ray executor (`python -m mcqr_env.ray`) or a Slurm job array.

use crate::out::{errln, outln};
use std::path::{Path, PathBuf};

use anyhow::Result;
use clap::Args;
use mcqr_exp::pipeline::Layout;
use mcqr_exp::plan::{PLAN_FILE, Plan};

use crate::reproduce::{AnalysisArg, ConfigArgs};

/// Flags of `mcqr-cli plan`.
#[derive(Debug, Args)]
pub struct PlanArgs {
    #[command(flatten)]
    experiment: ConfigArgs,
    #[command(flatten)]
    analysis: AnalysisArg,
    /// Further Table I rows files (as `reproduce --extra-rows`), read by the report job.
    #[arg(long, value_name = "FILE")]
    extra_rows: Vec<PathBuf>,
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
    let c = args.experiment.resolve()?;
    mcqr_exp::pipeline::check_extra_rows(&args.extra_rows)?;
    let plan = Plan::build(&c, &Layout::single(Path::new("")), &args.extra_rows)?;
    let plan = args.analysis.apply(plan)?;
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
