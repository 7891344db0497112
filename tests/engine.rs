//! Conservation, determinism and physical sanity of the update.

mod common;

use gmlg::error::{ErrorKind, Setting};
use gmlg::ruleset::lattice::*;
use gmlg::{Params, Rules, Stepper, World};

fn rules(p_k: f64, p_mu: f64, p_g: f64) -> Rules {
    Rules::builtin(Params { p_k, p_mu, p_g }).unwrap()
}

fn pool(n: usize) -> rayon::ThreadPool {
    rayon::ThreadPoolBuilder::new()
        .num_threads(n)
        .build()
        .unwrap()
}

#[test]
fn mass_is_exact_over_1e5_updates_in_a_closed_box_with_gravity_and_friction() {
    let r = rules(0.5, 0.5, 0.1);
    let mut w = World::closed_box(24, 24).unwrap();
    let mut stepper = Stepper::new();
    w.fill_random(0.3, 0.1, 11).unwrap();
    let m0 = w.totals().mass;
    assert!(m0 > 500);
    for t in 0..100_000u64 {
        stepper.step(&mut w, &r, 11);
        if t % 997 == 0 {
            assert_eq!(w.totals().mass, m0, "mass changed at update {t}");
        }
        // Keep the box stirred: every 5000 updates kick every centre rest particle upward
        // (a mass-preserving edit), so the 1e5 updates are not spent on a static pile.
        if t % 5000 == 4999 {
            for i in 1..23 {
                for j in 1..23 {
                    let s = w.state(i, j);
                    if s.centre() && s.node & 1 == 0 && s.hb & (1 << 3) == 0 {
                        w.set_state(i, j, NodeState::new((s.node & !CENTRE) | 1, s.hb));
                    }
                }
            }
            assert_eq!(w.totals().mass, m0);
        }
    }
    assert_eq!(w.totals().mass, m0);
}

/// Momentum over 3000 updates of a periodic box without gravity, with `r`.
fn momentum_kept(r: &Rules) -> bool {
    let mut w = World::new(48, 40, true).unwrap();
    let mut stepper = Stepper::new();
    w.fill_random(0.35, 0.15, 5).unwrap();
    let t0 = w.totals();
    assert_ne!(t0.momentum, (0, 0));
    for _ in 0..3000 {
        stepper.step(&mut w, r, 5);
        let t = w.totals();
        assert_eq!(t.mass, t0.mass);
        if t.momentum != t0.momentum {
            return false;
        }
    }
    true
}

#[test]
fn momentum_is_exact_in_a_periodic_box_without_gravity_except_where_an_exchange_is_inelastic() {
    // Collisions keep momentum whatever p_k, and so does every bond outcome but one: the
    // inelastic exchange with a loose node (bond.rules, case exchange: 1-p_k -> R R), the one
    // named departure (rules/README.md). With p_k = 1 it never happens; the frozen base rule
    // set (an exchange that is always elastic) keeps momentum at p_k = 0.5.
    assert!(momentum_kept(&rules(1.0, 0.5, 0.0)));
    let base = Rules::load(
        Some(&common::fixture("rules/base")),
        Params {
            p_k: 0.5,
            p_mu: 0.5,
            p_g: 0.0,
        },
    )
    .unwrap();
    assert!(momentum_kept(&base));
    assert!(
        !momentum_kept(&rules(0.5, 0.5, 0.0)),
        "the inelastic exchange should lose momentum in a loose gas"
    );
}

#[test]
fn kinetic_energy_never_increases_when_fully_inelastic_without_gravity() {
    let r = rules(0.0, 0.5, 0.0);
    let mut w = World::closed_box(40, 40).unwrap();
    let mut stepper = Stepper::new();
    w.fill_random(0.3, 0.1, 3).unwrap();
    let mut k = w.totals().kinetic;
    for _ in 0..2000 {
        stepper.step(&mut w, &r, 3);
        let k2 = w.totals().kinetic;
        assert!(k2 <= k, "kinetic energy rose from {k} to {k2}");
        k = k2;
    }
}

#[test]
fn elastic_gas_keeps_kinetic_energy_in_a_periodic_box() {
    // p_k = 1, no gravity, nothing bulk (periodic): every rule conserves the movers.
    let r = rules(1.0, 0.5, 0.0);
    let mut w = World::new(32, 32, true).unwrap();
    let mut stepper = Stepper::new();
    w.fill_random(0.3, 0.1, 9).unwrap();
    let k0 = w.totals().kinetic;
    for _ in 0..500 {
        stepper.step(&mut w, &r, 9);
    }
    assert_eq!(w.totals().kinetic, k0);
}

