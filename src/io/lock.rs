//! One run per output directory. A run holds `DIR/.gmlg.lock` (its pid, created exclusively)
//! while it writes; a second run, `--force` or not, is refused while that process lives. A lock
//! left by a killed run names a process that is gone: it is stale and taken over.

use crate::error::{GmlgError, OutputProblem};
use std::io::Write;
use std::path::{Path, PathBuf};

/// The lock file's name inside an output directory.
pub const LOCK: &str = ".gmlg.lock";

/// The lock on an output directory, released when dropped.
#[must_use = "the directory is locked only while the guard lives"]
#[derive(Debug)]
pub struct DirLock {
    path: PathBuf,
}

impl DirLock {
    /// Lock `dir` (which must exist) for this process.
    pub fn acquire(dir: &Path) -> Result<DirLock, GmlgError> {
        let path = dir.join(LOCK);
        let fail = |problem| GmlgError::output_dir(dir, problem);
        // Twice: the second attempt after removing a stale lock.
        for _ in 0..2 {
            match std::fs::OpenOptions::new()
                .write(true)
                .create_new(true)
                .open(&path)
            {
                Ok(mut f) => {
                    writeln!(f, "{}", std::process::id())
                        .map_err(|e| fail(OutputProblem::NotWritable(e)))?;
                    return Ok(DirLock { path });
                }
                Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => {
                    if let Some(pid) = holder(dir) {
                        return Err(fail(OutputProblem::InUse { pid }));
                    }
                    let _ = std::fs::remove_file(&path);
                }
                Err(e) => return Err(fail(OutputProblem::NotWritable(e))),
            }
        }
        Err(fail(OutputProblem::InUse {
            pid: holder(dir).unwrap_or(0),
        }))
    }
}

impl Drop for DirLock {
    fn drop(&mut self) {
        let _ = std::fs::remove_file(&self.path);
    }
}

/// The pid of a live process that holds `dir`'s lock, if any (none: no lock, an unreadable
/// one, or a stale one whose process is gone).
pub fn holder(dir: &Path) -> Option<u32> {
    let text = std::fs::read_to_string(dir.join(LOCK)).ok()?;
    let pid: i32 = text.trim().parse().ok().filter(|&p| p > 0)?;
    // SAFETY: signal 0 sends nothing; it only asks whether the process exists.
    let alive = unsafe { libc::kill(pid, 0) } == 0
        || std::io::Error::last_os_error().raw_os_error() == Some(libc::EPERM);
    alive.then_some(pid as u32)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_held_lock_refuses_a_second_owner_and_a_dropped_or_stale_one_does_not() {
        let d = std::env::temp_dir().join(format!("gmlg-lock-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        let first = DirLock::acquire(&d).unwrap();
        assert_eq!(holder(&d), Some(std::process::id()));
        let e = DirLock::acquire(&d).unwrap_err().to_string();
        assert!(e.contains("in use by a running gmlg"), "{e}");
        drop(first);
        assert!(!d.join(LOCK).exists(), "released on drop");
        // A pid no process has (above the kernel's pid limit): stale, taken over.
        std::fs::write(d.join(LOCK), "2147483647\n").unwrap();
        assert_eq!(holder(&d), None);
        let again = DirLock::acquire(&d).unwrap();
        assert_eq!(holder(&d), Some(std::process::id()));
        drop(again);
        std::fs::remove_dir_all(&d).unwrap();
    }
}
