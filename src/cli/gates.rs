//! `gmlg gates`: the calibration gates on a rule set (G1–G3 on half-piles, G4 on V1's silo),
//! as a table or JSON.

use super::args::{MaterialArgs, RulesArg, at_least_one, probability, threads};
use super::fail::{DEFAULT, Flags, render, usage};
use super::{bar, pool};
use anyhow::Result;
use clap::Args;
use gmlg::Params;
use gmlg::error::Setting;
use gmlg::studies::criteria::SILO_FULL;
use gmlg::studies::gates::{GateConfig, GateReport, GateRun, run_gates};
use std::process::ExitCode;
use std::time::Instant;

/// G4's silo takes the `--silo-…` flags.
const G4: Flags = Flags {
    settings: &[
        (Setting::Width, "--silo-width"),
        (Setting::Grains, "--silo-grains"),
        (Setting::ExtraRows, "--silo-extra-rows"),
    ],
    ..DEFAULT
};

#[derive(Args)]
#[command(
    after_help = "G1: a stationary half-pile for every p_mu (no tower reaching the drop zone, no flat layer with a mean \
angle below 15°, and no grain whose avalanche runs into the cap of 20 000 updates: the `capped` column counts them, warm-up \
included). G2: mean surface angle ≥ 30° at every p_mu, rising with p_mu (within 1°), and the marginal-stability \
spread (mean pre-avalanche slope minus mean slope) growing with p_mu the same way (within 1°, larger at the highest p_mu than at the lowest). G3 (L ≥ 40): largest \
droplet ≥ 5% of the mean pile mass, CV of the outflow per grain ≥ 2, at least 3 such large droplets with intervals of CV < 1 (judge it with `--grains 10000`: the L = 48 events come every ~2 000 grains). G4 (V1, as `gmlg reproduce` judges it): the closed silo filled next to its left wall in steady filling, mean angle of repose ≥ 30° at every p_mu (as printed, to 0.1°), rising (within 1°), and the gap to marginal stability growing with p_mu (within 1° from one p_mu to the next) and larger at p_mu 0.9 than at 0.1 (at the last `--silo-pmu` value than at the first). Its `drift` column is how much the slope still rose between the first and last third of a silo's measured samples: above 2° the detail notes a filling transient (not part of the verdict). Angles are slopes of the surface's flank, from its highest column to the far side: least squares for the half-piles (measured at rest), the Theil–Sen median of pairwise slopes for the silo (measured while it is poured, with a filling front on its surface)."
)]
pub struct GatesArgs {
    /// A small run (L = 24, p_mu 0.2/0.5/0.8, warm-up to stationarity then 1500 grains; one silo run per p_mu for G4): ~10 s; G3 is not judged.
    #[arg(long)]
    quick: bool,
    /// Sizes L (comma-separated); default 24,48 (quick: 24).
    #[arg(long, value_delimiter = ',')]
    sizes: Option<Vec<usize>>,
    /// Friction values (comma-separated); default 0.2,0.35,0.5,0.65,0.8 (quick: 0.2,0.5,0.8).
    #[arg(long, value_delimiter = ',', value_parser = probability, allow_hyphen_values = true)]
    pmu: Option<Vec<f64>>,
    /// Grains measured per run (after the warm-up).
    #[arg(long, value_parser = at_least_one::<u64>)]
    grains: Option<u64>,
    /// Most warm-up grains per run (the warm-up ends as soon as the pile is stationary by the
    /// `gmlg pile --warmup auto` criterion; a run that never is fails G1); default: the
    /// criterion's own bound.
    #[arg(long)]
    warmup: Option<u64>,
    #[command(flatten)]
    material: MaterialArgs,
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Only the silo gate G4 (no half-piles, G1–G3 not judged): V1 in half a minute.
    #[arg(long, conflicts_with_all = ["sizes", "quick"])]
    silo_only: bool,
    /// Silo runs per p_mu for G4, the angle of repose of V1 (the silo of `gmlg reproduce
    /// --full`: steady filling of a W = 40 silo, 12 000 grains, p_mu 0.1/0.3/0.5/0.7/0.9;
    /// ~10 s per run); default 3 (quick: 1); 0 skips G4.
    #[arg(long)]
    silo_runs: Option<u32>,
    /// Interior width of G4's silo.
    #[arg(long, default_value_t = SILO_FULL.width)]
    silo_width: usize,
    /// Grains poured per G4 silo run.
    #[arg(long, default_value_t = SILO_FULL.grains, value_parser = at_least_one::<u64>)]
    silo_grains: u64,
    /// G4's friction values, comma-separated, rising (default V1's 0.1,0.3,0.5,0.7,0.9; the
    /// gap must grow from each value to the next, within 1°, and end above where it began).
    #[arg(long, value_delimiter = ',', value_parser = probability, allow_hyphen_values = true)]
    silo_pmu: Option<Vec<f64>>,
    /// Rows added above the box of G4's silo (see `gmlg silo --extra-rows`), so that the
    /// surface spans the silo and rises: steady filling, the paper's method. 0 with
    /// `--silo-grains 3000` measures the heap in the bare box (still steepening at high
    /// friction).
    #[arg(long, default_value_t = SILO_FULL.extra_rows)]
    silo_extra_rows: usize,
    /// The rule set to judge (default: the built-in rules).
    #[command(flatten)]
    rules: RulesArg,
    /// Worker threads (runs are independent and go in parallel).
    #[arg(long, value_parser = threads)]
    threads: Option<usize>,
    /// Print JSON instead of the table.
    #[arg(long)]
    json: bool,
}

