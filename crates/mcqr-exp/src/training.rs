//! One training run as a front end asks for it (`mcqr-cli train`, `mcqr-cli meta-train`): the
//! train tasks of a collection read through its verified manifest, the settings checked, the
//! learner's memory estimated, and the run written into its directory (see
//! [`cqr_learn::maml::run`]). Every refusal names its setting, which the front end says its
//! own way; a divergence names the learning rate to lower and its value.

use std::path::Path;

use anyhow::{Context, Result};
use cqr_learn::maml::{
    DIVERGED_ADAPTED, DIVERGED_META_GRADIENT, MetaConfig, RunHooks, RunOptions, RunSummary,
    TaskData, TrainConfig,
};
use cqr_learn::{LearnerConfig, meta_train, train};
use uav_env::DatasetShape;

use crate::learner_checks::{Refused, check_batch, check_hidden};
use crate::memory::check_one_learner;
use crate::meta_train::load_train;
use crate::refusal;
use crate::setting::{Setting, Voice};

/// Where a run reads and writes.
#[derive(Debug, Clone, Copy)]
pub struct RunPlace<'a> {
    /// The collection whose train tasks it trains on.
    pub data: &'a Path,
    /// Only its first `tasks` train tasks (all when `None`).
    pub tasks: Option<usize>,
    /// The run directory.
    pub out: &'a Path,
    /// Continue the interrupted run in `out`.
    pub resume: bool,
}

/// The settings of a run's errors, by the config fields that name them.
const RUN_SETTINGS: [(&str, Setting); 4] = [
    ("out", Setting::Out),
    ("resume", Setting::Resume),
    ("epochs", Setting::Epochs),
    ("tasks", Setting::Tasks),
];

/// The settings of every training run's learner errors.
const LEARNER_SETTINGS: [(&str, Setting); 4] = [
    ("batch_size", Setting::BatchSize),
    ("alpha", Setting::CqlWeight),
    ("hidden", Setting::Hidden),
    ("algorithm", Setting::Algo),
];

/// The further settings of a meta-training's errors (`lr` is the outer learning rate).
const META_SETTINGS: [(&str, Setting); 6] = [
    ("lr", Setting::MetaLr),
    ("inner_lr", Setting::InnerLr),
    ("inner_steps", Setting::InnerSteps),
    ("tasks_per_epoch", Setting::TasksPerEpoch),
    ("fd_eps", Setting::FdEps),
    ("query_batch_size", Setting::BatchSize),
];

/// The further setting of a plain training's errors.
const TRAIN_SETTINGS: [(&str, Setting); 1] = [("lr", Setting::Lr)];

