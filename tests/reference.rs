//! Every entry of the built-in tables against an independent, slow reference written from
//! MODEL.md's principles (maximum mixing, maximum dissipation, exchange, friction, gravity,
//! bond rules, support criteria). The reference filters all 8192 candidate outcomes by the
//! stated properties instead of constructing them, so it shares no code with the expander.

use gmlg::ruleset::lattice::*;
use gmlg::ruleset::tables::INVALID;
use gmlg::ruleset::{FamilyTable, TableSet};
use std::collections::BTreeMap;

/// Entries where the rule files deliberately differ from the principles: (family, input
/// notation, reason). The test skips them and prints them, so every deviation is named.
const DEVIATIONS: &[(&str, &str, &str)] = &[
    (
        "bond",
        "M R bulk(Y)",
        "MODEL.md §5.4 sets the rest particle off with 1-p_mu; rules/bond.rules (case set_off) uses p_k*p_g: the impact must be elastic and give the held grain a gravity-scale push; at the literal rate friction survivors empty the pile from below and low p_mu gives a flat layer (docs/CALIBRATION.md, rounds 2 and 12)",
    ),
    (
        "bond",
        "R M bulk(X)",
        "the X↔Y image of the set_off deviation above",
    ),
    (
        "bond",
        "M W",
        "MODEL.md §5.2 stops a mover against solid geometry with p_mu and bounces it back with 1-p_mu; rules/bond.rules (case wall) always stops it (the momentum goes into the wall): at low p_mu the bouncing movers keep a silo's pile fluidized and its angle of repose fell to 26-27° at p_mu 0.1, below the paper's 30° floor (docs/CALIBRATION.md, round 9)",
    ),
    (
        "bond",
        "M R false false",
        "MODEL.md §5.4 exchanges a mover and a rest particle of a node that is not bulk; rules/bond.rules (case exchange) does so with p_k and stops both with 1-p_k, which does not conserve momentum: an inelastic impact on an unsupported, packed grain; without it a loose packed region is a lossless Newton's cradle and the pile fails in system-size slabs (docs/CALIBRATION.md, round 12)",
    ),
    (
        "bond",
        "M R true false",
        "the exchange deviation above, X bulk",
    ),
    (
        "bond",
        "R M false false",
        "the X↔Y image of the exchange deviation",
    ),
    (
        "bond",
        "R M false true",
        "the X↔Y image of the exchange deviation, Y bulk",
    ),
];

/// Cases the paper does not have, each with its reason: the reference below models them as
/// the rule files state them (so they are checked, not skipped), and they are named here.
const EXTENSIONS: &[(&str, &str, &str)] = &[
    (
        "gravity",
        "a lone falling grain over an occupied node at a perch: lands with p_mu, else rolls toward the open side (land_roll)",
        "the paper's friction where a falling grain touches the surface; without it a grain stops at its first contact whatever p_mu and grains stick at the summit (docs/CALIBRATION.md, round 12)",
    ),
    (
        "gravity",
        "a lone falling grain over an occupied node in a pocket: trapped with p_mu, else sent back up along either upper diagonal (land_pocket)",
        "the paper reads friction as the probability for a grain to get trapped in a local surface minimum (docs/CALIBRATION.md, round 12)",
    ),
    (
        "friction",
        "a lone mover arriving at a perched bulk node disturbs it whether it stops or passes (perch_impact_*)",
        "a perched grain is in a marginal equilibrium that any impact breaks; with it small flows reach the rim at large L (docs/CALIBRATION.md, round 12)",
    ),
];

type Dist = BTreeMap<u32, f64>;

const POINTS: [[f64; 3]; 3] = [[0.3, 0.6, 0.2], [0.85, 0.15, 0.7], [0.5, 0.5, 0.1]];

