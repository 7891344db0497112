//! One error convention for every command: a one-line `error: …` on stderr (a rule set's
//! errors follow it with their carets), exit code 2 for bad usage or input and 1 for a run that
//! failed; no backtraces. Library errors name settings; here they get the command's flags.

use gmlg::error::{ErrorKind, GmlgError, OutputProblem, RecordingProblem, Setting};
use std::process::ExitCode;

/// An error in the command line's terms, with its exit code.
#[derive(Debug)]
pub struct Failure {
    pub msg: String,
    pub code: u8,
}

impl std::fmt::Display for Failure {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.msg)
    }
}

impl std::error::Error for Failure {}

/// A bad usage: exit code 2.
pub fn usage(msg: impl Into<String>) -> anyhow::Error {
    Failure {
        msg: msg.into(),
        code: 2,
    }
    .into()
}

/// How a command names the settings a library error can be about.
pub struct Flags {
    /// Setting → flag; a setting not listed is named in words.
    pub settings: &'static [(Setting, &'static str)],
    /// What to do about an existing output directory.
    pub exists: &'static str,
}

/// The flags of most commands.
pub const DEFAULT: Flags = Flags {
    settings: &[
        (Setting::Size, "--size"),
        (Setting::Width, "--width"),
        (Setting::Height, "--height"),
        (Setting::Lattice, "--width/--height"),
        (Setting::Grains, "--grains"),
        (Setting::Warmup, "--warmup"),
        (Setting::MaxUpdatesPerGrain, "--max-updates-per-grain"),
        (Setting::Interval, "--interval"),
        (Setting::SampleEvery, "--sample-every"),
        (Setting::ExtraRows, "--extra-rows"),
        (Setting::Runs, "--runs"),
        (Setting::Sizes, "--sizes"),
        (Setting::Frictions, "--pmu"),
        (Setting::Density, "--density"),
        (Setting::RestDensity, "--rest-density"),
        (Setting::Threads, "--threads"),
        (Setting::Rules, "--rules"),
        (Setting::Partition, "--partition"),
        (Setting::Time, "--time"),
        (Setting::MaxParallel, "--max-parallel"),
        (Setting::RecordGrains, "--record-grains"),
        (Setting::RecordEvery, "--record-every"),
        (Setting::RecordScale, "--record-scale"),
        (Setting::PngScale, "--png-scale"),
    ],
    exists: "use --force to overwrite",
};

impl Flags {
    fn flag(&self, s: Setting) -> String {
        self.settings
            .iter()
            .find(|(x, _)| *x == s)
            .map_or_else(|| s.name().to_string(), |(_, f)| f.to_string())
    }
}

/// A library error in a command's terms.
pub fn render(e: &GmlgError, flags: &Flags) -> String {
    match e.kind() {
        ErrorKind::Setting {
            setting,
            value,
            reason,
        } => {
            let flag = flags.flag(*setting);
            if value.is_empty() {
                format!("{flag}: {reason}")
            } else {
                format!("{flag} {value}: {reason}")
            }
        }
        ErrorKind::OutputDir { path, problem } => match problem {
            OutputProblem::Exists => {
                format!("--out {}: already exists; {}", path.display(), flags.exists)
            }
            p => format!("--out {}: {p}", path.display()),
        },
        ErrorKind::Recording { path, problem } => {
            let hint = match problem {
                RecordingProblem::Truncated(_) => "; `--allow-truncated` replays what is readable",
                RecordingProblem::OtherRules { .. } => {
                    ": pass --rules DIR with the recorded rule set (or --no-verify to render the recorded frames only)"
                }
                RecordingProblem::OtherEngine { .. }
                | RecordingProblem::OtherScheme { .. }
                | RecordingProblem::Memory => {
                    " (use --no-verify to render the recorded frames only)"
                }
                _ => "",
            };
            format!("{}: {problem}{hint}", path.display())
        }
        ErrorKind::NothingDone { .. } => {
            format!("{e}; run the tasks first (gmlg sweep local/run/submit)")
        }
        ErrorKind::Incomplete { .. } => format!(
            "{e}; run them (gmlg sweep local/run/submit) or merge what is there with --partial"
        ),
        ErrorKind::ToolMissing { tool, .. } if tool == "sbatch" => format!(
            "{e}, add --dry-run to only write the scripts, or run here with `gmlg sweep local DIR --jobs K`"
        ),
        _ => e.to_string(),
    }
}

/// A library error in a command's terms, as an error of the command (for `map_err`).
pub fn flagged(flags: &'static Flags) -> impl Fn(GmlgError) -> anyhow::Error {
    move |e| with_hint(&e, flags, "")
}

/// A library error in a command's terms, followed by what to do about it.
pub fn with_hint(e: &GmlgError, flags: &Flags, hint: &str) -> anyhow::Error {
    Failure {
        msg: render(e, flags) + hint,
        code: exit_code(e),
    }
    .into()
}

/// 2 for bad input, 1 for a failed run; a rule set that does not compile is 1 (the run could
/// not start).
fn exit_code(e: &GmlgError) -> u8 {
    match e.kind() {
        ErrorKind::Rules(_) => 1,
        _ if e.is_input() => 2,
        _ => 1,
    }
}

/// Print an error the convention's way and give its exit code.
pub fn report(e: &anyhow::Error) -> ExitCode {
    let (msg, code) = if let Some(f) = e.downcast_ref::<Failure>() {
        (f.msg.clone(), f.code)
    } else if let Some(g) = e.downcast_ref::<GmlgError>() {
        (render(g, &DEFAULT), exit_code(g))
    } else {
        (format!("{e:#}"), 1)
    };
    eprintln!("error: {msg}");
    ExitCode::from(code)
}

/// A command-line parse error (clap's) as one line with exit code 2; help and version are
/// printed as clap prints them.
pub fn parse_error(e: clap::Error) -> ExitCode {
    use clap::error::ErrorKind as K;
    if matches!(
        e.kind(),
        K::DisplayHelp | K::DisplayVersion | K::DisplayHelpOnMissingArgumentOrSubcommand
    ) {
        let _ = e.print();
        return ExitCode::from(if e.use_stderr() { 2 } else { 0 });
    }
    eprintln!("error: {}", one_line(&e.render().to_string()));
    ExitCode::from(2)
}

/// The first paragraph of clap's message on one line: the lines that complete its first
/// (the arguments not provided, the possible values) joined after it, the tips and usage left out.
fn one_line(text: &str) -> String {
    let mut para = text.lines().take_while(|l| !l.trim().is_empty());
    let first = para
        .next()
        .unwrap_or("invalid command line")
        .trim_start_matches("error: ");
    let rest: Vec<&str> = para.map(str::trim).collect();
    if rest.is_empty() {
        first.to_string()
    } else {
        format!("{first} {}", rest.join(", "))
    }
}
