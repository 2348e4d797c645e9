//! `fit` (the six plain algorithms, pooled over the train tasks: `mcqr-cli train`) and
//! `meta_fit` (MAML, Algorithm 1: `mcqr-cli meta-train`), through the same library calls
//! (`cqr_learn::train`, `cqr_learn::meta_train`) and so the same bits.

use std::path::{Path, PathBuf};

use cqr_learn::maml::{
    DIVERGED_ADAPTED, DIVERGED_META_GRADIENT, MetaBudget, MetaConfig, MetaGradMode, OuterLoss,
    RunOptions, RunSummary, TaskData, TrainConfig,
};
use cqr_learn::{Algorithm, Checkpoint, meta_train, train};
use mcqr_exp::no_effect::Command;
use mcqr_exp::setting::Setting;
use pyo3::prelude::*;

use crate::data::{Data, resolve};
use crate::errors::{RunError, diverged, learn_err, new_err};
use crate::model::{PyModel, from_checkpoint};
use crate::options::{
    self, Call, MAX_EPOCHS, algorithm, callback as callback_of, check_batch, check_memory,
    conservative, hidden, int_in, loss_settings, name, no_effect, number, seed,
};
use crate::progress::Progress;

/// Library config fields whose keyword argument has another name in `fit`.
const FIT_RENAMES: [(&str, &str); 1] = [("algorithm", "algo")];
/// … and in `meta_fit` (whose data argument is `tasks`).
const META_RENAMES: [(&str, &str); 4] = [
    ("data", "tasks"),
    ("lr", "meta_lr"),
    ("query_batch_size", "batch_size"),
    ("algorithm", "algo"),
];

/// Where a run writes: `out`, or a temporary directory removed once the model is read.
struct RunDir {
    path: PathBuf,
    _temp: Option<tempfile::TempDir>,
    kept: bool,
}

impl RunDir {
    fn new(out: Option<PathBuf>) -> PyResult<Self> {
        match out {
            Some(path) => Ok(Self {
                path,
                _temp: None,
                kept: true,
            }),
            None => {
                let t = tempfile::Builder::new()
                    .prefix("mcqr-learn-")
                    .tempdir()
                    .map_err(|e| {
                        new_err::<RunError>(
                            format!("out = None: a temporary run directory cannot be made: {e}"),
                            Some("out"),
                            None,
                        )
                    })?;
                Ok(Self {
                    path: t.path().join("run"),
                    _temp: Some(t),
                    kept: false,
                })
            }
        }
    }
}

/// What a run's errors are said with: its name, the learning-rate argument to lower when
/// it diverges (by what diverged), the CQL term's weight where the loss has one, and the
/// library field → argument renames.
struct Said<'a> {
    run: &'static str,
    lr_of: &'a dyn Fn(&str) -> (&'static str, f64),
    cql_weight: Option<(&'static str, f64)>,
    renames: &'a [(&'a str, &'a str)],
}

/// Runs `run` without the GIL, then reads the model from the run directory's `last.ckpt`.
fn finish_run(
    py: Python<'_>,
    dir: RunDir,
    mut progress: Progress,
    said: Said<'_>,
    run: impl FnOnce(&mut Progress) -> cqr_learn::Result<RunSummary> + Send,
) -> PyResult<PyModel> {
    let result = py.detach(move || {
        let r = run(&mut progress);
        progress.finish();
        (r, progress)
    });
    let (result, progress) = result;
    if let Some(e) = progress.error {
        return Err(e);
    }
    result.map_err(|e| match e {
        cqr_learn::Error::Diverged { epoch, what } => {
            diverged(said.run, epoch, &what, (said.lr_of)(&what), said.cql_weight)
        }
        e => learn_err(e, said.renames),
    })?;
    let file = dir.path.join("last.ckpt");
    let ck = py
        .detach(|| Checkpoint::load(&file))
        .map_err(|e| learn_err(e, &[]))?;
    let mut model = from_checkpoint(ck, &file)?;
    model.history = progress.records;
    model.run_dir = dir.kept.then(|| dir.path.clone());
    Ok(model)
}

