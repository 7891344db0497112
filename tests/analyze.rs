//! The analysis functions on synthetic data with known answers.

use gmlg::analysis::*;
use rand::{RngExt, SeedableRng};
use rand_xoshiro::Xoshiro256PlusPlus;

fn rng(seed: u64) -> Xoshiro256PlusPlus {
    Xoshiro256PlusPlus::seed_from_u64(seed)
}

fn uniform(r: &mut Xoshiro256PlusPlus) -> f64 {
    // (0, 1]
    1.0 - r.random::<f64>()
}

fn normal(r: &mut Xoshiro256PlusPlus) -> f64 {
    let (u, v) = (uniform(r), r.random::<f64>());
    (-2.0 * u.ln()).sqrt() * (2.0 * std::f64::consts::PI * v).cos()
}

/// Marsaglia–Tsang, shape ≥ 1.
fn gamma(r: &mut Xoshiro256PlusPlus, k: f64) -> f64 {
    let d = k - 1.0 / 3.0;
    let c = 1.0 / (9.0 * d).sqrt();
    loop {
        let x = normal(r);
        let v = (1.0 + c * x).powi(3);
        if v > 0.0 && uniform(r).ln() < 0.5 * x * x + d - d * v + d * v.ln() {
            return d * v;
        }
    }
}

/// Exact samples of p(x) ∝ x^−a on the integers 1..=xmax (inverse CDF on a table).
fn discrete_power_law(r: &mut Xoshiro256PlusPlus, a: f64, xmax: usize, n: usize) -> Vec<f64> {
    let mut cdf = Vec::with_capacity(xmax);
    let mut s = 0.0;
    for x in 1..=xmax {
        s += (x as f64).powf(-a);
        cdf.push(s);
    }
    (0..n)
        .map(|_| {
            let u = r.random::<f64>() * s;
            (cdf.partition_point(|&c| c < u) + 1) as f64
        })
        .collect()
}

#[test]
fn log_density_is_normalised_and_counts_zeros() {
    let mut r = rng(1);
    let mut s = discrete_power_law(&mut r, 1.5, 5000, 20_000);
    s.extend([0.0, 0.0, 0.0, -4.0]);
    for discrete in [true, false] {
        let d = log_density(
            &s,
            Binning {
                bins_per_decade: 8.0,
                discrete,
            },
        );
        assert_eq!((d.n, d.zeros, d.negative), (20_000, 3, 1));
        assert_eq!(d.count.iter().sum::<u64>(), 20_000);
        let integral: f64 = (0..d.x.len())
            .map(|i| d.density[i] * (d.hi[i] - d.lo[i]))
            .sum();
        assert!((integral - 1.0).abs() < 1e-9, "{integral}");
        for i in 0..d.x.len() {
            assert!(d.lo[i] <= d.x[i] && d.x[i] < d.hi[i]);
        }
    }
    // Integer bins: the first bins hold exactly one integer each, density = frequency.
    let d = log_density(&s, Binning::default());
    assert_eq!((d.lo[0], d.hi[0]), (1.0, 2.0));
    let ones = s.iter().filter(|&&x| x == 1.0).count() as f64;
    assert!((d.density[0] - ones / 20_000.0).abs() < 1e-12);
}

#[test]
fn power_law_exponent_recovered_discrete_and_continuous() {
    let mut r = rng(2);
    let b = Binning::default();
    // Discrete, whole range and a truncated sub-range.
    let s = discrete_power_law(&mut r, 1.92, 100_000, 40_000);
    for (lo, hi) in [(1.0, 100_000.0), (5.0, 2000.0)] {
        let f = fit_power_law(&s, lo, hi, b).unwrap();
        eprintln!("discrete [{lo}, {hi}]: {f:?}");
        assert!(
            (f.exponent - 1.92).abs() < 2.5 * f.stderr,
            "{} ± {}",
            f.exponent,
            f.stderr
        );
        assert!((f.exponent - 1.92).abs() < 0.05);
        assert!(f.stderr > 0.0 && f.stderr < 0.05);
        assert!((f.ls_exponent - 1.92).abs() < 0.15, "LS {}", f.ls_exponent);
    }
    // Continuous Pareto above 1, exponent 1.63, fitted with an infinite upper end.
    let c = Binning {
        bins_per_decade: 10.0,
        discrete: false,
    };
    let s: Vec<f64> = (0..30_000)
        .map(|_| uniform(&mut r).powf(-1.0 / 0.63))
        .collect();
    let f = fit_power_law(&s, 1.0, f64::INFINITY, c).unwrap();
    eprintln!("continuous: {f:?}");
    assert!((f.exponent - 1.63).abs() < 2.5 * f.stderr);
    assert!((f.exponent - 1.63).abs() < 0.05);
    assert!((f.ls_exponent - 1.63).abs() < 0.15);
    // The dissipated-energy helper skips zeros and negatives.
    let mut e = s.clone();
    e.extend(std::iter::repeat_n(0.0, 500));
    e.extend(std::iter::repeat_n(-3.0, 500));
    let g = dissipated_exponent(&e, Some((1.0, 1e6)), c).unwrap();
    assert!((g.exponent - 1.63).abs() < 0.05, "{g:?}");
}

