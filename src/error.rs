//! Typed errors of the library, in regex-automata's shape: an opaque [`GmlgError`] whose
//! [`ErrorKind`] a caller can match on. Messages say what is wrong in the library's terms (a
//! setting, a file and line, a task); they never name a command-line flag. The CLI maps a
//! [`Setting`] to its flag and chooses the exit code from [`GmlgError::is_input`].

use crate::ruleset::RuleError;
use std::fmt;
use std::path::PathBuf;

/// An error of the library.
#[derive(Debug, thiserror::Error)]
#[error(transparent)]
pub struct GmlgError(Box<ErrorKind>);

/// What went wrong.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ErrorKind {
    /// A probability parameter outside [0, 1].
    #[error("{name} = {value} is not a probability in [0, 1]")]
    Probability { name: &'static str, value: f64 },
    /// A setting of a run outside what the run can do (`value` empty: the setting as a whole).
    #[error("{setting}{}: {reason}", if value.is_empty() { String::new() } else { format!(" {value}") })]
    Setting {
        setting: Setting,
        value: String,
        reason: String,
    },
    /// An output directory that cannot be used.
    #[error("output directory {}: {problem}", path.display())]
    OutputDir {
        path: PathBuf,
        problem: OutputProblem,
    },
    /// A malformed input file (`line` 0: the file as a whole).
    #[error("{}{}: {msg}", path.display(), if *line > 0 { format!(":{line}") } else { String::new() })]
    Format {
        path: PathBuf,
        line: usize,
        msg: String,
    },
    /// An input that is not what was expected (a missing file, a directory of no known kind).
    #[error("{}: {msg}", path.display())]
    Input { path: PathBuf, msg: String },
    /// A lattice state that is not valid (from a checkpoint or a recording).
    #[error("invalid lattice state: {0}")]
    State(String),
    /// A rule set that does not compile.
    #[error("rule set is invalid:\n{}", .0.iter().map(|e| e.with_caret()).collect::<Vec<_>>().join("\n"))]
    Rules(Vec<RuleError>),
    /// A recording that cannot be read or replayed.
    #[error("{}: {problem}", path.display())]
    Recording {
        path: PathBuf,
        problem: RecordingProblem,
    },
    /// A checkpoint that cannot be continued exactly.
    #[error("checkpoint {}: {msg}", path.display())]
    Checkpoint { path: PathBuf, msg: String },
    /// A run that cannot go on (these parameters build a tower, a criterion is never met, a
    /// re-simulation disagrees).
    #[error("{0}")]
    Run(String),
    /// A sweep task that another process is running.
    #[error("task {task} is already running ({holder}); wait for it, or delete {} if that process is gone", lock.display())]
    Busy {
        task: usize,
        holder: String,
        lock: PathBuf,
    },
    /// A sweep task that ran and failed.
    #[error("task {task} failed: {msg}")]
    TaskFailed { task: usize, msg: String },
    /// A sweep that is not done: (task, state) of the tasks that are not, out of `total`.
    #[error("{} of {total} tasks are not done ({}{})", not_done.len(),
        not_done.iter().take(10).map(|(n, s)| format!("{n} {s}")).collect::<Vec<_>>().join(", "),
        if not_done.len() > 10 { ", …" } else { "" })]
    Incomplete {
        not_done: Vec<(usize, &'static str)>,
        total: usize,
    },
    /// A partial merge of a sweep none of whose tasks is done: there is nothing to merge.
    #[error("none of the {total} tasks is done: nothing to merge")]
    NothingDone { total: usize },
    /// An outside tool (sbatch, a C compiler) that failed.
    #[error("{tool}: {msg}")]
    Tool { tool: String, msg: String },
    /// An outside tool that is not installed here.
    #[error("{tool} not found on PATH: {msg}")]
    ToolMissing { tool: String, msg: String },
    #[error("{context}: {source}")]
    Io {
        context: String,
        source: std::io::Error,
    },
}

