//! Where an evaluation starts: a run directory's checkpoint of each seed, and its health.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use cqr_learn::Checkpoint;

use super::config::{EvalAlgo, EvalConfig, Init};
use crate::job::seed_dir;
use crate::setting::Setting;
use crate::{refusal, refuse};

/// What a run directory's `status.json` says when the run is not finished (still running,
/// killed mid-way, or diverged): `Some(description)`, naming the directory, the state, the
/// epoch and the file; `None` for a finished run, or a directory without the file (a
/// checkpoint directory made by hand).
pub fn run_health(dir: &Path) -> Result<Option<String>> {
    let path = dir.join("status.json");
    // Missing or unreadable: no run of ours (a checkpoint directory made by hand); a FIFO,
    // a device or a runaway file is refused, naming the initialisation's run.
    let text = match uav_env::textfile::read_bounded(
        &path,
        "status.json of the initialisation's run",
        cqr_learn::maml::run::MAX_RUN_STATE_BYTES,
    ) {
        Ok(text) => text,
        Err(uav_env::Error::Io { .. }) => return Ok(None),
        Err(e) => return Err(e.into()),
    };
    let v: serde_json::Value = serde_json::from_str(&text).map_err(|e| {
        refusal!(
            Setting::Init,
            format!(": {} is not valid JSON", path.display())
        )
        .caused_by(e)
    })?;
    let state = v.get("state").and_then(|s| s.as_str()).unwrap_or("unknown");
    if state == "finished" {
        return Ok(None);
    }
    Ok(Some(format!(
        "{}: the run is {state} (epoch {} of {}, {})",
        dir.display(),
        v.get("epoch").map_or("?".into(), |e| e.to_string()),
        v.get("epochs").map_or("?".into(), |e| e.to_string()),
        path.display()
    )))
}

/// Refuses a run directory that [`run_health`] finds unfinished, unless
/// `allow_unfinished` (`eval --allow-unfinished`), naming what it found.
pub fn check_run_health(dir: &Path, allow_unfinished: bool) -> Result<()> {
    match run_health(dir)? {
        Some(found) if !allow_unfinished => refuse!(
            Setting::Init,
            format!(" {found}; only a finished run initialises an evaluation (pass "),
            Setting::AllowUnfinished,
            " to use its checkpoint anyway)"
        ),
        _ => Ok(()),
    }
}

/// The run directories (`DIR/seed-K/`, or `DIR` itself) an evaluation's `--init` reads,
/// one per seed, with what [`run_health`] finds in each unfinished one.
pub fn unfinished_inits(cfg: &EvalConfig) -> Result<Vec<String>> {
    let Init::Run(run) = &cfg.init else {
        return Ok(Vec::new());
    };
    let mut found = Vec::new();
    for s in 0..cfg.seeds {
        let per_seed = seed_dir(run, s);
        let dir = if run.is_file() {
            run_dir_of_file(run)
        } else if per_seed.is_dir() {
            per_seed
        } else {
            run.clone()
        };
        if let Some(f) = run_health(&dir)?
            && !found.contains(&f)
        {
            found.push(f);
        }
    }
    Ok(found)
}

/// The directory whose `status.json` speaks for checkpoint file `file`: its own.
fn run_dir_of_file(file: &Path) -> PathBuf {
    match file.parent() {
        Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
        _ => PathBuf::from("."),
    }
}

/// The checkpoint file of a run directory for seed `seed`: `DIR/seed-K/` if it exists,
/// then the first of `meta.ckpt`, `last.ckpt` (a meta-train run's final θ), `final.ckpt`, `model.ckpt`, `checkpoint.ckpt`, or the only
/// `*.ckpt` in it. A file path is used as is.
pub fn resolve_checkpoint(run: &Path, seed: usize, allow_unfinished: bool) -> Result<PathBuf> {
    if run.is_file() {
        // A checkpoint file of a run directory gets the run's health check.
        check_run_health(&run_dir_of_file(run), allow_unfinished)?;
        return Ok(run.to_path_buf());
    }
    if !run.is_dir() {
        refuse!(
            Setting::Init,
            format!(
                " {}: neither a run directory, a checkpoint file, nor `random`",
                run.display()
            )
        );
    }
    let per_seed = seed_dir(run, seed);
    let dir = if per_seed.is_dir() {
        per_seed
    } else {
        run.to_path_buf()
    };
    check_run_health(&dir, allow_unfinished)?;
    for name in [
        "meta.ckpt",
        "last.ckpt",
        "final.ckpt",
        "model.ckpt",
        "checkpoint.ckpt",
    ] {
        let p = dir.join(name);
        if p.is_file() {
            return Ok(p);
        }
    }
    let mut found: Vec<PathBuf> = std::fs::read_dir(&dir)
        .with_context(|| format!("reading {}", dir.display()))?
        .flatten()
        .map(|e| e.path())
        .filter(|p| p.extension().is_some_and(|x| x == "ckpt"))
        .collect();
    found.sort();
    match found.len() {
        1 => Ok(found.remove(0)),
        0 => refuse!(
            Setting::Init,
            format!(
                " {}: no *.ckpt checkpoint in {}",
                run.display(),
                dir.display()
            )
        ),
        _ => refuse!(
            Setting::Init,
            format!(
                " {}: several checkpoints in {} and none named meta.ckpt/final.ckpt: {:?}",
                run.display(),
                dir.display(),
                found
            )
        ),
    }
}

/// Initial networks of `seeds` (host copies, shared by the worker threads), in that order.
pub(crate) fn load_inits(cfg: &EvalConfig, seeds: &[usize]) -> Result<Vec<Option<Checkpoint>>> {
    match (&cfg.init, cfg.algo) {
        (Init::Random, _) | (_, EvalAlgo::Baseline(_) | EvalAlgo::External) => {
            Ok(vec![None; seeds.len()])
        }
        (Init::Run(run), EvalAlgo::Learned(_)) => seeds
            .iter()
            .map(|&s| {
                let p = resolve_checkpoint(run, s, cfg.allow_unfinished)?;
                let ck = Checkpoint::load(&p).map_err(|e| {
                    refusal!(Setting::Init, format!(": loading {}", p.display())).caused_by(e)
                })?;
                if let EvalAlgo::Learned(a) = cfg.algo
                    && let Some(found) = ck.header.algorithm
                    && found != a
                {
                    refuse!(
                        Setting::Init,
                        format!(
                            " {}: the checkpoint was trained by {}, but ",
                            p.display(),
                            found.name()
                        ),
                        Setting::Algo,
                        format!(" is {}; evaluate it with ", a.name()),
                        Setting::Algo,
                        format!(" {}", found.name())
                    );
                }
                Ok(Some(ck))
            })
            .collect(),
    }
}
