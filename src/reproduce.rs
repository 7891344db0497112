//! `gmlg reproduce`: every experiment the paper's results V1–V7 need (as local sweeps), the
//! analysis, and `report.md` with the paper's value, ours with its uncertainty, and a verdict.

use crate::analyze::{
    Binning, CollapseOptions, SizeSamples, default_power_law_range, dissipated_exponent,
    fit_collapse, fit_power_law, fit_stretched_exp, log_density, power_spectrum, spectral_peak,
};
use crate::error::GmlgError;
use crate::sweep::{Kind, PlanSpec, Sweep, plan};
use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// One experiment of the reproduction: a sweep.
#[derive(Clone, Debug)]
pub struct Experiment {
    pub name: &'static str,
    pub spec: PlanSpec,
}

/// V1's silo in `--full`: width, grains poured, rows above the default box (steady filling).
pub const SILO_FULL: (usize, u64, usize) = (40, 12_000, 80);
/// V1's silo in `--quick`: the same protocol, small.
pub const SILO_QUICK: (usize, u64, usize) = (20, 1_500, 40);

/// The experiments, at quick or full (paper-like) statistics.
pub fn experiments(
    full: bool,
    rules_dir: Option<PathBuf>,
    seed: u64,
    p_k: f64,
    p_g: f64,
) -> Vec<Experiment> {
    let pile = |sizes: Vec<usize>, p_mu: Vec<f64>, runs: u32, grains: u64| {
        let mut s = PlanSpec::pile(sizes, p_mu, runs, grains);
        s.rules_dir = rules_dir.clone();
        s.master_seed = seed;
        s.p_k = p_k;
        s.p_g = p_g;
        s
    };
    // V1 in steady filling, the paper's method: rows above the heap's box let the surface
    // span the silo and rise (docs/CALIBRATION.md rounds 10 and 11; a 3 000-grain heap in the
    // bare box is still steepening at high friction).
    let mut silo = pile(
        vec![if full { SILO_FULL.0 } else { SILO_QUICK.0 }],
        vec![0.1, 0.3, 0.5, 0.7, 0.9],
        if full { 3 } else { 1 },
        if full { SILO_FULL.1 } else { SILO_QUICK.1 },
    );
    silo.kind = Kind::Silo;
    silo.extra_rows = if full { SILO_FULL.2 } else { SILO_QUICK.2 };
    vec![
        Experiment {
            name: "silo",
            spec: silo,
        },
        Experiment {
            name: "mass",
            spec: pile(
                vec![24, 48],
                vec![0.34],
                if full { 25 } else { 2 },
                if full { 12_000 } else { 1500 },
            ),
        },
        Experiment {
            name: "scaling",
            spec: pile(
                if full {
                    vec![20, 24, 48, 80]
                } else {
                    vec![12, 20, 24]
                },
                vec![0.5],
                if full { 4 } else { 1 },
                if full { 10_000 } else { 800 },
            ),
        },
        Experiment {
            name: "friction",
            spec: pile(
                vec![if full { 80 } else { 24 }],
                vec![0.5, 0.8],
                if full { 2 } else { 1 },
                if full { 8000 } else { 800 },
            ),
        },
    ]
}

/// Per-grain columns of the runs of one (L, p_mu).
#[derive(Clone, Debug, Default)]
pub struct Runs {
    pub mass: Vec<Vec<f64>>,
    pub lifetime: Vec<Vec<f64>>,
    pub outflow: Vec<Vec<f64>>,
    pub dissipated: Vec<Vec<f64>>,
}

fn err(m: String) -> GmlgError {
    GmlgError::Value(m)
}

