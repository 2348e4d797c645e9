//! `mcqr-cli collect`: offline datasets for a set of train and test tasks
//! ([`mcqr_exp::collect`]).
//!
//! Writes `OUT/train/train-NNN.mcap`, `OUT/test/test-NNN.mcap` (one self-describing MCAP
//! file per task, design §3) and, last, `OUT/tasks.json`: the manifest.

use crate::out::outln;
use std::io::Write;
use std::path::PathBuf;

use anyhow::Result;
use clap::Args;
use mcqr_exp::collect::{
    CollectSettings, DataWindow, Existing, TaskSource, collect, plan, plan_text,
};
use uav_env::{Behaviour, EnvConfig, SplitSizes};

use crate::args::JobsArg;
use crate::progress::Bars;

/// Flags of `mcqr-cli collect`.
#[derive(Debug, Args)]
pub struct CollectArgs {
    /// Number of train tasks (paper: 10). With --tasks-file: take the first N tasks of
    /// the file as train tasks (default: the manifest's train tasks, or 10).
    #[arg(long, value_name = "N", allow_negative_numbers = true)]
    train_tasks: Option<usize>,
    /// Number of test tasks (paper: 100). With --tasks-file: the M tasks after the train
    /// tasks (default: the manifest's test tasks, or the rest of the list).
    #[arg(long, value_name = "M", allow_negative_numbers = true)]
    test_tasks: Option<usize>,
    /// Seed of everything random: task sampling, env resets, risk draws, behaviour actions.
    #[arg(long, value_name = "S", default_value_t = 0, allow_negative_numbers = true, value_parser = crate::args::parse_seed)]
    seed: u64,
    /// Output directory; gets train/*.mcap, test/*.mcap and tasks.json.
    #[arg(long, value_name = "DIR", value_parser = crate::args::parse_out_dir)]
    out: PathBuf,
    /// Behaviour policy: random, det, eps-det:ε (ε-mixture of det and random, ε in [0, 1]),
    /// or dqn (the paper's online DQN, keeping its late experience).
    #[arg(long, value_name = "POLICY", default_value = "eps-det:0.3")]
    behaviour: Behaviour,
    /// Transitions in each task's support split.
    #[arg(long, value_name = "N", default_value_t = 3000, allow_negative_numbers = true,
          value_parser = clap::value_parser!(i64).range(1..=100_000_000))]
    support: i64,
    /// Transitions in each task's query split.
    #[arg(long, value_name = "N", default_value_t = 3000, allow_negative_numbers = true,
          value_parser = clap::value_parser!(i64).range(1..=100_000_000))]
    query: i64,
    /// With --behaviour dqn: episodes of online DQN training per task (paper: 300).
    #[arg(long, value_name = "N", default_value_t = 300, allow_negative_numbers = true,
          value_parser = clap::value_parser!(i64).range(1..=1_000_000))]
    dqn_episodes: i64,
    /// With --behaviour dqn: experience row where the kept support window starts (the
    /// query window follows it). Default: the window ends 1/15 of the run before its end,
    /// as the authors' 22,000–28,000 of 30,000 steps.
    #[arg(long, value_name = "ROW", allow_negative_numbers = true,
          value_parser = clap::value_parser!(i64).range(0..))]
    dqn_keep_from: Option<i64>,
    /// With --behaviour dqn and no --dqn-keep-from: the kept rows, `authors` (their
    /// 22,000–28,000 of 30,000; default) or `final` (the last --support + --query rows).
    #[arg(
        long,
        value_name = "NAME",
        default_value = "authors",
        conflicts_with = "dqn_keep_from"
    )]
    dqn_window: DataWindow,
    /// Read the tasks from a file instead of sampling them: a tasks list
    /// (`{"tasks": [...]}`, .json or .toml) or the tasks.json of an earlier collect.
    #[arg(long, value_name = "F")]
    tasks_file: Option<PathBuf>,
    /// Environment config file (.json or .toml; fields not given keep the paper's values).
    #[arg(long, value_name = "F")]
    config: Option<PathBuf>,
    #[command(flatten)]
    jobs: JobsArg,
    /// Risk penalty under which the rewards are collected, when not the env's (the
    /// authors collected at 1100 and evaluate at 300); recorded in every dataset.
    #[arg(long, value_name = "P")]
    collection_penalty: Option<f64>,
    /// Print what would be collected, write nothing.
    #[arg(long)]
    dry_run: bool,
    /// Overwrite an existing collection in --out (its *.mcap files and tasks.json).
    #[arg(long, conflicts_with = "resume")]
    force: bool,
    /// Complete an interrupted collection in --out: keep its finished task files that
    /// match these settings, collect the rest (the result is byte-identical to an
    /// uninterrupted run).
    #[arg(long)]
    resume: bool,
}

/// The flags as the library's settings.
fn settings_of(args: &CollectArgs) -> Result<CollectSettings> {
    let mut s = CollectSettings::new(args.behaviour.clone());
    s.train_tasks = args.train_tasks;
    s.test_tasks = args.test_tasks;
    s.seed = args.seed;
    s.sizes = SplitSizes {
        support: args.support as usize,
        query: args.query as usize,
    };
    s.dqn_episodes = args.dqn_episodes as usize;
    s.dqn_keep_from = args.dqn_keep_from.map(|r| r as usize);
    s.window = args.dqn_window;
    s.tasks = match &args.tasks_file {
        Some(p) => TaskSource::File(p.clone()),
        None => TaskSource::Sampled,
    };
    s.config = match &args.config {
        Some(p) => Some(
            EnvConfig::from_file(p)
                .map_err(|e| anyhow::anyhow!("--config {}: {e}", p.display()))?,
        ),
        None => None,
    };
    s.collection_penalty = args.collection_penalty;
    s.threads = args.jobs.threads();
    Ok(s)
}

/// Runs `mcqr-cli collect`.
pub fn run(args: CollectArgs) -> Result<()> {
    let settings = settings_of(&args)?;
    let plan = plan(&settings)?;
    // A bad MCQR_MEMORY_LIMIT is an error, in a dry run too.
    mcqr_exp::collect::memory_limit()?;
    let (out, threads) = (&args.out, settings.threads);
    if args.dry_run {
        let text = plan_text(&plan, out, threads, args.force, crate::said::flag);
        // A closed pipe (`| head`) ends the listing quietly.
        let _ = std::io::stdout().lock().write_all(text.as_bytes());
        // A plan a real run would refuse is a failed dry run.
        return mcqr_exp::collect::check_memory(&plan, threads);
    }
    let bars = Bars::new("collect");
    let existing = Existing::of(args.resume, args.force);
    let summary = collect(&plan, out, threads, existing, &bars)?;
    bars.finish();
    outln!("{}", summary.line(out));
    Ok(())
}
