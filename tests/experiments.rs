//! The half-pile driver and the silo: exact accounting, determinism, resume, geometry.

mod common;
use gmlg::experiments::driver::{RunOptions, run_pile};
use gmlg::experiments::pile::{Pile, PileConfig};
use gmlg::io::run::Warmup;

use gmlg::{Params, Rules};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

fn rules(p_mu: f64) -> Rules {
    Rules::builtin(Params {
        p_k: 0.5,
        p_mu,
        p_g: 0.1,
    })
    .unwrap()
}

#[test]
fn mass_and_energy_balance_exactly_for_every_grain() {
    let r = rules(0.34);
    let mut p = Pile::new(PileConfig::new(12, 3)).unwrap();
    let mut u_total_in = p.world.mass_potential().1;
    let mut diss_sum = 0i64;
    let mut out_pot0 = p.world.outflow_potential;
    let mut saw_outflow = false;
    for _ in 0..400 {
        let (m0, _, _) = p.world.activity();
        let u0 = p.world.mass_potential().1;
        let top = p.surface_row(gmlg::experiments::pile::DROP_COLUMN);
        let level = p.world.level(
            gmlg::experiments::pile::DROP_COLUMN,
            top + p.cfg.drop_height,
        );
        let rec = p.drop_grain(&r).unwrap();
        let (m1, _, _) = p.world.activity();
        assert_eq!(m1, rec.mass);
        assert_eq!(rec.mass, m0 + 1 - rec.outflow, "grain {}", rec.grain);
        let u_out = p.world.outflow_potential - out_pot0;
        out_pot0 = p.world.outflow_potential;
        assert_eq!(
            rec.dissipated,
            (u0 + level) as i64 - rec.potential as i64 - u_out as i64
        );
        assert_eq!(rec.potential, p.world.mass_potential().1);
        u_total_in += level;
        diss_sum += rec.dissipated;
        saw_outflow |= rec.outflow > 0;
        assert!(!rec.capped);
    }
    assert!(
        saw_outflow,
        "400 grains on L=12 and nothing left through the rim"
    );
    // Telescoping: everything put in = what is there + what left + what was dissipated.
    assert_eq!(
        u_total_in as i64,
        p.world.mass_potential().1 as i64 + p.world.outflow_potential as i64 + diss_sum
    );
}

fn run(dir: &std::path::Path, threads: usize, stop_after: Option<u64>, resume: bool) -> String {
    let r = rules(0.34);
    let opts = RunOptions {
        cfg: PileConfig::new(10, 9),
        grains: 150,
        warmup: Warmup::Grains(40),
        out: dir.to_path_buf(),
        checkpoint_every: Duration::from_secs(3600),
        rules_dir: None,
        threads,
    };
    let (s, csv) = common::run_pile_stopping(&opts, &r, threads, stop_after, resume);
    assert_eq!(s.interrupted, stop_after.is_some());
    csv
}

#[test]
fn same_seed_same_grains_csv_on_1_and_2_threads_and_after_resume() {
    let base = std::env::temp_dir().join(format!("gmlg-exp-{}", std::process::id()));
    let a = run(&base.join("a"), 1, None, false);
    let b = run(&base.join("b"), 2, None, false);
    assert_eq!(a.lines().count(), 151);
    assert_eq!(a, b);
    // Interrupt after 60 measured grains, then resume.
    let part = run(&base.join("c"), 1, Some(60), false);
    assert_eq!(part.lines().count(), 61);
    assert!(base.join("c/checkpoint.json").exists());
    let c = run(&base.join("c"), 2, None, true);
    assert_eq!(a, c);
    assert!(!base.join("c/checkpoint.json").exists());
    let json: serde_json::Value =
        serde_json::from_slice(&std::fs::read(base.join("a/run.json")).unwrap()).unwrap();
    assert_eq!(json["grains_measured"], 150);
    assert_eq!(json["warmup_grains"], 40);
    assert!(base.join("a/pile.png").exists());
    let _ = std::fs::remove_dir_all(base);
}

