//! The calibration gates (docs/MODEL.md §9.2), measured on half-piles:
//! G1 a stationary half-pile for every p_mu in [0.2, 0.8] (no tower, no flat layer);
//! G2 mean surface angle ≥ 30° rising with p_mu, the marginal-stability spread growing;
//! G3 at L ≥ 40 a broad outflow distribution with large quasi-periodic events;
//! and, on the silo of V1 (seconds), G4 the angle of repose ≥ 30° at every p_mu, rising with
//! it, the gap to marginal stability widening. The half-pile and the silo can disagree at low
//! friction (docs/CALIBRATION.md), so the pile gates alone cannot tell V1.

use super::criteria::{SILO_FULL, V1Judgement, drift_note, grows, listed};
use crate::engine::rules::Rules;
use crate::error::GmlgError;
use crate::experiments::pile::{Pile, PileConfig};
use crate::experiments::silo::{SiloConfig, angles, run_silo};
use crate::experiments::surface::flank_angle;
use crate::io::run::TrendTest;
use crate::io::silo::{Angles, SlopeSample};
use crate::ruleset::TableSet;
use rayon::prelude::*;

/// How much to run.
#[derive(Clone, Debug, serde::Serialize)]
pub struct GateConfig {
    pub sizes: Vec<usize>,
    pub p_mu: Vec<f64>,
    pub p_k: f64,
    pub p_g: f64,
    /// Most warm-up grains per run; `None`: the bound of the `--warmup auto` criterion.
    pub warmup: Option<u64>,
    pub grains: u64,
    pub seed: u64,
    /// The silo gate G4 (V1's protocol); `None` skips it.
    pub silo: Option<SiloGate>,
}

/// The silo runs of G4: the V1 protocol of `gmlg reproduce --full` (steady filling: W = 40
/// with 80 rows above the heap's box, 3 runs × 12 000 grains at p_mu 0.1 … 0.9), seeds
/// `seed`, `seed + 1`, ….
#[derive(Clone, Debug, serde::Serialize)]
pub struct SiloGate {
    pub width: usize,
    pub grains: u64,
    pub p_mu: Vec<f64>,
    pub runs: u32,
    /// Rows added above the default silo ([`SiloConfig::extra_rows`]): with enough of them
    /// the silo reaches steady filling.
    pub extra_rows: usize,
}

impl SiloGate {
    pub fn standard() -> SiloGate {
        let crate::studies::criteria::SiloProtocol {
            width,
            grains,
            extra_rows,
        } = SILO_FULL;
        SiloGate {
            width,
            grains,
            p_mu: vec![0.1, 0.3, 0.5, 0.7, 0.9],
            runs: 3,
            extra_rows,
        }
    }

    /// The silo of one G4 run.
    pub fn config(&self, seed: u64) -> SiloConfig {
        SiloConfig {
            extra_rows: self.extra_rows,
            ..SiloConfig::new(self.width, self.grains, seed)
        }
    }
}

impl GateConfig {
    pub fn quick() -> GateConfig {
        GateConfig {
            sizes: vec![24],
            p_mu: vec![0.2, 0.5, 0.8],
            p_k: 0.5,
            p_g: crate::engine::rules::DEFAULT_P_G,
            warmup: None,
            grains: 1500,
            seed: 1,
            silo: Some(SiloGate {
                runs: 1,
                ..SiloGate::standard()
            }),
        }
    }
    pub fn standard() -> GateConfig {
        GateConfig {
            sizes: vec![24, 48],
            p_mu: vec![0.2, 0.35, 0.5, 0.65, 0.8],
            p_k: 0.5,
            p_g: crate::engine::rules::DEFAULT_P_G,
            warmup: None,
            grains: 4000,
            seed: 1,
            silo: Some(SiloGate::standard()),
        }
    }
}

