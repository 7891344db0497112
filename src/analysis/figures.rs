//! The paper's figures from the inputs, one function each: Fig. 4 (angle of repose vs p_mu),
//! 6–7 (mass series and spectra), 8–9 (lifetime and droplet densities with their collapse),
//! 10 (stretched exponential), 11 (friction dependence), 12 (dissipated energy). Each writes
//! its CSVs and PNG into the report, or says why it is skipped.

use super::collapse::{CollapseFit, CollapseOptions, SizeSamples, fit_collapse};
use super::inputs::{Group, SiloRun};
use super::plot::{Kind, Panel, Series, plot, series};
use super::report::{
    AnalysisOptions, NO_PILES, Report, at_pmu, density_rows, pick_pmu, power_law_json, pts,
    scaling_pmu,
};
use super::spectra::{power_spectrum, spectral_peak};
use super::stats::{Binning, log_density};
use super::stretched::fit_stretched_exp;
use crate::error::GmlgError;
use serde_json::json;
use std::collections::BTreeMap;
use std::fmt::Write as _;

/// Fig. 4: the angle of repose vs p_mu, per silo width, with a bar up to the angle of
/// marginal stability.
pub(crate) fn fig4_angle(rep: &mut Report, silos: &[SiloRun]) -> Result<(), GmlgError> {
    // Fig. 4: angle vs p_mu.
    if silos.is_empty() {
        rep.skip("fig4_angle", "no silo outputs among the inputs".into());
    } else {
        // (width, p_mu key) → (p_mu, angles of repose, angles of marginal stability).
        type Angles = (f64, Vec<f64>, Vec<f64>);
        let mut agg: BTreeMap<(usize, String), Angles> = BTreeMap::new();
        for s in silos {
            let e = agg
                .entry((s.width, format!("{:020.10}", s.p_mu)))
                .or_insert((s.p_mu, vec![], vec![]));
            e.1.push(s.repose);
            e.2.push(s.marginal);
        }
        let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
        let se = |v: &[f64]| {
            if v.len() < 2 {
                return f64::NAN;
            }
            let m = mean(v);
            (v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (v.len() - 1) as f64 / v.len() as f64)
                .sqrt()
        };
        let mut csv = String::from(
            "width,p_mu,runs,angle_of_repose,repose_stderr,angle_of_marginal_stability,marginal_stderr\n",
        );
        let mut rows = vec![];
        let mut by_w: BTreeMap<usize, Series> = BTreeMap::new();
        for ((w, _), (p, r, m)) in &agg {
            let (mr, mm) = (mean(r), mean(m));
            let _ = writeln!(csv, "{w},{p},{},{mr},{},{mm},{}", r.len(), se(r), se(m));
            rows.push(json!({"width": w, "p_mu": p, "runs": r.len(), "angle_of_repose": mr, "repose_stderr_over_runs": se(r), "angle_of_marginal_stability": mm, "marginal_stderr_over_runs": se(m)}));
            let s = by_w.entry(*w).or_insert_with(|| {
                series(
                    format!("W = {w} (bar: up to marginal stability)"),
                    vec![],
                    Kind::Points,
                )
            });
            s.pts.push((*p, mr));
            s.bars.push((*p, mr, mm));
        }
        rep.csv("fig4_angle.csv", &csv)?;
        plot(
            &rep.png("fig4_angle.png"),
            &[Panel {
                title: "Fig. 4: angle of repose vs friction (silo)".into(),
                xlabel: "p_mu".into(),
                ylabel: "angle (degrees)".into(),
                logx: false,
                logy: false,
                series: by_w.into_values().collect(),
            }],
            1,
            1,
        )?;
        rep.put("angles", json!({"rows": rows, "method": crate::experiments::silo::ANGLE_METHOD, "error_bar": "from the angle of repose to the angle of marginal stability, as in the paper"}));
        rep.done("fig4_angle", &["fig4_angle.csv"], "fig4_angle.png");
    }

    Ok(())
}

