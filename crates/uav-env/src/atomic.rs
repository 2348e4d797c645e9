//! The project's one atomic file write: [`write_atomic`] (and its streaming form
//! [`write_atomic_with`]) and the clean-up of what a killed writer leaves,
//! [`remove_stale_temps`].
//!
//! A file is written into `DIR/.NAME.tmp-PID.K` (same directory, so the rename is atomic;
//! hidden; named after the writing process, K one per write), flushed, fsynced, then renamed over
//! `DIR/NAME`. A reader therefore sees either the old file or the whole new one, never a
//! prefix; an interrupted write leaves at most a temporary file, which
//! [`remove_stale_temps`] recognises by its name and removes once its process is gone.

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

use crate::error::{Error, Result};

/// `DIR/.NAME.tmp-PID` for `DIR/NAME`, PID this process.
pub fn temp_path(path: &Path) -> PathBuf {
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| "file".into());
    path.with_file_name(format!(".{name}.tmp-{}", std::process::id()))
}

/// The PID in a temporary name `.NAME.tmp-PID`, if `name` is one. A temporary name may
/// keep an extension after the PID (`.fig.tmp-PID.png`: the plotting backends pick the
/// format from it).
fn temp_pid(name: &str) -> Option<u32> {
    let rest = name.strip_prefix('.')?;
    let (_, pid) = rest.rsplit_once(".tmp-")?;
    let pid = pid.split_once('.').map_or(pid, |(pid, _)| pid);
    pid.parse().ok()
}

fn io_err(path: &Path, source: std::io::Error) -> Error {
    Error::Io {
        path: path.display().to_string(),
        source,
    }
}

/// Writes `bytes` to `path` atomically (temporary file in the same directory, fsync,
/// rename). The directory must exist (a missing one is an I/O error naming the path, not
/// silently created).
pub fn write_atomic(path: impl AsRef<Path>, bytes: &[u8]) -> Result<()> {
    write_atomic_with(path.as_ref(), |w| w.write_all(bytes))
}

/// [`write_atomic`] for a writer that streams: `fill` writes the contents into a
/// buffered file; on any error the temporary file is removed and `path` is untouched.
pub fn write_atomic_with(
    path: &Path,
    fill: impl FnOnce(&mut BufWriter<File>) -> std::io::Result<()>,
) -> Result<()> {
    // One temporary file per call: two threads of a process writing the same path side by
    // side must not share one (`.NAME.tmp-PID.K`; the PID still names its writer).
    static NEXT: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);
    let k = NEXT.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    let mut tmp = temp_path(path).into_os_string();
    tmp.push(format!(".{k}"));
    let tmp = PathBuf::from(tmp);
    let result = (|| -> std::io::Result<()> {
        let mut out = BufWriter::with_capacity(1 << 20, File::create(&tmp)?);
        fill(&mut out)?;
        let file = out.into_inner().map_err(|e| e.into_error())?;
        file.sync_all()?;
        drop(file);
        std::fs::rename(&tmp, path)
    })();
    if result.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    result.map_err(|e| io_err(path, e))
}

/// Whether process `pid` is alive. Where that cannot be told (no `/proc`), every process
/// counts as alive, so nothing that may still be written is removed. A zombie (killed, its
/// exit not yet collected: `/proc/PID` stays until its parent or init reaps it, which a
/// container's init may never do) writes nothing more, so it counts as dead.
fn process_alive(pid: u32) -> bool {
    if pid == std::process::id() {
        return true;
    }
    let proc = Path::new("/proc");
    if !proc.is_dir() {
        return true;
    }
    match std::fs::read_to_string(proc.join(pid.to_string()).join("stat")) {
        // `PID (COMM) STATE ...`: COMM may hold spaces and parentheses, STATE follows the last `)`.
        Ok(stat) => !stat
            .rsplit_once(')')
            .and_then(|(_, rest)| rest.split_whitespace().next())
            .is_some_and(|state| state == "Z" || state == "X"),
        Err(_) => proc.join(pid.to_string()).exists(),
    }
}

