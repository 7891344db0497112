//! Support memory (`memory` in support.rules): a node's random support outcome is drawn when
//! its support input changes (or while it is fluidized) and kept otherwise; without the line,
//! runs are what they were before the lever existed.

mod common;
use common::{gmlg, rule_set, scratch as tmp};
use gmlg::experiments::driver::{RunOptions, run_pile};
use gmlg::experiments::pile::{Pile, PileConfig};
use gmlg::io::run::Warmup;
use gmlg::ruleset::lattice::NodeState;
use gmlg::{Params, Rules, Stepper, World};
use std::path::Path;
use std::sync::atomic::AtomicBool;
use std::time::Duration;

/// FNV-1a of `grains.csv` cut to the columns it had when the hashes below were pinned
/// (through `lifetime_contact`): a column added since changes no run.
fn fnv(path: &Path) -> String {
    let text = std::fs::read_to_string(path).unwrap();
    let cols = gmlg::io::grains::HEADER_V2.split(',').count();
    let mut cut = String::new();
    for l in text.lines() {
        cut.push_str(&l.split(',').take(cols).collect::<Vec<_>>().join(","));
        cut.push('\n');
    }
    format!("{:016x}", gmlg::ruleset::tables::fnv1a(cut.as_bytes()))
}

/// Without `memory`, runs are bit-identical to the engine before the lever: the hash of
/// `grains.csv` below for a certain support with a perch and a wall that bounces movers back
/// (`support-certain-perch.rules`, `bond-wall-bounce.rules`) was made by the engine before
/// support memory existed. The random perch without memory (`support-random-perch.rules`)
/// changed once, when a random support outcome without memory began to be drawn from a
/// number hashed by node (`MEMORY_REDRAW`, so that it can be updated incrementally) instead
/// of from the update's stream in sweep order: its hash is pinned anew, the same with
/// active-region and full updates. Both hashes were pinned again when the engine moved to
/// random-number scheme 2 (`engine::rng`: every variable a function of seed, update, stage
/// and site), which gives every seed other numbers.
#[test]
fn without_memory_runs_are_unchanged() {
    let bounce = ("bond.rules", "bond-wall-bounce.rules");
    let v7hg = rule_set(
        "v7hg",
        &[bounce, ("support.rules", "support-random-perch.rules")],
    );
    let round8 = rule_set(
        "round8",
        &[bounce, ("support.rules", "support-certain-perch.rules")],
    );
    let out = tmp("off-out");
    let base = [
        "pile",
        "--size",
        "16",
        "--grains",
        "200",
        "--warmup",
        "0",
        "--pmu",
        "0.34",
        // The parameters the pinned hashes were made with.
        "--pg",
        "0.2",
        "--threads",
        "1",
        "--quiet",
        "--force",
    ];
    let v = v7hg.to_str().unwrap();
    for (extra, want) in [
        (
            vec!["--rules", round8.to_str().unwrap()],
            "b68cea60446dc7c9",
        ),
        (vec!["--rules", v], "b8600b8fb69b20b3"),
        (vec!["--rules", v, "--full-updates"], "b8600b8fb69b20b3"),
    ] {
        let o = out.join("run");
        let mut args: Vec<&str> = base.to_vec();
        args.extend(&extra);
        args.extend(["--out", o.to_str().unwrap()]);
        let (code, _, err) = gmlg(&args);
        assert_eq!(code, 0, "{err}");
        assert_eq!(fnv(&o.join("grains.csv")), want, "gmlg {}", args.join(" "));
    }
    // `memory` on a support table without random outcomes changes nothing either.
    let r = |dir: Option<&Path>| Rules::load(dir, Params::default()).unwrap();
    let det = rule_set(
        "det-memory",
        &[("support.rules", "support-certain-perch-memory.rules")],
    );
    assert_eq!(r(Some(&det)).support_memory(), 0);
    assert_eq!(r(Some(&v7hg)).support_memory(), 0);
    let drop = |rules: &Rules| {
        let mut p = Pile::new(PileConfig::new(12, 5)).unwrap();
        let g: Vec<_> = (0..120).map(|_| p.drop_grain(rules).unwrap()).collect();
        (g, p.world.state_hash())
    };
    let plain = rule_set(
        "det-plain",
        &[("support.rules", "support-certain-perch.rules")],
    );
    assert_eq!(drop(&r(Some(&plain))), drop(&r(Some(&det))));
    for d in [v7hg, det, plain, out] {
        let _ = std::fs::remove_dir_all(d);
    }
}