/// Figs. 6 and 7: the mass series of the smallest and largest L, and the spectra of every L,
/// at the p_mu nearest `o.pmu_mass`.
pub(crate) fn fig6_fig7_mass(
    rep: &mut Report,
    gs: &[Group],
    o: &AnalysisOptions,
) -> Result<(), GmlgError> {
    // Fig. 6 and 7: mass series and spectra.
    let mut spectra_json = vec![];
    match pick_pmu(gs, o.pmu_mass, 1) {
        None => {
            rep.skip("fig6_mass", NO_PILES.into());
            rep.skip("fig7_spectra", NO_PILES.into());
        }
        Some(pm) => {
            let g = at_pmu(gs, pm);
            let two: Vec<&&Group> = if g.len() >= 2 {
                vec![&g[0], &g[g.len() - 1]]
            } else {
                vec![&g[0]]
            };
            if g.len() < 2 {
                rep.notes.push(format!(
                    "fig6_mass: only one size at p_mu = {pm}; one panel"
                ));
            }
            let mut csv = String::from("L,p_mu,grain,mass\n");
            let mut panels = vec![];
            for gr in &two {
                let m = &gr.runs[0].mass;
                for (i, v) in m.iter().enumerate() {
                    let _ = writeln!(csv, "{},{},{},{v}", gr.size, gr.p_mu, i);
                }
                panels.push(Panel {
                    title: format!("Fig. 6: pile mass, L = {}, p_mu = {}", gr.size, gr.p_mu),
                    xlabel: "grains dropped (after warm-up)".into(),
                    ylabel: "mass (particles)".into(),
                    logx: false,
                    logy: false,
                    series: vec![series(
                        format!("L = {} (run 1 of {})", gr.size, gr.runs.len()),
                        m.iter().enumerate().map(|(i, &v)| (i as f64, v)).collect(),
                        Kind::Line,
                    )],
                });
            }
            rep.csv("fig6_mass.csv", &csv)?;
            let n = panels.len();
            plot(&rep.png("fig6_mass.png"), &panels, n, 1)?;
            rep.done("fig6_mass", &["fig6_mass.csv"], "fig6_mass.png");

            let mut csv = String::from("L,p_mu,runs,length,frequency,power\n");
            let mut ss = vec![];
            for gr in &g {
                let cols = gr.column(0);
                let refs: Vec<&[f64]> = cols.iter().map(|v| v.as_slice()).collect();
                let Some(s) = power_spectrum(&refs, true) else {
                    rep.notes.push(format!(
                        "fig7_spectra: L = {} has fewer than 4 grains",
                        gr.size
                    ));
                    continue;
                };
                for (f, p) in s.freq.iter().zip(&s.power) {
                    let _ = writeln!(
                        csv,
                        "{},{},{},{},{f},{p}",
                        gr.size, gr.p_mu, s.n_series, s.length
                    );
                }
                let peak = spectral_peak(&s, 2);
                spectra_json.push(json!({"size": gr.size, "p_mu": gr.p_mu, "runs": s.n_series, "length": s.length, "peak": peak}));
                ss.push(series(
                    format!("L = {} ({} runs)", gr.size, s.n_series),
                    s.freq
                        .iter()
                        .copied()
                        .zip(s.power.iter().copied())
                        .collect(),
                    Kind::Line,
                ));
            }
            if ss.is_empty() {
                rep.skip("fig7_spectra", "no series long enough".into());
            } else {
                rep.csv("fig7_spectra.csv", &csv)?;
                plot(
                    &rep.png("fig7_spectra.png"),
                    &[Panel {
                        title: format!("Fig. 7: power spectrum of the pile mass, p_mu = {pm}"),
                        xlabel: "frequency (1/grain)".into(),
                        ylabel: "power".into(),
                        logx: true,
                        logy: true,
                        series: ss,
                    }],
                    1,
                    1,
                )?;
                rep.done("fig7_spectra", &["fig7_spectra.csv"], "fig7_spectra.png");
            }
        }
    }
    rep.put(
        "spectra",
        json!({"p_mu": pick_pmu(gs, o.pmu_mass, 1), "per_size": spectra_json, "method": "rustfft of each run's mass series (one value per grain), mean removed, Hann window, |X_k|^2 / sum w^2, averaged over the runs of a size truncated to the shortest; peak = largest power above the 2 lowest bins, prominence = peak / median power"}),
    );

    Ok(())
}

