//! Files the experiment writes: every one through the project's one atomic write,
//! [`uav_env::write_atomic`] (temporary file in the same directory, fsync, rename).

use std::path::Path;

pub use uav_env::remove_stale_temps;

/// [`uav_env::write_atomic`] into `path`, creating its directory first, with an
/// `anyhow` error (the experiment's error type).
pub fn write_atomic(path: &Path, bytes: &[u8]) -> anyhow::Result<()> {
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir)
            .map_err(|e| anyhow::anyhow!("creating {}: {e}", dir.display()))?;
    }
    Ok(uav_env::write_atomic(path, bytes)?)
}