/// The settings of runs that a [`ErrorKind::Setting`] can be about (the CLI's flags map to
/// them one to one, in each command's terms).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[non_exhaustive]
pub enum Setting {
    /// Support columns of a half-pile.
    Size,
    /// The dimensions of a lattice (columns × rows).
    Lattice,
    /// Columns of a lattice or of a silo's interior.
    Width,
    /// Rows of a lattice.
    Height,
    /// Grains to drop or pour.
    Grains,
    /// The warm-up of a pile.
    Warmup,
    MaxUpdatesPerGrain,
    DropHeight,
    /// Updates between two poured grains.
    Interval,
    /// Grains between two slope samples.
    SampleEvery,
    /// Rows above a silo's default box.
    ExtraRows,
    /// Runs per point of a sweep.
    Runs,
    /// The list of sizes (or widths) of a sweep.
    Sizes,
    /// The list of frictions of a sweep.
    Frictions,
    /// Occupation probabilities of a random gas.
    Density,
    RestDensity,
    /// Worker threads.
    Threads,
    /// A rule-set directory.
    Rules,
    /// Slurm options of a sweep.
    Partition,
    Time,
    MaxParallel,
    /// Recording options.
    RecordGrains,
    RecordEvery,
    RecordScale,
    /// Pixels per node spacing of PNG frames.
    PngScale,
}

impl Setting {
    /// The setting's name in messages.
    pub fn name(self) -> &'static str {
        match self {
            Setting::Size => "size",
            Setting::Lattice => "lattice",
            Setting::Width => "width",
            Setting::Height => "height",
            Setting::Grains => "grains",
            Setting::Warmup => "warmup",
            Setting::MaxUpdatesPerGrain => "max updates per grain",
            Setting::DropHeight => "drop height",
            Setting::Interval => "interval",
            Setting::SampleEvery => "sample interval",
            Setting::ExtraRows => "extra rows",
            Setting::Runs => "runs",
            Setting::Sizes => "sizes",
            Setting::Frictions => "p_mu values",
            Setting::Density => "density",
            Setting::RestDensity => "rest density",
            Setting::Threads => "threads",
            Setting::Rules => "rules",
            Setting::Partition => "partition",
            Setting::Time => "time limit",
            Setting::MaxParallel => "max parallel",
            Setting::RecordGrains => "recorded grains",
            Setting::RecordEvery => "frame interval",
            Setting::RecordScale => "image scale",
            Setting::PngScale => "PNG frame scale",
        }
    }
}

impl fmt::Display for Setting {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// Why an output directory cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum OutputProblem {
    #[error("is a file, not a directory")]
    NotADirectory,
    /// It exists and overwriting was not asked for.
    #[error("exists")]
    Exists,
    #[error("cannot create: {0}")]
    Create(std::io::Error),
    #[error("not writable: {0}")]
    NotWritable(std::io::Error),
    /// Another run is writing into it.
    #[error(
        "in use by a running gmlg ({holder}): two runs would mix their files; wait for it, or remove its .gmlg.lock if that process no longer runs"
    )]
    InUse { holder: String },
}

/// Why a recording cannot be read or replayed.
#[derive(Debug, thiserror::Error)]
pub enum RecordingProblem {
    /// Malformed or unreadable.
    #[error("{0}")]
    Invalid(String),
    /// Cut short (a killed run): what is readable could still be replayed.
    #[error("{0}")]
    Truncated(String),
    /// Recorded by another engine version: exact replay needs the same one.
    #[error("recorded by gmlg {recorded}, this is gmlg {this}: exact replay needs the same engine")]
    OtherEngine { recorded: String, this: String },
    /// Drawn with another random-number scheme (`engine::rng::RANDOM_SCHEME`): the same
    /// seed gives other random variables, so the run cannot be re-simulated.
    #[error(
        "recorded with random-number scheme {recorded}, this gmlg draws with scheme {this}: the same seed gives other random numbers, so the recording cannot be re-simulated"
    )]
    OtherScheme { recorded: u32, this: u32 },
    /// Recorded with another rule set than the one given.
    #[error("recorded with rules {recorded}{}, but the rules given hash to {given}", dir.as_ref().map(|d| if d == "built in" { " (built in)".to_string() } else { format!(" (from {d})") }).unwrap_or_default())]
    OtherRules {
        recorded: String,
        dir: Option<String>,
        given: String,
    },
    /// Recorded with other parameter values than the rules given.
    #[error("{0}")]
    OtherParams(String),
    /// The rule set keeps support memory, which a recording does not hold.
    #[error(
        "the rule set uses support memory (`memory` in support.rules): a node's support outcome is kept from update to update, and recordings do not save it, so the states between key frames cannot be re-simulated exactly"
    )]
    Memory,
    /// A re-simulated state disagrees with the recorded hash.
    #[error("{0}")]
    Mismatch(String),
}