#[test]
fn lifetime_from_contact_leaves_out_only_the_free_fall() {
    // The grain is injected drop_height rows above the surface of its column and falls
    // straight down; the pile is untouched until it arrives, so the free flight lasts at
    // least drop_height - 1 updates (the surface node's upper half-bond), longer when the
    // surface turns it aside without disturbing the pile (it rolls off a perch or is sent
    // back up from a pocket).
    let r = rules(0.5);
    let mut p = Pile::new(PileConfig::new(12, 9)).unwrap();
    let d = p.cfg.drop_height as u64;
    let mut flights = std::collections::BTreeSet::new();
    let mut rests_before_the_end = 0;
    for _ in 0..300 {
        let before = p.world.clone();
        let rec = p.drop_grain(&r).unwrap();
        assert!(!rec.capped);
        assert!(rec.lifetime_contact >= 1, "grain {}", rec.grain);
        let flight = rec.lifetime - rec.lifetime_contact;
        assert!(
            flight >= d - 1,
            "grain {}: free flight of {flight} updates",
            rec.grain
        );
        flights.insert(flight);
        // Motion ends after the last update with a mover: not before the grain lands, never
        // after the avalanche (fluidized flags may outlast the motion).
        assert!(
            rec.lifetime_motion <= rec.lifetime
                && rec.lifetime_motion > flight.min(rec.lifetime - 1),
            "grain {}: motion {} of lifetime {} (flight {flight})",
            rec.grain,
            rec.lifetime_motion,
            rec.lifetime
        );
        if rec.lifetime_motion < rec.lifetime {
            rests_before_the_end += 1;
        }
        // Re-run the flight: the rest particles are those before the injection throughout.
        let mut w = before;
        let top = (1..w.height)
            .rev()
            .find(|&j| w.state(gmlg::experiments::pile::DROP_COLUMN, j).mass() > 0)
            .unwrap_or(0);
        w.set_state(
            gmlg::experiments::pile::DROP_COLUMN,
            top + p.cfg.drop_height,
            gmlg::ruleset::lattice::NodeState::new(1 << 3, 0),
        );
        let rest0: Vec<u32> = (0..w.node.len())
            .map(|k| (w.node[k] & 0x40).count_ones() + (w.hb[k] & 0x3f).count_ones())
            .collect();
        let mut stepper = p.stepper.clone();
        for u in 0..flight {
            let st = stepper.step(&mut w, &r, p.cfg.seed);
            assert!(gmlg::experiments::pile::free_flight(&st), "update {u}");
            let rest: Vec<u32> = (0..w.node.len())
                .map(|k| (w.node[k] & 0x40).count_ones() + (w.hb[k] & 0x3f).count_ones())
                .collect();
            assert_eq!(
                rest, rest0,
                "grain {}: the pile changed in flight",
                rec.grain
            );
        }
    }
    assert!(!flights.is_empty());
    assert!(
        rests_before_the_end > 0,
        "no avalanche outlasted its motion: lifetime_motion adds nothing to lifetime"
    );
}

#[test]
fn a_pile_grows_to_a_surface_slope_of_at_least_30_degrees() {
    let r = rules(0.5);
    let mut p = Pile::new(PileConfig::new(16, 5)).unwrap();
    for _ in 0..600 {
        p.drop_grain(&r).unwrap();
    }
    let prof = p.profile();
    let a = gmlg::experiments::surface::slope_angle(&prof, 1, 0.6).expect("a slope");
    assert!(a >= 30.0, "slope {a:.1}° with profile {prof:?}");
}

#[test]
fn the_robust_flank_angle_reads_a_lattice_line_behind_a_filling_front() {
    use gmlg::experiments::surface::{flank_angle, flank_angle_robust};
    // A 30° flank (half a row per column) whose lower third is covered by a fresh layer one
    // row thick, ending in a step (the front of steady filling), and a grain resting on the
    // surface near the summit: least squares reads it low, the median of pairwise slopes on
    // the line.
    let mut prof: Vec<f64> = (0..36).map(|k| 40.0 - 0.5 * k as f64).collect();
    for h in &mut prof[24..] {
        *h += 1.0;
    }
    prof[3] += 1.0;
    let ls = flank_angle(&prof, 3, 1.0).unwrap();
    let ts = flank_angle_robust(&prof, 1.0).unwrap();
    assert!((ts - 30.0).abs() < 1e-9, "Theil–Sen {ts}");
    assert!(ls < 29.5, "least squares reads low: {ls}");
    // A clean line: both read it; a summit a few columns in: the flank below it.
    let plain: Vec<f64> = (0..20).map(|k| 20.0 - 0.5 * k as f64).collect();
    assert!((flank_angle_robust(&plain, 1.0).unwrap() - 30.0).abs() < 1e-9);
    let mut crater = plain.clone();
    crater[..3].copy_from_slice(&[15.0, 17.0, 19.5]);
    crater[3] = 21.0;
    let c = flank_angle_robust(&crater, 1.0).unwrap();
    assert!((c - 30.0).abs() < 1.0, "the flank below the summit: {c}");
    // Too few columns: none.
    assert_eq!(flank_angle_robust(&[3.0, 2.0], 1.0), None);
}

