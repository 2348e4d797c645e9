//! `mcqr-cli train`: one of the six plain algorithms on all train tasks of a collection
//! (multi-task offline training; `cqr_learn::MultiTaskLearner`), into a run directory laid
//! out as `meta-train`'s.

use anyhow::Result;
use clap::Args;
use cqr_learn::Algorithm;
use cqr_learn::maml::TrainConfig;
use mcqr_exp::training::run_plain;
use uav_env::DatasetShape;

use crate::args::LossArgs;
use crate::meta_train::{RunArgs, print_summary};
use crate::progress::ProgressHooks;

/// Flags of `mcqr-cli train`.
#[derive(Debug, Args)]
#[command(mut_arg("cql_weight", |a| a.alias("alpha")))]
pub struct TrainArgs {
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
    #[command(flatten)]
    pub loss: LossArgs,
    #[command(flatten)]
    pub run: RunArgs,
}

/// Runs `mcqr-cli train`.
pub fn run(args: TrainArgs) -> Result<()> {
    // A meta `--algo` is refused by the config's checks, naming it.
    let config = |shape: &DatasetShape| {
        let epochs = args.epochs as usize;
        let (agents, obs, actions) = (shape.agents, shape.obs_dim, shape.num_actions);
        let mut cfg = TrainConfig::paper(args.algo, agents, obs, actions, epochs);
        cfg.learner.optim.lr = args.lr;
        cfg.learner.batch_size = args.run.batch_size;
        cfg.learner.net.hidden = args.run.net.hidden.clone();
        cfg.learner.seed = args.run.seed;
        cfg.learner.loss.set_settings(args.loss.settings());
        cfg
    };
    let mut hooks = ProgressHooks::new(args.run.quiet, "train");
    let place = args.run.place();
    let s = run_plain(
        &place,
        &args.run.net.hidden,
        &config,
        &mut hooks,
        &crate::said::Cli,
    )?;
    drop(hooks);
    print_summary(&s)
}
