//! Paths read from files (a manifest's `file` entries, a run's `state/LATEST`, a plan's
//! inputs and outputs) must stay inside the directory they belong to: a shared collection
//! or run directory never makes the tools read or write elsewhere. [`inside`] is the one
//! check every such path goes through.

use std::path::{Component, Path, PathBuf};

use crate::error::{Error, Result};

/// `dir/rel`, where `rel` comes from a file (`what` names the field in errors): refused
/// when `rel` is empty, absolute, holds a `..` (or a drive prefix), or when an existing
/// part of it is a symlink that resolves outside `dir`.
pub fn inside(dir: &Path, rel: &str, what: &str) -> Result<PathBuf> {
    let refuse = |why: &str| Error::Config {
        field: "path",
        value: format!("{what} = {}", excerpt(rel)),
        allowed: format!("a relative path inside {} ({why})", dir.display()),
    };
    if rel.is_empty() {
        return Err(refuse("it is empty"));
    }
    let p = Path::new(rel);
    for c in p.components() {
        match c {
            Component::Normal(_) | Component::CurDir => {}
            Component::ParentDir => return Err(refuse("`..` leaves the directory")),
            Component::RootDir | Component::Prefix(_) => {
                return Err(refuse("an absolute path leaves the directory"));
            }
        }
    }
    let joined = dir.join(p);
    // A symlink inside the directory may still point out of it: compare the resolved
    // paths of the longest existing prefix.
    if let Ok(root) = dir.canonicalize() {
        let mut probe = joined.clone();
        loop {
            if probe.symlink_metadata().is_ok() {
                if let Ok(real) = probe.canonicalize()
                    && !real.starts_with(&root)
                {
                    return Err(refuse("a symlink in it leads out of the directory"));
                }
                break;
            }
            if !probe.pop() || probe == dir {
                break;
            }
        }
    }
    Ok(joined)
}

/// `s` cut to a short excerpt for an error message.
fn excerpt(s: &str) -> String {
    const MAX: usize = 120;
    if s.chars().count() <= MAX {
        format!("{s:?}")
    } else {
        let head: String = s.chars().take(MAX).collect();
        format!("{head:?}… ({} characters)", s.chars().count())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn paths_from_files_stay_inside_their_directory() {
        let d = tempfile::tempdir().unwrap();
        let dir = d.path();
        std::fs::create_dir(dir.join("train")).unwrap();
        assert_eq!(
            inside(dir, "train/a.mcap", "file").unwrap(),
            dir.join("train/a.mcap")
        );
        for bad in ["", "../x", "train/../../x", "/etc/passwd", "a/../../b"] {
            let e = inside(dir, bad, "`train[0].file`").unwrap_err().to_string();
            assert!(e.contains("`train[0].file`"), "{bad}: {e}");
        }
        #[cfg(unix)]
        {
            std::os::unix::fs::symlink("/etc", dir.join("out")).unwrap();
            let e = inside(dir, "out/passwd", "file").unwrap_err().to_string();
            assert!(e.contains("symlink"), "{e}");
            std::os::unix::fs::symlink(dir.join("train"), dir.join("in")).unwrap();
            assert!(inside(dir, "in/a.mcap", "file").is_ok());
        }
    }
}
