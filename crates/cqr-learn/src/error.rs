//! The crate's error type: every fallible entry point returns [`Result`], and every message
//! names the offending field, the value it got and what is allowed (design §7).

use std::path::PathBuf;

/// Errors of the learner.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// A configuration field is out of its allowed range.
    #[error("invalid config: `{field}` = {value}, allowed: {allowed}")]
    Config {
        /// Name of the field, e.g. `gamma`.
        field: &'static str,
        /// The rejected value, formatted.
        value: String,
        /// The allowed range or set, in words.
        allowed: String,
    },
    /// Input data (a batch, a dataset, an observation buffer) has the wrong shape.
    #[error("shape mismatch in {what}: got {got}, expected {expected}")]
    Shape {
        /// Which input, e.g. `observations`.
        what: String,
        /// What was passed.
        got: String,
        /// What the network or config requires.
        expected: String,
    },
    /// An action index in the data is outside `[0, num_actions)`.
    #[error(
        "action {action} of agent {agent} in row {row} is out of range: allowed 0..{num_actions}"
    )]
    Action {
        /// Row of the dataset.
        row: usize,
        /// Agent index.
        agent: usize,
        /// The bad action.
        action: u32,
        /// Number of actions of the network.
        num_actions: usize,
    },
    /// A name (algorithm, policy, τ weighting) is not one of the known ones.
    #[error("unknown {what} `{got}`, allowed: {allowed}")]
    UnknownName {
        /// What kind of name, e.g. `algorithm`.
        what: &'static str,
        /// The string that failed to parse.
        got: String,
        /// The allowed names, comma separated.
        allowed: String,
    },
    /// A checkpoint file is not one of ours, is truncated, corrupt or from another version.
    #[error("checkpoint {path}: {reason}")]
    Checkpoint {
        /// The file.
        path: PathBuf,
        /// What is wrong with it.
        reason: String,
    },
    /// A checkpoint holds networks of another shape than the caller asked for.
    #[error(
        "checkpoint {path} does not fit: `{field}` is {found} in the file, expected {expected}"
    )]
    CheckpointMismatch {
        /// The file.
        path: PathBuf,
        /// The mismatching config field, e.g. `hidden` or `obs_dim`.
        field: &'static str,
        /// Value in the file.
        found: String,
        /// Value the caller expects.
        expected: String,
    },
    /// Training diverged: a loss, gradient or parameter became NaN or infinite.
    #[error(
        "training diverged in epoch {epoch}: {what} is not finite (lower the learning rate that moved it)"
    )]
    Diverged {
        /// The epoch (from 1) in which it happened.
        epoch: usize,
        /// What was found non-finite, e.g. `the loss` or `the parameters`.
        what: String,
    },
    /// An environment error (online training only).
    #[error(transparent)]
    Env(#[from] uav_env::Error),
    /// Filesystem error, with the path involved.
    #[error("i/o error on {path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The underlying error.
        source: std::io::Error,
    },
    /// JSON (de)serialisation of a config or checkpoint header failed.
    #[error("json error in {what}: {source}")]
    Json {
        /// What was being read or written.
        what: String,
        /// The underlying error.
        source: serde_json::Error,
    },
}

/// `Result` with the crate's [`Error`].
pub type Result<T, E = Error> = std::result::Result<T, E>;

impl Error {
    /// Shorthand for [`Error::Config`].
    pub fn config(
        field: &'static str,
        value: impl std::fmt::Display,
        allowed: impl Into<String>,
    ) -> Self {
        Error::Config {
            field,
            value: value.to_string(),
            allowed: allowed.into(),
        }
    }

    /// Shorthand for [`Error::Diverged`].
    pub fn diverged(epoch: usize, what: impl Into<String>) -> Self {
        Error::Diverged {
            epoch,
            what: what.into(),
        }
    }

    /// Shorthand for [`Error::Shape`].
    pub fn shape(
        what: impl Into<String>,
        got: impl std::fmt::Display,
        expected: impl std::fmt::Display,
    ) -> Self {
        Error::Shape {
            what: what.into(),
            got: got.to_string(),
            expected: expected.to_string(),
        }
    }
}
