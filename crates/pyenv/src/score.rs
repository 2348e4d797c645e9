//! `score_policy` / `score_baseline`: Table I episode scoring of a Python policy (or a
//! built-in baseline) on a collection's test tasks, through `uav_env::protocol`, so its
//! rows pair with those of `mcqr-cli eval` (same tasks, same job seeds, same episodes).

use std::cell::RefCell;
use std::path::{Path, PathBuf};

use pyo3::prelude::*;
use pyo3::types::PyList;
use uav_env::protocol::{self, RowsFile, ScoreRow};
use uav_env::{Baseline, EnvConfig, LEARNERS, Manifest, Policy, Task};

use crate::args::{
    Alpha, CvarLevel, Episodes, Seed, Seeds, opt_count, path_of, resolve_cvar_level,
};
use crate::convert;
use crate::errors::{FileError, IntoPyResult, config_err, new_err};
use crate::evaluate::CallablePolicy;

/// Config, manifest SHA-256 and (name, task) pairs of a collection's scored test tasks.
type TestTasks = (EnvConfig, String, Vec<(String, Task)>);

/// The verified test tasks of collection `dir`: its config, the manifest's SHA-256 and the
/// first `max_tasks` (name, task) pairs.
fn test_tasks(py: Python<'_>, dir: &Path, max_tasks: Option<usize>) -> PyResult<TestTasks> {
    let (m, sha) = py.detach(|| Manifest::read_with_sha256(dir)).py()?;
    if m.test.is_empty() {
        return Err(config_err(
            "data_dir",
            format!("collection `{}` has no test tasks", dir.display()),
        ));
    }
    let n = m.test_count(max_tasks).py()?;
    py.detach(|| m.test[..n].iter().try_for_each(|e| m.verify_entry(dir, e)))
        .py()?;
    let tasks = m.test[..n]
        .iter()
        .map(|e| (e.name.clone(), e.task.clone()))
        .collect();
    Ok((m.config, sha, tasks))
}

/// `out` as a path that may be written: refused if it exists and `force` is false.
fn out_path(out: Option<&Bound<'_, PyAny>>, force: bool) -> PyResult<Option<PathBuf>> {
    let Some(o) = out.filter(|o| !o.is_none()) else {
        return Ok(None);
    };
    let p = path_of("out", o)?;
    if p.exists() && !force {
        let s = p.display().to_string();
        return Err(new_err::<FileError>(
            format!("`out` = {s} already exists; pass force=True to overwrite it"),
            Some("out"),
            Some(&s),
        ));
    }
    Ok(Some(p))
}

/// Writes the rows file (if asked) and returns the rows as a list of dicts.
fn finish<'py>(
    py: Python<'py>,
    algo: &str,
    sha: &str,
    rows: Vec<ScoreRow>,
    out: Option<PathBuf>,
) -> PyResult<Bound<'py, PyList>> {
    let v = serde_json::to_value(&rows).map_err(|e| config_err("rows", e.to_string()))?;
    if let Some(p) = out {
        RowsFile::new(algo, sha, rows).write(&p).py()?;
    }
    Ok(convert::to_py(py, &v)?.cast_into::<PyList>()?)
}

fn check_algo(algo: &str) -> PyResult<()> {
    if algo.trim().is_empty() || algo.chars().any(char::is_control) {
        return Err(config_err(
            "algo",
            format!("invalid value for `algo` = {algo:?}: a non-empty label, e.g. \"torch-cql\""),
        ));
    }
    Ok(())
}

/// An outside policy's label: valid, and none of the report's own (a label of its own
/// that names one, such as "I-CQL (torch)", is fine).
fn check_external_algo(algo: &str) -> PyResult<()> {
    check_algo(algo)?;
    let l = algo.trim().to_ascii_lowercase();
    let (base, rule) = match l.split_once(" (") {
        Some((b, r)) => (b.trim(), Some(r)),
        None => (l.as_str(), None),
    };
    let own = match rule {
        None => base.parse::<Baseline>().is_ok() || LEARNERS.contains(&base),
        Some(r) => LEARNERS.contains(&base) && r.starts_with("cvar"),
    };
    if own {
        return Err(config_err(
            "algo",
            format!(
                "invalid value for `algo` = {algo:?}: the label of one of the report's own evaluations (det, RW, random, a learner such as I-CQR, or a learner's CVaR rows); name the outside policy, e.g. \"torch-cql\" or \"I-CQL (torch)\" (the baselines' rows come from score_baseline)"
            ),
        ));
    }
    Ok(())
}

