//! `mcqr-cli`: the command-line front of M-CQR.
//!
//! One subcommand per file: `collect` (offline datasets, [`collect`]) and `dataset`
//! (inspect them, [`dataset`]). Each command's clap arguments are turned into a plain
//! library config before anything runs, so no clap type reaches the libraries.
//! Later commands (`train`, `meta-train`, `eval`, `reproduce`) are added the same way: a
//! file with `Args` + `run`, and one variant in [`Command`].

mod collect;
mod dataset;
mod eval;
mod meta_train;
mod plots;
mod presets;
mod report;
mod reproduce;
mod stats;
mod train;

use std::process::ExitCode;

use clap::{Parser, Subcommand};

/// Risk-aware meta-offline multi-agent RL (M-CQR): collect datasets, train, evaluate.
#[derive(Debug, Parser)]
#[command(name = "mcqr-cli", version, about, propagate_version = true)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

/// The subcommands.
#[derive(Debug, Subcommand)]
enum Command {
    /// Collect offline datasets (one MCAP file per task) for train and test tasks.
    Collect(collect::CollectArgs),
    /// Inspect dataset files.
    Dataset(dataset::DatasetArgs),
    /// Offline training of a plain algorithm on all train tasks (multi-task).
    Train(train::TrainArgs),
    /// MAML meta-training of a meta algorithm on the train tasks (Algorithm 1).
    MetaTrain(meta_train::MetaTrainArgs),
    /// Meta-test evaluation: fine-tune on every test task, run greedy episodes, print the table.
    Eval(eval::EvalArgs),
    /// The paper's Table I, figures and report in one command: collect → meta-train → eval.
    Reproduce(reproduce::ReproduceArgs),
}

fn run(cli: Cli) -> anyhow::Result<()> {
    match cli.command {
        Command::Collect(args) => collect::run(args),
        Command::Dataset(args) => dataset::run(args),
        Command::Train(args) => train::run(args),
        Command::MetaTrain(args) => meta_train::run(args),
        Command::Eval(args) => eval::run(args),
        Command::Reproduce(args) => reproduce::run(args),
    }
}

fn main() -> ExitCode {
    // clap exits with status 2 on bad flags and prints which flag and why.
    let cli = Cli::parse();
    match run(cli) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            // `{:#}` prints the whole context chain: "collecting train-003: writing …: …".
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}