#[test]
fn the_flank_angle_reads_the_slope_below_the_summit() {
    use gmlg::experiments::surface::{flank_angle, slope_angle};
    // A 30° flank (half a row per column, heights in rows; columns √3/2 apart) from column 4
    // on, behind a crater that rises toward the summit at column 4.
    let mut prof: Vec<f64> = (0..20).map(|k| 20.0 - 0.5 * k as f64).collect();
    prof[..4].copy_from_slice(&[14.0, 16.0, 17.0, 17.5]);
    let whole = slope_angle(&prof, 3, 1.0).unwrap();
    let flank = flank_angle(&prof, 3, 1.0).unwrap();
    assert!((flank - 30.0).abs() < 1e-9, "flank {flank}");
    assert!(
        whole < flank - 1.0,
        "the whole-profile line reads low: {whole}"
    );
    // A summit at the wall: both read the same.
    let plain: Vec<f64> = (0..20).map(|k| 20.0 - 0.5 * k as f64).collect();
    assert_eq!(flank_angle(&plain, 3, 1.0), slope_angle(&plain, 3, 1.0));
    // A plateau: the first of the highest columns starts the flank.
    let mut flat = plain.clone();
    flat[1] = 20.0;
    assert_eq!(flank_angle(&flat, 3, 1.0), slope_angle(&flat, 3, 1.0));
    // A summit too near the far end leaves too few columns for a line.
    let mut late = plain.clone();
    late[18] = 30.0;
    assert_eq!(flank_angle(&late, 3, 1.0), None);
    assert_eq!(flank_angle(&[], 3, 1.0), None);
}

#[test]
fn the_cap_is_flagged_not_dropped() {
    let r = rules(0.5);
    let mut cfg = PileConfig::new(8, 1);
    cfg.max_updates_per_grain = 1;
    let mut p = Pile::new(cfg).unwrap();
    let rec = p.drop_grain(&r).unwrap();
    assert!(rec.capped);
    assert_eq!(rec.lifetime, 1);
    assert_eq!(p.capped, 1);
}

#[test]
fn bad_configurations_are_refused_before_work() {
    assert!(Pile::new(PileConfig::new(2, 1)).is_err());
    assert!(
        PileConfig::new(1_000_000, 1)
            .validate()
            .unwrap_err()
            .to_string()
            .contains("GiB")
    );
    let dir = std::env::temp_dir().join(format!("gmlg-file-{}", std::process::id()));
    std::fs::write(&dir, b"x").unwrap();
    assert!(
        gmlg::io::prepare_out_dir(&dir, true, &gmlg::experiments::driver::OUTPUTS)
            .unwrap_err()
            .to_string()
            .contains("is a file")
    );
    std::fs::remove_file(&dir).unwrap();
    let d2 = std::env::temp_dir().join(format!("gmlg-exists-{}", std::process::id()));
    std::fs::create_dir_all(&d2).unwrap();
    // The library says what is wrong; the CLI adds the flags (`--force`, `--resume`).
    let e = gmlg::io::prepare_out_dir(&d2, false, &gmlg::experiments::driver::OUTPUTS).unwrap_err();
    assert!(matches!(
        e.kind(),
        gmlg::ErrorKind::OutputDir {
            problem: gmlg::error::OutputProblem::Exists,
            ..
        }
    ));
    assert!(!e.to_string().contains("--"), "{e}");
    std::fs::remove_dir_all(&d2).unwrap();
}

