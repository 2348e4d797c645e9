//! What every job of a plan is: a [`StageJob`] with its outputs, its key, whether it is
//! finished, and how it runs; and the stage marker (`stage.json`) that records a finished
//! job's key and the SHA-256 of its outputs.
//!
//! Each stage module implements the trait for its own jobs ([`crate::collect`]: a task's
//! dataset and a collection's manifest; [`crate::meta_train`]: one meta-training seed;
//! [`crate::meta_test`]: one evaluation seed; [`crate::report`]: the report), and the
//! executor ([`crate::executor`]) runs any of them through it. This module depends on no
//! stage.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use serde::{Deserialize, Serialize};
use uav_env::Manifest;

use crate::hooks::Progress;
use crate::io::write_atomic;

/// A stage's marker file, written last into its directory.
pub const MARKER: &str = "stage.json";

/// A plan's file name in its directory (the report's directory).
pub const PLAN_FILE: &str = "plan.json";

/// Where a job runs: the directory its plan's relative paths are relative to.
#[derive(Debug, Clone)]
pub struct JobCtx {
    root: PathBuf,
}

impl JobCtx {
    /// Relative paths resolve under `root`.
    pub fn new(root: &Path) -> Self {
        Self {
            root: root.to_path_buf(),
        }
    }

    /// `p` under the root (an absolute `p` as it is).
    pub fn at(&self, p: &Path) -> PathBuf {
        self.root.join(p)
    }
}

/// One job of a plan, as its stage module implements it.
pub trait StageJob {
    /// The files and directories it writes (relative to the plan's directory).
    fn outputs(&self) -> Vec<PathBuf>;
    /// Its settings and the identity of its inputs: a finished job is reused only under
    /// the same key. Read when checked, since it can hold the markers of earlier jobs.
    fn key(&self, cx: &JobCtx) -> Result<serde_json::Value>;
    /// Whether its outputs are finished and verified.
    fn is_done(&self, cx: &JobCtx) -> Result<bool>;
    /// Runs it (its outputs are not finished); `label` names its progress bar.
    fn run(&self, cx: &JobCtx, label: &str, progress: &dyn Progress) -> Result<()>;
}

/// A borrowed job is a job.
impl<T: StageJob + ?Sized> StageJob for &T {
    fn outputs(&self) -> Vec<PathBuf> {
        (**self).outputs()
    }
    fn key(&self, cx: &JobCtx) -> Result<serde_json::Value> {
        (**self).key(cx)
    }
    fn is_done(&self, cx: &JobCtx) -> Result<bool> {
        (**self).is_done(cx)
    }
    fn run(&self, cx: &JobCtx, label: &str, progress: &dyn Progress) -> Result<()> {
        (**self).run(cx, label, progress)
    }
}

/// The directory of seed `seed` of a stage whose seeds live in `dir`
/// (`runs/m-ctde-cqr/seed-1`, `eval/main/i-cqr/seed-0`): the one place that names it.
pub fn seed_dir(dir: &Path, seed: usize) -> PathBuf {
    dir.join(format!("seed-{seed}"))
}

/// Marker of a finished stage: its settings and its outputs' SHA-256, written last.
#[derive(Debug, Serialize, Deserialize)]
struct StageMarker {
    key: serde_json::Value,
    seconds: f64,
    /// SHA-256 of each output, by path relative to the marker's directory.
    #[serde(default)]
    outputs: BTreeMap<String, String>,
}

fn read_marker(dir: &Path) -> Option<StageMarker> {
    marker_text(dir).and_then(|t| serde_json::from_str::<StageMarker>(&t).ok())
}

/// The key of the finished stage in `dir`, if any.
pub fn marker_key(dir: &Path) -> Option<serde_json::Value> {
    read_marker(dir).map(|m| m.key)
}

/// The marker file of the stage in `dir` as text, if any (a later stage's key holds it).
/// Only a regular file of at most [`crate::io::MAX_MARKER_BYTES`] is read: anything else is no
/// marker (the stage then runs again and writes its own).
pub fn marker_text(dir: &Path) -> Option<String> {
    crate::io::read_text(&dir.join(MARKER), MARKER, crate::io::MAX_MARKER_BYTES).ok()
}

/// The marker of the stage in `dir` without its seconds (its key and its outputs'
/// SHA-256), if any: what an earlier key format of later stages held of it.
pub fn marker_identity(dir: &Path) -> Option<serde_json::Value> {
    read_marker(dir).map(|m| serde_json::json!({"key": m.key, "outputs": m.outputs}))
}

