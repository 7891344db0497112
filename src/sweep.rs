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
//! DIR/tasks/0007.tmp-<pid>/       a task being written (renamed to tasks/0007 when complete)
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

use crate::driver::{RunOptions, Warmup, run_pile, write_atomic};
use crate::engine::rng::splitmix;
use crate::engine::rules::{Params, Rules};
use crate::error::GmlgError;
use crate::pile::{GrainRecord, PileConfig};
use crate::silo::SiloConfig;
use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

/// File name of the manifest inside a sweep directory.
pub const MANIFEST: &str = "manifest.jsonl";
/// Version of the manifest format (the header's `gmlg_sweep`).
pub const FORMAT: u32 = 1;

/// Errors of sweeps. [`SweepError::is_input`] tells bad input (the CLI exits 2) from failures.
#[derive(Debug, thiserror::Error)]
pub enum SweepError {
    /// A manifest line that makes no sense.
    #[error("{path}:{line}: {msg}")]
    Manifest {
        path: String,
        line: usize,
        msg: String,
    },
    /// Bad input other than the manifest: arguments, foreign output, missing tools.
    #[error("{0}")]
    Input(String),
    /// Another process runs this task.
    #[error(
        "task {task} is already running ({holder}); wait for it, or delete {lock} if that process is gone"
    )]
    Busy {
        task: usize,
        holder: String,
        lock: String,
    },
    /// A task ran and failed (recorded in `tasks/NNNN.failed.json`).
    #[error("task {task} failed: {msg}")]
    Failed { task: usize, msg: String },
    /// Not every task is done.
    #[error("{0}")]
    Incomplete(String),
    /// An outside tool (sbatch) failed.
    #[error("{0}")]
    Tool(String),
    #[error(transparent)]
    Gmlg(#[from] GmlgError),
}

impl SweepError {
    /// Bad input: a nonsense manifest, a wrong argument, foreign output, no `sbatch`.
    pub fn is_input(&self) -> bool {
        matches!(self, SweepError::Manifest { .. } | SweepError::Input(_))
    }
}

fn io_err(ctx: impl std::fmt::Display, e: std::io::Error) -> SweepError {
    SweepError::Gmlg(GmlgError::Io {
        context: ctx.to_string(),
        source: e,
    })
}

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

/// The manifest's first line.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Header {
    /// Manifest format version ([`FORMAT`]).
    pub gmlg_sweep: u32,
    pub sweep_id: String,
    pub master_seed: u64,
    /// Version of the gmlg that planned the sweep.
    pub gmlg_version: String,
    /// Hash of the rule tables the sweep was planned with; a run with other rules is refused.
    pub rules_hash: String,
    /// Rule directory (absolute), if not the built-in rules.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rules_dir: Option<String>,
    /// Number of task lines that follow.
    pub tasks: usize,
}

/// One half-pile run.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PileTask {
    pub task: usize,
    pub run: u32,
    pub seed: u64,
    pub size: usize,
    pub p_mu: f64,
    pub p_k: f64,
    pub p_g: f64,
    pub grains: u64,
    /// A number of grains or `auto`.
    pub warmup: String,
    pub max_updates_per_grain: u64,
}

/// One silo filling.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SiloTask {
    pub task: usize,
    pub run: u32,
    pub seed: u64,
    pub width: usize,
    pub p_mu: f64,
    pub p_k: f64,
    pub p_g: f64,
    pub grains: u64,
    pub interval: u64,
    pub sample_every: u64,
    /// Rows above the default silo box (`gmlg silo --extra-rows`): steady filling. Absent
    /// (0) in manifests of earlier versions.
    #[serde(default, skip_serializing_if = "is_zero")]
    pub extra_rows: usize,
}

fn is_zero(x: &usize) -> bool {
    *x == 0
}

/// A task line of the manifest.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(tag = "kind", rename_all = "lowercase")]
pub enum Task {
    Pile(PileTask),
    Silo(SiloTask),
}

/// Kind of the tasks of a plan.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Kind {
    Pile,
    Silo,
}

fn parse_warmup(s: &str) -> Option<Warmup> {
    match s {
        "auto" => Some(Warmup::Auto),
        n => n.parse().ok().map(Warmup::Grains),
    }
}

