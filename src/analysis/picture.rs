//! The avalanche picture of pile runs, before any exponent is fitted: how often a grain
//! spills anything through the rim, P(M > 0), at each L; how the outflow is shared between
//! small events and big ones; how many grains only settle alone; where p(M) has holes; and
//! the lifetimes of the events that spill. A pile whose grains stick at the summit and
//! releases its mass in rare system-size failures shows here at once, whatever the fits say.

use super::inputs::{Group, PileRun};
use super::plot::{Kind, Panel, Series, plot, series};
use super::report::{AnalysisOptions, NO_PILES, Report, at_pmu, density_rows, pts, scaling_pmu};
use super::stats::{log_density, mean, quantile};
use crate::error::GmlgError;
use serde::Serialize;
use serde_json::json;
use std::fmt::Write as _;

/// An event is *big* when its droplet mass is at least this fraction of the run's mean pile
/// mass.
pub const BIG_EVENT_FRACTION: f64 = 0.05;
/// Bins per decade of the grid on which holes in p(M) are looked for.
pub const HOLE_BINS_PER_DECADE: f64 = 5.0;
/// The quantile of M among spilling events up to which p(M) must have no hole.
pub const HOLE_QUANTILE: f64 = 0.99;

/// The definitions, as `analysis.json` states them.
pub const DEFINITIONS: &str = "P(M>0): share of grains whose avalanche released mass through the rim (spread: standard deviation of the per-run shares); big share: share of all outflow carried by events with M >= 5% of the run's mean pile mass; single-grain share: share of grains with peak_movers = 1 and M = 0 (a lone grain settling); parts of p(T) (avalanche_lifetimes.csv, at the largest L): lone = peak_movers <= 1 and M = 0, several = peak_movers >= 2 and M = 0, spilling = M > 0, each part's density over all grains so that the parts add up to p(T); holes: empty bins [10^(k/5), 10^((k+1)/5)) holding at least one integer, among the spilling events' M, from the bin of M = 1 to the bin of their 99% quantile; decay exponent k of P(M>0) ~ L^-k: between the smallest and the largest L, and by least squares of ln P on ln L over all sizes";

/// The avalanche picture of one (L, p_mu).
#[derive(Clone, Debug, Serialize)]
pub struct Picture {
    pub size: usize,
    pub p_mu: f64,
    pub runs: usize,
    pub grains: usize,
    /// Grains whose avalanche spilled (M > 0).
    pub spilling: usize,
    /// P(M > 0) over all grains, and the standard deviation of the per-run shares (with two
    /// runs or more).
    pub p_spill: f64,
    pub p_spill_sd: Option<f64>,
    /// Share of the outflow carried by big events (`None`: nothing spilled).
    pub big_share: Option<f64>,
    /// Share of grains with one mover at most and nothing spilled.
    pub single_share: f64,
    /// The [`HOLE_QUANTILE`] quantile and the largest M among spilling events.
    pub q99_spill: Option<f64>,
    pub max_spill: Option<f64>,
    /// Empty bins `[lo, hi)` of p(M) among spilling events below their 99 % quantile.
    pub holes: Vec<(f64, f64)>,
    /// Median lifetime of the spilling events.
    pub spill_lifetime_median: Option<f64>,
}

/// Bin k of the hole grid holding `m` ≥ 1.
fn hole_bin(m: f64) -> i64 {
    (HOLE_BINS_PER_DECADE * m.log10() + 1e-9).floor() as i64
}

/// The empty bins of the hole grid among `spills` (all ≥ 1) from the bin of 1 to the bin of
/// `upto`: bins that hold no integer are not holes.
fn holes(spills: &[f64], upto: f64) -> Vec<(f64, f64)> {
    if upto < 1.0 {
        return vec![];
    }
    let present: std::collections::BTreeSet<i64> = spills
        .iter()
        .filter(|&&m| m >= 1.0)
        .map(|&m| hole_bin(m))
        .collect();
    (0..=hole_bin(upto))
        .filter_map(|k| {
            let lo = 10f64.powf(k as f64 / HOLE_BINS_PER_DECADE);
            let hi = 10f64.powf((k + 1) as f64 / HOLE_BINS_PER_DECADE);
            let holds_integer = (lo - 1e-9).ceil() < hi - 1e-9;
            (holds_integer && !present.contains(&k)).then_some((lo, hi))
        })
        .collect()
}