fn table_dist(set: &TableSet, t: &FamilyTable, idx: usize, x: [f64; 3]) -> Option<Dist> {
    let e = t.entries[idx];
    if e == INVALID {
        return None;
    }
    let mut d = Dist::new();
    for (id, outs) in t.branches(e) {
        let p = set.exprs[id as usize].eval(x);
        for o in &outs {
            *d.entry(*o).or_default() += p / outs.len() as f64;
        }
    }
    d.retain(|_, p| *p > 1e-15);
    Some(d)
}

fn uniform(states: &[u32], p: f64, d: &mut Dist) {
    for s in states {
        *d.entry(*s).or_default() += p / states.len() as f64;
    }
}

fn st(node: u8, hb: u8) -> NodeState {
    NodeState::new(node, hb)
}

fn all_states() -> impl Iterator<Item = NodeState> {
    (0..8192).map(NodeState::from_index)
}

/// Exchange by filtering: same movers; the blocked half-bonds emptied; the blocked movers
/// rest at the centre (one, if it was free) and on the half-bonds they arrived through.
fn ref_exchange(s: NodeState) -> Vec<u32> {
    let b = s.movers() & s.hb;
    let kept = s.hb & !b;
    let arrivals: u8 = (0..6)
        .filter(|d| b & (1 << d) != 0)
        .map(|d| 1u8 << opp(d))
        .fold(0, |a, x| a | x);
    all_states()
        .filter(|o| {
            o.movers() == s.movers()
                && o.hb & kept == kept
                && (o.hb & !kept) & !arrivals == 0
                && o.mass() == s.mass()
                && (s.centre() || o.centre())
                && o.valid_departing()
        })
        .map(|o| o.encode(false))
        .collect()
}

fn ref_elastic(s: NodeState) -> Vec<u32> {
    let allowed: Vec<NodeState> = all_states()
        .filter(|o| {
            o.hb == s.hb
                && o.centre() == s.centre()
                && o.kinetic() == s.kinetic()
                && o.momentum() == s.momentum()
                && o.valid_departing()
        })
        .collect();
    let pick: Vec<u32> = if allowed.len() >= 2 {
        allowed
            .iter()
            .filter(|o| **o != s)
            .map(|o| o.encode(false))
            .collect()
    } else {
        allowed.iter().map(|o| o.encode(false)).collect()
    };
    if pick.is_empty() {
        ref_exchange(s)
    } else {
        pick
    }
}

fn ref_inelastic(s: NodeState) -> Vec<u32> {
    // Outcomes that keep mass and momentum, keep every rest particle, add rest particles only
    // at the centre (which must be used when free) and on arrival half-bonds of movers that
    // do not continue; of those, the ones with the fewest movers.
    let cands: Vec<NodeState> = all_states()
        .filter(|o| {
            let stopped = s.movers() & !o.movers();
            let arrivals: u8 = (0..6)
                .filter(|d| stopped & (1 << d) != 0)
                .map(|d| 1u8 << opp(d))
                .fold(0, |a, x| a | x);
            let new_hb = o.hb & !s.hb;
            o.mass() == s.mass()
                && o.momentum() == s.momentum()
                && o.hb & s.hb == s.hb
                && (!s.centre() || o.centre())
                && new_hb & !arrivals == 0
                && (s.centre() || o.kinetic() == s.kinetic() || o.centre())
                && o.valid_departing()
        })
        .collect();
    match cands.iter().map(|o| o.kinetic()).min() {
        Some(k) => cands
            .iter()
            .filter(|o| o.kinetic() == k)
            .map(|o| o.encode(false))
            .collect(),
        None => ref_exchange(s),
    }
}

fn ref_collision(s: NodeState, x: [f64; 3]) -> Dist {
    let mut d = Dist::new();
    uniform(&ref_elastic(s), x[0], &mut d);
    uniform(&ref_inelastic(s), 1.0 - x[0], &mut d);
    d.retain(|_, p| *p > 1e-15);
    d
}

