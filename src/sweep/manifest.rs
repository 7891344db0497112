//! The manifest of a sweep (`manifest.jsonl`): its header and task lines, and the plan that
//! writes them. Task lines keep their flat JSON form (`p_mu`, `p_k`, `p_g` at the top level);
//! in Rust a task holds its [`Params`] and [`Warmup`], converted once when the line is read.

use super::{hash64, hex};
use crate::engine::rng::splitmix;
use crate::engine::{DEFAULT_P_G, Params, Rules};
use crate::error::{GmlgError, Setting};
use crate::experiments::pile::PileConfig;
use crate::experiments::silo::SiloConfig;
use crate::io::run::Warmup;
use std::path::{Path, PathBuf};

/// File name of the manifest inside a sweep directory.
pub const MANIFEST: &str = "manifest.jsonl";
/// Version of the manifest format (the header's `gmlg_sweep`).
pub const FORMAT: u32 = 1;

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
    /// The random-number scheme of that gmlg (`engine::rng::RANDOM_SCHEME`; 1 when the
    /// header names none): tasks run under another scheme are refused, so a sweep's runs
    /// all draw alike.
    #[serde(default = "crate::engine::rng::scheme_one")]
    pub random_scheme: u32,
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
#[serde(from = "PileLine", into = "PileLine")]
pub struct PileTask {
    pub task: usize,
    pub run: u32,
    pub seed: u64,
    pub size: usize,
    pub params: Params,
    pub grains: u64,
    pub warmup: Warmup,
    pub max_updates_per_grain: u64,
}

/// One silo filling.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(from = "SiloLine", into = "SiloLine")]
pub struct SiloTask {
    pub task: usize,
    pub run: u32,
    pub seed: u64,
    pub width: usize,
    pub params: Params,
    pub grains: u64,
    pub interval: u64,
    pub sample_every: u64,
    /// Rows above the default silo box: steady filling.
    pub extra_rows: usize,
}

/// A pile task line as written.
#[derive(Clone, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
struct PileLine {
    task: usize,
    run: u32,
    seed: u64,
    size: usize,
    p_mu: f64,
    p_k: f64,
    p_g: f64,
    grains: u64,
    warmup: Warmup,
    max_updates_per_grain: u64,
}

/// A silo task line as written.
#[derive(Clone, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
struct SiloLine {
    task: usize,
    run: u32,
    seed: u64,
    width: usize,
    p_mu: f64,
    p_k: f64,
    p_g: f64,
    grains: u64,
    interval: u64,
    sample_every: u64,
    /// Absent (0) in manifests of earlier versions.
    #[serde(default, skip_serializing_if = "is_zero")]
    extra_rows: usize,
}

fn is_zero(x: &usize) -> bool {
    *x == 0
}

impl From<PileLine> for PileTask {
    fn from(l: PileLine) -> Self {
        PileTask {
            task: l.task,
            run: l.run,
            seed: l.seed,
            size: l.size,
            params: Params {
                p_k: l.p_k,
                p_mu: l.p_mu,
                p_g: l.p_g,
            },
            grains: l.grains,
            warmup: l.warmup,
            max_updates_per_grain: l.max_updates_per_grain,
        }
    }
}

impl From<PileTask> for PileLine {
    fn from(t: PileTask) -> Self {
        PileLine {
            task: t.task,
            run: t.run,
            seed: t.seed,
            size: t.size,
            p_mu: t.params.p_mu,
            p_k: t.params.p_k,
            p_g: t.params.p_g,
            grains: t.grains,
            warmup: t.warmup,
            max_updates_per_grain: t.max_updates_per_grain,
        }
    }
}

impl From<SiloLine> for SiloTask {
    fn from(l: SiloLine) -> Self {
        SiloTask {
            task: l.task,
            run: l.run,
            seed: l.seed,
            width: l.width,
            params: Params {
                p_k: l.p_k,
                p_mu: l.p_mu,
                p_g: l.p_g,
            },
            grains: l.grains,
            interval: l.interval,
            sample_every: l.sample_every,
            extra_rows: l.extra_rows,
        }
    }
}

impl From<SiloTask> for SiloLine {
    fn from(t: SiloTask) -> Self {
        SiloLine {
            task: t.task,
            run: t.run,
            seed: t.seed,
            width: t.width,
            p_mu: t.params.p_mu,
            p_k: t.params.p_k,
            p_g: t.params.p_g,
            grains: t.grains,
            interval: t.interval,
            sample_every: t.sample_every,
            extra_rows: t.extra_rows,
        }
    }
}