fn run_hash(threads: usize, periodic: bool) -> u64 {
    let r = rules(0.5, 0.5, 0.1);
    let mut w = if periodic {
        World::new(96, 64, true).unwrap()
    } else {
        World::closed_box(100, 70).unwrap()
    };
    let mut stepper = Stepper::new();
    w.fill_random(0.25, 0.05, 42).unwrap();
    pool(threads).install(|| {
        for _ in 0..300 {
            stepper.step(&mut w, &r, 42);
        }
    });
    w.state_hash()
}

#[test]
fn same_seed_same_hash_on_1_2_and_4_threads() {
    for periodic in [false, true] {
        let h1 = run_hash(1, periodic);
        assert_eq!(h1, run_hash(2, periodic), "periodic={periodic}");
        assert_eq!(h1, run_hash(4, periodic), "periodic={periodic}");
    }
}

#[test]
fn different_seeds_differ() {
    let r = rules(0.5, 0.5, 0.1);
    let mut a = World::closed_box(40, 40).unwrap();
    let (mut stepper_a, mut stepper_b) = (Stepper::new(), Stepper::new());
    a.fill_random(0.3, 0.0, 1).unwrap();
    let mut b = a.clone();
    for _ in 0..50 {
        stepper_a.step(&mut a, &r, 1);
        stepper_b.step(&mut b, &r, 2);
    }
    assert_ne!(a.state_hash(), b.state_hash());
}

#[test]
fn a_rest_particle_with_nothing_below_falls() {
    let r = rules(0.5, 0.5, 0.5);
    let mut w = World::closed_box(9, 30).unwrap();
    let mut stepper = Stepper::new();
    w.set_state(4, 20, NodeState::new(CENTRE, 0));
    let p0 = w.totals().potential;
    let mut fell = false;
    for _ in 0..200 {
        stepper.step(&mut w, &r, 3);
        if w.totals().potential < p0 {
            fell = true;
            break;
        }
    }
    assert!(fell, "the grain never moved down");
}

#[test]
fn a_grain_dropped_onto_the_floor_comes_to_rest_and_stays() {
    let r = rules(0.5, 0.5, 0.2);
    let mut w = World::closed_box(11, 30).unwrap();
    let mut stepper = Stepper::new();
    w.set_state(5, 25, NodeState::new(1 << 3, 0)); // a mover heading down
    let mut rest_at = None;
    for t in 0..5000 {
        stepper.step(&mut w, &r, 8);
        let tot = w.totals();
        assert_eq!(tot.mass, 1);
        if tot.kinetic == 0 && tot.fluidized == 0 && rest_at.is_none() && tot.potential <= 3 {
            rest_at = Some((t, w.state_hash()));
        }
    }
    let (t, _) = rest_at.expect("the grain never came to rest on the floor");
    let before = w.clone();
    for _ in 0..1000 {
        stepper.step(&mut w, &r, 8);
    }
    assert_eq!(
        w.totals(),
        before.totals(),
        "the grain moved again after resting (rest at {t})"
    );
    assert_eq!(w.node, before.node);
    assert_eq!(w.hb, before.hb);
}

#[test]
fn a_closed_box_under_gravity_settles_into_a_static_pile() {
    let r = rules(0.5, 0.5, 0.1);
    let mut w = World::closed_box(40, 40).unwrap();
    let mut stepper = Stepper::new();
    w.fill_random(0.25, 0.0, 17).unwrap();
    let m = w.totals().mass;
    let mut settled = None;
    for t in 0..20_000 {
        stepper.step(&mut w, &r, 17);
        let tot = w.totals();
        if tot.kinetic == 0 && tot.fluidized == 0 {
            let (_, loose) = gmlg::engine::step::support_now(&w, &r, 17);
            if loose == 0 {
                settled = Some(t);
                break;
            }
        }
    }
    let t = settled.expect("no static pile within 20000 updates");
    assert!(t > 10);
    assert_eq!(w.totals().mass, m);
    assert!(
        w.totals().potential < m * 40,
        "the pile is not near the floor"
    );
}