#[test]
fn silo_angle_rises_from_low_to_high_friction() {
    // A small, robust version: the mean slope over the run at p_mu = 0.9 exceeds p_mu = 0.1.
    let mean_angle = |p_mu: f64| {
        let cfg = gmlg::experiments::silo::SiloConfig::new(20, 500, 2);
        let (_, s) = gmlg::experiments::silo::run_silo(&cfg, &rules(p_mu), &|_| {}).unwrap();
        assert!(s.len() > 10);
        s.iter().map(|x| x.angle).sum::<f64>() / s.len() as f64
    };
    let (lo, hi) = (mean_angle(0.1), mean_angle(0.9));
    assert!(
        hi > lo,
        "silo slope at p_mu 0.9 ({hi:.1}°) not above p_mu 0.1 ({lo:.1}°)"
    );
}

#[test]
fn active_region_updating_is_bit_identical_to_full_updates() {
    let r = rules(0.34);
    let run = |active: bool| {
        let mut p = Pile::new(PileConfig::new(20, 4)).unwrap();
        p.set_active_region(active);
        let mut rows = Vec::new();
        for _ in 0..300 {
            rows.push(p.drop_grain(&r).unwrap());
        }
        (rows, p.world.state_hash(), p.world.update)
    };
    let (a, ha, ua) = run(true);
    let (b, hb, ub) = run(false);
    assert_eq!(ua, ub);
    assert_eq!(ha, hb);
    assert_eq!(a, b);
    // The silo too, under steady pouring.
    let cfg = gmlg::experiments::silo::SiloConfig::new(16, 150, 3);
    let (w1, s1) = gmlg::experiments::silo::run_silo(&cfg, &r, &|_| {}).unwrap();
    let full = gmlg::experiments::silo::SiloConfig {
        full_updates: true,
        ..cfg
    };
    let (w2, s2) = gmlg::experiments::silo::run_silo(&full, &r, &|_| {}).unwrap();
    assert!(!s1.is_empty());
    assert_eq!(w1.state_hash(), w2.state_hash());
    assert_eq!(format!("{s1:?}"), format!("{s2:?}"));
}

/// Feed a synthetic per-grain (mass, outflow) series to the `--warmup auto` criterion of a pile
/// of `size` columns; the grain at which it declared the pile stationary, or the error.
fn auto_warmup(
    size: usize,
    series: impl Iterator<Item = (u64, u64)>,
) -> Result<Option<u64>, String> {
    let mut st = gmlg::experiments::driver::DriverState::default();
    for (g, (m, o)) in series.enumerate() {
        if st.auto_grain(size, m, o).map_err(|e| e.to_string())? {
            return Ok(Some(g as u64 + 1));
        }
    }
    Ok(None)
}

/// A pile filling at `rate` grains per grain dropped (the rest leaving through the rim), with a
/// large avalanche of `drop` grains every `every` grains.
fn rising(start: f64, rate: f64, drop: u64, every: u64) -> impl Iterator<Item = (u64, u64)> {
    let mut mass = start;
    let mut kept = 0.0;
    (1..).map(move |g: u64| {
        // Grains kept so far, as integers: the outflow of this grain is what was not kept.
        let k = (rate * g as f64).floor() - kept;
        kept += k;
        let mut out = 1 - k as u64;
        mass += k;
        if g.is_multiple_of(every) {
            mass -= drop as f64;
            out += drop;
        }
        (mass as u64, out)
    })
}

#[test]
fn auto_warmup_rejects_a_rising_pile_even_with_big_avalanches() {
    use gmlg::experiments::warmup::{AUTO_MAX_WINDOWS, auto_span, auto_window};
    // L = 24 (w = 120): a pile of ~1800 keeping 0.15 of every grain (85% leave), with an
    // avalanche of 150 grains (8% of the pile) every 2000: it still grows by 0.075 grains per
    // grain. Consecutive windows differ by ~1% of the mass, so the old "two windows within 2%"
    // test passed it at the first balanced window; the trend over the span must not.
    let w = auto_window(24) as usize;
    let s: Vec<(u64, u64)> = rising(1800.0, 0.15, 150, 2000).take(3 * w).collect();
    let mean = |k: usize| {
        s[k * w..(k + 1) * w]
            .iter()
            .map(|x| x.0 as f64)
            .sum::<f64>()
            / w as f64
    };
    assert!((mean(2) - mean(1)).abs() <= 0.02 * mean(2));
    let n = (auto_span(24) + 20) * w;
    assert_eq!(
        auto_warmup(24, rising(1800.0, 0.15, 150, 2000).take(n)),
        Ok(None)
    );
    // L = 48: system-size avalanches of 2000 grains every 2400, refilled at 0.95 per grain:
    // +280 grains per period, a sawtooth on a rising ramp.
    let n = (auto_span(48) + 20) * auto_window(48) as usize;
    assert_eq!(
        auto_warmup(48, rising(4000.0, 0.95, 2000, 2400).take(n)),
        Ok(None)
    );
    // A pile that never settles ends the warm-up with a clear error after the bound.
    let e = auto_warmup(24, rising(1800.0, 0.2, 0, u64::MAX)).unwrap_err();
    assert!(e.contains("no stationary pile after 30000 grains"), "{e}");
    assert!(
        e.contains(&format!("{AUTO_MAX_WINDOWS} windows of 120")),
        "{e}"
    );
    assert!(e.contains("the mass trend was +"), "{e}");
    assert!(e.contains("the criterion: windows of w"), "{e}");
}

