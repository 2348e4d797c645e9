//! Every write of the CLI to its standard streams, checked.
//!
//! `println!` panics when stdout is gone ("failed printing to stdout": `mcqr-cli job --list
//! | head -c1`, `> /dev/full`). Here a command's output goes through [`write_stdout`], whose
//! error carries the cause: `main` ends **quietly with status 0** when the reader closed the
//! pipe (as `head` expects of a well-behaved producer), and with a clear error naming stdout
//! otherwise (a full device). Lines that only narrate a long run (progress) and messages
//! to stderr ignore a closed stream: losing them must not stop the work.

use std::fmt;
use std::io::{self, Write};

/// A failed write to stdout.
#[derive(Debug)]
pub struct StdoutError(pub io::Error);

impl fmt::Display for StdoutError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "writing to stdout: {}", self.0)
    }
}

// (no `source`: the message already holds the cause, and `{:#}` would print it twice)
impl std::error::Error for StdoutError {}

impl StdoutError {
    /// Whether the reader went away (a closed pipe): not an error of this program.
    pub fn is_closed_pipe(&self) -> bool {
        self.0.kind() == io::ErrorKind::BrokenPipe
    }
}

/// Writes `args` to stdout and flushes.
pub fn write_stdout(args: fmt::Arguments) -> Result<(), StdoutError> {
    let mut o = io::stdout().lock();
    o.write_fmt(args)
        .and_then(|()| o.flush())
        .map_err(StdoutError)
}

/// Writes `args` to stderr, ignoring a failure (there is nowhere left to report it).
pub fn write_stderr(args: fmt::Arguments) {
    let mut e = io::stderr().lock();
    let _ = e.write_fmt(args).and_then(|()| e.flush());
}

/// `println!` to stdout, checked: returns the error from the enclosing function (`?`).
macro_rules! outln {
    () => { $crate::out::write_stdout(format_args!("\n"))? };
    ($($t:tt)*) => { $crate::out::write_stdout(format_args!("{}\n", format_args!($($t)*)))? };
}

/// `print!` to stdout, checked (see [`outln`]).
macro_rules! out {
    ($($t:tt)*) => { $crate::out::write_stdout(format_args!($($t)*))? };
}

/// `eprintln!` that never panics.
macro_rules! errln {
    ($($t:tt)*) => { $crate::out::write_stderr(format_args!("{}\n", format_args!($($t)*))) };
}

pub(crate) use {errln, out, outln};