#[test]
fn runtime_expansion_of_rules_equals_the_builtin_tables_byte_for_byte() {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("rules");
    let c = gmlg::ruleset::compile_dir(&dir).unwrap_or_else(|e| panic!("{e:?}"));
    assert_eq!(
        c.tables.to_bytes(),
        gmlg::engine::builtin::tables().to_bytes()
    );
    assert_eq!(
        c.tables.rules_hash(),
        gmlg::engine::builtin::tables().rules_hash()
    );
    // And a run with the run-time tables gives the same state hash.
    let p = Params {
        p_k: 0.5,
        p_mu: 0.5,
        p_g: 0.1,
    };
    let a = Rules::from_dir(&dir, p).unwrap();
    let b = Rules::builtin(p).unwrap();
    let mut w1 = World::closed_box(50, 40).unwrap();
    let (mut stepper_w1, mut stepper_w2) = (Stepper::new(), Stepper::new());
    w1.fill_random(0.3, 0.05, 4).unwrap();
    let mut w2 = w1.clone();
    for _ in 0..200 {
        stepper_w1.step(&mut w1, &a, 4);
        stepper_w2.step(&mut w2, &b, 4);
    }
    assert_eq!(w1.state_hash(), w2.state_hash());
}

#[test]
fn bad_parameters_and_sizes_are_typed_errors() {
    assert!(matches!(
        Rules::builtin(Params {
            p_k: 1.5,
            p_mu: 0.5,
            p_g: 0.1
        }),
        Err(e) if matches!(e.kind(), ErrorKind::Probability { name: "p_k", .. })
    ));
    let lattice = |r: Result<World, gmlg::GmlgError>| {
        matches!(
            r.map_err(|e| e.into_kind()),
            Err(ErrorKind::Setting {
                setting: Setting::Lattice,
                ..
            })
        )
    };
    assert!(lattice(World::new(0, 10, false)));
    assert!(lattice(World::new(1 << 20, 1 << 20, false)));
    assert!(lattice(World::new(7, 10, true)));
}

#[test]
fn tables_footprint_is_pinned() {
    let t = gmlg::engine::builtin::tables();
    assert_eq!(t.collision.entries.len(), 64 * 128);
    assert_eq!(
        t.friction.entries.len(),
        64 * 128 * t.friction.n_ctx as usize
    );
    assert_eq!(t.gravity.entries.len(), 64 * 128 * 8);
    // X side (3) × Y side (4) × the kinds of X and Y (loose, bulk, perched).
    assert_eq!(t.bond.entries.len(), 3 * 4 * 3 * 3);
    assert_eq!(t.support.entries.len(), 1024);
    let bytes = t.to_bytes().len();
    assert!(bytes < 1 << 20, "tables grew to {bytes} bytes");
}

/// Lattices wide enough for the parallel support sweep (column strips of ≥ 128): the sweep
/// from scratch gives the serial bulk values on 2 and 3 threads, and runs give the same hash,
/// closed (a settling pile with bulk) and periodic.
#[test]
fn parallel_support_sweep_gives_the_serial_result() {
    // The strips need a certain support table.
    let dir = common::rule_set(
        "engine-certain",
        &[("support.rules", "support-certain-perch.rules")],
    );
    let r = Rules::from_dir(
        &dir,
        Params {
            p_k: 0.5,
            p_mu: 0.5,
            p_g: 0.2,
        },
    )
    .unwrap();
    std::fs::remove_dir_all(&dir).unwrap();
    assert!(
        r.support_deterministic(),
        "the parallel sweep needs a certain support table"
    );
    for periodic in [false, true] {
        let run = |threads: usize| {
            let mut w = if periodic {
                World::new(400, 60, true).unwrap()
            } else {
                World::closed_box(390, 70).unwrap()
            };
            let mut stepper = Stepper::new();
            w.fill_random(0.3, 0.3, 7).unwrap();
            pool(threads).install(|| {
                for _ in 0..60 {
                    stepper.step(&mut w, &r, 9);
                }
            });
            w
        };
        let w = run(1);
        let serial = pool(1).install(|| gmlg::engine::step::support_now(&w, &r, 9));
        let bulk = serial
            .0
            .iter()
            .filter(|&&b| b & gmlg::engine::step::B_BULK != 0)
            .count();
        assert!(bulk > 200 || periodic, "only {bulk} bulk nodes");
        for threads in [2, 3] {
            let par = pool(threads).install(|| gmlg::engine::step::support_now(&w, &r, 9));
            assert!(serial == par, "periodic={periodic}, {threads} threads");
            assert_eq!(w.state_hash(), run(threads).state_hash());
        }
    }
}

