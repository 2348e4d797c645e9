//! The Python exception hierarchy and the mapping of the learner's, the dataset reader's and
//! the environment's errors onto it.
//!
//! Every error is a `ValueError` subclass (`McqrLearnError`) carrying the offending `field`
//! (or `None`) and, for file errors, the `path`, so callers can catch by type or inspect
//! the field without parsing messages.

use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::{PyTypeInfo, create_exception};

create_exception!(
    mcqr_learn,
    McqrLearnError,
    PyValueError,
    "Base class of every mcqr_learn error (a ValueError). `field` names the offending field or argument (or is None); `path` the file involved (or None)."
);
create_exception!(
    mcqr_learn,
    ConfigError,
    McqrLearnError,
    "A setting or call argument is out of its allowed range; the message names the field and the allowed values."
);
create_exception!(
    mcqr_learn,
    DataError,
    McqrLearnError,
    "Training data are unusable: missing or malformed files, empty splits, mixed or wrong shapes, out-of-range actions, non-finite values."
);
create_exception!(
    mcqr_learn,
    CheckpointError,
    McqrLearnError,
    "A checkpoint cannot be read, is not one of ours, or holds networks of another shape than the data."
);
create_exception!(
    mcqr_learn,
    ShapeError,
    McqrLearnError,
    "Observations passed to a model do not have the shape its networks take."
);
create_exception!(
    mcqr_learn,
    DivergedError,
    McqrLearnError,
    "Training stopped on a non-finite loss, gradient or weight; the message names the learning rate to lower."
);
create_exception!(
    mcqr_learn,
    RunError,
    McqrLearnError,
    "The run directory `out` cannot be used (it holds another run, or cannot be written)."
);

/// Adds the exception classes to the module, with class-level `field = path = None`
/// defaults so that the attributes exist on every instance.
pub(crate) fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    let py = m.py();
    let base = py.get_type::<McqrLearnError>();
    base.setattr("field", py.None())?;
    base.setattr("path", py.None())?;
    m.add("McqrLearnError", base)?;
    m.add("ConfigError", py.get_type::<ConfigError>())?;
    m.add("DataError", py.get_type::<DataError>())?;
    m.add("CheckpointError", py.get_type::<CheckpointError>())?;
    m.add("ShapeError", py.get_type::<ShapeError>())?;
    m.add("DivergedError", py.get_type::<DivergedError>())?;
    m.add("RunError", py.get_type::<RunError>())?;
    Ok(())
}

/// An exception of type `E` with `field` and `path` attributes set.
/// A run that diverged: names the step size `lr` (the argument that most often fixes it)
/// and, where a CQL term weighs the loss, its weight (`cql_weight`, or the name it was given
/// by; a huge weight diverges at once).
pub(crate) fn diverged(
    run: &str,
    epoch: usize,
    what: &str,
    lr: (&str, f64),
    cql_weight: Option<(&str, f64)>,
) -> PyErr {
    let (arg, value) = lr;
    let weight = cql_weight.map_or(String::new(), |(name, w)| {
        format!(", or {name} (the CQL weight, now {w})")
    });
    new_err::<DivergedError>(
        format!(
            "{run} diverged in epoch {epoch}: {what} is not finite; lower {arg} (now {value}){weight}"
        ),
        Some(arg),
        None,
    )
}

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

/// The process's matrix kernel resolved (`cqr_learn::matmul::Kernel::resolve`) before any
/// product, so that an `MCQR_KERNEL` this CPU cannot run is a `ConfigError` naming the
/// variable and the values allowed here, as on the command line.
pub(crate) fn kernel() -> PyResult<()> {
    cqr_learn::matmul::Kernel::resolve()
        .map(drop)
        .map_err(|message| config_err(cqr_learn::matmul::KERNEL_VAR, message))
}

/// A `ConfigError` about argument `field`.
pub(crate) fn config_err(field: &str, message: impl Into<String>) -> PyErr {
    new_err::<ConfigError>(message, Some(field), None)
}

/// A `DataError` about argument `field`.
pub(crate) fn data_err(field: &str, message: impl Into<String>, path: Option<&str>) -> PyErr {
    new_err::<DataError>(message, Some(field), path)
}

/// The Python name of a library config field (they are the keyword arguments' names,
/// except where `renames` says otherwise: `lr` is `meta_lr` in `meta_fit`).
fn argument<'a>(field: &'a str, renames: &[(&str, &'a str)]) -> &'a str {
    renames
        .iter()
        .find(|(f, _)| *f == field)
        .map_or(field, |(_, arg)| arg)
}

/// Converts a learner error into the matching Python exception; config fields are named by
/// their keyword argument (`renames`: library field → argument; `data` → the data argument).
pub(crate) fn learn_err(e: cqr_learn::Error, renames: &[(&str, &str)]) -> PyErr {
    use cqr_learn::Error as E;
    let data = argument("data", renames);
    match &e {
        E::Config {
            field,
            value,
            allowed,
        } => {
            let arg = argument(field, renames);
            let msg = format!("{arg} = {value}: allowed {allowed}");
            match *field {
                "out" | "resume" => new_err::<RunError>(msg, Some(arg), None),
                "tasks" => new_err::<DataError>(msg, Some(data), None),
                _ => config_err(arg, msg),
            }
        }
        E::UnknownName { what, .. } => config_err(what, e.to_string()),
        E::Shape { .. } | E::Action { .. } => data_err(data, e.to_string(), None),
        E::Checkpoint { path, .. } | E::CheckpointMismatch { path, .. } => {
            let p = path.display().to_string();
            new_err::<CheckpointError>(e.to_string(), Some("path"), Some(&p))
        }
        E::Diverged { .. } => new_err::<DivergedError>(e.to_string(), None, None),
        E::Io { path, .. } => {
            let p = path.display().to_string();
            new_err::<RunError>(e.to_string(), Some("out"), Some(&p))
        }
        E::Env(inner) => env_err(inner, data),
        _ => new_err::<McqrLearnError>(e.to_string(), None, None),
    }
}

/// An environment or dataset error (reading the data) as a `DataError` naming `field`.
pub(crate) fn env_err(e: &uav_env::Error, field: &str) -> PyErr {
    use uav_env::Error as E;
    let path = match e {
        E::Io { path, .. } | E::Parse { path, .. } => Some(path.to_string()),
        E::Dataset { path, .. } | E::Manifest { path, .. } => Some(path.to_string()),
        _ => None,
    };
    data_err(field, e.to_string(), path.as_deref())
}
