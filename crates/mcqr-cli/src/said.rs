//! How the CLI says the library's errors: each setting a `SettingError` names as its flag,
//! each piece of advice as the command line that does it.

use mcqr_exp::setting::{Advice, Setting, Voice};

/// The CLI's voice.
pub(crate) struct Cli;

impl Voice for Cli {
    fn setting(&self, s: Setting) -> String {
        flag(s)
    }

    fn advice(&self, a: &Advice) -> String {
        match a {
            Advice::Rejudge => {
                "re-judge a finished run with `mcqr-cli report DIR --analysis FILE`".into()
            }
            Advice::RebuildPlan { dir } => {
                format!(
                    "rebuild it with this binary: `mcqr-cli plan --config {dir}/config.toml --out {dir} --force`"
                )
            }
            Advice::ListJobs => "list them with `mcqr-cli job --plan PLAN --list`".into(),
            Advice::RunFirst { id } => format!(
                "run `mcqr-cli job --id {id}` first (or the jobs of the earlier waves, `mcqr-cli plan --print-waves`)"
            ),
        }
    }
}

/// The whole context chain, "collecting train-003: writing …: …", with a cause left out
/// where the message before it already ends with it (an error that prints its source). The
/// library's errors about settings name each setting as its flag.
pub(crate) fn chain_text(e: &anyhow::Error) -> String {
    mcqr_exp::setting::chain_text(e, &Cli)
}

/// The flag of a setting the library names: `--` and its key's words.
pub(crate) fn flag(s: Setting) -> String {
    format!("--{}", s.key().replace('_', "-"))
}

#[cfg(test)]
mod tests {
    use super::{chain_text, flag};
    use mcqr_exp::setting::Setting;

    #[test]
    fn the_librarys_settings_are_said_as_flags_in_the_chain() {
        let io = std::io::Error::from(std::io::ErrorKind::NotFound);
        let e: anyhow::Error = mcqr_exp::refusal!(
            Setting::TrainTasks,
            " 3 + ",
            Setting::TestTasks,
            " 4: too many"
        )
        .caused_by(io)
        .into();
        let t = chain_text(&e.context("collecting"));
        assert!(
            t.starts_with("collecting: --train-tasks 3 + --test-tasks 4: too many: "),
            "{t}"
        );
        assert_eq!(flag(Setting::CvarLevel), "--cvar-level");
        assert_eq!(flag(Setting::RowsTo), "--rows-to");
    }

    #[test]
    fn the_librarys_advice_is_said_as_the_command_line_that_does_it() {
        use mcqr_exp::setting::Advice;
        let e: anyhow::Error = mcqr_exp::refusal!(
            Setting::Id,
            " x: no such job; ",
            Advice::ListJobs,
            "; ",
            Advice::RunFirst { id: "a/b".into() },
            "; ",
            Advice::RebuildPlan { dir: "d".into() },
            "; ",
            Advice::Rejudge
        )
        .into();
        let library = e.to_string();
        assert!(!library.contains("--"), "{library}");
        assert_eq!(
            chain_text(&e),
            "--id x: no such job; list them with `mcqr-cli job --plan PLAN --list`; run `mcqr-cli job --id a/b` first (or the jobs of the earlier waves, `mcqr-cli plan --print-waves`); rebuild it with this binary: `mcqr-cli plan --config d/config.toml --out d --force`; re-judge a finished run with `mcqr-cli report DIR --analysis FILE`"
        );
    }

    #[test]
    fn a_cause_its_message_already_ends_with_is_said_once() {
        let io = std::io::Error::from(std::io::ErrorKind::AlreadyExists);
        let inner = anyhow::Error::new(io).context(format!(
            "i/o error on x: {}",
            std::io::Error::from(std::io::ErrorKind::AlreadyExists)
        ));
        let e = inner.context("training into x");
        let t = chain_text(&e);
        assert_eq!(t.matches("entity already exists").count(), 1, "{t}");
        assert!(t.starts_with("training into x: i/o error on x: "), "{t}");
    }
}