/// Read the merged pile files of a sweep: (L, p_mu) → runs.
pub fn read_merged_piles(merged: &Path) -> Result<BTreeMap<(usize, String), Runs>, GmlgError> {
    let mut out: BTreeMap<(usize, String), Runs> = BTreeMap::new();
    let root = merged.join("pile");
    let rd = std::fs::read_dir(&root).map_err(|e| err(format!("{}: {e}", root.display())))?;
    for e in rd.flatten() {
        let name = e.file_name().to_string_lossy().to_string();
        let Some(rest) = name.strip_prefix('L') else {
            continue;
        };
        let Some((l, p)) = rest.split_once("_pmu") else {
            continue;
        };
        let Ok(l) = l.parse::<usize>() else { continue };
        let text = std::fs::read_to_string(e.path().join("grains.csv"))
            .map_err(|x| err(format!("{}: {x}", e.path().display())))?;
        let mut lines = text.lines();
        let head: Vec<&str> = lines.next().unwrap_or("").split(',').collect();
        let col = |n: &str| head.iter().position(|h| *h == n);
        let (Some(ct), Some(cm), Some(cl), Some(co), Some(cd)) = (
            col("task"),
            col("mass"),
            col("lifetime"),
            col("outflow"),
            col("dissipated"),
        ) else {
            return Err(err(format!("{}: unexpected header", e.path().display())));
        };
        let mut by_task: BTreeMap<String, [Vec<f64>; 4]> = BTreeMap::new();
        for (i, line) in lines.enumerate() {
            let f: Vec<&str> = line.split(',').collect();
            let num = |k: usize| -> Result<f64, GmlgError> {
                f.get(k).and_then(|v| v.parse().ok()).ok_or_else(|| {
                    err(format!(
                        "{}/grains.csv:{}: bad field",
                        e.path().display(),
                        i + 2
                    ))
                })
            };
            let t = by_task
                .entry(f.get(ct).unwrap_or(&"").to_string())
                .or_default();
            t[0].push(num(cm)?);
            t[1].push(num(cl)?);
            t[2].push(num(co)?);
            t[3].push(num(cd)?);
        }
        let r = out.entry((l, p.to_string())).or_default();
        for (_, [m, t, o, d]) in by_task {
            r.mass.push(m);
            r.lifetime.push(t);
            r.outflow.push(o);
            r.dissipated.push(d);
        }
    }
    Ok(out)
}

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

fn mean(v: &[f64]) -> f64 {
    v.iter().sum::<f64>() / v.len().max(1) as f64
}

fn quantile(v: &[f64], q: f64) -> f64 {
    let mut s: Vec<f64> = v.to_vec();
    s.sort_by(|a, b| a.total_cmp(b));
    s.get(((s.len() as f64 * q) as usize).min(s.len().saturating_sub(1)))
        .copied()
        .unwrap_or(f64::NAN)
}

