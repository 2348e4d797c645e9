//! serde values ↔ Python objects (configs, tasks, metrics and snapshots travel as dicts).

use pyo3::prelude::*;
use pyo3::types::{PyBool, PyDict, PyFloat, PyInt, PyList, PyString, PyTuple};
use serde_json::Value;

use crate::errors::config_err;

/// A JSON value as the equivalent Python object (dict, list, int, float, str, bool, None).
pub(crate) fn to_py<'py>(py: Python<'py>, v: &Value) -> PyResult<Bound<'py, PyAny>> {
    Ok(match v {
        Value::Null => py.None().into_bound(py),
        Value::Bool(b) => PyBool::new(py, *b).to_owned().into_any(),
        Value::Number(n) => {
            if let Some(u) = n.as_u64() {
                u.into_pyobject(py)?.into_any()
            } else if let Some(i) = n.as_i64() {
                i.into_pyobject(py)?.into_any()
            } else {
                n.as_f64().unwrap_or(f64::NAN).into_pyobject(py)?.into_any()
            }
        }
        Value::String(s) => PyString::new(py, s).into_any(),
        Value::Array(a) => {
            let items = a
                .iter()
                .map(|x| to_py(py, x))
                .collect::<PyResult<Vec<_>>>()?;
            PyList::new(py, items)?.into_any()
        }
        Value::Object(o) => {
            let d = PyDict::new(py);
            for (k, x) in o {
                d.set_item(k, to_py(py, x)?)?;
            }
            d.into_any()
        }
    })
}

/// A Python object (dict, list/tuple, int, float, str, bool, None) as a JSON value.
/// `what` names the argument in errors.
pub(crate) fn from_py(what: &str, v: &Bound<'_, PyAny>) -> PyResult<Value> {
    if v.is_none() {
        Ok(Value::Null)
    } else if let Ok(b) = v.cast::<PyBool>() {
        Ok(Value::Bool(b.is_true()))
    } else if v.is_instance_of::<PyInt>() {
        if let Ok(u) = v.extract::<u64>() {
            Ok(Value::from(u))
        } else {
            Ok(Value::from(v.extract::<i64>().map_err(|_| {
                config_err(what, format!("`{what}`: integer out of the 64-bit range"))
            })?))
        }
    } else if v.is_instance_of::<PyFloat>() {
        let f = v.extract::<f64>()?;
        serde_json::Number::from_f64(f)
            .map(Value::Number)
            .ok_or_else(|| config_err(what, format!("`{what}`: non-finite number {f}")))
    } else if let Ok(s) = v.cast::<PyString>() {
        Ok(Value::String(s.to_cow()?.into_owned()))
    } else if let Ok(d) = v.cast::<PyDict>() {
        let mut m = serde_json::Map::new();
        for (k, x) in d.iter() {
            let key = k
                .extract::<String>()
                .map_err(|_| config_err(what, format!("`{what}`: dict keys must be str")))?;
            m.insert(key, from_py(what, &x)?);
        }
        Ok(Value::Object(m))
    } else if v.is_instance_of::<PyList>() || v.is_instance_of::<PyTuple>() {
        let items = v
            .try_iter()?
            .map(|x| from_py(what, &x?))
            .collect::<PyResult<Vec<_>>>()?;
        Ok(Value::Array(items))
    } else {
        Err(config_err(
            what,
            format!(
                "`{what}`: cannot convert a {} (expected dict, list, number, str, bool or None)",
                v.get_type().name()?
            ),
        ))
    }
}