/// The resolved branch programs of `Rules` choose, for every random draw, what the expanded
/// tables' programs choose (first branch of non-zero probability whose cumulative threshold
/// exceeds the draw, else the last such branch, else the first branch), also at parameter
/// values that zero some branches or make one certain.
#[test]
fn resolved_branch_programs_choose_as_the_table_programs() {
    // The built-in tables take the node stage's branch-free path for nodes that are not bulk
    // (collision leaves mover-less nodes, gravity empty ones, as they are): the hashes of the
    // other tests and the committed recording's exact replay check that path.
    assert!(rules(0.5, 0.5, 0.2).loose_identity);
    use gmlg::ruleset::tables::DET;
    for (p_k, p_mu, p_g) in [
        (0.5, 0.34, 0.2),
        (0.0, 1.0, 0.1),
        (1.0, 0.0, 1.0),
        (0.3, 0.7, 0.0),
    ] {
        let r = rules(p_k, p_mu, p_g);
        let fams = [
            (&r.set.collision, &r.collision),
            (&r.set.friction, &r.friction),
            (&r.set.gravity, &r.gravity),
            (&r.set.bond, &r.bond),
            (&r.set.support, &r.support),
        ];
        let key = gmlg::engine::rng::Key::new(3, 0, gmlg::engine::rng::Stage::Node);
        let mut checked = 0;
        for (table, lookup) in fams {
            for (idx, &e) in table.entries.iter().enumerate() {
                if e & DET != 0 {
                    continue;
                }
                for c in 0..20 {
                    let draw = key.draw(c);
                    let (hi, lo) = (draw >> 32, draw & 0xffff_ffff);
                    let prog = &table.prog;
                    let mut off = e as usize;
                    let nb = prog[off] as usize;
                    off += 1;
                    let (mut cum, mut last, mut want) = (0u64, off, None);
                    for _ in 0..nb {
                        let h = prog[off];
                        let (t, n) = (r.thr[(h & 0xffff) as usize], (h >> 16) as u64);
                        if t > 0 {
                            cum += t;
                            last = off;
                            if hi < cum {
                                want = Some(prog[off + 1 + ((lo * n) >> 32) as usize]);
                                break;
                            }
                        }
                        off += 1 + n as usize;
                    }
                    let want = want.unwrap_or_else(|| {
                        let n = (prog[last] >> 16) as u64;
                        prog[last + 1 + ((lo * n) >> 32) as usize]
                    });
                    assert_eq!(r.pick(lookup, idx, key, c), want, "entry {idx}");
                    checked += 1;
                }
            }
        }
        assert!(checked > 1000, "only {checked} random picks checked");
    }
}

/// `gmlg gas --profile`'s table counters: the same on any number of threads, split between
/// the node rules, gravity and bonds, never more draws than lookups; the branch-free path in
/// a dense gas, nothing in an empty world.
#[test]
fn stage_counts_do_not_depend_on_threads_and_split_the_node_pass() {
    let r = rules(0.5, 0.5, 0.2);
    let run = |threads: usize, density: f64| {
        let mut w = World::new(400, 60, true).unwrap();
        let mut stepper = Stepper::new();
        w.fill_random(density, density / 4.0, 5).unwrap();
        pool(threads).install(|| {
            for _ in 0..20 {
                stepper.step(&mut w, &r, 5);
            }
        });
        stepper.profile.counts
    };
    let c = run(1, 0.2);
    assert_eq!(c, run(2, 0.2));
    assert_eq!(c, run(3, 0.2));
    for (name, l) in [("node", c.node), ("gravity", c.gravity), ("bond", c.bond)] {
        assert!(l[0] > 0 && l[1] > 0 && l[1] <= l[0], "{name}: {l:?}");
    }
    // A dense gas takes the branch-free node path from its second update on: every node is
    // looked up in collision and gravity. An empty world looks nothing up.
    let nodes = 400 * 60;
    assert!(
        c.node[0] >= 19 * nodes && c.gravity[0] >= 19 * nodes,
        "{c:?}"
    );
    let empty = run(1, 0.0);
    assert_eq!(
        (empty.node, empty.gravity, empty.bond),
        ([0, 0], [0, 0], [0, 0])
    );
}

