//! The calibration gates on small piles: they run, and they tell a towering rule set apart.

mod common;

use gmlg::studies::criteria::V1Judgement;
use gmlg::studies::gates::{GateConfig, SiloGate, run_gates};

fn small() -> GateConfig {
    GateConfig {
        sizes: vec![8],
        p_mu: vec![0.2, 0.8],
        p_k: 0.5,
        p_g: 0.1,
        warmup: Some(400),
        grains: 150,
        seed: 2,
        silo: None,
    }
}

#[test]
fn gates_run_on_the_builtin_rules() {
    let r = run_gates(gmlg::engine::builtin::tables(), &small(), &|| {}).unwrap();
    let (runs, gates) = (r.runs, r.gates);
    assert_eq!(runs.len(), 2);
    assert_eq!(gates.len(), 3, "no silo gate when it is not asked for");
    assert!(r.silo.is_empty());
    for r in &runs {
        assert_eq!(r.shape, "pile", "{r:?}");
        assert!(r.angle.is_finite() && r.angle > 0.0, "{r:?}");
        assert!(r.grains == 150);
        assert_eq!(r.capped, 0, "every avalanche comes to rest: {r:?}");
    }
    // G3 needs L ≥ 40 and says so.
    assert!(!gates[2].pass && gates[2].detail.contains("not run"));
}

