//! Statistics of pile runs (the library side of `gmlg analyze`): log-binned densities,
//! power-law exponents, power spectra, finite-size-scaling collapse, stretched exponentials.
//!
//! Every function is pure (the bootstrap takes a seed) and tested on synthetic data with known
//! answers in `tests/analyze.rs`.

// Small fixed-size numeric loops read best with indices.
#![allow(clippy::needless_range_loop)]

use rand::{RngExt, SeedableRng};
use rand_xoshiro::Xoshiro256PlusPlus;
use rustfft::{FftPlanner, num_complex::Complex};
use serde::Serialize;

/// A log-binned probability density of the positive samples of a quantity.
#[derive(Clone, Debug, Serialize)]
pub struct Density {
    /// Geometric bin centres (for integer bins: of the smallest and largest integer in the bin).
    pub x: Vec<f64>,
    /// Lower and upper bin edges (`[lo, hi)`).
    pub lo: Vec<f64>,
    pub hi: Vec<f64>,
    /// count / (n · width); width is `hi − lo` (for integer bins: the number of integers in it).
    pub density: Vec<f64>,
    pub count: Vec<u64>,
    /// Positive samples (the normalisation).
    pub n: usize,
    /// Samples that were zero (skipped) and negative or not finite (skipped).
    pub zeros: usize,
    pub negative: usize,
    pub discrete: bool,
    pub bins_per_decade: f64,
}

/// How a density is binned.
#[derive(Clone, Copy, Debug, Serialize)]
pub struct Binning {
    /// Bins of equal width in log10 x.
    pub bins_per_decade: f64,
    /// Integer data: edges rounded up to integers, empty duplicates merged, width = number of
    /// integers in the bin (exact for integer samples).
    pub discrete: bool,
}

impl Default for Binning {
    fn default() -> Self {
        Binning {
            bins_per_decade: 10.0,
            discrete: true,
        }
    }
}

/// Log-binned density of the positive samples. Only non-empty bins are returned. Edges lie on
/// a fixed grid 10^(k/bins_per_decade) so densities of different runs share bins.
pub fn log_density(samples: &[f64], b: Binning) -> Density {
    let mut pos: Vec<f64> = Vec::with_capacity(samples.len());
    let (mut zeros, mut negative) = (0, 0);
    for &s in samples {
        if s > 0.0 && s.is_finite() {
            pos.push(s);
        } else if s == 0.0 {
            zeros += 1;
        } else {
            negative += 1;
        }
    }
    let mut d = Density {
        x: vec![],
        lo: vec![],
        hi: vec![],
        density: vec![],
        count: vec![],
        n: pos.len(),
        zeros,
        negative,
        discrete: b.discrete,
        bins_per_decade: b.bins_per_decade,
    };
    if pos.is_empty() || b.bins_per_decade.is_nan() || b.bins_per_decade <= 0.0 {
        return d;
    }
    pos.sort_by(|a, b| a.total_cmp(b));
    let (mn, mx) = (pos[0], pos[pos.len() - 1]);
    let bpd = b.bins_per_decade;
    let k0 = (mn.log10() * bpd).floor() as i64 - 1;
    let k1 = (mx.log10() * bpd).ceil() as i64 + 1;
    let mut edges: Vec<f64> = (k0..=k1).map(|k| 10f64.powf(k as f64 / bpd)).collect();
    if b.discrete {
        for e in edges.iter_mut() {
            *e = e.ceil();
        }
        edges.dedup();
    }
    let mut i = 0;
    for w in edges.windows(2) {
        let (lo, hi) = (w[0], w[1]);
        let start = i;
        while i < pos.len() && pos[i] < hi {
            i += 1;
        }
        let c = (i - start) as u64;
        if c == 0 || hi <= lo {
            continue;
        }
        let (width, centre) = if b.discrete {
            (hi - lo, (lo * (hi - 1.0)).sqrt())
        } else {
            (hi - lo, (lo * hi).sqrt())
        };
        d.x.push(centre);
        d.lo.push(lo);
        d.hi.push(hi);
        d.count.push(c);
        d.density.push(c as f64 / (pos.len() as f64 * width));
    }
    d
}