/// A closed-floor lattice with one perched rest particle at (3, 1) (S the floor, SE the
/// pocket-bulk particle at (4, 1), SW empty); with p_g = 0 nothing ever moves.
fn perch_world(active: bool) -> (World, Stepper, usize) {
    let mut w = World::new(10, 6, false).unwrap();
    for i in 0..10 {
        w.set_solid(i, 0);
    }
    w.set_state(4, 1, NodeState::new(1 << 6, 0));
    w.set_state(3, 1, NodeState::new(1 << 6, 0));
    let k = w.idx(3, 1);
    (w, Stepper::with_active_region(active), k)
}

#[test]
fn a_remembered_outcome_is_kept_while_the_inputs_stay_the_same() {
    let params = Params {
        p_k: 0.5,
        p_mu: 0.0,
        p_g: 0.0,
    };
    let with = Rules::from_dir(
        &rule_set(
            "keep-on",
            &[("support.rules", "support-perch-half-memory.rules")],
        ),
        params,
    )
    .unwrap();
    let without = Rules::from_dir(
        &rule_set("keep-off", &[("support.rules", "support-perch-half.rules")]),
        params,
    )
    .unwrap();
    let contacts = Rules::from_dir(
        &rule_set(
            "keep-contacts",
            &[("support.rules", "support-perch-half-memory-contacts.rules")],
        ),
        params,
    )
    .unwrap();
    assert_eq!(with.support_memory(), gmlg::ruleset::tables::MEMORY_FLUID);
    assert_eq!(
        contacts.support_memory(),
        gmlg::ruleset::tables::MEMORY_CONTACTS
    );
    let values = |rules: &Rules, active: bool, seed: u64| {
        let (mut w, mut stepper, k) = perch_world(active);
        (0..200)
            .map(|_| {
                stepper.step(&mut w, rules, seed);
                gmlg::engine::step::support_now(&w, rules, seed).0[k]
            })
            .collect::<Vec<u8>>()
    };
    let (mut held, mut dropped) = (0, 0);
    for seed in 1..=8 {
        let a = values(&with, true, seed);
        // No creep: one draw, kept for 200 updates (perched = 2, loose = 4).
        assert!(a.iter().all(|&v| v == a[0]), "seed {seed}: {a:?}");
        assert!(a[0] == 2 || a[0] == 4);
        held += (a[0] == 2) as u32;
        dropped += (a[0] == 4) as u32;
        // The same with full updates.
        assert_eq!(a, values(&with, false, seed));
        let c = values(&contacts, true, seed);
        assert!(c.iter().all(|&v| v == c[0]), "seed {seed}: {c:?}");
        // Without memory the hold is redrawn every update: a creep.
        let b = values(&without, true, seed);
        assert!(b.contains(&2) && b.contains(&4), "seed {seed}: {b:?}");
    }
    assert!(
        held > 0 && dropped > 0,
        "8 seeds, held {held}, dropped {dropped}"
    );
    // Removing the support (the input changes) makes the node loose; putting it back redraws.
    let (mut w, mut stepper, k) = perch_world(true);
    let mut seen = std::collections::BTreeSet::new();
    for _ in 0..40 {
        w.set_state(4, 1, NodeState::new(0, 0));
        stepper.step(&mut w, &with, 3);
        assert_eq!(gmlg::engine::step::support_now(&w, &with, 3).0[k], 4);
        w.set_state(4, 1, NodeState::new(1 << 6, 0));
        stepper.step(&mut w, &with, 3);
        seen.insert(gmlg::engine::step::support_now(&w, &with, 3).0[k]);
    }
    assert_eq!(seen.into_iter().collect::<Vec<_>>(), vec![2, 4]);
}

fn run(
    rules: &Rules,
    dir: &Path,
    threads: usize,
    full: bool,
    stop_after: Option<u64>,
    resume: bool,
) -> String {
    let mut cfg = PileConfig::new(14, 7);
    cfg.full_updates = full;
    let opts = RunOptions {
        cfg,
        grains: 150,
        warmup: Warmup::Grains(100),
        out: dir.to_path_buf(),
        checkpoint_every: Duration::from_secs(3600),
        rules_dir: None,
        threads,
    };
    common::run_pile_stopping(&opts, rules, threads, stop_after, resume).1
}

#[test]
fn memory_runs_do_not_depend_on_threads_active_region_or_resume() {
    let runs: Vec<String> = ["memory", "memory inputs", "memory contacts"]
        .iter()
        .map(|m| memory_run_checks(m))
        .collect();
    // The three modes are different dynamics.
    assert_ne!(runs[0], runs[1]);
    assert_ne!(runs[0], runs[2]);
    assert_ne!(runs[1], runs[2]);
}

