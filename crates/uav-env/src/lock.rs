//! The exclusive lock a collection writer holds on its directory (`DIR/.collect.lock`),
//! shared by `mcqr-cli collect` and the Python writers, so that no two writers — whichever
//! front started them — write into one collection at once.

use std::path::{Path, PathBuf};

use crate::error::{Error, Result};

/// The lock file of collection `dir`.
pub const LOCK_FILE: &str = ".collect.lock";

/// An exclusive lock on a collection directory, released when dropped or when the process
/// ends (even by a kill).
#[derive(Debug)]
pub struct CollectLock {
    _file: std::fs::File,
    path: PathBuf,
}

impl CollectLock {
    /// Creates `dir` if needed and takes its lock; `flag` names the directory's setting in
    /// the error (`--out`, `out`). Fails at once, naming the lock file, when another
    /// writer holds it.
    pub fn acquire(dir: &Path, flag: &str) -> Result<Self> {
        let io = |path: &Path| {
            let path = path.display().to_string();
            move |source| Error::Io { path, source }
        };
        std::fs::create_dir_all(dir).map_err(io(dir))?;
        let path = dir.join(LOCK_FILE);
        let file = crate::textfile::open_lock(&path, &format!("lock file of {flag}"))?;
        match file.try_lock() {
            Ok(()) => Ok(Self { _file: file, path }),
            Err(std::fs::TryLockError::WouldBlock) => Err(Error::Locked {
                message: format!(
                    "{flag} {}: another collect is writing into it (it holds {}); wait for it or choose another {flag}",
                    dir.display(),
                    path.display()
                ),
            }),
            Err(std::fs::TryLockError::Error(e)) => Err(io(&path)(e)),
        }
    }

    /// The lock file.
    pub fn path(&self) -> &Path {
        &self.path
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_second_writer_is_refused_while_the_first_holds_the_lock() {
        let d = tempfile::tempdir().unwrap();
        let first = CollectLock::acquire(d.path(), "--out").unwrap();
        let e = CollectLock::acquire(d.path(), "out")
            .unwrap_err()
            .to_string();
        assert!(e.contains("another collect is writing into it"), "{e}");
        drop(first);
        assert!(CollectLock::acquire(d.path(), "--out").is_ok());
    }
}