/// A power-law exponent p(x) ∝ x^−exponent over a stated range.
#[derive(Clone, Debug, Serialize)]
pub struct PowerLawFit {
    /// Maximum-likelihood exponent and its standard error (inverse Fisher information).
    pub exponent: f64,
    pub stderr: f64,
    /// Samples inside [xmin, xmax].
    pub n: usize,
    pub xmin: f64,
    pub xmax: f64,
    /// Least-squares cross-check: minus the slope of log10 density vs log10 x over the log-binned
    /// bins whose centre lies in the range, and the slope's standard error.
    pub ls_exponent: f64,
    pub ls_stderr: f64,
    pub ls_bins: usize,
    pub method: String,
}

/// Σ or ∫ over the fit range of (ln x)^k x^−a for k = 0, 1, 2 (the normalisation and its
/// derivatives). Discrete: an exact sum over the first 4000 integers, then the Euler–Maclaurin
/// tail (∫ + half end terms); continuous: the integral. Integrals by Simpson's rule in ln x.
fn moments(a: f64, xmin: f64, xmax: f64, discrete: bool) -> [f64; 3] {
    let mut s = [0.0; 3];
    let f = |x: f64| {
        let l = x.ln();
        let v = (-a * l).exp();
        [v, v * l, v * l * l]
    };
    let integral = |lo: f64, hi: f64| {
        let mut out = [0.0; 3];
        if hi <= lo {
            return out;
        }
        let (u0, u1) = (lo.ln(), hi.ln());
        let n = 4000;
        let h = (u1 - u0) / n as f64;
        for i in 0..=n {
            let u = u0 + h * i as f64;
            let w = if i == 0 || i == n {
                1.0
            } else if i % 2 == 1 {
                4.0
            } else {
                2.0
            };
            let v = f(u.exp());
            for k in 0..3 {
                out[k] += w * v[k] * u.exp();
            }
        }
        out.map(|o| o * h / 3.0)
    };
    if discrete {
        let lo = xmin.ceil();
        let hi = xmax.floor();
        let m = (lo + 4000.0).min(hi + 1.0);
        let mut x = lo;
        while x < m {
            let v = f(x);
            for k in 0..3 {
                s[k] += v[k];
            }
            x += 1.0;
        }
        if m <= hi {
            let t = integral(m, hi);
            let (fm, fh) = (f(m), f(hi));
            for k in 0..3 {
                s[k] += t[k] + 0.5 * (fm[k] + fh[k]);
            }
        }
    } else {
        s = integral(xmin, xmax);
    }
    s
}

