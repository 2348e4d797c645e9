//! Files the experiment writes: every one through the project's one atomic write,
//! [`uav_env::write_atomic`] (temporary file in the same directory, fsync, rename).

use std::path::Path;

pub use uav_env::remove_stale_temps;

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
