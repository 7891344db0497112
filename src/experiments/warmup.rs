//! The automatic warm-up of a half-pile: windows of grains, and a trend test over the
//! trailing windows that declares the pile stationary (`Warmup::Auto`).

use crate::io::run::TrendTest;

/// The stationarity criterion of the automatic warm-up, as stated in `run.json` (and the
/// CLI's help).
pub const AUTO_CRITERION: &str = "windows of w = max(100, 5·L) grains; after each window, over the trailing K = max(10, ⌈4·L²/w⌉) windows (at least 4·L² grains, several of the large relaxation events, whose period grows like L²): stationary when at least 80% of the grains dropped in those K windows left through the rim and the least-squares trend of the window-mean pile mass, times the span of K·w grains, is at most 5% of the mean mass over the span (in either direction); at most 250 windows";

/// Grains per window of the automatic warm-up.
pub fn auto_window(size: usize) -> u64 {
    (5 * size as u64).max(100)
}

/// Windows in the trailing span the automatic warm-up fits a trend over.
pub fn auto_span(size: usize) -> usize {
    let w = auto_window(size);
    let l2 = (size as u64) * (size as u64);
    (4 * l2).div_ceil(w).max(10) as usize
}

/// Most windows of warm-up before the automatic warm-up gives up.
pub const AUTO_MAX_WINDOWS: u64 = 250;
/// Least fraction of the grains dropped over the span that must leave through the rim.
pub const AUTO_OUTFLOW_FRACTION: f64 = 0.8;
/// Largest fitted drift across the span, as a fraction of the span's mean mass.
pub const AUTO_MAX_DRIFT: f64 = 0.05;

impl TrendTest {
    /// One line for messages: drift, outflow balance and their limits.
    pub fn describe(&self) -> String {
        format!(
            "over the last {} windows ({} grains) the mass trend was {:+.1}% of the mean mass {:.0} (limit ±{:.0}%) and {:.0}% of the grains left through the rim (need ≥ {:.0}%)",
            self.windows,
            self.windows as u64 * self.window,
            100.0 * self.relative_drift,
            self.mean_mass,
            100.0 * AUTO_MAX_DRIFT,
            100.0 * self.outflow_fraction,
            100.0 * AUTO_OUTFLOW_FRACTION
        )
    }
}

/// The `--warmup auto` decision over window statistics: `means[i]` is the mean pile mass after
/// each grain of window i, `outflows[i]` the grains that left through the rim during it, each
/// window `window` grains long. Tests the trailing `span` windows; `None` while there are
/// fewer. A pure function, so it can be checked on synthetic series.
pub fn trend_test(means: &[f64], outflows: &[u64], window: u64, span: usize) -> Option<TrendTest> {
    assert_eq!(means.len(), outflows.len());
    if span < 2 || means.len() < span {
        return None;
    }
    let m = &means[means.len() - span..];
    let o = &outflows[outflows.len() - span..];
    let k = span as f64;
    let xbar = (k - 1.0) / 2.0;
    let mean_mass = m.iter().sum::<f64>() / k;
    let (mut sxy, mut sxx) = (0.0, 0.0);
    for (i, y) in m.iter().enumerate() {
        let x = i as f64 - xbar;
        sxy += x * (y - mean_mass);
        sxx += x * x;
    }
    let drift = sxy / sxx * k;
    let relative_drift = drift / mean_mass.max(1.0);
    let outflow_fraction = o.iter().sum::<u64>() as f64 / (k * window as f64);
    Some(TrendTest {
        windows: span,
        window,
        mean_mass,
        drift,
        relative_drift,
        outflow_fraction,
        stationary: outflow_fraction >= AUTO_OUTFLOW_FRACTION
            && relative_drift.abs() <= AUTO_MAX_DRIFT,
    })
}