/// The avalanche picture of a group of runs.
pub fn picture(g: &Group) -> Picture {
    let (mut grains, mut spilling, mut single) = (0usize, 0usize, 0usize);
    let (mut out_all, mut out_big) = (0.0, 0.0);
    let mut spills = vec![];
    let mut spill_t = vec![];
    let mut shares = vec![];
    for r in &g.runs {
        let big = BIG_EVENT_FRACTION * mean(&r.mass);
        let mut s = 0usize;
        for k in 0..r.outflow.len() {
            let m = r.outflow[k];
            grains += 1;
            match event_kind(r, k) {
                SPILLING => {
                    s += 1;
                    spills.push(m);
                    spill_t.push(r.lifetime[k]);
                    out_all += m;
                    if m >= big {
                        out_big += m;
                    }
                }
                LONE => single += 1,
                _ => {}
            }
        }
        spilling += s;
        if !r.outflow.is_empty() {
            shares.push(s as f64 / r.outflow.len() as f64);
        }
    }
    let sd = (shares.len() >= 2).then(|| {
        let m = mean(&shares);
        (shares.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (shares.len() - 1) as f64).sqrt()
    });
    let q99 = (!spills.is_empty()).then(|| quantile(&spills, HOLE_QUANTILE));
    Picture {
        size: g.size,
        p_mu: g.p_mu,
        runs: g.runs.len(),
        grains,
        spilling,
        p_spill: spilling as f64 / grains.max(1) as f64,
        p_spill_sd: sd,
        big_share: (out_all > 0.0).then(|| out_big / out_all),
        single_share: single as f64 / grains.max(1) as f64,
        q99_spill: q99,
        max_spill: spills.iter().copied().reduce(f64::max),
        holes: q99.map_or(vec![], |q| holes(&spills, q)),
        spill_lifetime_median: (!spill_t.is_empty()).then(|| quantile(&spill_t, 0.5)),
    }
}

/// How P(M > 0) falls with L at one p_mu: P ~ L^-k.
#[derive(Clone, Debug, Serialize)]
pub struct SpillDecay {
    pub p_mu: f64,
    pub sizes: Vec<usize>,
    /// k between the smallest and the largest L.
    pub end_to_end: f64,
    /// k by least squares of ln P on ln L over all sizes.
    pub least_squares: f64,
}

/// The decay of P(M > 0) with L for each p_mu with two sizes or more (sizes where nothing
/// spilled are left out: ln 0).
pub fn spill_decay(pics: &[Picture]) -> Vec<SpillDecay> {
    let mut pmus: Vec<f64> = pics.iter().map(|p| p.p_mu).collect();
    pmus.sort_by(|a, b| a.total_cmp(b));
    pmus.dedup();
    pmus.into_iter()
        .filter_map(|pm| {
            let mut at: Vec<&Picture> = pics
                .iter()
                .filter(|p| p.p_mu == pm && p.p_spill > 0.0)
                .collect();
            at.sort_by_key(|p| p.size);
            if at.len() < 2 {
                return None;
            }
            let (a, z) = (at[0], at[at.len() - 1]);
            let k = -(z.p_spill / a.p_spill).ln() / (z.size as f64 / a.size as f64).ln();
            let x: Vec<f64> = at.iter().map(|p| (p.size as f64).ln()).collect();
            let y: Vec<f64> = at.iter().map(|p| p.p_spill.ln()).collect();
            let ls = super::stats::linear_fit(&x, &y).map_or(k, |f| -f.1);
            Some(SpillDecay {
                p_mu: pm,
                sizes: at.iter().map(|p| p.size).collect(),
                end_to_end: k,
                least_squares: ls,
            })
        })
        .collect()
}

/// The share of a group's outflow carried by events of droplet mass ≥ x, for each distinct
/// spilling M (rising): how the outflow is split between small and big events.
pub fn outflow_by_size(g: &Group) -> Vec<(f64, f64)> {
    let mut spills: Vec<f64> = g
        .runs
        .iter()
        .flat_map(|r| r.outflow.iter().copied().filter(|&m| m > 0.0))
        .collect();
    spills.sort_by(|a, b| a.total_cmp(b));
    let total: f64 = spills.iter().sum();
    let mut out = vec![];
    let mut above = total;
    let mut i = 0;
    while i < spills.len() {
        let m = spills[i];
        out.push((m, above / total));
        while i < spills.len() && spills[i] == m {
            above -= m;
            i += 1;
        }
    }
    out
}

