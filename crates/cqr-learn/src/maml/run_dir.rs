//! A run directory's files: the resolved config, bounded reads and atomic writes, and the
//! saved training states (`state/epoch-N/`, `state/LATEST`) a resume starts from.

use std::path::Path;

use burn::prelude::*;
use rand_pcg::Pcg64;
use serde::{Deserialize, Serialize};

use super::state::EpochMetrics;
use crate::algorithm::Algorithm;
use crate::checkpoint::{Checkpoint, MAX_CHECKPOINT_BYTES, fnv1a};
use crate::error::{Error, Result};
use crate::maml::TaskData;
use crate::maml::state::TrainState;
use crate::trainer::train_device;

pub(super) fn json_err(what: &str) -> impl FnOnce(serde_json::Error) -> Error + '_ {
    move |source| Error::Json {
        what: what.to_string(),
        source,
    }
}

pub(super) fn resolved_config<C: Serialize>(
    command: &str,
    cfg: &C,
    tasks: &[TaskData],
) -> Result<serde_json::Value> {
    Ok(serde_json::json!({
        "command": command,
        "config": serde_json::to_value(cfg).map_err(json_err("run config"))?,
        "tasks": tasks.iter().map(|t| t.name.clone()).collect::<Vec<_>>(),
    }))
}

/// The largest `status.json` or `state.json` of a run read (1 MiB; they hold a few
/// counters, an RNG state and two checksums: ≈ 0.3 KB).
pub const MAX_RUN_STATE_BYTES: u64 = 1 << 20;

/// The largest `metrics.jsonl` of a run read (4 GiB; it is read again at every epoch's
/// state): one line per epoch of ≈ 0.3 KB at the paper's 5 tasks per epoch (its 100 epochs
/// ≈ 30 KB) and ≈ 6 bytes more per further task, so 100,000 epochs of 1,000 tasks each
/// ≈ 0.6 GB.
pub const MAX_METRICS_BYTES: u64 = 4 << 30;

/// The run's own file `path` (`what` in errors), read by the bounded reader (only a
/// regular file, at most `limit` bytes); a missing or unreadable file stays
/// [`Error::Io`].
pub(super) fn read_run_file(path: &Path, what: &str, limit: u64) -> Result<Vec<u8>> {
    uav_env::textfile::read_bytes_bounded(path, what, limit).map_err(|e| match e {
        uav_env::Error::Io { source, .. } => Error::Io {
            path: path.to_path_buf(),
            source,
        },
        e => Error::config(
            "out",
            e,
            "a run directory written by this tool (its files regular and of their usual size)",
        ),
    })
}

pub(super) fn io_err(path: &Path) -> impl FnOnce(std::io::Error) -> Error + '_ {
    move |source| Error::Io {
        path: path.to_path_buf(),
        source,
    }
}

/// Writes `bytes` to `path` through the project's one atomic write
/// ([`uav_env::write_atomic`]: temporary file, fsync, rename).
pub(super) fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    Ok(uav_env::write_atomic(path, bytes)?)
}

/// `state.json` of a state directory.
#[derive(Debug, Serialize, Deserialize)]
pub(super) struct StateFile {
    epoch: usize,
    steps: u64,
    rng: Pcg64,
    best: Option<(usize, f32)>,
    /// FNV-1a of `optim.bin` (absent in states written before it existed).
    #[serde(default)]
    optim_fnv: Option<u64>,
    /// FNV-1a of `metrics.jsonl` as it was when this state was saved (its epochs 1 …
    /// `epoch`).
    #[serde(default)]
    metrics_fnv: Option<u64>,
    /// FNV-1a of this state's `nets.ckpt` (absent in states written before it existed):
    /// networks put in its place (another run's) are refused on resume.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    nets_fnv: Option<u64>,
}

pub(super) const STATE_DIR: &str = "state";
pub(super) const LATEST: &str = "LATEST";

/// The entries of a run directory (the table of the module docs).
pub(super) const RUN_ENTRIES: [&str; 7] = [
    "config.json",
    "status.json",
    "profile.json",
    "metrics.jsonl",
    "last.ckpt",
    "best.ckpt",
    STATE_DIR,
];

/// Whether `dir` holds something, and nothing but entries a run writes (the module docs'
/// table, their temporary files) and the names in `beside`: a run directory, or what is
/// left of one whose removal was cut short. False for an empty or unreadable directory and
/// for one with any other entry.
pub fn holds_run_remains(dir: &Path, beside: &[&str]) -> bool {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return false;
    };
    let mut any = false;
    for e in entries {
        let Ok(e) = e else { return false };
        let name = e.file_name();
        let name = name.to_string_lossy();
        let ours = RUN_ENTRIES.contains(&&*name)
            || beside.contains(&&*name)
            || (name.starts_with('.') && name.contains(".tmp-"));
        if !ours {
            return false;
        }
        any = true;
    }
    any
}

pub(super) fn save_state(
    out: &Path,
    s: &TrainState,
    algorithm: Algorithm,
    best: Option<(usize, f32)>,
    metrics: &Path,
) -> Result<()> {
    let root = out.join(STATE_DIR);
    let name = format!("epoch-{:06}", s.epoch);
    let dir = root.join(&name);
    std::fs::create_dir_all(&dir).map_err(io_err(&dir))?;
    let nets = Checkpoint::from_nets(
        &s.online,
        s.target.as_ref(),
        Some(algorithm),
        serde_json::json!({ "epoch": s.epoch }),
    )?
    .to_bytes()?;
    write_atomic(&dir.join("nets.ckpt"), &nets)?;
    write_atomic(&dir.join("optim.bin"), &s.optim)?;
    let metrics_bytes = read_run_file(metrics, "metrics.jsonl of the run", MAX_METRICS_BYTES)?;
    let file = StateFile {
        epoch: s.epoch,
        steps: s.steps,
        rng: s.rng.clone(),
        best,
        optim_fnv: Some(fnv1a(&s.optim)),
        metrics_fnv: Some(fnv1a(&metrics_bytes)),
        nets_fnv: Some(fnv1a(&nets)),
    };
    let json = serde_json::to_vec_pretty(&file).map_err(json_err("run state"))?;
    write_atomic(&dir.join("state.json"), &json)?;
    // The state counts from here on.
    write_atomic(&root.join(LATEST), name.as_bytes())?;
    prune_states(&root);
    Ok(())
}