/// What one (L, p_mu) run showed.
#[derive(Clone, Debug, serde::Serialize)]
pub struct GateRun {
    pub size: usize,
    pub p_mu: f64,
    /// "pile", "tower" (reached the drop zone) or "flat" (mean angle below 15°).
    pub shape: String,
    pub angle: f64,
    pub marginal: f64,
    pub spread: f64,
    pub mean_mass: f64,
    pub max_outflow: u64,
    /// Largest droplet as a fraction of the mean pile mass.
    pub max_outflow_frac: f64,
    /// Coefficient of variation of the outflow per grain.
    pub outflow_cv: f64,
    /// Large events (M ≥ 5% of the mean mass) and the CV of the intervals between them.
    pub large_events: u64,
    pub interval_cv: f64,
    pub grains: u64,
    /// Warm-up grains run, and whether the stationarity criterion was met.
    pub warmup_grains: u64,
    pub stationary: bool,
    /// The last trend test of the warm-up.
    pub warmup_trend: Option<TrendTest>,
    pub mean_lifetime: f64,
    /// Grains (warm-up and measured) whose avalanche hit the cap of [`GATE_MAX_UPDATES`]
    /// updates: activity that never ceased.
    pub capped: u64,
    pub seconds: f64,
}

/// Cap on updates per grain in the gates' half-piles.
pub const GATE_MAX_UPDATES: u64 = 20_000;

/// The gate's tables at its p_k, p_g and this p_mu.
fn rules_at(set: &TableSet, p_mu: f64, c: &GateConfig) -> Result<Rules, GmlgError> {
    Rules::new(
        set.clone(),
        crate::Params {
            p_k: c.p_k,
            p_mu,
            p_g: c.p_g,
        },
    )
}

fn run_one(set: &TableSet, size: usize, p_mu: f64, c: &GateConfig) -> Result<GateRun, GmlgError> {
    let t = std::time::Instant::now();
    let rules = rules_at(set, p_mu, c)?;
    let mut p = Pile::new(PileConfig {
        max_updates_per_grain: GATE_MAX_UPDATES,
        ..PileConfig::new(size, c.seed)
    })?;
    let mut samples = Vec::new();
    let mut out = Vec::new();
    let mut masses = Vec::new();
    let mut life = 0u64;
    let mut shape = "pile".to_string();
    // Warm-up: the `--warmup auto` criterion of `gmlg pile`, at most `c.warmup` grains (and
    // at most the criterion's own bound).
    let cap = c.warmup.unwrap_or(u64::MAX);
    let mut st = crate::experiments::driver::DriverState::default();
    let mut warm = 0u64;
    let mut stationary = false;
    while warm < cap && !stationary {
        match p.drop_grain(&rules) {
            Ok(r) => {
                warm += 1;
                match st.auto_grain(size, r.mass, r.outflow) {
                    Ok(s) => stationary = s,
                    Err(_) => break,
                }
            }
            Err(_) => {
                shape = "tower".into();
                break;
            }
        }
    }
    for g in warm..if shape == "pile" { warm + c.grains } else { 0 } {
        match p.drop_grain(&rules) {
            Ok(r) => {
                out.push(r.outflow);
                masses.push(r.mass as f64);
                life += r.lifetime;
                if g % 5 == 0
                    && let Some(a) = flank_angle(&p.profile(), 1, 0.6)
                {
                    samples.push(SlopeSample {
                        grain: g,
                        update: p.world.update,
                        angle: a,
                    });
                }
            }
            Err(_) => {
                shape = "tower".into();
                break;
            }
        }
    }
    let n = out.len().max(1) as f64;
    let mean_mass = masses.iter().sum::<f64>() / masses.len().max(1) as f64;
    let mo = out.iter().sum::<u64>() as f64 / n;
    let var = out.iter().map(|&x| (x as f64 - mo).powi(2)).sum::<f64>() / n;
    let max_outflow = out.iter().copied().max().unwrap_or(0);
    let big = (0.05 * mean_mass).max(3.0);
    let idx: Vec<usize> = out
        .iter()
        .enumerate()
        .filter(|(_, m)| **m as f64 >= big)
        .map(|(i, _)| i)
        .collect();
    let gaps: Vec<f64> = idx.windows(2).map(|w| (w[1] - w[0]) as f64).collect();
    let interval_cv = if gaps.len() >= 2 {
        let m = gaps.iter().sum::<f64>() / gaps.len() as f64;
        (gaps.iter().map(|g| (g - m).powi(2)).sum::<f64>() / gaps.len() as f64).sqrt() / m
    } else {
        f64::NAN
    };
    let (angle, marginal) = match angles(&samples) {
        Some(a) => (a.angle_of_repose, a.angle_of_marginal_stability),
        None => (f64::NAN, f64::NAN),
    };
    if shape == "pile" && (angle.is_nan() || angle < 15.0) {
        shape = "flat".into();
    }
    Ok(GateRun {
        size,
        p_mu,
        shape,
        angle,
        marginal,
        spread: marginal - angle,
        mean_mass,
        max_outflow,
        max_outflow_frac: max_outflow as f64 / mean_mass.max(1.0),
        outflow_cv: if mo > 0.0 { var.sqrt() / mo } else { f64::NAN },
        large_events: idx.len() as u64,
        interval_cv,
        grains: out.len() as u64,
        warmup_grains: warm,
        stationary,
        warmup_trend: st.warmup_trend,
        mean_lifetime: life as f64 / n,
        capped: p.capped,
        seconds: t.elapsed().as_secs_f64(),
    })
}

