//! Ensembles of pile and silo runs as a *sweep*: planned once into a manifest, run task by task
//! (on this machine or as a Slurm job array), resumable, and merged into one directory that a
//! later analysis reads directly.
//!
//! # Layout of a sweep directory
//!
//! ```text
//! DIR/manifest.jsonl              the plan: a header line, then one JSON task per line
//! DIR/tasks/0007/                 a finished task (renamed into place when complete):
//!     grains.csv run.json pile.png    (pile)  or  slope.csv angle.json silo.png (silo)
//!     task.json                   the task line and the sweep id
//!     done.json                   completion marker: sweep id, task, hash of the task line, host, time
//! DIR/tasks/0007.tmp-<pid>/       a task being written (renamed to tasks/0007 when complete;
//!                                  a stopped pile task's checkpoint, continued by the next run)
//! DIR/tasks/0007.lock             held while a task runs: pid, host, Slurm job
//! DIR/tasks/0007.failed.json      the error of the last failed attempt (removed on success)
//! DIR/slurm/array.sbatch          written by `gmlg sweep submit`, with merge.sbatch and logs/
//! DIR/merged/                     written by `gmlg sweep merge` (see below)
//! ```
//!
//! # The manifest
//!
//! Line 1 is the header, e.g.
//! `{"gmlg_sweep":1,"sweep_id":"…","master_seed":1,"gmlg_version":"0.1.0","rules_hash":"…","tasks":8}`;
//! every further line one task, numbered 0, 1, 2, … in order:
//! `{"kind":"pile","task":0,"run":0,"seed":…,"size":20,"p_mu":0.34,"p_k":0.5,"p_g":0.1,"grains":2000,"warmup":"auto","max_updates_per_grain":100000}`
//! or `{"kind":"silo","task":0,"run":0,"seed":…,"width":40,"p_mu":0.5,"p_k":0.5,"p_g":0.1,"grains":3000,"interval":10,"sample_every":10}` (plus `"extra_rows":N` when the silo has rows above its default box).
//! Unknown fields, missing fields, out-of-range values, a wrong numbering or a task count that
//! disagrees with the header are reported as `DIR/manifest.jsonl:LINE: message`.
//!
//! The seed of a task is `splitmix(master_seed ^ h)` with `h` a 64-bit hash of the task's
//! identity (kind, size or width, p_mu, p_k, p_g, run index), so it does not depend on the order
//! of the tasks or on which other sizes are in the sweep: adding runs keeps the old ones. The
//! sweep id is a hash of the master seed, the rules hash and every task line; `done.json`
//! records it with the hash of the task line, so output from another sweep (or from a task line
//! edited after it ran) is never taken for this one's.
//!
//! # Merged output
//!
//! ```text
//! DIR/merged/index.csv            one row per task: parameters, seed, output path, summary numbers
//! DIR/merged/index.json           the header, the same rows, and the groups
//! DIR/merged/pile/L20_pmu0.34/grains.csv   every run of (L, p_mu): columns task,run,seed then
//!                                          grains.csv's own (grain,mass,lifetime,outflow,…)
//! DIR/merged/silo/W40_pmu0.5/slope.csv     task,run,seed,grain,update,angle_deg
//! DIR/merged/silo/W40_pmu0.5/angles.csv    one row per run: the angles of angle.json
//! ```
//!
//! Output paths in the index are relative to the sweep directory, and the merged files hold no
//! timings, so merging the same manifest run anywhere gives byte-identical files. Within a
//! group every other parameter (p_k, p_g, grains, warm-up) is the same; `merge` refuses a
//! manifest where they differ.

pub mod manifest;
pub mod merge;
pub mod merged;
pub mod run;
pub mod slurm;

pub use manifest::{
    FORMAT, Header, Kind, MANIFEST, PileTask, PlanSpec, SiloTask, Task, plan, plan_tasks,
};
pub use run::{TaskOutcome, run_task};

