//! Finite-size-scaling collapse p(x, L) L^α against x / L^λ: the best (α, λ) of a set of
//! log-binned curves, with bootstrap errors.

use super::golden_min;
use super::stats::{Binning, Density, log_density};
use rand::{RngExt, SeedableRng};
use rand_xoshiro::Xoshiro256PlusPlus;
use serde::Serialize;

/// One curve of a finite-size-scaling collapse: a density at size L.
#[derive(Clone, Debug, Serialize)]
pub struct Curve {
    pub size: f64,
    pub x: Vec<f64>,
    pub p: Vec<f64>,
}

impl Curve {
    /// The bins of a density with at least `min_count` samples.
    pub fn from_density(size: f64, d: &Density, min_count: u64) -> Curve {
        let keep: Vec<usize> = (0..d.x.len())
            .filter(|&i| d.count[i] >= min_count)
            .collect();
        Curve {
            size,
            x: keep.iter().map(|&i| d.x[i]).collect(),
            p: keep.iter().map(|&i| d.density[i]).collect(),
        }
    }
}

/// Grid spacing (in log10 of the rescaled variable) on which the collapse spread is measured.
pub const COLLAPSE_GRID: f64 = 0.05;

/// For a given λ, the α that minimises the spread and that spread. On a grid of spacing
/// [`COLLAPSE_GRID`] in log10(x / L^λ), each curve's log10 p is interpolated linearly between its
/// bins; at points covered by ≥ 2 curves, the variance across curves of log10 p + α log10 L is
/// summed. That sum is quadratic in α, so the best α is exact. Spread = mean variance per
/// point; None with fewer than 5 overlapping points.
pub fn collapse_best_alpha(curves: &[Curve], lambda: f64) -> Option<(f64, f64)> {
    let resc: Vec<(f64, Vec<f64>, Vec<f64>)> = curves
        .iter()
        .filter(|c| c.x.len() >= 2)
        .map(|c| {
            let ll = c.size.log10();
            (
                ll,
                c.x.iter().map(|x| x.log10() - lambda * ll).collect(),
                c.p.iter().map(|p| p.log10()).collect(),
            )
        })
        .collect();
    if resc.len() < 2 {
        return None;
    }
    let umin = resc.iter().map(|r| r.1[0]).fold(f64::INFINITY, f64::min);
    let umax = resc
        .iter()
        .map(|r| r.1[r.1.len() - 1])
        .fold(f64::NEG_INFINITY, f64::max);
    let (mut a, mut b, mut c, mut pts) = (0.0, 0.0, 0.0, 0usize);
    let k0 = (umin / COLLAPSE_GRID).ceil() as i64;
    let k1 = (umax / COLLAPSE_GRID).floor() as i64;
    let mut ys = Vec::with_capacity(resc.len());
    let mut ls = Vec::with_capacity(resc.len());
    for k in k0..=k1 {
        let u = k as f64 * COLLAPSE_GRID;
        ys.clear();
        ls.clear();
        for (ll, us, ps) in &resc {
            if u < us[0] || u > us[us.len() - 1] {
                continue;
            }
            let j = us.partition_point(|&v| v <= u).clamp(1, us.len() - 1);
            let t = (u - us[j - 1]) / (us[j] - us[j - 1]);
            ys.push(ps[j - 1] + t * (ps[j] - ps[j - 1]));
            ls.push(*ll);
        }
        if ys.len() < 2 {
            continue;
        }
        let m = ys.len() as f64;
        let my = ys.iter().sum::<f64>() / m;
        let ml = ls.iter().sum::<f64>() / m;
        for i in 0..ys.len() {
            let (dy, dl) = (ys[i] - my, ls[i] - ml);
            a += dy * dy / m;
            b += dy * dl / m;
            c += dl * dl / m;
        }
        pts += 1;
    }
    if pts < 5 || c <= 0.0 {
        return None;
    }
    let alpha = -b / c;
    let spread = (a + 2.0 * alpha * b + alpha * alpha * c) / pts as f64;
    Some((alpha, spread.max(0.0)))
}

/// Best (α, λ, spread) of a set of curves: λ on a grid of 0.01 over `lambda_range`, then a
/// golden-section refinement within ±0.01 of the best grid value, α exact for each λ.
pub fn fit_collapse_curves(curves: &[Curve], lambda_range: (f64, f64)) -> Option<(f64, f64, f64)> {
    let eval = |l: f64| collapse_best_alpha(curves, l);
    let mut best: Option<(f64, f64, f64)> = None;
    let steps = ((lambda_range.1 - lambda_range.0) / 0.01).round().max(1.0) as usize;
    for i in 0..=steps {
        let l = lambda_range.0 + i as f64 * 0.01;
        if let Some((a, s)) = eval(l)
            && best.is_none_or(|b| s < b.2)
        {
            best = Some((a, l, s));
        }
    }
    let (_, l0, _) = best?;
    let f = |l: f64| eval(l).map_or(f64::INFINITY, |v| v.1);
    let l = golden_min(f, l0 - 0.01, l0 + 0.01, 30);
    match eval(l) {
        Some((a, s)) if s <= best?.2 => Some((a, l, s)),
        _ => best,
    }
}