/// The run options: the directory, resuming, and the data's identity (a collection's, as
/// `mcqr-cli` records it, so that both runs' `config.json` agree).
fn run_options(dir: &Path, resume: bool, data: &Data) -> RunOptions {
    let opts = RunOptions::new(dir).resuming(resume);
    match &data.id {
        Some(id) => opts.with_data(id.clone()),
        None => opts,
    }
}

/// Trains one of the six plain algorithms on the pooled support splits of `data` (the
/// query splits held out to pick `best.ckpt`), as `mcqr-cli train` does.
#[pyfunction]
#[pyo3(signature = (data, algo="ctde-cqr", epochs=None, *, lr=None, batch_size=None, seed=None, hidden=None, convention="paper", cql_weight=None, td_loss=None, num_actions=None, out=None, resume=false, progress=true, callback=None, alpha=None))]
#[allow(clippy::too_many_arguments)]
pub(crate) fn fit(
    py: Python<'_>,
    data: &Bound<'_, PyAny>,
    algo: &str,
    epochs: Option<&Bound<'_, PyAny>>,
    lr: Option<&Bound<'_, PyAny>>,
    batch_size: Option<&Bound<'_, PyAny>>,
    seed: Option<&Bound<'_, PyAny>>,
    hidden: Option<&Bound<'_, PyAny>>,
    convention: &str,
    cql_weight: Option<&Bound<'_, PyAny>>,
    td_loss: Option<&str>,
    num_actions: Option<&Bound<'_, PyAny>>,
    out: Option<PathBuf>,
    resume: bool,
    progress: bool,
    callback: Option<Py<PyAny>>,
    alpha: Option<&Bound<'_, PyAny>>,
) -> PyResult<PyModel> {
    crate::errors::kernel()?;
    let (cql_weight, weight_name) = options::cql_weight_arg(cql_weight, alpha)?;
    let algo = algorithm(algo, false)?;
    let callback = callback_of(py, callback)?;
    let given = [
        (cql_weight.is_some(), Setting::CqlWeight),
        (td_loss.is_some(), Setting::TdLoss),
    ];
    let given = given
        .into_iter()
        .filter_map(|(g, s)| g.then_some(s))
        .collect();
    no_effect(
        Command::Train,
        &Call {
            given,
            algo,
            mode: None,
        },
        weight_name,
    )?;
    let epochs = epochs.map_or(Ok(100), |e| int_in(e, "epochs", 1, MAX_EPOCHS))? as usize;
    let a = Args::read(py, ("lr", lr), batch_size, seed, hidden, cql_weight)?;
    let loss = loss_settings(convention, (&a.cql_weight, weight_name), td_loss)?;
    let cql_weight = conservative(algo).then_some((weight_name, loss.cql_weight));
    let renames = options::with_weight_name(&FIT_RENAMES, weight_name);
    let num_actions = options::num_actions(num_actions)?;
    let data = resolve(py, data, "data", num_actions)?;
    check_batch(a.batch_size, &data.tasks)?;
    let s = data.shape;
    let mut cfg = TrainConfig::paper(algo, s.agents, s.obs_dim, s.num_actions, epochs);
    cfg.learner.optim.lr = a.lr;
    cfg.learner.batch_size = a.batch_size as usize;
    cfg.learner.net.hidden = a.hidden;
    cfg.learner.seed = a.seed;
    cfg.learner.loss.set_settings(loss);
    cfg.validate().map_err(|e| learn_err(e, &renames))?;
    check_memory("fit", "hidden/batch_size", &cfg.learner, 0)?;
    let dir = RunDir::new(out)?;
    let opts = run_options(&dir.path, resume, &data);
    let lr = a.lr;
    let lr_of = move |_: &str| ("lr", lr);
    let tasks: Vec<TaskData> = data.tasks;
    finish_run(
        py,
        dir,
        Progress::new(progress, "train", callback),
        Said {
            run: "training",
            lr_of: &lr_of,
            cql_weight,
            renames: &renames,
        },
        |p| train(&cfg, &tasks, &opts, p),
    )
}