use crate::engine::rng::splitmix;
use crate::error::GmlgError;
use crate::io::lock::{LockInfo, pid_alive};
use run::{DoneMarker, FailedMarker};
use std::collections::HashMap;
use std::path::{Path, PathBuf};

/// 64-bit FNV-1a, finished with splitmix: a stable hash of bytes for ids and markers.
pub fn hash64(bytes: &[u8]) -> u64 {
    let mut h: u64 = 0xcbf29ce484222325;
    for &b in bytes {
        h ^= b as u64;
        h = h.wrapping_mul(0x100000001b3);
    }
    splitmix(h)
}

fn hex(h: u64) -> String {
    format!("{h:016x}")
}

/// A loaded sweep: its directory, header and tasks.
#[derive(Clone, Debug)]
pub struct Sweep {
    pub dir: PathBuf,
    pub header: Header,
    pub tasks: Vec<Task>,
}

/// What one task is now.
#[derive(Clone, Debug, PartialEq)]
pub enum TaskState {
    Done,
    /// Someone runs it: who.
    Running(String),
    Missing,
    /// The last attempt failed: its error.
    Failed(String),
    /// Its output directory belongs to another sweep or another task line: why.
    Foreign(String),
    /// Marked done, but a file differs from what `done.json` recorded (truncated, cut
    /// mid-row, changed, missing): what. Rerun, never merged.
    Damaged(String),
    /// An attempt was stopped or killed and left a checkpoint, which the next attempt
    /// continues: where it is.
    Interrupted(String),
}

/// Whether a task's directory holds its finished output.
pub(crate) enum Done {
    Yes,
    No,
    /// Marked done, but its files do not match the marker: what differs.
    Damaged(String),
}

impl TaskState {
    /// Still to run: missing, failed, damaged, or interrupted.
    pub fn pending(&self) -> bool {
        matches!(
            self,
            TaskState::Missing
                | TaskState::Failed(_)
                | TaskState::Damaged(_)
                | TaskState::Interrupted(_)
        )
    }

    pub fn name(&self) -> &'static str {
        match self {
            TaskState::Done => "done",
            TaskState::Running(_) => "running",
            TaskState::Missing => "missing",
            TaskState::Failed(_) => "failed",
            TaskState::Foreign(_) => "foreign",
            TaskState::Damaged(_) => "damaged",
            TaskState::Interrupted(_) => "interrupted",
        }
    }
}

impl Sweep {
    /// Read and check `dir/manifest.jsonl`.
    pub fn load(dir: &Path) -> Result<Sweep, GmlgError> {
        let path = dir.join(MANIFEST);
        if !dir.is_dir() {
            let what = if dir.exists() {
                "a file, not a directory"
            } else {
                "no such directory"
            };
            return Err(GmlgError::input(
                dir,
                format!("{what} (a sweep directory is made by `gmlg sweep plan`)"),
            ));
        }
        let text = std::fs::read_to_string(&path).map_err(|e| {
            GmlgError::input(
                &path,
                format!(
                    "cannot read the manifest ({e}); is {} a sweep directory made by `gmlg sweep plan`?",
                    dir.display()
                ),
            )
        })?;
        let bad = |line: usize, msg: String| GmlgError::format(&path, line, msg);
        let mut lines = text.lines().enumerate().map(|(i, l)| (i + 1, l));
        let header: Header = match lines.next() {
            None => return Err(bad(1, "empty manifest: no header line".into())),
            Some((n, l)) => serde_json::from_str(l).map_err(|e| {
                bad(
                    n,
                    format!("not a gmlg sweep header: {}", strip_serde_position(&e)),
                )
            })?,
        };
        if header.gmlg_sweep != FORMAT {
            return Err(bad(
                1,
                format!(
                    "manifest format {} but this gmlg reads format {FORMAT}",
                    header.gmlg_sweep
                ),
            ));
        }
        let mut tasks: Vec<Task> = Vec::new();
        let mut last_line = 1;
        for (n, l) in lines {
            last_line = n;
            if l.trim().is_empty() {
                continue;
            }
            let t: Task = serde_json::from_str(l).map_err(|e| {
                bad(
                    n,
                    format!(
                        "not a task line: {} (a line is {{\"kind\":\"pile\"|\"silo\",\"task\":N,…}}; plan again with `gmlg sweep plan` rather than editing by hand)",
                        strip_serde_position(&e)
                    ),
                )
            })?;
            if t.index() != tasks.len() {
                return Err(bad(
                    n,
                    format!(
                        "task {} where task {} was expected (tasks are numbered 0, 1, 2, … in order)",
                        t.index(),
                        tasks.len()
                    ),
                ));
            }
            t.validate()
                .map_err(|e| bad(n, format!("task {}: {e}", t.index())))?;
            tasks.push(t);
        }
        if tasks.len() != header.tasks {
            return Err(bad(
                last_line,
                format!(
                    "the header announces {} tasks but the manifest holds {} (truncated or edited?)",
                    header.tasks,
                    tasks.len()
                ),
            ));
        }
        if tasks.is_empty() {
            return Err(bad(1, "no tasks".into()));
        }
        Ok(Sweep {
            dir: dir.to_path_buf(),
            header,
            tasks,
        })
    }

