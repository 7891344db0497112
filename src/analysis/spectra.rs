//! Power spectra of the pile-mass series, averaged over runs, and their largest peak.

use rustfft::{FftPlanner, num_complex::Complex};
use serde::Serialize;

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