#[test]
fn spectral_peak_of_noisy_periodic_series() {
    let mut r = rng(3);
    let (n, period) = (8192usize, 400.0);
    let series: Vec<Vec<f64>> = (0..12)
        .map(|k| {
            let phase = r.random::<f64>() * std::f64::consts::TAU;
            let mut red = 0.0;
            (0..n + 37 * k) // unequal lengths: truncated to the shortest
                .map(|t| {
                    red = 0.9 * red + normal(&mut r);
                    1000.0
                        + 1.5 * (2.0 * std::f64::consts::PI * t as f64 / period + phase).sin()
                        + 2.0 * normal(&mut r)
                        + 0.3 * red
                })
                .collect()
        })
        .collect();
    let refs: Vec<&[f64]> = series.iter().map(|s| s.as_slice()).collect();
    for hann in [true, false] {
        let s = power_spectrum(&refs, hann).unwrap();
        assert_eq!((s.length, s.n_series, s.freq.len()), (n, 12, n / 2));
        assert!((s.freq[0] - 1.0 / n as f64).abs() < 1e-15);
        let p = spectral_peak(&s, 3).unwrap();
        eprintln!("hann={hann}: {p:?}");
        assert!(
            (p.frequency - 1.0 / period).abs() <= 1.0 / n as f64,
            "peak at {} not {}",
            p.frequency,
            1.0 / period
        );
        assert!(p.prominence > 10.0);
    }
    // White noise alone: no prominent peak.
    let white: Vec<Vec<f64>> = (0..12)
        .map(|_| (0..n).map(|_| normal(&mut r)).collect())
        .collect();
    let refs: Vec<&[f64]> = white.iter().map(|s| s.as_slice()).collect();
    let p = spectral_peak(&power_spectrum(&refs, true).unwrap(), 3).unwrap();
    assert!(p.prominence < 4.0, "{p:?}");
}

#[test]
fn stretched_exponential_recovered() {
    // p(M) ∝ exp(−c M^γ): t = c M^γ is Gamma(1/γ)-distributed.
    let mut r = rng(4);
    let (c, g) = (2.0, 0.34);
    let s: Vec<f64> = (0..200_000)
        .map(|_| (gamma(&mut r, 1.0 / g) / c).powf(1.0 / g))
        .collect();
    let d = log_density(
        &s,
        Binning {
            bins_per_decade: 20.0,
            discrete: false,
        },
    );
    let f = fit_stretched_exp(&d, 1e-3, 1e9, 0.34).unwrap();
    eprintln!("{f:?}");
    assert!((f.gamma - g).abs() < 0.03 && (f.gamma - g).abs() < 4.0 * f.gamma_err.max(0.003));
    assert!((f.c - c).abs() < 0.25, "c {} ± {}", f.c, f.c_err);
    assert!(
        (f.c_fixed - c).abs() < 0.1,
        "c(γ fixed) {} ± {}",
        f.c_fixed,
        f.c_fixed_err
    );
    assert!((f.c_fixed - c).abs() < 4.0 * f.c_fixed_err.max(0.01));
    assert!(f.gamma_err > 0.0 && f.c_err > 0.0 && f.c_fixed_err > 0.0);
}

