//! Settings that would have no effect given the others are refused, not ignored: one table
//! of (command, setting, when it takes effect), which a front end checks on what it was
//! given before anything runs. Only a setting the user gave is checked (a default is never
//! an error). The CLI asks it of its parsed command line (`mcqr-cli eval --record-episodes 5`
//! without `--record` is refused, naming both flags).

use std::fmt;

use crate::setting::{Part, Setting, SettingError, Voice};

/// The commands whose settings the table speaks of.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Command {
    /// Collect offline datasets.
    Collect,
    /// Meta-test evaluation.
    Eval,
    /// MAML meta-training.
    MetaTrain,
    /// Offline training of a plain algorithm.
    Train,
}

impl Command {
    /// The command by its name (`meta-train`), if the table speaks of it.
    pub fn named(name: &str) -> Option<Command> {
        match name {
            "collect" => Some(Command::Collect),
            "eval" => Some(Command::Eval),
            "meta-train" => Some(Command::MetaTrain),
            "train" => Some(Command::Train),
            _ => None,
        }
    }
}

/// What a front end was given.
pub trait Given {
    /// Whether the user gave `s` (not a default).
    fn given(&self, s: Setting) -> bool;
    /// The value of `s` as written (given or default), if it has one.
    fn raw(&self, s: Setting) -> Option<String>;
}

/// One word of what a setting needs: text, or a setting the front end says its own way.
#[derive(Debug, Clone, Copy)]
enum Word {
    T(&'static str),
    S(Setting),
}

/// A setting and the condition under which it takes effect.
struct Rule {
    command: Command,
    setting: Setting,
    /// What it needs (`--behaviour dqn`).
    needs: &'static [Word],
    /// Whether it takes effect given the command's other values.
    applies: fn(&dyn Given) -> bool,
}

/// A setting given where it has no effect, and what it needs to have one.
#[derive(Debug)]
pub struct NoEffect {
    /// The setting given.
    pub setting: Setting,
    needs: SettingError,
}

impl NoEffect {
    /// The message, the setting and those it needs said by `say`, the first by `first`.
    pub fn render(&self, first: &str, say: &dyn Voice) -> String {
        format!(
            "{first}: has no effect here; it applies with {} only (leave it out)",
            self.needs.render(say)
        )
    }
}

impl fmt::Display for NoEffect {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let key = |s: Setting| format!("`{}`", s.key());
        f.write_str(&self.render(&key(self.setting), &key))
    }
}

impl std::error::Error for NoEffect {}

/// The value of `s`, lower-cased ("" when it has none).
fn raw(g: &dyn Given, s: Setting) -> String {
    g.raw(s).unwrap_or_default().to_ascii_lowercase()
}

fn is_baseline(g: &dyn Given) -> bool {
    matches!(raw(g, Setting::Algo).trim(), "random" | "rw" | "det")
}

fn is_dqn_behaviour(g: &dyn Given) -> bool {
    raw(g, Setting::Behaviour).trim().starts_with("dqn")
}

/// Whether the algorithm is a DQN or CQL learner (a TD loss of its own; CQR's is quantile).
fn has_td_loss(g: &dyn Given) -> bool {
    let a = raw(g, Setting::Algo);
    a.ends_with("dqn") || a.ends_with("cql")
}

/// Whether it fine-tunes: a learned algorithm and at least one fine-tune epoch.
fn fine_tunes(g: &dyn Given) -> bool {
    !is_baseline(g) && raw(g, Setting::FinetuneEpochs).trim().parse::<u64>() != Ok(0)
}

use Word::{S, T};

const DQN_BEHAVIOUR: &[Word] = &[S(Setting::Behaviour), T(" dqn")];
const LEARNED: &[Word] = &[
    T("a learned "),
    S(Setting::Algo),
    T(" (the baselines are not fine-tuned)"),
];
const FINE_TUNE: &[Word] = &[
    T("a learned "),
    S(Setting::Algo),
    T(" and "),
    S(Setting::FinetuneEpochs),
    T(" ≥ 1 (the baselines are not fine-tuned, and 0 epochs evaluates the initialisation alone)"),
];
const CONSERVATIVE: &[Word] = &[T("a conservative "), S(Setting::Algo), T(" (CQL or CQR)")];

/// The rule of an `eval` setting that only a fine-tune reads.
const fn fine_tune_rule(setting: Setting) -> Rule {
    Rule {
        command: Command::Eval,
        setting,
        needs: FINE_TUNE,
        applies: fine_tunes,
    }
}

/// The rule of a `collect` setting of the DQN behaviour.
const fn dqn_rule(setting: Setting) -> Rule {
    Rule {
        command: Command::Collect,
        setting,
        needs: DQN_BEHAVIOUR,
        applies: is_dqn_behaviour,
    }
}