/// The densities of the parts of p(T) at the largest L (`L,p_mu,kind,x,lo,hi,density,count`, x = T;
/// kind `all`, `lone`, `several`, `spilling`; each part's density is over all grains).
pub const PARTS_CSV: &str = "avalanche_lifetimes.csv";

/// The three kinds of event p(T) is made of, by [`event_kind`]: their names in
/// `avalanche_lifetimes.csv` and the plot.
pub const EVENT_KINDS: [&str; 3] = ["lone", "several", "spilling"];
const LONE: usize = 0;
const SEVERAL: usize = 1;
const SPILLING: usize = 2;

/// The kind of grain `k`'s event in run `r` (an index into [`EVENT_KINDS`]): spilling when it
/// released mass (M > 0); else lone, a grain settling alone (at most one mover at once); else
/// several movers that spilled nothing.
fn event_kind(r: &PileRun, k: usize) -> usize {
    if r.outflow[k] > 0.0 {
        SPILLING
    } else if r.peak_movers[k] <= 1.0 {
        LONE
    } else {
        SEVERAL
    }
}

/// The lifetimes of a group's grains split by [`event_kind`]: lone grains settling (the
/// single-grain share), events with several movers that spill nothing, and spilling events.
/// Each kind's density times its share of the grains is its part of p(T) over all grains, so
/// the parts add up to p(T) bin by bin: a p(T) that bends shows which kind of event makes each
/// stretch.
pub fn lifetime_parts(g: &Group) -> [Vec<f64>; 3] {
    let mut parts: [Vec<f64>; 3] = Default::default();
    for r in &g.runs {
        for k in 0..r.lifetime.len() {
            parts[event_kind(r, k)].push(r.lifetime[k]);
        }
    }
    parts
}

