//! `gmlg reproduce`: run every experiment of the paper's results, analyse, write
//! `report.md`, with a progress bar per experiment.

use super::args::{MaterialArgs, RulesArg, threads};
use super::fail::{DEFAULT, flagged};
use anyhow::Result;
use clap::Args;
use gmlg::studies::reproduce::{ReproduceOptions, ReproduceProgress, run as reproduce};
use gmlg::sweep::run::LocalReport;
use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::Mutex;
use std::time::Instant;

#[derive(Args)]
#[command(
    after_help = "Experiments (each a local sweep under DIR/sweeps/NAME, resumable: a rerun skips finished tasks):\n\
  silo      silo filling at p_mu 0.1 0.3 0.5 0.7 0.9 (V1)\n\
  mass      piles L = 24 and 48 at p_mu 0.34 (V2, V3; --full: 25 runs of 12 000 grains)\n\
  scaling   piles at p_mu 0.5 over several L (V4, V5, V7)\n\
  friction  the largest pile at p_mu 0.5 and 0.8 (V6)\n\
Then the analysis of `gmlg analyze` on the merged sweeps into DIR/analysis (CSV, PNG, analysis.json) and DIR/report.md: for V1–V7 \
the paper's value, ours with its uncertainty and a verdict (reproduced / partly / not), the plots and the commands.\n\
--quick finishes in a few minutes on 2 cores and runs every code path; --full uses the paper's statistics."
)]
pub struct ReproduceArgs {
    /// Small statistics (the default).
    #[arg(long, conflicts_with = "full")]
    quick: bool,
    /// The paper's statistics (hours).
    #[arg(long)]
    full: bool,
    /// Output directory.
    #[arg(long, default_value = "reproduce-out")]
    out: PathBuf,
    /// Runs at once.
    #[arg(long, default_value_t = 2, value_parser = threads)]
    jobs: usize,
    #[command(flatten)]
    rules: RulesArg,
    /// Master seed of the sweeps.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Restitution and gravity of every run.
    #[command(flatten)]
    material: MaterialArgs,
}

/// A progress bar per experiment.
struct Bars(Mutex<Option<indicatif::ProgressBar>>);

impl ReproduceProgress for Bars {
    fn experiment(&self, name: &str, grains: u64) {
        let b = indicatif::ProgressBar::new(grains);
        b.set_style(
            indicatif::ProgressStyle::with_template(
                "{prefix:>9} [{elapsed_precise}] {wide_bar} {pos}/{len} grains ({per_sec}, ETA {eta})",
            )
            .expect("template"),
        );
        b.set_prefix(name.to_string());
        *self.0.lock().expect("bar") = Some(b);
    }
    fn grain(&self) {
        if let Some(b) = self.0.lock().expect("bar").as_ref() {
            b.inc(1);
        }
    }
    fn experiment_done(&self, name: &str, report: &LocalReport) {
        if let Some(b) = self.0.lock().expect("bar").take() {
            b.finish();
        }
        for (n, m) in &report.failed {
            eprintln!("{name}: task {n} failed: {m}");
        }
    }
}

pub fn run(a: ReproduceArgs) -> Result<ExitCode> {
    // The rule set is checked before --out is created: a refused run writes nothing.
    a.rules.load(gmlg::Params {
        p_k: a.material.p_k,
        p_mu: 0.5,
        p_g: a.material.p_g,
    })?;
    if a.out.exists() && !a.out.is_dir() {
        return Err(super::fail::usage(format!(
            "--out {}: is a file",
            a.out.display()
        )));
    }
    std::fs::create_dir_all(&a.out)
        .map_err(|e| super::fail::usage(format!("--out {}: {e}", a.out.display())))?;
    let t0 = Instant::now();
    let o = ReproduceOptions {
        full: a.full,
        out: a.out.clone(),
        jobs: a.jobs,
        rules_dir: a.rules.rules.clone(),
        seed: a.seed,
        p_k: a.material.p_k,
        p_g: a.material.p_g,
    };
    let r = reproduce(&o, &Bars(Mutex::new(None))).map_err(flagged(&DEFAULT))?;
    for n in &r.analysis.notes {
        eprintln!("note: {n}");
    }
    println!(
        "gmlg analyze: {} pile runs in {} groups, {} silo runs; {} figures -> {}",
        r.analysis.piles,
        r.analysis.groups,
        r.analysis.silos,
        r.analysis.figures,
        r.analysis.out.display()
    );
    println!("{:<4} {:<12} measured", "", "verdict");
    for v in &r.verdicts {
        println!("{:<4} {:<12} {}", v.id, v.verdict, v.measured);
    }
    println!(
        "report: {} ({:.0} s)",
        r.report.display(),
        t0.elapsed().as_secs_f64()
    );
    Ok(ExitCode::SUCCESS)
}
