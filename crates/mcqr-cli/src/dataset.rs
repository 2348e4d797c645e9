//! `mcqr-cli dataset info FILE`: metadata, counts and return statistics of a dataset.

use crate::out::{out, outln};
use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::{Args, Subcommand};
use uav_env::Dataset;
use uav_env::dataset::describe;

/// Flags of `mcqr-cli dataset`.
#[derive(Debug, Args)]
pub struct DatasetArgs {
    #[command(subcommand)]
    command: DatasetCommand,
}

/// `mcqr-cli dataset` subcommands.
#[derive(Debug, Subcommand)]
enum DatasetCommand {
    /// Print a dataset's metadata, split sizes and return statistics (checks the whole file).
    Info(InfoArgs),
}

/// Flags of `mcqr-cli dataset info`.
#[derive(Debug, Args)]
struct InfoArgs {
    /// The dataset file (.mcap, as written by `mcqr-cli collect` or by the Python writer
    /// for another environment).
    file: PathBuf,
    /// Print JSON (metadata and statistics) instead of text.
    #[arg(long)]
    json: bool,
}

/// Runs `mcqr-cli dataset …`.
pub fn run(args: DatasetArgs) -> Result<()> {
    match args.command {
        DatasetCommand::Info(a) => info(a),
    }
}

fn info(args: InfoArgs) -> Result<()> {
    let ds =
        Dataset::read(&args.file).with_context(|| format!("reading {}", args.file.display()))?;
    let file = args.file.display().to_string();
    if args.json {
        let v = describe::json(&ds, &file);
        outln!("{}", serde_json::to_string_pretty(&v)?);
        return Ok(());
    }
    let bytes = std::fs::metadata(&args.file)
        .map(|md| md.len())
        .unwrap_or(0);
    out!("{}", describe::text(&ds, &file, bytes));
    Ok(())
}