/// Removes the temporary files `.NAME.tmp-PID` in `dir` (not below it) whose process is
/// no longer running, and returns them. A missing `dir` has none. On systems without
/// `/proc` nothing is removed (a live writer cannot be told from a dead one).
pub fn remove_stale_temps(dir: impl AsRef<Path>) -> Result<Vec<PathBuf>> {
    let dir = dir.as_ref();
    let entries = match std::fs::read_dir(dir) {
        Ok(e) => e,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(Vec::new()),
        Err(e) => return Err(io_err(dir, e)),
    };
    let mut removed = Vec::new();
    for entry in entries {
        let entry = entry.map_err(|e| io_err(dir, e))?;
        let name = entry.file_name().to_string_lossy().into_owned();
        let Some(pid) = temp_pid(&name) else { continue };
        if process_alive(pid) || !entry.file_type().is_ok_and(|t| t.is_file()) {
            continue;
        }
        let path = entry.path();
        match std::fs::remove_file(&path) {
            Ok(()) => removed.push(path),
            // Removed meanwhile by someone else: fine.
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
            Err(e) => return Err(io_err(&path, e)),
        }
    }
    removed.sort();
    Ok(removed)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn writes_whole_file_and_leaves_no_temp() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("a.json");
        let e = write_atomic(dir.path().join("no/such/a.json"), b"x").unwrap_err();
        assert!(e.to_string().contains("no/such/a.json"), "{e}");
        write_atomic(&path, b"one").unwrap();
        write_atomic(&path, b"two").unwrap();
        assert_eq!(std::fs::read(&path).unwrap(), b"two");
        let names: Vec<_> = std::fs::read_dir(path.parent().unwrap())
            .unwrap()
            .map(|e| e.unwrap().file_name())
            .collect();
        assert_eq!(names, vec![std::ffi::OsString::from("a.json")]);
    }

    /// Threads of one process writing the same file at once each get their own temporary
    /// file: every write succeeds and the file is one of them, whole.
    #[test]
    fn concurrent_writes_of_one_file_do_not_collide() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("r.json");
        std::thread::scope(|s| {
            for k in 0..8u8 {
                let path = &path;
                s.spawn(move || {
                    for _ in 0..50 {
                        write_atomic(path, &[k; 64]).unwrap();
                    }
                });
            }
        });
        let b = std::fs::read(&path).unwrap();
        assert!(b.len() == 64 && b.iter().all(|&x| x == b[0]));
        let names: Vec<_> = std::fs::read_dir(dir.path())
            .unwrap()
            .flatten()
            .map(|e| e.file_name())
            .collect();
        assert_eq!(names, vec![std::ffi::OsString::from("r.json")]);
        // Its temporary names still name the writing process.
        assert_eq!(temp_pid(".r.json.tmp-12.3"), Some(12));
    }

    #[test]
    fn failed_fill_keeps_the_old_file() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("a.bin");
        write_atomic(&path, b"old").unwrap();
        let e = write_atomic_with(&path, |w| {
            w.write_all(b"partial")?;
            Err(std::io::Error::other("disk on fire"))
        })
        .unwrap_err();
        assert!(e.to_string().contains("a.bin") && e.to_string().contains("disk on fire"));
        assert_eq!(std::fs::read(&path).unwrap(), b"old");
        assert!(!temp_path(&path).exists());
    }

    #[test]
    #[cfg(target_os = "linux")]
    fn a_zombie_counts_as_dead() {
        // A child killed and not yet reaped stays in /proc as a zombie.
        let mut child = std::process::Command::new("sleep")
            .arg("30")
            .spawn()
            .unwrap();
        let pid = child.id();
        assert!(process_alive(pid));
        child.kill().unwrap();
        let zombie = (0..200).any(|_| {
            std::thread::sleep(std::time::Duration::from_millis(10));
            std::fs::read_to_string(format!("/proc/{pid}/stat")).is_ok_and(|s| s.contains(") Z"))
        });
        assert!(zombie, "the killed child became a zombie");
        assert!(!process_alive(pid), "a zombie writes nothing more");
        child.wait().unwrap();
        assert!(!process_alive(pid));
    }

    #[test]
    fn stale_temps_of_dead_processes_are_removed_live_ones_kept() {
        let dir = tempfile::tempdir().unwrap();
        let d = dir.path();
        // PID 0 is never a user process (no /proc/0); ours is alive.
        let dead = d.join(".x.mcap.tmp-0");
        let live = temp_path(&d.join("y.mcap"));
        let other = d.join("z.mcap.tmp-0"); // not hidden: not one of ours
        for p in [&dead, &live, &other] {
            std::fs::write(p, b"?").unwrap();
        }
        let removed = remove_stale_temps(d).unwrap();
        if Path::new("/proc").is_dir() {
            assert_eq!(removed, vec![dead.clone()]);
            assert!(!dead.exists());
        }
        assert!(live.exists() && other.exists());
        assert!(remove_stale_temps(d.join("missing")).unwrap().is_empty());
        assert_eq!(temp_pid(".a.tmp-12"), Some(12));
        assert_eq!(temp_pid(".a.tmp-x"), None);
        assert_eq!(temp_pid("a.tmp-1"), None);
        // A figure's temporary name keeps its extension last.
        assert_eq!(temp_pid(".fig1.tmp-34.png"), Some(34));
    }
}
