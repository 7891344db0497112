//! Helpers shared by the integration tests: the `gmlg` binary, and an interruptible pile run.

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
    opts: &gmlg::driver::RunOptions,
    rules: &gmlg::Rules,
    threads: usize,
    stop_after: Option<u64>,
    resume: bool,
) -> (gmlg::driver::RunSummary, String) {
    use std::sync::atomic::{AtomicBool, Ordering};
    let dir = &opts.out;
    let stop = AtomicBool::new(false);
    let ck = resume.then(|| gmlg::driver::read_checkpoint(dir).unwrap());
    if !resume {
        gmlg::driver::prepare_out_dir(dir, true).unwrap();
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
        .install(|| gmlg::driver::run_pile(opts, rules, ck, &stop, &progress))
        .unwrap();
    (s, std::fs::read_to_string(dir.join("grains.csv")).unwrap())
}