fn config(a: &GatesArgs) -> Result<GateConfig> {
    let mut c = if a.quick {
        GateConfig::quick()
    } else {
        GateConfig::standard()
    };
    if let Some(s) = a.sizes.clone() {
        c.sizes = s;
    }
    if let Some(m) = a.pmu.clone() {
        c.p_mu = m;
    }
    if let Some(g) = a.grains {
        c.grains = g;
    }
    if let Some(w) = a.warmup {
        c.warmup = Some(w);
    }
    c.p_k = a.material.p_k;
    c.p_g = a.material.p_g;
    c.seed = a.seed;
    if let Some(s) = c.silo.as_mut() {
        s.runs = a.silo_runs.unwrap_or(s.runs);
        s.width = a.silo_width;
        s.grains = a.silo_grains;
        s.extra_rows = a.silo_extra_rows;
        if let Some(m) = &a.silo_pmu {
            s.p_mu = m.clone();
        }
    }
    if let Some(m) = &a.silo_pmu {
        if m.len() < 2 {
            return Err(usage("--silo-pmu: G4 needs at least two friction values"));
        }
        if m.windows(2).any(|w| w[1] <= w[0]) {
            return Err(usage("--silo-pmu: the values must rise"));
        }
    }
    if a.silo_only {
        c.sizes.clear();
        if a.silo_runs == Some(0) {
            return Err(usage("--silo-only with --silo-runs 0 runs nothing"));
        }
    }
    if c.silo.as_ref().is_some_and(|s| s.runs == 0) {
        c.silo = None;
    }
    if let Some(s) = &c.silo
        && let Err(e) = s.config(c.seed).validate()
    {
        return Err(usage(format!("G4's silo: {}", render(&e, &G4))));
    }
    if c.sizes.iter().any(|&l| l < 4) {
        return Err(usage("--sizes: every L must be at least 4"));
    }
    Ok(c)
}

pub fn run(a: GatesArgs) -> Result<ExitCode> {
    let c = config(&a)?;
    let rules = a.rules.load(Params {
        p_k: c.p_k,
        p_mu: 0.5,
        p_g: c.p_g,
    })?;
    let b = bar(c.jobs(), a.json, "runs");
    b.set_prefix("gates");
    let t = Instant::now();
    let report = pool(a.threads).install(|| run_gates(&rules.set, &c, &|| b.inc(1)))?;
    b.finish_and_clear();
    if a.json {
        println!(
            "{}",
            serde_json::json!({"config": c, "runs": report.runs, "silo": report.silo, "gates": report.gates, "rules_hash": format!("{:016x}", rules.set.rules_hash()), "seconds": t.elapsed().as_secs_f64()})
        );
        return Ok(ExitCode::SUCCESS);
    }
    println!(
        "gmlg gates on {} (rules hash {:016x}), p_k={} p_g={}, {:.0} s",
        a.rules
            .dir()
            .map_or("built-in rules".to_string(), |p| p.display().to_string()),
        rules.set.rules_hash(),
        c.p_k,
        c.p_g,
        t.elapsed().as_secs_f64()
    );
    print_piles(&c, &report.runs);
    print_silos(&c, &report);
    for g in &report.gates {
        println!(
            "{} {}: {}",
            if g.pass { "PASS" } else { "FAIL" },
            g.name,
            g.detail
        );
    }
    Ok(ExitCode::SUCCESS)
}

/// The half-pile table (G1–G3).
fn print_piles(c: &GateConfig, runs: &[GateRun]) {
    if !runs.is_empty() {
        println!(
            "half-piles (G1–G3): warm-up {} + {} grains per run",
            c.warmup.map_or(
                "to stationarity (`--warmup auto`)".to_string(),
                |w| format!("to stationarity, at most {w}")
            ),
            c.grains,
        );
        println!(
            "{:>4} {:>5} {:>6} {:>7} {:>7} {:>8} {:>7} {:>8} {:>7} {:>6} {:>6} {:>7} {:>6}",
            "L",
            "p_mu",
            "shape",
            "warmup",
            "angle",
            "marginal",
            "spread",
            "mass",
            "max M",
            "CV(M)",
            "large",
            "mean T",
            "capped"
        );
        for r in runs {
            println!(
                "{:>4} {:>5} {:>6} {:>6}{} {:>7.1} {:>8.1} {:>7.1} {:>8.0} {:>7} {:>6.1} {:>6} {:>7.1} {:>6}",
                r.size,
                r.p_mu,
                r.shape,
                r.warmup_grains,
                if r.stationary { " " } else { "!" },
                r.angle,
                r.marginal,
                r.spread,
                r.mean_mass,
                r.max_outflow,
                r.outflow_cv,
                r.large_events,
                r.mean_lifetime,
                r.capped
            );
        }
    }
}

/// The silo table (G4).
fn print_silos(c: &GateConfig, report: &GateReport) {
    if let Some(s) = &c.silo {
        println!(
            "silo (G4): W = {}, {} grains, {} run(s) per p_mu{}",
            s.width,
            s.grains,
            s.runs,
            if s.extra_rows > 0 {
                format!(", {} extra rows", s.extra_rows)
            } else {
                String::new()
            }
        );
        println!(
            "{:>5} {:>7} {:>8} {:>6} {:>9} {:>6}",
            "p_mu", "repose", "marginal", "gap", "repose sd", "drift"
        );
        for r in &report.silo {
            println!(
                "{:>5} {:>7.1} {:>8.1} {:>6.1} {:>9} {:>+6.1}",
                r.p_mu,
                r.repose,
                r.marginal,
                r.gap,
                if r.repose_sd.is_nan() {
                    "–".to_string()
                } else {
                    format!("{:.1}", r.repose_sd)
                },
                r.drift
            );
        }
    }
}