impl Task {
    pub fn index(&self) -> usize {
        match self {
            Task::Pile(t) => t.task,
            Task::Silo(t) => t.task,
        }
    }
    pub fn run(&self) -> u32 {
        match self {
            Task::Pile(t) => t.run,
            Task::Silo(t) => t.run,
        }
    }
    pub fn seed(&self) -> u64 {
        match self {
            Task::Pile(t) => t.seed,
            Task::Silo(t) => t.seed,
        }
    }
    pub fn params(&self) -> Params {
        let (p_k, p_mu, p_g) = match self {
            Task::Pile(t) => (t.p_k, t.p_mu, t.p_g),
            Task::Silo(t) => (t.p_k, t.p_mu, t.p_g),
        };
        Params { p_k, p_mu, p_g }
    }
    pub fn grains(&self) -> u64 {
        match self {
            Task::Pile(t) => t.grains,
            Task::Silo(t) => t.grains,
        }
    }
    pub fn kind_name(&self) -> &'static str {
        match self {
            Task::Pile(_) => "pile",
            Task::Silo(_) => "silo",
        }
    }
    /// A short human description: `pile L=20 p_mu=0.34 run 3`.
    pub fn describe(&self) -> String {
        match self {
            Task::Pile(t) => format!("pile L={} p_mu={} run {}", t.size, t.p_mu, t.run),
            Task::Silo(t) if t.extra_rows > 0 => format!(
                "silo W={} p_mu={} run {} ({} extra rows)",
                t.width, t.p_mu, t.run, t.extra_rows
            ),
            Task::Silo(t) => format!("silo W={} p_mu={} run {}", t.width, t.p_mu, t.run),
        }
    }
    /// The canonical task line (what `plan` writes and what `done.json` hashes).
    pub fn line(&self) -> String {
        serde_json::to_string(self).expect("task serializes")
    }
    /// What a run of this task is, independent of its position: the input of its seed.
    fn identity(&self) -> String {
        let p = self.params();
        match self {
            Task::Pile(t) => format!(
                "pile L={} p_mu={} p_k={} p_g={} run={}",
                t.size, p.p_mu, p.p_k, p.p_g, t.run
            ),
            Task::Silo(t) => format!(
                "silo W={} p_mu={} p_k={} p_g={} run={}",
                t.width, p.p_mu, p.p_k, p.p_g, t.run
            ),
        }
    }
    /// Check every value; the message names the field.
    pub fn validate(&self) -> Result<(), String> {
        let p = self.params();
        for (name, v) in [("p_k", p.p_k), ("p_mu", p.p_mu), ("p_g", p.p_g)] {
            if !(0.0..=1.0).contains(&v) {
                return Err(format!("{name} = {v} is not a probability in [0, 1]"));
            }
        }
        if self.grains() == 0 {
            return Err("grains = 0: a task must measure at least one grain".into());
        }
        match self {
            Task::Pile(t) => {
                if parse_warmup(&t.warmup).is_none() {
                    return Err(format!(
                        "warmup = {:?}: a number of grains or \"auto\"",
                        t.warmup
                    ));
                }
                self.pile_config().validate().map_err(|e| e.to_string())?;
            }
            Task::Silo(_) => self
                .silo_config()
                .expect("silo")
                .validate()
                .map_err(|e| e.to_string())?,
        }
        Ok(())
    }
    fn pile_config(&self) -> PileConfig {
        match self {
            Task::Pile(t) => {
                let mut c = PileConfig::new(t.size, t.seed);
                c.max_updates_per_grain = t.max_updates_per_grain;
                c
            }
            Task::Silo(_) => panic!("not a pile task"),
        }
    }
    fn silo_config(&self) -> Option<SiloConfig> {
        match self {
            Task::Silo(t) => {
                let mut c = SiloConfig::new(t.width, t.grains, t.seed);
                c.interval = t.interval;
                c.sample_every = t.sample_every;
                c.extra_rows = t.extra_rows;
                Some(c)
            }
            Task::Pile(_) => None,
        }
    }
}

/// What `gmlg sweep plan` asks for.
#[derive(Clone, Debug)]
pub struct PlanSpec {
    pub kind: Kind,
    /// Sizes L (pile) or widths (silo).
    pub sizes: Vec<usize>,
    pub p_mu: Vec<f64>,
    pub runs: u32,
    pub grains: u64,
    /// Pile warm-up: a number of grains or `auto`.
    pub warmup: String,
    pub p_k: f64,
    pub p_g: f64,
    pub master_seed: u64,
    pub max_updates_per_grain: u64,
    pub interval: u64,
    pub sample_every: u64,
    /// Silo: rows above the default box (steady filling).
    pub extra_rows: usize,
    pub rules_dir: Option<PathBuf>,
}

impl PlanSpec {
    /// A pile plan with the CLI's defaults.
    pub fn pile(sizes: Vec<usize>, p_mu: Vec<f64>, runs: u32, grains: u64) -> PlanSpec {
        PlanSpec {
            kind: Kind::Pile,
            sizes,
            p_mu,
            runs,
            grains,
            warmup: "auto".into(),
            p_k: 0.5,
            p_g: crate::engine::rules::DEFAULT_P_G,
            master_seed: 1,
            max_updates_per_grain: 100_000,
            interval: 10,
            sample_every: 10,
            extra_rows: 0,
            rules_dir: None,
        }
    }
}

fn load_rules(dir: Option<&Path>, params: Params) -> Result<Rules, GmlgError> {
    Rules::load(dir, params)
}

/// The header and tasks of a plan (nothing written).
pub fn plan_tasks(spec: &PlanSpec) -> Result<(Header, Vec<Task>), SweepError> {
    let what = if spec.kind == Kind::Pile {
        "--sizes"
    } else {
        "--width"
    };
    if spec.sizes.is_empty() {
        return Err(SweepError::Input(format!(
            "{what}: give at least one value"
        )));
    }
    if spec.p_mu.is_empty() {
        return Err(SweepError::Input("--pmu: give at least one value".into()));
    }
    for (i, a) in spec.sizes.iter().enumerate() {
        if spec.sizes[..i].contains(a) {
            return Err(SweepError::Input(format!("{what}: {a} is listed twice")));
        }
    }
    for (i, a) in spec.p_mu.iter().enumerate() {
        if spec.p_mu[..i].contains(a) {
            return Err(SweepError::Input(format!("--pmu: {a} is listed twice")));
        }
    }
    if spec.runs == 0 {
        return Err(SweepError::Input("--runs 0: at least one run".into()));
    }
    let mut tasks = Vec::new();
    for &size in &spec.sizes {
        for &p_mu in &spec.p_mu {
            for run in 0..spec.runs {
                let task = tasks.len();
                let mut t = match spec.kind {
                    Kind::Pile => Task::Pile(PileTask {
                        task,
                        run,
                        seed: 0,
                        size,
                        p_mu,
                        p_k: spec.p_k,
                        p_g: spec.p_g,
                        grains: spec.grains,
                        warmup: spec.warmup.clone(),
                        max_updates_per_grain: spec.max_updates_per_grain,
                    }),
                    Kind::Silo => Task::Silo(SiloTask {
                        task,
                        run,
                        seed: 0,
                        width: size,
                        p_mu,
                        p_k: spec.p_k,
                        p_g: spec.p_g,
                        grains: spec.grains,
                        interval: spec.interval,
                        sample_every: spec.sample_every,
                        extra_rows: spec.extra_rows,
                    }),
                };
                let seed = splitmix(spec.master_seed ^ hash64(t.identity().as_bytes()));
                match &mut t {
                    Task::Pile(p) => p.seed = seed,
                    Task::Silo(s) => s.seed = seed,
                }
                if let Err(m) = t.validate() {
                    let m = m
                        .replace("grains = 0", "--grains 0")
                        .replace("warmup = ", "--warmup ");
                    return Err(SweepError::Input(m));
                }
                tasks.push(t);
            }
        }
    }
    let rules_dir = match &spec.rules_dir {
        Some(d) => Some(
            std::fs::canonicalize(d)
                .map_err(|e| SweepError::Input(format!("--rules {}: {e}", d.display())))?,
        ),
        None => None,
    };
    let rules = load_rules(rules_dir.as_deref(), tasks[0].params()).map_err(|e| match e {
        GmlgError::Rules(_) => SweepError::Input(format!(
            "--rules: {}",
            e.to_string().lines().take(2).collect::<Vec<_>>().join(" ")
        )),
        e => SweepError::Gmlg(e),
    })?;
    let rules_hash = hex(rules.set.rules_hash());
    let mut h = format!("{}\n{}\n", spec.master_seed, rules_hash);
    for t in &tasks {
        h.push_str(&t.line());
        h.push('\n');
    }
    let header = Header {
        gmlg_sweep: FORMAT,
        sweep_id: hex(hash64(h.as_bytes())),
        master_seed: spec.master_seed,
        gmlg_version: crate::VERSION.into(),
        rules_hash,
        rules_dir: rules_dir.map(|p| p.display().to_string()),
        tasks: tasks.len(),
    };
    Ok((header, tasks))
}