/// `own` settings with those every training run has.
fn with_learner(own: &[(&'static str, Setting)]) -> Vec<(&'static str, Setting)> {
    own.iter().chain(&LEARNER_SETTINGS).copied().collect()
}

/// A learner setting refused by the shared checks, naming its setting.
fn refused(e: Refused) -> anyhow::Error {
    match Setting::ALL.iter().find(|s| s.key() == e.field) {
        Some(&s) => refusal!(s, format!(" {}", e.reason)).into(),
        None => anyhow::Error::new(e),
    }
}

/// A library error with the config field it names said as its setting (`settings` maps
/// field → setting).
fn named(e: cqr_learn::Error, settings: &[(&str, Setting)]) -> anyhow::Error {
    if let cqr_learn::Error::Config {
        field,
        value,
        allowed,
    } = &e
        && let Some(&(_, s)) = settings.iter().find(|(f, _)| f == field)
    {
        return refusal!(s, format!(" {value}: allowed {allowed}")).into();
    }
    anyhow::Error::new(e)
}

/// A failed run: a divergence names the learning rate to lower (`lr_of` picks it and its
/// value from what diverged); other errors name their settings.
fn run_error(
    e: cqr_learn::Error,
    what: &str,
    out: &Path,
    lr_of: &dyn Fn(&str) -> (&'static str, Setting, f64),
    settings: &[(&str, Setting)],
) -> anyhow::Error {
    match e {
        cqr_learn::Error::Diverged { epoch, what: found } => {
            let (words, setting, value) = lr_of(&found);
            refusal!(
                format!(
                    "{what} into {}: diverged in epoch {epoch} ({found} is not finite; status.json says `diverged`); lower {words} ",
                    out.display()
                ),
                setting,
                format!(" (now {value})")
            )
            .into()
        }
        e => {
            let all: Vec<(&str, Setting)> = settings.iter().chain(&RUN_SETTINGS).copied().collect();
            named(e, &all).context(format!("{what} into {}", out.display()))
        }
    }
}

/// The run options of `place`, recording the collection the run trains on (the SHA-256 of
/// its `tasks.json`) so that a resume on re-collected data is refused.
fn run_options(place: &RunPlace<'_>) -> Result<RunOptions> {
    let (_, sha) = uav_env::Collection::read_with_sha256(place.data)
        .map_err(|e| refusal!(Setting::Data, format!(" {}: {e}", place.data.display())))?;
    Ok(RunOptions::new(place.out)
        .resuming(place.resume)
        .with_data(format!("tasks.json sha256 {sha}")))
}

/// Refuses a run whose learner would not fit in memory, naming `sizers` (said by `say`).
fn check_memory(
    what: &str,
    sizers: &[Setting],
    learner: &LearnerConfig,
    extra_copies: usize,
    say: &dyn Voice,
) -> Result<()> {
    let names: Vec<String> = sizers.iter().map(|&s| say.setting(s)).collect();
    check_one_learner(what, &names.join("/"), learner, extra_copies)
}

/// What both runs start from: `hidden` checked, the train tasks of `place.data`, and the
/// config `config` builds for their shape.
fn prepared<C>(
    place: &RunPlace<'_>,
    hidden: &[usize],
    config: &dyn Fn(&DatasetShape) -> C,
) -> Result<(Vec<TaskData>, C)> {
    check_hidden(hidden).map_err(refused)?;
    let (tasks, shape) = load_train(place.data, place.tasks)?;
    let cfg = config(&shape);
    Ok((tasks, cfg))
}

/// Meta-trains on the train tasks of `place.data` with the config `config` builds for their
/// shape (networks of `hidden` widths), into `place.out`.
pub fn run_meta(
    place: &RunPlace<'_>,
    hidden: &[usize],
    config: &dyn Fn(&DatasetShape) -> MetaConfig,
    hooks: &mut dyn RunHooks,
    say: &dyn Voice,
) -> Result<RunSummary> {
    let (tasks, cfg) = prepared(place, hidden, config)?;
    cfg.validate()
        .map_err(|e| named(e, &with_learner(&META_SETTINGS)))
        .context("invalid meta-train settings")?;
    check_batch(cfg.learner.batch_size, &tasks).map_err(refused)?;
    // θ′ after each inner step, and the finite-difference probes.
    let sizers = [Setting::Hidden, Setting::BatchSize, Setting::InnerSteps];
    check_memory(
        "meta-train",
        &sizers,
        &cfg.learner,
        cfg.inner_steps.saturating_add(4),
        say,
    )?;
    let opts = run_options(place)?;
    let lr_of = |found: &str| {
        if found == DIVERGED_ADAPTED || found == DIVERGED_META_GRADIENT {
            ("the inner learning rate", Setting::InnerLr, cfg.inner_lr)
        } else {
            (
                "the outer learning rate",
                Setting::MetaLr,
                cfg.learner.optim.lr,
            )
        }
    };
    meta_train(&cfg, &tasks, &opts, hooks).map_err(|e| {
        run_error(
            e,
            "meta-training",
            place.out,
            &lr_of,
            &with_learner(&META_SETTINGS),
        )
    })
}

/// Trains a plain algorithm on the pooled train tasks of `place.data` with the config
/// `config` builds for their shape (networks of `hidden` widths), into `place.out`.
pub fn run_plain(
    place: &RunPlace<'_>,
    hidden: &[usize],
    config: &dyn Fn(&DatasetShape) -> TrainConfig,
    hooks: &mut dyn RunHooks,
    say: &dyn Voice,
) -> Result<RunSummary> {
    let (tasks, cfg) = prepared(place, hidden, config)?;
    cfg.validate()
        .map_err(|e| named(e, &with_learner(&TRAIN_SETTINGS)))
        .context("invalid train settings")?;
    check_batch(cfg.learner.batch_size, &tasks).map_err(refused)?;
    let sizers = [Setting::Hidden, Setting::BatchSize];
    check_memory("train", &sizers, &cfg.learner, 0, say)?;
    let opts = run_options(place)?;
    let lr_of = |_: &str| ("the learning rate", Setting::Lr, cfg.learner.optim.lr);
    train(&cfg, &tasks, &opts, hooks).map_err(|e| {
        run_error(
            e,
            "training",
            place.out,
            &lr_of,
            &with_learner(&TRAIN_SETTINGS),
        )
    })
}
