//! How the CLI says the library's errors: each setting a `SettingError` names as its flag.

use mcqr_exp::setting::Setting;

/// The whole context chain, "collecting train-003: writing …: …", with a cause left out
/// where the message before it already ends with it (an error that prints its source). The
/// library's errors about settings name each setting as its flag.
pub(crate) fn chain_text(e: &anyhow::Error) -> String {
    mcqr_exp::setting::chain_text(e, flag)
}

/// The flag of a setting the library names: `--` and its key's words, but `--alpha` for
/// `eval`'s CVaR level.
pub(crate) fn flag(s: Setting) -> String {
    match s {
        Setting::CvarLevel => "--alpha".to_string(),
        s => format!("--{}", s.key().replace('_', "-")),
    }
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
        assert_eq!(flag(Setting::CvarLevel), "--alpha");
        assert_eq!(flag(Setting::RowsTo), "--rows-to");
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