    /// `tasks/NNNN` of task `n`.
    pub fn task_dir(&self, n: usize) -> PathBuf {
        self.dir.join("tasks").join(format!("{n:04}"))
    }
    pub(crate) fn lock_path(&self, n: usize) -> PathBuf {
        self.dir.join("tasks").join(format!("{n:04}.lock"))
    }
    pub(crate) fn failed_path(&self, n: usize) -> PathBuf {
        self.dir.join("tasks").join(format!("{n:04}.failed.json"))
    }
    /// Hash of task `n`'s canonical line.
    pub fn task_hash(&self, n: usize) -> String {
        hex(hash64(self.tasks[n].line().as_bytes()))
    }

    /// Check a task index; the message names the valid range.
    pub fn check_index(&self, n: usize) -> Result<(), GmlgError> {
        if n >= self.tasks.len() {
            return Err(GmlgError::input(
                &self.dir,
                format!(
                    "task {n} is out of range: this sweep has {} tasks, numbered 0..={}",
                    self.tasks.len(),
                    self.tasks.len() - 1
                ),
            ));
        }
        Ok(())
    }

    /// Whether `tasks/NNNN` is complete for this sweep: done, absent or incomplete, or damaged
    /// (a file differs from its marker); `Err` output of another sweep or another task line.
    pub(crate) fn done_state(&self, n: usize) -> Result<Done, String> {
        let d = self.task_dir(n);
        if !d.is_dir() {
            return Ok(Done::No);
        }
        let Some(m) = read_json_opt::<DoneMarker>(&d.join(run::DONE)) else {
            return Ok(Done::No);
        };
        if m.sweep_id != self.header.sweep_id {
            return Err(format!(
                "{} was written by sweep {}, but this manifest is sweep {}: it is output from a different sweep; move it away, or plan into a fresh directory",
                d.display(),
                m.sweep_id,
                self.header.sweep_id
            ));
        }
        if m.task != n || m.task_hash != self.task_hash(n) {
            return Err(format!(
                "{} was run from a different task line (the manifest was edited after it ran?); delete {} to redo task {n}",
                d.display(),
                d.display()
            ));
        }
        for (name, want) in &m.files {
            let p = d.join(name);
            let got = run::FileSum::of_file(&p);
            let why = match got {
                Err(e) => format!("{}: {e}", p.display()),
                Ok(g) if g.bytes != want.bytes => format!(
                    "{} holds {} bytes, done.json recorded {}",
                    p.display(),
                    g.bytes,
                    want.bytes
                ),
                Ok(g) if g.fnv != want.fnv => {
                    format!("{} changed since done.json recorded it", p.display())
                }
                Ok(_) => continue,
            };
            return Ok(Done::Damaged(format!("{why}; it will be rerun")));
        }
        Ok(Done::Yes)
    }

