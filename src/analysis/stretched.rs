//! The stretched exponential exp(−c M^γ) fitted to a log-binned density (γ free, and γ
//! fixed).

use super::golden_min;
use super::stats::Density;
use serde::Serialize;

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
    let gamma = golden_min(cost, (g0 - 0.005).max(0.01), g0 + 0.005, 40);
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

#[allow(clippy::needless_range_loop)] // the cofactor formula reads as matrix algebra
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