const RULES: &[Rule] = &[
    dqn_rule(Setting::DqnEpisodes),
    dqn_rule(Setting::DqnKeepFrom),
    dqn_rule(Setting::DqnWindow),
    Rule {
        command: Command::Eval,
        setting: Setting::RecordEpisodes,
        needs: &[S(Setting::Record)],
        applies: |g| g.given(Setting::Record),
    },
    Rule {
        command: Command::Eval,
        setting: Setting::Force,
        needs: &[S(Setting::Out), T(" or "), S(Setting::Record)],
        applies: |g| g.given(Setting::Out) || g.given(Setting::Record),
    },
    Rule {
        command: Command::Eval,
        setting: Setting::Hidden,
        needs: &[
            S(Setting::Init),
            T(" random (a run's networks keep their own shape) and a learned "),
            S(Setting::Algo),
        ],
        applies: |g| !is_baseline(g) && raw(g, Setting::Init) == "random",
    },
    Rule {
        command: Command::Eval,
        setting: Setting::FinetuneEpochs,
        needs: LEARNED,
        applies: |g| !is_baseline(g),
    },
    Rule {
        command: Command::Eval,
        setting: Setting::Convention,
        needs: LEARNED,
        applies: |g| !is_baseline(g),
    },
    Rule {
        command: Command::Eval,
        setting: Setting::CqlWeight,
        needs: CONSERVATIVE,
        applies: |g| !is_baseline(g) && !raw(g, Setting::Algo).ends_with("dqn"),
    },
    Rule {
        command: Command::Eval,
        setting: Setting::TdLoss,
        needs: &[T("a DQN or CQL "), S(Setting::Algo)],
        applies: |g| !is_baseline(g) && has_td_loss(g),
    },
    fine_tune_rule(Setting::FinetuneOptimiser),
    fine_tune_rule(Setting::FinetuneTarget),
    fine_tune_rule(Setting::FinetuneRows),
    fine_tune_rule(Setting::MaxRows),
    Rule {
        command: Command::Eval,
        setting: Setting::Policy,
        needs: &[
            T("a learned "),
            S(Setting::Algo),
            T(" (the baselines act by their own rule)"),
        ],
        applies: |g| !is_baseline(g),
    },
    Rule {
        command: Command::MetaTrain,
        setting: Setting::FdEps,
        needs: &[S(Setting::Mode), T(" fd-hvp")],
        applies: |g| raw(g, Setting::Mode) == "fd-hvp",
    },
    Rule {
        command: Command::MetaTrain,
        setting: Setting::TdLoss,
        needs: &[
            T("a CQL "),
            S(Setting::Algo),
            T(" (CQR's TD loss is the quantile loss)"),
        ],
        applies: has_td_loss,
    },
    Rule {
        command: Command::Train,
        setting: Setting::TdLoss,
        needs: &[
            T("a DQN or CQL "),
            S(Setting::Algo),
            T(" (CQR's TD loss is the quantile loss)"),
        ],
        applies: has_td_loss,
    },
    Rule {
        command: Command::Train,
        setting: Setting::CqlWeight,
        needs: CONSERVATIVE,
        applies: |g| !raw(g, Setting::Algo).ends_with("dqn"),
    },
];

/// The first setting `command` was given that has no effect with the others.
pub fn check(command: Command, given: &dyn Given) -> Result<(), NoEffect> {
    for r in RULES.iter().filter(|r| r.command == command) {
        if given.given(r.setting) && !(r.applies)(given) {
            let needs = r
                .needs
                .iter()
                .map(|w| match *w {
                    T(t) => Part::from(t),
                    S(s) => Part::from(s),
                })
                .collect();
            return Err(NoEffect {
                setting: r.setting,
                needs: SettingError::new(needs),
            });
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::collections::BTreeMap;

    /// Settings given, and the values of the others.
    struct Args {
        given: Vec<Setting>,
        values: BTreeMap<Setting, &'static str>,
    }

    impl Given for Args {
        fn given(&self, s: Setting) -> bool {
            self.given.contains(&s)
        }
        fn raw(&self, s: Setting) -> Option<String> {
            self.values.get(&s).map(|v| v.to_string())
        }
    }

    fn args(given: &[Setting], values: &[(Setting, &'static str)]) -> Args {
        Args {
            given: given.to_vec(),
            values: values.iter().copied().collect(),
        }
    }

    #[test]
    fn a_setting_without_effect_is_named_with_what_it_needs() {
        let a = args(&[Setting::RecordEpisodes], &[(Setting::Algo, "m-ctde-cqr")]);
        let e = check(Command::Eval, &a).unwrap_err();
        assert_eq!(e.setting, Setting::RecordEpisodes);
        assert_eq!(
            e.to_string(),
            "`record_episodes`: has no effect here; it applies with `record` only (leave it out)"
        );
        let with_record = args(&[Setting::RecordEpisodes, Setting::Record], &[]);
        assert!(check(Command::Eval, &with_record).is_ok());
    }

    #[test]
    fn a_default_is_never_an_error_and_rules_keep_to_their_command() {
        // A baseline with every fine-tune setting at its default.
        let a = args(
            &[],
            &[(Setting::Algo, "det"), (Setting::FinetuneEpochs, "20")],
        );
        assert!(check(Command::Eval, &a).is_ok());
        // `td_loss` of a CQR learner: refused in train, meta-train and eval alike; `fd_eps`
        // is a meta-train setting only.
        let cqr = args(
            &[Setting::TdLoss],
            &[(Setting::Algo, "ctde-cqr"), (Setting::FinetuneEpochs, "20")],
        );
        for c in [Command::Train, Command::MetaTrain, Command::Eval] {
            assert_eq!(check(c, &cqr).unwrap_err().setting, Setting::TdLoss);
        }
        let fd = args(&[Setting::FdEps], &[(Setting::Mode, "first-order")]);
        assert!(check(Command::Eval, &fd).is_ok());
        assert_eq!(
            check(Command::MetaTrain, &fd).unwrap_err().setting,
            Setting::FdEps
        );
    }

    #[test]
    fn zero_fine_tune_epochs_leave_the_fine_tune_settings_without_effect() {
        let a = args(
            &[Setting::FinetuneRows],
            &[(Setting::Algo, "m-i-cqr"), (Setting::FinetuneEpochs, "0")],
        );
        let e = check(Command::Eval, &a).unwrap_err();
        let flag = |s: Setting| format!("--{}", s.key().replace('_', "-"));
        assert!(
            e.render("--finetune-rows", &flag)
                .contains("a learned --algo and --finetune-epochs ≥ 1"),
            "{e}"
        );
    }
}