/// The SHA-256 of the file at `path`, if it reads.
pub fn sha256_of(path: &Path) -> Option<String> {
    Manifest::file_sha256(path).ok().map(|(sha, _)| sha)
}

/// Whether `dir` holds a finished stage of `key` whose outputs are the recorded bytes.
pub fn finished(dir: &Path, key: &serde_json::Value) -> bool {
    read_marker(dir).is_some_and(|m| &m.key == key && changed_output(&m, dir).is_none())
}

/// The first output of `m` in `dir` whose bytes are not the recorded ones.
fn changed_output(m: &StageMarker, dir: &Path) -> Option<String> {
    m.outputs
        .iter()
        .find(|(rel, sha)| sha256_of(&dir.join(rel)).as_ref() != Some(*sha))
        .map(|(rel, _)| rel.clone())
}

/// The first output of the finished stage of `key` in `dir` whose bytes are no longer
/// the recorded ones (None when there is no such stage, or every output is intact).
pub fn damaged_output(dir: &Path, key: &serde_json::Value) -> Option<String> {
    read_marker(dir)
        .filter(|m| &m.key == key)
        .and_then(|m| changed_output(&m, dir))
}

/// Writes the marker of a finished stage into `dir`: its key, its seconds and the
/// SHA-256 of each of `outputs` (relative to `dir`).
pub fn write_marker(
    dir: &Path,
    key: &serde_json::Value,
    seconds: f64,
    outputs: &[String],
) -> Result<()> {
    let mut o = BTreeMap::new();
    for rel in outputs {
        let (sha, _) = Manifest::file_sha256(&dir.join(rel))?;
        o.insert(rel.clone(), sha);
    }
    let m = StageMarker {
        key: key.clone(),
        seconds,
        outputs: o,
    };
    write_atomic(
        &dir.join(MARKER),
        serde_json::to_string_pretty(&m)?.as_bytes(),
    )
}

/// Rewrites the marker in `dir` under key `new` when it records key `old` and its outputs
/// are still the recorded bytes (an earlier key format whose inputs are still the ones on
/// disk); its seconds and outputs stay. Whether it did.
pub fn rekey_marker(dir: &Path, old: &serde_json::Value, new: &serde_json::Value) -> Result<bool> {
    let Some(m) = read_marker(dir).filter(|m| &m.key == old && changed_output(m, dir).is_none())
    else {
        return Ok(false);
    };
    let m = StageMarker {
        key: new.clone(),
        ..m
    };
    write_atomic(
        &dir.join(MARKER),
        serde_json::to_string_pretty(&m)?.as_bytes(),
    )?;
    Ok(true)
}

/// The plain files directly in `dir` (not the marker, not temporary files), sorted.
pub fn files_in(dir: &Path) -> Result<Vec<String>> {
    let mut v: Vec<String> = std::fs::read_dir(dir)
        .with_context(|| format!("reading {}", dir.display()))?
        .flatten()
        .filter(|e| e.file_type().is_ok_and(|t| t.is_file()))
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| n != MARKER && !n.starts_with('.'))
        .collect();
    v.sort();
    Ok(v)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_marker_holds_its_key_and_detects_a_changed_output() {
        let dir = tempfile::tempdir().unwrap();
        let d = dir.path();
        std::fs::write(d.join("a.txt"), b"one").unwrap();
        let key = serde_json::json!({"k": 1});
        assert!(!finished(d, &key), "no marker yet");
        write_marker(d, &key, 0.5, &["a.txt".into()]).unwrap();
        assert!(finished(d, &key));
        assert!(!finished(d, &serde_json::json!({"k": 2})), "another key");
        assert_eq!(marker_key(d), Some(key.clone()));
        assert_eq!(damaged_output(d, &key), None);
        std::fs::write(d.join("a.txt"), b"two").unwrap();
        assert!(!finished(d, &key), "a changed output is not finished");
        assert_eq!(damaged_output(d, &key).as_deref(), Some("a.txt"));
        assert_eq!(damaged_output(d, &serde_json::json!(0)), None);
    }

    #[test]
    fn files_in_skips_the_marker_and_temporary_files() {
        let dir = tempfile::tempdir().unwrap();
        let d = dir.path();
        for f in ["b", "a", MARKER, ".a.tmp"] {
            std::fs::write(d.join(f), b"x").unwrap();
        }
        std::fs::create_dir(d.join("sub")).unwrap();
        assert_eq!(files_in(d).unwrap(), ["a", "b"]);
        assert_eq!(seed_dir(Path::new("runs/x"), 2), Path::new("runs/x/seed-2"));
    }
}
