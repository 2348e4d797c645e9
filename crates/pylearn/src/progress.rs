//! Progress of a run as `mcqr-cli` shows it (an indicatif bar on stderr with the latest
//! losses), a per-epoch Python callback, and the per-epoch loss parts returned to Python.

use std::ops::ControlFlow;

use cqr_learn::LossValues;
use cqr_learn::maml::{EpochMetrics, RunHooks};
use indicatif::{ProgressBar, ProgressStyle};
use pyo3::prelude::*;
use pyo3::types::{PyBool, PyDict};

/// One epoch's record, as returned to Python.
#[derive(Debug, Clone)]
pub(crate) struct EpochRecord {
    /// Epoch number, from 1.
    pub epoch: usize,
    /// Training loss parts: the mean over the epoch's minibatches (plain learners and
    /// fine-tunes), or the mean support loss at θ over the sampled tasks (meta).
    pub train: LossValues,
    /// Held-out loss parts (the pooled query splits; meta: the query loss at θ′), if any.
    pub query: Option<LossValues>,
    /// Pre-clip global gradient norm per clipping group (mean over the epoch's steps).
    pub grad_norm: Vec<f32>,
    /// Optimiser steps so far.
    pub steps: u64,
    /// Meta-training: the sampled task indices.
    pub tasks: Vec<usize>,
}

impl From<&EpochMetrics> for EpochRecord {
    fn from(m: &EpochMetrics) -> Self {
        Self {
            epoch: m.epoch,
            train: m.support,
            query: Some(m.query),
            grad_norm: m.grad_norm.clone(),
            steps: m.steps,
            tasks: m.tasks.clone(),
        }
    }
}

impl EpochRecord {
    /// The dict: `epoch`, `loss`, `td`, `conservative` (the training loss and its parts;
    /// `td` is the quantile term for the distributional algorithms), `query_loss`,
    /// `query_td`, `query_conservative` (absent for a fine-tune), `grad_norm`, `steps` and
    /// `tasks`.
    pub fn to_dict<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let d = PyDict::new(py);
        d.set_item("epoch", self.epoch)?;
        d.set_item("loss", self.train.total)?;
        d.set_item("td", self.train.td)?;
        d.set_item("conservative", self.train.conservative)?;
        if let Some(q) = &self.query {
            d.set_item("query_loss", q.total)?;
            d.set_item("query_td", q.td)?;
            d.set_item("query_conservative", q.conservative)?;
        }
        d.set_item("grad_norm", self.grad_norm.clone())?;
        d.set_item("steps", self.steps)?;
        d.set_item("tasks", self.tasks.clone())?;
        Ok(d)
    }
}

/// The bar, the callback and the records of a run.
pub(crate) struct Progress {
    bar: Option<ProgressBar>,
    label: &'static str,
    callback: Option<Py<PyAny>>,
    /// The records so far.
    pub records: Vec<EpochRecord>,
    /// An exception raised by the callback, or a KeyboardInterrupt: the run stopped there.
    pub error: Option<PyErr>,
}

impl Progress {
    /// A bar (none unless `show`) labelled `label`, and the optional `callback`.
    pub fn new(show: bool, label: &'static str, callback: Option<Py<PyAny>>) -> Self {
        Self {
            bar: show.then(ProgressBar::hidden),
            label,
            callback,
            records: Vec::new(),
            error: None,
        }
    }

    /// Shows the bar: `done` of `total` epochs.
    pub fn start(&mut self, done: usize, total: usize) {
        if let Some(bar) = &mut self.bar {
            *bar = ProgressBar::new(total as u64);
            bar.set_style(
                ProgressStyle::with_template(
                    "{prefix} [{elapsed_precise}] {bar:30} {pos}/{len} epochs  eta {eta}  {msg}",
                )
                .expect("a valid template"),
            );
            bar.set_prefix(self.label);
            bar.set_position(done as u64);
        }
    }

    /// Records an epoch, moves the bar and calls the callback; `Break` when the callback
    /// returned `False`, raised, or the user interrupted (the error is kept in `error`).
    pub fn epoch(&mut self, r: EpochRecord) -> ControlFlow<()> {
        if let Some(bar) = &self.bar {
            bar.set_position(r.epoch as u64);
            bar.set_message(match &r.query {
                Some(q) => format!("support {:.4}  query {:.4}", r.train.total, q.total),
                None => format!("loss {:.4}", r.train.total),
            });
        }
        let callback = self.callback.as_ref();
        let outcome = Python::attach(|py| -> PyResult<bool> {
            let mut go_on = true;
            if let Some(cb) = callback {
                let ret = cb.call1(py, (r.to_dict(py)?,))?;
                // `False` (exactly) stops the run there; None or anything else goes on.
                go_on =
                    !ret.bind(py).is_exact_instance_of::<PyBool>() || ret.extract::<bool>(py)?;
            }
            py.check_signals()?;
            Ok(go_on)
        });
        self.records.push(r);
        match outcome {
            Ok(true) => ControlFlow::Continue(()),
            Ok(false) => ControlFlow::Break(()),
            Err(e) => {
                self.error = Some(e);
                ControlFlow::Break(())
            }
        }
    }

    /// Ends the bar.
    pub fn finish(&mut self) {
        if let Some(bar) = self.bar.take() {
            bar.finish();
        }
    }

    /// The records as a list of dicts.
    pub fn history<'py>(
        py: Python<'py>,
        records: &[EpochRecord],
    ) -> PyResult<Vec<Bound<'py, PyDict>>> {
        records.iter().map(|r| r.to_dict(py)).collect()
    }
}

impl RunHooks for Progress {
    fn on_start(&mut self, done: usize, total: usize) {
        self.start(done, total);
    }

    fn on_epoch(&mut self, m: &EpochMetrics) -> ControlFlow<()> {
        self.epoch(EpochRecord::from(m))
    }
}
