//! Action extraction: numpy integer arrays of any width or Python sequences of ints,
//! checked for shape, dtype and range before any environment moves.

use std::fmt::Display;

use numpy::{PyArrayDyn, PyArrayMethods, PyUntypedArray, PyUntypedArrayMethods};
use pyo3::prelude::*;
use pyo3::types::{PyBool, PyInt, PyList, PyTuple};

use crate::errors::action_err;

/// Where flat action `k` sits, for messages: `uav i` or `env e, uav i`.
fn location(k: usize, agents: usize, batched: bool) -> String {
    if batched {
        format!("env {}, uav {}", k / agents, k % agents)
    } else {
        format!("uav {k}")
    }
}

fn range_err(v: impl Display, k: usize, agents: usize, batched: bool, num_actions: u32) -> PyErr {
    action_err(format!(
        "action {v} of {} is out of range: allowed 0..{num_actions} (5 × (devices + 1))",
        location(k, agents, batched)
    ))
}

fn push_checked<T>(
    values: impl Iterator<Item = T>,
    out: &mut Vec<u32>,
    agents: usize,
    batched: bool,
    num_actions: u32,
) -> PyResult<()>
where
    T: Copy + Display + TryInto<u32>,
{
    for (k, v) in values.enumerate() {
        match v.try_into() {
            Ok(a) if a < num_actions => out.push(a),
            _ => return Err(range_err(v, k, agents, batched, num_actions)),
        }
    }
    Ok(())
}

/// Reads actions of `shape` (`[I]` for one env, `[n, I]` for a batch) into `out`.
pub(crate) fn extract(
    obj: &Bound<'_, PyAny>,
    shape: &[usize],
    num_actions: u32,
    out: &mut Vec<u32>,
) -> PyResult<()> {
    out.clear();
    let agents = *shape.last().unwrap_or(&1);
    let batched = shape.len() > 1;
    let expected: usize = shape.iter().product();
    let want = if batched {
        format!("(n, uavs) = ({}, {agents})", shape[0])
    } else {
        format!("one per UAV ({agents})")
    };
    if let Ok(arr) = obj.cast::<PyUntypedArray>() {
        // A 0-d or wrongly shaped array is a shape error; a batch of one agent may also
        // pass shape (n,).
        let got = arr.shape();
        let ok = got == shape || (batched && agents == 1 && got == [shape[0]]);
        if !ok {
            let got = got
                .iter()
                .map(|d| d.to_string())
                .collect::<Vec<_>>()
                .join(", ");
            return Err(action_err(format!(
                "actions have shape ({got}), expected {want}"
            )));
        }
        macro_rules! try_dtypes {
            ($($t:ty),*) => {$(
                if let Ok(a) = obj.cast::<PyArrayDyn<$t>>() {
                    let ro = a.try_readonly()?;
                    let view = ro.as_array();
                    out.reserve(expected);
                    return match view.as_slice() {
                        Some(s) => push_checked(s.iter().copied(), out, agents, batched, num_actions),
                        None => push_checked(view.iter().copied(), out, agents, batched, num_actions),
                    };
                }
            )*};
        }
        try_dtypes!(i64, i32, u32, u64, i16, u16, i8, u8);
        let dtype = arr.dtype().str()?.to_string();
        return Err(action_err(format!(
            "actions have dtype {dtype}, expected an integer dtype (e.g. np.int64); cast with .astype(np.int64) if the values are whole numbers"
        )));
    }
    if !batched && (obj.is_instance_of::<PyList>() || obj.is_instance_of::<PyTuple>()) {
        // Fast path for a small list of Python ints (one env).
        let n = obj.len()?;
        if n != expected {
            return Err(action_err(format!("{n} actions given, expected {want}")));
        }
        for (k, item) in obj.try_iter()?.enumerate() {
            let item = item?;
            if item.is_instance_of::<PyBool>() {
                return Err(action_err(format!(
                    "action of {} is a bool, expected an integer",
                    location(k, agents, false)
                )));
            }
            let v: i64 = item.extract().map_err(|_| {
                if item.is_instance_of::<PyInt>() {
                    // An int beyond i64 (e.g. 2**63): out of range, named with its value.
                    let shown = item.str().map(|s| s.to_string()).unwrap_or_default();
                    return range_err(shown, k, agents, false, num_actions);
                }
                let t = item
                    .get_type()
                    .name()
                    .map(|n| n.to_string())
                    .unwrap_or_default();
                action_err(format!(
                    "action of {} has type {t}, expected an integer",
                    location(k, agents, false)
                ))
            })?;
            match u32::try_from(v) {
                Ok(a) if a < num_actions => out.push(a),
                _ => return Err(range_err(v, k, agents, false, num_actions)),
            }
        }
        return Ok(());
    }
    // Anything else (nested lists, scalars, other array-likes): through numpy.
    let np = obj.py().import("numpy")?;
    let arr = np
        .call_method1("asarray", (obj,))
        .map_err(|e| action_err(format!("actions cannot be converted to an array: {e}")))?;
    if arr.cast::<PyUntypedArray>().is_err() {
        return Err(action_err("actions cannot be converted to an array"));
    }
    extract(&arr, shape, num_actions, out)
}