/// Friction: each mover independently stops (p_mu) or keeps going (1 − p_mu, fluidizing).
fn ref_friction(s: NodeState, x: [f64; 3]) -> Dist {
    let m = s.movers();
    let mut d = Dist::new();
    for stop in 0u8..64 {
        if stop & !m != 0 {
            continue;
        }
        let k = stop.count_ones() as i32;
        let n = m.count_ones() as i32;
        let p = x[1].powi(k) * (1.0 - x[1]).powi(n - k);
        let fl = stop != m;
        let arrivals: u8 = (0..6)
            .filter(|d| stop & (1 << d) != 0)
            .map(|d| 1u8 << opp(d))
            .fold(0, |a, x| a | x);
        let outs: Vec<u32> = all_states()
            .filter(|o| {
                o.movers() == m & !stop
                    && o.hb & s.hb == s.hb
                    && (o.hb & !s.hb) & !arrivals == 0
                    && o.mass() == s.mass()
                    && (!s.centre() || o.centre())
                    && (s.centre() || stop == 0 || o.centre())
            })
            .map(|o| o.encode(fl))
            .collect();
        uniform(&outs, p, &mut d);
    }
    d.retain(|_, p| *p > 1e-15);
    d
}

/// Gravity (MODEL.md §5.3, with the choices of rules/gravity.rules): each upward mover turns
/// into its downward mirror with p_g, each down-diagonal turns down with p_g, applied in
/// direction order where the target half-bond is free; then one rest particle falls (node
/// below empty) or rolls toward an unsupported lower side, with p_g.
fn ref_gravity(s: NodeState, ctx: u8, x: [f64; 3]) -> Dist {
    let target = |d: usize| -> Option<usize> {
        match d {
            0 => Some(3),
            1 => Some(2),
            5 => Some(4),
            2 | 4 => Some(3),
            _ => None,
        }
    };
    let g = x[2];
    // A lone falling grain (nothing else in the node) over an occupied node: at a perch
    // (one lower diagonal supports) it lands with p_mu, else rolls toward the open side; in
    // a pocket (both support) it is trapped with p_mu, else sent back up along either upper
    // diagonal (gravity.rules, cases land_roll and land_pocket).
    if s.node == 1 << 3 && s.hb == 0 && ctx & CTX_EMPTY_S == 0 {
        let (se, sw) = (ctx & CTX_SUP_SE != 0, ctx & CTX_SUP_SW != 0);
        let mu = x[1];
        let mut d = Dist::new();
        let mut put = |node: u8, p: f64| *d.entry(st(node, 0).encode(false)).or_default() += p;
        match (se, sw) {
            (false, true) => {
                put(1 << 3, mu);
                put(1 << 2, 1.0 - mu);
            }
            (true, false) => {
                put(1 << 3, mu);
                put(1 << 4, 1.0 - mu);
            }
            (true, true) => {
                put(1 << 3, mu);
                put(1 << 1, (1.0 - mu) / 2.0);
                put(1 << 5, (1.0 - mu) / 2.0);
            }
            (false, false) => put(1 << 3, 1.0),
        }
        return d;
    }
    let movers: Vec<usize> = (0..6).filter(|d| s.node & (1 << d) != 0).collect();
    let mut after_movers: Vec<(NodeState, f64)> = Vec::new();
    for mask in 0u32..(1 << movers.len()) {
        let mut p = 1.0;
        let mut cur = s;
        for (k, &d) in movers.iter().enumerate() {
            let turns = mask & (1 << k) != 0;
            match target(d) {
                Some(t) => {
                    p *= if turns { g } else { 1.0 - g };
                    if turns && cur.node & (1 << t) == 0 && cur.hb & (1 << t) == 0 {
                        cur = st((cur.node & !(1 << d)) | (1 << t), cur.hb);
                    }
                }
                None => {
                    if turns {
                        p = 0.0;
                    }
                }
            }
        }
        if p > 0.0 {
            after_movers.push((cur, p));
        }
    }
    let mut d = Dist::new();
    for (s1, p1) in after_movers {
        let rests = s1.rest();
        let dirs: Vec<usize> = if rests == 0 {
            vec![]
        } else if ctx & CTX_EMPTY_S != 0 {
            vec![3]
        } else {
            let mut v = vec![];
            if ctx & CTX_SUP_SE == 0 {
                v.push(2);
            }
            if ctx & CTX_SUP_SW == 0 {
                v.push(4);
            }
            v
        };
        if dirs.is_empty() {
            *d.entry(s1.encode(false)).or_default() += p1;
            continue;
        }
        // Every way of turning one rest particle into a mover along one of `dirs`.
        let mut outs: Vec<u32> = Vec::new();
        for &dd in &dirs {
            let mut here: Vec<u32> = all_states()
                .filter(|o| {
                    o.mass() == s1.mass()
                        && o.movers() == s1.movers() | (1 << dd)
                        && s1.node & (1 << dd) == 0
                        && o.rest() + 1 == s1.rest()
                        && (o.hb & !s1.hb) == 0
                        && (o.node & CENTRE) <= (s1.node & CENTRE)
                        && o.valid_departing()
                })
                .map(|o| o.encode(false))
                .collect();
            if here.is_empty() {
                here.push(s1.encode(false));
            }
            for h in here {
                if !outs.contains(&h) {
                    outs.push(h);
                }
            }
        }
        uniform(&outs, p1 * g, &mut d);
        *d.entry(s1.encode(false)).or_default() += p1 * (1.0 - g);
    }
    d.retain(|_, p| *p > 1e-15);
    d
}

