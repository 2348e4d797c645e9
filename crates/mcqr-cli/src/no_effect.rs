//! Flags that would have no effect given the others are refused before anything runs: the
//! library's table ([`mcqr_exp::no_effect`]) asked of the parsed command line, each flag's
//! clap id being its setting's key.

use clap::ArgMatches;
use clap::parser::ValueSource;
use mcqr_exp::no_effect::{Command, Given};
use mcqr_exp::setting::Setting;

/// A subcommand's parsed flags.
struct Flags<'a>(&'a ArgMatches);

impl Given for Flags<'_> {
    fn given(&self, s: Setting) -> bool {
        self.0.try_get_raw(s.key()).is_ok_and(|v| v.is_some())
            && self.0.value_source(s.key()) == Some(ValueSource::CommandLine)
    }

    fn raw(&self, s: Setting) -> Option<String> {
        let mut values = self.0.try_get_raw(s.key()).ok()??;
        values.next().map(|v| v.to_string_lossy().into_owned())
    }
}

/// The first flag of the command line that has no effect, as an error message.
pub fn check(m: &ArgMatches) -> Result<(), String> {
    let Some((name, sub)) = m.subcommand() else {
        return Ok(());
    };
    let Some(command) = Command::named(name) else {
        return Ok(());
    };
    mcqr_exp::no_effect::check(command, &Flags(sub))
        .map_err(|e| e.render(&typed(e.setting), &crate::said::flag))
}

/// The old names a flag is still read by (clap's aliases).
const OLD_NAMES: [(Setting, &[&str]); 1] = [(Setting::CqlWeight, &["alpha", "cql-alpha"])];

/// The flag of `s` as the command line spelled it: `--cql-weight`, or `--alpha
/// (--cql-weight)` where an old name of it was typed.
fn typed(s: Setting) -> String {
    let flag = crate::said::flag(s);
    let old = OLD_NAMES
        .iter()
        .find(|(i, _)| *i == s)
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