/// One memory mode: grains.csv of a pile run, checked to be the same on 1 and 2 threads,
/// with full updates and after an interrupted run is resumed; a checkpoint without the
/// remembered values is refused; the silo is the same with full updates.
fn memory_run_checks(mode: &str) -> String {
    let name = mode.replace(' ', "-");
    let params = Params {
        p_k: 0.5,
        p_mu: 0.34,
        p_g: 0.2,
    };
    // Random fluidized cases (redrawn while fluidized) and a random perch.
    let support = format!("support-random-perch-{name}.rules");
    let dir = rule_set(&format!("runs-{name}"), &[("support.rules", &support)]);
    let rules = Rules::from_dir(&dir, params).unwrap();
    assert_ne!(rules.support_memory(), 0);
    let base = tmp(&format!("runs-out-{name}"));
    let a = run(&rules, &base.join("a"), 1, false, None, false);
    assert_eq!(a.lines().count(), 151);
    assert_eq!(a, run(&rules, &base.join("b"), 2, false, None, false));
    assert_eq!(a, run(&rules, &base.join("f"), 1, true, None, false));
    // Interrupted after 60 measured grains: the checkpoint carries the remembered support.
    let part = run(&rules, &base.join("c"), 1, false, Some(60), false);
    assert_eq!(part.lines().count(), 61);
    let mut ck = gmlg::experiments::checkpoint::read_checkpoint(&base.join("c")).unwrap();
    assert!(ck.support_hex.is_some());
    assert_eq!(
        ck.support_draws_hex.is_some(),
        mode == "memory contacts",
        "{mode}"
    );
    std::fs::create_dir_all(base.join("d")).unwrap();
    for f in ["grains.csv", "checkpoint.json"] {
        std::fs::copy(base.join("c").join(f), base.join("d").join(f)).unwrap();
    }
    assert_eq!(a, run(&rules, &base.join("c"), 2, false, None, true));
    // A checkpoint without them (sealed by the writer, so it is not refused as damaged)
    // cannot be continued exactly: refused.
    ck.support_hex = None;
    gmlg::experiments::checkpoint::write_checkpoint(&base.join("d/checkpoint.json"), &ck).unwrap();
    let c = gmlg::experiments::checkpoint::read_checkpoint(&base.join("d")).unwrap();
    let opts = RunOptions {
        cfg: PileConfig::new(14, 7),
        grains: 150,
        warmup: Warmup::Grains(100),
        out: base.join("d"),
        checkpoint_every: Duration::from_secs(3600),
        rules_dir: None,
        threads: 1,
    };
    let e = match run_pile(
        &opts,
        &rules,
        Some(c),
        &AtomicBool::new(false),
        &|_, _, _| {},
    ) {
        Ok(_) => panic!("a memory run resumed without its support values is refused"),
        Err(e) => e,
    };
    assert!(e.to_string().contains("support memory"), "{e}");
    // The silo, active region against full updates.
    let cfg = gmlg::experiments::silo::SiloConfig::new(16, 150, 3);
    let (w1, s1) = gmlg::experiments::silo::run_silo(&cfg, &rules, &|_| {}).unwrap();
    let full = gmlg::experiments::silo::SiloConfig {
        full_updates: true,
        ..cfg
    };
    let (w2, s2) = gmlg::experiments::silo::run_silo(&full, &rules, &|_| {}).unwrap();
    assert_eq!(w1.state_hash(), w2.state_hash());
    assert_eq!(format!("{s1:?}"), format!("{s2:?}"));
    let _ = std::fs::remove_dir_all(base);
    a
}

#[test]
fn rules_check_accepts_memory_and_refuses_a_malformed_line() {
    let ok = rule_set(
        "check-ok",
        &[("support.rules", "support-perch-half-memory.rules")],
    );
    let (code, out, err) = gmlg(&["rules", "check", "--rules", ok.to_str().unwrap()]);
    assert_eq!(code, 0, "{err}");
    assert!(out.contains("support memory: `memory`"), "{out}");
    let inputs = rule_set(
        "check-inputs",
        &[("support.rules", "support-perch-pmu-memory-inputs.rules")],
    );
    let (code, out, _) = gmlg(&["rules", "check", "--rules", inputs.to_str().unwrap()]);
    assert_eq!(code, 0);
    assert!(out.contains("`memory inputs`"), "{out}");
    let text = std::fs::read_to_string(common::fixture(
        "rules/support-perch-half-memory-unknown.rules",
    ))
    .unwrap();
    let line = text.lines().position(|l| l == "memory forever").unwrap() + 1;
    let bad = rule_set(
        "check-bad",
        &[("support.rules", "support-perch-half-memory-unknown.rules")],
    );
    let (code, _, err) = gmlg(&["rules", "check", "--rules", bad.to_str().unwrap()]);
    assert_ne!(code, 0);
    let at = format!("support.rules:{line}:8: unknown memory mode 'forever'");
    assert!(err.contains(&at), "want {at} in: {err}");
    let twice = std::fs::read_to_string(common::fixture(
        "rules/support-perch-half-memory-twice.rules",
    ))
    .unwrap();
    let line2 = twice.lines().position(|l| l == "memory").unwrap() + 2;
    let bad2 = rule_set(
        "check-twice",
        &[("support.rules", "support-perch-half-memory-twice.rules")],
    );
    let (code, _, err) = gmlg(&["rules", "check", "--rules", bad2.to_str().unwrap()]);
    assert_ne!(code, 0);
    assert!(
        err.contains(&format!("support.rules:{line2}:1: `memory` declared twice")),
        "{err}"
    );
    for d in [ok, inputs, bad, bad2] {
        let _ = std::fs::remove_dir_all(d);
    }
}