/// Write a plan into `out`, which must not exist yet. Writes `out/manifest.jsonl` only.
pub fn plan(spec: &PlanSpec, out: &Path) -> Result<Sweep, SweepError> {
    let (header, tasks) = plan_tasks(spec)?;
    if out.exists() {
        return Err(SweepError::Input(format!(
            "--out {}: already exists; a plan goes into a new directory (choose another name or remove it)",
            out.display()
        )));
    }
    if let Some(parent) = out.parent().filter(|p| !p.as_os_str().is_empty()) {
        std::fs::create_dir_all(parent)
            .map_err(|e| SweepError::Input(format!("--out {}: {e}", out.display())))?;
    }
    std::fs::create_dir(out)
        .map_err(|e| SweepError::Input(format!("--out {}: cannot create: {e}", out.display())))?;
    let mut text = serde_json::to_string(&header).expect("header serializes");
    text.push('\n');
    for t in &tasks {
        text.push_str(&t.line());
        text.push('\n');
    }
    write_atomic(&out.join(MANIFEST), text.as_bytes())?;
    Sweep::load(out)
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
}

impl TaskState {
    pub fn name(&self) -> &'static str {
        match self {
            TaskState::Done => "done",
            TaskState::Running(_) => "running",
            TaskState::Missing => "missing",
            TaskState::Failed(_) => "failed",
            TaskState::Foreign(_) => "foreign",
        }
    }
}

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

/// The lock `tasks/NNNN.lock`, held while a task runs.
#[derive(Clone, Debug, serde::Serialize, serde::Deserialize)]
pub struct LockInfo {
    pub pid: u32,
    pub host: String,
    pub slurm_job: Option<String>,
    pub started_unix_ms: u64,
}

impl LockInfo {
    fn describe(&self) -> String {
        match &self.slurm_job {
            Some(j) => format!("pid {} on {}, Slurm job {}", self.pid, self.host, j),
            None => format!("pid {} on {}", self.pid, self.host),
        }
    }
}

/// What [`Sweep::run_task`] did.
#[derive(Clone, Debug, PartialEq)]
pub enum TaskOutcome {
    /// Ran and completed in this many seconds.
    Ran(f64),
    /// Was complete already; nothing done.
    Skipped,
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

/// Whether a process of this host lives (Linux: `/proc/PID`; elsewhere assumed alive).
fn pid_alive(pid: u32) -> bool {
    let proc = Path::new("/proc");
    if !proc.join("self").exists() {
        return true;
    }
    proc.join(pid.to_string()).exists()
}

/// Whether a lock's holder still runs: by pid on this host, by `squeue` for a Slurm job
/// elsewhere, assumed alive otherwise.
fn lock_live(l: &LockInfo) -> bool {
    if l.host == hostname() {
        return pid_alive(l.pid);
    }
    if let Some(j) = &l.slurm_job {
        return match std::process::Command::new("squeue")
            .args(["-h", "-j", j, "-o", "%T"])
            .output()
        {
            Ok(o) => o.status.success() && !String::from_utf8_lossy(&o.stdout).trim().is_empty(),
            Err(_) => true,
        };
    }
    true
}

fn read_json<T: serde::de::DeserializeOwned>(p: &Path) -> Option<T> {
    std::fs::read(p)
        .ok()
        .and_then(|b| serde_json::from_slice(&b).ok())
}

/// Removes the lock file when dropped.
struct LockGuard(PathBuf);

impl Drop for LockGuard {
    fn drop(&mut self) {
        let _ = std::fs::remove_file(&self.0);
    }
}

fn strip_serde_position(e: &serde_json::Error) -> String {
    let s = e.to_string();
    match s.rfind(" at line ") {
        Some(i) => format!("{} (column {})", &s[..i], e.column()),
        None => s,
    }
}

impl Sweep {
    /// Read and check `dir/manifest.jsonl`.
    pub fn load(dir: &Path) -> Result<Sweep, SweepError> {
        let path = dir.join(MANIFEST);
        let shown = path.display().to_string();
        if !dir.is_dir() {
            return Err(SweepError::Input(format!(
                "{}: no such directory (make one with `gmlg sweep plan … --out {}`)",
                dir.display(),
                dir.display()
            )));
        }
        let text = std::fs::read_to_string(&path).map_err(|e| {
            SweepError::Input(format!(
                "{shown}: cannot read the manifest ({e}); is {} a sweep directory made by `gmlg sweep plan`?",
                dir.display()
            ))
        })?;
        let bad = |line: usize, msg: String| SweepError::Manifest {
            path: shown.clone(),
            line,
            msg,
        };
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
                .map_err(|m| bad(n, format!("task {}: {m}", t.index())))?;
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
    fn lock_path(&self, n: usize) -> PathBuf {
        self.dir.join("tasks").join(format!("{n:04}.lock"))
    }
    fn failed_path(&self, n: usize) -> PathBuf {
        self.dir.join("tasks").join(format!("{n:04}.failed.json"))
    }
    /// Hash of task `n`'s canonical line.
    pub fn task_hash(&self, n: usize) -> String {
        hex(hash64(self.tasks[n].line().as_bytes()))
    }

    /// Check a task index; the message names the valid range.
    pub fn check_index(&self, n: usize) -> Result<(), SweepError> {
        if n >= self.tasks.len() {
            return Err(SweepError::Input(format!(
                "task {n} is out of range: this sweep has {} tasks, numbered 0..={}",
                self.tasks.len(),
                self.tasks.len() - 1
            )));
        }
        Ok(())
    }

    /// Whether `tasks/NNNN` is complete for this sweep: `Ok(true)` done, `Ok(false)` absent or
    /// incomplete, `Err` output of another sweep or another task line.
    fn done_state(&self, n: usize) -> Result<bool, String> {
        let d = self.task_dir(n);
        if !d.is_dir() {
            return Ok(false);
        }
        let Some(m) = read_json::<DoneMarker>(&d.join("done.json")) else {
            return Ok(false);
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
        Ok(true)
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
                Ok(true) => TaskState::Done,
                Err(why) => TaskState::Foreign(why),
                Ok(false) => {
                    if let Some(l) = read_json::<LockInfo>(&self.lock_path(n))
                        && lock_live(&l)
                    {
                        return TaskState::Running(l.describe());
                    }
                    if let Some(p) = tmp.get(&n).and_then(|v| v.iter().find(|&&p| pid_alive(p))) {
                        return TaskState::Running(format!(
                            "pid {p}, writing tasks/{n:04}.tmp-{p}"
                        ));
                    }
                    match read_json::<FailedMarker>(&self.failed_path(n)) {
                        Some(f) if f.sweep_id == self.header.sweep_id => TaskState::Failed(f.error),
                        _ => TaskState::Missing,
                    }
                }
            })
            .collect()
    }

