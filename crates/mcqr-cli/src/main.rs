//! `mcqr-cli`: the command-line front of M-CQR.
//!
//! A thin front over the libraries: one subcommand per file, each turning its clap
//! arguments into the plain settings of `mcqr_exp` / `cqr_learn` (no clap type reaches a
//! library), calling the library and printing. The experiment itself lives in `mcqr-exp`.

mod ablation;
mod args;
mod collect;
mod compare;
mod dataset;
mod design;
mod eval;
mod job;
mod meta_train;
mod no_effect;
mod out;
mod plan;
mod progress;
mod report;
mod reproduce;
mod said;
mod train;

use std::process::ExitCode;

use clap::{CommandFactory, FromArgMatches, Parser, Subcommand};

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
    /// Rebuilds a reproduction's table, claims, figures and report from its rows alone.
    Report(report::ReportArgs),
    /// Single-factor ablation of the claims at quick scale (design §5.2).
    Ablation(ablation::AblationArgs),
    /// The reproduction as a graph of deterministic jobs: writes `DIR/plan.json`.
    Plan(plan::PlanArgs),
    /// Runs one job of a plan (skipped when its outputs are finished and verified).
    Job(job::JobArgs),
    /// Candidate designs sized from a run's variance components and the measured cost.
    Design(design::DesignArgs),
    /// Whether other runs change meta − plain: difference-in-differences against a base run.
    Compare(compare::CompareArgs),
}

fn run(cli: Cli) -> anyhow::Result<()> {
    match cli.command {
        Command::Collect(args) => collect::run(args),
        Command::Dataset(args) => dataset::run(args),
        Command::Train(args) => train::run(args),
        Command::MetaTrain(args) => meta_train::run(args),
        Command::Eval(args) => eval::run(args),
        Command::Reproduce(args) => reproduce::run(args),
        Command::Report(args) => report::run(args),
        Command::Ablation(args) => ablation::run(args),
        Command::Plan(args) => plan::run(args),
        Command::Job(args) => job::run(args),
        Command::Design(args) => design::run(args),
        Command::Compare(args) => compare::run(args),
    }
}

/// Fixes glibc malloc's mmap and trim thresholds, which it otherwise adapts to the order of
/// the first frees. A learner step frees and re-allocates buffers of ≈ 0.3 MB (fresh
/// parameter tensors): under the adaptive thresholds whether those go back to the kernel each
/// step depended on chance — one binary of a DQN collection task spent 3.2 s of 34 s in the
/// kernel on 1.17 M page faults (36,000 `brk` calls), its predecessor 0.05 s. Under 32 MB the
/// heap serves every allocation, and up to 64 MB of free heap stays mapped.
#[cfg(all(target_os = "linux", target_env = "gnu"))]
fn fixed_malloc_thresholds() {
    // SAFETY: mallopt only sets two allocator parameters; it runs first in main, before any
    // other thread exists.
    #[allow(unsafe_code)]
    unsafe {
        libc::mallopt(libc::M_MMAP_THRESHOLD, 32 << 20);
        libc::mallopt(libc::M_TRIM_THRESHOLD, 64 << 20);
    }
}

/// `cmd` and every subcommand taking negative numbers as values.
fn negative_numbers(cmd: clap::Command) -> clap::Command {
    cmd.allow_negative_numbers(true)
        .mut_subcommands(negative_numbers)
}

/// The command line with a non-finite value that follows its flag (`--lr -inf`, `--lr
/// -NaN`) joined to it (`--lr=-inf`): clap reads only numbers as negative values, so the
/// bare form would be an unknown flag `-i` instead of the value the flag's check refuses.
fn joined_non_finite(
    args: impl IntoIterator<Item = std::ffi::OsString>,
) -> Vec<std::ffi::OsString> {
    let mut out: Vec<std::ffi::OsString> = Vec::new();
    for arg in args {
        let non_finite = arg.to_str().is_some_and(|a| {
            matches!(
                a.to_ascii_lowercase().as_str(),
                "-inf" | "-infinity" | "-nan"
            )
        });
        let joins = non_finite
            && out
                .last()
                .and_then(|p| p.to_str())
                .is_some_and(|p| p.starts_with("--") && p.len() > 2 && !p.contains('='));
        if joins {
            let prev = out.pop().expect("checked above");
            let mut j = prev;
            j.push("=");
            j.push(&arg);
            out.push(j);
        } else {
            out.push(arg);
        }
    }
    out
}

