//! Files the experiment writes: every one through the project's one atomic write,
//! [`uav_env::write_atomic`] (temporary file in the same directory, fsync, rename); and
//! the files it reads: every one through the bounded reader
//! ([`uav_env::textfile::read_bytes_bounded`]: only a regular file, at most a size limit
//! per kind of file, refusals naming the flag, key or file).

use std::path::Path;

pub use uav_env::remove_stale_temps;
pub use uav_env::textfile::MAX_TEXT_BYTES;

/// The largest rows file read (`rows.csv` of a run, one seed's `rows.json`; 4 GiB): the
/// `medium` run's `rows.csv` (10 test tasks) is 4 MB, so one of the paper's 100 test
/// tasks ≈ 40 MB; this is that ×100.
pub const MAX_ROWS_BYTES: u64 = 4 << 30;

/// The largest stage marker read (`stage.json`; 64 MiB): it holds the stage's key (its
/// settings and its inputs' SHA-256) and its outputs' SHA-256, ≈ 1 KB in the committed
/// runs; a config, the largest thing a key may quote, is at most [`MAX_TEXT_BYTES`].
pub const MAX_MARKER_BYTES: u64 = MAX_TEXT_BYTES;

/// The largest job output copied between a run and its `--rows-to` / `--rows-from`
/// records (16 GiB): the outputs are rows files, markers and, at most, checkpoints
/// ([`cqr_learn::checkpoint::MAX_CHECKPOINT_BYTES`]).
pub const MAX_OUTPUT_BYTES: u64 = cqr_learn::checkpoint::MAX_CHECKPOINT_BYTES;

/// The largest font file read (`MCQR_FONT`, the system fonts; 64 MiB): DejaVu Sans is
/// 0.7 MB, the largest fonts in common use (CJK faces) ≈ 20 MB.
pub const MAX_FONT_BYTES: u64 = 64 << 20;

/// The text of the regular file `path`, at most `limit` bytes, through the bounded reader;
/// `what` names it in a refusal (the flag, key or file: `rows.csv of report DIR`).
pub fn read_text(path: &Path, what: &str, limit: u64) -> anyhow::Result<String> {
    Ok(uav_env::textfile::read_bounded(path, what, limit)?)
}

/// The bytes of the regular file `path`, at most `limit`, read once through the bounded
/// reader; `what` names it in a refusal.
pub fn read_bytes(path: &Path, what: &str, limit: u64) -> anyhow::Result<Vec<u8>> {
    Ok(uav_env::textfile::read_bytes_bounded(path, what, limit)?)
}

/// Writes each of `files` atomically where it is new or already holds its bytes; a file
/// holding something else is replaced only with `force`, and is named otherwise (as the
/// setting `out`), before anything is written.
pub fn write_atomic_replacing(files: &[(&Path, &[u8])], force: bool) -> anyhow::Result<()> {
    // Nothing is written over silently: an existing file must hold these bytes already, or
    // `force` say so; and nothing is written until every file is checked.
    for (f, bytes) in files {
        if f.exists() && !force {
            let same = read_bytes(f, "output file", MAX_TEXT_BYTES).is_ok_and(|b| b == *bytes);
            if !same {
                crate::refuse!(
                    crate::setting::Setting::Out,
                    format!(
                        " {}: the file exists and holds something else; pass ",
                        f.display()
                    ),
                    crate::setting::Setting::Force,
                    " to replace it"
                );
            }
        }
    }
    for (f, bytes) in files {
        write_atomic(f, bytes)?;
    }
    Ok(())
}

/// [`uav_env::write_atomic`] into `path`, creating its directory first, with an
/// `anyhow` error (the experiment's error type).
pub fn write_atomic(path: &Path, bytes: &[u8]) -> anyhow::Result<()> {
    create_parent(path)?;
    Ok(uav_env::write_atomic(path, bytes)?)
}

/// Creates the directory `path` goes in, if it has one.
pub fn create_parent(path: &Path) -> anyhow::Result<()> {
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir)
            .map_err(|e| anyhow::anyhow!("creating {}: {e}", dir.display()))?;
    }
    Ok(())
}

/// [`remove_stale_temps`] in `root` and every directory below it: what killed writers
/// left anywhere in an output tree (temporary files of live processes stay). A missing
/// `root` has none.
pub fn remove_stale_temps_under(root: &Path) -> anyhow::Result<()> {
    let mut stack = vec![root.to_path_buf()];
    while let Some(dir) = stack.pop() {
        remove_stale_temps(&dir)?;
        if let Ok(entries) = std::fs::read_dir(&dir) {
            stack.extend(
                entries
                    .flatten()
                    .filter(|e| e.file_type().is_ok_and(|t| t.is_dir()))
                    .map(|e| e.path()),
            );
        }
    }
    Ok(())
}