/// A Python policy whose first error stops every later job (kept in `slot`).
struct SlotPolicy<'a, 'py> {
    inner: CallablePolicy<'py>,
    slot: &'a RefCell<Option<PyErr>>,
}

impl Policy for SlotPolicy<'_, '_> {
    fn act(&mut self, obs: &[f32], actions: &mut [u32]) {
        if self.slot.borrow().is_some() {
            actions.fill(0);
            return;
        }
        self.inner.act(obs, actions);
        if let Some(e) = self.inner.error.take() {
            *self.slot.borrow_mut() = Some(e);
        }
    }
}

/// `factory(task_index, seed, train_seed)`: the acting callable of one job.
fn job_policy<'py>(
    factory: &Bound<'py, PyAny>,
    k: usize,
    s: usize,
    train_seed: u64,
) -> PyResult<Bound<'py, PyAny>> {
    let f = factory.call1((k, s, train_seed))?;
    if !f.is_callable() {
        return Err(config_err(
            "policy",
            format!(
                "with per_unit=True, policy(task_index, seed, train_seed) must return a callable (obs -> actions); it returned {} for task {k}, seed {s}",
                f.get_type()
                    .name()
                    .map(|n| n.to_string())
                    .unwrap_or_default()
            ),
        ));
    }
    Ok(f)
}

/// Scores `policy` on the test tasks of the collection in `data_dir` as Table I does:
/// for each test task k and seed s < `seeds`, `episodes` greedy episodes side by side,
/// seeded as `mcqr-cli eval` seeds unit (k, s) from base seed `seed`. The manifest and
/// every scored task's file are verified first.
///
/// `policy` is called once per env step with the observations of all episodes of one
/// (task, seed) unit, `(episodes, uavs, obs_dim)` float32, and returns integer actions
/// `(episodes, uavs)`. With `per_unit=True` (`per_job`, its old name, still works),
/// `policy(task_index, seed, train_seed)` is called instead at the start of every unit
/// (task-major, then seed) and returns that unit's acting callable — for policies trained
/// per test task; `train_seed` is the seed `mcqr-cli eval` gives the unit's fine-tuning.
/// Returns one row (dict) per unit, ordered by task then seed, with the
/// fields of `mcqr-cli eval`'s rows; with `out`, also writes them as a rows file
/// (`mcqr-score-rows`, refused over an existing file unless `force`).
#[pyfunction]
#[pyo3(signature = (policy, data_dir, *, algo, episodes=Episodes(100), seeds=Seeds(3), seed=Seed(0), cvar_level=None, out=None, max_tasks=None, force=false, per_unit=false, alpha=None, per_job=None))]
#[allow(clippy::too_many_arguments)]
pub(crate) fn score_policy<'py>(
    py: Python<'py>,
    policy: &Bound<'py, PyAny>,
    data_dir: &Bound<'py, PyAny>,
    algo: String,
    episodes: Episodes,
    seeds: Seeds,
    seed: Seed,
    cvar_level: Option<CvarLevel>,
    out: Option<&Bound<'py, PyAny>>,
    max_tasks: Option<&Bound<'py, PyAny>>,
    force: bool,
    per_unit: bool,
    alpha: Option<Alpha>,
    per_job: Option<bool>,
) -> PyResult<Bound<'py, PyList>> {
    if !policy.is_callable() {
        return Err(config_err(
            "policy",
            "`policy` must be a callable mapping observations (episodes, uavs, obs_dim) float32 to actions (episodes, uavs); for the built-in baselines use score_baseline(\"det\" | \"random\", ...)",
        ));
    }
    check_external_algo(&algo)?;
    let per_unit = match per_job {
        Some(_) if per_unit => {
            return Err(config_err(
                "per_job",
                "per_job is the old name of per_unit: give per_unit alone",
            ));
        }
        Some(old) => old,
        None => per_unit,
    };
    let level = resolve_cvar_level(cvar_level, alpha)?;
    let dir = path_of("data_dir", data_dir)?;
    let max_tasks = opt_count("max_tasks", max_tasks, u32::MAX as u64)?;
    let out = out_path(out, force)?;
    let (cfg, sha, tasks) = test_tasks(py, &dir, max_tasks)?;
    let slot = RefCell::new(None);
    let result = protocol::score_policy(
        &cfg,
        &tasks,
        |k, s, train_seed| {
            // Stop at the first Python error; it is raised below.
            let failed = || uav_env::Error::Shape("the Python policy failed".into());
            if slot.borrow().is_some() {
                return Err(failed());
            }
            let act = if per_unit {
                match job_policy(policy, k, s, train_seed) {
                    Ok(f) => f,
                    Err(e) => {
                        *slot.borrow_mut() = Some(e);
                        return Err(failed());
                    }
                }
            } else {
                policy.clone()
            };
            Ok(Box::new(SlotPolicy {
                inner: CallablePolicy::new(act, &cfg, episodes.0),
                slot: &slot,
            }))
        },
        &algo,
        episodes.0,
        seeds.0,
        seed.0,
        level,
    );
    if let Some(e) = slot.into_inner() {
        return Err(e);
    }
    finish(py, &algo, &sha, result.py()?, out)
}