/// What the silo runs at one p_mu showed (means over the runs).
#[derive(Clone, Debug, serde::Serialize)]
pub struct SiloGateRun {
    pub p_mu: f64,
    pub runs: u32,
    pub repose: f64,
    pub marginal: f64,
    /// Marginal − repose.
    pub gap: f64,
    /// Standard deviation of the repose angle over the runs (NaN, `null` in JSON, for one run).
    pub repose_sd: f64,
    /// Mean over the runs of [`Angles::drift`]: how much the slope still rose
    /// between the first and the last third of the measured samples.
    pub drift: f64,
    pub seconds: f64,
}

fn run_silo_gate(
    set: &TableSet,
    p_mu: f64,
    seed: u64,
    s: &SiloGate,
    c: &GateConfig,
) -> Result<Option<Angles>, GmlgError> {
    let rules = rules_at(set, p_mu, c)?;
    let (_, samples) = run_silo(&s.config(seed), &rules, &|_| {})?;
    Ok(angles(&samples))
}

/// What `run_gates` measured and judged.
#[derive(Clone, Debug, serde::Serialize)]
pub struct GateReport {
    pub runs: Vec<GateRun>,
    pub silo: Vec<SiloGateRun>,
    pub gates: Vec<Gate>,
}

impl GateConfig {
    /// Independent runs `run_gates` makes (for a progress bar).
    pub fn jobs(&self) -> u64 {
        (self.sizes.len() * self.p_mu.len()) as u64
            + self
                .silo
                .as_ref()
                .map_or(0, |s| s.p_mu.len() as u64 * s.runs as u64)
    }
}

/// Verdict of one gate.
#[derive(Clone, Debug, serde::Serialize)]
pub struct Gate {
    pub name: String,
    pub pass: bool,
    pub detail: String,
}

/// What one silo run gave: its p_mu, its angles (`None`: too few samples) and its seconds.
type SiloRaw = (f64, Option<Angles>, f64);

