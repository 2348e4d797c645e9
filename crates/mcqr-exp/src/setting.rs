//! The settings the library's errors name, by the names the library knows them by (config
//! keys and argument names: `plan`, `train_tasks`). Each front end says a setting its own
//! way — the CLI as its flag (`--train-tasks`), Python as its argument — so no front end's
//! spelling is written in the library: an error about settings is a [`SettingError`], whose
//! text is a sequence of words and [`Setting`]s that the front end renders.
//!
//! Whole commands given as advice (`` `mcqr-cli job --plan PLAN --list` ``) are text: they
//! name a program, not a setting of the call that failed.

use std::fmt;

/// A setting an error may name.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Setting {
    /// The algorithm evaluated or trained.
    Algo,
    /// Use an unfinished run's checkpoint anyway.
    AllowUnfinished,
    /// The analysis plan file.
    Analysis,
    /// The behaviour policy of a collection.
    Behaviour,
    /// The claims `design` sizes.
    Claims,
    /// The env penalty the collection's rewards use.
    CollectionPenalty,
    /// A configuration file.
    Config,
    /// The CVaR level α of the risk-averse read-out.
    CvarLevel,
    /// A collection directory read.
    Data,
    /// The first online episode kept of the DQN behaviour's experience.
    DqnKeepFrom,
    /// Online episodes of the DQN behaviour.
    DqnEpisodes,
    /// Rows scored outside the run (outside policies).
    ExtraRows,
    /// Overwrite outputs that exist.
    Force,
    /// The runs `design` reads its components from.
    From,
    /// Hidden layer widths.
    Hidden,
    /// A plan job's id.
    Id,
    /// The initialisation of an evaluation.
    Init,
    /// MAML inner steps.
    InnerSteps,
    /// Worker threads.
    Jobs,
    /// The output directory.
    Out,
    /// A plan file.
    Plan,
    /// A named configuration.
    Preset,
    /// Query rows per task.
    Query,
    /// Complete a collection or run that stopped.
    Resume,
    /// Where evaluation-seed records are written.
    RowsTo,
    /// Evaluation seeds.
    Seeds,
    /// Ablation factors or configurations left out.
    Skip,
    /// Support rows per task.
    Support,
    /// Train tasks a meta-training uses.
    Tasks,
    /// A tasks file a collection reads.
    TasksFile,
    /// Unseen test tasks.
    TestTasks,
    /// Train tasks.
    TrainTasks,
}

impl Setting {
    /// Every setting.
    pub const ALL: [Setting; 32] = [
        Setting::Algo,
        Setting::AllowUnfinished,
        Setting::Analysis,
        Setting::Behaviour,
        Setting::Claims,
        Setting::CollectionPenalty,
        Setting::Config,
        Setting::CvarLevel,
        Setting::Data,
        Setting::DqnKeepFrom,
        Setting::DqnEpisodes,
        Setting::ExtraRows,
        Setting::Force,
        Setting::From,
        Setting::Hidden,
        Setting::Id,
        Setting::Init,
        Setting::InnerSteps,
        Setting::Jobs,
        Setting::Out,
        Setting::Plan,
        Setting::Preset,
        Setting::Query,
        Setting::Resume,
        Setting::RowsTo,
        Setting::Seeds,
        Setting::Skip,
        Setting::Support,
        Setting::Tasks,
        Setting::TasksFile,
        Setting::TestTasks,
        Setting::TrainTasks,
    ];

    /// Its name in the library: the config key or argument name.
    pub fn key(self) -> &'static str {
        match self {
            Setting::Algo => "algo",
            Setting::AllowUnfinished => "allow_unfinished",
            Setting::Analysis => "analysis",
            Setting::Behaviour => "behaviour",
            Setting::Claims => "claims",
            Setting::CollectionPenalty => "collection_penalty",
            Setting::Config => "config",
            Setting::CvarLevel => "cvar_level",
            Setting::Data => "data",
            Setting::DqnKeepFrom => "dqn_keep_from",
            Setting::DqnEpisodes => "dqn_episodes",
            Setting::ExtraRows => "extra_rows",
            Setting::Force => "force",
            Setting::From => "from",
            Setting::Hidden => "hidden",
            Setting::Id => "id",
            Setting::Init => "init",
            Setting::InnerSteps => "inner_steps",
            Setting::Jobs => "jobs",
            Setting::Out => "out",
            Setting::Plan => "plan",
            Setting::Preset => "preset",
            Setting::Query => "query",
            Setting::Resume => "resume",
            Setting::RowsTo => "rows_to",
            Setting::Seeds => "seeds",
            Setting::Skip => "skip",
            Setting::Support => "support",
            Setting::Tasks => "tasks",
            Setting::TasksFile => "tasks_file",
            Setting::TestTasks => "test_tasks",
            Setting::TrainTasks => "train_tasks",
        }
    }
}

/// One piece of a [`SettingError`]'s text.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Part {
    /// Words, said as they are.
    Text(String),
    /// A setting, said by the front end.
    Setting(Setting),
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

    /// The settings it names, in order.
    pub fn settings(&self) -> impl Iterator<Item = Setting> + '_ {
        self.parts.iter().filter_map(|p| match p {
            Part::Setting(s) => Some(*s),
            Part::Text(_) => None,
        })
    }

    /// Its text with each setting said by `say` (the CLI: as its flag).
    pub fn render(&self, say: impl Fn(Setting) -> String) -> String {
        self.parts
            .iter()
            .map(|p| match p {
                Part::Text(t) => t.clone(),
                Part::Setting(s) => say(*s),
            })
            .collect()
    }
}

/// Said by the library itself: each setting as its key in backticks.
impl fmt::Display for SettingError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.render(|s| format!("`{}`", s.key())))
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
pub fn chain_text(e: &anyhow::Error, say: impl Fn(Setting) -> String) -> String {
    let mut text = String::new();
    for cause in e.chain() {
        let c = match cause.downcast_ref::<SettingError>() {
            Some(s) => s.render(&say),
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
        assert_eq!(e.render(flag), "--train-tasks 3 + --test-tasks 2 = 5");
        assert_eq!(
            e.settings().collect::<Vec<_>>(),
            [Setting::TrainTasks, Setting::TestTasks]
        );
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
