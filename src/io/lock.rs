//! Lock files: one run per output directory (`DIR/.gmlg.lock`) and one runner per sweep task
//! (`tasks/NNNN.lock`). A lock is created exclusively and holds its owner ([`LockInfo`]: pid,
//! host, Slurm job); it is refused to a second owner, `--force` or not, while the first lives.
//! A lock left by a killed process of this host names a pid that is gone: it is stale and taken
//! over. A lock of another host (a shared file system) is taken as live (its pid says nothing
//! here) unless it names a Slurm job that `squeue` no longer lists.

use crate::error::{GmlgError, OutputProblem};
use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::{Duration, SystemTime, UNIX_EPOCH};

/// The lock file's name inside an output directory.
pub const LOCK: &str = ".gmlg.lock";

/// Who holds a lock, as its file records it.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct LockInfo {
    pub pid: u32,
    pub host: String,
    pub slurm_job: Option<String>,
    pub started_unix_ms: u64,
}

impl LockInfo {
    /// This process.
    pub fn this_process() -> LockInfo {
        LockInfo {
            pid: std::process::id(),
            host: hostname(),
            slurm_job: slurm_job(),
            started_unix_ms: now_ms(),
        }
    }

    /// "pid P on HOST[, Slurm job J]", for messages.
    pub fn describe(&self) -> String {
        match &self.slurm_job {
            Some(j) => format!("pid {} on {}, Slurm job {}", self.pid, self.host, j),
            None => format!("pid {} on {}", self.pid, self.host),
        }
    }

    /// Whether the holder still runs: by pid on this host, by `squeue` for a Slurm job on
    /// another host, assumed so otherwise.
    pub fn live(&self) -> bool {
        if self.host == hostname() {
            return pid_alive(self.pid);
        }
        match &self.slurm_job {
            Some(j) => match std::process::Command::new("squeue")
                .args(["-h", "-j", j, "-o", "%T"])
                .output()
            {
                Ok(o) => {
                    o.status.success() && !String::from_utf8_lossy(&o.stdout).trim().is_empty()
                }
                Err(_) => true,
            },
            None => true,
        }
    }

    /// The holder recorded in the lock file `path`, if it is readable.
    pub fn read(path: &Path) -> Option<LockInfo> {
        let text = std::fs::read_to_string(path).ok()?;
        serde_json::from_str(&text).ok()
    }
}

/// Why a lock was not taken.
#[derive(Debug)]
pub enum Refused {
    /// A live process holds it (or a lock that stayed unreadable, `None`).
    Held(Option<LockInfo>),
    /// The lock file could not be created or written.
    Io(std::io::Error),
}

/// A held lock file, removed when dropped.
#[must_use = "the lock is held only while the guard lives"]
#[derive(Debug)]
pub struct Lock {
    path: PathBuf,
}

impl Lock {
    /// Create the lock file `path` for this process; a stale lock is removed and taken over.
    pub fn take(path: &Path) -> Result<Lock, Refused> {
        let me = serde_json::to_string(&LockInfo::this_process()).expect("lock info");
        // Three attempts: after removing a stale lock, and after waiting for one being written.
        for _ in 0..3 {
            match std::fs::OpenOptions::new()
                .write(true)
                .create_new(true)
                .open(path)
            {
                Ok(mut f) => {
                    // The guard first: a failed write still removes the file.
                    let lock = Lock {
                        path: path.to_path_buf(),
                    };
                    f.write_all(me.as_bytes())
                        .and_then(|()| f.sync_all())
                        .map_err(Refused::Io)?;
                    return Ok(lock);
                }
                Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => {
                    match LockInfo::read(path) {
                        Some(l) if l.live() => return Err(Refused::Held(Some(l))),
                        Some(_) => {
                            let _ = std::fs::remove_file(path);
                        }
                        // Being written this instant (or damaged: then it stays refused).
                        None => std::thread::sleep(Duration::from_millis(50)),
                    }
                }
                Err(e) => return Err(Refused::Io(e)),
            }
        }
        Err(Refused::Held(LockInfo::read(path)))
    }
}

impl Drop for Lock {
    fn drop(&mut self) {
        let _ = std::fs::remove_file(&self.path);
    }
}

/// The lock on an output directory, released when dropped.
#[must_use = "the directory is locked only while the guard lives"]
#[derive(Debug)]
pub struct DirLock {
    _lock: Lock,
}

