//! The verdicts V1–V7: each result of the paper measured from the merged sweeps of a
//! reproduction and judged against the paper's value.

use crate::analysis::inputs::{Group, Inputs, LifetimeFrom};
use crate::analysis::report::WINDOW_RULE;
use crate::analysis::{
    Binning, CollapseOptions, SizeSamples, WindowedFit, default_power_law_range, fit_collapse,
    fit_stretched_exp, log_density, mean, power_spectrum, quantile, spectral_peak,
    windowed_power_law,
};
use crate::studies::criteria::{V1Judgement, drift_note, v5_verdict};
use std::path::Path;

/// One row of the report.
#[derive(Clone, Debug, serde::Serialize)]
pub struct Verdict {
    pub id: &'static str,
    pub result: &'static str,
    pub paper: String,
    pub measured: String,
    pub verdict: &'static str,
    pub note: String,
}

/// The runs of an experiment's merged sweep (none when it has not been merged).
fn experiment(dir: &Path, name: &str) -> Inputs {
    let merged = dir.join("sweeps").join(name).join("merged");
    Inputs::read(&[merged], LifetimeFrom::Injection).unwrap_or_default()
}

/// The verdicts V1–V7 from the merged outputs of the reproduction in `dir`.
pub fn verdicts(dir: &Path) -> Vec<Verdict> {
    let mut v = vec![v1(&experiment(dir, "silo"))];
    let mass = experiment(dir, "mass");
    v.extend(v2_v3(&mass.groups()));
    let sc = experiment(dir, "scaling");
    let sc = sc.groups();
    v.push(v4(&sc));
    v.push(v5(&sc));
    let fr = experiment(dir, "friction");
    v.push(v6(&fr.groups()));
    v.push(v7(&sc));
    v
}

/// V1: the silo's angle of repose and its gap to marginal stability vs p_mu.
fn v1(silo: &Inputs) -> Verdict {
    // Per p_mu (rising): the runs' angles of repose, marginal angles and drifts.
    type PerPmu = (f64, Vec<f64>, Vec<f64>, Vec<f64>);
    let mut by: Vec<PerPmu> = Vec::new();
    for s in &silo.silos {
        let i = match by.iter().position(|b| b.0 == s.p_mu) {
            Some(i) => i,
            None => {
                by.push((s.p_mu, vec![], vec![], vec![]));
                by.len() - 1
            }
        };
        by[i].1.push(s.repose);
        by[i].2.push(s.marginal);
        by[i].3.extend(s.drift);
    }
    by.sort_by(|a, b| a.0.total_cmp(&b.0));
    let pts: Vec<(f64, f64, f64)> = by
        .iter()
        .map(|(p, a, m, _)| (*p, mean(a), mean(m) - mean(a)))
        .collect();
    let (measured, verdict) = if pts.len() >= 2 {
        let j = V1Judgement::of(&pts);
        let d: Vec<(f64, f64)> = by
            .iter()
            .filter(|b| !b.3.is_empty())
            .map(|b| (b.0, mean(&b.3)))
            .collect();
        let s = V1Judgement::points_text(&pts) + &drift_note(&d);
        (
            s,
            match (j.rising, j.above, j.widening) {
                (true, true, true) => "reproduced",
                (true, _, _) => "partly",
                _ => "not",
            },
        )
    } else {
        ("no silo data".into(), "not")
    };
    Verdict {
        id: "V1",
        result: "angle of repose vs p_mu (silo)",
        paper: "rises with p_mu, never below 30°; gap to marginal stability grows".into(),
        measured,
        verdict,
        note: "mean repose angle (marginal − repose) per p_mu, in steady filling (`gmlg silo` defaults: W = 40, 12 000 grains, 80 rows above the heap's box); 'reproduced': every angle ≥ 30° as printed, and the angle and the gap each growing with p_mu (no step down of more than 1°, the last above the first)".into(),
    }
}

/// The spectrum of the mass series at L = `l`, p_mu = 0.34: (frequency of the largest
/// interior peak, its power over the median, runs, whether the spectrum is largest at its
/// lowest searched frequency).
fn mass_spectrum(gs: &[Group], l: usize) -> Option<(f64, f64, usize, bool)> {
    let g = gs
        .iter()
        .find(|g| g.size == l && (g.p_mu - 0.34).abs() < 1e-9)?;
    let cols = g.column(0);
    let series: Vec<&[f64]> = cols.iter().map(|s| s.as_slice()).collect();
    let s = power_spectrum(&series, true)?;
    let skip = 2;
    let pk = spectral_peak(&s, skip)?;
    let p = &s.power;
    let red = pk.index == skip;
    let interior = (skip + 1..p.len().saturating_sub(1))
        .filter(|&k| p[k] > p[k - 1] && p[k] > p[k + 1])
        .max_by(|&a, &b| p[a].total_cmp(&p[b]))?;
    let mut sorted = p[skip..].to_vec();
    sorted.sort_by(|a, b| a.total_cmp(b));
    let med = sorted[sorted.len() / 2].max(f64::MIN_POSITIVE);
    Some((s.freq[interior], p[interior] / med, s.n_series, red))
}

