//! Log-binned densities and power laws: the density of a quantity's positive samples on a
//! fixed logarithmic grid, and power-law exponents by maximum likelihood (discrete,
//! truncated) with a least-squares cross-check.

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

/// The mean of `v` (0 when empty).
pub fn mean(v: &[f64]) -> f64 {
    v.iter().sum::<f64>() / v.len().max(1) as f64
}

/// The `q` quantile of `v`: the sorted value at index ⌊n·q⌋ (NaN when empty).
pub fn quantile(v: &[f64], q: f64) -> f64 {
    let mut s: Vec<f64> = v.to_vec();
    s.sort_by(|a, b| a.total_cmp(b));
    s.get(((s.len() as f64 * q) as usize).min(s.len().saturating_sub(1)))
        .copied()
        .unwrap_or(f64::NAN)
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

/// The least span of a power-law fit that counts, in decades.
pub const MIN_DECADES: f64 = 1.0;
/// How far the two other windows are shifted from the fit range, in decades.
pub const SHIFT_DECADES: f64 = 0.5;

/// One window of a [`WindowedFit`].
#[derive(Clone, Debug, Serialize)]
pub struct Window {
    /// "range" (the fit range), "down" or "up" (shifted by [`SHIFT_DECADES`]).
    pub label: &'static str,
    /// The window after clipping to the positive samples' extent.
    pub xmin: f64,
    pub xmax: f64,
    pub decades: f64,
    pub fit: Option<PowerLawFit>,
}

/// A power law judged so that no window can win it: the fit over the range and over the same
/// range shifted half a decade down and up. It `holds` only when every window spans at least
/// [`MIN_DECADES`] (after clipping to the data) and gives a fit, and every two of the three
/// exponents agree within two combined standard errors.
#[derive(Clone, Debug, Serialize)]
pub struct WindowedFit {
    pub windows: Vec<Window>,
    pub holds: bool,
    /// Why it does not hold (empty when it does).
    pub why: String,
}

impl WindowedFit {
    /// The fit over the range itself.
    pub fn range_fit(&self) -> Option<&PowerLawFit> {
        self.windows[0].fit.as_ref()
    }

    /// The three exponents as text: `1.52 ± 0.03 on [4, 40]; …`.
    pub fn text(&self) -> String {
        self.windows
            .iter()
            .map(|w| match &w.fit {
                Some(f) => format!(
                    "{} {:.2} ± {:.2} on [{:.0}, {:.0}]",
                    w.label, f.exponent, f.stderr, w.xmin, w.xmax
                ),
                None => format!("{} — on [{:.0}, {:.0}]", w.label, w.xmin, w.xmax),
            })
            .collect::<Vec<_>>()
            .join("; ")
    }
}

/// [`fit_power_law`] over [lo, hi] and over the windows shifted by [`SHIFT_DECADES`] either
/// side, judged by the rule of [`WindowedFit`].
pub fn windowed_power_law(samples: &[f64], lo: f64, hi: f64, b: Binning) -> WindowedFit {
    let (mn, mx) = samples
        .iter()
        .filter(|&&x| x > 0.0 && x.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, c), &x| {
            (a.min(x), c.max(x))
        });
    let k = 10f64.powf(SHIFT_DECADES);
    let windows: Vec<Window> = [("range", 1.0), ("down", 1.0 / k), ("up", k)]
        .into_iter()
        .map(|(label, f)| {
            let (a, z) = ((lo * f).max(mn), (hi * f).min(mx));
            let decades = if z > a { (z / a).log10() } else { 0.0 };
            Window {
                label,
                xmin: a,
                xmax: z,
                decades,
                fit: (decades > 0.0)
                    .then(|| fit_power_law(samples, a, z, b))
                    .flatten(),
            }
        })
        .collect();
    let mut why = vec![];
    for w in &windows {
        if w.decades + 1e-9 < MIN_DECADES {
            why.push(format!(
                "the {} window spans {:.2} decades (< {MIN_DECADES})",
                w.label, w.decades
            ));
        } else if w.fit.is_none() {
            why.push(format!("no fit on the {} window", w.label));
        }
    }
    if why.is_empty() {
        let f: Vec<&PowerLawFit> = windows.iter().filter_map(|w| w.fit.as_ref()).collect();
        for i in 0..f.len() {
            for j in i + 1..f.len() {
                let d = (f[i].exponent - f[j].exponent).abs();
                let se = (f[i].stderr.powi(2) + f[j].stderr.powi(2)).sqrt();
                if d > 2.0 * se {
                    why.push(format!(
                        "the {} and {} windows differ by {d:.2} (> 2 × {se:.2})",
                        windows[i].label, windows[j].label
                    ));
                }
            }
        }
    }
    WindowedFit {
        windows,
        holds: why.is_empty(),
        why: why.join("; "),
    }
}