fn compare(family: &str, input: String, got: Option<Dist>, want: Dist) -> Option<String> {
    if DEVIATIONS
        .iter()
        .any(|(f, i, _)| *f == family && *i == input)
    {
        return None;
    }
    let got = got.expect("valid input has an entry");
    let keys: std::collections::BTreeSet<u32> = got.keys().chain(want.keys()).copied().collect();
    for k in keys {
        let (a, b) = (
            got.get(&k).copied().unwrap_or(0.0),
            want.get(&k).copied().unwrap_or(0.0),
        );
        if (a - b).abs() > 1e-9 {
            return Some(format!(
                "{family} {input}: outcome {k:#x} table {a} reference {b}; table {got:?} reference {want:?}"
            ));
        }
    }
    None
}

#[test]
fn deviations_are_named_with_reasons() {
    for (f, i, why) in DEVIATIONS {
        assert!(!why.is_empty(), "{f} {i} deviates without a reason");
        println!("deliberate deviation: {f} '{i}': {why}");
    }
    for (f, what, why) in EXTENSIONS {
        assert!(!why.is_empty(), "{f}: {what} without a reason");
        println!("extension: {f}: {what}: {why}");
    }
}

#[test]
fn collision_and_friction_tables_match_principles() {
    let set = gmlg::engine::builtin::tables();
    let mut errs = Vec::new();
    let mut checked = 0;
    for i in 0..NODE_INPUTS {
        let s = NodeState::from_index(i);
        let valid = s.valid_arrived();
        assert_eq!(
            valid,
            set.collision.entries[i] != INVALID,
            "validity of {}",
            s.notation()
        );
        if !valid {
            continue;
        }
        for x in POINTS {
            errs.extend(compare(
                "collision",
                s.notation(),
                table_dist(set, &set.collision, i, x),
                ref_collision(s, x),
            ));
            let fi = set.friction.ctx_index(0) * NODE_INPUTS + i;
            errs.extend(compare(
                "friction",
                s.notation(),
                table_dist(set, &set.friction, fi, x),
                ref_friction(s, x),
            ));
            checked += 1;
        }
    }
    assert!(checked > 4000);
    assert!(
        errs.is_empty(),
        "{} mismatches, first: {}",
        errs.len(),
        errs[0]
    );
}

