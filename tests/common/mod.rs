//! Helpers shared by the integration tests: the `gmlg` binary, scratch directories, rule sets
//! made of fixtures, and an interruptible pile run.

use std::path::{Path, PathBuf};

/// Run `gmlg ARGS`: (exit code, stdout, stderr).
#[allow(dead_code)] // not every test crate that includes this module runs the binary
pub fn gmlg(args: &[&str]) -> (i32, String, String) {
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_gmlg"))
        .args(args)
        .output()
        .unwrap();
    (
        o.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&o.stdout).into(),
        String::from_utf8_lossy(&o.stderr).into(),
    )
}

/// Run the pile of `opts` into `opts.out` on `threads` threads, from its checkpoint when
/// `resume`, stopping (as a SIGINT would) once `stop_after` grains are measured; returns
/// the run's summary and its `grains.csv`.
#[allow(dead_code)] // not every test crate that includes this module drives piles
pub fn run_pile_stopping(
    opts: &gmlg::experiments::driver::RunOptions,
    rules: &gmlg::Rules,
    threads: usize,
    stop_after: Option<u64>,
    resume: bool,
) -> (gmlg::io::run::RunSummary, String) {
    use std::sync::atomic::{AtomicBool, Ordering};
    let dir = &opts.out;
    let stop = AtomicBool::new(false);
    let ck = resume.then(|| gmlg::experiments::checkpoint::read_checkpoint(dir).unwrap());
    if !resume {
        let _ = gmlg::io::prepare_out_dir(dir, true, &gmlg::experiments::driver::OUTPUTS).unwrap();
    }
    let progress = |done: u64, _t: u64, warming: bool| {
        if let Some(k) = stop_after
            && !warming
            && done >= k
        {
            stop.store(true, Ordering::Relaxed);
        }
    };
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .unwrap();
    let s = pool
        .install(|| gmlg::experiments::driver::run_pile(opts, rules, ck, &stop, &progress))
        .unwrap();
    (s, std::fs::read_to_string(dir.join("grains.csv")).unwrap())
}

/// A fresh scratch directory for `name` (in the system's temporary directory, per process;
/// left over from an earlier run, it is emptied first).
#[allow(dead_code)]
pub fn scratch(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("gmlg-test-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// A file or directory under `tests/fixtures/`.
#[allow(dead_code)]
pub fn fixture(rel: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures")
        .join(rel)
}

/// A rule directory in a scratch directory: the five files of `tests/fixtures/rules/base/`
/// (a frozen copy of a complete rule set, so that tests do not depend on how `rules/` is
/// calibrated), with each (rule file, fixture) of `replace` taken from
/// `tests/fixtures/rules/FIXTURE` instead.
#[allow(dead_code)]
pub fn rule_set(name: &str, replace: &[(&str, &str)]) -> PathBuf {
    let d = scratch(name);
    for f in gmlg::ruleset::RULE_FILES {
        let src = match replace.iter().find(|(r, _)| *r == f) {
            Some((_, fx)) => fixture(&format!("rules/{fx}")),
            None => fixture(&format!("rules/base/{f}")),
        };
        std::fs::copy(&src, d.join(f)).unwrap_or_else(|e| panic!("{}: {e}", src.display()));
    }
    d
}
