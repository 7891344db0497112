//! `gmlg analyze DIR... --out REPORT_DIR`: the analysis of pile, silo and merged sweep
//! outputs (the library's `analysis`), with the figures' notes on stderr.

use super::args::range;
use super::fail::{DEFAULT, flagged};
use anyhow::Result;
use clap::Args;
use gmlg::analysis::inputs::{Inputs, LifetimeFrom};
use gmlg::analysis::{AnalysisOptions, analyze};
use std::path::PathBuf;
use std::process::ExitCode;

/// A positive number.
fn positive(s: &str) -> Result<f64, String> {
    match s.trim().parse::<f64>() {
        Ok(v) if v > 0.0 => Ok(v),
        _ => Err("must be a positive number".into()),
    }
}

#[derive(Args)]
#[command(
    after_help = "Inputs: any mix of `gmlg pile` output dirs (grains.csv + run.json), `gmlg silo` output dirs \
(slope.csv + angle.json) and merged sweeps (DIR/merged or DIR holding index.json). Pile runs are grouped by (L, p_mu). \
Writes into REPORT_DIR: figN_*.csv (every curve), figN_*.png (Fig. 4 angle vs p_mu, 6 mass vs grains, 7 spectra, \
8 lifetime collapse with raw curves, 9 droplet collapse, 10 stretched exponential, 11 friction dependence, \
12 dissipated energy) and analysis.json (every fitted number with its uncertainty, fit range and method). A figure \
without data is skipped with a note."
)]
pub struct AnalyzeArgs {
    /// Pile, silo or merged sweep directories.
    #[arg(required = true)]
    dirs: Vec<PathBuf>,
    /// Report directory (created; existing files in it are overwritten).
    #[arg(long)]
    out: PathBuf,
    /// Log bins per decade.
    #[arg(long, default_value_t = 10.0, value_parser = positive)]
    bins_per_decade: f64,
    /// Bins with fewer samples are left out of the collapse fits.
    #[arg(long, default_value_t = 10)]
    min_count: u64,
    /// Bootstrap refits for the collapse uncertainties.
    #[arg(long, default_value_t = 100)]
    boot: usize,
    /// Seed of the bootstrap.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// p_mu of the lifetime/droplet/dissipation figures (the nearest present is used; paper: 0.5).
    #[arg(long, default_value_t = 0.5)]
    pmu: f64,
    /// p_mu of the mass series and spectra (nearest present; paper: 0.34).
    #[arg(long, default_value_t = 0.34)]
    pmu_mass: f64,
    /// Power-law fit range of the lifetime T, as LO:HI (default: from the density maximum to the 90 % quantile).
    #[arg(long, value_name = "LO:HI", value_parser = range)]
    t_range: Option<(f64, f64)>,
    /// Power-law fit range of the droplet mass M, as LO:HI.
    #[arg(long, value_name = "LO:HI", value_parser = range)]
    m_range: Option<(f64, f64)>,
    /// Power-law fit range of the dissipated energy, as LO:HI.
    #[arg(long, value_name = "LO:HI", value_parser = range)]
    e_range: Option<(f64, f64)>,
    /// γ held fixed in the second stretched-exponential fit (paper: 0.34).
    #[arg(long, default_value_t = 0.34)]
    gamma: f64,
    /// Which lifetime T the lifetime figure and fits use: `injection` (column `lifetime`,
    /// updates from injection until activity ceased, MODEL.md §8), `contact` (column
    /// `lifetime_contact`, from the first disturbance of the pile: the grain's free fall left
    /// out) or `motion` (column `lifetime_motion`, from injection until the last mover came to
    /// rest: fluidized flags decaying on a resting pile are not counted). The last two need
    /// grains.csv files written with their column.
    #[arg(long, value_enum, default_value_t = LifetimeArg::Injection)]
    lifetime_from: LifetimeArg,
}

/// The origin of the lifetime T (`--lifetime-from`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum LifetimeArg {
    Injection,
    Contact,
    Motion,
}

pub fn run(a: AnalyzeArgs) -> Result<ExitCode> {
    let from = match a.lifetime_from {
        LifetimeArg::Injection => LifetimeFrom::Injection,
        LifetimeArg::Contact => LifetimeFrom::Contact,
        LifetimeArg::Motion => LifetimeFrom::Motion,
    };
    let inputs = Inputs::read(&a.dirs, from).map_err(flagged(&DEFAULT))?;
    let o = AnalysisOptions {
        bins_per_decade: a.bins_per_decade,
        min_count: a.min_count,
        boot: a.boot,
        seed: a.seed,
        pmu: a.pmu,
        pmu_mass: a.pmu_mass,
        t_range: a.t_range,
        m_range: a.m_range,
        e_range: a.e_range,
        gamma: a.gamma,
    };
    let s = analyze(&inputs, &o, &a.out)?;
    for n in &s.notes {
        eprintln!("note: {n}");
    }
    println!(
        "gmlg analyze: {} pile runs in {} groups, {} silo runs; {} figures -> {}",
        s.piles,
        s.groups,
        s.silos,
        s.figures,
        a.out.display()
    );
    Ok(ExitCode::SUCCESS)
}