#[test]
fn gravity_table_matches_principles() {
    let set = gmlg::engine::builtin::tables();
    let mut errs = Vec::new();
    for ctx in 0u8..16 {
        if !ctx_possible(ctx) {
            continue;
        }
        for i in 0..NODE_INPUTS {
            let s = NodeState::from_index(i);
            let idx = set.gravity.ctx_index(ctx) * NODE_INPUTS + i;
            if !s.valid_departing() {
                assert_eq!(set.gravity.entries[idx], INVALID);
                continue;
            }
            let x = POINTS[(i + ctx as usize) % 3];
            errs.extend(compare(
                "gravity",
                format!("{} ctx {ctx}", s.notation()),
                table_dist(set, &set.gravity, idx, x),
                ref_gravity(s, ctx, x),
            ));
        }
    }
    assert!(
        errs.is_empty(),
        "{} mismatches, first: {}",
        errs.len(),
        errs[0]
    );
}

#[test]
fn bond_table_matches_model() {
    let set = gmlg::engine::builtin::tables();
    for i in 0..BOND_INPUTS {
        let (xs, ys, kx, ky) = bond_from_index(i);
        let (bx, by) = (kx != 0, ky != 0);
        for x in POINTS {
            let (pk, pmu) = (x[0], x[1]);
            let mut want = Dist::new();
            let mut put = |a: u8, b: u8, fx: bool, fy: bool, p: f64| {
                *want.entry(bond_out(a, b, fx, fy)).or_default() += p
            };
            match (xs, ys) {
                (SIDE_EMPTY, SIDE_EMPTY)
                | (SIDE_R, SIDE_EMPTY)
                | (SIDE_EMPTY, SIDE_R)
                | (SIDE_R, SIDE_R) => put(xs, ys, false, false, 1.0),
                (SIDE_EMPTY, SIDE_W) | (SIDE_R, SIDE_W) => put(xs, SIDE_W, false, false, 1.0),
                (SIDE_M, SIDE_EMPTY) => put(SIDE_EMPTY, SIDE_A, false, false, 1.0),
                (SIDE_EMPTY, SIDE_M) => put(SIDE_A, SIDE_EMPTY, false, false, 1.0),
                (SIDE_M, SIDE_M) => {
                    put(SIDE_A, SIDE_A, false, false, pk);
                    put(SIDE_R, SIDE_R, false, false, 1.0 - pk);
                }
                (SIDE_M, SIDE_R) if by => {
                    put(SIDE_R, SIDE_R, false, false, pmu);
                    put(SIDE_R, SIDE_A, false, true, 1.0 - pmu);
                }
                (SIDE_M, SIDE_R) => put(SIDE_R, SIDE_A, false, false, 1.0),
                (SIDE_R, SIDE_M) if bx => {
                    put(SIDE_R, SIDE_R, false, false, pmu);
                    put(SIDE_A, SIDE_R, true, false, 1.0 - pmu);
                }
                (SIDE_R, SIDE_M) => put(SIDE_A, SIDE_R, false, false, 1.0),
                (SIDE_M, SIDE_W) => {
                    put(SIDE_R, SIDE_W, false, false, pmu);
                    put(SIDE_A, SIDE_W, false, false, 1.0 - pmu);
                }
                _ => unreachable!(),
            }
            want.retain(|_, p| *p > 1e-15);
            let mut input = format!(
                "{} {}",
                BOND_IN_NAMES[xs as usize], BOND_IN_NAMES[ys as usize]
            );
            if xs == SIDE_M && ys == SIDE_R && by {
                input.push_str(" bulk(Y)");
            } else if xs == SIDE_R && ys == SIDE_M && bx {
                input.push_str(" bulk(X)");
            } else if xs == SIDE_M && ys == SIDE_W {
                // The wall case, whatever the nodes' bulk flags.
            } else {
                input.push_str(&format!(" {bx} {by}"));
            }
            if let Some(e) = compare("bond", input, table_dist(set, &set.bond, i, x), want) {
                panic!("{e}");
            }
        }
    }
}