/// Maximum-likelihood exponent of a power law truncated to [xmin, xmax] (xmax may be
/// infinite), with a least-squares cross-check on the log-binned density. `discrete`: the
/// samples are integers and p(x) = x^−a / Σ_{x=xmin}^{xmax} x^−a; otherwise a continuous density
/// on [xmin, xmax]. Returns None with fewer than 10 samples in range.
pub fn fit_power_law(samples: &[f64], xmin: f64, xmax: f64, b: Binning) -> Option<PowerLawFit> {
    let discrete = b.discrete;
    let xmax_eff = if xmax.is_finite() { xmax } else { 1e15 };
    let inr: Vec<f64> = samples
        .iter()
        .copied()
        .filter(|&x| x > 0.0 && x >= xmin && x <= xmax_eff)
        .collect();
    if inr.len() < 10 || xmin <= 0.0 {
        return None;
    }
    let n = inr.len() as f64;
    let mean_ln = inr.iter().map(|x| x.ln()).sum::<f64>() / n;
    // The score is mean_ln − <ln x>_a, and <ln x>_a falls with a: bisect.
    let model_mean = |a: f64| {
        let m = moments(a, xmin, xmax_eff, discrete);
        m[1] / m[0]
    };
    let (mut lo, mut hi) = (-3.0, 8.0);
    if model_mean(lo) < mean_ln || model_mean(hi) > mean_ln {
        return None;
    }
    for _ in 0..60 {
        let mid = 0.5 * (lo + hi);
        if model_mean(mid) > mean_ln {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    let a = 0.5 * (lo + hi);
    let m = moments(a, xmin, xmax_eff, discrete);
    let var_ln = m[2] / m[0] - (m[1] / m[0]).powi(2);
    let stderr = 1.0 / (n * var_ln).sqrt();
    let d = log_density(samples, b);
    let (mut xs, mut ys) = (vec![], vec![]);
    for i in 0..d.x.len() {
        if d.x[i] >= xmin && d.x[i] <= xmax_eff {
            xs.push(d.x[i].log10());
            ys.push(d.density[i].log10());
        }
    }
    let (slope, se) = linear_fit(&xs, &ys).map_or((f64::NAN, f64::NAN), |f| (f.1, f.3));
    Some(PowerLawFit {
        exponent: a,
        stderr,
        n: inr.len(),
        xmin,
        xmax,
        ls_exponent: -slope,
        ls_stderr: se,
        ls_bins: xs.len(),
        method: format!(
            "maximum likelihood, {} power law truncated to [xmin, xmax], standard error from the Fisher information; cross-check: least-squares slope of log10 density vs log10 x over the {} log-binned bins ({}/decade) with centres in range",
            if discrete { "discrete" } else { "continuous" },
            xs.len(),
            b.bins_per_decade
        ),
    })
}

/// Unweighted least squares y = a + b x: (a, b, se(a), se(b)).
pub fn linear_fit(x: &[f64], y: &[f64]) -> Option<(f64, f64, f64, f64)> {
    let n = x.len();
    if n < 2 || y.len() != n {
        return None;
    }
    let nf = n as f64;
    let mx = x.iter().sum::<f64>() / nf;
    let my = y.iter().sum::<f64>() / nf;
    let sxx: f64 = x.iter().map(|v| (v - mx).powi(2)).sum();
    if sxx <= 0.0 {
        return None;
    }
    let sxy: f64 = x.iter().zip(y).map(|(a, b)| (a - mx) * (b - my)).sum();
    let b = sxy / sxx;
    let a = my - b * mx;
    let (sa, sb) = if n > 2 {
        let rss: f64 = x.iter().zip(y).map(|(u, v)| (v - a - b * u).powi(2)).sum();
        let s2 = rss / (nf - 2.0);
        ((s2 * (1.0 / nf + mx * mx / sxx)).sqrt(), (s2 / sxx).sqrt())
    } else {
        (f64::NAN, f64::NAN)
    };
    Some((a, b, sa, sb))
}

/// A power spectrum averaged over series of equal length.
#[derive(Clone, Debug, Serialize)]
pub struct Spectrum {
    /// k / n for k = 1 … n/2, in 1/grain when the series has one value per grain.
    pub freq: Vec<f64>,
    /// Mean over the series of |X_k|² / Σ w_i² (mean removed, window w).
    pub power: Vec<f64>,
    pub n_series: usize,
    /// Length used (the shortest series; longer ones are truncated).
    pub length: usize,
    pub hann: bool,
}

/// Power spectrum of each series (mean removed, optional Hann window, rustfft), averaged over
/// the series after truncating them all to the shortest. None if the shortest has < 4 values.
pub fn power_spectrum(series: &[&[f64]], hann: bool) -> Option<Spectrum> {
    let n = series.iter().map(|s| s.len()).min()?;
    if n < 4 {
        return None;
    }
    let w: Vec<f64> = (0..n)
        .map(|i| {
            if hann {
                0.5 - 0.5 * (2.0 * std::f64::consts::PI * i as f64 / n as f64).cos()
            } else {
                1.0
            }
        })
        .collect();
    let wsum: f64 = w.iter().map(|v| v * v).sum();
    let fft = FftPlanner::<f64>::new().plan_fft_forward(n);
    let half = n / 2;
    let mut power = vec![0.0; half];
    for s in series {
        let s = &s[..n];
        let mean = s.iter().sum::<f64>() / n as f64;
        let mut buf: Vec<Complex<f64>> = s
            .iter()
            .zip(&w)
            .map(|(v, w)| Complex::new((v - mean) * w, 0.0))
            .collect();
        fft.process(&mut buf);
        for k in 1..=half {
            power[k - 1] += buf[k].norm_sqr() / wsum;
        }
    }
    let ns = series.len() as f64;
    Some(Spectrum {
        freq: (1..=half).map(|k| k as f64 / n as f64).collect(),
        power: power.into_iter().map(|p| p / ns).collect(),
        n_series: series.len(),
        length: n,
        hann,
    })
}

/// The largest value of a spectrum above its lowest bins.
#[derive(Clone, Debug, Serialize)]
pub struct Peak {
    pub frequency: f64,
    pub power: f64,
    pub index: usize,
    /// Peak power over the median power of the bins searched.
    pub prominence: f64,
    /// Bins skipped at the low-frequency end.
    pub skipped_low_bins: usize,
}

/// The frequency of the largest power among the bins after the lowest `skip_low`.
pub fn spectral_peak(s: &Spectrum, skip_low: usize) -> Option<Peak> {
    if skip_low >= s.power.len() {
        return None;
    }
    let p = &s.power[skip_low..];
    let (i, &v) = p.iter().enumerate().max_by(|a, b| a.1.total_cmp(b.1))?;
    let mut sorted = p.to_vec();
    sorted.sort_by(|a, b| a.total_cmp(b));
    let med = sorted[sorted.len() / 2];
    Some(Peak {
        frequency: s.freq[skip_low + i],
        power: v,
        index: skip_low + i,
        prominence: if med > 0.0 { v / med } else { f64::INFINITY },
        skipped_low_bins: skip_low,
    })
}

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
    let (mut lo, mut hi) = (l0 - 0.01, l0 + 0.01);
    let g = 0.5 * (5f64.sqrt() - 1.0);
    let f = |l: f64| eval(l).map_or(f64::INFINITY, |v| v.1);
    for _ in 0..30 {
        let (m1, m2) = (hi - g * (hi - lo), lo + g * (hi - lo));
        if f(m1) < f(m2) {
            hi = m2;
        } else {
            lo = m1;
        }
    }
    let l = 0.5 * (lo + hi);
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

/// A stretched exponential p(M) = A exp(−c M^γ) fitted to a log-binned density.
#[derive(Clone, Debug, Serialize)]
pub struct StretchedExpFit {
    pub gamma: f64,
    pub gamma_err: f64,
    pub c: f64,
    pub c_err: f64,
    /// ln A of the free fit.
    pub ln_amplitude: f64,
    pub chi2_dof: f64,
    /// γ held at `gamma_fixed`: c and its error, and ln A.
    pub gamma_fixed: f64,
    pub c_fixed: f64,
    pub c_fixed_err: f64,
    pub ln_amplitude_fixed: f64,
    pub chi2_dof_fixed: f64,
    pub bins: usize,
    pub xmin: f64,
    pub xmax: f64,
    pub method: String,
}

/// Weighted least squares ln p = a − c z: (a, c, se(c), χ²/dof).
fn wls_line(z: &[f64], y: &[f64], w: &[f64]) -> Option<(f64, f64, f64, f64)> {
    let sw: f64 = w.iter().sum();
    let mz = z.iter().zip(w).map(|(a, b)| a * b).sum::<f64>() / sw;
    let my = y.iter().zip(w).map(|(a, b)| a * b).sum::<f64>() / sw;
    let szz: f64 = z.iter().zip(w).map(|(a, b)| b * (a - mz).powi(2)).sum();
    if szz <= 0.0 || z.len() < 3 {
        return None;
    }
    let szy: f64 = (0..z.len()).map(|i| w[i] * (z[i] - mz) * (y[i] - my)).sum();
    let slope = szy / szz;
    let a = my - slope * mz;
    let rss: f64 = (0..z.len())
        .map(|i| w[i] * (y[i] - a - slope * z[i]).powi(2))
        .sum();
    let chi = rss / (z.len() - 2) as f64;
    Some((a, -slope, (chi.max(1.0) / szz).sqrt(), chi))
}

/// Fit ln p = ln A − c M^γ to the bins of `d` with centres in [xmin, xmax], weighted by the bin
/// counts (var ln p ≈ 1/count): γ free (grid of 0.005 over [0.02, 3] then golden section; errors
/// from the Gauss–Newton covariance scaled by max(1, χ²/dof)), and γ fixed (linear).
pub fn fit_stretched_exp(
    d: &Density,
    xmin: f64,
    xmax: f64,
    gamma_fixed: f64,
) -> Option<StretchedExpFit> {
    let idx: Vec<usize> = (0..d.x.len())
        .filter(|&i| d.x[i] >= xmin && d.x[i] <= xmax && d.count[i] > 0)
        .collect();
    if idx.len() < 5 {
        return None;
    }
    let m: Vec<f64> = idx.iter().map(|&i| d.x[i]).collect();
    let y: Vec<f64> = idx.iter().map(|&i| d.density[i].ln()).collect();
    let w: Vec<f64> = idx.iter().map(|&i| d.count[i] as f64).collect();
    let at = |g: f64| {
        let z: Vec<f64> = m.iter().map(|v| v.powf(g)).collect();
        wls_line(&z, &y, &w)
    };
    let fixed = at(gamma_fixed)?;
    let cost = |g: f64| at(g).map_or(f64::INFINITY, |f| f.3);
    let mut g0 = 0.02;
    let mut best = f64::INFINITY;
    let mut g = 0.02;
    while g <= 3.0 {
        let c = cost(g);
        if c < best {
            best = c;
            g0 = g;
        }
        g += 0.005;
    }
    let (mut lo, mut hi) = ((g0 - 0.005).max(0.01), g0 + 0.005);
    let gr = 0.5 * (5f64.sqrt() - 1.0);
    for _ in 0..40 {
        let (m1, m2) = (hi - gr * (hi - lo), lo + gr * (hi - lo));
        if cost(m1) < cost(m2) {
            hi = m2;
        } else {
            lo = m1;
        }
    }
    let gamma = 0.5 * (lo + hi);
    let (a, c, _, chi) = at(gamma)?;
    // Gauss–Newton covariance of (a, c, γ): J rows [1, −z, −c z ln m].
    let mut jtj = [[0.0f64; 3]; 3];
    for i in 0..m.len() {
        let z = m[i].powf(gamma);
        let j = [1.0, -z, -c * z * m[i].ln()];
        for r in 0..3 {
            for s in 0..3 {
                jtj[r][s] += w[i] * j[r] * j[s];
            }
        }
    }
    let inv = invert3(jtj);
    let scale = if m.len() > 3 {
        let rss: f64 = (0..m.len())
            .map(|i| w[i] * (y[i] - a + c * m[i].powf(gamma)).powi(2))
            .sum();
        (rss / (m.len() - 3) as f64).max(1.0)
    } else {
        1.0
    };
    let (c_err, gamma_err) = match inv {
        Some(v) => ((v[1][1] * scale).sqrt(), (v[2][2] * scale).sqrt()),
        None => (f64::NAN, f64::NAN),
    };
    Some(StretchedExpFit {
        gamma,
        gamma_err,
        c,
        c_err,
        ln_amplitude: a,
        chi2_dof: chi,
        gamma_fixed,
        c_fixed: fixed.1,
        c_fixed_err: fixed.2,
        ln_amplitude_fixed: fixed.0,
        chi2_dof_fixed: fixed.3,
        bins: m.len(),
        xmin,
        xmax,
        method: "weighted least squares of ln(density) = ln A − c·M^γ over the log-binned bins with centres in [xmin, xmax], weights = bin counts; γ free: grid 0.005 on [0.02, 3] + golden section, errors from the Gauss–Newton covariance × max(1, χ²/dof); γ fixed: linear fit, error of c × max(1, χ²/dof)".into(),
    })
}

fn invert3(m: [[f64; 3]; 3]) -> Option<[[f64; 3]; 3]> {
    let det = m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1])
        - m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0])
        + m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0]);
    if det.abs() < 1e-300 || !det.is_finite() {
        return None;
    }
    let mut r = [[0.0; 3]; 3];
    for i in 0..3 {
        for j in 0..3 {
            let (a, b) = ((j + 1) % 3, (j + 2) % 3);
            let (c, d) = ((i + 1) % 3, (i + 2) % 3);
            r[i][j] = (m[a][c] * m[b][d] - m[a][d] * m[b][c]) / det;
        }
    }
    Some(r)
}

