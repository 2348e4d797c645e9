//! Errors of the environment crate.

/// Everything that can go wrong in `uav-env`. Messages name the offending field and the
/// allowed values.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// A configuration field is out of its allowed range.
    #[error("invalid config field `{field}` = {value}: {allowed}")]
    Config {
        /// Field name as written in config files.
        field: &'static str,
        /// The bad value, printed.
        value: String,
        /// The allowed range, in words.
        allowed: String,
    },
    /// A task does not fit the configuration it is used with.
    #[error("invalid task field `{field}` = {value}: {allowed}")]
    Task {
        /// Field name as written in task files.
        field: &'static str,
        /// The bad value, printed.
        value: String,
        /// The allowed range, in words.
        allowed: String,
    },
    /// An action vector is malformed.
    #[error("invalid action: {0}")]
    Action(String),
    /// Array lengths do not match.
    #[error("shape mismatch: {0}")]
    Shape(String),
    /// `step` was called on a finished episode without `reset`.
    #[error("episode is over (t = {t} = episode_len); call reset before step")]
    EpisodeOver {
        /// Current step count.
        t: u32,
    },
    /// A file could not be parsed.
    #[error("cannot parse {what} `{path}`: {message}")]
    Parse {
        /// What was being read (config, task, tasks).
        what: &'static str,
        /// The file path.
        path: String,
        /// Parser message.
        message: String,
    },
    /// An I/O error, with the path involved.
    #[error("{path}: {source}")]
    Io {
        /// The file path.
        path: String,
        /// The underlying error.
        #[source]
        source: std::io::Error,
    },
    /// A collection's manifest is missing, incomplete or of another format, or a file
    /// does not match what the manifest records.
    #[error("collection `{path}`: {message}")]
    Manifest {
        /// The manifest or dataset file involved.
        path: String,
        /// What is wrong.
        message: String,
    },
    /// A dataset file is malformed.
    #[error("dataset `{path}`: {message}")]
    Dataset {
        /// The file path.
        path: String,
        /// What is wrong.
        message: String,
    },
    /// Another writer holds a collection's lock ([`crate::lock::CollectLock`]).
    #[error("{message}")]
    Locked {
        /// Which directory, which lock file, what to do.
        message: String,
    },
}

/// Result alias of this crate.
pub type Result<T, E = Error> = std::result::Result<T, E>;

impl Error {
    pub(crate) fn config(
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

    pub(crate) fn task(
        field: &'static str,
        value: impl std::fmt::Display,
        allowed: impl Into<String>,
    ) -> Self {
        Error::Task {
            field,
            value: value.to_string(),
            allowed: allowed.into(),
        }
    }
}
