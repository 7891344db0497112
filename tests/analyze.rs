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