/// Run every (size, p_mu) pile and every silo run in parallel and judge the gates;
/// `progress` is called after each run.
pub fn run_gates(
    set: &TableSet,
    c: &GateConfig,
    progress: &(dyn Fn() + Sync),
) -> Result<GateReport, GmlgError> {
    let jobs: Vec<(usize, f64)> = c
        .sizes
        .iter()
        .flat_map(|&l| c.p_mu.iter().map(move |&m| (l, m)))
        .collect();
    let silo_jobs: Vec<(f64, u64)> = c.silo.as_ref().map_or(Vec::new(), |s| {
        s.p_mu
            .iter()
            .flat_map(|&m| (0..s.runs as u64).map(move |k| (m, c.seed + k)))
            .collect()
    });
    let (runs, silo_raw) = rayon::join(
        || {
            jobs.par_iter()
                .map(|&(l, m)| {
                    let r = run_one(set, l, m, c);
                    progress();
                    r
                })
                .collect::<Result<Vec<GateRun>, _>>()
        },
        || {
            silo_jobs
                .par_iter()
                .map(|&(m, seed)| {
                    let t = std::time::Instant::now();
                    let s = c.silo.as_ref().expect("silo jobs only with a silo gate");
                    let r = run_silo_gate(set, m, seed, s, c);
                    progress();
                    r.map(|a| (m, a, t.elapsed().as_secs_f64()))
                })
                .collect::<Result<Vec<SiloRaw>, _>>()
        },
    );
    let runs = runs?;
    let silo_raw = silo_raw?;
    let silo = c
        .silo
        .as_ref()
        .map_or(Vec::new(), |s| silo_means(s, &silo_raw));
    let mut gates = Vec::new();
    if !runs.is_empty() {
        // (No half-pile was asked for with `--silo-only`: G1–G3 judge nothing then.)
        gates.extend([g1(&runs), g2(c, &runs), g3(&runs)]);
    }
    if let Some(s) = &c.silo {
        gates.push(g4(s, &silo));
    }
    Ok(GateReport { runs, silo, gates })
}

/// The silo runs' means per p_mu.
fn silo_means(s: &SiloGate, silo_raw: &[SiloRaw]) -> Vec<SiloGateRun> {
    let mut silo = Vec::new();
    for &m in &s.p_mu {
        let got: Vec<&Angles> = silo_raw
            .iter()
            .filter(|r| r.0 == m)
            .filter_map(|r| r.1.as_ref())
            .collect();
        // Means over no runs are NaN (0/0): such a p_mu is reported as missing.
        let n = got.len() as f64;
        let mean = |f: fn(&Angles) -> f64| got.iter().map(|a| f(a)).sum::<f64>() / n;
        let repose = mean(|a| a.angle_of_repose);
        let marginal = mean(|a| a.angle_of_marginal_stability);
        let sd = if got.len() < 2 {
            f64::NAN
        } else {
            (got.iter()
                .map(|a| (a.angle_of_repose - repose).powi(2))
                .sum::<f64>()
                / (got.len() - 1) as f64)
                .sqrt()
        };
        silo.push(SiloGateRun {
            p_mu: m,
            runs: got.len() as u32,
            repose,
            marginal,
            gap: marginal - repose,
            repose_sd: sd,
            drift: mean(|a| a.drift),
            seconds: silo_raw.iter().filter(|r| r.0 == m).map(|r| r.2).sum(),
        });
    }
    silo
}

/// G1: a stationary pile at every p_mu, every avalanche at rest.
fn g1(runs: &[GateRun]) -> Gate {
    let bad: Vec<String> = runs
        .iter()
        .filter(|r| r.shape != "pile" || !r.stationary || r.capped > 0)
        .map(|r| {
            let mut what = Vec::new();
            if r.shape != "pile" {
                what.push(r.shape.clone());
            } else if !r.stationary {
                what.push("not stationary within the warm-up".to_string());
            }
            if r.capped > 0 {
                what.push(format!(
                    "{} grain(s) never came to rest (avalanches cut at the cap of {GATE_MAX_UPDATES} updates)",
                    r.capped
                ));
            }
            format!("L={} p_mu={}: {}", r.size, r.p_mu, what.join(", "))
        })
        .collect();
    Gate {
        name: "G1 stationary pile for every p_mu".into(),
        pass: bad.is_empty(),
        detail: if bad.is_empty() {
            "no tower, no flat layer, every avalanche came to rest".into()
        } else {
            bad.join("; ")
        },
    }
}

