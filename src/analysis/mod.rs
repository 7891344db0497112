//! Statistics of pile and silo runs and the paper's figures (the library side of `gmlg
//! analyze`, which `gmlg reproduce` calls in-process): log-binned densities and power laws
//! ([`stats`]), power spectra ([`spectra`]), finite-size-scaling collapse ([`collapse`]),
//! stretched exponentials ([`stretched`]); the inputs ([`inputs`]), the figures ([`figures`],
//! drawn by [`plot`]) and the analysis report ([`report`]).
//!
//! Every statistic is a pure function (the bootstrap takes a seed), tested on synthetic data
//! with known answers in `tests/analyze.rs`.

pub mod collapse;
pub mod figures;
pub mod inputs;
pub mod plot;
pub mod report;
pub mod spectra;
pub mod stats;
pub mod stretched;

pub use collapse::*;
pub use spectra::*;
pub use stats::*;
pub use stretched::*;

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