#[test]
fn auto_warmup_accepts_a_stationary_sawtooth_of_large_avalanches() {
    use gmlg::experiments::warmup::{auto_span, auto_window};
    // The L = 48, p_g = 0.2 piles: the mass climbs by ~2000 grains (40% of the pile) over
    // ~2400 grains, then one avalanche sheds it. Stationary from the first grain: the
    // criterion must say so within a few windows of its span (the old criterion failed 7 of
    // 70 such runs).
    for (period, amplitude) in [(2400u64, 2000u64), (3000, 2400), (2000, 1500)] {
        let rate = amplitude as f64 / period as f64;
        let g = auto_warmup(48, rising(5000.0, rate, amplitude, period))
            .unwrap()
            .expect("stationary");
        let w = auto_window(48);
        let k = auto_span(48) as u64;
        assert!(g >= k * w, "before a whole span: {g}");
        assert!(
            g <= (k + 12) * w,
            "period {period}: stationary only after {g} grains"
        );
    }
    // And the irregular L = 24 kind: avalanches of 8% every 700 grains.
    let g = auto_warmup(24, rising(1800.0, 150.0 / 700.0, 150, 700))
        .unwrap()
        .expect("stationary");
    assert_eq!(g, auto_span(24) as u64 * auto_window(24));
}

#[test]
fn the_trend_test_on_window_statistics() {
    use gmlg::experiments::warmup::trend_test;
    // Flat and balanced: stationary.
    let t = trend_test(&[100.0; 10], &[100; 10], 100, 10).unwrap();
    assert!(t.stationary && t.drift.abs() < 1e-9 && (t.outflow_fraction - 1.0).abs() < 1e-12);
    // Too few windows: no verdict.
    assert!(trend_test(&[100.0; 9], &[100; 9], 100, 10).is_none());
    // A rise of 1 per window over 10 windows: drift 10 = 10% of ~104.5: not stationary.
    let m: Vec<f64> = (0..10).map(|i| 100.0 + i as f64).collect();
    let t = trend_test(&m, &[100; 10], 100, 10).unwrap();
    assert!((t.drift - 10.0).abs() < 1e-9 && !t.stationary, "{t:?}");
    // Flat but 79% outflow: not stationary.
    assert!(
        !trend_test(&[100.0; 10], &[79; 10], 100, 10)
            .unwrap()
            .stationary
    );
    // Only the trailing span counts: a steep rise before it does not.
    let mut m: Vec<f64> = (0..20).map(|i| 10.0 * i as f64).collect();
    m.extend([200.0; 10]);
    assert!(trend_test(&m, &[100; 30], 100, 10).unwrap().stationary);
}