/// A task line of the manifest.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(tag = "kind", rename_all = "lowercase")]
pub enum Task {
    Pile(PileTask),
    Silo(SiloTask),
}

/// Kind of the tasks of a plan.
#[derive(
    Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, serde::Serialize, serde::Deserialize,
)]
#[serde(rename_all = "lowercase")]
pub enum Kind {
    Pile,
    Silo,
}

impl Kind {
    pub fn name(self) -> &'static str {
        match self {
            Kind::Pile => "pile",
            Kind::Silo => "silo",
        }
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
        match self {
            Task::Pile(t) => t.params,
            Task::Silo(t) => t.params,
        }
    }
    pub fn grains(&self) -> u64 {
        match self {
            Task::Pile(t) => t.grains,
            Task::Silo(t) => t.grains,
        }
    }
    pub fn kind(&self) -> Kind {
        match self {
            Task::Pile(_) => Kind::Pile,
            Task::Silo(_) => Kind::Silo,
        }
    }
    /// Support columns (pile) or interior width (silo).
    pub fn size(&self) -> usize {
        match self {
            Task::Pile(t) => t.size,
            Task::Silo(t) => t.width,
        }
    }
    /// A short human description: `pile L=20 p_mu=0.34 run 3`.
    pub fn describe(&self) -> String {
        match self {
            Task::Pile(t) => format!("pile L={} p_mu={} run {}", t.size, t.params.p_mu, t.run),
            Task::Silo(t) if t.extra_rows > 0 => format!(
                "silo W={} p_mu={} run {} ({} extra rows)",
                t.width, t.params.p_mu, t.run, t.extra_rows
            ),
            Task::Silo(t) => format!("silo W={} p_mu={} run {}", t.width, t.params.p_mu, t.run),
        }
    }
    /// The canonical task line (what `plan` writes and what `done.json` hashes).
    pub fn line(&self) -> String {
        serde_json::to_string(self).expect("task serializes")
    }
    /// What a run of this task is, independent of its position: the input of its seed.
    fn identity(&self) -> String {
        let p = self.params();
        format!(
            "{} {}={} p_mu={} p_k={} p_g={} run={}",
            self.kind().name(),
            if self.kind() == Kind::Pile { "L" } else { "W" },
            self.size(),
            p.p_mu,
            p.p_k,
            p.p_g,
            self.run()
        )
    }
    /// Check every value.
    pub fn validate(&self) -> Result<(), GmlgError> {
        self.params().validate()?;
        if self.grains() == 0 {
            return Err(GmlgError::setting(
                Setting::Grains,
                0,
                "a task must measure at least one grain",
            ));
        }
        match self {
            Task::Pile(_) => self.pile_config().expect("a pile").validate(),
            Task::Silo(_) => self.silo_config().expect("a silo").validate(),
        }
    }
    /// The configuration of a pile task.
    pub fn pile_config(&self) -> Option<PileConfig> {
        match self {
            Task::Pile(t) => {
                let mut c = PileConfig::new(t.size, t.seed);
                c.max_updates_per_grain = t.max_updates_per_grain;
                Some(c)
            }
            Task::Silo(_) => None,
        }
    }
    /// The configuration of a silo task.
    pub fn silo_config(&self) -> Option<SiloConfig> {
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

/// What a plan asks for.
#[derive(Clone, Debug)]
pub struct PlanSpec {
    pub kind: Kind,
    /// Sizes L (pile) or widths (silo).
    pub sizes: Vec<usize>,
    pub p_mu: Vec<f64>,
    pub runs: u32,
    pub grains: u64,
    /// Pile warm-up.
    pub warmup: Warmup,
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
    /// A pile plan with the defaults of `gmlg pile`.
    pub fn pile(sizes: Vec<usize>, p_mu: Vec<f64>, runs: u32, grains: u64) -> PlanSpec {
        PlanSpec {
            kind: Kind::Pile,
            sizes,
            p_mu,
            runs,
            grains,
            warmup: Warmup::Auto,
            p_k: 0.5,
            p_g: DEFAULT_P_G,
            master_seed: 1,
            max_updates_per_grain: 100_000,
            interval: 10,
            sample_every: 10,
            extra_rows: 0,
            rules_dir: None,
        }
    }

    /// Refuse empty or repeated lists and zero runs.
    fn check_lists(&self) -> Result<(), GmlgError> {
        let listed_twice = |setting: Setting, v: &dyn std::fmt::Display| {
            GmlgError::setting(setting, "", format!("{v} is listed twice"))
        };
        if self.sizes.is_empty() {
            return Err(GmlgError::setting(
                Setting::Sizes,
                "",
                "give at least one value",
            ));
        }
        if self.p_mu.is_empty() {
            return Err(GmlgError::setting(
                Setting::Frictions,
                "",
                "give at least one value",
            ));
        }
        for (i, a) in self.sizes.iter().enumerate() {
            if self.sizes[..i].contains(a) {
                return Err(listed_twice(Setting::Sizes, a));
            }
        }
        for (i, a) in self.p_mu.iter().enumerate() {
            if self.p_mu[..i].contains(a) {
                return Err(listed_twice(Setting::Frictions, a));
            }
        }
        if self.runs == 0 {
            return Err(GmlgError::setting(Setting::Runs, 0, "at least one run"));
        }
        // Checked before the task list is built: a typo in --runs would otherwise fill the
        // memory and the disk with task lines.
        let tasks =
            (self.sizes.len() as u64 * self.p_mu.len() as u64).saturating_mul(self.runs as u64);
        if tasks > MAX_TASKS {
            return Err(GmlgError::setting(
                Setting::Runs,
                self.runs,
                format!(
                    "{tasks} tasks (sizes × frictions × runs) is more than one sweep holds ({MAX_TASKS}; the manifest alone would take about {} MB): split it into several sweeps",
                    tasks * 250 / 1_000_000
                ),
            ));
        }
        Ok(())
    }

    /// Task `task` of the plan, run `run` at (size, p_mu), with its seed.
    fn task(&self, task: usize, size: usize, p_mu: f64, run: u32) -> Task {
        let params = Params {
            p_k: self.p_k,
            p_mu,
            p_g: self.p_g,
        };
        let mut t = match self.kind {
            Kind::Pile => Task::Pile(PileTask {
                task,
                run,
                seed: 0,
                size,
                params,
                grains: self.grains,
                warmup: self.warmup,
                max_updates_per_grain: self.max_updates_per_grain,
            }),
            Kind::Silo => Task::Silo(SiloTask {
                task,
                run,
                seed: 0,
                width: size,
                params,
                grains: self.grains,
                interval: self.interval,
                sample_every: self.sample_every,
                extra_rows: self.extra_rows,
            }),
        };
        let seed = splitmix(self.master_seed ^ hash64(t.identity().as_bytes()));
        match &mut t {
            Task::Pile(p) => p.seed = seed,
            Task::Silo(s) => s.seed = seed,
        }
        t
    }
}

/// The header and tasks of a plan (nothing written).
/// The most tasks one sweep holds.
pub const MAX_TASKS: u64 = 1_000_000;

pub fn plan_tasks(spec: &PlanSpec) -> Result<(Header, Vec<Task>), GmlgError> {
    spec.check_lists()?;
    let mut tasks = Vec::new();
    for &size in &spec.sizes {
        for &p_mu in &spec.p_mu {
            for run in 0..spec.runs {
                let t = spec.task(tasks.len(), size, p_mu, run);
                t.validate()?;
                tasks.push(t);
            }
        }
    }
    let rules_dir = match &spec.rules_dir {
        Some(d) => Some(
            std::fs::canonicalize(d)
                .map_err(|e| GmlgError::setting(Setting::Rules, d.display(), e.to_string()))?,
        ),
        None => None,
    };
    let rules = Rules::load(rules_dir.as_deref(), tasks[0].params())?;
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
        random_scheme: crate::engine::rng::RANDOM_SCHEME,
        rules_hash,
        rules_dir: rules_dir.map(|p| p.display().to_string()),
        tasks: tasks.len(),
    };
    Ok((header, tasks))
}

/// Write a plan into `out`, which must not exist yet. Writes `out/manifest.jsonl` only.
pub fn plan(spec: &PlanSpec, out: &Path) -> Result<super::Sweep, GmlgError> {
    use crate::error::OutputProblem;
    let (header, tasks) = plan_tasks(spec)?;
    let fail = |problem| GmlgError::output_dir(out, problem);
    if out.exists() {
        return Err(fail(OutputProblem::Exists));
    }
    if let Some(parent) = out.parent().filter(|p| !p.as_os_str().is_empty()) {
        std::fs::create_dir_all(parent).map_err(|e| fail(OutputProblem::Create(e)))?;
    }
    std::fs::create_dir(out).map_err(|e| fail(OutputProblem::Create(e)))?;
    let mut text = serde_json::to_string(&header).expect("header serializes");
    text.push('\n');
    for t in &tasks {
        text.push_str(&t.line());
        text.push('\n');
    }
    crate::io::write_atomic(&out.join(MANIFEST), text.as_bytes())?;
    super::Sweep::load(out)
}
