//! The calibration gates on small piles: they run, and they tell a towering rule set apart.

use gmlg::gates::{GateConfig, run_gates};

fn small() -> GateConfig {
    GateConfig {
        sizes: vec![8],
        p_mu: vec![0.2, 0.8],
        p_k: 0.5,
        p_g: 0.1,
        warmup: Some(400),
        grains: 150,
        seed: 2,
    }
}

#[test]
fn gates_run_on_the_builtin_rules() {
    let (runs, gates) = run_gates(gmlg::builtin::tables(), &small(), &|| {}).unwrap();
    assert_eq!(runs.len(), 2);
    assert_eq!(gates.len(), 3);
    for r in &runs {
        assert_eq!(r.shape, "pile", "{r:?}");
        assert!(r.angle.is_finite() && r.angle > 0.0, "{r:?}");
        assert!(r.grains == 150);
    }
    // G3 needs L ≥ 40 and says so.
    assert!(!gates[2].pass && gates[2].detail.contains("not run"));
}

#[test]
fn the_any_one_support_of_the_first_draft_builds_towers() {
    // MODEL.md §10: support by any one of SE, S, SW builds a tower at the drop point at
    // p_mu ≥ 0.5; G1 must catch it.
    let dir = std::env::temp_dir().join(format!("gmlg-gates-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    for f in gmlg::ruleset::RULE_FILES {
        std::fs::copy(format!("rules/{f}"), dir.join(f)).unwrap();
    }
    std::fs::write(
        dir.join("support.rules"),
        "family support\nsymmetry mirror\ncase any_one\n  when SE=firm\n  1 -> bulk\ncase below\n  when S=firm\n  1 -> bulk\ndefault loose\n",
    )
    .unwrap();
    let c = gmlg::ruleset::compile_dir(&dir).unwrap_or_else(|e| panic!("{e:?}"));
    let cfg = GateConfig {
        p_mu: vec![0.8],
        warmup: Some(3000),
        ..small()
    };
    let (runs, gates) = run_gates(&c.tables, &cfg, &|| {}).unwrap();
    assert_eq!(runs[0].shape, "tower", "{:?}", runs[0]);
    assert!(!gates[0].pass && gates[0].detail.contains("tower"));
    std::fs::remove_dir_all(&dir).unwrap();
}
