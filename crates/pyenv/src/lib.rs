//! Python bindings of `uav-env`: the compiled module `mcqr_env._native` behind the typed
//! Python package `mcqr_env` (`crates/pyenv/python/mcqr_env`).
//!
//! Thin by design: every type wraps its `uav-env` counterpart (`PyUavEnv` is exported as
//! `UavEnv`), errors become `ValueError` subclasses naming the field, and the batched
//! env releases the GIL while stepping. The PettingZoo wrapper is pure Python on top of
//! `UavEnv`. Build and install with `pip install ./crates/pyenv` (maturin); test with
//! pytest (see the crate README).

mod actions;
mod args;
mod batch;
mod config;
mod convert;
mod dataset;
mod env;
mod errors;
mod evaluate;
mod generic;
mod score;
mod task;

use pyo3::prelude::*;

/// The compiled module; import `mcqr_env`, not this.
#[pymodule]
#[pyo3(name = "_native")]
fn native_module(m: &Bound<'_, PyModule>) -> PyResult<()> {
    errors::register(m)?;
    m.add_class::<config::PyEnvConfig>()?;
    m.add_class::<task::PyTask>()?;
    m.add_class::<env::PyUavEnv>()?;
    m.add_class::<env::PyStepInfo>()?;
    m.add_class::<batch::PyBatchEnv>()?;
    m.add_function(wrap_pyfunction!(task::sample_tasks, m)?)?;
    m.add_function(wrap_pyfunction!(task::load_tasks, m)?)?;
    m.add_function(wrap_pyfunction!(task::save_tasks, m)?)?;
    m.add_function(wrap_pyfunction!(evaluate::evaluate, m)?)?;
    m.add_function(wrap_pyfunction!(dataset::load_dataset, m)?)?;
    m.add_function(wrap_pyfunction!(dataset::collect_dataset, m)?)?;
    m.add_function(wrap_pyfunction!(dataset::collect_collection, m)?)?;
    m.add_function(wrap_pyfunction!(generic::_write_generic, m)?)?;
    m.add_function(wrap_pyfunction!(generic::_write_generic_collection, m)?)?;
    m.add_function(wrap_pyfunction!(score::score_policy, m)?)?;
    m.add_function(wrap_pyfunction!(score::score_baseline, m)?)?;
    m.add_function(wrap_pyfunction!(score::read_rows, m)?)?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    Ok(())
}
