//! `mcqr-cli ablation`: the quick-scale protocol under single-factor changes of the
//! default, and each claim's verdict per configuration ([`mcqr_exp::ablation`]).

use crate::out::outln;
use std::path::PathBuf;

use anyhow::Result;
use clap::Args;
use mcqr_exp::ablation::{base_of, layout_of, run_ablation, variants, without};
use mcqr_exp::pipeline::stage_dirs;

use crate::args::JobsArg;
use crate::progress::Bars;
use crate::reproduce::ConfigArgs;

/// Flags of `mcqr-cli ablation`.
#[derive(Debug, Args)]
pub struct AblationArgs {
    // The base configuration (of it only Table I is run: no Fig. 2 sweeps).
    #[command(flatten)]
    base: ConfigArgs,
    /// Leave out these factors (comma separated, e.g. `meta-budget`): their variants are
    /// not run and the table says so.
    #[arg(long, value_name = "FACTOR,…", value_delimiter = ',')]
    skip: Vec<String>,
    /// List the configurations and exit.
    #[arg(long)]
    list: bool,
    /// With --list: also every stage's directory (shared stages have the same one).
    #[arg(long, requires = "list")]
    stages: bool,
    /// Output directory (finished stages in it are reused; data and meta-trainings are
    /// shared between configurations that differ only later).
    #[arg(long, value_name = "DIR", default_value = "ablation-out", value_parser = crate::args::parse_out_dir)]
    out: PathBuf,
    #[command(flatten)]
    jobs: JobsArg,
}

/// Runs `mcqr-cli ablation`.
pub fn run(args: AblationArgs) -> Result<()> {
    let base = base_of(args.base.resolve()?);
    let vars = without(variants(&base), &args.skip)?;
    if args.list {
        for v in &vars {
            outln!("{:<36} {} = {}", v.id, v.factor, v.value);
            if args.stages {
                for (what, dir) in stage_dirs(&v.config, &layout_of(&args.out, v))? {
                    outln!("    {what:<44} {}", dir.display());
                }
            }
        }
        return Ok(());
    }
    let jobs = args.jobs.threads();
    let bars = Bars::new("ablation");
    let cells = run_ablation(&base, &vars, &args.out, jobs, &bars)?;
    bars.finish();
    outln!(
        "ablation of `{}`: {} configurations × claims = {} verdicts; see {}/ablation.md",
        base.name,
        vars.len(),
        cells.len(),
        args.out.display()
    );
    Ok(())
}