#[test]
fn collapse_of_noisy_densities_recovered() {
    // p(X, L) = L^−α f(X / L^λ), f(u) = u^−1.5 e^−u, with 5 % noise, α = 1.2, λ = 0.8.
    let mut r = rng(5);
    let (alpha, lambda) = (1.2, 0.8);
    let curves: Vec<Curve> = [20.0f64, 40.0, 80.0, 160.0]
        .iter()
        .map(|&l| {
            let x: Vec<f64> = (0..40)
                .map(|k| 10f64.powf(k as f64 / 10.0))
                .filter(|&x| x < 8.0 * l.powf(lambda))
                .collect();
            let p = x
                .iter()
                .map(|&x| {
                    let u = x / l.powf(lambda);
                    l.powf(-alpha) * u.powf(-1.5) * (-u).exp() * (1.0 + 0.05 * normal(&mut r))
                })
                .collect();
            Curve { size: l, x, p }
        })
        .collect();
    let (a, l, spread) = fit_collapse_curves(&curves, (0.05, 3.0)).unwrap();
    eprintln!("alpha {a} lambda {l} spread {spread}");
    assert!((a - alpha).abs() < 0.05 && (l - lambda).abs() < 0.03);
}

#[test]
fn collapse_of_sampled_fss_data_recovered_with_bootstrap_errors() {
    // X from p ∝ X^−2 exp(−X / (5 L^0.8)) for X ≥ 1: p(X, L) ≈ L^−1.6 f(X / L^0.8).
    let mut r = rng(6);
    let groups: Vec<SizeSamples> = [20.0f64, 40.0, 80.0, 160.0]
        .iter()
        .map(|&l| {
            let xc = 5.0 * l.powf(0.8);
            let runs = (0..4)
                .map(|_| {
                    let mut v = Vec::with_capacity(25_000);
                    while v.len() < 25_000 {
                        let x = 1.0 / uniform(&mut r);
                        if uniform(&mut r) < (-x / xc).exp() {
                            v.push(x);
                        }
                    }
                    v
                })
                .collect();
            SizeSamples { size: l, runs }
        })
        .collect();
    let o = CollapseOptions {
        binning: Binning {
            bins_per_decade: 10.0,
            discrete: false,
        },
        n_boot: 30,
        ..Default::default()
    };
    let t = std::time::Instant::now();
    let f = fit_collapse(&groups, &o).unwrap();
    eprintln!("{f:?} in {:?}", t.elapsed());
    assert!(
        (f.alpha - 1.6).abs() < 0.1,
        "alpha {} ± {}",
        f.alpha,
        f.alpha_err
    );
    assert!(
        (f.lambda - 0.8).abs() < 0.05,
        "lambda {} ± {}",
        f.lambda,
        f.lambda_err
    );
    assert!(f.alpha_err > 0.0 && f.alpha_err < 0.2 && f.lambda_err > 0.0 && f.lambda_err < 0.1);
    assert!((f.alpha - 1.6).abs() < 4.0 * f.alpha_err + 0.03);
    assert!(f.bootstrap.contains("runs"));
    assert_eq!(f.n_boot, 30);
}

fn integer_bins() -> Binning {
    Binning {
        bins_per_decade: 10.0,
        discrete: true,
    }
}

#[test]
fn a_true_power_law_holds_in_all_three_windows() {
    let mut r = rng(11);
    let s = discrete_power_law(&mut r, 1.9, 100_000, 60_000);
    let w = windowed_power_law(&s, 10.0, 1000.0, integer_bins());
    assert!(w.holds, "{}: {}", w.text(), w.why);
    assert_eq!(w.windows.len(), 3);
    for win in &w.windows {
        let f = win.fit.as_ref().unwrap();
        assert!((f.exponent - 1.9).abs() < 4.0 * f.stderr, "{}", w.text());
        assert!(win.decades >= MIN_DECADES);
    }
    // The shifted windows are the range moved half a decade down and up.
    assert!((w.windows[1].xmin - 10.0 / 10f64.sqrt()).abs() < 1e-9);
    assert!((w.windows[2].xmax - 1000.0 * 10f64.sqrt()).abs() < 1e-6);
}

#[test]
fn a_curved_density_fails_the_windows_though_one_window_fits_it() {
    // Geometric (exponential) sizes of mean 60: on any one window the ML "exponent" is a
    // number with a small error, but it steepens as the window moves up.
    let mut r = rng(12);
    let s: Vec<f64> = (0..60_000)
        .map(|_| (1.0 + (-60.0 * uniform(&mut r).ln()).floor()).max(1.0))
        .collect();
    let w = windowed_power_law(&s, 3.0, 60.0, integer_bins());
    assert!(w.range_fit().is_some());
    assert!(!w.holds, "{}", w.text());
    assert!(w.why.contains("differ by"), "{}", w.why);
}

