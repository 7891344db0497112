//! Running the tasks of a sweep: each into `tasks/NNNN.tmp-PID/`, renamed to `tasks/NNNN/`
//! when complete with a `done.json` marker; a lock file per running task; a failure recorded
//! in `tasks/NNNN.failed.json`. A complete task does nothing when run again. A pile task
//! checkpoints into its tmp directory like `gmlg pile` does (when it starts, when its warm-up
//! ends, every [`CHECKPOINT_EVERY`], and when a signal stops it): the next attempt continues
//! from that checkpoint, so a Slurm time limit (SIGTERM) or a kill loses at most a minute.

use super::{Done, Sweep, Task, TaskState, hex};
use crate::engine::Rules;
use crate::error::{ErrorKind, GmlgError};
use crate::experiments::checkpoint::{Checkpoint, read_checkpoint};
use crate::experiments::driver::{CHECKPOINT_EVERY, RunOptions, run_pile};
use crate::experiments::silo::{run_silo_observed, write_outputs};
use crate::io::lock::{Lock, Refused, hostname, slurm_job};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::time::{Instant, SystemTime, UNIX_EPOCH};

/// The completion marker of a task's directory.
pub const DONE: &str = "done.json";
/// The task line and sweep id, in a task's directory.
pub const TASK: &str = "task.json";

/// The completion marker `tasks/NNNN/done.json`.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct DoneMarker {
    pub sweep_id: String,
    pub task: usize,
    /// Hash of the canonical task line.
    pub task_hash: String,
    pub gmlg_version: String,
    pub host: String,
    pub pid: u32,
    pub slurm_job: Option<String>,
    pub finished_unix_ms: u64,
    pub wall_seconds: f64,
    /// Every output file of the task (name → size and FNV-1a 64 hash), checked before the
    /// task counts as done (absent in markers of older versions: not checked).
    #[serde(default, skip_serializing_if = "std::collections::BTreeMap::is_empty")]
    pub files: std::collections::BTreeMap<String, FileSum>,
}

/// A file's size and FNV-1a 64 hash (16 hex digits), as `done.json` records them.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct FileSum {
    pub bytes: u64,
    pub fnv: String,
}

impl FileSum {
    pub fn of(bytes: &[u8]) -> FileSum {
        FileSum {
            bytes: bytes.len() as u64,
            fnv: format!("{:016x}", crate::ruleset::tables::fnv1a(bytes)),
        }
    }

    /// The sum of the file at `path`.
    pub fn of_file(path: &Path) -> std::io::Result<FileSum> {
        std::fs::read(path).map(|b| FileSum::of(&b))
    }
}

/// The sums of every file in a finished task directory (`done.json` aside).
fn file_sums(dir: &Path) -> Result<std::collections::BTreeMap<String, FileSum>, GmlgError> {
    let io = |e| GmlgError::io(format!("reading {}", dir.display()), e);
    let mut out = std::collections::BTreeMap::new();
    for e in std::fs::read_dir(dir).map_err(io)? {
        let e = e.map_err(io)?;
        let name = e.file_name().to_string_lossy().to_string();
        if name == DONE || !e.file_type().map_err(io)?.is_file() {
            continue;
        }
        out.insert(name, FileSum::of_file(&e.path()).map_err(io)?);
    }
    Ok(out)
}

/// The failure record `tasks/NNNN.failed.json`.
#[derive(Clone, Debug, serde::Serialize, serde::Deserialize)]
pub struct FailedMarker {
    pub sweep_id: String,
    pub task: usize,
    pub task_hash: String,
    pub error: String,
    pub host: String,
    pub pid: u32,
    pub slurm_job: Option<String>,
    pub failed_unix_ms: u64,
}

fn now_ms() -> u64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0, |d| d.as_millis() as u64)
}

/// What [`Sweep::run_task`] did.
#[derive(Clone, Debug, PartialEq)]
pub enum TaskOutcome {
    /// Ran and completed in this many seconds.
    Ran(f64),
    /// Was complete already; nothing done.
    Skipped,
    /// Stopped by the caller's flag (a signal) before it completed: a pile task left its
    /// checkpoint in this tmp directory, where the next attempt continues; a silo task (short,
    /// no checkpoint) left nothing.
    Stopped(Option<PathBuf>),
}

