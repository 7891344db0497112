//! `gmlg silo`: steady filling of a closed silo, its slope series and its two angles.

use super::args::{ParamArgs, RulesArg, at_least_one, threads};
use super::fail::{DEFAULT, flagged};
use super::record::{Overwrite, RecordArgs, finish, interrupted, stop_on_signal};
use super::{bar, pool};
use anyhow::Result;
use clap::Args;
use gmlg::experiments::silo::{
    OUTPUTS, SiloConfig, run_silo, run_silo_observed, silo_world, write_outputs,
};
use gmlg::studies::criteria::SILO_FULL;
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;

#[derive(Args)]
pub struct SiloArgs {
    /// Interior columns of the silo.
    #[arg(long, default_value_t = SILO_FULL.width)]
    width: usize,
    /// Grains to pour (the defaults are V1's protocol in `gmlg reproduce --full`).
    #[arg(long, default_value_t = SILO_FULL.grains, value_parser = at_least_one::<u64>)]
    grains: u64,
    /// Updates between two poured grains.
    #[arg(long, default_value_t = 10, value_parser = at_least_one::<u64>)]
    interval: u64,
    /// Grains between slope measurements.
    #[arg(long, default_value_t = 10, value_parser = at_least_one::<u64>)]
    sample_every: u64,
    /// Rows added above the default box (1.5·W + 14 rows, room for a 60° heap against the
    /// wall): with enough of them the surface spans the silo and rises (steady filling); 0
    /// measures the heap in the bare box, which at high friction is still steepening when
    /// the box is full.
    #[arg(long, default_value_t = SILO_FULL.extra_rows)]
    extra_rows: usize,
    /// Seed of every random number (each is a function of seed, update, stage and site).
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Worker threads (results do not depend on it).
    #[arg(long, default_value_t = 1, value_parser = threads)]
    threads: usize,
    /// Output directory (slope.csv, angle.json, silo.png).
    #[arg(long, default_value = "silo-out")]
    out: PathBuf,
    /// Overwrite an existing output directory.
    #[arg(long)]
    force: bool,
    /// No progress bar.
    #[arg(long)]
    quiet: bool,
    #[command(flatten)]
    params: ParamArgs,
    #[command(flatten)]
    rules: RulesArg,
    #[command(flatten)]
    rec: RecordArgs,
}

pub fn run(a: SiloArgs) -> Result<ExitCode> {
    a.rec.check("silo", Overwrite::forced(a.force))?;
    let mut cfg = SiloConfig::new(a.width, a.grains, a.seed);
    cfg.interval = a.interval;
    cfg.sample_every = a.sample_every;
    cfg.extra_rows = a.extra_rows;
    cfg.validate().map_err(flagged(&DEFAULT))?;
    let rules = a.rules.load(a.params.params())?;
    let _lock = gmlg::io::prepare_out_dir(&a.out, a.force, &OUTPUTS).map_err(flagged(&DEFAULT))?;
    let b = bar(a.grains, a.quiet, "grains");
    b.set_prefix(format!("silo W={}", a.width));
    let t = Instant::now();
    let mut rec = a.rec.recorder(
        "silo",
        &rules,
        a.rules.dir(),
        a.seed,
        &silo_world(&cfg)?,
        !cfg.full_updates,
        serde_json::to_value(&cfg)?,
    )?;
    let stop = stop_on_signal(rec.is_some());
    let (w, samples) = pool(Some(a.threads)).install(|| match &mut rec {
        Some(r) => run_silo_observed(&cfg, &rules, &|g| b.set_position(g), stop, r),
        None => run_silo(&cfg, &rules, &|g| b.set_position(g)),
    })?;
    b.finish_and_clear();
    finish(rec, a.quiet)?;
    if let Some(code) = interrupted() {
        return Ok(code);
    }
    let secs = t.elapsed().as_secs_f64();
    match write_outputs(&a.out, &cfg, &rules, &w, &samples, secs)? {
        Some(g) => println!(
            "silo W={} p_mu={}: angle of repose {:.1} ± {:.1}°, marginal stability {:.1} ± {:.1}° ({} samples) -> {}",
            a.width,
            a.params.p_mu,
            g.angle_of_repose,
            g.repose_uncertainty,
            g.angle_of_marginal_stability,
            g.marginal_uncertainty,
            g.samples_used,
            a.out.display()
        ),
        None => println!(
            "silo: too few slope samples ({}) for an angle; pour more grains",
            samples.len()
        ),
    }
    Ok(ExitCode::SUCCESS)
}