/// Figs. 8 and 9: the lifetime and droplet densities per L at the p_mu nearest `o.pmu`, their
/// power laws and finite-size collapse.
pub(crate) fn fig8_fig9_collapse(
    rep: &mut Report,
    gs: &[Group],
    o: &AnalysisOptions,
) -> Result<(), GmlgError> {
    // Fig. 8, 9, 12: lifetime, droplets, dissipation at p_mu ≈ o.pmu.
    let pc = scaling_pmu(gs, o.pmu);
    let b = o.binning();
    let copt = CollapseOptions {
        binning: b,
        min_count: o.min_count,
        n_boot: o.boot,
        seed: o.seed,
        ..Default::default()
    };
    for (col, key, fig, sym, range) in [
        (1usize, "lifetime", "fig8_lifetime", "T", o.t_range),
        (2, "droplets", "fig9_droplets", "M", o.m_range),
    ] {
        let Some(p) = pc else {
            rep.skip(fig, NO_PILES.into());
            continue;
        };
        let g = at_pmu(gs, p);
        let mut dens = String::from("L,p_mu,x,lo,hi,density,count\n");
        let mut raw = vec![];
        let mut pl = vec![];
        for gr in &g {
            let s = gr.column(col).concat();
            let d = log_density(&s, b);
            density_rows(&mut dens, &format!("{},{}", gr.size, gr.p_mu), &d);
            raw.push(series(
                format!("L = {}", gr.size),
                pts(&d),
                Kind::LinePoints,
            ));
            let mut v = power_law_json(&s, range, b);
            v["size"] = gr.size.into();
            pl.push(v);
        }
        let mut entry = json!({"p_mu": p, "power_law": pl});
        rep.csv(&format!("{fig}_density.csv"), &dens)?;
        let groups_s: Vec<SizeSamples> = g
            .iter()
            .map(|gr| SizeSamples {
                size: gr.size as f64,
                runs: gr.column(col),
            })
            .collect();
        let fit = if g.len() >= 2 {
            fit_collapse(&groups_s, &copt)
        } else {
            None
        };
        match fit {
            None => {
                let why = if g.len() < 2 {
                    format!(
                        "one size only at p_mu = {p}: no collapse; raw densities in {fig}_density.csv"
                    )
                } else {
                    "collapse fit failed (too few overlapping bins)".into()
                };
                entry["collapse"] = json!({"skipped": why.clone()});
                plot(
                    &rep.png(&format!("{fig}.png")),
                    &[Panel {
                        title: format!(
                            "{sym} density, p_mu = {p} (no collapse: {})",
                            if g.len() < 2 {
                                "one size"
                            } else {
                                "fit failed"
                            }
                        ),
                        xlabel: sym.into(),
                        ylabel: format!("p({sym})"),
                        logx: true,
                        logy: true,
                        series: raw,
                    }],
                    1,
                    1,
                )?;
                rep.notes.push(format!("{fig}: {why}"));
                rep.done(fig, &[&format!("{fig}_density.csv")], &format!("{fig}.png"));
            }
            Some(f) => {
                let c = Collapsed {
                    fig,
                    sym,
                    p,
                    col,
                    groups: &g,
                    raw,
                };
                entry["collapse"] = collapse_figure(rep, c, &f, b)?;
            }
        }
        rep.put(key, entry);
    }

    Ok(())
}

/// A density figure whose collapse fit succeeded: the raw densities per L and what they show.
struct Collapsed<'a, 'b> {
    fig: &'a str,
    sym: &'a str,
    p: f64,
    /// The column (1 lifetime, 2 droplets).
    col: usize,
    groups: &'a [&'a Group<'b>],
    raw: Vec<Series>,
}

