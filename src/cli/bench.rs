//! `gmlg bench`: the standard workloads (median, min, max over repetitions), optionally
//! against the C yardstick built and run beside them.

use super::args::at_least_one;
use anyhow::Result;
use clap::Args;
use gmlg::studies::bench::{BenchOptions, run_standard};
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(Args)]
#[command(
    after_help = "Workloads: the full GMLG update (every rule family on) of a periodic gas at 256², 1024² and 4096² \
nodes on 1 and 2 threads (MSUPS = million site updates per second); the quasi-static pile at L = 24, 48, 80 in grains \
per second with active-region updating and with full updates (one pile warmed with 3·L² grains, about its \
stationary mass, then the same 300 grains dropped on a copy of it in each mode); the collision table lookup alone; a STREAM-style copy \
for the memory-bandwidth limit. With --baseline DIR (here ../shared/baseline) the C kernel fhp.c is built with gcc and \
its `tp` and `naive` variants run on the same 1024² lattice in the same run, and our figures are printed as ratios."
)]
pub struct BenchArgs {
    /// Directory of the C yardstick (fhp.c) to build and compare with.
    #[arg(long)]
    baseline: Option<PathBuf>,
    /// Repetitions per workload.
    #[arg(long, default_value_t = 5, value_parser = at_least_one::<usize>)]
    reps: usize,
    /// Skip the 4096² gas (it needs ~100 MB and a minute).
    #[arg(long)]
    no_large: bool,
    /// Print JSON.
    #[arg(long)]
    json: bool,
}

pub fn run(a: BenchArgs) -> Result<ExitCode> {
    let o = BenchOptions {
        reps: a.reps,
        large: !a.no_large,
        baseline: a.baseline.clone(),
    };
    let report = run_standard(&o, &|r| {
        if !a.json {
            println!(
                "{:<36} {:>3} thr {:>10.1} {:<12} (min {:.1}, max {:.1})",
                r.workload, r.threads, r.value.median, r.unit, r.value.min, r.value.max
            );
        }
    })?;
    if a.json {
        println!("{}", serde_json::to_string(&report)?);
    } else {
        for l in &report.lines {
            println!("{l}");
        }
    }
    Ok(ExitCode::SUCCESS)
}