#[test]
fn avx512_passes_give_the_scalar_result() {
    // Dense and sparse gases, periodic and walled, lattices whose height is not a multiple of
    // the 64-node (bonds) or 16-node (nodes) chunk, and one below them, several parameter
    // sets and thread counts: the vector passes (what is certain, column by column, then what
    // draws, by the scalar code) must leave the same state and count the same lookups and
    // draws as the scalar stages.
    // (width, height, periodic, density, (p_k, p_mu, p_g), threads)
    type Case = (usize, usize, bool, f64, (f64, f64, f64), usize);
    let cases: [Case; 6] = [
        (400, 130, true, 0.2, (0.5, 0.5, 0.2), 1),
        (400, 130, true, 0.35, (0.9, 0.1, 0.5), 2),
        (97, 70, false, 0.05, (0.5, 0.5, 0.2), 1),
        (50, 13, false, 0.3, (0.2, 0.8, 0.1), 2),
        (66, 200, false, 0.15, (0.5, 0.34, 0.2), 1),
        (130, 90, false, 0.02, (0.5, 0.5, 0.2), 1),
    ];
    for (wd, ht, periodic, density, (pk, pmu, pg), threads) in cases {
        let r = rules(pk, pmu, pg);
        let run = |simd: bool| {
            let mut w = if periodic {
                World::new(wd, ht, true).unwrap()
            } else {
                World::closed_box(wd, ht).unwrap()
            };
            w.fill_random(density, density / 3.0, 11).unwrap();
            if periodic && density > 0.3 {
                // A solid shelf inside a periodic lattice, so that its bulk piles up across
                // the wrapped columns too.
                for i in 0..wd {
                    let k = i * ht + ht / 3;
                    w.node[k] = 0;
                    w.hb[k] = gmlg::engine::world::SOLID;
                }
                w.invalidate();
            }
            let mut stepper = Stepper::new();
            stepper.simd = simd;
            pool(threads).install(|| {
                for _ in 0..25 {
                    stepper.step(&mut w, &r, 11);
                }
            });
            (w, stepper)
        };
        let ((v, vs), (s, ss)) = (run(true), run(false));
        let what = format!("{wd}×{ht} periodic={periodic} density={density}");
        assert!(v.node == s.node && v.hb == s.hb, "{what}: states differ");
        // The support sweep alone: the vector sweep's values against the scalar one's.
        let (bv, lv) = vs.support_values(&v, &r, 11);
        let (bs, ls) = ss.support_values(&s, &r, 11);
        assert!(bv == bs && lv == ls, "{what}: support differs");
        // (A periodic lattice has nothing below its row 0, so nothing is bulk there.)
        let bulk = bs
            .iter()
            .any(|&b| b != 0 && b != gmlg::engine::step::B_LOOSE);
        assert_eq!(bulk, !periodic || density > 0.3, "{what}");
        assert_eq!(vs.profile.counts, ss.profile.counts, "{what}");
        assert!(vs.profile.counts.bond[1] > 0, "{what}: no bond drew");
        assert_eq!(
            (ss.profile.vector_bonds, ss.profile.vector_nodes),
            (0, 0),
            "{what}"
        );
        if gmlg::engine::step::simd_available() {
            // Most bond lookups of a full update are done by the vector pass, and on a dense
            // lattice (movers > nodes/4) most nodes too; a sparse one keeps its branches.
            // (A 64-row chunk that holds a solid node, as the shelf, is done by the scalar code.)
            let c = vs.profile.counts.bond[0];
            let share = if periodic && density > 0.3 { 10 } else { 2 };
            let done = vs.profile.vector_bonds;
            assert!(done * share > c, "{what}: {done} of {c}");
            let nodes = (wd * ht * 25) as u64;
            if density * 6.0 > 0.3 {
                // A small dense closed box is mostly bulk, whose movers draw friction: the
                // vector pass takes about 9 % of the 50×13 box's nodes (more with a support
                // that keeps less of it bulk).
                let share = if periodic { 3 } else { 15 };
                let done = vs.profile.vector_nodes;
                assert!(done * share > nodes, "{what}: {done} of {nodes}");
            } else {
                assert_eq!(vs.profile.vector_nodes, 0, "{what}");
            }
        }
    }
}