impl Sweep {
    /// Take task `n`'s lock (`tasks/NNNN.lock`), held while it runs.
    fn take_lock(&self, n: usize) -> Result<Lock, GmlgError> {
        let p = self.lock_path(n);
        Lock::take(&p).map_err(|r| match r {
            Refused::Held(h) => ErrorKind::Busy {
                task: n,
                holder: h.map_or_else(|| "an unreadable lock".into(), |l| l.describe()),
                lock: p.clone(),
            }
            .into(),
            Refused::Io(e) => GmlgError::io(format!("creating {}", p.display()), e),
        })
    }

    /// A sweep planned under another random-number scheme is not run at all: its tasks would
    /// draw other numbers than the ones already done.
    pub fn check_scheme(&self) -> Result<(), GmlgError> {
        let scheme = crate::engine::rng::RANDOM_SCHEME;
        if self.header.random_scheme == scheme {
            return Ok(());
        }
        Err(GmlgError::input(
            self.dir.join(super::MANIFEST),
            format!(
                "the sweep was planned with random-number scheme {} (gmlg {}), this gmlg {} draws with scheme {scheme}: finish it with the gmlg that planned it, or plan it again",
                self.header.random_scheme,
                self.header.gmlg_version,
                crate::VERSION
            ),
        ))
    }

    /// Run task `n` into `tasks/NNNN/` unless it is complete, continuing an interrupted
    /// attempt's checkpoint if one is left. `on_grain` is called once per measured (pile) or
    /// poured (silo) grain; `stop` set ends the task early ([`TaskOutcome::Stopped`]). A
    /// failure is recorded in `tasks/NNNN.failed.json`.
    pub fn run_task(
        &self,
        n: usize,
        on_grain: &(dyn Fn() + Sync),
        stop: &AtomicBool,
    ) -> Result<TaskOutcome, GmlgError> {
        self.check_index(n)?;
        self.check_scheme()?;
        match self.done_state(n) {
            Ok(Done::Yes) => return Ok(TaskOutcome::Skipped),
            Err(why) => return Err(GmlgError::input(self.task_dir(n), why)),
            // Damaged output is redone like missing output (it is removed below).
            Ok(Done::No | Done::Damaged(_)) => {}
        }
        let tasks = self.dir.join("tasks");
        std::fs::create_dir_all(&tasks)
            .map_err(|e| GmlgError::io(format!("creating {}", tasks.display()), e))?;
        let _lock = self.take_lock(n)?;
        // Someone may have finished it between the check and the lock.
        if let Ok(Done::Yes) = self.done_state(n) {
            return Ok(TaskOutcome::Skipped);
        }
        let prefix = format!("{n:04}.tmp-");
        let tmp = tasks.join(format!("{prefix}{}", std::process::id()));
        let resume = self.take_over(n, &tasks, &prefix, &tmp)?;
        let t0 = Instant::now();
        let result = self
            .execute(n, &tmp, on_grain, stop, resume)
            .and_then(|complete| {
                if !complete {
                    return Ok(None);
                }
                let secs = t0.elapsed().as_secs_f64();
                let marker = DoneMarker {
                    sweep_id: self.header.sweep_id.clone(),
                    task: n,
                    task_hash: self.task_hash(n),
                    gmlg_version: crate::VERSION.into(),
                    host: hostname(),
                    pid: std::process::id(),
                    slurm_job: slurm_job(),
                    finished_unix_ms: now_ms(),
                    wall_seconds: secs,
                    files: file_sums(&tmp)?,
                };
                crate::io::write_atomic(
                    &tmp.join(DONE),
                    serde_json::to_string_pretty(&marker)
                        .expect("marker")
                        .as_bytes(),
                )?;
                let fin = self.task_dir(n);
                if fin.exists() {
                    // Incomplete or damaged output of an earlier attempt.
                    std::fs::remove_dir_all(&fin)
                        .map_err(|e| GmlgError::io(format!("removing {}", fin.display()), e))?;
                }
                std::fs::rename(&tmp, &fin).map_err(|e| {
                    GmlgError::io(
                        format!("renaming {} to {}", tmp.display(), fin.display()),
                        e,
                    )
                })?;
                Ok(Some(secs))
            });
        match result {
            Ok(Some(secs)) => {
                let _ = std::fs::remove_file(self.failed_path(n));
                Ok(TaskOutcome::Ran(secs))
            }
            Ok(None) => {
                if tmp
                    .join(crate::experiments::checkpoint::CHECKPOINT)
                    .is_file()
                {
                    return Ok(TaskOutcome::Stopped(Some(tmp)));
                }
                let _ = std::fs::remove_dir_all(&tmp);
                Ok(TaskOutcome::Stopped(None))
            }
            Err(e) => {
                let _ = std::fs::remove_dir_all(&tmp);
                let msg = e.to_string();
                let f = FailedMarker {
                    sweep_id: self.header.sweep_id.clone(),
                    task: n,
                    task_hash: self.task_hash(n),
                    error: msg.clone(),
                    host: hostname(),
                    pid: std::process::id(),
                    slurm_job: slurm_job(),
                    failed_unix_ms: now_ms(),
                };
                let _ = crate::io::write_atomic(
                    &self.failed_path(n),
                    serde_json::to_string_pretty(&f).expect("failed").as_bytes(),
                );
                Err(ErrorKind::TaskFailed { task: n, msg }.into())
            }
        }
    }

