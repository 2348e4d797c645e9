//! `finetune`: a model adapted to a new task's dataset (the meta-test's fine-tune, design
//! §4.2), with the options `mcqr-cli eval --init … --finetune-epochs` takes.

use cqr_learn::{Checkpoint, Learner, LearnerConfig};
use mcqr_exp::finetune::{FinetuneOptimiser, FinetuneRows, FinetuneTarget};
use mcqr_exp::meta_test::with_finetune_target;
use pyo3::prelude::*;

use crate::data::resolve;
use crate::errors::{CheckpointError, config_err, diverged, learn_err, new_err};
use crate::model::PyModel;
use crate::options::{self, MAX_EPOCHS, check_batch, int_in, loss_settings, name, number};
use crate::progress::{EpochRecord, Progress};

/// Fine-tunes `model` on one task's data for `epochs` epochs and returns the fine-tuned
/// model (`model` is left as it was). The learner is the paper's offline learner of the
/// model's algorithm, starting from its networks, with the loss and optimiser settings
/// given; its rows are the task's support then query rows (`rows="support-query"`) or
/// its support rows only (`rows="support"`).
#[pyfunction]
#[pyo3(signature = (model, data, epochs=None, *, seed=None, lr=None, batch_size=None, convention="paper", cql_weight=None, td_loss=None, optimiser="one", target="copy", rows="support-query", num_actions=None, progress=true, callback=None, alpha=None))]
#[allow(clippy::too_many_arguments)]
pub(crate) fn finetune(
    py: Python<'_>,
    model: &PyModel,
    data: &Bound<'_, PyAny>,
    epochs: Option<&Bound<'_, PyAny>>,
    seed: Option<&Bound<'_, PyAny>>,
    lr: Option<&Bound<'_, PyAny>>,
    batch_size: Option<&Bound<'_, PyAny>>,
    convention: &str,
    cql_weight: Option<&Bound<'_, PyAny>>,
    td_loss: Option<&str>,
    optimiser: &str,
    target: &str,
    rows: &str,
    num_actions: Option<&Bound<'_, PyAny>>,
    progress: bool,
    callback: Option<Py<PyAny>>,
    alpha: Option<&Bound<'_, PyAny>>,
) -> PyResult<PyModel> {
    crate::errors::kernel()?;
    let callback = crate::options::callback(py, callback)?;
    let epochs = epochs.map_or(Ok(20), |e| int_in(e, "epochs", 0, MAX_EPOCHS))? as usize;
    let seed = seed.map_or(Ok(0u64), crate::options::seed)?;
    let lr = lr.map_or(Ok(1e-4), |x| number(x, "lr"))?;
    let batch_size =
        batch_size.map_or(Ok(64u64), |b| int_in(b, "batch_size", 1, u32::MAX as u64))?;
    let (weight, weight_name) = crate::options::cql_weight_arg(cql_weight, alpha)?;
    let renames = crate::options::with_weight_name(&[], weight_name);
    let one = 1.0f64.into_pyobject(py)?.into_any();
    let loss = loss_settings(convention, (weight.unwrap_or(&one), weight_name), td_loss)?;
    let optimiser: FinetuneOptimiser = name(optimiser, "optimiser")?;
    let target: FinetuneTarget = name(target, "target")?;
    let rows: FinetuneRows = name(rows, "rows")?;
    let (task_name, rows_data) = task_rows(py, model, data, num_actions, rows, batch_size)?;
    let want = model.shape();
    let algo = model.algorithm();
    let ck = &model.checkpoint;
    let mut lcfg = LearnerConfig::paper(algo, want.agents, want.obs_dim, want.num_actions);
    lcfg.seed = seed;
    let cql_weight = loss.cql_weight;
    lcfg.loss.set_settings(loss);
    lcfg.adam_scope = optimiser.scope(algo);
    lcfg.optim.lr = lr;
    lcfg.batch_size = batch_size as usize;
    lcfg.net = ck.header.net.clone();
    lcfg.validate().map_err(|e| learn_err(e, &renames))?;
    let mut p = Progress::new(progress, "finetune", callback);
    let result = py.detach(|| -> cqr_learn::Result<(Learner, Progress)> {
        let nets = ck.online_nets(&cqr_learn::train_device())?;
        let learner = Learner::with_nets(lcfg, nets)?;
        let mut learner = with_finetune_target(learner, target, Some(ck), seed)
            .map_err(|e| cqr_learn::Error::config("target", target, format!("{e:#}")))?;
        p.start(0, epochs);
        for _ in 0..epochs {
            let st = learner.train_epoch(&rows_data)?;
            let r = EpochRecord {
                epoch: learner.epochs(),
                train: st.loss,
                query: None,
                grad_norm: learner.last_epoch_grad_norm().to_vec(),
                steps: learner.steps(),
                tasks: Vec::new(),
            };
            if p.epoch(r).is_break() {
                break;
            }
        }
        p.finish();
        Ok((learner, p))
    });
    let (learner, p) = result.map_err(|e| match e {
        cqr_learn::Error::Diverged { epoch, what } => diverged(
            "fine-tuning",
            epoch,
            &what,
            ("lr", lr),
            crate::options::conservative(algo).then_some((weight_name, cql_weight)),
        ),
        e => learn_err(e, &renames),
    })?;
    if let Some(e) = p.error {
        return Err(e);
    }
    let extra = serde_json::json!({
        "finetune": {
            "epochs": learner.epochs(),
            "seed": seed,
            "task": task_name,
            "from": ck.header.extra,
        }
    });
    let ck = Checkpoint::from_nets(learner.online(), None, Some(algo), extra)
        .map_err(|e| learn_err(e, &[]))?;
    let mut m = PyModel::of(ck);
    m.history = p.records;
    Ok(m)
}

/// The one task's rows `finetune` trains on (`rows`: support, or support then query) and
/// its name: `data` must be one task of the model's shape, with at least a batch of rows.
fn task_rows(
    py: Python<'_>,
    model: &PyModel,
    data: &Bound<'_, PyAny>,
    num_actions: Option<&Bound<'_, PyAny>>,
    rows: FinetuneRows,
    batch_size: u64,
) -> PyResult<(String, uav_env::Transitions)> {
    let num_actions = options::num_actions(num_actions)?;
    // Arrays need not state their number of actions: the model's is the one that fits.
    let num_actions = num_actions.or(Some(model.shape().num_actions));
    let d = resolve(py, data, "data", num_actions)?;
    if d.tasks.len() != 1 {
        return Err(config_err(
            "data",
            format!(
                "data: {} tasks; finetune takes one task's dataset (a file, a dict or arrays)",
                d.tasks.len()
            ),
        ));
    }
    let want = model.shape();
    if d.shape != want {
        return Err(new_err::<CheckpointError>(
            format!(
                "data have {}, but the model's networks take {want}: fine-tune on data of the shape it was trained on",
                d.shape
            ),
            Some("data"),
            None,
        ));
    }
    check_batch(batch_size, &d.tasks)?;
    let task = d.tasks.into_iter().next().expect("one task");
    let mut rows_data = task.support;
    if rows == FinetuneRows::SupportQuery {
        rows_data
            .extend_from(&task.query)
            .map_err(|e| crate::errors::data_err("data", e.to_string(), None))?;
    }
    Ok((task.name, rows_data))
}
