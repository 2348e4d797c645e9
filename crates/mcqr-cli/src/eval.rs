//! `mcqr-cli eval`: meta-test evaluation (design §5, [`mcqr_exp::meta_test`]).

use crate::out::{errln, out};
use std::path::PathBuf;

use anyhow::Result;
use clap::Args;
use cqr_learn::Risk;
use mcqr_exp::finetune::{FinetuneOptimiser, FinetuneRows, FinetuneTarget};
use mcqr_exp::hooks::Progress;
use mcqr_exp::meta_test::{EvalAlgo, EvalConfig, Init, Ready};

use crate::args::{HiddenArg, JobsArg, LossArgs};
use crate::progress::Bars;

/// Flags of `mcqr-cli eval`.
#[derive(Debug, Args)]
pub struct EvalArgs {
    /// Collection directory made by `mcqr-cli collect` (tasks.json, test/*.mcap).
    #[arg(long, value_name = "DIR")]
    data: PathBuf,
    /// Initialisation: a meta-train run directory (or a checkpoint file), or `random`.
    /// A run directory with `seed-K/` subdirectories gives seed K its own networks.
    #[arg(long, value_name = "RUN_DIR|random", default_value = "random")]
    init: Init,
    /// Algorithm: one of the ten (i-dqn … m-ctde-cqr; meta ones fine-tune with their base
    /// loss), or a baseline `random` (RW) / `det` (no fine-tuning).
    #[arg(long, value_name = "ALGO")]
    algo: String,
    /// Offline fine-tune epochs on each test task's dataset (paper: 20 for Table I).
    #[arg(long, value_name = "N", default_value_t = 20,
          value_parser = clap::value_parser!(u64).range(0..=100_000))]
    finetune_epochs: u64,
    /// Greedy online episodes per evaluation (paper: 100).
    #[arg(long, value_name = "N", default_value_t = 100,
          value_parser = clap::value_parser!(u64).range(1..=100_000))]
    episodes: u64,
    /// Acting rule: `mean` (greedy on the mean of the quantiles) or `cvar:β`.
    #[arg(long, value_name = "mean|cvar:β", default_value = "mean")]
    policy: Risk,
    /// Number of seeds (fine-tune shuffles, random inits and episode draws differ per seed).
    #[arg(long, value_name = "N", default_value_t = 1,
          value_parser = clap::value_parser!(u64).range(1..=1000))]
    seeds: u64,
    /// Base seed.
    #[arg(long, value_name = "S", default_value_t = 0, allow_negative_numbers = true, value_parser = crate::args::parse_seed)]
    seed: u64,
    /// Evaluate only the first N test tasks.
    #[arg(long, value_name = "N")]
    max_tasks: Option<usize>,
    /// Use only the first N transitions of each task's fine-tune data (support + query).
    #[arg(long, value_name = "N")]
    max_rows: Option<usize>,
    /// CVaR level α of the returns (design §2: 0.15); `--alpha` is an old name of it.
    #[arg(long, value_name = "α", default_value_t = 0.15, alias = "alpha")]
    cvar_level: f64,
    #[command(flatten)]
    net: HiddenArg,
    #[command(flatten)]
    loss: LossArgs,
    /// The fine-tune's Adam: `one` (one Adam for the fine-tune; default), `per-minibatch`
    /// (a new Adam every minibatch: sign steps) or `per-minibatch-ctde` (as the authors'
    /// files: a new Adam every minibatch for the CTDE learners only).
    #[arg(long, value_name = "NAME", default_value = "one")]
    finetune_optimiser: FinetuneOptimiser,
    /// The fine-tune's target network at step 0: `copy` of the online network (default) or
    /// `independent` (a random init of its own; from a run, the run's own target).
    #[arg(long, value_name = "NAME", default_value = "copy")]
    finetune_target: FinetuneTarget,
    /// Rows of each test task the fine-tune trains on: `support-query` (default) or
    /// `support` (the authors' code).
    #[arg(long, value_name = "NAME", default_value = "support-query")]
    finetune_rows: FinetuneRows,
    #[command(flatten)]
    jobs: JobsArg,
    /// Output directory for metrics.csv, metrics.json, summary.json.
    #[arg(long, value_name = "DIR", value_parser = crate::args::parse_out_dir)]
    out: Option<PathBuf>,
    /// Also record per-step rollouts of the first test task (seed 0, final policy) as an
    /// MCAP file Foxglove plays back (topics /uav/rollout and /uav/task, JSON).
    #[arg(long, value_name = "FILE.mcap")]
    record: Option<PathBuf>,
    /// Overwrite an existing --out evaluation or --record file.
    #[arg(long)]
    force: bool,
    /// Use the --init run's checkpoint even if its status.json says the run is still
    /// running, was killed mid-way or diverged (a warning names what was found).
    #[arg(long)]
    allow_unfinished: bool,
    /// Episodes to record with --record.
    #[arg(long, value_name = "N", default_value_t = 3)]
    record_episodes: usize,
}

fn config_of(args: EvalArgs) -> Result<EvalConfig> {
    let algo = EvalAlgo::parse(&args.algo)?;
    Ok(EvalConfig {
        data: args.data,
        init: args.init,
        algo,
        finetune_epochs: if matches!(algo, EvalAlgo::Baseline(_)) {
            0
        } else {
            args.finetune_epochs as usize
        },
        episodes: args.episodes as usize,
        risk: args.policy,
        seeds: args.seeds as usize,
        seed: args.seed,
        max_tasks: args.max_tasks,
        max_rows: args.max_rows,
        cvar_level: args.cvar_level,
        hidden: args.net.hidden,
        loss: args.loss.settings(),
        finetune_optimiser: args.finetune_optimiser,
        finetune_target: args.finetune_target,
        finetune_rows: args.finetune_rows,
        eval_epochs: None,
        allow_unfinished: args.allow_unfinished,
        extra_risks: Vec::new(),
        extra_risks_epoch: 0,
        threads: args.jobs.threads(),
        record: args.record,
        record_episodes: args.record_episodes,
    })
}

/// Runs `mcqr-cli eval`.
pub fn run(args: EvalArgs) -> Result<()> {
    let (out, force) = (args.out.clone(), args.force);
    let cfg = config_of(args)?;
    let warn = &mut |w: String| errln!("warning: {w}");
    let ready = Ready::prepare(cfg, out.as_deref(), force, &crate::said::Cli, warn)?;
    let cfg = &ready.cfg;
    let bars = Bars::new(&format!("eval {}", cfg.algo.label()));
    let bar = bars.bar(ready.units(), &format!("eval {}", cfg.algo.label()));
    let o = ready.run(bar.as_ref())?;
    bar.finish();
    bars.finish();
    out!("{}", ready.summary(&o));
    Ok(())
}