impl DirLock {
    /// Lock `dir` (which must exist) for this process.
    pub fn acquire(dir: &Path) -> Result<DirLock, GmlgError> {
        let fail = |problem| GmlgError::output_dir(dir, problem);
        match Lock::take(&dir.join(LOCK)) {
            Ok(l) => Ok(DirLock { _lock: l }),
            Err(Refused::Held(h)) => Err(fail(in_use(h))),
            Err(Refused::Io(e)) => Err(fail(OutputProblem::NotWritable(e))),
        }
    }
}

fn in_use(h: Option<LockInfo>) -> OutputProblem {
    OutputProblem::InUse {
        holder: h.map_or_else(|| "an unreadable lock".into(), |l| l.describe()),
    }
}

/// Refuse `dir` if a live process holds its lock.
pub fn check_free(dir: &Path) -> Result<(), GmlgError> {
    match holder(dir) {
        Some(l) => Err(GmlgError::output_dir(dir, in_use(Some(l)))),
        None => Ok(()),
    }
}

/// The live holder of `dir`'s lock, if any (none: no lock, an unreadable one, or a stale one
/// whose process is gone).
pub fn holder(dir: &Path) -> Option<LockInfo> {
    LockInfo::read(&dir.join(LOCK)).filter(LockInfo::live)
}

fn now_ms() -> u64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0, |d| d.as_millis() as u64)
}

/// This host's name.
pub fn hostname() -> String {
    std::fs::read_to_string("/proc/sys/kernel/hostname")
        .ok()
        .map(|s| s.trim().to_string())
        .filter(|s| !s.is_empty())
        .or_else(|| std::env::var("HOSTNAME").ok())
        .unwrap_or_else(|| "unknown".into())
}

/// The Slurm job this process runs in (`ARRAYJOB_TASK` for array tasks), if any.
pub fn slurm_job() -> Option<String> {
    match (
        std::env::var("SLURM_ARRAY_JOB_ID"),
        std::env::var("SLURM_ARRAY_TASK_ID"),
    ) {
        (Ok(a), Ok(t)) => Some(format!("{a}_{t}")),
        _ => std::env::var("SLURM_JOB_ID").ok(),
    }
}

/// Whether a process of this host lives.
pub fn pid_alive(pid: u32) -> bool {
    let Ok(pid) = i32::try_from(pid) else {
        return false;
    };
    if pid <= 0 {
        return false;
    }
    // SAFETY: signal 0 sends nothing; it only asks whether the process exists.
    let sent = unsafe { libc::kill(pid, 0) } == 0;
    sent || std::io::Error::last_os_error().raw_os_error() == Some(libc::EPERM)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_held_lock_refuses_a_second_owner_and_a_dropped_stale_or_foreign_one_behaves() {
        let d = std::env::temp_dir().join(format!("gmlg-lock-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        let first = DirLock::acquire(&d).unwrap();
        assert_eq!(holder(&d).map(|l| l.pid), Some(std::process::id()));
        let e = DirLock::acquire(&d).unwrap_err().to_string();
        assert!(e.contains("in use by a running gmlg"), "{e}");
        assert!(e.contains(&format!("pid {}", std::process::id())), "{e}");
        drop(first);
        assert!(!d.join(LOCK).exists(), "released on drop");
        // A pid no process has (above the kernel's pid limit): stale, taken over.
        let mut dead = LockInfo::this_process();
        dead.pid = i32::MAX as u32;
        std::fs::write(d.join(LOCK), serde_json::to_string(&dead).unwrap()).unwrap();
        assert!(holder(&d).is_none());
        let again = DirLock::acquire(&d).unwrap();
        assert_eq!(holder(&d).map(|l| l.pid), Some(std::process::id()));
        drop(again);
        // The same pid on another host (no Slurm job to ask about) says nothing here: live.
        dead.host = format!("{}-elsewhere", hostname());
        dead.slurm_job = None;
        std::fs::write(d.join(LOCK), serde_json::to_string(&dead).unwrap()).unwrap();
        let e = DirLock::acquire(&d).unwrap_err().to_string();
        assert!(e.contains("-elsewhere"), "{e}");
        // A lock that stays unreadable is refused, not taken over.
        std::fs::write(d.join(LOCK), "12").unwrap();
        let e = DirLock::acquire(&d).unwrap_err().to_string();
        assert!(e.contains("unreadable lock"), "{e}");
        std::fs::remove_dir_all(&d).unwrap();
    }
}