/// The coefficient of variation of the pile mass at L = `l` (all runs together).
fn mass_cv(gs: &[Group], l: usize) -> Option<f64> {
    let all: Vec<f64> = gs.iter().find(|g| g.size == l)?.column(0).concat();
    let m = mean(&all);
    Some((all.iter().map(|x| (x - m).powi(2)).sum::<f64>() / all.len() as f64).sqrt() / m)
}

/// V2 and V3: the mass series at L = 24 and 48 and their spectra.
fn v2_v3(mass: &[Group]) -> Vec<Verdict> {
    let (Some(a), Some(b)) = (mass_spectrum(mass, 24), mass_spectrum(mass, 48)) else {
        return [
            ("V2", "pile mass vs grains, p_mu = 0.34"),
            ("V3", "power spectrum of the mass"),
        ]
        .map(|(id, r)| Verdict {
            id,
            result: r,
            paper: "see MODEL.md §9".into(),
            measured: "no data (series too short)".into(),
            verdict: "not",
            note: String::new(),
        })
        .to_vec();
    };
    let red = match (a.3, b.3) {
        (false, false) => None,
        (true, true) => Some("both spectra are"),
        (true, false) => Some("the L = 24 spectrum is"),
        (false, true) => Some("the L = 48 spectrum is"),
    }
    .map_or(String::new(), |w| {
        format!(" ({w} largest at the lowest searched frequency: red, no dominant period)")
    });
    // Quasi-periodic at the paper's scale: an interior peak at L = 48 with a period within a
    // factor 4 of 4000 grains, more than twice as prominent as at L = 24.
    let v2 = if b.1 > 2.0 * a.1 && (1.0 / b.0 / 4000.0).ln().abs() < 4f64.ln() && !b.3 {
        "partly"
    } else {
        "not"
    };
    let near = (b.0 / 2.5e-4).ln().abs() < 2f64.ln() && !b.3;
    vec![
        Verdict {
            id: "V2",
            result: "pile mass vs grains, p_mu = 0.34",
            paper: "L = 24 irregular on many scales; L = 48 quasi-periodic, period ≈ 4000".into(),
            measured: format!(
                "largest interior spectral peak (power / median): L=24 {:.0} at {:.2e}, L=48 {:.0} at {:.2e}{red}; mass CV L=24 {:.3}, L=48 {:.3}",
                a.1,
                a.0,
                b.1,
                b.0,
                mass_cv(mass, 24).unwrap_or(f64::NAN),
                mass_cv(mass, 48).unwrap_or(f64::NAN)
            ),
            verdict: v2,
            note: "'partly': an interior L = 48 spectral peak more than twice as prominent as at L = 24, period within a factor 4 of 4000 grains, and the spectrum not largest at its lowest frequency; 'reproduced' is not claimed from a spectrum alone".into(),
        },
        Verdict {
            id: "V3",
            result: "power spectrum of the mass",
            paper: "peak at f ≈ 2.5·10⁻⁴ per grain for L = 48; none for L = 24 (25 runs)".into(),
            measured: format!(
                "L=48: largest interior peak at {:.2e} per grain (period {:.0}); L=24: at {:.2e}; {} runs per size{red}",
                b.0,
                1.0 / b.0,
                a.0,
                b.2
            ),
            verdict: if near && b.1 > 2.0 * a.1 { "partly" } else { "not" },
            note: "'partly': an interior local maximum within a factor 2 of the paper's frequency, more prominent than at L = 24, the spectrum not largest at its lowest frequency".into(),
        },
    ]
}

/// The power law of `samples` over the default range, judged by the window rule.
fn windowed(samples: &[f64]) -> Option<WindowedFit> {
    let b = Binning::default();
    let pos: Vec<f64> = samples.iter().copied().filter(|&x| x > 0.0).collect();
    let d = log_density(&pos, b);
    let (lo, hi) = default_power_law_range(&pos, &d)?;
    Some(windowed_power_law(&pos, lo, hi, b))
}

/// How a windowed power law compares with the paper's exponent `y ± err`: (agrees, text).
fn against(w: &Option<WindowedFit>, y: f64, err: f64) -> (bool, String) {
    match w {
        None => (false, "— (default range under a factor of 4)".into()),
        Some(w) => {
            let near = w
                .range_fit()
                .is_some_and(|f| (f.exponent - y).abs() < 2.0 * (err + f.stderr));
            let text = format!(
                "{}; {}",
                w.text(),
                if w.holds {
                    "the windows agree".to_string()
                } else {
                    format!("no power law: {}", w.why)
                }
            );
            (w.holds && near, text)
        }
    }
}