/// The collapse panel beside the smallest and largest L's raw densities; the collapse's JSON.
fn collapse_figure(
    rep: &mut Report,
    c: Collapsed,
    f: &CollapseFit,
    b: Binning,
) -> Result<serde_json::Value, GmlgError> {
    let Collapsed {
        fig,
        sym,
        p,
        col,
        groups: g,
        raw,
    } = c;
    let mut csv = String::from("L,p_mu,x_scaled,p_scaled,alpha,lambda\n");
    let mut coll = vec![];
    for gr in g {
        let d = log_density(&gr.column(col).concat(), b);
        let l = gr.size as f64;
        let q: Vec<(f64, f64)> = pts(&d)
            .into_iter()
            .map(|(x, y)| (x / l.powf(f.lambda), y * l.powf(f.alpha)))
            .collect();
        for (x, y) in q.iter().filter(|p| p.0.is_finite()) {
            let _ = writeln!(
                csv,
                "{},{},{x},{y},{},{}",
                gr.size, gr.p_mu, f.alpha, f.lambda
            );
        }
        coll.push(series(format!("L = {}", gr.size), q, Kind::LinePoints));
    }
    rep.csv(&format!("{fig}_collapse.csv"), &csv)?;
    let (an, ln) = if col == 1 {
        ("alpha", "lambda")
    } else {
        ("beta", "mu")
    };
    // Raw curves: the smallest and the largest size, as in the paper's inset.
    let raw2: Vec<Series> = if raw.len() > 2 {
        let last = raw.len() - 1;
        raw.into_iter()
            .enumerate()
            .filter(|(i, _)| *i == 0 || *i == last)
            .map(|x| x.1)
            .collect()
    } else {
        raw
    };
    plot(
        &rep.png(&format!("{fig}.png")),
        &[
            Panel {
                title: format!("raw {sym} densities, p_mu = {p}"),
                xlabel: sym.into(),
                ylabel: format!("p({sym}, L)"),
                logx: true,
                logy: true,
                series: raw2,
            },
            Panel {
                title: format!(
                    "Fig. {}: collapse, {an} = {:.2} ± {:.2}, {ln} = {:.2} ± {:.2}",
                    if col == 1 { 8 } else { 9 },
                    f.alpha,
                    f.alpha_err,
                    f.lambda,
                    f.lambda_err
                ),
                xlabel: format!("{sym} / L^{ln}"),
                ylabel: format!("p({sym}, L) · L^{an}"),
                logx: true,
                logy: true,
                series: coll,
            },
        ],
        1,
        2,
    )?;
    let v = json!({an: f.alpha, format!("{an}_err"): f.alpha_err, ln: f.lambda, format!("{ln}_err"): f.lambda_err, "fit": f, "exponent_from_collapse": f.alpha / f.lambda});
    rep.done(
        fig,
        &[
            &format!("{fig}_density.csv"),
            &format!("{fig}_collapse.csv"),
        ],
        &format!("{fig}.png"),
    );
    Ok(v)
}

/// Fig. 10: the stretched exponential of the droplets at the smallest L.
pub(crate) fn fig10_stretched(
    rep: &mut Report,
    gs: &[Group],
    o: &AnalysisOptions,
) -> Result<(), GmlgError> {
    let Some(p) = scaling_pmu(gs, o.pmu) else {
        rep.skip("fig10_stretched", NO_PILES.into());
        return Ok(());
    };
    let b = o.binning();
    let g = at_pmu(gs, p);
    let gr = g[0];
    let s = gr.column(2).concat();
    let d = log_density(&s, b);
    match fit_stretched_exp(&d, 1.0, f64::INFINITY, o.gamma) {
        None => {
            rep.skip(
                "fig10_stretched",
                format!("fewer than 5 droplet bins at L = {}", gr.size),
            );
            rep.put(
                "stretched_exponential",
                json!({"skipped": "fewer than 5 droplet bins", "size": gr.size}),
            );
        }
        Some(f) => {
            let mut csv = String::from("L,p_mu,M,density,count,fit_gamma_free,fit_gamma_fixed\n");
            let free = |m: f64| (f.ln_amplitude - f.c * m.powf(f.gamma)).exp();
            let fixed = |m: f64| (f.ln_amplitude_fixed - f.c_fixed * m.powf(f.gamma_fixed)).exp();
            for i in 0..d.x.len() {
                let _ = writeln!(
                    csv,
                    "{},{},{},{},{},{},{}",
                    gr.size,
                    p,
                    d.x[i],
                    d.density[i],
                    d.count[i],
                    free(d.x[i]),
                    fixed(d.x[i])
                );
            }
            rep.csv("fig10_stretched.csv", &csv)?;
            let xs: Vec<f64> = d.x.clone();
            plot(
                &rep.png("fig10_stretched.png"),
                &[Panel {
                    title: format!(
                        "Fig. 10: droplets L = {}, p_mu = {p}: exp(-c M^gamma)",
                        gr.size
                    ),
                    xlabel: "M".into(),
                    ylabel: "p(M)".into(),
                    logx: true,
                    logy: true,
                    series: vec![
                        series("data", pts(&d), Kind::Points),
                        series(
                            format!(
                                "gamma = {:.3} ± {:.3}, c = {:.2} ± {:.2}",
                                f.gamma, f.gamma_err, f.c, f.c_err
                            ),
                            xs.iter().map(|&m| (m, free(m))).collect(),
                            Kind::Line,
                        ),
                        series(
                            format!(
                                "gamma = {} fixed, c = {:.2} ± {:.2}",
                                f.gamma_fixed, f.c_fixed, f.c_fixed_err
                            ),
                            xs.iter().map(|&m| (m, fixed(m))).collect(),
                            Kind::Dashed,
                        ),
                    ],
                }],
                1,
                1,
            )?;
            rep.put(
                "stretched_exponential",
                json!({"size": gr.size, "p_mu": p, "fit": f}),
            );
            rep.done(
                "fig10_stretched",
                &["fig10_stretched.csv"],
                "fig10_stretched.png",
            );
        }
    }

    Ok(())
}