/// G2: the angle ≥ 30°, rising with p_mu, the spread widening, at every L.
fn g2(c: &GateConfig, runs: &[GateRun]) -> Gate {
    let mut pass = true;
    let mut det = Vec::new();
    let slash = |v: &[f64]| {
        v.iter()
            .map(|a| format!("{a:.1}"))
            .collect::<Vec<_>>()
            .join("/")
    };
    for &l in &c.sizes {
        let rs: Vec<&GateRun> = runs.iter().filter(|r| r.size == l).collect();
        let angles: Vec<f64> = rs.iter().map(|r| r.angle).collect();
        let spreads: Vec<f64> = rs.iter().map(|r| r.spread).collect();
        let above = angles.iter().all(|a| *a >= 30.0);
        let (rising, widening) = (grows(&angles), grows(&spreads));
        pass &= above && rising && widening;
        det.push(format!(
            "L={l}: angles {} (≥30°: {above}, rising: {rising}), spread {} (widening: {widening})",
            slash(&angles),
            slash(&spreads),
        ));
    }
    Gate {
        name: "G2 angle ≥ 30°, rising with p_mu, widening spread".into(),
        pass,
        detail: det.join("; "),
    }
}

/// G3 (L ≥ 40): broad outflow with large quasi-periodic events.
fn g3(runs: &[GateRun]) -> Gate {
    let big: Vec<&GateRun> = runs.iter().filter(|r| r.size >= 40).collect();
    let (pass, detail) = if big.is_empty() {
        (
            false,
            "not run: no size ≥ 40 (use the standard gates, not the quick ones)".to_string(),
        )
    } else {
        let ok = big.iter().all(|r| {
            r.max_outflow_frac >= 0.05
                && r.outflow_cv >= 2.0
                && r.large_events >= 3
                && r.interval_cv < 1.0
        });
        (
            ok,
            big.iter()
                .map(|r| {
                    format!(
                        "L={} p_mu={}: max M {} ({:.0}% of mass), CV(M) {:.1}, {} large events, interval CV {}",
                        r.size,
                        r.p_mu,
                        r.max_outflow,
                        100.0 * r.max_outflow_frac,
                        r.outflow_cv,
                        r.large_events,
                        if r.interval_cv.is_nan() {
                            "n/a (fewer than 3 large events)".to_string()
                        } else {
                            format!("{:.2}", r.interval_cv)
                        }
                    )
                })
                .collect::<Vec<_>>()
                .join("; "),
        )
    };
    Gate {
        name: "G3 broad outflow with large quasi-periodic events (L ≥ 40)".into(),
        pass,
        detail,
    }
}

/// G4 (V1): the silo's angle of repose ≥ 30°, rising with p_mu, the gap widening.
fn g4(s: &SiloGate, silo: &[SiloGateRun]) -> Gate {
    let mut pts: Vec<(f64, f64, f64)> = silo
        .iter()
        .filter(|r| r.runs > 0)
        .map(|r| (r.p_mu, r.repose, r.gap))
        .collect();
    pts.sort_by(|a, b| a.0.total_cmp(&b.0));
    let missing: Vec<String> = silo
        .iter()
        .filter(|r| r.runs == 0)
        .map(|r| format!("{}", r.p_mu))
        .collect();
    let j = V1Judgement::of(&pts);
    let drifts: Vec<(f64, f64)> = silo.iter().map(|r| (r.p_mu, r.drift)).collect();
    Gate {
        name: "G4 silo (V1): repose ≥ 30°, rising with p_mu, widening gap".into(),
        pass: j.all() && missing.is_empty() && pts.len() >= 2,
        detail: format!(
            "W={}, {} run(s) × {} grains: {} (≥30°: {}, rising: {}, widening: {}){}{}",
            s.width,
            s.runs,
            s.grains,
            V1Judgement::points_text(&pts),
            j.above,
            j.rising,
            j.widening,
            listed("; no angle (too few slope samples) at p_mu ", &missing, ""),
            drift_note(&drifts),
        ),
    }
}

pub const G3_CRITERION: &str = "broad: largest droplet ≥ 5% of the mean pile mass and CV of the outflow per grain ≥ 2; large quasi-periodic events: at least 3 droplets ≥ 5% of the mean mass, with intervals whose CV is below 1";