/// V4: the lifetime exponent at the largest L and the collapse over the sizes.
fn v4(sc: &[Group]) -> Verdict {
    let largest = sc.last();
    let w = largest.and_then(|g| windowed(&g.column(1).concat()));
    let (y_ok, y_text) = against(&w, 1.92, 0.05);
    let tg: Vec<SizeSamples> = sc
        .iter()
        .map(|g| SizeSamples {
            size: g.size as f64,
            runs: g.column(1),
        })
        .collect();
    let col = fit_collapse(
        &tg,
        &CollapseOptions {
            n_boot: 30,
            ..Default::default()
        },
    );
    let col_ok = col.as_ref().is_some_and(|c| {
        (c.lambda - 0.8).abs() < 2.0 * (0.02 + c.lambda_err)
            && (c.alpha - 1.6).abs() < 2.0 * (0.04 + c.alpha_err)
    });
    Verdict {
        id: "V4",
        result: "lifetime p(T, L), p_mu = 0.5",
        paper: "y = 1.92 ± 0.05; λ = 0.80 ± 0.02, α = 1.60 ± 0.04".into(),
        measured: format!(
            "y (L = {}): {y_text}; collapse {}",
            largest.map_or(0, |g| g.size),
            col.as_ref().map_or("—".into(), |c| format!(
                "λ = {:.2} ± {:.2}, α = {:.2} ± {:.2}",
                c.lambda, c.lambda_err, c.alpha, c.alpha_err
            ))
        ),
        verdict: match (y_ok, col_ok) {
            (true, true) => "reproduced",
            (true, false) => "partly",
            _ => "not",
        },
        note: format!(
            "y: maximum likelihood on the default range (density maximum to the 90% quantile) and on the range shifted half a decade down and up; {WINDOW_RULE}. 'reproduced': the power law holds with y within two combined standard errors of the paper's, and λ and α agree likewise; 'partly': y only"
        ),
    }
}

/// V5: the stretched exponential of the droplets at the smallest L.
fn v5(sc: &[Group]) -> Verdict {
    let smallest = sc.first();
    let se = smallest.and_then(|g| {
        let d = log_density(&g.column(2).concat(), Binning::default());
        fit_stretched_exp(&d, 1.0, f64::INFINITY, 0.34)
    });
    Verdict {
        id: "V5",
        result: "droplets p(M), small pile",
        paper: "no clean collapse; L = 20 fits exp(−c M^γ), γ = 0.34, c = 2.0 ± 0.2".into(),
        measured: se.as_ref().map_or("— (too few droplets)".into(), |f| {
            format!(
                "L = {}: γ fixed 0.34 → c = {:.2} ± {:.2} (χ²/dof {:.1}); γ free = {:.2} ± {:.2}",
                smallest.map_or(0, |g| g.size),
                f.c_fixed,
                f.c_fixed_err,
                f.chi2_dof_fixed,
                f.gamma,
                f.gamma_err
            )
        }),
        verdict: match &se {
            Some(f) => v5_verdict(f.c_fixed, f.c_fixed_err, f.chi2_dof_fixed),
            None => "not",
        },
        note: "'reproduced': the stretched exponential with γ = 0.34 fits (χ²/dof < 3) and c agrees within two combined standard errors; 'partly': one of the two".into(),
    }
}

/// V6: the breadth of the droplet distribution at the largest L, at two p_mu.
fn v6(fr: &[Group]) -> Verdict {
    let breadth: Vec<(f64, f64, f64)> = fr
        .iter()
        .map(|g| {
            let m = g.column(2).concat();
            (g.p_mu, quantile(&m, 0.99), mean(&m))
        })
        .collect();
    Verdict {
        id: "V6",
        result: "droplets at the largest L, two p_mu",
        paper: "broader for higher p_mu, same scaling".into(),
        measured: breadth
            .iter()
            .map(|(p, q, m)| format!("p_mu {p}: 99% quantile {q:.0}, mean {m:.2}"))
            .collect::<Vec<_>>()
            .join("; "),
        verdict: if breadth.len() == 2 && breadth[1].1 > breadth[0].1 {
            "partly"
        } else {
            "not"
        },
        note: "breadth = 99% quantile of M; the 'same scaling' part is not tested".into(),
    }
}

/// V7: the exponent of the dissipated energy at the largest L.
fn v7(sc: &[Group]) -> Verdict {
    let largest = sc.last();
    let w = largest.and_then(|g| windowed(&g.column(3).concat()));
    let (ok, text) = against(&w, 1.63, 0.06);
    Verdict {
        id: "V7",
        result: "dissipated energy",
        paper: "power law, exponent 1.63 ± 0.06".into(),
        measured: format!("L = {}: {text}", largest.map_or(0, |g| g.size)),
        verdict: if ok { "reproduced" } else { "not" },
        note: format!(
            "maximum likelihood over the default range (peak of the density to its 90% quantile) and the range shifted half a decade down and up; {WINDOW_RULE}; 'reproduced': it holds with the exponent within two combined standard errors of the paper's"
        ),
    }
}
