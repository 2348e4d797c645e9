//! The experiment's statistics for Python: CVaR_β of episode returns (`uav_env::metrics::cvar`,
//! the project's one definition) and the crossed tasks × seeds interval of one algorithm's
//! values and of paired differences (`mcqr_exp::stats`, the rule `mcqr-cli report` applies).
//!
//! Cells are `(task_index, seed, value)` triples; non-finite values and cells outside the
//! largest complete rectangle of tasks × seeds are left out and counted (`Summary.dropped`),
//! as in a report.

use mcqr_exp::stats::{Rule, Summary, Unit, paired};
use pyo3::prelude::*;

use crate::errors::config_err;
use crate::options::{int_in, number};

/// Mean and 95% interval of μ under the crossed rule (`mcqr_exp::stats::Summary`).
#[pyclass(name = "Summary", module = "mcqr_learn", frozen)]
pub struct PySummary {
    inner: Summary,
}

#[pymethods]
impl PySummary {
    /// The mean x̄ of the complete rectangle of cells (NaN when empty).
    #[getter]
    fn mean(&self) -> f64 {
        self.inner.mean
    }

    /// Half-width of the 95% interval (NaN without an interval: one cell, or none).
    #[getter]
    fn ci95(&self) -> f64 {
        self.inner.ci95
    }

    /// The interval's lower end, x̄ − ci95.
    #[getter]
    fn lo(&self) -> f64 {
        self.inner.lo()
    }

    /// The interval's upper end, x̄ + ci95.
    #[getter]
    fn hi(&self) -> f64 {
        self.inner.hi()
    }

    /// The two-sided p-value of μ = 0 the interval implies (NaN without an interval).
    #[getter]
    fn p_value(&self) -> f64 {
        self.inner.p_value()
    }

    /// The effective degrees of freedom ν (t_ν·√V = ci95).
    #[getter]
    fn df(&self) -> f64 {
        self.inner.df
    }

    /// Tasks T in the complete rectangle.
    #[getter]
    fn tasks(&self) -> usize {
        self.inner.tasks
    }

    /// Seeds S in the complete rectangle.
    #[getter]
    fn seeds(&self) -> usize {
        self.inner.seeds
    }

    /// Cells used, T·S.
    #[getter]
    fn n(&self) -> usize {
        self.inner.n
    }

    /// Cells given but left out (non-finite, repeated, or outside the complete rectangle).
    #[getter]
    fn dropped(&self) -> usize {
        self.inner.dropped
    }

    /// The interval's rule: `banerjee` (the default), `satterthwaite` or `quadrature`.
    #[getter]
    fn rule(&self) -> &'static str {
        self.inner.rule.name()
    }

    /// Which interval the cells allowed, in words (e.g. `crossed tasks × seeds`, or the
    /// one-way interval of one seed).
    #[getter]
    fn design(&self) -> &'static str {
        self.inner.design.words()
    }

    /// What the interval rests on: `4 tasks × 3 seeds, ν = 2.8, seeds dominate`.
    fn basis(&self) -> String {
        self.inner.basis()
    }

    /// `mean ± ci95` with `digits` decimals, 0 to 17 (only the mean without an interval).
    #[pyo3(signature = (digits = None))]
    fn format(&self, digits: Option<&Bound<'_, PyAny>>) -> PyResult<String> {
        // 3 by default; at most 17: an f64 holds 17 significant digits.
        let digits = digits.map_or(Ok(3), |d| int_in(d, "digits", 0, 17))? as usize;
        Ok(self.inner.fmt(digits))
    }

    fn __repr__(&self) -> String {
        format!(
            "Summary({}, p = {:.3}, {}, rule {})",
            self.inner.fmt(4),
            self.inner.p_value(),
            self.inner.basis(),
            self.inner.rule.name()
        )
    }
}

fn rule_of(rule: &str) -> PyResult<Rule> {
    Rule::from_name(rule).ok_or_else(|| {
        let names: Vec<&str> = Rule::ALL.iter().map(|r| r.name()).collect();
        config_err(
            "interval",
            format!("interval = {rule:?}: allowed {}", names.join(", ")),
        )
    })
}

fn units(cells: Vec<(usize, usize, f64)>) -> Vec<(Unit, f64)> {
    cells.into_iter().map(|(t, s, x)| ((t, s), x)).collect()
}

/// The crossed interval of one algorithm's values over its (task_index, seed) cells.
#[pyfunction]
#[pyo3(signature = (cells, *, interval = "banerjee"))]
pub(crate) fn summarize(cells: Vec<(usize, usize, f64)>, interval: &str) -> PyResult<PySummary> {
    let rule = rule_of(interval)?;
    let cells = units(cells);
    Ok(PySummary {
        inner: Summary::of_units(&cells, rule),
    })
}

/// The crossed interval of the paired differences a − b over the (task_index, seed) cells
/// both have (`mcqr_exp::stats::paired`, as `mcqr-cli report` compares algorithms).
#[pyfunction]
#[pyo3(signature = (a, b, *, interval = "banerjee"))]
pub(crate) fn paired_difference(
    a: Vec<(usize, usize, f64)>,
    b: Vec<(usize, usize, f64)>,
    interval: &str,
) -> PyResult<PySummary> {
    let rule = rule_of(interval)?;
    let (a, b) = (units(a), units(b));
    Ok(PySummary {
        inner: paired(&a, &b, rule),
    })
}

/// CVaR_α of episode returns: the mean of the worst ⌈α·n⌉ of the n returns, α =
/// `cvar_level` (design §2; `uav_env::metrics::cvar`); `beta` is its old name.
#[pyfunction]
#[pyo3(signature = (returns, cvar_level = None, *, beta = None))]
pub(crate) fn cvar(
    returns: Vec<f64>,
    cvar_level: Option<&Bound<'_, PyAny>>,
    beta: Option<&Bound<'_, PyAny>>,
) -> PyResult<f64> {
    let (level, name) = match (cvar_level, beta) {
        (Some(_), Some(_)) => {
            return Err(config_err(
                "beta",
                "beta is the old name of cvar_level: give cvar_level alone",
            ));
        }
        (None, Some(b)) => (Some(b), "beta"),
        (l, None) => (l, "cvar_level"),
    };
    // α = 0.15 by default (the paper's level).
    let beta = level.map_or(Ok(0.15), |b| number(b, name))?;
    if returns.iter().any(|r| !r.is_finite()) {
        return Err(config_err(
            "returns",
            "returns hold a non-finite value: allowed finite numbers",
        ));
    }
    uav_env::cvar(&returns, beta).map_err(|e| match e {
        uav_env::Error::Shape(_) => config_err(
            "returns",
            "returns is empty: allowed at least 1 episode return",
        ),
        _ => config_err(name, format!("{name} = {beta}: allowed a level in (0, 1]")),
    })
}
