//! `gmlg pile`: the half-pile experiment into an output directory, with a progress bar,
//! checkpoints and `--resume`.

use super::args::{ParamArgs, RulesArg, at_least_one, threads};
use super::fail::{DEFAULT, Flags, flagged, with_hint};
use super::record::{Overwrite, RecordArgs, finish};
use super::{bar, pool};
use anyhow::Result;
use clap::Args;
use gmlg::experiments::checkpoint::{CHECKPOINT, Checkpoint, read_checkpoint};
use gmlg::experiments::driver::{OPTIONS, OUTPUTS, RunOptions, run_pile, run_pile_observed};
use gmlg::experiments::pile::{Pile, PileConfig};
use gmlg::experiments::warmup::AUTO_CRITERION;
use gmlg::io::lock::DirLock;
use gmlg::io::run::{PileRequest, RunSummary, Warmup};
use gmlg::{Params, Rules};
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

/// The flags of `gmlg pile`.
const PILE: Flags = Flags {
    exists: "use --force to overwrite, or --resume to continue",
    ..DEFAULT
};

#[derive(Args)]
#[command(
    after_help = "Outputs in --out DIR: grains.csv (one row per grain after warm-up: grain, mass, lifetime, \
outflow, dissipated, potential, peak_movers, capped, lifetime_contact = lifetime minus the grain's free fall before \
it first disturbed the pile, lifetime_motion = updates until the last mover came to rest), run.json (parameters, seed, rules hash, version, totals, \
throughput), pile.png (the final pile). A checkpoint.json is written atomically when the run starts, when its warm-up ends, every \
--checkpoint-every seconds and on SIGINT (Ctrl-C), SIGTERM (Slurm's time limit) or SIGHUP, which exit with 130, 143 or 129; `gmlg pile --resume DIR` continues and gives exactly the grains.csv of an uninterrupted run."
)]
pub struct PileArgs {
    /// L: support columns (the box also has a wall column and a sink column).
    #[arg(long, default_value_t = 24)]
    size: usize,
    /// Grains to measure after the warm-up.
    #[arg(long, default_value_t = 2000, value_parser = at_least_one::<u64>)]
    grains: u64,
    /// Warm-up before measuring: a number of grains, or `auto` (the criterion below).
    #[arg(long, default_value = "auto", long_help = format!("Warm-up before measuring: a number of grains, or `auto`: {AUTO_CRITERION}."))]
    warmup: Warmup,
    /// Cap K on updates per grain; a grain that hits it is flagged in grains.csv and counted in run.json.
    #[arg(long, default_value_t = 100_000, value_parser = at_least_one::<u64>)]
    max_updates_per_grain: u64,
    /// Seed of every random number (each is a function of seed, update, stage and site).
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Worker threads (results do not depend on it; small piles run fastest on 1).
    #[arg(long, default_value_t = 1, value_parser = threads)]
    threads: usize,
    /// Output directory.
    #[arg(long, default_value = "pile-out")]
    out: PathBuf,
    /// Overwrite an existing output directory.
    #[arg(long)]
    force: bool,
    /// Continue the interrupted run in DIR (all other settings come from its checkpoint, so
    /// giving one of them is refused rather than ignored).
    #[arg(long, value_name = "DIR", conflicts_with_all = [
        "size", "grains", "warmup", "max_updates_per_grain", "seed", "out", "force",
        "full_updates", "p_mu", "p_k", "p_g", "rules",
    ])]
    resume: Option<PathBuf>,
    /// Seconds between checkpoints (one is also written when the run starts and when its
    /// warm-up ends, so a killed run loses at most this much work).
    #[arg(long, default_value_t = gmlg::experiments::driver::CHECKPOINT_EVERY.as_secs())]
    checkpoint_every: u64,
    /// Update the whole lattice every time instead of only the active region (identical
    /// results, much slower; for benchmarks and checks).
    #[arg(long)]
    full_updates: bool,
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

/// The options, rules and checkpoint of the run to continue in `dir`.
fn resumed(
    a: &PileArgs,
    dir: &std::path::Path,
) -> Result<(RunOptions, Rules, Checkpoint, DirLock)> {
    let c = read_checkpoint(dir).map_err(flagged(&PILE))?;
    let lock = DirLock::acquire(dir).map_err(flagged(&PILE))?;
    let prev = PileRequest::read(&dir.join(OPTIONS)).map_err(flagged(&PILE))?;
    if let (Some(r), None) = (&prev.record, &a.rec.record) {
        eprintln!(
            "note: the interrupted run recorded to {r}; this continuation records nothing (give --record NEW_FILE to record it into a new file)"
        );
    }
    let rules_arg = RulesArg {
        rules: prev.rules.as_ref().map(PathBuf::from),
    };
    let rules = rules_arg.load(c.params)?;
    let opts = RunOptions {
        cfg: c.cfg.clone(),
        grains: prev.grains,
        warmup: prev.warmup,
        out: dir.to_path_buf(),
        checkpoint_every: Duration::from_secs(a.checkpoint_every),
        rules_dir: rules_arg.rules,
        threads: a.threads,
    };
    Ok((opts, rules, c, lock))
}