    fn take_lock(&self, n: usize) -> Result<LockGuard, SweepError> {
        let p = self.lock_path(n);
        let info = LockInfo {
            pid: std::process::id(),
            host: hostname(),
            slurm_job: slurm_job(),
            started_unix_ms: now_ms(),
        };
        for _ in 0..2 {
            match std::fs::OpenOptions::new()
                .write(true)
                .create_new(true)
                .open(&p)
            {
                Ok(mut f) => {
                    use std::io::Write;
                    f.write_all(serde_json::to_string(&info).expect("lock").as_bytes())
                        .map_err(|e| io_err(p.display(), e))?;
                    return Ok(LockGuard(p));
                }
                Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => {
                    match read_json::<LockInfo>(&p) {
                        Some(l) if lock_live(&l) => {
                            return Err(SweepError::Busy {
                                task: n,
                                holder: l.describe(),
                                lock: p.display().to_string(),
                            });
                        }
                        // A dead holder (or a lock being written this instant: then the
                        // second attempt finds it complete and live).
                        Some(_) => {
                            let _ = std::fs::remove_file(&p);
                        }
                        None => std::thread::sleep(Duration::from_millis(50)),
                    }
                }
                Err(e) => return Err(io_err(format!("creating {}", p.display()), e)),
            }
        }
        Err(SweepError::Busy {
            task: n,
            holder: "unreadable lock".into(),
            lock: p.display().to_string(),
        })
    }

    /// Run task `n` into `tasks/NNNN/` unless it is complete. `on_grain` is called once per
    /// measured (pile) or poured (silo) grain. A failure is recorded in `tasks/NNNN.failed.json`.
    pub fn run_task(
        &self,
        n: usize,
        on_grain: &(dyn Fn() + Sync),
    ) -> Result<TaskOutcome, SweepError> {
        self.check_index(n)?;
        match self.done_state(n) {
            Ok(true) => return Ok(TaskOutcome::Skipped),
            Err(why) => return Err(SweepError::Input(why)),
            Ok(false) => {}
        }
        let tasks = self.dir.join("tasks");
        std::fs::create_dir_all(&tasks).map_err(|e| io_err(tasks.display(), e))?;
        let _lock = self.take_lock(n)?;
        // Someone may have finished it between the check and the lock.
        if let Ok(true) = self.done_state(n) {
            return Ok(TaskOutcome::Skipped);
        }
        // We hold the lock: every other tmp dir of this task is a leftover.
        let prefix = format!("{n:04}.tmp-");
        if let Ok(rd) = std::fs::read_dir(&tasks) {
            for e in rd.flatten() {
                if e.file_name().to_string_lossy().starts_with(&prefix) {
                    let _ = std::fs::remove_dir_all(e.path());
                }
            }
        }
        let tmp = tasks.join(format!("{prefix}{}", std::process::id()));
        let t0 = Instant::now();
        let result = self.execute(n, &tmp, on_grain).and_then(|()| {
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
            };
            write_atomic(
                &tmp.join("done.json"),
                serde_json::to_string_pretty(&marker)
                    .expect("marker")
                    .as_bytes(),
            )?;
            let fin = self.task_dir(n);
            if fin.exists() {
                // Incomplete output of an earlier attempt (no valid done.json).
                std::fs::remove_dir_all(&fin).map_err(|e| io_err(fin.display(), e))?;
            }
            std::fs::rename(&tmp, &fin).map_err(|e| {
                io_err(
                    format!("renaming {} to {}", tmp.display(), fin.display()),
                    e,
                )
            })?;
            Ok(secs)
        });
        match result {
            Ok(secs) => {
                let _ = std::fs::remove_file(self.failed_path(n));
                Ok(TaskOutcome::Ran(secs))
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
                let _ = write_atomic(
                    &self.failed_path(n),
                    serde_json::to_string_pretty(&f).expect("failed").as_bytes(),
                );
                Err(SweepError::Failed { task: n, msg })
            }
        }
    }

