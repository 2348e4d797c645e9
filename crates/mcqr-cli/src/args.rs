//! What several commands' flags share: `--jobs`, the loss settings, the network's widths,
//! and the parsers of seeds and output directories.

use clap::Args;
use cqr_learn::loss::{LossConvention, LossSettings, TdLoss};
use mcqr_exp::parallel::{MAX_THREADS, default_jobs};

/// `--jobs`: worker threads, the one meaning of the flag in every command.
#[derive(Debug, Args)]
pub struct JobsArg {
    /// Worker threads, 1..=1024: the tasks, jobs or (task, seed) units of the command run
    /// side by side on them, and no result depends on their number. Default: the number of
    /// cores.
    #[arg(long, value_name = "N", allow_negative_numbers = true,
          value_parser = clap::value_parser!(i64).range(1..=MAX_THREADS as i64))]
    jobs: Option<i64>,
}

impl JobsArg {
    /// The worker threads asked for.
    pub fn threads(&self) -> usize {
        self.jobs.map_or_else(default_jobs, |j| j as usize)
    }
}

/// The loss settings of a training, a meta-training or a fine-tune (design §4).
#[derive(Debug, Args)]
pub struct LossArgs {
    /// Quantile-loss convention: paper (the paper's equations), dabney or authors.
    #[arg(long, value_name = "NAME", default_value = "paper")]
    convention: LossConvention,
    /// Conservative weight α of the CQL term (paper 1); `--cql-alpha` (and, in `train` and
    /// `meta-train`, `--alpha`) are old names of it.
    #[arg(long, value_name = "α", default_value_t = 1.0, alias = "cql-alpha")]
    cql_weight: f64,
    /// TD loss of DQN / CQL: squared (paper, authors) or huber (κ = 1).
    #[arg(long, value_name = "NAME", default_value = "squared")]
    td_loss: TdLoss,
}

impl LossArgs {
    /// The settings the flags give.
    pub fn settings(&self) -> LossSettings {
        LossSettings {
            convention: self.convention,
            cql_weight: self.cql_weight,
            td_loss: self.td_loss,
        }
    }
}

/// `--hidden`: the widths of the networks a command builds.
#[derive(Debug, Args)]
pub struct HiddenArg {
    /// Hidden layer widths, comma separated (paper 256,256). `eval`: of randomly
    /// initialised networks; networks from a run keep their own shape.
    #[arg(
        long,
        value_name = "W,W",
        default_value = "256,256",
        value_delimiter = ','
    )]
    pub hidden: Vec<usize>,
}

/// Parses a directory a command writes into (`--out`, `--rows-to`): refused at once when
/// something that is not a directory is there, so the message names the flag rather than
/// the system call that would fail later.
pub fn parse_out_dir(s: &str) -> Result<std::path::PathBuf, String> {
    let p = std::path::PathBuf::from(s);
    match std::fs::metadata(&p) {
        Ok(m) if !m.is_dir() => Err(format!(
            "{s}: exists and is not a directory; give a new directory, or one of this command's own"
        )),
        _ => Ok(p),
    }
}

/// Parses a `--seed`: an integer in 0..=2⁶⁴−1, with a message that says so (clap's own
/// says "invalid digit found in string" for `-1`).
pub fn parse_seed(s: &str) -> Result<u64, String> {
    s.trim().parse::<u64>().map_err(|_| {
        format!(
            "{s:?} is not a seed: give an integer in 0..={} (seeds are unsigned 64-bit)",
            u64::MAX
        )
    })
}