    /// With the task's lock held: the checkpoint of an interrupted attempt at task `n` (its tmp
    /// directory renamed to `tmp`), if one is left and belongs to this task; every other tmp
    /// directory of the task is a leftover and removed.
    fn take_over(
        &self,
        n: usize,
        tasks: &Path,
        prefix: &str,
        tmp: &Path,
    ) -> Result<Option<Checkpoint>, GmlgError> {
        let mut resume = None;
        let Ok(rd) = std::fs::read_dir(tasks) else {
            return Ok(None);
        };
        let (cfg, params) = (self.tasks[n].pile_config(), self.tasks[n].params());
        let ours = |c: &Checkpoint| Some(&c.cfg) == cfg.as_ref() && c.params == params;
        for e in rd.flatten() {
            if !e.file_name().to_string_lossy().starts_with(prefix) {
                continue;
            }
            match read_checkpoint(&e.path()) {
                Ok(c) if resume.is_none() && ours(&c) => {
                    if e.path() != tmp {
                        std::fs::rename(e.path(), tmp).map_err(|err| {
                            GmlgError::io(
                                format!("renaming {} to {}", e.path().display(), tmp.display()),
                                err,
                            )
                        })?;
                    }
                    resume = Some(c);
                }
                _ => {
                    let _ = std::fs::remove_dir_all(e.path());
                }
            }
        }
        Ok(resume)
    }

    /// Run task `n` into `out` (empty, or holding the checkpoint `resume` of an interrupted
    /// attempt). Returns whether it completed (false: `stop` ended it).
    fn execute(
        &self,
        n: usize,
        out: &Path,
        on_grain: &(dyn Fn() + Sync),
        stop: &AtomicBool,
        resume: Option<Checkpoint>,
    ) -> Result<bool, GmlgError> {
        let task = &self.tasks[n];
        std::fs::create_dir_all(out)
            .map_err(|e| GmlgError::io(format!("creating {}", out.display()), e))?;
        let rules_dir = self.header.rules_dir.as_ref().map(PathBuf::from);
        let rules = Rules::load(rules_dir.as_deref(), task.params())?;
        let rh = hex(rules.set.rules_hash());
        if rh != self.header.rules_hash {
            return Err(GmlgError::input(
                self.dir.join(super::MANIFEST),
                format!(
                    "the sweep was planned with rules {} but this gmlg ({}) has rules {rh}: run it with the gmlg that planned it (version {})",
                    self.header.rules_hash,
                    crate::VERSION,
                    self.header.gmlg_version
                ),
            ));
        }
        let info = serde_json::json!({
            "sweep_id": self.header.sweep_id, "task": task,
        });
        crate::io::write_file(
            &out.join(TASK),
            serde_json::to_string_pretty(&info)
                .expect("json")
                .as_bytes(),
        )?;
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(1)
            .build()
            .map_err(|e| GmlgError::io("starting a thread pool", std::io::Error::other(e)))?;
        match task {
            Task::Pile(t) => {
                let opts = RunOptions {
                    cfg: task.pile_config().expect("a pile"),
                    grains: t.grains,
                    warmup: t.warmup,
                    out: out.to_path_buf(),
                    checkpoint_every: CHECKPOINT_EVERY,
                    rules_dir,
                    threads: 1,
                };
                let s = pool.install(|| {
                    let progress = |_d: u64, _t: u64, warming: bool| {
                        if !warming {
                            on_grain()
                        }
                    };
                    run_pile(&opts, &rules, resume, stop, &progress)
                })?;
                Ok(!s.interrupted)
            }
            Task::Silo(_) => {
                let cfg = task.silo_config().expect("a silo");
                let t0 = Instant::now();
                let (w, samples) = pool.install(|| {
                    run_silo_observed(
                        &cfg,
                        &rules,
                        &|_| on_grain(),
                        stop,
                        &mut crate::record::observer::NoObserver,
                    )
                })?;
                if stop.load(Ordering::Relaxed) {
                    return Ok(false);
                }
                write_outputs(out, &cfg, &rules, &w, &samples, t0.elapsed().as_secs_f64())?;
                Ok(true)
            }
        }
    }