/// The support criteria as `rules/support.rules` states them (a calibrated choice, see
/// docs/CALIBRATION.md): pocket (both lower diagonals firm) → bulk; undisturbed, resting on a
/// strong node below, one firm diagonal and no bulk on the other → perched; else loose (a
/// fluidized contact is no support). A fluidized flag persists with 1 − p_g per update.
#[test]
fn support_table_matches_model() {
    let set = gmlg::engine::builtin::tables();
    for x in POINTS {
        let want = 1.0 - x[2];
        let got = set.exprs[set.persist as usize].eval(x);
        assert!((got - want).abs() < 1e-12, "persist at {x:?}: {got}");
    }
    let mut checked = 0;
    for i in 0..SUPPORT_INPUTS {
        let Some((fluid, se, s, sw)) = support_from_index(i) else {
            assert_eq!(set.support.entries[i], INVALID);
            continue;
        };
        let name = |c: u8| CLASS_NAMES[c as usize];
        let firm = |c: u8| matches!(name(c), "solid" | "bulk" | "perched");
        let strong = |c: u8| matches!(name(c), "solid" | "bulk");
        // The outcome: 1 bulk, 2 perched, 0 loose.
        let want: u32 = if firm(se) && firm(sw) {
            1
        } else if !fluid
            && strong(s)
            && (firm(se) && name(sw) == "none" || firm(sw) && name(se) == "none")
        {
            2
        } else {
            0
        };
        let what = format!(
            "support fluid={fluid} SE={} S={} SW={}",
            name(se),
            name(s),
            name(sw)
        );
        for x in POINTS {
            let d = table_dist(set, &set.support, i, x).expect("entry");
            assert_eq!(d.len(), 1, "{what} is probabilistic at {x:?}: {d:?}");
            assert_eq!(*d.keys().next().unwrap(), want, "{what}");
        }
        checked += 1;
    }
    assert_eq!(checked, 2 * 6 * 6 * 6);
}

#[test]
fn paper_figure_cases_are_in_the_tables() {
    let set = gmlg::engine::builtin::tables();
    let x = [0.4, 0.5, 0.1];
    let idx = |s: &str| -> usize {
        let mut n = NodeState::new(0, 0);
        for t in s.split_whitespace() {
            if t == "o" {
                n.node |= CENTRE;
            } else if let Some(d) = t.strip_prefix('r').and_then(dir_from_name) {
                n.hb |= 1 << d;
            } else {
                n.node |= 1 << dir_from_name(t).unwrap();
            }
        }
        n.index()
    };
    // Fig. 1(a): the two rotated pairs at p_k/2 each, the stopped pair with 1 − p_k.
    let d = table_dist(set, &set.collision, idx("N S"), x).unwrap();
    assert_eq!(d.len(), 4);
    assert!((d[&st(0b10010, 0).encode(false)] - 0.2).abs() < 1e-12); // NE SW
    assert!((d[&st(0b100100, 0).encode(false)] - 0.2).abs() < 1e-12); // SE NW
    let stopped: f64 = d
        .iter()
        .filter(|(k, _)| *k & 0x3f == 0)
        .map(|(_, p)| p)
        .sum();
    assert!((stopped - 0.6).abs() < 1e-12);
    // Fig. 1(b): one pair blocked, the other with p_k.
    let d = table_dist(set, &set.collision, idx("N S rNE"), x).unwrap();
    assert!((d[&st(0b100100, 0b10).encode(false)] - 0.4).abs() < 1e-12);
    // Fig. 1(c): both blocked, pass-through with p_k.
    let d = table_dist(set, &set.collision, idx("N S rNE rNW"), x).unwrap();
    assert!((d[&st(0b1001, 0b100010).encode(false)] - 0.4).abs() < 1e-12);
}

