//! Keyword arguments shared by `fit`, `meta_fit` and `finetune`, checked as `mcqr-cli`
//! checks its flags, each error naming the argument and the allowed values.

use cqr_learn::maml::TaskData;
use cqr_learn::{Algorithm, LearnerConfig, LossConvention, LossSettings, TdLoss};
use pyo3::prelude::*;

use crate::errors::config_err;

/// Most epochs of a run (as `mcqr-cli`'s `--epochs`).
pub(crate) const MAX_EPOCHS: u64 = 10_000_000;

/// An integer argument in `lo..=hi`.
pub(crate) fn int_in(obj: &Bound<'_, PyAny>, field: &str, lo: u64, hi: u64) -> PyResult<u64> {
    let bad = || {
        let got = obj.repr().map_or_else(|_| "?".into(), |r| r.to_string());
        config_err(
            field,
            format!("{field} = {got}: allowed an integer in {lo}..={hi}"),
        )
    };
    if obj.is_instance_of::<pyo3::types::PyBool>() {
        return Err(bad());
    }
    let v: i128 = obj.extract().map_err(|_| bad())?;
    if v < lo as i128 || v > hi as i128 {
        return Err(bad());
    }
    Ok(v as u64)
}

/// A finite number argument (range checks are the library's).
pub(crate) fn number(obj: &Bound<'_, PyAny>, field: &str) -> PyResult<f64> {
    let got = || obj.repr().map_or_else(|_| "?".into(), |r| r.to_string());
    if obj.is_instance_of::<pyo3::types::PyBool>() {
        return Err(config_err(
            field,
            format!("{field} = {}: allowed a number", got()),
        ));
    }
    obj.extract::<f64>()
        .map_err(|_| config_err(field, format!("{field} = {}: allowed a number", got())))
}

/// The seed: an integer in 0..=2⁶⁴−1.
pub(crate) fn seed(obj: &Bound<'_, PyAny>) -> PyResult<u64> {
    int_in(obj, "seed", 0, u64::MAX)
}

/// Parses a name argument with its `FromStr`, the error naming the argument.
pub(crate) fn name<T: std::str::FromStr>(s: &str, field: &str) -> PyResult<T>
where
    T::Err: std::fmt::Display,
{
    s.parse::<T>()
        .map_err(|e| config_err(field, format!("{field} = {s:?}: {e}")))
}

/// The algorithm argument: one of `allowed`.
pub(crate) fn algorithm(s: &str, meta: bool) -> PyResult<Algorithm> {
    let a: Algorithm = name(s, "algo")?;
    if a.is_meta() != meta {
        let (allowed, other) = if meta {
            ("m-i-cql, m-ctde-cql, m-i-cqr, m-ctde-cqr", "fit")
        } else {
            (
                "i-dqn, ctde-dqn, i-cql, ctde-cql, i-cqr, ctde-cqr",
                "meta_fit",
            )
        };
        return Err(config_err(
            "algo",
            format!("algo = {s:?}: allowed {allowed} (use {other} for the others)"),
        ));
    }
    Ok(a)
}

/// The loss keyword arguments (design §4): `convention`, `alpha`, `td_loss`.
pub(crate) struct LossArgs<'py> {
    /// `paper`, `dabney` or `authors`.
    pub convention: &'py str,
    /// α.
    pub alpha: &'py Bound<'py, PyAny>,
    /// `squared` or `huber` (None: squared).
    pub td_loss: Option<&'py str>,
}

impl LossArgs<'_> {
    /// The settings they give.
    pub fn settings(&self) -> PyResult<LossSettings> {
        Ok(LossSettings {
            convention: name::<LossConvention>(self.convention, "convention")?,
            cql_weight: number(self.alpha, "alpha")?,
            td_loss: name::<TdLoss>(self.td_loss.unwrap_or("squared"), "td_loss")?,
        })
    }
}

/// Hidden widths: 1 to 16 integers in 1..=65536.
pub(crate) fn hidden(obj: &Bound<'_, PyAny>) -> PyResult<Vec<usize>> {
    let bad = |why: String| {
        config_err(
            "hidden",
            format!("hidden = {why}: give 1 to 16 widths, each in 1..=65536 (paper: [256, 256])"),
        )
    };
    let items: Vec<Bound<'_, PyAny>> = obj
        .try_iter()
        .map_err(|_| bad(obj.repr().map_or("?".into(), |r| r.to_string())))?
        .collect::<PyResult<_>>()?;
    if items.is_empty() || items.len() > 16 {
        return Err(bad(format!("{} widths", items.len())));
    }
    items
        .iter()
        .map(|w| {
            int_in(w, "hidden", 1, 65_536)
                .map(|w| w as usize)
                .map_err(|_| bad(obj.repr().map_or("?".into(), |r| r.to_string())))
        })
        .collect()
}

/// The minibatch against the rows of the smallest split it draws from (a batch larger than
/// the data is refused, not cut).
pub(crate) fn check_batch(batch: u64, tasks: &[TaskData]) -> PyResult<()> {
    let rows = tasks
        .iter()
        .map(|t| t.support.len().min(t.query.len()))
        .min()
        .unwrap_or(0);
    if batch == 0 || batch > rows as u64 {
        return Err(config_err(
            "batch_size",
            format!(
                "batch_size = {batch}: allowed 1..={rows} (the smallest support or query split of the tasks)"
            ),
        ));
    }
    Ok(())
}

/// Refuses a learner that would not fit in memory, naming the arguments that size it.
pub(crate) fn check_memory(
    what: &str,
    args: &str,
    learner: &LearnerConfig,
    extra_copies: usize,
) -> PyResult<()> {
    mcqr_exp::memory::check_learner_memory(
        what,
        args,
        &mcqr_exp::memory::LearnerSize {
            net: &learner.net,
            agents: learner.agents,
            batch: learner.batch_size,
            extra_copies,
            learners: 1,
            shared_copies: 0,
        },
    )
    .map_err(|e| config_err("hidden", format!("{e:#}")))
}

/// Refuses an argument that was given but has no effect with the others (as `mcqr-cli`
/// refuses such a flag): `needs` says when it applies.
pub(crate) fn no_effect(given: bool, applies: bool, field: &str, needs: &str) -> PyResult<()> {
    if given && !applies {
        return Err(config_err(
            field,
            format!("{field}: has no effect here; it applies with {needs} only (leave it out)"),
        ));
    }
    Ok(())
}

/// Whether `algo` has a TD loss of its own (DQN, CQL; CQR's is the quantile loss).
pub(crate) fn has_td_loss(algo: Algorithm) -> bool {
    !algo.base().loss_kind().is_distributional()
}
