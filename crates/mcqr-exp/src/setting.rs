//! The settings the library's errors name, by the names the library knows them by (config
//! keys and argument names: `plan`, `train_tasks`). Each front end says a setting its own
//! way — the CLI as its flag (`--train-tasks`), Python as its argument — so no front end's
//! spelling is written in the library: an error about settings is a [`SettingError`], whose
//! text is a sequence of words, [`Setting`]s and [`Advice`] that the front end renders (its
//! [`Voice`]). What to do next is advice too: the CLI says it as a command line
//! (`` `mcqr-cli job --plan PLAN --list` ``), the library in words.

use std::fmt;

/// Declares [`Setting`], its [`Setting::ALL`] and its keys from one list.
macro_rules! settings {
    ($($(#[$doc:meta])* $variant:ident => $key:literal,)+) => {
        /// A setting an error may name.
        #[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
        pub enum Setting {
            $($(#[$doc])* $variant,)+
        }

        impl Setting {
            /// Every setting.
            pub const ALL: &'static [Setting] = &[$(Setting::$variant),+];

            /// Its name in the library: the config key or argument name.
            pub fn key(self) -> &'static str {
                match self {
                    $(Setting::$variant => $key,)+
                }
            }
        }
    };
}

settings! {
    /// The algorithm evaluated or trained.
    Algo => "algo",
    /// Use an unfinished run's checkpoint anyway.
    AllowUnfinished => "allow_unfinished",
    /// The analysis plan file.
    Analysis => "analysis",
    /// Minibatch rows.
    BatchSize => "batch_size",
    /// The behaviour policy of a collection.
    Behaviour => "behaviour",
    /// The CPU-hours a design may cost.
    Budget => "budget",
    /// The claims `design` sizes.
    Claims => "claims",
    /// The env penalty the collection's rewards use.
    CollectionPenalty => "collection_penalty",
    /// A configuration file.
    Config => "config",
    /// The quantile-loss convention.
    Convention => "convention",
    /// Cores of a wall time.
    Cores => "cores",
    /// The conservative weight α of the CQL term.
    CqlWeight => "cql_weight",
    /// Curve schedules of `design`'s candidates.
    Curves => "curves",
    /// The CVaR level α of the risk-averse read-out.
    CvarLevel => "cvar_level",
    /// A collection directory read.
    Data => "data",
    /// δ of metrics over the analysis plan's.
    Delta => "delta",
    /// Online episodes of the DQN behaviour.
    DqnEpisodes => "dqn_episodes",
    /// The first online episode kept of the DQN behaviour's experience.
    DqnKeepFrom => "dqn_keep_from",
    /// The rows kept of the DQN behaviour's experience.
    DqnWindow => "dqn_window",
    /// Episodes per evaluation.
    Episodes => "episodes",
    /// Epochs of a training run.
    Epochs => "epochs",
    /// Rows scored outside the run (outside policies).
    ExtraRows => "extra_rows",
    /// ε₀ of the finite-difference Hessian-vector product.
    FdEps => "fd_eps",
    /// Fine-tune epochs on each test task.
    FinetuneEpochs => "finetune_epochs",
    /// The fine-tune's Adam.
    FinetuneOptimiser => "finetune_optimiser",
    /// The rows a fine-tune trains on.
    FinetuneRows => "finetune_rows",
    /// The fine-tune's target network at step 0.
    FinetuneTarget => "finetune_target",
    /// Overwrite outputs that exist.
    Force => "force",
    /// The runs `design` reads its components from.
    From => "from",
    /// Hidden layer widths.
    Hidden => "hidden",
    /// A plan job's id.
    Id => "id",
    /// The initialisation of an evaluation.
    Init => "init",
    /// The inner learning rate of MAML.
    InnerLr => "inner_lr",
    /// MAML inner steps.
    InnerSteps => "inner_steps",
    /// The interval rule a report is judged under.
    Interval => "interval",
    /// Worker threads.
    Jobs => "jobs",
    /// Learner sets of `design`'s candidates.
    Learners => "learners",
    /// The (Adam) learning rate of a plain training.
    Lr => "lr",
    /// Transitions of each task's fine-tune data used.
    MaxRows => "max_rows",
    /// Test tasks an evaluation uses.
    MaxTasks => "max_tasks",
    /// The outer (Adam) learning rate of a meta-training.
    MetaLr => "meta_lr",
    /// The meta-gradient.
    Mode => "mode",
    /// The output directory.
    Out => "out",
    /// A plan file.
    Plan => "plan",
    /// The acting rule.
    Policy => "policy",
    /// A named configuration.
    Preset => "preset",
    /// The profile: the paper as written, or the authors' code as run.
    Profile => "profile",
    /// The run whose job profiles calibrate the cost model.
    ProfilesFrom => "profiles_from",
    /// Query rows per task.
    Query => "query",
    /// A recording of rollouts an evaluation writes.
    Record => "record",
    /// Episodes a recording holds.
    RecordEpisodes => "record_episodes",
    /// Complete a collection or run that stopped.
    Resume => "resume",
    /// Where evaluation-seed records are reused from.
    RowsFrom => "rows_from",
    /// Where evaluation-seed records are written.
    RowsTo => "rows_to",
    /// Evaluation seeds.
    Seeds => "seeds",
    /// Ablation factors or configurations left out.
    Skip => "skip",
    /// Support rows per task.
    Support => "support",
    /// Train tasks a meta-training uses.
    Tasks => "tasks",
    /// A tasks file a collection reads.
    TasksFile => "tasks_file",
    /// Tasks sampled per meta-epoch.
    TasksPerEpoch => "tasks_per_epoch",
    /// The TD loss of DQN / CQL.
    TdLoss => "td_loss",
    /// Unseen test tasks.
    TestTasks => "test_tasks",
    /// Train tasks.
    TrainTasks => "train_tasks",
}

/// What an error advises doing next, said by the front end (the CLI: a command line).
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Advice {
    /// Re-judge a finished run under another analysis plan.
    Rejudge,
    /// Rebuild the plan of the run in `dir` with this binary, from its `config.toml`,
    /// replacing the old plan (finished jobs are reused where they match).
    RebuildPlan {
        /// The run's directory.
        dir: String,
    },
    /// List a plan's jobs.
    ListJobs,
    /// Run job `id` first, or the earlier waves of the plan.
    RunFirst {
        /// The job's id.
        id: String,
    },
}

/// The library's own words for an [`Advice`].
impl fmt::Display for Advice {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Advice::Rejudge => {
                f.write_str("re-judge the finished run with the other analysis plan")
            }
            Advice::RebuildPlan { dir } => write!(
                f,
                "rebuild it with this binary from {dir}/config.toml, replacing the old plan"
            ),
            Advice::ListJobs => f.write_str("list the plan's jobs"),
            Advice::RunFirst { id } => {
                write!(f, "run job {id} first (or the plan's earlier waves)")
            }
        }
    }
}

/// How a front end says what the library's errors name.
pub trait Voice {
    /// A setting (the CLI: as its flag).
    fn setting(&self, s: Setting) -> String;
    /// Advice (the CLI: as a command line); the library's words by default.
    fn advice(&self, a: &Advice) -> String {
        a.to_string()
    }
}

/// A function of settings is a voice that gives advice in the library's words.
impl<F: Fn(Setting) -> String> Voice for F {
    fn setting(&self, s: Setting) -> String {
        self(s)
    }
}

/// One piece of a [`SettingError`]'s text.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Part {
    /// Words, said as they are.
    Text(String),
    /// A setting, said by the front end.
    Setting(Setting),
    /// Advice, said by the front end.
    Advice(Advice),
}

