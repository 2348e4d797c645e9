//! The Python exception hierarchy and the mapping of [`uav_env::Error`] onto it.
//!
//! Every error is a `ValueError` subclass (`McqrError`) carrying the offending `field`
//! (or `None`) and, for file errors, the `path`, so callers can catch by type or inspect
//! the field without parsing messages.

use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::{PyTypeInfo, create_exception};

create_exception!(
    mcqr_env,
    McqrError,
    PyValueError,
    "Base class of every mcqr_env error (a ValueError). `field` names the offending field or argument (or is None); `path` the file involved (or None)."
);
create_exception!(
    mcqr_env,
    ConfigError,
    McqrError,
    "A config value or call argument is out of its allowed range."
);
create_exception!(
    mcqr_env,
    TaskError,
    McqrError,
    "A task does not fit its config (device count or cells, risk region, lambda, weights)."
);
create_exception!(
    mcqr_env,
    ActionError,
    McqrError,
    "Actions are malformed: wrong count or shape, non-integer dtype, or out of range."
);
create_exception!(
    mcqr_env,
    ShapeError,
    McqrError,
    "Array sizes or counts do not match (e.g. a batch of zero environments)."
);
create_exception!(
    mcqr_env,
    EpisodeOverError,
    McqrError,
    "step() was called on a finished episode; call reset() first."
);
create_exception!(
    mcqr_env,
    ParseError,
    McqrError,
    "A config, task or tasks file (or string) cannot be parsed."
);
create_exception!(
    mcqr_env,
    FileError,
    McqrError,
    "A file cannot be read or written (missing, permissions, ...)."
);
create_exception!(
    mcqr_env,
    DatasetError,
    McqrError,
    "A dataset file is malformed: truncated, foreign, or inconsistent."
);

create_exception!(
    mcqr_env,
    ConcurrencyError,
    McqrError,
    "An environment was used from two threads at once: envs are not shared across threads; give each thread its own."
);

/// Adds the exception classes to the module, with class-level `field = path = None`
/// defaults so that the attributes exist on every instance.
pub(crate) fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    let py = m.py();
    let base = py.get_type::<McqrError>();
    base.setattr("field", py.None())?;
    base.setattr("path", py.None())?;
    m.add("McqrError", base)?;
    m.add("ConfigError", py.get_type::<ConfigError>())?;
    m.add("TaskError", py.get_type::<TaskError>())?;
    m.add("ActionError", py.get_type::<ActionError>())?;
    m.add("ShapeError", py.get_type::<ShapeError>())?;
    m.add("EpisodeOverError", py.get_type::<EpisodeOverError>())?;
    m.add("ParseError", py.get_type::<ParseError>())?;
    m.add("FileError", py.get_type::<FileError>())?;
    m.add("DatasetError", py.get_type::<DatasetError>())?;
    m.add("ConcurrencyError", py.get_type::<ConcurrencyError>())?;
    Ok(())
}

/// An exception of type `E` with `field` and `path` attributes set.
pub(crate) fn new_err<E: PyTypeInfo>(
    message: impl Into<String>,
    field: Option<&str>,
    path: Option<&str>,
) -> PyErr {
    let message = message.into();
    Python::attach(|py| {
        let err = PyErr::new::<E, _>(message);
        let value = err.value(py);
        // Setting attributes on a fresh exception instance cannot fail in practice; if it
        // did, the exception is still raised with its message.
        let _ = value.setattr("field", field);
        let _ = value.setattr("path", path);
        err
    })
}

/// A `ConfigError` about `field`.
pub(crate) fn config_err(field: &str, message: impl Into<String>) -> PyErr {
    new_err::<ConfigError>(message, Some(field), None)
}

/// A `TaskError` about `field`.
pub(crate) fn task_err(field: &str, message: impl Into<String>) -> PyErr {
    new_err::<TaskError>(message, Some(field), None)
}

/// An `ActionError` (field `actions`).
pub(crate) fn action_err(message: impl Into<String>) -> PyErr {
    new_err::<ActionError>(message, Some("actions"), None)
}

/// Converts an environment error into the matching Python exception.
pub(crate) fn to_py(e: uav_env::Error) -> PyErr {
    use uav_env::Error as E;
    let msg = e.to_string();
    match &e {
        E::Config { field, .. } => new_err::<ConfigError>(msg, Some(field), None),
        E::Task { field, .. } => new_err::<TaskError>(msg, Some(field), None),
        E::Action(_) => new_err::<ActionError>(msg, Some("actions"), None),
        E::Shape(_) => new_err::<ShapeError>(msg, None, None),
        E::EpisodeOver { .. } => new_err::<EpisodeOverError>(msg, None, None),
        E::Parse { path, .. } => new_err::<ParseError>(msg, None, Some(path)),
        E::Io { path, .. } => new_err::<FileError>(msg, Some("path"), Some(path)),
        E::Locked { .. } => new_err::<FileError>(msg, Some("out"), None),
        E::Dataset { path, .. } | E::Manifest { path, .. } => {
            new_err::<DatasetError>(msg, None, Some(path))
        }
        #[allow(unreachable_patterns)]
        _ => new_err::<McqrError>(msg, None, None),
    }
}

/// `?`-friendly conversion: `result.map_err(to_py)` in one word.
pub(crate) trait IntoPyResult<T> {
    /// Maps the environment error into a Python exception.
    fn py(self) -> PyResult<T>;
}

impl<T> IntoPyResult<T> for uav_env::Result<T> {
    fn py(self) -> PyResult<T> {
        self.map_err(to_py)
    }
}