/// The default power-law fit range of a density: from the upper edge of its highest bin (the
/// start of the falling part) to the 90 % quantile of the positive samples. None if that range
/// spans less than a factor of 4.
pub fn default_power_law_range(samples: &[f64], d: &Density) -> Option<(f64, f64)> {
    let i = (0..d.x.len()).max_by(|&a, &b| d.density[a].total_cmp(&d.density[b]))?;
    let lo = d.hi[i].max(1.0);
    let mut pos: Vec<f64> = samples.iter().copied().filter(|&x| x > 0.0).collect();
    pos.sort_by(|a, b| a.total_cmp(b));
    let hi = pos[((pos.len() as f64 * 0.9) as usize).min(pos.len() - 1)];
    (hi >= 4.0 * lo).then_some((lo, hi))
}

/// The dissipated-energy exponent: [`fit_power_law`] on the positive values only (zeros and
/// negative values are counted and skipped).
pub fn dissipated_exponent(
    dissipated: &[f64],
    range: Option<(f64, f64)>,
    b: Binning,
) -> Option<PowerLawFit> {
    let pos: Vec<f64> = dissipated.iter().copied().filter(|&x| x > 0.0).collect();
    let (lo, hi) = match range {
        Some(r) => r,
        None => default_power_law_range(&pos, &log_density(&pos, b))?,
    };
    fit_power_law(&pos, lo, hi, b)
}
