//! The half-pile driver and the silo: exact accounting, determinism, resume, geometry.

use gmlg::driver::{RunOptions, Warmup, run_pile};
use gmlg::pile::{Pile, PileConfig, activity, potential};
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
    let mut u_total_in = potential(&p.world);
    let mut diss_sum = 0i64;
    let mut out_pot0 = p.world.outflow_potential;
    let mut saw_outflow = false;
    for _ in 0..400 {
        let (m0, _, _) = activity(&p.world);
        let u0 = potential(&p.world);
        let top = p.surface_row(gmlg::pile::DROP_COLUMN);
        let level = p
            .world
            .level(gmlg::pile::DROP_COLUMN, top + p.cfg.drop_height);
        let rec = p.drop_grain(&r).unwrap();
        let (m1, _, _) = activity(&p.world);
        assert_eq!(m1, rec.mass);
        assert_eq!(rec.mass, m0 + 1 - rec.outflow, "grain {}", rec.grain);
        let u_out = p.world.outflow_potential - out_pot0;
        out_pot0 = p.world.outflow_potential;
        assert_eq!(
            rec.dissipated,
            (u0 + level) as i64 - rec.potential as i64 - u_out as i64
        );
        assert_eq!(rec.potential, potential(&p.world));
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
        potential(&p.world) as i64 + p.world.outflow_potential as i64 + diss_sum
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
    let stop = AtomicBool::new(false);
    let ck = if resume {
        Some(gmlg::driver::read_checkpoint(dir).unwrap())
    } else {
        None
    };
    if !resume {
        gmlg::driver::prepare_out_dir(dir, true).unwrap();
    }
    let progress = |done: u64, _t: u64, warming: bool| {
        if let Some(k) = stop_after
            && !warming
            && done >= k
        {
            stop.store(true, Ordering::Relaxed);
        }
    };
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .unwrap();
    let s = pool
        .install(|| run_pile(&opts, &r, ck, &stop, &progress))
        .unwrap();
    assert_eq!(s.interrupted, stop_after.is_some());
    std::fs::read_to_string(dir.join("grains.csv")).unwrap()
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
fn a_pile_grows_to_a_surface_slope_of_at_least_30_degrees() {
    let r = rules(0.5);
    let mut p = Pile::new(PileConfig::new(16, 5)).unwrap();
    for _ in 0..600 {
        p.drop_grain(&r).unwrap();
    }
    let prof = p.profile();
    let a = gmlg::pile::slope_angle(&prof, 1, 0.6).expect("a slope");
    assert!(a >= 30.0, "slope {a:.1}° with profile {prof:?}");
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
        gmlg::driver::prepare_out_dir(&dir, true)
            .unwrap_err()
            .to_string()
            .contains("is a file")
    );
    std::fs::remove_file(&dir).unwrap();
    let d2 = std::env::temp_dir().join(format!("gmlg-exists-{}", std::process::id()));
    std::fs::create_dir_all(&d2).unwrap();
    assert!(
        gmlg::driver::prepare_out_dir(&d2, false)
            .unwrap_err()
            .to_string()
            .contains("--force")
    );
    std::fs::remove_dir_all(&d2).unwrap();
}

#[test]
fn silo_angle_rises_from_low_to_high_friction() {
    // A small, robust version: the mean slope over the run at p_mu = 0.9 exceeds p_mu = 0.1.
    let mean_angle = |p_mu: f64| {
        let cfg = gmlg::silo::SiloConfig::new(20, 500, 2);
        let (_, s) = gmlg::silo::run_silo(&cfg, &rules(p_mu), &|_| {}).unwrap();
        assert!(s.len() > 10);
        s.iter().map(|x| x.angle).sum::<f64>() / s.len() as f64
    };
    let (lo, hi) = (mean_angle(0.1), mean_angle(0.9));
    assert!(
        hi > lo,
        "silo slope at p_mu 0.9 ({hi:.1}°) not above p_mu 0.1 ({lo:.1}°)"
    );
}