#[test]
fn avx512_support_sweep_gives_the_scalar_values_on_stacks() {
    // Stacks of rest particles with holes, fluidized nodes and half-bond rests, on a shelf
    // inside a periodic lattice (its bulk runs across the wrapped columns), on an open
    // lattice without walls (what lies off it counts as solid) and in closed boxes, of odd and
    // even widths: every bulk value of the vector sweep equals the scalar sweep's.
    let r = rules(0.5, 0.5, 0.2);
    for (wd, ht, periodic, walls) in [
        (130, 90, true, false),
        (97, 70, false, false),
        (96, 50, false, false),
        (97, 70, false, true),
        (200, 40, false, true),
    ] {
        let mut w = if walls {
            World::closed_box(wd, ht).unwrap()
        } else {
            World::new(wd, ht, periodic).unwrap()
        };
        // Rows above the shelf (periodic), the floor (walls), or from row 0 (open).
        let lo = if periodic {
            11
        } else if walls {
            1
        } else {
            0
        };
        for i in 0..wd {
            for j in 0..ht {
                let k = i * ht + j;
                if w.hb[k] & gmlg::engine::world::GEOM != 0 {
                    continue;
                }
                if periodic && j == 10 {
                    w.hb[k] = gmlg::engine::world::SOLID;
                } else if j >= lo && j < lo + 29 && (i * 7 + j * 3) % 97 != 0 {
                    w.node[k] = CENTRE | if (i + 2 * j) % 89 == 0 { FLUID } else { 0 };
                    w.hb[k] = if (i + j) % 5 == 0 { 1 << 3 } else { 0 };
                }
            }
        }
        w.invalidate();
        let mut scalar = Stepper::new();
        scalar.simd = false;
        let (bv, lv) = Stepper::new().support_values(&w, &r, 3);
        let (bs, ls) = scalar.support_values(&w, &r, 3);
        let bulk = |i: usize| (0..ht).filter(|&j| bs[i * ht + j] & 3 != 0).count();
        // The outermost columns that can hold particles.
        let (a, b) = if walls { (1, wd - 2) } else { (0, wd - 1) };
        assert!(
            bulk(a) > 5 && bulk(b) > 5,
            "{wd}×{ht}: few bulk nodes at the edges"
        );
        assert!(ls > 0, "{wd}×{ht}: nothing loose");
        let diff = (0..bs.len()).find(|&k| bv[k] != bs[k]);
        assert_eq!(
            diff,
            None,
            "{wd}×{ht}: first difference at (i, j) = {:?}",
            diff.map(|k| (k / ht, k % ht))
        );
        assert_eq!(lv, ls);
    }
}

/// Bond rules may tell a perched node (bulk on the node below and one lower diagonal) from
/// other bulk: on a closed floor, a perched grain at (3, 1) holds a rest particle on its upper
/// half-bond and a grain above heads down at it. With the base rules at p_mu = 1 the mover
/// stops against it (R R); with a rule that sets a perched node's rest particle off, the rest
/// particle leaves as a mover (R A), in the scalar and the vector bond passes alike.
#[test]
fn a_bond_rule_on_perched_nodes_acts_on_perches_only() {
    let params = Params {
        p_k: 0.5,
        p_mu: 1.0,
        p_g: 0.0,
    };
    let set = |name: &str, bond: &str| {
        let d = common::rule_set(
            name,
            &[
                ("support.rules", "support-certain-perch.rules"),
                ("bond.rules", bond),
            ],
        );
        let r = Rules::from_dir(&d, params).unwrap();
        let _ = std::fs::remove_dir_all(d);
        r
    };
    let same = set("perched-same", "bond-perched-same.rules");
    let sets_off = set("perched-sets-off", "bond-perched-sets-off.rules");
    // Y holds a rest particle on its half-bond N (bit 0); X above it a mover heading S (bit 3).
    let run = |rules: &Rules, y: (usize, usize), simd: bool| {
        let mut w = World::new(10, 6, false).unwrap();
        for i in 0..10 {
            w.set_solid(i, 0);
        }
        w.set_state(4, 1, NodeState::new(1 << 6, 0));
        w.set_state(3, 1, NodeState::new(1 << 6, 0));
        w.set_state(y.0, y.1, NodeState::new(0, 1));
        let x = w.neighbour(y.0, y.1, 0).unwrap();
        w.set_state(x.0, x.1, NodeState::new(1 << 3, 0));
        let mut stepper = Stepper::default();
        stepper.simd = simd;
        stepper.step(&mut w, rules, 1);
        (w.state(y.0, y.1), w.state(x.0, x.1))
    };
    for simd in [false, true] {
        // The perch: (3, 1) rests on the floor and on (4, 1), its other diagonal is open.
        let (y, x) = run(&same, (3, 1), simd);
        assert_eq!(
            (y.node, y.hb, x.node, x.hb),
            (0, 1, 0, 1 << 3),
            "{y:?} {x:?}"
        );
        let (y, x) = run(&sets_off, (3, 1), simd);
        assert_eq!(
            (y.node, y.hb, x.node, x.hb),
            (1 << 3, 0, 0, 1 << 3),
            "{y:?} {x:?}"
        );
        // (4, 1) rests on the floor alone: bulk, not perched; both rule sets stop the mover.
        for r in [&same, &sets_off] {
            let (y, x) = run(r, (4, 1), simd);
            assert_eq!(
                (y.node, y.hb, x.node, x.hb),
                (0, 1, 0, 1 << 3),
                "{y:?} {x:?}"
            );
        }
    }
}