#[test]
fn a_window_under_one_decade_never_counts() {
    let mut r = rng(13);
    let s = discrete_power_law(&mut r, 1.6, 100_000, 40_000);
    let w = windowed_power_law(&s, 10.0, 44.0, integer_bins());
    assert!(w.range_fit().is_some(), "the fit itself is fine");
    assert!(!w.holds);
    assert!(w.why.contains("decades (< 1)"), "{}", w.why);
    // Windows are clipped to the data: samples that stop at 300 cannot support [316, 31 623].
    let s: Vec<f64> = s.into_iter().filter(|&x| x <= 300.0).collect();
    let w = windowed_power_law(&s, 100.0, 10_000.0, integer_bins());
    assert!(!w.holds);
    assert!(w.windows.iter().all(|win| win.xmax <= 300.0));
}

fn pile_run(size: usize, outflow: &[f64], peak: &[f64], mass: f64) -> inputs::PileRun {
    inputs::PileRun {
        size,
        p_mu: 0.5,
        mass: vec![mass; outflow.len()],
        lifetime: (0..outflow.len()).map(|k| 10.0 + k as f64).collect(),
        outflow: outflow.to_vec(),
        dissipated: vec![0.0; outflow.len()],
        peak_movers: peak.to_vec(),
    }
}

#[test]
fn the_avalanche_picture_counts_spills_big_events_singles_and_holes() {
    // Two runs of 10 grains, mean pile mass 100 (big: M >= 5).
    let a = pile_run(
        24,
        &[0.0, 0.0, 1.0, 0.0, 2.0, 0.0, 0.0, 40.0, 0.0, 0.0],
        &[1.0, 1.0, 3.0, 2.0, 4.0, 1.0, 1.0, 60.0, 1.0, 5.0],
        100.0,
    );
    let b = pile_run(
        24,
        &[0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
        &[1.0, 2.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0],
        100.0,
    );
    let g = inputs::Group {
        size: 24,
        p_mu: 0.5,
        runs: vec![&a, &b],
    };
    let p = picture::picture(&g);
    assert_eq!((p.grains, p.spilling), (20, 4));
    assert!((p.p_spill - 0.2).abs() < 1e-12);
    // Per-run shares 0.3 and 0.1: sd = 0.1414.
    assert!((p.p_spill_sd.unwrap() - 0.02f64.sqrt()).abs() < 1e-12);
    // Outflow 44, of which 40 in the one big event.
    assert!((p.big_share.unwrap() - 40.0 / 44.0).abs() < 1e-12);
    // Singles: M = 0 and at most one mover: 5 in a, 9 in b.
    assert!((p.single_share - 14.0 / 20.0).abs() < 1e-12);
    assert_eq!(p.max_spill, Some(40.0));
    // Spills 1, 1, 2, 40: bins of width 1/5 decade from 1 up to the bin of 40; the bins
    // [1.58, 2.51) (holds 2) and [1, 1.58) are filled, every bin holding an integer between
    // 3 and 25 is a hole.
    assert!(!p.holes.is_empty());
    assert!(p.holes.iter().all(|&(lo, hi)| lo >= 2.5 && hi <= 40.0));
    assert!(p.holes.iter().any(|&(lo, hi)| lo <= 10.0 && 10.0 < hi));
    assert_eq!(
        p.spill_lifetime_median,
        Some(quantile(&[12.0, 14.0, 17.0, 11.0], 0.5))
    );
    // p(T)'s parts: the 14 singles, the 2 events with several movers and no outflow (a's
    // grains 3 and 9), the 4 spills, each with its own lifetime.
    let [lone, several, spilling] = picture::lifetime_parts(&g);
    assert_eq!((lone.len(), several.len(), spilling.len()), (14, 2, 4));
    assert_eq!(several, vec![13.0, 19.0]);
    assert_eq!(spilling, vec![12.0, 14.0, 17.0, 11.0]);
}

#[test]
fn spill_decay_recovers_a_power_of_l() {
    let pic = |size: usize| {
        let pm = 0.4 * (size as f64 / 20.0).powf(-1.3);
        picture::Picture {
            size,
            p_mu: 0.5,
            runs: 1,
            grains: 1,
            spilling: 1,
            p_spill: pm,
            p_spill_sd: None,
            big_share: None,
            single_share: 0.0,
            q99_spill: None,
            max_spill: None,
            holes: vec![],
            spill_lifetime_median: None,
        }
    };
    let d = picture::spill_decay(&[pic(20), pic(40), pic(80)]);
    assert_eq!(d.len(), 1);
    assert!((d[0].end_to_end - 1.3).abs() < 1e-9);
    assert!((d[0].least_squares - 1.3).abs() < 1e-9);
    assert_eq!(d[0].sizes, vec![20, 40, 80]);
}