    /// Run task `n` into the empty directory `out`.
    fn execute(
        &self,
        n: usize,
        out: &Path,
        on_grain: &(dyn Fn() + Sync),
    ) -> Result<(), SweepError> {
        let task = &self.tasks[n];
        std::fs::create_dir_all(out).map_err(|e| io_err(out.display(), e))?;
        let rules_dir = self.header.rules_dir.as_ref().map(PathBuf::from);
        let rules = load_rules(rules_dir.as_deref(), task.params())?;
        let rh = hex(rules.set.rules_hash());
        if rh != self.header.rules_hash {
            return Err(SweepError::Input(format!(
                "the sweep was planned with rules {} but this gmlg ({}) has rules {rh}: run it with the gmlg that planned it (version {})",
                self.header.rules_hash,
                crate::VERSION,
                self.header.gmlg_version
            )));
        }
        let info = serde_json::json!({
            "sweep_id": self.header.sweep_id, "task": task,
        });
        std::fs::write(
            out.join("task.json"),
            serde_json::to_string_pretty(&info).expect("json"),
        )
        .map_err(|e| io_err(out.display(), e))?;
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(1)
            .build()
            .map_err(|e| SweepError::Input(format!("thread pool: {e}")))?;
        match task {
            Task::Pile(t) => {
                let opts = RunOptions {
                    cfg: task.pile_config(),
                    grains: t.grains,
                    warmup: parse_warmup(&t.warmup).expect("validated"),
                    out: out.to_path_buf(),
                    checkpoint_every: Duration::from_secs(1 << 40),
                    rules_dir,
                    threads: 1,
                };
                let stop = AtomicBool::new(false);
                pool.install(|| {
                    let progress = |_d: u64, _t: u64, warming: bool| {
                        if !warming {
                            on_grain()
                        }
                    };
                    run_pile(&opts, &rules, None, &stop, &progress)
                })?;
            }
            Task::Silo(_) => {
                let cfg = task.silo_config().expect("silo");
                let t0 = Instant::now();
                let (w, samples) =
                    pool.install(|| crate::silo::run_silo(&cfg, &rules, &|_| on_grain()))?;
                crate::silo::write_outputs(
                    out,
                    &cfg,
                    &rules,
                    &w,
                    &samples,
                    t0.elapsed().as_secs_f64(),
                )?;
            }
        }
        Ok(())
    }

    /// Refuse output of another sweep anywhere in `tasks/`.
    pub fn check_foreign(&self, states: &[TaskState]) -> Result<(), SweepError> {
        match states.iter().find_map(|s| match s {
            TaskState::Foreign(why) => Some(why.clone()),
            _ => None,
        }) {
            Some(why) => Err(SweepError::Input(why)),
            None => Ok(()),
        }
    }

