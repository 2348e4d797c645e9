//! Progress of a long experiment, reported through [`Progress`]: the library never prints
//! and never draws bars; the CLI implements the trait with indicatif, a test with nothing.

/// A counter of done work units (one bar).
pub trait Bar: Sync {
    /// `n` more units are done.
    fn inc(&self, n: u64);
    /// The work of this bar is over.
    fn finish(&self) {}
}

/// Where an experiment reports what it does.
pub trait Progress: Sync {
    /// A line of log (a stage started, finished or was reused).
    fn line(&self, _text: &str) {}
    /// A new bar of `len` units labelled `label`.
    fn bar(&self, _len: u64, _label: &str) -> Box<dyn Bar + '_> {
        Box::new(NoBar)
    }
    /// A stage finished (`reused`: it was already done in the output directory).
    fn stage_done(&self, _what: &str, _reused: bool, _seconds: f64) {}
    /// Announces how many stages the run has (for an overall bar).
    fn stages(&self, _total: usize) {}
}

/// A bar that counts nothing.
pub struct NoBar;

impl Bar for NoBar {
    fn inc(&self, _n: u64) {}
}

/// Reports nothing.
pub struct Quiet;

impl Progress for Quiet {}
