//! `mcqr-cli train`: one of the six plain algorithms on all train tasks of a collection
//! (multi-task offline training; `cqr_learn::MultiTaskLearner`), into a run directory laid
//! out as `meta-train`'s.

use std::path::PathBuf;

use anyhow::{Result, bail};
use clap::Args;
use cqr_learn::Algorithm;
use cqr_learn::maml::TrainConfig;
use mcqr_exp::training::run_plain;
use uav_env::DatasetShape;

use crate::meta_train::{LossArgs, RunArgs, print_summary};
use crate::progress::ProgressHooks;

/// Flags of `mcqr-cli train`.
#[derive(Debug, Args)]
pub struct TrainArgs {
    /// Collection directory (as written by `mcqr-cli collect`, or a generic one written by
    /// the Python writer or recorder): its train/*.mcap are pooled.
    #[arg(long, value_name = "DIR")]
    pub data: PathBuf,
    /// Algorithm: i-dqn, ctde-dqn, i-cql, ctde-cql, i-cqr or ctde-cqr.
    #[arg(long, value_name = "ALGO", default_value = "ctde-cqr")]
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
    #[arg(long, value_name = "S", default_value_t = 0, allow_negative_numbers = true, value_parser = crate::args::parse_seed)]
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
    let config = |shape: &DatasetShape| {
        let epochs = args.epochs as usize;
        let (agents, obs, actions) = (shape.agents, shape.obs_dim, shape.num_actions);
        let mut cfg = TrainConfig::paper(args.algo, agents, obs, actions, epochs);
        cfg.learner.optim.lr = args.lr;
        cfg.learner.batch_size = args.batch_size;
        cfg.learner.net.hidden = args.run.hidden.clone();
        cfg.learner.seed = args.seed;
        args.loss.apply(&mut cfg.learner.loss);
        cfg
    };
    let mut hooks = ProgressHooks::new(args.run.quiet, "train");
    let place = args.run.place(&args.data);
    let s = run_plain(
        &place,
        &args.run.hidden,
        &config,
        &mut hooks,
        &crate::said::Cli,
    )?;
    drop(hooks);
    print_summary(&s)
}
