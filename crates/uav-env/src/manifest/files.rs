//! The collection's file conventions: the manifest's name, format and size limits, and the
//! checked reading of a listed file (size and SHA-256).

use std::path::{Path, PathBuf};

use sha2::{Digest, Sha256};

use crate::dataset::Dataset;
use crate::error::{Error, Result};
use crate::task::Task;

/// File name of the manifest inside a collection directory.
pub const MANIFEST_FILE: &str = "tasks.json";
/// `format` of a manifest.
pub const MANIFEST_FORMAT: &str = "mcqr-tasks";
/// `version` this build writes and reads.
pub const MANIFEST_VERSION: u32 = 2;

/// The largest `tasks.json` read (256 MiB): one entry is ≈ 0.7 KB, so the paper's
/// 110 tasks take ≈ 80 KB and `collect`'s limit of 100,000 tasks ≈ 70 MB.
pub const MAX_MANIFEST_BYTES: u64 = 256 << 20;

/// The largest file whose SHA-256 is taken (16 GiB, streamed, never held in memory): the
/// outputs a manifest or a job's marker records are datasets (at most
/// [`crate::dataset::MAX_DATASET_BYTES`]), checkpoints (read up to 16 GiB) and rows files.
pub const MAX_HASHED_BYTES: u64 = 16 << 30;

pub(super) fn manifest_err(path: &Path, message: impl Into<String>) -> Error {
    Error::Manifest {
        path: path.display().to_string(),
        message: message.into(),
    }
}

pub(super) fn io_err(path: &Path, source: std::io::Error) -> Error {
    Error::Io {
        path: path.display().to_string(),
        source,
    }
}

/// The first index where `a` and `b` differ, with `split`.
pub(super) fn first_unequal<'a>(
    a: &[Task],
    b: &[Task],
    split: &'a str,
) -> Option<(&'a str, usize)> {
    a.iter()
        .zip(b)
        .position(|(x, y)| x != y)
        .map(|k| (split, k))
}

pub(super) fn hex(digest: &[u8]) -> String {
    digest.iter().map(|b| format!("{b:02x}")).collect()
}

/// SHA-256 of `bytes`, lower-case hex.
pub fn sha256_hex(bytes: &[u8]) -> String {
    hex(&Sha256::digest(bytes))
}

/// Checks a manifest's `format`, `version` and `complete` keys (either kind of
/// collection).
pub(crate) fn check_header(path: &Path, v: &serde_json::Value) -> Result<()> {
    match v.get("format").and_then(|f| f.as_str()) {
        Some(MANIFEST_FORMAT) => {}
        other => {
            return Err(manifest_err(
                path,
                format!(
                    "`format` = {}, expected {MANIFEST_FORMAT:?}",
                    other.map_or("(missing)".into(), |f| format!("{f:?}"))
                ),
            ));
        }
    }
    match v.get("version").and_then(|f| f.as_u64()) {
        Some(x) if x == MANIFEST_VERSION as u64 => {}
        Some(1) => {
            return Err(manifest_err(
                path,
                format!(
                    "`version` = 1: a manifest from before files were checksummed; this build reads version {MANIFEST_VERSION} (collect again)"
                ),
            ));
        }
        other => {
            return Err(manifest_err(
                path,
                format!(
                    "`version` = {}, this build reads version {MANIFEST_VERSION}",
                    other.map_or("(missing)".into(), |x| x.to_string())
                ),
            ));
        }
    }
    if v.get("complete").and_then(|c| c.as_bool()) != Some(true) {
        return Err(manifest_err(
            path,
            "`complete` is not true: the collection did not finish",
        ));
    }
    Ok(())
}

/// The datasets of a collection's train entries, each read and checked by `load`; a
/// collection without train tasks is refused (the UAV and the generic manifests alike).
pub(crate) fn load_train_entries<E>(
    dir: &Path,
    train: &[E],
    load: impl Fn(&E) -> Result<Dataset>,
) -> Result<Vec<Dataset>> {
    if train.is_empty() {
        return Err(manifest_err(
            &dir.join(MANIFEST_FILE),
            "the collection has no train tasks",
        ));
    }
    train.iter().map(load).collect()
}

/// Reads listed file `file` (entry `name`) of collection `dir`, checking its size and
/// SHA-256 against the manifest's `bytes` and `sha256`; returns its path and bytes.
pub(crate) fn checked_file(
    dir: &Path,
    name: &str,
    file: &str,
    bytes: u64,
    sha256: &str,
) -> Result<(PathBuf, Vec<u8>)> {
    let path = crate::paths::inside(dir, file, &format!("`file` of entry `{name}`"))?;
    // Size first, from the metadata: a file of another size (or a symlink to
    // /dev/zero, or a FIFO) is refused before a byte is read.
    let size = match std::fs::metadata(&path) {
        Ok(m) => m.is_file().then_some(m.len()),
        Err(err) if err.kind() == std::io::ErrorKind::NotFound => {
            return Err(manifest_err(
                &path,
                format!("listed in {MANIFEST_FILE} as `{name}` but missing"),
            ));
        }
        Err(err) => return Err(io_err(&path, err)),
    };
    if size != Some(bytes) {
        return Err(manifest_err(
            &path,
            format!(
                "size is {}, {MANIFEST_FILE} records {bytes} bytes (truncated or replaced since collection)",
                size.map_or("not that of a regular file".into(), |n| format!(
                    "{n} bytes"
                ))
            ),
        ));
    }
    let data = crate::textfile::read_bytes_bounded(&path, "dataset file", bytes)?;
    let sha = sha256_hex(&data);
    if sha != sha256 {
        return Err(manifest_err(
            &path,
            format!(
                "sha256 is {sha}, {MANIFEST_FILE} records {sha256} (changed or swapped since collection)"
            ),
        ));
    }
    Ok((path, data))
}