impl GmlgError {
    /// What went wrong.
    pub fn kind(&self) -> &ErrorKind {
        &self.0
    }
    /// The kind, owned.
    pub fn into_kind(self) -> ErrorKind {
        *self.0
    }
    /// Bad input (a setting, a file, an output directory, a rule set, a recording or a
    /// checkpoint that cannot be used) rather than a run that failed.
    pub fn is_input(&self) -> bool {
        matches!(
            *self.0,
            ErrorKind::Probability { .. }
                | ErrorKind::Setting { .. }
                | ErrorKind::OutputDir { .. }
                | ErrorKind::Format { .. }
                | ErrorKind::Input { .. }
                | ErrorKind::State(_)
                | ErrorKind::Rules(_)
                | ErrorKind::Recording { .. }
                | ErrorKind::Checkpoint { .. }
                | ErrorKind::ToolMissing { .. }
        )
    }
    /// An output directory that cannot be used.
    pub fn output_dir(path: &std::path::Path, problem: OutputProblem) -> Self {
        ErrorKind::OutputDir {
            path: path.to_path_buf(),
            problem,
        }
        .into()
    }
    /// A setting outside what a run can do.
    pub fn setting(setting: Setting, value: impl fmt::Display, reason: impl Into<String>) -> Self {
        ErrorKind::Setting {
            setting,
            value: value.to_string(),
            reason: reason.into(),
        }
        .into()
    }
    /// A malformed input file, at `line` (0: as a whole).
    pub fn format(path: impl Into<PathBuf>, line: usize, msg: impl Into<String>) -> Self {
        ErrorKind::Format {
            path: path.into(),
            line,
            msg: msg.into(),
        }
        .into()
    }
    /// An input that is not what was expected.
    pub fn input(path: impl Into<PathBuf>, msg: impl Into<String>) -> Self {
        ErrorKind::Input {
            path: path.into(),
            msg: msg.into(),
        }
        .into()
    }
    /// An invalid lattice state.
    pub fn state(msg: impl Into<String>) -> Self {
        ErrorKind::State(msg.into()).into()
    }
    /// A run that cannot go on.
    pub fn run(msg: impl Into<String>) -> Self {
        ErrorKind::Run(msg.into()).into()
    }
    /// A checkpoint that cannot be continued.
    pub fn checkpoint(path: impl Into<PathBuf>, msg: impl Into<String>) -> Self {
        ErrorKind::Checkpoint {
            path: path.into(),
            msg: msg.into(),
        }
        .into()
    }
    /// A recording problem.
    pub fn recording(path: impl Into<PathBuf>, problem: RecordingProblem) -> Self {
        ErrorKind::Recording {
            path: path.into(),
            problem,
        }
        .into()
    }
    /// An I/O error, with what was being done.
    pub fn io(context: impl Into<String>, source: std::io::Error) -> Self {
        ErrorKind::Io {
            context: context.into(),
            source,
        }
        .into()
    }
}

impl From<ErrorKind> for GmlgError {
    fn from(k: ErrorKind) -> Self {
        GmlgError(Box::new(k))
    }
}