/// The options and rules of a fresh run into `a.out` (checked, the directory prepared and
/// locked).
fn fresh(a: &PileArgs) -> Result<(RunOptions, Rules, DirLock)> {
    let mut cfg = PileConfig::new(a.size, a.seed);
    cfg.max_updates_per_grain = a.max_updates_per_grain;
    cfg.full_updates = a.full_updates;
    cfg.validate().map_err(flagged(&PILE))?;
    let params: Params = a.params.params();
    let rules = a.rules.load(params)?;
    let lock = gmlg::io::prepare_out_dir(&a.out, a.force, &OUTPUTS).map_err(flagged(&PILE))?;
    PileRequest {
        grains: a.grains,
        warmup: a.warmup,
        rules: a.rules.dir().map(|p| p.display().to_string()),
        record: a.rec.record.as_ref().map(|p| p.display().to_string()),
    }
    .write(&a.out.join(OPTIONS))?;
    let opts = RunOptions {
        cfg,
        grains: a.grains,
        warmup: a.warmup,
        out: a.out.clone(),
        checkpoint_every: Duration::from_secs(a.checkpoint_every),
        rules_dir: a.rules.rules.clone(),
        threads: a.threads,
    };
    Ok((opts, rules, lock))
}

pub fn run(a: PileArgs) -> Result<ExitCode> {
    // Recording options are checked before the output directory is touched.
    a.rec.check(
        "pile",
        if a.resume.is_some() {
            Overwrite::Resuming
        } else {
            Overwrite::forced(a.force)
        },
    )?;
    let stop = super::signals::catch();
    // The lock is held until the run returns (signals included: they end it by returning).
    let (opts, rules, resume, _lock) = match &a.resume {
        Some(dir) => {
            let (o, r, c, l) = resumed(&a, dir)?;
            (o, r, Some(c), l)
        }
        None => {
            let (o, r, l) = fresh(&a)?;
            (o, r, None, l)
        }
    };
    let warm_total = if let Warmup::Grains(n) = opts.warmup {
        n
    } else {
        0
    };
    let warm = bar(warm_total, a.quiet, "grains");
    warm.set_prefix("warm-up");
    let meas = std::sync::Mutex::new(None::<indicatif::ProgressBar>);
    let progress = |done: u64, total: u64, warming: bool| {
        if warming {
            warm.set_position(done);
        } else {
            let mut m = meas.lock().expect("bar");
            let b = m.get_or_insert_with(|| {
                warm.finish_and_clear();
                let b = bar(total, a.quiet, "grains");
                b.set_prefix(format!("L={} measuring", opts.cfg.size));
                b
            });
            b.set_position(done);
        }
    };
    let box_world = Pile::new(opts.cfg.clone())?.world;
    let mut rec = a.rec.recorder(
        "pile",
        &rules,
        opts.rules_dir.as_deref(),
        opts.cfg.seed,
        &box_world,
        !opts.cfg.full_updates,
        serde_json::to_value(&opts.cfg)?,
    )?;
    let p = pool(Some(opts.threads));
    let summary = p.install(|| match &mut rec {
        Some(r) => run_pile_observed(&opts, &rules, resume, stop, &progress, r),
        None => run_pile(&opts, &rules, resume, stop, &progress),
    });
    finish(rec, a.quiet)?;
    if let Some(b) = meas.lock().expect("bar").as_ref() {
        b.finish();
    }
    let summary = summary.map_err(|e| {
        // What a failed run (a full disk, a write error) leaves, and how to continue.
        let hint = if opts.out.join(CHECKPOINT).is_file() {
            format!(
                "; its last checkpoint is kept: fix the cause, then `gmlg pile --resume {}`",
                opts.out.display()
            )
        } else {
            "; no checkpoint was written: fix the cause, then run it again with --force".into()
        };
        with_hint(&e, &PILE, &hint)
    })?;
    if summary.interrupted {
        let sig = super::signals::caught().unwrap_or(libc::SIGINT);
        eprintln!(
            "interrupted by {}: checkpoint written; continue with `gmlg pile --resume {}`",
            super::signals::name(sig),
            opts.out.display()
        );
        return Ok(super::signals::exit_code(sig));
    }
    report(&summary, &opts, a.quiet);
    Ok(ExitCode::SUCCESS)
}

/// The run's summary line, and a warning for grains that hit the cap.
fn report(summary: &RunSummary, opts: &RunOptions, quiet: bool) {
    let capped = summary.grains_capped + summary.warmup_capped;
    if capped > 0 {
        eprintln!(
            "warning: {capped} grain(s) ({} of the warm-up, {} measured) hit the cap of {} updates: their avalanches never came to rest (a self-sustaining fluidized region)",
            summary.warmup_capped, summary.grains_capped, summary.max_updates_per_grain
        );
    }
    if !quiet {
        println!(
            "L={} {} grains measured after {} warm-up grains: {} capped ({} in the warm-up), outflow {}, final mass {}; {:.1} s, {:.1} grains/s, {:.0} updates/s -> {}",
            summary.size,
            summary.grains_measured,
            summary.warmup_grains,
            summary.grains_capped,
            summary.warmup_capped,
            summary.outflow_measured,
            summary.mass_final,
            summary.wall_seconds,
            summary.grains_per_second,
            summary.updates_per_second,
            opts.out.display()
        );
    }
}
