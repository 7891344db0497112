//! Statistics of pile and silo runs and the paper's figures (the library side of `gmlg
//! analyze`, which `gmlg reproduce` calls in-process): log-binned densities and power laws
//! ([`stats`]), power spectra ([`spectra`]), finite-size-scaling collapse ([`collapse`]),
//! stretched exponentials ([`stretched`]); the inputs ([`inputs`]), the figures ([`figures`],
//! drawn by [`plot`]), the avalanche picture ([`picture`]) and the analysis report
//! ([`report`]); [`analyze`] runs them all.
//!
//! Every statistic is a pure function (the bootstrap takes a seed), tested on synthetic data
//! with known answers in `tests/analyze.rs`.

pub mod collapse;
pub mod figures;
pub mod inputs;
pub mod picture;
pub mod plot;
pub mod report;
pub mod spectra;
pub mod stats;
pub mod stretched;

pub use collapse::*;
pub use report::AnalysisOptions;
pub use spectra::*;
pub use stats::*;
pub use stretched::*;

use crate::error::GmlgError;
use inputs::Inputs;
use report::Report;
use serde_json::{Value, json};
use std::path::{Path, PathBuf};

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
    rep.put("lifetime_from", inp.lifetime_from.describe().into());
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
    picture::fig_picture(&mut rep, &gs, o)?;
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

/// The minimum of a unimodal `f` on [lo, hi] by golden-section search: `iters` steps, the
/// middle of the last bracket.
pub(crate) fn golden_min(f: impl Fn(f64) -> f64, mut lo: f64, mut hi: f64, iters: usize) -> f64 {
    let g = 0.5 * (5f64.sqrt() - 1.0);
    for _ in 0..iters {
        let (m1, m2) = (hi - g * (hi - lo), lo + g * (hi - lo));
        if f(m1) < f(m2) {
            hi = m2;
        } else {
            lo = m1;
        }
    }
    0.5 * (lo + hi)
}