/// The avalanche picture of every group: `avalanche_picture.csv`, the `avalanche_picture`
/// entry of `analysis.json`, and `avalanche_picture.png` (P(M > 0) vs L per p_mu; p(T) of the
/// spilling events per L, the share of outflow in events of droplet mass ≥ M, and p(T) at the
/// largest L split into the parts of [`lifetime_parts`], at the p_mu nearest `o.pmu`, whose
/// densities are also `avalanche_lifetimes.csv`).
pub(crate) fn fig_picture(
    rep: &mut Report,
    gs: &[Group],
    o: &AnalysisOptions,
) -> Result<(), GmlgError> {
    let fig = "avalanche_picture";
    if gs.is_empty() {
        rep.skip(fig, NO_PILES.into());
        return Ok(());
    }
    let pics: Vec<Picture> = gs.iter().map(picture).collect();
    let decay = spill_decay(&pics);
    let opt = |v: Option<f64>| v.map_or(String::new(), |x| x.to_string());
    let mut csv = String::from(
        "L,p_mu,runs,grains,spilling,p_spill,p_spill_sd,big_share,single_share,q99_spill,max_spill,holes,spill_lifetime_median\n",
    );
    for p in &pics {
        let holes: Vec<String> = p
            .holes
            .iter()
            .map(|h| format!("{:.1}-{:.1}", h.0, h.1))
            .collect();
        let _ = writeln!(
            csv,
            "{},{},{},{},{},{},{},{},{},{},{},{},{}",
            p.size,
            p.p_mu,
            p.runs,
            p.grains,
            p.spilling,
            p.p_spill,
            opt(p.p_spill_sd),
            opt(p.big_share),
            p.single_share,
            opt(p.q99_spill),
            opt(p.max_spill),
            holes.join(" "),
            opt(p.spill_lifetime_median),
        );
    }
    rep.csv(&format!("{fig}.csv"), &csv)?;
    rep.put(
        fig,
        json!({"definitions": DEFINITIONS, "per_group": pics, "decay_with_size": decay}),
    );

    // Panel 1: P(M > 0) vs L, one series per p_mu, bars of ± one spread over runs.
    let mut by_pmu: Vec<Series> = vec![];
    for p in &pics {
        let name = format!("p_mu = {}", p.p_mu);
        if !by_pmu.iter().any(|s| s.name == name) {
            by_pmu.push(series(name.clone(), vec![], Kind::LinePoints));
        }
        let s = by_pmu.iter_mut().find(|s| s.name == name).expect("added");
        s.pts.push((p.size as f64, p.p_spill));
        if let Some(sd) = p.p_spill_sd {
            s.bars.push((
                p.size as f64,
                (p.p_spill - sd).max(p.p_spill * 0.1),
                p.p_spill + sd,
            ));
        }
    }
    let mut panels = vec![Panel {
        title: "grains that spill: P(M > 0) vs L".into(),
        xlabel: "L".into(),
        ylabel: "P(M > 0)".into(),
        logx: true,
        logy: true,
        series: by_pmu,
    }];
    // Panels 2 to 4 at one p_mu.
    let mut wrote_parts = false;
    if let Some(pm) = scaling_pmu(gs, o.pmu) {
        let b = o.binning();
        let mut life = vec![];
        let mut share = vec![];
        for g in at_pmu(gs, pm) {
            let t: Vec<f64> = g
                .runs
                .iter()
                .flat_map(|r| {
                    r.lifetime
                        .iter()
                        .zip(&r.outflow)
                        .filter(|(_, m)| **m > 0.0)
                        .map(|(t, _)| *t)
                })
                .collect();
            if !t.is_empty() {
                let d = log_density(&t, b);
                life.push(series(format!("L = {}", g.size), pts(&d), Kind::LinePoints));
            }
            let by = outflow_by_size(g);
            if !by.is_empty() {
                share.push(series(format!("L = {}", g.size), by, Kind::Line));
            }
        }
        panels.push(Panel {
            title: format!("lifetimes of spilling events, p_mu = {pm}"),
            xlabel: "T".into(),
            ylabel: "p(T | M > 0)".into(),
            logx: true,
            logy: true,
            series: life,
        });
        panels.push(Panel {
            title: format!("outflow in events of M or more, p_mu = {pm}"),
            xlabel: "M".into(),
            ylabel: "share of all outflow".into(),
            logx: true,
            logy: false,
            series: share,
        });
        // Panel 4: p(T) over all grains at the largest L, and its three parts.
        if let Some(g) = at_pmu(gs, pm).into_iter().max_by_key(|g| g.size) {
            let parts = lifetime_parts(g);
            let n: usize = parts.iter().map(Vec::len).sum();
            let mut csv = String::from("L,p_mu,kind,x,lo,hi,density,count\n");
            let mut put = |kind: &str, t: &[f64], share: f64| {
                let mut d = log_density(t, b);
                d.density.iter_mut().for_each(|v| *v *= share);
                density_rows(&mut csv, &format!("{},{pm},{kind}", g.size), &d);
                pts(&d)
            };
            let all: Vec<f64> = parts.concat();
            let mut series_t = vec![series(
                "all grains".to_string(),
                put("all", &all, 1.0),
                Kind::LinePoints,
            )];
            for (k, t) in parts.iter().enumerate() {
                if !t.is_empty() {
                    let share = t.len() as f64 / n.max(1) as f64;
                    let name = EVENT_KINDS[k];
                    series_t.push(series(
                        format!("{name} ({:.0} %)", 100.0 * share),
                        put(name, t, share),
                        Kind::LinePoints,
                    ));
                }
            }
            rep.csv(PARTS_CSV, &csv)?;
            wrote_parts = true;
            panels.push(Panel {
                title: format!("what p(T) is made of, L = {}, p_mu = {pm}", g.size),
                xlabel: "T".into(),
                ylabel: "p(T), parts over all grains".into(),
                logx: true,
                logy: true,
                series: series_t,
            });
        }
    }
    let n = panels.len();
    plot(&rep.png(&format!("{fig}.png")), &panels, 1, n)?;
    let own = format!("{fig}.csv");
    let written: &[&str] = if wrote_parts {
        &[&own, PARTS_CSV]
    } else {
        &[&own]
    };
    rep.done(fig, written, &format!("{fig}.png"));
    Ok(())
}