/// The random variables (`engine::rng`): each of the 64 bits of a variable is set half the
/// time, the 32-bit uniforms the rules compare have mean ½, and neighbouring addresses
/// (the next counter, the next update, another stage, another seed) are uncorrelated. A key
/// combined with the counter without a mixing step on either side fails the correlations.
#[test]
fn random_variables_are_uniform_and_uncorrelated_across_neighbouring_addresses() {
    use gmlg::engine::rng::{Key, Stage};
    let n = 1u64 << 18;
    let u = |x: u64| (x >> 32) as f64 / 4294967296.0 - 0.5;
    let corr = |a: &dyn Fn(u64) -> u64, b: &dyn Fn(u64) -> u64| {
        (0..n).map(|c| u(a(c)) * u(b(c))).sum::<f64>() / n as f64 * 12.0
    };
    let k = Key::new(5, 100, Stage::Node);
    let mut ones = [0u64; 64];
    let mut mean = 0.0;
    for c in 0..n {
        let x = k.draw(c);
        for (b, o) in ones.iter_mut().enumerate() {
            *o += (x >> b) & 1;
        }
        mean += u(x);
    }
    // 6 standard deviations: a sound hash fails none of these by chance.
    let sd_bit = (n as f64 / 4.0).sqrt();
    for (b, &o) in ones.iter().enumerate() {
        assert!(
            (o as f64 - n as f64 / 2.0).abs() < 6.0 * sd_bit,
            "bit {b}: {o} of {n}"
        );
    }
    let sd = (1.0 / n as f64).sqrt();
    assert!(
        (mean / n as f64).abs() < 6.0 * sd / 12f64.sqrt(),
        "mean {mean}"
    );
    let neighbours: [(&str, Key, u64); 4] = [
        ("next counter", k, 1),
        ("next update", Key::new(5, 101, Stage::Node), 0),
        ("bond stage", Key::new(5, 100, Stage::Bond), 0),
        ("next seed", Key::new(6, 100, Stage::Node), 0),
    ];
    for (what, other, shift) in neighbours {
        let r = corr(&|c| k.draw(c), &|c| other.draw(c + shift));
        assert!(r.abs() < 6.0 * sd, "{what}: correlation {r}");
    }
    // Distinct counters of one stage never give the same variable (a bijection).
    let mut seen: Vec<u64> = (0..n).map(|c| k.draw(c)).collect();
    seen.sort_unstable();
    seen.dedup();
    assert_eq!(seen.len() as u64, n);
}

/// Scheme 3's bit planes: a word's bit-sliced decisions are, lane by lane, the decisions a
/// table engine computes for one lane from the same planes, each against its own threshold;
/// lanes outside `need` are never set; and the comparison stops at the first plane that
/// decides every lane.
#[test]
fn bit_plane_decisions_of_a_word_equal_the_lanes_decisions_against_their_own_thresholds() {
    use gmlg::engine::rng::planes::{BITS, Planes};
    use gmlg::engine::rng::{Key, Stage, splitmix};
    let key = Key::new(9, 3, Stage::Node);
    let mut planes_drawn = 0u64;
    for w in 0..2000u64 {
        let p = Planes::new(key, w, w % 7);
        let need = splitmix(w) | splitmix(w + 1);
        // Per-lane thresholds, some at the ends of the range.
        let t: Vec<u32> = (0..64)
            .map(|l| match (w + l) % 9 {
                0 => 0,
                1 => u32::MAX,
                2 => 1 << 31,
                _ => (splitmix(w * 64 + l) >> 32) as u32,
            })
            .collect();
        let sliced: [u64; BITS as usize] = std::array::from_fn(|b| {
            (0..64).fold(0u64, |m, l| m | ((((t[l] >> (31 - b)) & 1) as u64) << l))
        });
        let (less, drawn) = p.word(need, &sliced);
        assert!(drawn <= BITS);
        planes_drawn += drawn as u64;
        assert_eq!(less & !need, 0, "word {w}: a lane outside need was set");
        for l in 0..64u32 {
            if need >> l & 1 != 0 {
                assert_eq!(
                    less >> l & 1 != 0,
                    p.lane(l, t[l as usize]),
                    "word {w}, lane {l}"
                );
            }
        }
        assert!(!p.lane(0, 0), "U < 0 is never true");
        // A threshold of 1/2 is decided by the first plane alone, 0 by none.
        assert_eq!(p.word_uniform(u64::MAX, 1 << 31), (!p.plane(0), 1));
        assert_eq!(p.word_uniform(u64::MAX, 0), (0, 0));
        // One threshold for all lanes: the same decisions as the sliced form.
        let tu = t[5];
        let uniform: [u64; BITS as usize] =
            std::array::from_fn(|b| 0u64.wrapping_sub(((tu >> (31 - b)) & 1) as u64));
        assert_eq!(p.word_uniform(need, tu).0, p.word(need, &uniform).0);
    }
    // About log2(64) + 1.3 planes for a word of 64 lanes; far fewer than 32.
    let mean = planes_drawn as f64 / 2000.0;
    assert!(mean > 4.0 && mean < 10.0, "mean planes per word {mean}");
}