fn main() -> ExitCode {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    fixed_malloc_thresholds();
    // clap exits with status 2 on bad flags and prints which flag and why. A value that
    // looks like a flag (`--lr -1`) is read as the value, so its own range check names it.
    let matches =
        negative_numbers(Cli::command()).get_matches_from(joined_non_finite(std::env::args_os()));
    // A flag that would do nothing given the others is a usage error (status 2, as clap's).
    if let Err(message) = no_effect::check(&matches) {
        out::errln!("error: {message}");
        return ExitCode::from(2);
    }
    let cli = match Cli::from_arg_matches(&matches) {
        Ok(cli) => cli,
        Err(e) => e.exit(),
    };
    // The matrix kernel is resolved once, before any product: the one the environment
    // names must be one this CPU runs.
    if let Err(message) = cqr_learn::matmul::Kernel::resolve() {
        out::errln!("error: {message}");
        return ExitCode::from(2);
    }
    match run(cli) {
        Ok(()) => ExitCode::SUCCESS,
        // The reader of stdout went away (`| head`): nothing left to say, and not a failure.
        Err(e)
            if e.chain().any(|c| {
                c.downcast_ref::<out::StdoutError>()
                    .is_some_and(|s| s.is_closed_pipe())
            }) =>
        {
            ExitCode::SUCCESS
        }
        Err(e) => {
            out::errln!("error: {}", said::chain_text(&e));
            ExitCode::FAILURE
        }
    }
}

#[cfg(test)]
mod tests {
    use super::joined_non_finite;
    use crate::said::flag;
    use mcqr_exp::setting::Setting;

    #[test]
    fn every_setting_the_library_names_is_a_flag_of_a_subcommand() {
        use clap::CommandFactory;
        fn longs(c: &clap::Command, out: &mut std::collections::BTreeSet<String>) {
            for a in c.get_arguments() {
                if let Some(l) = a.get_long() {
                    out.insert(format!("--{l}"));
                }
            }
            for sub in c.get_subcommands() {
                longs(sub, out);
            }
        }
        let mut all = std::collections::BTreeSet::new();
        longs(&super::Cli::command(), &mut all);
        for &s in Setting::ALL {
            assert!(
                all.contains(&flag(s)),
                "{s:?}: {} is no flag of mcqr-cli",
                flag(s)
            );
        }
    }

    fn join(args: &[&str]) -> Vec<String> {
        joined_non_finite(args.iter().map(std::ffi::OsString::from))
            .into_iter()
            .map(|a| a.into_string().unwrap())
            .collect()
    }

    #[test]
    fn a_bare_non_finite_value_joins_its_flag() {
        assert_eq!(
            join(&["mcqr-cli", "train", "--lr", "-inf"]),
            ["mcqr-cli", "train", "--lr=-inf"]
        );
        assert_eq!(
            join(&["x", "--lr", "-NaN", "--epochs", "-Infinity"]),
            ["x", "--lr=-NaN", "--epochs=-Infinity"]
        );
        // Not after a flag, after a joined flag, or another word: left as it is.
        assert_eq!(join(&["x", "-inf"]), ["x", "-inf"]);
        assert_eq!(join(&["x", "--lr=1", "-inf"]), ["x", "--lr=1", "-inf"]);
        assert_eq!(join(&["x", "--", "-inf"]), ["x", "--", "-inf"]);
        assert_eq!(join(&["x", "--lr", "-info"]), ["x", "--lr", "-info"]);
    }
}