    /// Run every unfinished task here, `jobs` at once (each on one thread). Tasks that run
    /// elsewhere are left alone; `stop` set stops the running tasks (see [`Sweep::run_task`])
    /// and starts no more. Returns the failures (task, error) and how many ran.
    pub fn run_local(
        &self,
        jobs: usize,
        on_grain: &(dyn Fn() + Sync),
        on_task: &(dyn Fn(usize, &Result<TaskOutcome, GmlgError>) + Sync),
        stop: &AtomicBool,
    ) -> Result<LocalReport, GmlgError> {
        self.check_scheme()?;
        let states = self.status();
        self.check_foreign(&states)?;
        let pending: Vec<usize> = states
            .iter()
            .enumerate()
            .filter(|(_, s)| s.pending())
            .map(|(n, _)| n)
            .collect();
        let running_elsewhere = states
            .iter()
            .filter(|s| matches!(s, TaskState::Running(_)))
            .count();
        let next = AtomicUsize::new(0);
        let results = std::sync::Mutex::new(Vec::new());
        std::thread::scope(|sc| {
            for _ in 0..jobs.max(1).min(pending.len().max(1)) {
                sc.spawn(|| {
                    while !stop.load(Ordering::Relaxed) {
                        let i = next.fetch_add(1, Ordering::Relaxed);
                        let Some(&n) = pending.get(i) else { break };
                        let r = self.run_task(n, on_grain, stop);
                        on_task(n, &r);
                        results.lock().expect("results").push((n, r));
                    }
                });
            }
        });
        let mut rep = LocalReport {
            pending: pending.len(),
            running_elsewhere,
            ..Default::default()
        };
        let mut results = results.into_inner().expect("results");
        results.sort_by_key(|(n, _)| *n);
        for (n, r) in results {
            match r {
                Ok(TaskOutcome::Ran(_)) => rep.ran += 1,
                Ok(TaskOutcome::Skipped) => rep.skipped += 1,
                Ok(TaskOutcome::Stopped(left)) => rep.stopped.push((n, left)),
                // Taken by another runner between the status and the lock: not a failure.
                Err(e) if matches!(e.kind(), ErrorKind::Busy { .. }) => rep.running_elsewhere += 1,
                Err(e) => rep.failed.push((n, e.to_string())),
            }
        }
        Ok(rep)
    }

    /// Total grains (measured, or poured) of the given tasks: the size of a progress bar.
    pub fn grains_of(&self, tasks: &[usize]) -> u64 {
        tasks.iter().map(|&n| self.tasks[n].grains()).sum()
    }
}

/// What [`Sweep::run_local`] did.
#[derive(Clone, Debug, Default)]
pub struct LocalReport {
    /// Unfinished tasks found at the start.
    pub pending: usize,
    pub ran: usize,
    /// Finished by someone else meanwhile.
    pub skipped: usize,
    pub running_elsewhere: usize,
    pub failed: Vec<(usize, String)>,
    /// Stopped by the flag before they completed, with the directory of a pile task's
    /// checkpoint.
    pub stopped: Vec<(usize, Option<PathBuf>)>,
}

/// Run task `n` of the sweep in `dir` to completion (see [`Sweep::run_task`]).
pub fn run_task(dir: &Path, n: usize) -> Result<TaskOutcome, GmlgError> {
    Sweep::load(dir)?.run_task(n, &|| {}, &AtomicBool::new(false))
}
