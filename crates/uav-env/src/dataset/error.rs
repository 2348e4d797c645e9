//! Errors of dataset reading and writing: one variant per way a file can be wrong, so
//! callers (the CLI, the Python module, tests) can tell a truncated download from a
//! corrupted disk from somebody else's MCAP file.

/// Why a dataset could not be read or written. Every message names the file.
#[derive(Debug, thiserror::Error)]
pub enum DatasetError {
    /// The operating system refused a read, write or rename.
    #[error("dataset `{path}`: {source}")]
    Io {
        /// The file path.
        path: String,
        /// The underlying error.
        #[source]
        source: std::io::Error,
    },
    /// The file does not start with the MCAP magic bytes: not an MCAP file at all.
    #[error("`{path}` is not an MCAP file (it does not start with the MCAP magic bytes)")]
    NotMcap {
        /// The file path.
        path: String,
    },
    /// The file ends early: an interrupted write or an incomplete copy.
    #[error("dataset `{path}` is truncated ({len} bytes): {detail}")]
    Truncated {
        /// The file path.
        path: String,
        /// File length in bytes.
        len: u64,
        /// What was missing.
        detail: String,
    },
    /// A checksum (chunk, data or summary CRC) or the structure inside the file is wrong.
    #[error("dataset `{path}` is corrupted: {detail}")]
    Corrupted {
        /// The file path.
        path: String,
        /// What failed to check.
        detail: String,
    },
    /// A valid MCAP file, but not an M-CQR dataset (another tool wrote it).
    #[error("`{path}` is an MCAP file but not an M-CQR dataset: {detail}")]
    Foreign {
        /// The file path.
        path: String,
        /// What is missing or different.
        detail: String,
    },
    /// An M-CQR dataset of a format version this build cannot read.
    #[error(
        "dataset `{path}` has format version {found}; this build of uav-env {crate_version} reads version {supported} only"
    )]
    Version {
        /// The file path.
        path: String,
        /// The version the file declares.
        found: String,
        /// The version this build reads.
        supported: u32,
        /// This crate's version.
        crate_version: &'static str,
    },
    /// The dataset's own records are inconsistent (counts, shapes, metadata values).
    #[error("dataset `{path}` is invalid: {detail}")]
    Invalid {
        /// The file path (or `<memory>`).
        path: String,
        /// What is inconsistent.
        detail: String,
    },
}

/// Result alias of the dataset module.
pub type DatasetResult<T> = std::result::Result<T, DatasetError>;

impl DatasetError {
    pub(crate) fn invalid(path: &str, detail: impl Into<String>) -> Self {
        DatasetError::Invalid {
            path: path.to_string(),
            detail: detail.into(),
        }
    }

    pub(crate) fn corrupted(path: &str, detail: impl Into<String>) -> Self {
        DatasetError::Corrupted {
            path: path.to_string(),
            detail: detail.into(),
        }
    }

    pub(crate) fn foreign(path: &str, detail: impl Into<String>) -> Self {
        DatasetError::Foreign {
            path: path.to_string(),
            detail: detail.into(),
        }
    }

    pub(crate) fn io(path: &std::path::Path, source: std::io::Error) -> Self {
        DatasetError::Io {
            path: path.display().to_string(),
            source,
        }
    }

    /// The path of the file the error is about.
    pub fn path(&self) -> &str {
        match self {
            DatasetError::Io { path, .. }
            | DatasetError::NotMcap { path }
            | DatasetError::Truncated { path, .. }
            | DatasetError::Corrupted { path, .. }
            | DatasetError::Foreign { path, .. }
            | DatasetError::Version { path, .. }
            | DatasetError::Invalid { path, .. } => path,
        }
    }
}

/// Lets crate-level code use `?` on dataset results; the message is kept whole.
impl From<DatasetError> for crate::Error {
    fn from(e: DatasetError) -> Self {
        crate::Error::Dataset {
            path: e.path().to_string(),
            message: e.to_string(),
        }
    }
}
