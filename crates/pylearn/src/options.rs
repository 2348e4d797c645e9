//! Keyword arguments shared by `fit`, `meta_fit` and `finetune`, checked as `mcqr-cli`
//! checks its flags, each error naming the argument and the allowed values.

use cqr_learn::maml::{MetaGradMode, TaskData};
use cqr_learn::{Algorithm, LearnerConfig, LossConvention, LossSettings, TdLoss};
use mcqr_exp::no_effect::{Command, Given};
use mcqr_exp::setting::Setting;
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

/// The CQL term's weight as given: the keyword `cql_weight`, or `alpha`, its old name (not
/// both), with the name it was given by, which its errors name.
pub(crate) fn cql_weight_arg<'a, 'py>(
    cql_weight: Option<&'a Bound<'py, PyAny>>,
    alpha: Option<&'a Bound<'py, PyAny>>,
) -> PyResult<(Option<&'a Bound<'py, PyAny>>, &'static str)> {
    match (cql_weight, alpha) {
        (Some(_), Some(_)) => Err(config_err(
            "alpha",
            "alpha is the old name of cql_weight: give cql_weight alone",
        )),
        (None, Some(a)) => Ok((Some(a), "alpha")),
        (w, None) => Ok((w, "cql_weight")),
    }
}

/// `renames` (library field → argument) with the CQL weight's field named as it was given
/// (`weight_name`, from [`cql_weight_arg`]).
pub(crate) fn with_weight_name(
    renames: &[(&'static str, &'static str)],
    weight_name: &'static str,
) -> Vec<(&'static str, &'static str)> {
    let mut r = renames.to_vec();
    // the loss config names the weight by its file key
    r.push(("alpha", weight_name));
    r
}

/// The loss settings of the keyword arguments `convention` (`paper`, `dabney` or
/// `authors`), the CQL weight (`weight`, given as the argument `weight_name`) and `td_loss`
/// (`squared` or `huber`; None: squared), design §4.
pub(crate) fn loss_settings(
    convention: &str,
    (weight, weight_name): (&Bound<'_, PyAny>, &str),
    td_loss: Option<&str>,
) -> PyResult<LossSettings> {
    Ok(LossSettings {
        convention: name::<LossConvention>(convention, "convention")?,
        cql_weight: number(weight, weight_name)?,
        td_loss: name::<TdLoss>(td_loss.unwrap_or("squared"), "td_loss")?,
    })
}

/// The optional `num_actions` argument: an integer in 1..=2³²−1.
pub(crate) fn num_actions(n: Option<&Bound<'_, PyAny>>) -> PyResult<Option<usize>> {
    n.map(|n| int_in(n, "num_actions", 1, u32::MAX.into()).map(|n| n as usize))
        .transpose()
}

/// Hidden widths: 1 to 16 integers in 1..=65536 (mcqr-exp's shared check).
pub(crate) fn hidden(obj: &Bound<'_, PyAny>) -> PyResult<Vec<usize>> {
    let bad = || {
        let got = obj.repr().map_or("?".into(), |r| r.to_string());
        config_err(
            "hidden",
            format!("hidden = {got}: give 1 to 16 widths, each in 1..=65536 (paper: [256, 256])"),
        )
    };
    // One more than the most layers allowed is enough to refuse a longer list.
    let widths: Vec<usize> = obj
        .try_iter()
        .map_err(|_| bad())?
        .take(cqr_learn::qnet::MAX_LAYERS + 1)
        .map(|w| {
            int_in(&w?, "hidden", 0, u32::MAX.into())
                .map(|w| w as usize)
                .map_err(|_| bad())
        })
        .collect::<PyResult<_>>()?;
    mcqr_exp::learner_checks::check_hidden(&widths).map_err(refused)?;
    Ok(widths)
}

/// A learner setting refused by mcqr-exp's shared checks, said with its argument name.
fn refused(e: mcqr_exp::learner_checks::Refused) -> PyErr {
    config_err(e.field, format!("{} = {}", e.field, e.reason))
}

/// The minibatch against the rows of the smallest split it draws from (a batch larger than
/// the data is refused, not cut).
pub(crate) fn check_batch(batch: u64, tasks: &[TaskData]) -> PyResult<()> {
    let batch = usize::try_from(batch).unwrap_or(usize::MAX);
    mcqr_exp::learner_checks::check_batch(batch, tasks).map_err(refused)
}

/// Refuses a learner that would not fit in memory, naming the arguments that size it.
pub(crate) fn check_memory(
    what: &str,
    args: &str,
    learner: &LearnerConfig,
    extra_copies: usize,
) -> PyResult<()> {
    mcqr_exp::memory::check_one_learner(what, args, learner, extra_copies)
        .map_err(|e| config_err("hidden", format!("{e:#}")))
}

/// What a call was given, as the library's table of settings without effect reads it.
pub(crate) struct Call {
    /// The settings given (not left at their defaults).
    pub given: Vec<Setting>,
    /// The algorithm.
    pub algo: Algorithm,
    /// The meta-gradient mode (`meta_fit`).
    pub mode: Option<MetaGradMode>,
}

impl Given for Call {
    fn given(&self, s: Setting) -> bool {
        self.given.contains(&s)
    }

    fn raw(&self, s: Setting) -> Option<String> {
        match s {
            Setting::Algo => Some(self.algo.name().into()),
            Setting::Mode => self.mode.map(|m| m.name().into()),
            _ => None,
        }
    }
}

/// Refuses an argument that was given but has no effect with the others, by the table
/// `mcqr-cli` refuses such a flag by (`mcqr_exp::no_effect`); `weight_name` is the name the
/// call gave the CQL weight (`cql_weight`, or its old name `alpha`).
pub(crate) fn no_effect(command: Command, call: &Call, weight_name: &str) -> PyResult<()> {
    mcqr_exp::no_effect::check(command, call).map_err(|e| {
        let name = match e.setting {
            Setting::CqlWeight => weight_name,
            s => s.key(),
        };
        config_err(name, e.render(name, &|s: Setting| s.key().to_string()))
    })
}

/// Whether `algo`'s loss has a CQL term (weighted by `cql_weight`): CQL and CQR, not DQN.
pub(crate) fn conservative(algo: Algorithm) -> bool {
    algo.base().loss_kind() != cqr_learn::LossKind::Dqn
}

/// The optional per-epoch `callback`: refused before the run starts unless callable.
pub(crate) fn callback(py: Python<'_>, cb: Option<Py<PyAny>>) -> PyResult<Option<Py<PyAny>>> {
    match cb {
        Some(c) if c.bind(py).is_none() => Ok(None),
        Some(c) if !c.bind(py).is_callable() => {
            let got = c
                .bind(py)
                .repr()
                .map_or_else(|_| "?".into(), |r| r.to_string());
            Err(config_err(
                "callback",
                format!("callback = {got}: allowed None or a callable taking the epoch's record"),
            ))
        }
        c => Ok(c),
    }
}

/// An optional integer argument in `0..=2³²−1`, `default` when not given.
pub(crate) fn count_or(x: Option<&Bound<'_, PyAny>>, field: &str, default: u64) -> PyResult<usize> {
    x.map_or(Ok(default), |x| int_in(x, field, 0, u32::MAX as u64))
        .map(|v| v as usize)
}
