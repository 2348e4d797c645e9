//! Flags that would have no effect given the others are refused, not ignored: one table
//! of (subcommand, flag, when it takes effect), checked on the parsed command line before
//! anything runs. Only a flag given on the command line is checked (a default is never
//! an error).

use clap::ArgMatches;
use clap::parser::ValueSource;

/// A flag and the condition under which it takes effect.
struct Rule {
    /// Subcommand name.
    cmd: &'static str,
    /// Flag id (the field name).
    flag: &'static str,
    /// What it needs, in words (`--behaviour dqn`).
    needs: &'static str,
    /// Whether it takes effect given the subcommand's other values.
    applies: fn(&ArgMatches) -> bool,
}

/// The raw value of `id`, lower-cased ("" when absent).
fn raw(m: &ArgMatches, id: &str) -> String {
    m.get_raw(id)
        .and_then(|mut v| v.next())
        .map(|v| v.to_string_lossy().to_ascii_lowercase())
        .unwrap_or_default()
}

fn given(m: &ArgMatches, id: &str) -> bool {
    m.value_source(id) == Some(ValueSource::CommandLine)
}

fn is_baseline(m: &ArgMatches) -> bool {
    matches!(raw(m, "algo").trim(), "random" | "rw" | "det")
}

fn is_dqn_behaviour(m: &ArgMatches) -> bool {
    raw(m, "behaviour").trim().starts_with("dqn")
}

/// Whether `--algo` is a DQN or CQL learner (a TD loss of its own; CQR's is quantile).
fn has_td_loss(m: &ArgMatches) -> bool {
    let a = raw(m, "algo");
    a.ends_with("dqn") || a.ends_with("cql")
}

/// Whether `--finetune-epochs` is 0: the evaluation is of the initialisation alone.
fn no_finetune_epochs(m: &ArgMatches) -> bool {
    raw(m, "finetune_epochs").trim().parse::<u64>() == Ok(0)
}

/// The rule of an `eval` flag that only a fine-tune reads.
const fn fine_tune_rule(flag: &'static str) -> Rule {
    Rule {
        cmd: "eval",
        flag,
        needs: "a learned --algo and --finetune-epochs ≥ 1 (the baselines are not fine-tuned, and 0 epochs evaluates the initialisation alone)",
        applies: |m| !is_baseline(m) && !no_finetune_epochs(m),
    }
}

const RULES: &[Rule] = &[
    Rule {
        cmd: "collect",
        flag: "dqn_episodes",
        needs: "--behaviour dqn",
        applies: is_dqn_behaviour,
    },
    Rule {
        cmd: "collect",
        flag: "dqn_keep_from",
        needs: "--behaviour dqn",
        applies: is_dqn_behaviour,
    },
    Rule {
        cmd: "collect",
        flag: "dqn_window",
        needs: "--behaviour dqn",
        applies: is_dqn_behaviour,
    },
    Rule {
        cmd: "eval",
        flag: "record_episodes",
        needs: "--record",
        applies: |m| given(m, "record"),
    },
    Rule {
        cmd: "eval",
        flag: "force",
        needs: "--out or --record",
        applies: |m| given(m, "out") || given(m, "record"),
    },
    Rule {
        cmd: "eval",
        flag: "hidden",
        needs: "--init random (a run's networks keep their own shape) and a learned --algo",
        applies: |m| !is_baseline(m) && raw(m, "init") == "random",
    },
    Rule {
        cmd: "eval",
        flag: "finetune_epochs",
        needs: "a learned --algo (the baselines are not fine-tuned)",
        applies: |m| !is_baseline(m),
    },
    Rule {
        cmd: "eval",
        flag: "convention",
        needs: "a learned --algo (the baselines are not fine-tuned)",
        applies: |m| !is_baseline(m),
    },
    Rule {
        cmd: "eval",
        flag: "cql_weight",
        needs: "a conservative --algo (CQL or CQR)",
        applies: |m| !is_baseline(m) && !raw(m, "algo").ends_with("dqn"),
    },
    Rule {
        cmd: "eval",
        flag: "td_loss",
        needs: "a DQN or CQL --algo",
        applies: |m| !is_baseline(m) && has_td_loss(m),
    },
    fine_tune_rule("finetune_optimiser"),
    fine_tune_rule("finetune_target"),
    fine_tune_rule("finetune_rows"),
    fine_tune_rule("max_rows"),
    Rule {
        cmd: "eval",
        flag: "policy",
        needs: "a learned --algo (the baselines act by their own rule)",
        applies: |m| !is_baseline(m),
    },
    Rule {
        cmd: "meta-train",
        flag: "fd_eps",
        needs: "--mode fd-hvp",
        applies: |m| raw(m, "mode") == "fd-hvp",
    },
    Rule {
        cmd: "meta-train",
        flag: "td_loss",
        needs: "a CQL --algo (CQR's TD loss is the quantile loss)",
        applies: has_td_loss,
    },
    Rule {
        cmd: "train",
        flag: "td_loss",
        needs: "a DQN or CQL --algo (CQR's TD loss is the quantile loss)",
        applies: has_td_loss,
    },
    Rule {
        cmd: "train",
        flag: "cql_weight",
        needs: "a conservative --algo (CQL or CQR)",
        applies: |m| !raw(m, "algo").ends_with("dqn"),
    },
];

/// The first flag of the command line that has no effect, as an error message.
pub fn check(m: &ArgMatches) -> Result<(), String> {
    let Some((cmd, sub)) = m.subcommand() else {
        return Ok(());
    };
    for r in RULES.iter().filter(|r| r.cmd == cmd) {
        if given(sub, r.flag) && !(r.applies)(sub) {
            return Err(format!(
                "{}: has no effect here; it applies with {} only (leave it out)",
                typed(r.flag),
                r.needs
            ));
        }
    }
    Ok(())
}

/// The old names a flag is still read by (clap's aliases).
const OLD_NAMES: [(&str, &[&str]); 1] = [("cql_weight", &["alpha", "cql-alpha"])];

/// The flag of argument `id` as the command line spelled it: `--cql-weight`, or
/// `--alpha (--cql-weight)` where an old name of it was typed.
fn typed(id: &str) -> String {
    let flag = format!("--{}", id.replace('_', "-"));
    let old = OLD_NAMES
        .iter()
        .find(|(i, _)| *i == id)
        .map_or(&[][..], |(_, o)| *o);
    let args: Vec<String> = std::env::args_os()
        .map(|a| a.to_string_lossy().into_owned())
        .collect();
    old.iter()
        .map(|o| format!("--{o}"))
        .find(|o| {
            args.iter().any(|a| {
                a == o
                    || a.strip_prefix(o.as_str())
                        .is_some_and(|r| r.starts_with('='))
            })
        })
        .map_or(flag.clone(), |o| format!("{o} ({flag})"))
}