/// `meta_fit`'s `mode`, `budget` and `outer_loss` by name, and the settings that would have
/// no effect given them and `algo` refused (`given`: whether `fd_eps` and `td_loss` were).
fn meta_modes(
    (mode, budget, outer_loss): (&str, &str, &str),
    algo: Algorithm,
    (fd_eps, td_loss): (bool, bool),
) -> PyResult<(MetaGradMode, MetaBudget, OuterLoss)> {
    let mode: MetaGradMode = name(mode, "mode")?;
    let budget: MetaBudget = name(budget, "budget")?;
    let outer_loss: OuterLoss = name(outer_loss, "outer_loss")?;
    let given = [(fd_eps, Setting::FdEps), (td_loss, Setting::TdLoss)];
    let given = given
        .into_iter()
        .filter_map(|(g, s)| g.then_some(s))
        .collect();
    let call = Call {
        given,
        algo,
        mode: Some(mode),
    };
    no_effect(Command::MetaTrain, &call, "cql_weight")?;
    Ok((mode, budget, outer_loss))
}

/// The numeric keyword arguments `fit` and `meta_fit` share, with the paper's defaults.
struct Args<'py> {
    lr: f64,
    batch_size: u64,
    seed: u64,
    hidden: Vec<usize>,
    cql_weight: Bound<'py, PyAny>,
}