/// Fig. 11: the droplet densities at the largest L with runs at two or more p_mu.
pub(crate) fn fig11_friction(
    rep: &mut Report,
    gs: &[Group],
    o: &AnalysisOptions,
) -> Result<(), GmlgError> {
    let b = o.binning();
    // Fig. 11: friction dependence of the droplets at the largest L with ≥ 2 p_mu.
    let mut sizes: BTreeMap<usize, Vec<&Group>> = BTreeMap::new();
    for g in gs {
        sizes.entry(g.size).or_default().push(g);
    }
    match sizes.iter().rev().find(|(_, v)| v.len() >= 2) {
        None => rep.skip(
            "fig11_friction",
            "no size with runs at two or more p_mu".into(),
        ),
        Some((l, v)) => {
            let mut csv = String::from("L,p_mu,M,lo,hi,density,count\n");
            let mut ss = vec![];
            let mut fr = vec![];
            for gr in v {
                let s = gr.column(2).concat();
                let d = log_density(&s, b);
                density_rows(&mut csv, &format!("{l},{}", gr.p_mu), &d);
                ss.push(series(
                    format!("p_mu = {}", gr.p_mu),
                    pts(&d),
                    Kind::LinePoints,
                ));
                let mut pl = power_law_json(&s, o.m_range, b);
                pl["p_mu"] = gr.p_mu.into();
                fr.push(pl);
            }
            rep.csv("fig11_friction.csv", &csv)?;
            plot(
                &rep.png("fig11_friction.png"),
                &[Panel {
                    title: format!("Fig. 11: droplet density vs friction, L = {l}"),
                    xlabel: "M".into(),
                    ylabel: "p(M)".into(),
                    logx: true,
                    logy: true,
                    series: ss,
                }],
                1,
                1,
            )?;
            rep.put("friction", json!({"size": l, "power_law": fr}));
            rep.done(
                "fig11_friction",
                &["fig11_friction.csv"],
                "fig11_friction.png",
            );
        }
    }

    Ok(())
}

/// Fig. 12: the dissipated energy per avalanche at the p_mu nearest `o.pmu`.
pub(crate) fn fig12_dissipated(
    rep: &mut Report,
    gs: &[Group],
    o: &AnalysisOptions,
) -> Result<(), GmlgError> {
    let Some(p) = scaling_pmu(gs, o.pmu) else {
        rep.skip("fig12_dissipated", NO_PILES.into());
        return Ok(());
    };
    let b = o.binning();
    let g = at_pmu(gs, p);
    let mut csv = String::from("L,p_mu,E,lo,hi,density,count\n");
    let mut ss = vec![];
    let mut fits = vec![];
    for gr in &g {
        let s = gr.column(3).concat();
        let d = log_density(&s, b);
        density_rows(&mut csv, &format!("{},{}", gr.size, gr.p_mu), &d);
        ss.push(series(
            format!("L = {}", gr.size),
            pts(&d),
            Kind::LinePoints,
        ));
        let pos: Vec<f64> = s.iter().copied().filter(|&x| x > 0.0).collect();
        let mut v = power_law_json(&pos, o.e_range, b);
        v["size"] = gr.size.into();
        v["zeros_and_negative_skipped"] = (s.len() - pos.len()).into();
        fits.push(v);
    }
    rep.csv("fig12_dissipated.csv", &csv)?;
    plot(
        &rep.png("fig12_dissipated.png"),
        &[Panel {
            title: format!("Fig. 12: dissipated energy per avalanche, p_mu = {p}"),
            xlabel: "E (potential energy units)".into(),
            ylabel: "p(E)".into(),
            logx: true,
            logy: true,
            series: ss,
        }],
        1,
        1,
    )?;
    rep.put(
        "dissipated",
        json!({"p_mu": p, "power_law": fits, "note": "positive values only"}),
    );
    rep.done(
        "fig12_dissipated",
        &["fig12_dissipated.csv"],
        "fig12_dissipated.png",
    );

    Ok(())
}