/// Removes every state directory of `root` but the one `LATEST` names (all of them when
/// there is no `LATEST`): older states, a later one whose writing was cut short, and the
/// remains of a removal that was itself cut short. Called after a state is saved and when a
/// run is resumed, so a run killed mid-way leaves no stale state once it has finished.
pub(super) fn prune_states(root: &Path) {
    let keep = uav_env::textfile::read_bounded(&root.join(LATEST), "state/LATEST", 4096).ok();
    let keep = keep.as_deref().map(str::trim);
    let Ok(entries) = std::fs::read_dir(root) else {
        return;
    };
    for e in entries.flatten() {
        let n = e.file_name();
        let n = n.to_string_lossy();
        if n.starts_with("epoch-") && Some(&*n) != keep {
            // A directory that cannot be removed is left; it is never read.
            let _ = std::fs::remove_dir_all(e.path());
        }
    }
}

/// A saved run state, its best epoch so far (epoch, score) if any, and the checksum of
/// `metrics.jsonl` at that state.
pub(super) type Saved = (TrainState, Option<(usize, f32)>, Option<u64>);

pub(super) fn load_state(out: &Path) -> Result<Option<Saved>> {
    let root = out.join(STATE_DIR);
    let latest = root.join(LATEST);
    if !latest.exists() {
        return Ok(None);
    }
    let name = uav_env::textfile::read_bounded(&latest, "state/LATEST", 4096).map_err(|e| {
        Error::config(
            "resume",
            e.to_string(),
            "a run's own state/LATEST; start a new run",
        )
    })?;
    // The name comes from a file: it must stay inside state/ (no `..`, no absolute path,
    // no symlink out).
    let dir = uav_env::paths::inside(&root, name.trim(), "state/LATEST").map_err(|e| {
        Error::config(
            "resume",
            e.to_string(),
            "a run's own state/LATEST; start a new run",
        )
    })?;
    let sf = dir.join("state.json");
    let bytes = read_run_file(&sf, "state.json of the run", MAX_RUN_STATE_BYTES)?;
    let file: StateFile = serde_json::from_slice(&bytes).map_err(json_err("run state"))?;
    let np = dir.join("nets.ckpt");
    let nets = read_run_file(&np, "nets.ckpt of the run's state", MAX_CHECKPOINT_BYTES)?;
    if let Some(want) = file.nets_fnv
        && fnv1a(&nets) != want
    {
        return Err(Error::config(
            "resume",
            format!(
                "{}: checksum mismatch (changed, damaged or another run's networks)",
                np.display()
            ),
            "the networks this run saved with its state: this run cannot resume exactly; start a new run",
        ));
    }
    let ck = Checkpoint::from_bytes(&nets, &np)?;
    let online = ck.online_nets(&train_device())?;
    let target = ck.target_nets(&Device::flex())?;
    let op = dir.join("optim.bin");
    // Two moments per parameter: as large as a checkpoint with its target networks.
    let optim = read_run_file(&op, "optim.bin of the run", MAX_CHECKPOINT_BYTES)?;
    if let Some(want) = file.optim_fnv
        && fnv1a(&optim) != want
    {
        return Err(Error::config(
            "resume",
            format!("{}: checksum mismatch (changed or damaged)", op.display()),
            "an intact optimiser state: this run cannot resume exactly; start a new run",
        ));
    }
    Ok(Some((
        TrainState {
            epoch: file.epoch,
            steps: file.steps,
            rng: file.rng,
            online,
            target,
            optim,
        },
        file.best,
        file.metrics_fnv,
    )))
}

/// Keeps the metrics lines of epochs 1 … `done` (dropping those of an epoch whose state
/// was never completed, and any torn last line).
pub(super) fn truncate_metrics(path: &Path, done: usize) -> Result<()> {
    // A missing (or unreadable, or non-UTF-8) history is left as it is: the check of its
    // checksum that follows names it.
    let text = match read_run_file(path, "metrics.jsonl of the run", MAX_METRICS_BYTES) {
        Ok(bytes) => match String::from_utf8(bytes) {
            Ok(text) => text,
            Err(_) => return Ok(()),
        },
        Err(Error::Io { .. }) => return Ok(()),
        Err(e) => return Err(e),
    };
    let mut kept = String::new();
    for line in text.lines() {
        match serde_json::from_str::<EpochMetrics>(line) {
            Ok(m) if m.epoch <= done => {
                kept.push_str(line);
                kept.push('\n');
            }
            _ => {}
        }
    }
    write_atomic(path, kept.as_bytes())
}

/// Removes the temporary files a killed run left in the run directory and its state
/// directories (those of live processes stay).
pub(super) fn remove_stale_temps(out: &Path) -> Result<()> {
    let state = out.join(STATE_DIR);
    let mut dirs = vec![out.to_path_buf(), state.clone()];
    if let Ok(entries) = std::fs::read_dir(&state) {
        dirs.extend(entries.flatten().map(|e| e.path()).filter(|p| p.is_dir()));
    }
    for d in dirs {
        uav_env::remove_stale_temps(&d)?;
    }
    Ok(())
}
