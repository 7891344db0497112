//! The report an analysis writes: its options, the figures made or skipped, the notes and the
//! values of `analysis.json`, and the helpers every figure shares.

use super::inputs::Group;
use super::stats::{Binning, Density, default_power_law_range, log_density, windowed_power_law};
use crate::error::GmlgError;
use serde_json::{Value, json};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// The options of an analysis (the defaults are `gmlg analyze`'s).
#[derive(Clone, Debug)]
pub struct AnalysisOptions {
    /// Log bins per decade.
    pub bins_per_decade: f64,
    /// Bins with fewer samples are left out of the collapse fits.
    pub min_count: u64,
    /// Bootstrap refits for the collapse uncertainties, and their seed.
    pub boot: usize,
    pub seed: u64,
    /// p_mu of the lifetime, droplet and dissipation figures (the nearest present).
    pub pmu: f64,
    /// p_mu of the mass series and spectra (the nearest present).
    pub pmu_mass: f64,
    /// Power-law fit ranges of T, M and E (default: from the density maximum to the 90 %
    /// quantile).
    pub t_range: Option<(f64, f64)>,
    pub m_range: Option<(f64, f64)>,
    pub e_range: Option<(f64, f64)>,
    /// γ held fixed in the second stretched-exponential fit.
    pub gamma: f64,
}

impl Default for AnalysisOptions {
    fn default() -> Self {
        AnalysisOptions {
            bins_per_decade: 10.0,
            min_count: 10,
            boot: 100,
            seed: 1,
            pmu: 0.5,
            pmu_mass: 0.34,
            t_range: None,
            m_range: None,
            e_range: None,
            gamma: 0.34,
        }
    }
}

impl AnalysisOptions {
    pub(crate) fn binning(&self) -> Binning {
        Binning {
            bins_per_decade: self.bins_per_decade,
            discrete: true,
        }
    }
}

/// The report being written: its directory, the figures made or skipped, and the notes.
pub(crate) struct Report<'a> {
    pub out: &'a Path,
    pub figures: serde_json::Map<String, Value>,
    pub notes: Vec<String>,
    /// `analysis.json` being built.
    pub json: serde_json::Map<String, Value>,
}

impl Report<'_> {
    pub fn csv(&self, name: &str, text: &str) -> Result<(), GmlgError> {
        crate::io::write_atomic(&self.out.join(name), text.as_bytes())
    }
    pub fn png(&self, name: &str) -> PathBuf {
        self.out.join(name)
    }
    pub fn skip(&mut self, fig: &str, why: String) {
        self.notes.push(format!("{fig} skipped: {why}"));
        self.figures.insert(fig.into(), json!({ "skipped": why }));
    }
    pub fn done(&mut self, fig: &str, csv: &[&str], png: &str) {
        self.figures
            .insert(fig.into(), json!({"csv": csv, "png": png}));
    }
    pub fn put(&mut self, key: &str, v: Value) {
        self.json.insert(key.into(), v);
    }
}

/// Rows `prefix,x,lo,hi,density,count` of a density.
pub(crate) fn density_rows(buf: &mut String, prefix: &str, d: &Density) {
    for i in 0..d.x.len() {
        let _ = writeln!(
            buf,
            "{prefix},{},{},{},{},{}",
            d.x[i], d.lo[i], d.hi[i], d.density[i], d.count[i]
        );
    }
}

/// The (x, density) points of a density, with a (NaN, NaN) break wherever empty bins lie
/// between two filled ones (a plot leaves the gap open; CSV writers skip the breaks).
pub(crate) fn pts(d: &Density) -> Vec<(f64, f64)> {
    let mut out = Vec::with_capacity(d.x.len());
    for i in 0..d.x.len() {
        if i > 0 && d.lo[i] > d.hi[i - 1] {
            out.push((f64::NAN, f64::NAN));
        }
        out.push((d.x[i], d.density[i]));
    }
    out
}

/// A power-law fit of `samples` as JSON: over `range`, or the default range, with the
/// windows shifted half a decade either side and whether the power law holds by their rule
/// ([`windowed_power_law`]).
pub(crate) fn power_law_json(samples: &[f64], range: Option<(f64, f64)>, b: Binning) -> Value {
    let d = log_density(samples, b);
    let r = range.map(|r| (r, "given on the command line")).or_else(|| {
        default_power_law_range(samples, &d).map(|r| (r, "upper edge of the highest bin of the density to the 90% quantile of the positive samples"))
    });
    match r {
        None => {
            json!({"skipped": "fit range shorter than a factor of 4 (give one with --t-range/--m-range/--e-range)", "n": d.n, "zeros": d.zeros})
        }
        Some(((lo, hi), how)) => {
            let w = windowed_power_law(samples, lo, hi, b);
            match w.range_fit() {
                Some(f) => {
                    json!({"fit": f, "range_rule": how, "n_positive": d.n, "zeros_skipped": d.zeros, "negative_skipped": d.negative, "power_law_holds": w.holds, "why_not": w.why, "windows": w.windows, "window_rule": WINDOW_RULE})
                }
                None => {
                    json!({"skipped": format!("fewer than 10 samples in [{lo}, {hi}] or no solution"), "range": [lo, hi]})
                }
            }
        }
    }
}

/// The power-law verdict rule, as `analysis.json` and the report state it.
pub const WINDOW_RULE: &str = "a power law holds when the fit range and the same range shifted half a decade down and up (each clipped to the data) all span at least one decade, all give a fit, and every two of their exponents agree within two combined standard errors";

/// The p_mu nearest `target` among those with runs at `min_sizes` sizes or more.
pub(crate) fn pick_pmu(gs: &[Group], target: f64, min_sizes: usize) -> Option<f64> {
    let mut by: Vec<(f64, usize)> = Vec::new();
    for g in gs {
        match by.iter_mut().find(|b| b.0 == g.p_mu) {
            Some(b) => b.1 += 1,
            None => by.push((g.p_mu, 1)),
        }
    }
    by.sort_by(|a, b| a.0.total_cmp(&b.0));
    by.iter()
        .filter(|v| v.1 >= min_sizes)
        .map(|v| v.0)
        .min_by(|a, b| (a - target).abs().total_cmp(&(b - target).abs()))
}

/// The p_mu of the scaling figures: the one nearest `target` with runs at two sizes or more,
/// else at one.
pub(crate) fn scaling_pmu(gs: &[Group], target: f64) -> Option<f64> {
    pick_pmu(gs, target, 2).or_else(|| pick_pmu(gs, target, 1))
}

/// Why a figure over pile runs was skipped when there are none.
pub(crate) const NO_PILES: &str = "no pile runs among the inputs";

/// The groups at friction `p`.
pub(crate) fn at_pmu<'a, 'b>(gs: &'b [Group<'a>], p: f64) -> Vec<&'b Group<'a>> {
    gs.iter().filter(|g| (g.p_mu - p).abs() < 1e-12).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn density_points_break_at_empty_bins_so_no_line_bridges_them() {
        let s = [1.0, 1.0, 2.0, 50.0, 60.0];
        let d = log_density(
            &s,
            Binning {
                bins_per_decade: 5.0,
                discrete: true,
            },
        );
        let p = pts(&d);
        let breaks = p.iter().filter(|q| q.0.is_nan()).count();
        assert_eq!(breaks, 1, "{p:?}");
        assert_eq!(p.len(), d.x.len() + 1);
        assert!(!p[0].0.is_nan() && !p[p.len() - 1].0.is_nan());
    }
}
