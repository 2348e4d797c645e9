//! `mcqr-cli meta-train`: MAML over the offline loss of a meta algorithm (design §4.1) on the
//! train tasks of a collection, into a run directory (resolved config, `last.ckpt`,
//! `best.ckpt`, `metrics.jsonl`, resumable state; see `cqr_learn::maml::run`).

use crate::args::{HiddenArg, LossArgs};
use crate::out::outln;
use crate::progress::ProgressHooks;
use std::path::PathBuf;

use anyhow::Result;
use clap::Args;
use cqr_learn::Algorithm;
use cqr_learn::maml::{MetaBudget, MetaConfig, MetaGradMode, OuterLoss};
use mcqr_exp::training::{RunPlace, run_meta};
use uav_env::DatasetShape;

/// Flags of `mcqr-cli meta-train`.
#[derive(Debug, Args)]
#[command(mut_arg("cql_weight", |a| a.alias("alpha")))]
pub struct MetaTrainArgs {
    /// Meta algorithm: m-i-cql, m-ctde-cql, m-i-cqr or m-ctde-cqr.
    #[arg(long, value_name = "ALGO", default_value = "m-ctde-cqr")]
    pub algo: Algorithm,
    /// Meta-gradient: first-order (FOMAML) or fd-hvp (second order, finite-difference
    /// Hessian-vector products).
    #[arg(long, value_name = "MODE", default_value = "fd-hvp")]
    pub mode: MetaGradMode,
    /// Data of a meta-epoch: whole-set (Algorithm 1: inner step and meta-gradient over the
    /// whole support and query sets, one outer step), minibatch (one 64-row minibatch per
    /// task) or per-query-minibatch (one outer step per query minibatch).
    #[arg(long, value_name = "NAME", default_value = "whole-set")]
    pub budget: MetaBudget,
    /// Where the query loss is taken: adapted (at θ′, MAML) or initial (at θ, the authors'
    /// code: a multi-task initialisation).
    #[arg(long, value_name = "NAME", default_value = "adapted")]
    pub outer_loss: OuterLoss,
    #[command(flatten)]
    pub loss: LossArgs,
    /// Meta-epochs (paper 100).
    #[arg(long, value_name = "N", default_value_t = 100, allow_negative_numbers = true,
          value_parser = clap::value_parser!(u64).range(1..=10_000_000))]
    pub epochs: u64,
    /// Tasks sampled per meta-epoch, U (paper 5 of 10).
    #[arg(long, value_name = "U", default_value_t = 5)]
    pub tasks_per_epoch: usize,
    /// Inner SGD steps k per task (paper 1).
    #[arg(long, value_name = "K", default_value_t = 1)]
    pub inner_steps: usize,
    /// Inner learning rate η₁ (paper 1e-3).
    #[arg(long, value_name = "LR", default_value_t = 1e-3)]
    pub inner_lr: f64,
    /// Outer (Adam) learning rate η₂ (paper 1e-4).
    #[arg(long, value_name = "LR", default_value_t = 1e-4)]
    pub meta_lr: f64,
    /// ε₀ of the finite-difference HVP: the probe length, ε = ε₀/‖v‖.
    #[arg(long, value_name = "EPS", default_value_t = 1e-3)]
    pub fd_eps: f64,
    #[command(flatten)]
    pub run: RunArgs,
}

/// The flags `train` and `meta-train` share: the data and which of its train tasks, network
/// shape, minibatch size, seed, and the run directory.
#[derive(Debug, Args)]
pub struct RunArgs {
    /// Collection directory (as written by `mcqr-cli collect`, or a generic one written by
    /// the Python writer or recorder): its train/*.mcap are the train tasks.
    #[arg(long, value_name = "DIR")]
    pub data: PathBuf,
    /// Minibatch size (paper 64; meta-train: of the support and of the query sets).
    #[arg(long, value_name = "B", default_value_t = 64)]
    pub batch_size: usize,
    /// Seed of the initial weights and of every draw of the run: minibatches (and
    /// meta-train's tasks).
    #[arg(long, value_name = "S", default_value_t = 0, allow_negative_numbers = true, value_parser = crate::args::parse_seed)]
    pub seed: u64,
    #[command(flatten)]
    pub net: HiddenArg,
    /// Use only the first N train tasks (by file name); default all.
    #[arg(long, value_name = "N")]
    pub tasks: Option<usize>,
    /// Run directory: config.json, last.ckpt, best.ckpt, metrics.jsonl, state/.
    #[arg(long, value_name = "RUN_DIR", value_parser = crate::args::parse_out_dir)]
    pub out: PathBuf,
    /// Continue the interrupted run in --out (same flags; --epochs may grow).
    #[arg(long)]
    pub resume: bool,
    /// No progress bar.
    #[arg(long)]
    pub quiet: bool,
}

impl RunArgs {
    /// Where the run reads and writes.
    pub fn place(&self) -> RunPlace<'_> {
        RunPlace {
            data: &self.data,
            tasks: self.tasks,
            out: &self.out,
            resume: self.resume,
        }
    }
}

/// The library config the flags describe, for data of `shape`.
fn config(args: &MetaTrainArgs, shape: &DatasetShape) -> MetaConfig {
    let mut cfg = MetaConfig::paper(args.algo, shape.agents, shape.obs_dim, shape.num_actions);
    cfg.mode = args.mode;
    cfg.budget = args.budget;
    cfg.outer_loss = args.outer_loss;
    cfg.learner.loss.set_settings(args.loss.settings());
    cfg.epochs = args.epochs as usize;
    cfg.tasks_per_epoch = args.tasks_per_epoch;
    cfg.inner_steps = args.inner_steps;
    cfg.inner_lr = args.inner_lr;
    cfg.learner.optim.lr = args.meta_lr;
    cfg.learner.batch_size = args.run.batch_size;
    cfg.query_batch_size = args.run.batch_size;
    cfg.fd_eps = args.fd_eps;
    cfg.learner.net.hidden = args.run.net.hidden.clone();
    cfg.learner.seed = args.run.seed;
    cfg
}

/// Runs `mcqr-cli meta-train`.
pub fn run(args: MetaTrainArgs) -> Result<()> {
    // A plain `--algo` is refused by the config's checks, naming it.
    let mut hooks = ProgressHooks::new(args.run.quiet, "meta-train");
    let s = run_meta(
        &args.run.place(),
        &args.run.net.hidden,
        &|shape| config(&args, shape),
        &mut hooks,
        &crate::said::Cli,
    )?;
    drop(hooks);
    print_summary(&s)
}

/// The last line of `train` and `meta-train`.
pub fn print_summary(s: &cqr_learn::maml::RunSummary) -> anyhow::Result<()> {
    outln!(
        "{} epochs; best query loss {:.5} at epoch {}; wrote {}",
        s.epochs,
        s.best_query_loss,
        s.best_epoch,
        s.out.display()
    );
    Ok(())
}