#[test]
fn the_named_wall_deviation_is_what_the_rules_say() {
    let set = gmlg::engine::builtin::tables();
    let mut seen = 0;
    for i in 0..BOND_INPUTS {
        let (xs, ys, _, _) = bond_from_index(i);
        if (xs, ys) != (SIDE_M, SIDE_W) {
            continue;
        }
        for x in POINTS {
            let Some(d) = table_dist(set, &set.bond, i, x) else {
                continue;
            };
            seen += 1;
            assert_eq!(d.len(), 1, "{d:?}");
            assert!((d[&bond_out(SIDE_R, SIDE_W, false, false)] - 1.0).abs() < 1e-12);
        }
    }
    assert!(seen > 0, "no valid mover-against-wall input");
}

#[test]
fn the_named_bond_deviation_is_what_the_rules_say() {
    let set = gmlg::engine::builtin::tables();
    for x in POINTS {
        let s = x[0] * x[2];
        let d = table_dist(set, &set.bond, bond_index(SIDE_M, SIDE_R, 0, 1), x).unwrap();
        assert!((d[&bond_out(SIDE_R, SIDE_R, false, false)] - (1.0 - s)).abs() < 1e-12);
        assert!((d[&bond_out(SIDE_R, SIDE_A, false, true)] - s).abs() < 1e-12);
        let d = table_dist(set, &set.bond, bond_index(SIDE_R, SIDE_M, 1, 0), x).unwrap();
        assert!((d[&bond_out(SIDE_A, SIDE_R, true, false)] - s).abs() < 1e-12);
    }
}

#[test]
fn the_named_exchange_deviation_is_what_the_rules_say() {
    let set = gmlg::engine::builtin::tables();
    for x in POINTS {
        for bx in 0..N_BOND_KINDS as u8 {
            let d = table_dist(set, &set.bond, bond_index(SIDE_M, SIDE_R, bx, 0), x).unwrap();
            assert_eq!(d.len(), 2, "{d:?}");
            assert!((d[&bond_out(SIDE_R, SIDE_A, false, false)] - x[0]).abs() < 1e-12);
            assert!((d[&bond_out(SIDE_R, SIDE_R, false, false)] - (1.0 - x[0])).abs() < 1e-12);
            let d = table_dist(set, &set.bond, bond_index(SIDE_R, SIDE_M, 0, bx), x).unwrap();
            assert!((d[&bond_out(SIDE_A, SIDE_R, false, false)] - x[0]).abs() < 1e-12);
        }
    }
}

/// The friction rules' one context-dependent case: a lone mover arriving at a perched bulk
/// node (one lower diagonal supports, the other does not) stops with p_mu or passes, as Fig. 2
/// says, and disturbs the node either way. Everywhere else the table is Fig. 2's.
#[test]
fn friction_at_a_perched_node_disturbs_it_whether_the_mover_stops_or_passes() {
    let set = gmlg::engine::builtin::tables();
    let mut perched = 0;
    for ctx in [0, CTX_SUP_SE, CTX_SUP_SW, CTX_SUP_SE | CTX_SUP_SW] {
        let perch = (ctx == CTX_SUP_SE) || (ctx == CTX_SUP_SW);
        for i in 0..NODE_INPUTS {
            let s = NodeState::from_index(i);
            if !s.valid_arrived() {
                continue;
            }
            let fi = set.friction.ctx_index(ctx) * NODE_INPUTS + i;
            for x in POINTS {
                let mut want = ref_friction(s, x);
                if perch && s.movers().count_ones() == 1 {
                    want = want
                        .into_iter()
                        .map(|(k, p)| (k | OUT_FLUIDIZE, p))
                        .collect();
                    perched += 1;
                }
                if let Some(e) = compare(
                    "friction",
                    format!("{} ctx {ctx}", s.notation()),
                    table_dist(set, &set.friction, fi, x),
                    want,
                ) {
                    panic!("{e}");
                }
            }
        }
    }
    assert!(perched > 0);
}