    /// Run every unfinished task here, `jobs` at once (each on one thread). Tasks that run
    /// elsewhere are left alone. Returns the failures (task, error) and how many ran.
    pub fn run_local(
        &self,
        jobs: usize,
        on_grain: &(dyn Fn() + Sync),
        on_task: &(dyn Fn(usize, &Result<TaskOutcome, SweepError>) + Sync),
    ) -> Result<LocalReport, SweepError> {
        let states = self.status();
        self.check_foreign(&states)?;
        let pending: Vec<usize> = states
            .iter()
            .enumerate()
            .filter(|(_, s)| matches!(s, TaskState::Missing | TaskState::Failed(_)))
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
                    loop {
                        let i = next.fetch_add(1, Ordering::Relaxed);
                        let Some(&n) = pending.get(i) else { break };
                        let r = self.run_task(n, on_grain);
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
                Err(e) => rep.failed.push((n, e.to_string())),
            }
        }
        Ok(rep)
    }

    /// Total grains (measured, or poured) of the given tasks: the size of a progress bar.
    pub fn grains_of(&self, tasks: &[usize]) -> u64 {
        tasks.iter().map(|&n| self.tasks[n].grains()).sum()
    }

    /// Merge every task into `merged/`. With `partial`, tasks that are not done are listed in
    /// the index with their status and left out of the group files.
    pub fn merge(&self, partial: bool) -> Result<MergeReport, SweepError> {
        let states = self.status();
        self.check_foreign(&states)?;
        let not_done: Vec<String> = states
            .iter()
            .enumerate()
            .filter(|(_, s)| **s != TaskState::Done)
            .map(|(n, s)| format!("{n} {}", s.name()))
            .collect();
        if !not_done.is_empty() && !partial {
            return Err(SweepError::Incomplete(format!(
                "{} of {} tasks are not done ({}{}); run them (gmlg sweep local/run/submit) or merge what is there with --partial",
                not_done.len(),
                self.tasks.len(),
                not_done
                    .iter()
                    .take(10)
                    .cloned()
                    .collect::<Vec<_>>()
                    .join(", "),
                if not_done.len() > 10 { ", …" } else { "" }
            )));
        }
        let merged = self.dir.join("merged");
        if let Some(prev) = read_json::<serde_json::Value>(&merged.join("index.json"))
            && prev["sweep"]["sweep_id"].as_str() != Some(&self.header.sweep_id)
        {
            return Err(SweepError::Input(format!(
                "{} holds the merge of sweep {}, not of this sweep {}: move it away",
                merged.display(),
                prev["sweep"]["sweep_id"].as_str().unwrap_or("?"),
                self.header.sweep_id
            )));
        }
        // Groups: (kind, size or width, p_mu) → tasks; every other parameter must agree.
        let mut groups: BTreeMap<(String, usize, u64), Vec<usize>> = BTreeMap::new();
        for (n, t) in self.tasks.iter().enumerate() {
            let size = match t {
                Task::Pile(p) => p.size,
                Task::Silo(s) => s.width,
            };
            groups
                .entry((t.kind_name().to_string(), size, t.params().p_mu.to_bits()))
                .or_default()
                .push(n);
        }
        let same = |a: &Task, b: &Task| -> bool {
            let (pa, pb) = (a.params(), b.params());
            pa.p_k == pb.p_k
                && pa.p_g == pb.p_g
                && a.grains() == b.grains()
                && match (a, b) {
                    (Task::Pile(x), Task::Pile(y)) => {
                        x.warmup == y.warmup && x.max_updates_per_grain == y.max_updates_per_grain
                    }
                    (Task::Silo(x), Task::Silo(y)) => {
                        x.interval == y.interval
                            && x.sample_every == y.sample_every
                            && x.extra_rows == y.extra_rows
                    }
                    _ => false,
                }
        };
        for v in groups.values() {
            let a = &self.tasks[v[0]];
            if let Some(&b) = v.iter().find(|&&b| !same(a, &self.tasks[b])) {
                return Err(SweepError::Input(format!(
                    "tasks {} and {b} share {} p_mu={} but differ in another parameter (p_k, p_g, grains, warm-up, …); the merge groups runs by size and p_mu only",
                    v[0],
                    a.kind_name(),
                    a.params().p_mu
                )));
            }
        }
        let tmp = self.dir.join(format!("merged.tmp-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&tmp);
        std::fs::create_dir_all(&tmp).map_err(|e| io_err(tmp.display(), e))?;
        let read = |p: PathBuf| std::fs::read_to_string(&p).map_err(|e| io_err(p.display(), e));
        let mut group_json = Vec::new();
        let mut group_of = vec![String::new(); self.tasks.len()];
        for ((kind, size, _), v) in &groups {
            let t0 = &self.tasks[v[0]];
            let p = t0.params();
            let name = if kind == "pile" {
                format!("pile/L{size}_pmu{}", p.p_mu)
            } else {
                format!("silo/W{size}_pmu{}", p.p_mu)
            };
            let gdir = tmp.join(&name);
            std::fs::create_dir_all(&gdir).map_err(|e| io_err(gdir.display(), e))?;
            let done: Vec<usize> = v
                .iter()
                .copied()
                .filter(|&n| states[n] == TaskState::Done)
                .collect();
            let mut files = Vec::new();
            match t0 {
                Task::Pile(_) => {
                    // Every task's header must be one this version writes or reads (the
                    // current one, or V1 from before the lifetime_contact column), the same
                    // for all tasks of the group; the merged file carries it.
                    let mut header: Option<String> = None;
                    let mut out = String::new();
                    for &n in &done {
                        let t = &self.tasks[n];
                        let src = read(self.task_dir(n).join("grains.csv"))?;
                        let mut ls = src.lines();
                        let h = ls.next().unwrap_or_default();
                        if !GrainRecord::known_header(h)
                            || header.as_ref().is_some_and(|first| first != h)
                        {
                            return Err(SweepError::Input(format!(
                                "{}: unexpected header (expected {})",
                                self.task_dir(n).join("grains.csv").display(),
                                header.as_deref().unwrap_or(GrainRecord::CSV_HEADER)
                            )));
                        }
                        if header.is_none() {
                            header = Some(h.to_string());
                        }
                        for l in ls {
                            out.push_str(&format!("{n},{},{},{l}\n", t.run(), t.seed()));
                        }
                    }
                    let out = format!(
                        "task,run,seed,{}\n{out}",
                        header.as_deref().unwrap_or(GrainRecord::CSV_HEADER)
                    );
                    write_file(&gdir.join("grains.csv"), &out)?;
                    files.push(format!("{name}/grains.csv"));
                }
                Task::Silo(_) => {
                    let mut out = String::from("task,run,seed,grain,update,angle_deg\n");
                    let mut ang = String::from(
                        "task,run,seed,angle_of_repose,repose_uncertainty,angle_of_marginal_stability,marginal_uncertainty,samples_used,drift\n",
                    );
                    for &n in &done {
                        let t = &self.tasks[n];
                        let src = read(self.task_dir(n).join("slope.csv"))?;
                        for l in src.lines().skip(1) {
                            out.push_str(&format!("{n},{},{},{l}\n", t.run(), t.seed()));
                        }
                        let a: serde_json::Value =
                            serde_json::from_str(&read(self.task_dir(n).join("angle.json"))?)
                                .map_err(|e| {
                                    SweepError::Input(format!(
                                        "{}: {e}",
                                        self.task_dir(n).join("angle.json").display()
                                    ))
                                })?;
                        let g = &a["angles"];
                        let f = |k: &str| g[k].as_f64().map_or(String::new(), |x| x.to_string());
                        ang.push_str(&format!(
                            "{n},{},{},{},{},{},{},{},{}\n",
                            t.run(),
                            t.seed(),
                            f("angle_of_repose"),
                            f("repose_uncertainty"),
                            f("angle_of_marginal_stability"),
                            f("marginal_uncertainty"),
                            g["samples_used"]
                                .as_u64()
                                .map_or(String::new(), |x| x.to_string()),
                            f("drift"),
                        ));
                    }
                    write_file(&gdir.join("slope.csv"), &out)?;
                    write_file(&gdir.join("angles.csv"), &ang)?;
                    files.push(format!("{name}/slope.csv"));
                    files.push(format!("{name}/angles.csv"));
                }
            }
            for &n in v {
                group_of[n] = name.clone();
            }
            group_json.push(serde_json::json!({
                "kind": kind, "name": name,
                "size": if kind == "pile" { Some(*size) } else { None },
                "width": if kind == "silo" { Some(*size) } else { None },
                "p_mu": p.p_mu, "p_k": p.p_k, "p_g": p.p_g, "grains": t0.grains(),
                "warmup": if let Task::Pile(x) = t0 { Some(x.warmup.clone()) } else { None },
                "tasks": v, "runs_done": done.len(), "files": files,
            }));
        }
        // The index.
        let cols = [
            "task",
            "kind",
            "run",
            "seed",
            "size",
            "width",
            "p_mu",
            "p_k",
            "p_g",
            "grains",
            "warmup",
            "status",
            "output",
            "group",
            "warmup_grains",
            "grains_measured",
            "grains_capped",
            "warmup_capped",
            "outflow_measured",
            "mass_final",
            "updates_total",
            "angle_of_repose",
            "angle_of_marginal_stability",
        ];
        let mut csv = cols.join(",");
        csv.push('\n');
        let mut rows = Vec::new();
        for (n, t) in self.tasks.iter().enumerate() {
            let p = t.params();
            let mut row = serde_json::Map::new();
            let mut put = |k: &str, v: serde_json::Value| {
                row.insert(k.to_string(), v);
            };
            put("task", n.into());
            put("kind", t.kind_name().into());
            put("run", t.run().into());
            put("seed", t.seed().into());
            match t {
                Task::Pile(x) => {
                    put("size", x.size.into());
                    put("warmup", x.warmup.clone().into());
                }
                Task::Silo(x) => put("width", x.width.into()),
            }
            put("p_mu", p.p_mu.into());
            put("p_k", p.p_k.into());
            put("p_g", p.p_g.into());
            put("grains", t.grains().into());
            put("status", states[n].name().into());
            put("output", format!("tasks/{n:04}").into());
            put("group", group_of[n].clone().into());
            if states[n] == TaskState::Done {
                match t {
                    Task::Pile(_) => {
                        let r: serde_json::Value =
                            serde_json::from_str(&read(self.task_dir(n).join("run.json"))?)
                                .map_err(|e| {
                                    SweepError::Input(format!("task {n} run.json: {e}"))
                                })?;
                        for k in [
                            "warmup_grains",
                            "grains_measured",
                            "grains_capped",
                            "warmup_capped",
                            "outflow_measured",
                            "mass_final",
                            "updates_total",
                        ] {
                            put(k, r[k].clone());
                        }
                    }
                    Task::Silo(_) => {
                        let a: serde_json::Value =
                            serde_json::from_str(&read(self.task_dir(n).join("angle.json"))?)
                                .map_err(|e| {
                                    SweepError::Input(format!("task {n} angle.json: {e}"))
                                })?;
                        for k in ["angle_of_repose", "angle_of_marginal_stability"] {
                            put(k, a["angles"][k].clone());
                        }
                    }
                }
            }
            let cells: Vec<String> = cols
                .iter()
                .map(|c| match row.get(*c) {
                    None | Some(serde_json::Value::Null) => String::new(),
                    Some(serde_json::Value::String(s)) => s.clone(),
                    Some(v) => v.to_string(),
                })
                .collect();
            csv.push_str(&cells.join(","));
            csv.push('\n');
            rows.push(serde_json::Value::Object(row));
        }
        write_file(&tmp.join("index.csv"), &csv)?;
        let index = serde_json::json!({
            "gmlg_sweep_merged": FORMAT,
            "sweep": self.header,
            "layout": "index.csv/index.json: one row per task (output relative to the sweep directory); pile/L<size>_pmu<p_mu>/grains.csv: columns task,run,seed then grains.csv's; silo/W<width>_pmu<p_mu>/slope.csv and angles.csv",
            "complete": not_done.is_empty(),
            "tasks": rows,
            "groups": group_json,
        });
        write_file(
            &tmp.join("index.json"),
            &serde_json::to_string_pretty(&index).expect("json"),
        )?;
        if merged.exists() {
            std::fs::remove_dir_all(&merged).map_err(|e| io_err(merged.display(), e))?;
        }
        std::fs::rename(&tmp, &merged).map_err(|e| io_err(merged.display(), e))?;
        Ok(MergeReport {
            dir: merged,
            tasks_merged: self.tasks.len() - not_done.len(),
            tasks: self.tasks.len(),
            groups: groups.len(),
        })
    }
}

fn write_file(p: &Path, s: &str) -> Result<(), SweepError> {
    std::fs::write(p, s).map_err(|e| io_err(format!("writing {}", p.display()), e))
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
}

/// What [`Sweep::merge`] wrote.
#[derive(Clone, Debug)]
pub struct MergeReport {
    pub dir: PathBuf,
    pub tasks_merged: usize,
    pub tasks: usize,
    pub groups: usize,
}

/// Run task `n` of the sweep in `dir` (see [`Sweep::run_task`]).
pub fn run_task(dir: &Path, n: usize) -> Result<TaskOutcome, SweepError> {
    Sweep::load(dir)?.run_task(n, &|| {})
}

/// Slurm job settings of `gmlg sweep submit`.
#[derive(Clone, Debug, Default)]
pub struct SlurmOptions {
    pub partition: Option<String>,
    pub time: Option<String>,
    pub max_parallel: Option<usize>,
    /// Only the tasks not done (and not running) instead of the whole array.
    pub unfinished_only: bool,
    /// The gmlg executable the jobs run (absolute).
    pub exe: PathBuf,
}

/// Quote for a POSIX shell.
pub fn shell_quote(s: &str) -> String {
    format!("'{}'", s.replace('\'', r"'\''"))
}

/// `0-3,5,7-9` from sorted indices.
pub fn compress_ranges(v: &[usize]) -> String {
    let mut out = Vec::new();
    let mut i = 0;
    while i < v.len() {
        let mut j = i;
        while j + 1 < v.len() && v[j + 1] == v[j] + 1 {
            j += 1;
        }
        out.push(if i == j {
            v[i].to_string()
        } else {
            format!("{}-{}", v[i], v[j])
        });
        i = j + 1;
    }
    out.join(",")
}

/// The two batch scripts of a submission.
#[derive(Clone, Debug)]
pub struct SlurmScripts {
    pub array_path: PathBuf,
    pub array: String,
    pub merge_path: PathBuf,
    pub merge: String,
    /// The `--array` value, e.g. `0-99%10`; `None` when every task is done or running.
    pub array_spec: Option<String>,
}

impl Sweep {
    /// Write `slurm/array.sbatch` and `slurm/merge.sbatch` (and create `slurm/logs/`).
    pub fn write_slurm_scripts(&self, o: &SlurmOptions) -> Result<SlurmScripts, SweepError> {
        for (flag, v) in [("--partition", &o.partition), ("--time", &o.time)] {
            if let Some(v) = v
                && (v.is_empty()
                    || !v
                        .chars()
                        .all(|c| c.is_ascii_alphanumeric() || "_.,:-+".contains(c)))
            {
                return Err(SweepError::Input(format!(
                    "{flag} {v:?}: use letters, digits and _ . , : - + only"
                )));
            }
        }
        if o.max_parallel == Some(0) {
            return Err(SweepError::Input(
                "--max-parallel 0: at least one task at a time".into(),
            ));
        }
        let dir = std::fs::canonicalize(&self.dir).map_err(|e| io_err(self.dir.display(), e))?;
        let slurm = dir.join("slurm");
        let logs = slurm.join("logs");
        std::fs::create_dir_all(&logs).map_err(|e| io_err(logs.display(), e))?;
        let n = self.tasks.len();
        let idx: Vec<usize> = if o.unfinished_only {
            let st = self.status();
            self.check_foreign(&st)?;
            (0..n)
                .filter(|&i| matches!(st[i], TaskState::Missing | TaskState::Failed(_)))
                .collect()
        } else {
            (0..n).collect()
        };
        let array_spec = (!idx.is_empty()).then(|| {
            let base = if idx.len() == n {
                format!("0-{}", n - 1)
            } else {
                compress_ranges(&idx)
            };
            match o.max_parallel {
                Some(k) => format!("{base}%{k}"),
                None => base,
            }
        });
        let exe = shell_quote(&o.exe.display().to_string());
        let d = shell_quote(&dir.display().to_string());
        let id8 = &self.header.sweep_id[..8.min(self.header.sweep_id.len())];
        let mut common = String::new();
        if let Some(p) = &o.partition {
            common.push_str(&format!("#SBATCH --partition={p}\n"));
        }
        if let Some(t) = &o.time {
            common.push_str(&format!("#SBATCH --time={t}\n"));
        }
        let array = format!(
            "#!/bin/bash\n\
             # gmlg sweep {id}: one array task per manifest task ({n} tasks). Written by `gmlg sweep submit`.\n\
             # A task that is already complete returns at once, so resubmitting redoes only what is missing.\n\
             #SBATCH --job-name=gmlg-{id8}\n\
             #SBATCH --array={spec}\n\
             #SBATCH --ntasks=1\n\
             #SBATCH --cpus-per-task=1\n\
             #SBATCH --output={logs}/task-%a-job-%A.out\n\
             {common}\
             set -euo pipefail\n\
             exec {exe} sweep run {d}\n",
            id = self.header.sweep_id,
            spec = array_spec.as_deref().unwrap_or("none"),
            logs = logs.display(),
        );
        let merge = format!(
            "#!/bin/bash\n\
             # gmlg sweep {id}: merge every task into {dir}/merged (submitted with --dependency=afterok on the array).\n\
             #SBATCH --job-name=gmlg-{id8}-merge\n\
             #SBATCH --ntasks=1\n\
             #SBATCH --cpus-per-task=1\n\
             #SBATCH --output={logs}/merge-job-%j.out\n\
             {common}\
             set -euo pipefail\n\
             exec {exe} sweep merge {d}\n",
            id = self.header.sweep_id,
            dir = dir.display(),
            logs = logs.display(),
        );
        let array_path = slurm.join("array.sbatch");
        let merge_path = slurm.join("merge.sbatch");
        write_atomic(&array_path, array.as_bytes())?;
        write_atomic(&merge_path, merge.as_bytes())?;
        Ok(SlurmScripts {
            array_path,
            array,
            merge_path,
            merge,
            array_spec,
        })
    }
}

/// Whether `prog` is an executable file on `PATH`.
pub fn on_path(prog: &str) -> bool {
    std::env::var_os("PATH").is_some_and(|p| {
        std::env::split_paths(&p).any(|d| {
            let f = d.join(prog);
            f.is_file()
                && std::fs::metadata(&f).is_ok_and(|m| {
                    use std::os::unix::fs::PermissionsExt;
                    m.permissions().mode() & 0o111 != 0
                })
        })
    })
}

/// The message for a missing `sbatch`.
pub fn no_sbatch(dir: &Path) -> SweepError {
    SweepError::Input(format!(
        "sbatch not found on PATH: submit from a Slurm login node (or load its module), add --dry-run to only write the scripts, or run here with `gmlg sweep local {} --jobs K`",
        dir.display()
    ))
}

/// `sbatch --parsable [--dependency=…] SCRIPT`: the job id.
pub fn sbatch(script: &Path, dependency: Option<&str>) -> Result<String, SweepError> {
    let mut c = std::process::Command::new("sbatch");
    c.arg("--parsable");
    if let Some(d) = dependency {
        c.arg(format!("--dependency={d}"));
    }
    c.arg(script);
    let o = c.output().map_err(|e| {
        if e.kind() == std::io::ErrorKind::NotFound {
            no_sbatch(script.parent().and_then(Path::parent).unwrap_or(script))
        } else {
            io_err("running sbatch", e)
        }
    })?;
    if !o.status.success() {
        return Err(SweepError::Tool(format!(
            "sbatch {} refused the job: {}",
            script.display(),
            String::from_utf8_lossy(&o.stderr).trim()
        )));
    }
    let out = String::from_utf8_lossy(&o.stdout);
    let id = out
        .trim()
        .split(';')
        .next()
        .unwrap_or("")
        .trim()
        .to_string();
    if id.is_empty() || !id.chars().all(|c| c.is_ascii_digit()) {
        return Err(SweepError::Input(format!(
            "sbatch printed {out:?}, not a job id"
        )));
    }
    Ok(id)
}