/// Scores a built-in baseline (`"det"` or `"random"`/`"rw"`) exactly as `score_policy`
/// scores a Python policy, in Rust (the GIL released): the same rows `mcqr-cli eval
/// --algo det` gives. `algo` defaults to the CLI's label (`det`, `RW`).
#[pyfunction]
#[pyo3(signature = (baseline, data_dir, *, episodes=Episodes(100), seeds=Seeds(3), seed=Seed(0), cvar_level=None, out=None, max_tasks=None, force=false, algo=None, alpha=None))]
#[allow(clippy::too_many_arguments)]
pub(crate) fn score_baseline<'py>(
    py: Python<'py>,
    baseline: &str,
    data_dir: &Bound<'py, PyAny>,
    episodes: Episodes,
    seeds: Seeds,
    seed: Seed,
    cvar_level: Option<CvarLevel>,
    out: Option<&Bound<'py, PyAny>>,
    max_tasks: Option<&Bound<'py, PyAny>>,
    force: bool,
    algo: Option<String>,
    alpha: Option<Alpha>,
) -> PyResult<Bound<'py, PyList>> {
    let b: Baseline = baseline.parse().map_err(|_| {
        config_err(
            "baseline",
            format!("unknown baseline {baseline:?}: allowed \"det\", \"random\" (or \"rw\")"),
        )
    })?;
    let algo = algo.unwrap_or_else(|| match b {
        Baseline::Det => "det".into(),
        Baseline::Random => "RW".into(),
    });
    check_algo(&algo)?;
    let level = resolve_cvar_level(cvar_level, alpha)?;
    let dir = path_of("data_dir", data_dir)?;
    let max_tasks = opt_count("max_tasks", max_tasks, u32::MAX as u64)?;
    let out = out_path(out, force)?;
    let (cfg, sha, tasks) = test_tasks(py, &dir, max_tasks)?;
    let rows = py
        .detach(|| {
            protocol::score_policy(
                &cfg,
                &tasks,
                |k, _, train_seed| Ok(b.build(&cfg, &tasks[k].1, train_seed)?),
                &algo,
                episodes.0,
                seeds.0,
                seed.0,
                level,
            )
        })
        .py()?;
    finish(py, &algo, &sha, rows, out)
}

/// Reads a rows file (`mcqr-score-rows`), checked; returns `{"algo", "data_manifest_sha256",
/// "rows": [dict, ...]}`.
#[pyfunction]
pub(crate) fn read_rows<'py>(
    py: Python<'py>,
    path: &Bound<'py, PyAny>,
) -> PyResult<Bound<'py, PyAny>> {
    let p = path_of("path", path)?;
    let f = RowsFile::read(&p).py()?;
    let v = serde_json::to_value(&f).map_err(|e| config_err("rows", e.to_string()))?;
    convert::to_py(py, &v)
}
