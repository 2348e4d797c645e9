//! Argument extraction that reports bad values as `ConfigError`s naming the field,
//! instead of pyo3's generic `TypeError`/`OverflowError`.

use pyo3::prelude::*;
use pyo3::types::{PyBool, PyFloat, PyString};

use crate::errors::config_err;

fn type_name(v: &Bound<'_, PyAny>) -> String {
    v.get_type()
        .name()
        .map(|n| n.to_string())
        .unwrap_or_else(|_| "?".into())
}

/// An integer in `0..=max` (bools and floats are rejected: `grid=2.5` is a mistake).
pub(crate) fn uint(field: &str, v: &Bound<'_, PyAny>, max: u64) -> PyResult<u64> {
    uint_in(field, v, 0, max)
}

/// An integer in `min..=max`.
pub(crate) fn uint_in(field: &str, v: &Bound<'_, PyAny>, min: u64, max: u64) -> PyResult<u64> {
    let range = if max == u64::MAX {
        format!("{min}..2^64")
    } else {
        format!("{min}..={max}")
    };
    if v.is_instance_of::<PyBool>()
        || v.is_instance_of::<PyFloat>()
        || v.is_instance_of::<PyString>()
    {
        return Err(config_err(
            field,
            format!(
                "invalid value for `{field}`: expected an integer, got {}",
                type_name(v)
            ),
        ));
    }
    match v.extract::<u64>() {
        Ok(x) if (min..=max).contains(&x) => Ok(x),
        Ok(x) => Err(config_err(
            field,
            format!("invalid value for `{field}` = {x}: must be in {range}"),
        )),
        Err(_) => match v.extract::<i64>() {
            Ok(x) => Err(config_err(
                field,
                format!("invalid value for `{field}` = {x}: must be in {range}"),
            )),
            Err(_) => Err(config_err(
                field,
                format!(
                    "invalid value for `{field}`: expected an integer, got {}",
                    type_name(v)
                ),
            )),
        },
    }
}

/// A `u32` field.
pub(crate) fn u32_of(field: &str, v: &Bound<'_, PyAny>) -> PyResult<u32> {
    Ok(uint(field, v, u32::MAX as u64)? as u32)
}

/// A `u64` (seeds).
pub(crate) fn u64_of(field: &str, v: &Bound<'_, PyAny>) -> PyResult<u64> {
    uint(field, v, u64::MAX)
}

/// A count ≥ 1 (sizes: `n`, `episodes`).
pub(crate) fn count(field: &str, v: &Bound<'_, PyAny>, max: u64) -> PyResult<usize> {
    Ok(uint_in(field, v, 1, max)? as usize)
}

/// A real number (ints accepted; bools and strings rejected). Range checks are the
/// caller's (configs validate as a whole).
pub(crate) fn real(field: &str, v: &Bound<'_, PyAny>) -> PyResult<f64> {
    if v.is_instance_of::<PyBool>() || v.is_instance_of::<PyString>() {
        return Err(config_err(
            field,
            format!(
                "invalid value for `{field}`: expected a number, got {}",
                type_name(v)
            ),
        ));
    }
    v.extract::<f64>().map_err(|_| {
        config_err(
            field,
            format!(
                "invalid value for `{field}`: expected a number, got {}",
                type_name(v)
            ),
        )
    })
}

/// A path argument named `field`: `str` or `os.PathLike`.
pub(crate) fn path_of(field: &str, v: &Bound<'_, PyAny>) -> PyResult<std::path::PathBuf> {
    v.extract::<std::path::PathBuf>().map_err(|_| {
        config_err(
            field,
            format!(
                "invalid value for `{field}`: expected str or os.PathLike, got {}",
                type_name(v)
            ),
        )
    })
}

/// Typed arguments whose extraction errors are `ConfigError`s naming the argument, so that
/// `seed=-1` or `episodes=0` raise a `ValueError` subclass (pyo3's own conversions raise
/// `OverflowError`/`TypeError`).
macro_rules! arg_type {
    ($(#[$doc:meta])* $name:ident($ty:ty), |$v:ident| $conv:expr) => {
        $(#[$doc])*
        #[derive(Clone, Copy, Debug)]
        pub(crate) struct $name(pub(crate) $ty);

        impl<'a, 'py> FromPyObject<'a, 'py> for $name {
            type Error = PyErr;
            fn extract(obj: pyo3::Borrowed<'a, 'py, PyAny>) -> PyResult<Self> {
                let $v: &Bound<'py, PyAny> = &obj;
                Ok($name($conv?))
            }
        }
    };
}

arg_type!(
    /// `seed`: an integer in 0..2⁶⁴.
    Seed(u64), |v| u64_of("seed", v)
);
arg_type!(
    /// `episodes`: a count ≥ 1.
    Episodes(usize), |v| count("episodes", v, 10_000_000)
);
arg_type!(
    /// `n` (environments or tasks): a count ≥ 1.
    Count(usize), |v| count("n", v, 10_000_000)
);
arg_type!(
    /// `cvar_level`: a number (the CVaR level α of the returns).
    CvarLevel(f64), |v| real("cvar_level", v)
);
arg_type!(
    /// `alpha`: the old name of `cvar_level`.
    Alpha(f64), |v| real("alpha", v)
);

/// The CVaR level α of the returns as given: `cvar_level`, or `alpha`, its old name (not
/// both; 0.15 when neither), in (0, 1]; an error names the argument given.
pub(crate) fn resolve_cvar_level(level: Option<CvarLevel>, alpha: Option<Alpha>) -> PyResult<f64> {
    let (value, name) = match (level, alpha) {
        (Some(_), Some(_)) => {
            return Err(config_err(
                "alpha",
                "alpha is the old name of cvar_level: give cvar_level alone",
            ));
        }
        (None, Some(Alpha(a))) => (a, "alpha"),
        (Some(CvarLevel(l)), None) => (l, "cvar_level"),
        (None, None) => (0.15, "cvar_level"),
    };
    if !(value > 0.0 && value <= 1.0) {
        return Err(config_err(
            name,
            format!("{name} = {value}: the CVaR level must be in (0, 1]"),
        ));
    }
    Ok(value)
}
arg_type!(
    /// `seeds`: a count ≥ 1.
    Seeds(usize), |v| count("seeds", v, 1_000_000)
);
arg_type!(
    /// `support` (dataset split size): a count ≥ 1.
    Support(usize), |v| count("support", v, 100_000_000)
);
arg_type!(
    /// `query` (dataset split size): a count ≥ 1.
    Query(usize), |v| count("query", v, 100_000_000)
);

/// An optional count ≥ 1 named `field` (`None` passes).
pub(crate) fn opt_count(
    field: &str,
    v: Option<&Bound<'_, PyAny>>,
    max: u64,
) -> PyResult<Option<usize>> {
    match v {
        Some(v) if !v.is_none() => Ok(Some(count(field, v, max)?)),
        _ => Ok(None),
    }
}
arg_type!(
    /// `train_tasks`: a count ≥ 1.
    TrainTasks(usize), |v| count("train_tasks", v, 1_000_000)
);
arg_type!(
    /// `test_tasks`: a count ≥ 1.
    TestTasks(usize), |v| count("test_tasks", v, 1_000_000)
);
