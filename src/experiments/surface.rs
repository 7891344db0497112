//! The surface of a heap: its profile (the highest rest particle of each column) and the
//! angle of its flank, by least squares or by the Theil–Sen median of pairwise slopes.

use crate::engine::World;

/// Highest rest particle per column in `first..=last`, as physical height above the floor.
pub fn surface_profile(w: &World, first: usize, last: usize) -> Vec<f64> {
    (first..=last)
        .map(|i| {
            let top = (1..w.height).rev().find(|&j| w.state(i, j).rest() > 0);
            match top {
                Some(j) => j as f64 + (i & 1) as f64 / 2.0,
                None => 0.0,
            }
        })
        .collect()
}

/// The (x, height) points of a profile's columns whose height is above `min_height` (column
/// `first_col + k` at x = its index times √3/2); `None` when fewer than three are, too few
/// for a line.
fn column_points(profile: &[f64], first_col: usize, min_height: f64) -> Option<Vec<(f64, f64)>> {
    let pts: Vec<(f64, f64)> = profile
        .iter()
        .enumerate()
        .filter(|(_, h)| **h > min_height)
        .map(|(k, h)| ((first_col + k) as f64 * 3f64.sqrt() / 2.0, *h))
        .collect();
    (pts.len() >= 3).then_some(pts)
}

/// Least-squares slope angle (degrees, positive when the surface falls away from the wall on
/// the left) of a profile over columns whose height is above `min_height`.
pub fn slope_angle(profile: &[f64], first_col: usize, min_height: f64) -> Option<f64> {
    let pts = column_points(profile, first_col, min_height)?;
    let n = pts.len() as f64;
    let mx = pts.iter().map(|p| p.0).sum::<f64>() / n;
    let my = pts.iter().map(|p| p.1).sum::<f64>() / n;
    let sxy: f64 = pts.iter().map(|p| (p.0 - mx) * (p.1 - my)).sum();
    let sxx: f64 = pts.iter().map(|p| (p.0 - mx).powi(2)).sum();
    if sxx == 0.0 {
        return None;
    }
    Some((-sxy / sxx).atan().to_degrees())
}

/// The summit of a profile: its highest column (the first, if several are as high).
fn summit(profile: &[f64]) -> Option<usize> {
    profile
        .iter()
        .enumerate()
        .fold(None::<(usize, f64)>, |m, (k, &h)| match m {
            Some((_, mh)) if mh >= h => m,
            _ => Some((k, h)),
        })
        .map(|m| m.0)
}

/// [`slope_angle`] of the flank that falls away from the summit: the profile from its highest
/// column (the first, if several are as high) on. A silo poured next to a wall can make a heap
/// whose summit stands a few columns from the wall, with a short slope rising toward it (the
/// impact digs a crater at the pour point); a line through the whole profile mixes the two
/// flanks and reads the angle low.
pub fn flank_angle(profile: &[f64], first_col: usize, min_height: f64) -> Option<f64> {
    let top = summit(profile)?;
    slope_angle(&profile[top..], first_col + top, min_height)
}

/// [`flank_angle`] with a robust line: the Theil–Sen slope (the median of the slopes between
/// every pair of flank columns above `min_height`) instead of least squares. A silo measured
/// while it is poured has a filling front (a fresh layer spreading up from the far wall, a
/// step in the surface) and grains resting on the flowing layer; least squares reads an exact
/// 30° lattice surface with such a front as 29.4° (docs/CALIBRATION.md), the median
/// reads 30.0°.
pub fn flank_angle_robust(profile: &[f64], min_height: f64) -> Option<f64> {
    let top = summit(profile)?;
    // (Pairwise slopes do not depend on where the columns start.)
    let pts = column_points(&profile[top..], 0, min_height)?;
    let mut slopes = Vec::with_capacity(pts.len() * (pts.len() - 1) / 2);
    for (a, p) in pts.iter().enumerate() {
        for q in &pts[a + 1..] {
            slopes.push(-(q.1 - p.1) / (q.0 - p.0));
        }
    }
    slopes.sort_by(|a, b| a.total_cmp(b));
    let n = slopes.len();
    let median = if n % 2 == 1 {
        slopes[n / 2]
    } else {
        (slopes[n / 2 - 1] + slopes[n / 2]) / 2.0
    };
    Some(median.atan().to_degrees())
}
