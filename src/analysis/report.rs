//! An analysis run: the inputs' figures (CSV per curve, PNG per figure of the paper) and
//! `analysis.json` with every fitted number, its uncertainty, fit range and method.

use super::figures;
use super::inputs::{Group, Inputs, LifetimeFrom};
use super::stats::{Binning, Density, default_power_law_range, fit_power_law, log_density};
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

/// What an analysis made.
#[derive(Clone, Debug)]
pub struct AnalysisSummary {
    pub piles: usize,
    pub groups: usize,
    pub silos: usize,
    /// Figures drawn.
    pub figures: usize,
    /// Figures skipped and other notes.
    pub notes: Vec<String>,
    pub out: PathBuf,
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

/// The (x, density) points of a density.
pub(crate) fn pts(d: &Density) -> Vec<(f64, f64)> {
    d.x.iter().copied().zip(d.density.iter().copied()).collect()
}

/// A power-law fit of `samples` as JSON: over `range`, or the default range.
pub(crate) fn power_law_json(samples: &[f64], range: Option<(f64, f64)>, b: Binning) -> Value {
    let d = log_density(samples, b);
    let r = range.map(|r| (r, "given on the command line")).or_else(|| {
        default_power_law_range(samples, &d).map(|r| (r, "upper edge of the highest bin of the density to the 90% quantile of the positive samples"))
    });
    match r {
        None => {
            json!({"skipped": "fit range shorter than a factor of 4 (give one with --t-range/--m-range/--e-range)", "n": d.n, "zeros": d.zeros})
        }
        Some(((lo, hi), how)) => match fit_power_law(samples, lo, hi, b) {
            Some(f) => {
                json!({"fit": f, "range_rule": how, "n_positive": d.n, "zeros_skipped": d.zeros, "negative_skipped": d.negative})
            }
            None => {
                json!({"skipped": format!("fewer than 10 samples in [{lo}, {hi}] or no solution"), "range": [lo, hi]})
            }
        },
    }
}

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

/// The groups at friction `p`.
pub(crate) fn at_pmu<'a, 'b>(gs: &'b [Group<'a>], p: f64) -> Vec<&'b Group<'a>> {
    gs.iter().filter(|g| (g.p_mu - p).abs() < 1e-12).collect()
}

/// Analyse `inp` into `out` (created; existing files in it are overwritten): every figure
/// the data allow, and `analysis.json`.
pub fn analyze(
    inp: &Inputs,
    o: &AnalysisOptions,
    out: &Path,
) -> Result<AnalysisSummary, GmlgError> {
    std::fs::create_dir_all(out)
        .map_err(|e| GmlgError::io(format!("creating {}", out.display()), e))?;
    let gs = inp.groups();
    let mut rep = Report {
        out,
        figures: Default::default(),
        notes: inp.notes.clone(),
        json: Default::default(),
    };
    rep.put("gmlg_version", crate::VERSION.into());
    rep.put("inputs", inp.sources.clone().into());
    rep.put(
        "lifetime_from",
        match inp.lifetime_from {
            LifetimeFrom::Contact => {
                "contact: column lifetime_contact, updates from the first disturbance of the pile"
            }
            LifetimeFrom::Injection => {
                "injection: column lifetime, updates from injection (MODEL.md §8)"
            }
        }
        .into(),
    );
    rep.put(
        "groups",
        gs.iter()
            .map(|g| json!({"size": g.size, "p_mu": g.p_mu, "runs": g.runs.len(), "grains": g.runs.iter().map(|r| r.mass.len()).sum::<usize>()}))
            .collect::<Vec<_>>()
            .into(),
    );
    rep.put(
        "binning",
        json!({"bins_per_decade": o.bins_per_decade, "integer_bins": true, "density": "count / (positive samples · number of integers in the bin); zeros skipped and counted", "centre": "geometric mean of the smallest and largest integer in the bin"}),
    );
    figures::fig4_angle(&mut rep, &inp.silos)?;
    figures::fig6_fig7_mass(&mut rep, &gs, o)?;
    figures::fig8_fig9_collapse(&mut rep, &gs, o)?;
    figures::fig10_stretched(&mut rep, &gs, o)?;
    figures::fig11_friction(&mut rep, &gs, o)?;
    figures::fig12_dissipated(&mut rep, &gs, o)?;
    let made = rep
        .figures
        .values()
        .filter(|v| v.get("png").is_some())
        .count();
    rep.put("figures", Value::Object(rep.figures.clone()));
    rep.put("notes", rep.notes.clone().into());
    let text = serde_json::to_string_pretty(&Value::Object(std::mem::take(&mut rep.json)))
        .expect("analysis.json serializes");
    crate::io::write_atomic(&out.join("analysis.json"), text.as_bytes())?;
    Ok(AnalysisSummary {
        piles: inp.piles.len(),
        groups: gs.len(),
        silos: inp.silos.len(),
        figures: made,
        notes: rep.notes,
        out: out.to_path_buf(),
    })
}