/// The verdicts V1–V7 from the merged outputs.
pub fn verdicts(dir: &Path) -> Result<Vec<Verdict>, GmlgError> {
    let mut v = Vec::new();
    // V1: silo angles.
    let silo = dir.join("sweeps/silo/merged/silo");
    let mut angles: BTreeMap<String, (Vec<f64>, Vec<f64>)> = BTreeMap::new();
    // Per p_mu, the slope's drift of each run (merged sweeps made before it was recorded
    // have no such column).
    let mut drifts: BTreeMap<String, Vec<f64>> = BTreeMap::new();
    if let Ok(rd) = std::fs::read_dir(&silo) {
        for e in rd.flatten() {
            let name = e.file_name().to_string_lossy().to_string();
            let Some((_, p)) = name.split_once("_pmu") else {
                continue;
            };
            if let Ok(text) = std::fs::read_to_string(e.path().join("angles.csv")) {
                let mut lines = text.lines();
                let head: Vec<&str> = lines.next().unwrap_or("").split(',').collect();
                let col = |n: &str| head.iter().position(|h| h.starts_with(n));
                let dcol = col("drift");
                if let (Some(a), Some(m)) = (col("angle_of_repose"), col("angle_of_marginal")) {
                    for line in lines {
                        let f: Vec<&str> = line.split(',').collect();
                        if let Some(d) = dcol.and_then(|c| f.get(c)?.parse::<f64>().ok()) {
                            drifts.entry(p.to_string()).or_default().push(d);
                        }
                        if let (Some(x), Some(y)) = (
                            f.get(a).and_then(|s| s.parse().ok()),
                            f.get(m).and_then(|s| s.parse().ok()),
                        ) {
                            let e = angles.entry(p.to_string()).or_default();
                            e.0.push(x);
                            e.1.push(y);
                        }
                    }
                }
            }
        }
    }
    let pts: Vec<(f64, f64, f64)> = angles
        .iter()
        .filter_map(|(p, (a, m))| Some((p.parse().ok()?, mean(a), mean(m) - mean(a))))
        .collect();
    let (v1m, v1v) = if pts.len() >= 2 {
        let crate::gates::V1Judgement {
            above,
            rising,
            widening,
        } = crate::gates::V1Judgement::of(&pts);
        let d: Vec<(f64, f64)> = drifts
            .iter()
            .filter_map(|(p, d)| Some((p.parse().ok()?, mean(d))))
            .collect();
        let s = crate::gates::V1Judgement::points_text(&pts) + &crate::gates::drift_note(&d);
        (
            s,
            match (rising, above, widening) {
                (true, true, true) => "reproduced",
                (true, _, _) => "partly",
                _ => "not",
            },
        )
    } else {
        ("no silo data".into(), "not")
    };
    v.push(Verdict {
        id: "V1",
        result: "angle of repose vs p_mu (silo)",
        paper: "rises with p_mu, never below 30°; gap to marginal stability grows".into(),
        measured: v1m,
        verdict: v1v,
        note: "mean repose angle (marginal − repose) per p_mu, in steady filling (`gmlg silo` defaults: W = 40, 12 000 grains, 80 rows above the heap's box); 'reproduced': every angle ≥ 30° as printed, and the angle and the gap each growing with p_mu (no step down of more than 1°, the last above the first)".into(),
    });

    // V2, V3: mass series at p_mu = 0.34. A spectral peak must be a local maximum inside the
    // searched range: the largest power of a red spectrum sits at its lowest searched bin,
    // which is no peak at all.
    let mass = read_merged_piles(&dir.join("sweeps/mass/merged")).unwrap_or_default();
    let spec = |l: usize| -> Option<(f64, f64, usize, bool)> {
        let r = mass
            .iter()
            .find(|((ll, p), _)| *ll == l && p.starts_with("0.34"))?
            .1;
        let series: Vec<&[f64]> = r.mass.iter().map(|s| s.as_slice()).collect();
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
    };
    let (s24, s48) = (spec(24), spec(48));
    let cv = |l: usize| -> Option<f64> {
        let r = mass.iter().find(|((ll, _), _)| *ll == l)?.1;
        let all: Vec<f64> = r.mass.concat();
        let m = mean(&all);
        Some((all.iter().map(|x| (x - m).powi(2)).sum::<f64>() / all.len() as f64).sqrt() / m)
    };
    match (s24, s48) {
        (Some(a), Some(b)) => {
            let red = match (a.3, b.3) {
                (false, false) => None,
                (true, true) => Some("both spectra are"),
                (true, false) => Some("the L = 24 spectrum is"),
                (false, true) => Some("the L = 48 spectrum is"),
            }
            .map_or(String::new(), |w| {
                format!(" ({w} largest at its lowest searched frequency: red, no dominant period)")
            });
            // Quasi-periodic at the paper's scale: an interior peak at L = 48 with a period
            // within a factor 4 of 4000 grains, more than twice as prominent as at L = 24.
            let v2 = if b.1 > 2.0 * a.1 && (1.0 / b.0 / 4000.0).ln().abs() < 4f64.ln() && !b.3 {
                "partly"
            } else {
                "not"
            };
            v.push(Verdict {
                id: "V2",
                result: "pile mass vs grains, p_mu = 0.34",
                paper: "L = 24 irregular on many scales; L = 48 quasi-periodic, period ≈ 4000".into(),
                measured: format!(
                    "largest interior spectral peak (power / median): L=24 {:.0} at {:.2e}, L=48 {:.0} at {:.2e}{red}; mass CV L=24 {:.3}, L=48 {:.3}",
                    a.1,
                    a.0,
                    b.1,
                    b.0,
                    cv(24).unwrap_or(f64::NAN),
                    cv(48).unwrap_or(f64::NAN)
                ),
                verdict: v2,
                note: "'partly': an interior L = 48 spectral peak more than twice as prominent as at L = 24, period within a factor 4 of 4000 grains, and the spectrum not largest at its lowest frequency; 'reproduced' is not claimed from a spectrum alone".into(),
            });
            let near = (b.0 / 2.5e-4).ln().abs() < 2f64.ln() && !b.3;
            v.push(Verdict {
                id: "V3",
                result: "power spectrum of the mass",
                paper: "peak at f ≈ 2.5·10⁻⁴ per grain for L = 48; none for L = 24 (25 runs)".into(),
                measured: format!("L=48: largest interior peak at {:.2e} per grain (period {:.0}); L=24: at {:.2e}; {} runs per size{red}", b.0, 1.0 / b.0, a.0, b.2),
                verdict: if near && b.1 > 2.0 * a.1 { "partly" } else { "not" },
                note: "'partly': an interior local maximum within a factor 2 of the paper's frequency, more prominent than at L = 24, the spectrum not largest at its lowest frequency".into(),
            });
        }
        _ => {
            for (id, r) in [
                ("V2", "pile mass vs grains, p_mu = 0.34"),
                ("V3", "power spectrum of the mass"),
            ] {
                v.push(Verdict {
                    id,
                    result: r,
                    paper: "see MODEL.md §9".into(),
                    measured: "no data (series too short)".into(),
                    verdict: "not",
                    note: String::new(),
                });
            }
        }
    }

    // V4, V5, V7: distributions at p_mu = 0.5.
    let sc = read_merged_piles(&dir.join("sweeps/scaling/merged")).unwrap_or_default();
    let b = Binning::default();
    let groups = |pick: &dyn Fn(&Runs) -> Vec<Vec<f64>>| -> Vec<SizeSamples> {
        sc.iter()
            .map(|((l, _), r)| SizeSamples {
                size: *l as f64,
                runs: pick(r),
            })
            .collect()
    };
    let tg = groups(&|r: &Runs| r.lifetime.clone());
    let largest = sc.iter().last();
    let y = largest.and_then(|(_, r)| {
        let all = r.lifetime.concat();
        let d = log_density(&all, b);
        let (lo, hi) = default_power_law_range(&all, &d)?;
        fit_power_law(&all, lo, hi, b)
    });
    let col = fit_collapse(
        &tg,
        &CollapseOptions {
            n_boot: 30,
            ..Default::default()
        },
    );
    v.push(Verdict {
        id: "V4",
        result: "lifetime p(T, L), p_mu = 0.5",
        paper: "y = 1.92 ± 0.05; λ = 0.80 ± 0.02, α = 1.60 ± 0.04".into(),
        measured: format!(
            "y = {} (L = {}); collapse {}",
            y.as_ref().map_or("—".into(), |f| format!(
                "{:.2} ± {:.2} over T in [{:.0}, {:.0}]",
                f.exponent, f.stderr, f.xmin, f.xmax
            )),
            largest.map_or(0, |x| x.0.0),
            col.as_ref().map_or("—".into(), |c| format!(
                "λ = {:.2} ± {:.2}, α = {:.2} ± {:.2}",
                c.lambda, c.lambda_err, c.alpha, c.alpha_err
            ))
        ),
        verdict: match (&y, &col) {
            (Some(f), Some(c))
                if (f.exponent - 1.92).abs() < 2.0 * (0.05 + f.stderr)
                    && (c.lambda - 0.8).abs() < 2.0 * (0.02 + c.lambda_err)
                    && (c.alpha - 1.6).abs() < 2.0 * (0.04 + c.alpha_err) =>
            {
                "reproduced"
            }
            (Some(f), _) if (f.exponent - 1.92).abs() < 2.0 * (0.05 + f.stderr) => "partly",
            _ => "not",
        },
        note: "agreement within two combined standard errors".into(),
    });
    let smallest = sc.iter().next();
    let se = smallest.and_then(|(_, r)| {
        let all = r.outflow.concat();
        let d = log_density(&all, b);
        fit_stretched_exp(&d, 1.0, f64::INFINITY, 0.34)
    });
    v.push(Verdict {
        id: "V5",
        result: "droplets p(M), small pile",
        paper: "no clean collapse; L = 20 fits exp(−c M^γ), γ = 0.34, c = 2.0 ± 0.2".into(),
        measured: se.as_ref().map_or("— (too few droplets)".into(), |f| {
            format!(
                "L = {}: γ fixed 0.34 → c = {:.2} ± {:.2} (χ²/dof {:.1}); γ free = {:.2} ± {:.2}",
                smallest.map_or(0, |x| x.0.0),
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
    });
    let fr = read_merged_piles(&dir.join("sweeps/friction/merged")).unwrap_or_default();
    let breadth: Vec<(String, f64, f64)> = fr
        .iter()
        .map(|((_, p), r)| {
            let m = r.outflow.concat();
            (p.clone(), quantile(&m, 0.99), mean(&m))
        })
        .collect();
    v.push(Verdict {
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
    });
    let e = largest.and_then(|(_, r)| dissipated_exponent(&r.dissipated.concat(), None, b));
    v.push(Verdict {
        id: "V7",
        result: "dissipated energy",
        paper: "power law, exponent 1.63 ± 0.06".into(),
        measured: e.as_ref().map_or("—".into(), |f| {
            format!(
                "{:.2} ± {:.2} over [{:.0}, {:.0}] (L = {})",
                f.exponent,
                f.stderr,
                f.xmin,
                f.xmax,
                largest.map_or(0, |x| x.0.0)
            )
        }),
        verdict: match &e {
            Some(f) if (f.exponent - 1.63).abs() < 2.0 * (0.06 + f.stderr) => "reproduced",
            _ => "not",
        },
        note: "maximum likelihood over the default range (peak of the density to its 90% quantile)"
            .into(),
    });
    Ok(v)
}

/// V5's verdict from the fit with γ fixed at 0.34: the paper's c = 2.0 ± 0.2 is only
/// reproduced where the stretched exponential describes the data (χ²/dof < 3); a c that
/// agrees from a fit that does not hold, or a good fit with another c, is "partly".
pub fn v5_verdict(c: f64, c_err: f64, chi2_dof: f64) -> &'static str {
    let agrees = (c - 2.0).abs() < 2.0 * (0.2 + c_err);
    let fits = chi2_dof < 3.0;
    match (agrees, fits) {
        (true, true) => "reproduced",
        (true, false) | (false, true) => "partly",
        (false, false) => "not",
    }
}

/// Write `report.md` with the verdicts, the plots found in `analysis/`, and the commands.
pub fn write_report(
    dir: &Path,
    v: &[Verdict],
    commands: &[String],
    seconds: f64,
    full: bool,
    failed: &[String],
) -> Result<PathBuf, GmlgError> {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "# gmlg reproduce {} — the paper's results V1–V7\n",
        if full { "--full" } else { "--quick" }
    );
    // Compute time of every task (a rerun reuses finished tasks, so this invocation's wall
    // time alone would understate it).
    let (mut task_secs, mut tasks) = (0.0, 0usize);
    for sweep in std::fs::read_dir(dir.join("sweeps"))
        .into_iter()
        .flatten()
        .flatten()
    {
        for t in std::fs::read_dir(sweep.path().join("tasks"))
            .into_iter()
            .flatten()
            .flatten()
        {
            for f in ["run.json", "angle.json"] {
                if let Ok(b) = std::fs::read(t.path().join(f))
                    && let Ok(j) = serde_json::from_slice::<serde_json::Value>(&b)
                    && let Some(w) = j["wall_seconds"].as_f64()
                {
                    task_secs += w;
                    tasks += 1;
                }
            }
        }
    }
    let _ = writeln!(
        s,
        "gmlg {}, rules hash in every run.json; {tasks} runs, {task_secs:.0} s of compute (sum over runs); this invocation took {seconds:.0} s.\n",
        crate::VERSION
    );
    let _ = writeln!(
        s,
        "| # | result | paper | measured | verdict |\n|---|---|---|---|---|"
    );
    for r in v {
        let _ = writeln!(
            s,
            "| {} | {} | {} | {} | **{}** |",
            r.id, r.result, r.paper, r.measured, r.verdict
        );
    }
    if !failed.is_empty() {
        let _ = writeln!(
            s,
            "\n**{} run(s) failed and are left out of the analysis:**\n",
            failed.len()
        );
        for f in failed {
            let _ = writeln!(s, "- {f}");
        }
    }
    let _ = writeln!(s, "\nNotes:");
    for r in v {
        if !r.note.is_empty() {
            let _ = writeln!(s, "- {}: {}", r.id, r.note);
        }
    }
    let mut pngs: Vec<String> = std::fs::read_dir(dir.join("analysis"))
        .map(|rd| {
            rd.flatten()
                .map(|e| e.file_name().to_string_lossy().to_string())
                .filter(|n| n.ends_with(".png"))
                .collect()
        })
        .unwrap_or_default();
    pngs.sort();
    if !pngs.is_empty() {
        let _ = writeln!(s, "\n## Plots\n");
        for p in pngs {
            let _ = writeln!(s, "![{p}](analysis/{p})\n");
        }
    }
    let _ = writeln!(s, "\n## Commands\n\n```sh");
    for c in commands {
        let _ = writeln!(s, "{c}");
    }
    let _ = writeln!(s, "```");
    let p = dir.join("report.md");
    std::fs::write(&p, s).map_err(|e| GmlgError::Io {
        context: p.display().to_string(),
        source: e,
    })?;
    Ok(p)
}

/// Plan (or reuse) the sweep of an experiment under `dir/sweeps/NAME`.
pub fn sweep_of(dir: &Path, e: &Experiment) -> Result<Sweep, GmlgError> {
    let d = dir.join("sweeps").join(e.name);
    if d.join("manifest.jsonl").exists() {
        return Sweep::load(&d).map_err(|x| err(x.to_string()));
    }
    plan(&e.spec, &d).map_err(|x| err(x.to_string()))
}
