//! `mcqr-cli reproduce`: from nothing to the paper's Table I and figures in one command
//! ([`mcqr_exp::pipeline`]). Finished stages in `--out` are reused.

use crate::out::{out, outln};
use std::path::PathBuf;

use anyhow::Result;
use clap::Args;
use mcqr_exp::config::ExperimentConfig;
use mcqr_exp::executor::{Carry, run_locally_carrying};
use mcqr_exp::pipeline::Layout;
use mcqr_exp::plan::Plan;
use mcqr_exp::profile::Profile;

use crate::args::JobsArg;
use crate::progress::Bars;

/// Which experiment: a preset or a TOML config, and the seed count (shared by
/// `reproduce`, `plan` and `ablation`).
#[derive(Debug, Args)]
pub struct ConfigArgs {
    /// Scale: `tiny` (seconds; a smoke test on cheap data), `quick` (the paper's experiment
    /// at reduced scale; the default), `medium` (the paper's data sizes, episodes and seeds
    /// on 10 test tasks), `paper-table1` (Table I alone at the paper's scale: 100 test
    /// tasks), `meta-question` (does meta-learning help: the four CQR learners, 30 test tasks
    /// of their own stream × 20 seeds, each seed on its own train tasks, curves to 60 epochs)
    /// or `paper` (design §5).
    #[arg(long, value_name = "NAME", conflicts_with = "config")]
    preset: Option<String>,
    /// A TOML config (any preset field; `reproduce --print-config` prints one).
    #[arg(long, value_name = "FILE.toml")]
    config: Option<PathBuf>,
    /// Seeds (overrides the config's `meta_test.seeds`).
    #[arg(long, value_name = "N")]
    seeds: Option<usize>,
    /// `paper` (the paper as written) or `authors` (every factor as the authors' code ran
    /// it: collection penalty 1100, loss convention `authors`, meta outer loss at θ, a new
    /// Adam every CTDE fine-tune minibatch, independent fine-tune target, support-only
    /// fine-tuning). Sets the config's `profile` and every factor key over the preset or
    /// file; to change one factor of a profile, edit its `--print-config` output.
    #[arg(long, value_name = "NAME")]
    profile: Option<Profile>,
}

impl ConfigArgs {
    /// The config the flags select.
    pub fn resolve(&self) -> Result<ExperimentConfig> {
        let (preset, file) = (self.preset.as_deref(), self.config.as_deref());
        ExperimentConfig::select(preset, file, self.profile, self.seeds)
    }
}

/// What `reproduce` and `plan` build a plan from: the experiment, the analysis plan it
/// registers, and further Table I rows.
#[derive(Debug, Args)]
pub struct PlanSource {
    #[command(flatten)]
    experiment: ConfigArgs,
    /// The analysis plan to register (`analysis.toml`: interval rule, δ per metric,
    /// read-out epoch, Fig. 1's windows, claim families); written into `--out` before any
    /// stage runs and judged under by the report. Default: the built-in plan
    /// (`mcqr-cli report DIR` on a run prints it in `DIR/analysis.toml`).
    #[arg(long, value_name = "FILE")]
    analysis: Option<PathBuf>,
    /// Further Table I rows: a rows file (`mcqr-score-rows`) of a policy scored on this
    /// run's data with `mcqr_env.score_policy` (a Python baseline, on exactly the episodes
    /// of ours), read by the report job. May be repeated.
    #[arg(long, value_name = "FILE")]
    extra_rows: Vec<PathBuf>,
}

impl PlanSource {
    /// The config the flags select, the further rows checked.
    pub fn config(&self) -> Result<ExperimentConfig> {
        let c = self.experiment.resolve()?;
        mcqr_exp::pipeline::check_extra_rows(&self.extra_rows)?;
        Ok(c)
    }

    /// The plan of `c` (paths relative to the run's directory), registering the analysis
    /// plan.
    pub fn plan(&self, c: &ExperimentConfig) -> Result<Plan> {
        let layout = Layout::single(std::path::Path::new(""));
        Plan::build(c, &layout, &self.extra_rows)?.with_analysis_file(self.analysis.as_deref())
    }
}

/// Flags of `mcqr-cli reproduce`.
#[derive(Debug, Args)]
pub struct ReproduceArgs {
    #[command(flatten)]
    source: PlanSource,
    /// Print the resolved config as TOML and exit.
    #[arg(long)]
    print_config: bool,
    /// Output directory (finished stages in it are reused).
    #[arg(long, value_name = "DIR", default_value = "reproduce-out", value_parser = crate::args::parse_out_dir)]
    out: PathBuf,
    #[command(flatten)]
    jobs: JobsArg,
    #[command(flatten)]
    carry: CarryArgs,
}

/// Where finished evaluation seeds are carried from and to (shared by `reproduce` and
/// `job`): a run that cannot finish on one machine goes on elsewhere from the committed
/// records.
#[derive(Debug, Args)]
pub struct CarryArgs {
    /// Reuse the rows of evaluation seeds recorded under DIR (a run directory, or a
    /// `--rows-to` directory, laid out as this run's) once this run has recomputed each
    /// seed's inputs and their SHA-256 equal the recorded ones; a seed recorded with other
    /// inputs is named and run.
    #[arg(long, value_name = "DIR")]
    rows_from: Option<PathBuf>,
    /// Copy each evaluation seed's rows and marker (its settings and the SHA-256 of its
    /// inputs) under DIR as it finishes, laid out as the run directory, to commit them.
    #[arg(long, value_name = "DIR", value_parser = crate::args::parse_out_dir)]
    rows_to: Option<PathBuf>,
}

impl CarryArgs {
    /// The carry the flags ask for; `--rows-from` must be a directory.
    pub fn resolve(&self) -> Result<Carry> {
        Carry::checked(self.rows_from.clone(), self.rows_to.clone())
    }
}

/// Runs `mcqr-cli reproduce`.
pub fn run(args: ReproduceArgs) -> Result<()> {
    // Every flag is checked before anything happens, `--print-config` included: a bad
    // value is an error whichever flags come with it.
    let c = args.source.config()?;
    let jobs = args.jobs.threads();
    let carry = args.carry.resolve()?;
    if args.print_config {
        out!("{}", c.to_toml());
        return Ok(());
    }
    let bars = Bars::new(&format!("reproduce {}", c.name));
    let plan = args.source.plan(&c)?;
    let res = run_locally_carrying(&plan, &args.out, jobs, &carry, &bars)?;
    bars.finish();
    outln!(
        "reproduce `{}`: {} stage(s) ran, {} reused, {:.1} s; see {}/report.md",
        c.name,
        bars.ran.load(std::sync::atomic::Ordering::Relaxed),
        bars.reused.load(std::sync::atomic::Ordering::Relaxed),
        res.wall_s,
        args.out.display()
    );
    Ok(())
}