#[test]
fn resume_during_the_auto_warmup_gives_the_same_grains_csv() {
    let base = std::env::temp_dir().join(format!("gmlg-auto-{}", std::process::id()));
    let r = rules(0.34);
    let go = |dir: &std::path::Path, stop_warm_at: Option<u64>, resume: bool| {
        let opts = RunOptions {
            cfg: PileConfig::new(10, 4),
            grains: 100,
            warmup: Warmup::Auto,
            out: dir.to_path_buf(),
            checkpoint_every: Duration::from_secs(3600),
            rules_dir: None,
            threads: 1,
        };
        let stop = AtomicBool::new(false);
        let ck = resume.then(|| gmlg::experiments::checkpoint::read_checkpoint(dir).unwrap());
        if !resume {
            let _ =
                gmlg::io::prepare_out_dir(dir, true, &gmlg::experiments::driver::OUTPUTS).unwrap();
        }
        let progress = |done: u64, _t: u64, warming: bool| {
            if stop_warm_at.is_some_and(|k| warming && done >= k) {
                stop.store(true, Ordering::Relaxed);
            }
        };
        let s = run_pile(&opts, &r, ck, &stop, &progress).unwrap();
        (s, std::fs::read_to_string(dir.join("grains.csv")).unwrap())
    };
    let (sa, a) = go(&base.join("a"), None, false);
    assert_eq!(a.lines().count(), 101);
    let t = sa.warmup_trend.expect("a trend test in run.json");
    assert!(t.stationary, "{t:?}");
    let span = gmlg::experiments::warmup::auto_span(10) as u64
        * gmlg::experiments::warmup::auto_window(10);
    assert!(sa.warmup_grains >= span, "{}", sa.warmup_grains);
    // Interrupt in the middle of the span, then resume: the same warm-up, the same grains.
    let (sb, part) = go(&base.join("b"), Some(span / 2 + 37), false);
    assert!(sb.interrupted && part.lines().count() == 1);
    let (sc, c) = go(&base.join("b"), None, true);
    assert_eq!(a, c);
    assert_eq!(sc.warmup_grains, sa.warmup_grains);
    assert_eq!(sc.warmup_trend, sa.warmup_trend);
    let _ = std::fs::remove_dir_all(base);
}

#[test]
fn the_silo_drift_tells_a_rising_slope_from_steady_filling() {
    use gmlg::experiments::silo::angles;
    use gmlg::io::silo::SlopeSample;
    let series = |f: &dyn Fn(usize) -> f64| -> Vec<SlopeSample> {
        (0..300)
            .map(|i| SlopeSample {
                grain: 10 * i as u64,
                update: 100 * i as u64,
                angle: f(i),
            })
            .collect()
    };
    // Steady filling: a sawtooth between 40° and 46° (period 20 samples) has no drift, and its
    // marginal stability (the pre-avalanche tops) lies above the mean.
    let saw = angles(&series(&|i| 40.0 + 0.3 * (i % 20) as f64)).unwrap();
    assert!(saw.drift.abs() < 0.3, "{saw:?}");
    assert!(
        saw.angle_of_marginal_stability - saw.angle_of_repose > 2.0,
        "{saw:?}"
    );
    // A surface still steepening by 0.02° per sample: the 210 used samples rise by 4.2°, and
    // the last third's mean lies 140 samples (2.8°) above the first third's.
    let rise = angles(&series(&|i| 50.0 + 0.02 * i as f64)).unwrap();
    assert!((rise.drift - 2.8).abs() < 0.05, "{rise:?}");
}

#[test]
fn a_checkpoint_needs_no_more_memory_per_node_than_the_pile_memory_check_counts() {
    use gmlg::experiments::pile::CHECKPOINT_BYTES_PER_NODE;
    // The worst case: support `memory contacts`, whose checkpoint carries each node's random
    // number besides its support value.
    let dir = common::rule_set(
        "checkpoint-bytes",
        &[(
            "support.rules",
            "support-random-perch-memory-contacts.rules",
        )],
    );
    let r = Rules::from_dir(&dir, Params::default()).unwrap();
    let mut p = Pile::new(PileConfig::new(12, 4)).unwrap();
    for _ in 0..60 {
        p.drop_grain(&r).unwrap();
    }
    let c = p.checkpoint(&r, serde_json::json!({}), 0, 0);
    assert!(c.support_draws_hex.is_some() && c.support_hex.is_some());
    let nodes = (p.world.width * p.world.height) as u64;
    let body = serde_json::to_string(&c).unwrap().len() as u64;
    // One of the three copies the check counts, plus the fields that do not grow with the box.
    assert!(
        body <= nodes * CHECKPOINT_BYTES_PER_NODE / 3 + 4096,
        "{body} bytes for {nodes} nodes"
    );
    assert!(
        body >= nodes * (CHECKPOINT_BYTES_PER_NODE / 3),
        "the bound is not tight: {body}"
    );
}