    /// The state of every task.
    pub fn status(&self) -> Vec<TaskState> {
        // tmp dirs by task, read once.
        let mut tmp: HashMap<usize, Vec<u32>> = HashMap::new();
        if let Ok(rd) = std::fs::read_dir(self.dir.join("tasks")) {
            for e in rd.flatten() {
                let name = e.file_name().to_string_lossy().to_string();
                if let Some((n, pid)) = name.split_once(".tmp-")
                    && let (Ok(n), Ok(pid)) = (n.parse::<usize>(), pid.parse::<u32>())
                {
                    tmp.entry(n).or_default().push(pid);
                }
            }
        }
        (0..self.tasks.len())
            .map(|n| match self.done_state(n) {
                Ok(Done::Yes) => TaskState::Done,
                Ok(Done::Damaged(why)) => TaskState::Damaged(why),
                Err(why) => TaskState::Foreign(why),
                Ok(Done::No) => {
                    if let Some(l) = LockInfo::read(&self.lock_path(n))
                        && l.live()
                    {
                        return TaskState::Running(l.describe());
                    }
                    if let Some(p) = tmp.get(&n).and_then(|v| v.iter().find(|&&p| pid_alive(p))) {
                        return TaskState::Running(format!(
                            "pid {p}, writing tasks/{n:04}.tmp-{p}"
                        ));
                    }
                    if let Some(at) = tmp
                        .get(&n)
                        .into_iter()
                        .flatten()
                        .find_map(|&p| self.interrupted(n, p))
                    {
                        return TaskState::Interrupted(at);
                    }
                    match read_json_opt::<FailedMarker>(&self.failed_path(n)) {
                        Some(f) if f.sweep_id == self.header.sweep_id => TaskState::Failed(f.error),
                        _ => TaskState::Missing,
                    }
                }
            })
            .collect()
    }

    /// Where the checkpoint an interrupted attempt (pid `pid`) at task `n` left stands, if it
    /// left one.
    fn interrupted(&self, n: usize, pid: u32) -> Option<String> {
        let rel = format!("tasks/{n:04}.tmp-{pid}");
        let dir = self.dir.join(&rel);
        if !dir
            .join(crate::experiments::checkpoint::CHECKPOINT)
            .is_file()
        {
            return None;
        }
        let at = match crate::experiments::checkpoint::read_checkpoint(&dir) {
            Err(_) => " (damaged: the next run starts again)".to_string(),
            Ok(c) => {
                match serde_json::from_value::<crate::experiments::driver::DriverState>(c.driver) {
                    Ok(s) if s.warming => format!(" in its warm-up (grain {})", s.warmup_grains),
                    Ok(s) => format!(" at grain {} of {}", s.measured, self.tasks[n].grains()),
                    Err(_) => String::new(),
                }
            }
        };
        Some(format!(
            "checkpoint{at} in {rel}; the next run continues it"
        ))
    }

    /// Refuse output of another sweep anywhere in `tasks/`.
    pub fn check_foreign(&self, states: &[TaskState]) -> Result<(), GmlgError> {
        match states.iter().find_map(|s| match s {
            TaskState::Foreign(why) => Some(why.clone()),
            _ => None,
        }) {
            Some(why) => Err(GmlgError::input(self.dir.join("tasks"), why)),
            None => Ok(()),
        }
    }
}

/// A JSON marker file, `None` when absent or unreadable (a marker being written, or left
/// half-written by a killed process, counts as absent).
fn read_json_opt<T: serde::de::DeserializeOwned>(p: &Path) -> Option<T> {
    std::fs::read(p)
        .ok()
        .and_then(|b| serde_json::from_slice(&b).ok())
}

fn strip_serde_position(e: &serde_json::Error) -> String {
    let s = e.to_string();
    match s.rfind(" at line ") {
        Some(i) => format!("{} (column {})", &s[..i], e.column()),
        None => s,
    }
}