/// A bit-plane decision [U < t] is true with probability t / 2^32: the share of set lanes
/// over many words within 6 standard deviations, at 0.15, just under 1/2 (every lower bit of
/// the threshold set: the longest comparisons) and 0.999.
#[test]
fn bit_plane_decisions_hold_with_their_thresholds_probability() {
    use gmlg::engine::rng::planes::Planes;
    use gmlg::engine::rng::{Key, Stage};
    let key = Key::new(2, 40, Stage::Bond);
    for p in [0.15f64, 0.5 - 1.0 / 4294967296.0, 0.999] {
        let t = (p * 4294967296.0) as u32;
        let words = 20_000u64;
        let set: u64 = (0..words)
            .map(|w| {
                Planes::new(key, w, 5)
                    .word_uniform(u64::MAX, t)
                    .0
                    .count_ones() as u64
            })
            .sum();
        let n = (words * 64) as f64;
        let share = set as f64 / n;
        let sd = (p * (1.0 - p) / n).sqrt();
        assert!((share - p).abs() < 6.0 * sd, "p {p}: share {share}");
    }
}

/// At heights whose column-major planes alias in the cache (multiples of 1 024) an update's
/// support sweep runs on a padded copy of the planes; its values are those of the unpadded
/// sweep (`support_now`), by column strips (W ≥ 64) and row by row, periodic and closed, on a
/// lattice with a packed bottom layer (bulk and loose nodes both present).
#[test]
fn the_padded_support_sweep_gives_the_unpadded_values_at_heights_that_alias() {
    use gmlg::engine::step::{B_BULK, B_LOOSE, remembered_support, support_now};
    let rules = Rules::builtin(Params::default()).unwrap();
    for (w, h, periodic) in [
        (64, 1024, true),
        (70, 1024, false),
        (12, 2048, true),
        (9, 1024, false),
    ] {
        let mut world = if periodic {
            World::new(w, h, true)
        } else {
            World::closed_box(w, h)
        }
        .unwrap();
        world.fill_random(0.02, 0.2, 7).unwrap();
        // A solid floor (the periodic lattice has none) and a packed layer with holes above
        // it: pockets, perches and loose grains.
        for i in 0..w {
            world.node[i * h] = 0;
            world.hb[i * h] = gmlg::engine::world::SOLID;
        }
        for i in 0..w {
            for j in 1..300 {
                let k = i * h + j;
                if world.hb[k] & gmlg::engine::world::GEOM == 0 && (i * 7 + j * 3) % 11 != 0 {
                    world.node[k] |= CENTRE;
                }
            }
        }
        let mut stepper = Stepper::new();
        for _ in 0..3 {
            stepper.step(&mut world, &rules, 3);
        }
        let (stepped, _) = remembered_support(&world).expect("current after a step");
        let (fresh, _) = support_now(&world, &rules, 3);
        assert!(stepped == fresh.as_slice(), "{w}×{h} periodic {periodic}");
        let bulk = fresh.iter().filter(|&&b| b & B_BULK != 0).count();
        let loose = fresh.iter().filter(|&&b| b == B_LOOSE).count();
        assert!(
            bulk >= w && loose > 0,
            "{w}×{h}: {bulk} bulk, {loose} loose"
        );
    }
}
