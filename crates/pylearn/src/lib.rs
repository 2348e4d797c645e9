//! Python bindings of the M-CQR learners (`cqr-learn`): the compiled module
//! `mcqr_learn._native` behind the typed Python package `mcqr_learn`
//! (`crates/pylearn/python/mcqr_learn`).
//!
//! `fit` and `meta_fit` call the library entry points of `mcqr-cli train` and `mcqr-cli
//! meta-train` (`cqr_learn::train`, `cqr_learn::meta_train`) with the configs those
//! commands build from their flags, so the same data, settings and seed give the same
//! bytes; `finetune` is the meta-test's fine-tune (`mcqr-cli eval --init
//! --finetune-epochs`); `Model` acts on the mean or CVaR_β of its quantiles and reads and
//! writes the CLI's checkpoints; `summarize`, `paired_difference` and `cvar` are the
//! experiment's statistics (`mcqr_exp::stats`, `uav_env::metrics::cvar`). Errors are `ValueError` subclasses naming the argument.
//! The training releases the GIL. This package compiles burn; the environment package
//! `mcqr_env` (`crates/pyenv`) does not.

mod data;
mod errors;
mod finetune;
mod model;
mod options;
mod progress;
mod stats;
mod train;

use pyo3::prelude::*;

/// The compiled module; import `mcqr_learn`, not this.
#[pymodule]
#[pyo3(name = "_native")]
fn native_module(m: &Bound<'_, PyModule>) -> PyResult<()> {
    errors::register(m)?;
    m.add_class::<model::PyModel>()?;
    m.add_function(wrap_pyfunction!(train::fit, m)?)?;
    m.add_function(wrap_pyfunction!(train::meta_fit, m)?)?;
    m.add_function(wrap_pyfunction!(finetune::finetune, m)?)?;
    m.add_class::<stats::PySummary>()?;
    m.add_function(wrap_pyfunction!(stats::summarize, m)?)?;
    m.add_function(wrap_pyfunction!(stats::paired_difference, m)?)?;
    m.add_function(wrap_pyfunction!(stats::cvar, m)?)?;
    // The scores of the UAV network's rows, in their order (`uav_env::Scores`).
    let keys: Vec<&str> = uav_env::Scores::KEYS.iter().map(|k| k.key).collect();
    m.add("SCORE_KEYS", keys)?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    Ok(())
}