impl From<Advice> for Part {
    fn from(a: Advice) -> Part {
        Part::Advice(a)
    }
}

impl From<Setting> for Part {
    fn from(s: Setting) -> Part {
        Part::Setting(s)
    }
}

impl From<String> for Part {
    fn from(s: String) -> Part {
        Part::Text(s)
    }
}

impl From<&str> for Part {
    fn from(s: &str) -> Part {
        Part::Text(s.to_string())
    }
}

/// An error about settings: its text, which names them, and what caused it (if anything).
#[derive(Debug)]
pub struct SettingError {
    parts: Vec<Part>,
    source: Option<anyhow::Error>,
}

impl SettingError {
    /// The error of these pieces.
    pub fn new(parts: Vec<Part>) -> SettingError {
        SettingError {
            parts,
            source: None,
        }
    }

    /// The same, caused by `source` (said after it, as a context is).
    pub fn caused_by(mut self, source: impl Into<anyhow::Error>) -> SettingError {
        self.source = Some(source.into());
        self
    }

    /// Its text with each setting and advice said by `say` (the CLI: as its flag and as a
    /// command line).
    pub fn render(&self, say: &dyn Voice) -> String {
        self.parts
            .iter()
            .map(|p| match p {
                Part::Text(t) => t.clone(),
                Part::Setting(s) => say.setting(*s),
                Part::Advice(a) => say.advice(a),
            })
            .collect()
    }
}