#[test]
fn the_any_one_support_of_the_first_draft_builds_towers() {
    // Support by any one of SE, S, SW (docs/MODEL.md §10) builds a tower at the drop point
    // at p_mu ≥ 0.5; G1 must catch it.
    let dir = common::rule_set(
        "gates-towers",
        &[("support.rules", "support-any-one.rules")],
    );
    let c = gmlg::ruleset::compile_dir(&dir).unwrap_or_else(|e| panic!("{e:?}"));
    let cfg = GateConfig {
        p_mu: vec![0.8],
        warmup: Some(3000),
        ..small()
    };
    let r = run_gates(&c.tables, &cfg, &|| {}).unwrap();
    let (runs, gates) = (r.runs, r.gates);
    assert_eq!(runs[0].shape, "tower", "{:?}", runs[0]);
    assert!(!gates[0].pass && gates[0].detail.contains("tower"));
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn the_silo_gate_judges_v1_on_silo_runs() {
    // G4 runs the silo of V1 beside the piles: one entry per p_mu, with a mean over the runs,
    // and its verdict is V1's.
    let progress = std::sync::atomic::AtomicUsize::new(0);
    let cfg = GateConfig {
        sizes: vec![],
        silo: Some(SiloGate {
            width: 24,
            grains: 900,
            p_mu: vec![0.1, 0.9],
            runs: 3,
            extra_rows: 0,
        }),
        ..small()
    };
    assert_eq!(cfg.jobs(), 6);
    let r = run_gates(gmlg::engine::builtin::tables(), &cfg, &|| {
        progress.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    })
    .unwrap();
    assert_eq!(progress.into_inner(), 6);
    assert!(r.runs.is_empty());
    assert_eq!(r.silo.len(), 2);
    for s in &r.silo {
        assert_eq!(s.runs, 3, "{s:?}");
        assert!(s.repose.is_finite() && s.repose > 5.0, "{s:?}");
        assert!((s.gap - (s.marginal - s.repose)).abs() < 1e-9);
    }
    // In this bare W = 24 box the rise from p_mu 0.1 to 0.9 is 2–5° (means of a few runs;
    // one run's angle scatters by about 1.5°), so a degree of margin, not more.
    assert!(
        r.silo[1].repose > r.silo[0].repose + 1.0,
        "the angle rises with p_mu: {:?}",
        r.silo
    );
    let g4 = r.gates.last().unwrap();
    assert!(g4.name.starts_with("G4"), "{g4:?}");
    let j = V1Judgement::of(
        &r.silo
            .iter()
            .map(|s| (s.p_mu, s.repose, s.gap))
            .collect::<Vec<_>>(),
    );
    assert_eq!(g4.pass, j.all(), "{g4:?}");
    assert!(j.rising, "{j:?} {:?}", r.silo);
    assert!(g4.detail.contains("rising: true"), "{g4:?}");
    assert!(
        g4.detail.contains(&format!(
            "≥30°: {}, rising: true, widening: {}",
            j.above, j.widening
        )),
        "{g4:?}"
    );
}

#[test]
fn v1_judgement_reads_each_criterion() {
    let ok = [(0.1, 31.0, 1.0), (0.5, 40.0, 2.0), (0.9, 50.0, 3.0)];
    assert!(V1Judgement::of(&ok).all());
    let low = [(0.1, 29.0, 1.0), (0.5, 40.0, 2.0), (0.9, 50.0, 3.0)];
    let j = V1Judgement::of(&low);
    assert!(!j.above && j.rising && j.widening);
    // "Never below 30°" is judged as printed, to 0.1°: 29.99° (a surface on the 30° line
    // while it is poured) is 30.0°; 29.9° is below.
    let line = [(0.1, 29.994, 0.0), (0.5, 40.0, 2.0), (0.9, 50.0, 3.0)];
    assert!(V1Judgement::of(&line).above);
    let under = [(0.1, 29.9, 0.0), (0.5, 40.0, 2.0), (0.9, 50.0, 3.0)];
    assert!(!V1Judgement::of(&under).above);
    // A dip of up to 1° is noise; more is not rising.
    let dip = [(0.1, 31.0, 1.0), (0.5, 30.5, 2.0), (0.9, 50.0, 3.0)];
    assert!(V1Judgement::of(&dip).rising);
    let fall = [(0.1, 35.0, 1.0), (0.5, 33.0, 2.0), (0.9, 50.0, 3.0)];
    assert!(!V1Judgement::of(&fall).rising);
    let narrow = [(0.1, 31.0, 2.0), (0.5, 40.0, 3.0), (0.9, 50.0, 1.0)];
    let j = V1Judgement::of(&narrow);
    assert!(j.above && j.rising && !j.widening);
    // A gap that peaks in the middle and collapses at high friction is no widening, even
    // when its last value is above its first.
    let collapse = [
        (0.1, 30.0, 0.0),
        (0.5, 49.8, 2.9),
        (0.7, 56.1, 0.4),
        (0.9, 58.0, 0.3),
    ];
    assert!(!V1Judgement::of(&collapse).widening);
    // Noise of up to 1° between neighbours is allowed.
    let noisy = [
        (0.1, 30.2, -0.1),
        (0.3, 38.3, 1.3),
        (0.5, 40.3, 1.8),
        (0.7, 43.3, 1.4),
        (0.9, 47.0, 2.0),
    ];
    assert!(V1Judgement::of(&noisy).all());
}

#[test]
fn g1_fails_when_an_avalanche_never_comes_to_rest() {
    // A floor that sends every mover back and no friction (p_mu = 0): the first grain bounces
    // for ever, so every grain runs into the cap. G1 must count them and fail.
    let dir = common::rule_set("gates-bounce", &[("bond.rules", "bond-wall-reflect.rules")]);
    let c = gmlg::ruleset::compile_dir(&dir).unwrap_or_else(|e| panic!("{e:?}"));
    let cfg = GateConfig {
        p_mu: vec![0.0],
        warmup: Some(2),
        grains: 2,
        ..small()
    };
    let r = run_gates(&c.tables, &cfg, &|| {}).unwrap();
    let capped = r.runs[0].capped;
    assert!(capped >= 1, "{:?}", r.runs[0]);
    assert!(r.runs[0].mean_lifetime > 5000.0, "{:?}", r.runs[0]);
    assert!(!r.gates[0].pass, "{:?}", r.gates[0]);
    assert!(
        r.gates[0]
            .detail
            .contains(&format!("{capped} grain(s) never came to rest")),
        "{}",
        r.gates[0].detail
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn the_drift_note_names_the_silos_still_steepening() {
    use gmlg::studies::criteria::drift_note;
    assert_eq!(drift_note(&[(0.1, 0.5), (0.5, -4.3), (0.9, 1.9)]), "");
    let n = drift_note(&[(0.1, 0.5), (0.7, 7.04), (0.9, 6.0)]);
    assert!(
        n.starts_with("; note: the slope still rises")
            && n.contains("at p_mu 0.7 (+7.0°), p_mu 0.9 (+6.0°) (a filling transient"),
        "{n}"
    );
    assert!(!n.contains("0.1"), "{n}");
}

#[test]
fn v5_is_reproduced_only_where_the_stretched_exponential_fits() {
    use gmlg::studies::criteria::v5_verdict;
    // The paper's c = 2.0 ± 0.2 from a fit that holds.
    assert_eq!(v5_verdict(2.1, 0.1, 1.2), "reproduced");
    // The same c from a fit that does not describe the data (the round-11 lead W5 gave
    // c = 2.69 ± 0.18 at χ²/dof 123): no more than partly.
    assert_eq!(v5_verdict(2.69, 0.18, 122.6), "partly");
    // A good fit with another c, and neither.
    assert_eq!(v5_verdict(3.25, 0.1, 2.0), "partly");
    assert_eq!(v5_verdict(3.25, 0.1, 50.0), "not");
}
