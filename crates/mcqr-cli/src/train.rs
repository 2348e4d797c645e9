//! `mcqr-cli train`: one of the six plain algorithms on all train tasks of a collection
//! (multi-task offline training; `cqr_learn::MultiTaskLearner`), into a run directory laid
//! out as `meta-train`'s.

use std::path::PathBuf;

use anyhow::{Context, Result, bail};
use clap::Args;
use cqr_learn::maml::TrainConfig;
use cqr_learn::{Algorithm, train};

use crate::meta_train::{
    LossArgs, ProgressHooks, RUN_FLAGS, RunArgs, check_batch, check_hidden, flag_error,
    load_train_tasks, parse_algorithm, print_summary, run_error, run_options,
};

/// The flags of train's settings, by the field names of their errors.
const TRAIN_FLAGS: [(&str, &str); 5] = [
    ("lr", "--lr"),
    ("batch_size", "--batch-size"),
    ("alpha", "--cql-weight"),
    ("hidden", "--hidden"),
    ("algorithm", "--algo"),
];

/// Flags of `mcqr-cli train`.
#[derive(Debug, Args)]
pub struct TrainArgs {
    /// Collection directory (as written by `mcqr-cli collect`, or a generic one written by
    /// the Python writer or recorder): its train/*.mcap are pooled.
    #[arg(long, value_name = "DIR")]
    pub data: PathBuf,
    /// Algorithm: i-dqn, ctde-dqn, i-cql, ctde-cql, i-cqr or ctde-cqr.
    #[arg(long, value_name = "ALGO", default_value = "ctde-cqr", value_parser = parse_algorithm)]
    pub algo: Algorithm,
    /// Epochs over the pooled support splits.
    #[arg(long, value_name = "N", default_value_t = 100, allow_negative_numbers = true,
          value_parser = clap::value_parser!(u64).range(1..=10_000_000))]
    pub epochs: u64,
    /// Adam learning rate (paper 1e-4).
    #[arg(long, value_name = "LR", default_value_t = 1e-4)]
    pub lr: f64,
    /// Minibatch size (paper 64).
    #[arg(long, value_name = "B", default_value_t = 64)]
    pub batch_size: usize,
    /// Seed of the initial weights and the minibatch shuffles.
    #[arg(long, value_name = "S", default_value_t = 0, allow_negative_numbers = true, value_parser = crate::progress::parse_seed)]
    pub seed: u64,
    #[command(flatten)]
    pub loss: LossArgs,
    #[command(flatten)]
    pub run: RunArgs,
}

/// Runs `mcqr-cli train`.
pub fn run(args: TrainArgs) -> Result<()> {
    if args.algo.is_meta() {
        bail!(
            "--algo {}: a meta algorithm; allowed i-dqn, ctde-dqn, i-cql, ctde-cql, i-cqr, ctde-cqr (use `mcqr-cli meta-train` for the m-* ones)",
            args.algo
        );
    }
    check_hidden(&args.run.hidden)?;
    let (tasks, shape) = load_train_tasks(&args.data, args.run.tasks)?;
    check_batch(args.batch_size, &tasks)?;
    let mut cfg = TrainConfig::paper(
        args.algo,
        shape.agents,
        shape.obs_dim,
        shape.num_actions,
        args.epochs as usize,
    );
    cfg.learner.optim.lr = args.lr;
    cfg.learner.batch_size = args.batch_size;
    cfg.learner.net.hidden = args.run.hidden.clone();
    cfg.learner.seed = args.seed;
    args.loss.apply(&mut cfg.learner.loss);
    cfg.validate()
        .map_err(|e| flag_error(e, &TRAIN_FLAGS))
        .context("invalid train settings")?;
    mcqr_exp::memory::check_one_learner("train", "--hidden/--batch-size", &cfg.learner, 0)?;
    let opts = run_options(&args.run, &args.data)?;
    let mut hooks = ProgressHooks::new(args.run.quiet, "train");
    let lr_of = |_: &str| ("the learning rate --lr", args.lr);
    let flags: Vec<(&str, &str)> = TRAIN_FLAGS.iter().chain(&RUN_FLAGS).copied().collect();
    let s = train(&cfg, &tasks, &opts, &mut hooks)
        .map_err(|e| run_error(e, "training", &args.run.out, &lr_of, &flags))?;
    drop(hooks);
    print_summary(&s)?;
    Ok(())
}