impl<'py> Args<'py> {
    fn read(
        py: Python<'py>,
        lr: (&str, Option<&Bound<'py, PyAny>>),
        batch_size: Option<&Bound<'py, PyAny>>,
        seed_arg: Option<&Bound<'py, PyAny>>,
        hidden_arg: Option<&Bound<'py, PyAny>>,
        cql_weight: Option<&Bound<'py, PyAny>>,
    ) -> PyResult<Self> {
        Ok(Self {
            lr: lr.1.map_or(Ok(1e-4), |x| number(x, lr.0))?,
            batch_size: batch_size
                .map_or(Ok(64u64), |b| int_in(b, "batch_size", 1, u32::MAX as u64))?,
            seed: seed_arg.map_or(Ok(0u64), seed)?,
            hidden: hidden_arg.map_or(Ok(vec![256, 256]), hidden)?,
            cql_weight: cql_weight
                .cloned()
                .unwrap_or_else(|| 1.0f64.into_pyobject(py).expect("a float").into_any()),
        })
    }
}

/// Meta-trains θ with MAML (Algorithm 1, design §4.1) on the train tasks `tasks`, as
/// `mcqr-cli meta-train` does, with every option of its flags.
#[pyfunction]
#[pyo3(signature = (tasks, algo="m-ctde-cqr", epochs=None, *, mode="fd-hvp", budget="whole-set", outer_loss="adapted", tasks_per_epoch=None, inner_steps=None, inner_lr=None, meta_lr=None, batch_size=None, fd_eps=None, seed=None, hidden=None, convention="paper", cql_weight=None, td_loss=None, num_actions=None, out=None, resume=false, progress=true, callback=None, alpha=None))]
#[allow(clippy::too_many_arguments)]
pub(crate) fn meta_fit(
    py: Python<'_>,
    tasks: &Bound<'_, PyAny>,
    algo: &str,
    epochs: Option<&Bound<'_, PyAny>>,
    mode: &str,
    budget: &str,
    outer_loss: &str,
    tasks_per_epoch: Option<&Bound<'_, PyAny>>,
    inner_steps: Option<&Bound<'_, PyAny>>,
    inner_lr: Option<&Bound<'_, PyAny>>,
    meta_lr: Option<&Bound<'_, PyAny>>,
    batch_size: Option<&Bound<'_, PyAny>>,
    fd_eps: Option<&Bound<'_, PyAny>>,
    seed: Option<&Bound<'_, PyAny>>,
    hidden: Option<&Bound<'_, PyAny>>,
    convention: &str,
    cql_weight: Option<&Bound<'_, PyAny>>,
    td_loss: Option<&str>,
    num_actions: Option<&Bound<'_, PyAny>>,
    out: Option<PathBuf>,
    resume: bool,
    progress: bool,
    callback: Option<Py<PyAny>>,
    alpha: Option<&Bound<'_, PyAny>>,
) -> PyResult<PyModel> {
    crate::errors::kernel()?;
    let (cql_weight, weight_name) = options::cql_weight_arg(cql_weight, alpha)?;
    let algo = algorithm(algo, true)?;
    let callback = callback_of(py, callback)?;
    let epochs = epochs.map_or(Ok(100), |e| int_in(e, "epochs", 1, MAX_EPOCHS))? as usize;
    let given = (fd_eps.is_some(), td_loss.is_some());
    let (mode, budget, outer_loss) = meta_modes((mode, budget, outer_loss), algo, given)?;
    let a = Args::read(
        py,
        ("meta_lr", meta_lr),
        batch_size,
        seed,
        hidden,
        cql_weight,
    )?;
    let loss = loss_settings(convention, (&a.cql_weight, weight_name), td_loss)?;
    let cql_weight = conservative(algo).then_some((weight_name, loss.cql_weight));
    let renames = options::with_weight_name(&META_RENAMES, weight_name);
    let tasks_per_epoch = options::count_or(tasks_per_epoch, "tasks_per_epoch", 5)?;
    let inner_steps = options::count_or(inner_steps, "inner_steps", 1)?;
    let inner_lr = inner_lr.map_or(Ok(1e-3), |x| number(x, "inner_lr"))?;
    let fd_eps = fd_eps.map_or(Ok(1e-3), |x| number(x, "fd_eps"))?;
    let num_actions = options::num_actions(num_actions)?;
    let data = resolve(py, tasks, "tasks", num_actions)?;
    let s = data.shape;
    let mut cfg = MetaConfig::paper(algo, s.agents, s.obs_dim, s.num_actions);
    cfg.mode = mode;
    cfg.budget = budget;
    cfg.outer_loss = outer_loss;
    cfg.learner.loss.set_settings(loss);
    cfg.epochs = epochs;
    cfg.tasks_per_epoch = tasks_per_epoch;
    cfg.inner_steps = inner_steps;
    cfg.inner_lr = inner_lr;
    cfg.learner.optim.lr = a.lr;
    cfg.learner.batch_size = a.batch_size as usize;
    cfg.query_batch_size = a.batch_size as usize;
    cfg.fd_eps = fd_eps;
    cfg.learner.net.hidden = a.hidden;
    cfg.learner.seed = a.seed;
    cfg.validate().map_err(|e| learn_err(e, &renames))?;
    check_batch(a.batch_size, &data.tasks)?;
    // θ′ after each inner step, and the finite-difference probes.
    check_memory(
        "meta_fit",
        "hidden/batch_size/inner_steps",
        &cfg.learner,
        cfg.inner_steps.saturating_add(4),
    )?;
    let dir = RunDir::new(out)?;
    let opts = run_options(&dir.path, resume, &data);
    let lr_of = move |found: &str| {
        if found == DIVERGED_ADAPTED || found == DIVERGED_META_GRADIENT {
            ("inner_lr", inner_lr)
        } else {
            ("meta_lr", a.lr)
        }
    };
    finish_run(
        py,
        dir,
        Progress::new(progress, "meta-train", callback),
        Said {
            run: "meta-training",
            lr_of: &lr_of,
            cql_weight,
            renames: &renames,
        },
        |p| meta_train(&cfg, &data.tasks, &opts, p),
    )
}
