//! `mcqr-cli plan`: the reproduction as a job graph, `DIR/plan.json` ([`mcqr_exp::plan`]),
//! for `mcqr-cli job`, the Ray executor (`python -m mcqr_env.ray`) or a Slurm job array.

use crate::out::{errln, outln};
use std::path::{Path, PathBuf};

use anyhow::{Result, bail};
use clap::Args;
use mcqr_exp::io::write_atomic;
use mcqr_exp::pipeline::Layout;
use mcqr_exp::plan::{JobKind, PLAN_FILE, Plan};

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
    #[arg(long, value_name = "DIR", default_value = "reproduce-out", value_parser = crate::progress::parse_out_dir)]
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

/// Refuses to replace `dir`'s plan by one of another config, unless `force`.
fn check_existing(dir: &Path, plan: &Plan, force: bool) -> Result<()> {
    let path = dir.join(PLAN_FILE);
    if force || !path.exists() {
        return Ok(());
    }
    match Plan::load(&path) {
        Ok(old) if old == *plan => Ok(()),
        Ok(old) => bail!(
            "--out {}: holds the plan of another config (config SHA-256 {}, `{}`; this one {}, `{}`); choose another --out, or pass --force to replace it",
            dir.display(),
            old.config_sha256,
            old.config.name,
            plan.config_sha256,
            plan.config.name
        ),
        Err(e) => bail!(
            "--out {}: holds a plan this binary does not accept ({}); pass --force to replace it",
            dir.display(),
            crate::said::chain_text(&e)
        ),
    }
}

/// Runs `mcqr-cli plan`.
pub fn run(args: PlanArgs) -> Result<()> {
    let c = args.experiment.resolve()?;
    mcqr_exp::pipeline::check_extra_rows(&args.extra_rows)?;
    let plan = args.analysis.apply(Plan::build(
        &c,
        &Layout::single(Path::new("")),
        &args.extra_rows,
    )?)?;
    check_existing(&args.out, &plan, args.force)?;
    write_atomic(&args.out.join("config.toml"), c.to_toml().as_bytes())?;
    mcqr_exp::plan::register_analysis(&args.out, &plan)?;
    plan.write(&args.out)?;
    let count = |k: JobKind| plan.jobs.iter().filter(|j| j.kind() == k).count();
    let waves = plan.waves();
    let work: f64 = plan.jobs.iter().map(|j| j.cost_s).sum();
    errln!(
        "{}: {} jobs ({} collect tasks, {} manifests, {} meta-training seeds, {} evaluation seeds, 1 report) in {} waves; estimated {:.0} s of work on one core, critical path {:.0} s",
        args.out.join(PLAN_FILE).display(),
        plan.jobs.len(),
        count(JobKind::CollectTask),
        count(JobKind::CollectManifest),
        count(JobKind::MetaTrain),
        count(JobKind::Eval),
        waves.len(),
        work,
        plan.critical_path_s()
    );
    if args.print_waves {
        for w in &waves {
            let ids: Vec<&str> = w.iter().map(|j| j.id.as_str()).collect();
            outln!("{}", ids.join(" "));
        }
    }
    Ok(())
}