/// Said by the library itself: each setting as its key in backticks.
impl fmt::Display for SettingError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.render(&|s: Setting| format!("`{}`", s.key())))
    }
}

impl std::error::Error for SettingError {
    fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
        self.source.as_ref().map(|e| e.as_ref() as _)
    }
}

/// The whole chain of `e` as text, "running the job: `plan` /x: cannot read: …", each
/// [`SettingError`] in it with its settings said by `say`, and a cause left out where the
/// text before it already ends with it (an error that prints its source).
pub fn chain_text(e: &anyhow::Error, say: &dyn Voice) -> String {
    let mut text = String::new();
    for cause in e.chain() {
        let c = match cause.downcast_ref::<SettingError>() {
            Some(s) => s.render(say),
            None => cause.to_string(),
        };
        if text.is_empty() {
            text = c;
        } else if !text.ends_with(&c) {
            text = format!("{text}: {c}");
        }
    }
    text
}

/// A [`SettingError`] of words and settings in order:
/// `refusal!(Setting::Plan, format!(" {}: cannot read", p.display()))`.
#[macro_export]
macro_rules! refusal {
    ($($part:expr),+ $(,)?) => {
        $crate::setting::SettingError::new(vec![$($crate::setting::Part::from($part)),+])
    };
}

/// Returns early with a [`refusal!`] as an `anyhow::Error`.
#[macro_export]
macro_rules! refuse {
    ($($part:expr),+ $(,)?) => {
        return Err($crate::refusal!($($part),+).into())
    };
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_library_says_keys_and_a_front_end_its_own_names() {
        let e = refusal!(
            Setting::TrainTasks,
            " 3 + ",
            Setting::TestTasks,
            format!(" {} = 5", 2)
        );
        assert_eq!(e.to_string(), "`train_tasks` 3 + `test_tasks` 2 = 5");
        let flag = |s: Setting| format!("--{}", s.key().replace('_', "-"));
        assert_eq!(e.render(&flag), "--train-tasks 3 + --test-tasks 2 = 5");
    }

    #[test]
    fn every_setting_has_its_own_key() {
        let mut keys: Vec<&str> = Setting::ALL.iter().map(|s| s.key()).collect();
        keys.sort_unstable();
        keys.dedup();
        assert_eq!(keys.len(), Setting::ALL.len());
    }

    #[test]
    fn a_cause_stays_in_the_chain_and_the_error_is_found_in_it() {
        let io = std::io::Error::from(std::io::ErrorKind::NotFound);
        let e: anyhow::Error = refusal!(Setting::Plan, " /x: cannot read")
            .caused_by(io)
            .into();
        let e = e.context("running the job");
        let chain: Vec<String> = e.chain().map(|c| c.to_string()).collect();
        assert_eq!(chain[1], "`plan` /x: cannot read");
        assert!(chain[2].contains("not found"), "{chain:?}");
        assert!(
            e.chain()
                .any(|c| c.downcast_ref::<SettingError>().is_some())
        );
    }
}