/// Options of [`fit_collapse`].
#[derive(Clone, Debug, Serialize)]
pub struct CollapseOptions {
    pub binning: Binning,
    /// Bins with fewer samples are left out of the collapse.
    pub min_count: u64,
    pub lambda_range: (f64, f64),
    pub n_boot: usize,
    pub seed: u64,
}

impl Default for CollapseOptions {
    fn default() -> Self {
        CollapseOptions {
            binning: Binning::default(),
            min_count: 10,
            lambda_range: (0.05, 3.0),
            n_boot: 100,
            seed: 1,
        }
    }
}

/// The samples of one size: one vector per independent run.
#[derive(Clone, Debug)]
pub struct SizeSamples {
    pub size: f64,
    pub runs: Vec<Vec<f64>>,
}

/// A fitted collapse p(X, L) ≈ L^−α f(X / L^λ).
#[derive(Clone, Debug, Serialize)]
pub struct CollapseFit {
    pub alpha: f64,
    pub alpha_err: f64,
    pub lambda: f64,
    pub lambda_err: f64,
    /// Mean variance of log10 p·L^α across curves per grid point at the optimum.
    pub spread: f64,
    pub sizes: Vec<f64>,
    pub n_boot: usize,
    pub bootstrap: String,
    pub method: String,
}

fn curves_of(groups: &[SizeSamples], pick: &[Vec<f64>], o: &CollapseOptions) -> Vec<Curve> {
    groups
        .iter()
        .zip(pick)
        .map(|(g, s)| Curve::from_density(g.size, &log_density(s, o.binning), o.min_count))
        .collect()
}

/// Fit α and λ of the collapse of the log-binned densities of the positive samples of every
/// size; uncertainties are the standard deviations over `n_boot` bootstrap refits, resampling
/// the runs of each size with replacement (or the samples, for a size with a single run).
pub fn fit_collapse(groups: &[SizeSamples], o: &CollapseOptions) -> Option<CollapseFit> {
    if groups.len() < 2 {
        return None;
    }
    let pooled: Vec<Vec<f64>> = groups.iter().map(|g| g.runs.concat()).collect();
    let (alpha, lambda, spread) =
        fit_collapse_curves(&curves_of(groups, &pooled, o), o.lambda_range)?;
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(o.seed);
    let (mut sa, mut sl) = (vec![], vec![]);
    let by_runs = groups.iter().all(|g| g.runs.len() > 1);
    for _ in 0..o.n_boot {
        let pick: Vec<Vec<f64>> = groups
            .iter()
            .zip(&pooled)
            .map(|(g, all)| {
                if g.runs.len() > 1 {
                    (0..g.runs.len())
                        .flat_map(|_| g.runs[rng.random_range(0..g.runs.len())].iter().copied())
                        .collect()
                } else {
                    (0..all.len())
                        .map(|_| all[rng.random_range(0..all.len())])
                        .collect()
                }
            })
            .collect();
        let lr = (
            (lambda - 0.5).max(o.lambda_range.0),
            (lambda + 0.5).min(o.lambda_range.1),
        );
        if let Some((a, l, _)) = fit_collapse_curves(&curves_of(groups, &pick, o), lr) {
            sa.push(a);
            sl.push(l);
        }
    }
    let sd = |v: &[f64]| {
        if v.len() < 2 {
            return f64::NAN;
        }
        let m = v.iter().sum::<f64>() / v.len() as f64;
        (v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (v.len() - 1) as f64).sqrt()
    };
    Some(CollapseFit {
        alpha,
        alpha_err: sd(&sa),
        lambda,
        lambda_err: sd(&sl),
        spread,
        sizes: groups.iter().map(|g| g.size).collect(),
        n_boot: sa.len(),
        bootstrap: if by_runs {
            "runs of each size resampled with replacement".into()
        } else {
            "samples resampled with replacement (runs where a size has several)".into()
        },
        method: format!(
            "log-binned densities ({}/decade, {} bins, bins with < {} samples dropped); on a grid of {} in log10(X/L^λ), log10 p interpolated linearly per curve, spread = mean over points covered by ≥ 2 curves of the variance across curves of log10(p·L^α); α exact (quadratic) for each λ, λ on a 0.01 grid over [{}, {}] then golden-section refined; errors = standard deviation over bootstrap refits",
            o.binning.bins_per_decade,
            if o.binning.discrete {
                "integer"
            } else {
                "continuous"
            },
            o.min_count,
            COLLAPSE_GRID,
            o.lambda_range.0,
            o.lambda_range.1
        ),
    })
}