/// A random support case without memory (the base fixture's fluidized pocket holds with
/// 1 - p_mu^2 in each update of a disturbance). Such a table runs as `MEMORY_REDRAW`: each
/// random outcome is drawn anew in every update from a number hashed from (seed, update,
/// node), so the incremental support (active region) gives the full sweep's values, on any
/// number of threads, and nothing is remembered (checkpoints and recordings need no support
/// values).
#[test]
fn a_random_support_without_memory_redraws_by_node() {
    use gmlg::ruleset::tables::{MEMORY_OFF, MEMORY_REDRAW};
    let dir = rule_set("redraw", &[]);
    let rules = Rules::from_dir(
        &dir,
        Params {
            p_mu: 0.5,
            ..Params::default()
        },
    )
    .unwrap();
    assert!(!rules.support_deterministic());
    assert_eq!(rules.support_memory(), MEMORY_OFF, "nothing to remember");
    assert_eq!(rules.support_engine_mode(), MEMORY_REDRAW);
    let run = |full: bool, threads: usize| {
        let mut cfg = PileConfig::new(16, 3);
        cfg.full_updates = full;
        let mut p = Pile::new(cfg).unwrap();
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        let g: Vec<_> = pool.install(|| (0..400).map(|_| p.drop_grain(&rules).unwrap()).collect());
        // The support of the next update, recomputed from the state alone, is the world's.
        let (bulk, _) = gmlg::engine::step::support_now(&p.world, &rules, 3);
        let fresh = p.world.clone();
        let mut again = World::new(fresh.width, fresh.height, false).unwrap();
        again.node = fresh.node.clone();
        again.hb = fresh.hb.clone();
        again.update = fresh.update;
        again.invalidate();
        assert_eq!(bulk, gmlg::engine::step::support_now(&again, &rules, 3).0);
        (g, p.world.state_hash())
    };
    let a = run(false, 1);
    assert!(
        a.0.iter().any(|g| g.lifetime > 20),
        "avalanches disturb the pile, so random outcomes are drawn"
    );
    assert_eq!(a, run(true, 1), "active region = full updates");
    assert_eq!(a, run(false, 2), "1 thread = 2 threads");
}

/// The full sweeps of a random table without memory (`MEMORY_REDRAW`) — the AVX-512 sweep,
/// the column strips (1 and 2 threads), the serial sweep of a narrow box — draw each random
/// outcome from the node's number, so a settling closed box runs exactly as with the
/// incremental memory path (active region).
#[test]
fn full_sweeps_of_a_redraw_table_give_the_memory_paths_values() {
    let dir = rule_set("redraw-sweeps", &[]);
    let rules = Rules::from_dir(
        &dir,
        Params {
            p_mu: 0.5,
            p_g: 0.1,
            ..Params::default()
        },
    )
    .unwrap();
    for width in [300, 40] {
        let mut hashes = Vec::new();
        for (active, simd, threads) in [
            (true, false, 1),
            (false, true, 1),
            (false, false, 1),
            (false, true, 2),
            (false, false, 2),
        ] {
            let mut w = World::closed_box(width, 50).unwrap();
            w.fill_random(0.3, 0.2, 11).unwrap();
            let mut stepper = Stepper::with_active_region(active);
            stepper.simd = simd;
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap();
            let mut loose = 0;
            pool.install(|| {
                for _ in 0..40 {
                    loose += stepper.step(&mut w, &rules, 5).loose;
                }
            });
            assert!(loose > 0, "disturbed nodes: random outcomes were drawn");
            hashes.push(((active, simd, threads), w.state_hash()));
        }
        assert!(
            hashes.windows(2).all(|h| h[0].1 == h[1].1),
            "width {width}: {hashes:?}"
        );
    }
}
