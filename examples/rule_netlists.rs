//! Rule circuits for the bit-sliced engine (issue 20, ARCHITECTURE.md "Rule circuits"): how
//! large they are in three forms, and whether the smallest is right.
//!
//!     cargo run --release --no-default-features --example rule_netlists
//!
//! 1. Friction's each-rule as a BDD in factored form, one stop decision bit per mover direction
//!    as an input (scheme 3's reading of an each-rule), against the flattened products the
//!    built-in circuit holds. Inputs: the 13 bits of a node input (node byte, half-bond rests)
//!    and 6 stop bits (bits of absent movers must not matter, so every one of the 64 vectors is
//!    a care point); the outcome number picks among the placements of the stopped movers
//!    (`principles::place`, equally likely). Movers that keep going fluidize the node. This is
//!    the each-rule alone (rules/friction.rules without its perch cases).
//! 2. Friction, gravity, the bond and collision's `derive elastic` written as multi-level logic
//!    from the rules' structure: netlists of and / or / and-not / xor / not gates over bit
//!    planes, per mover direction as the rule files are, each checked exhaustively against the
//!    table (the built-in one; for the elastic half, the built-in files with collision.rules
//!    reduced to `derive elastic`) — on every input and context,
//!    the distribution of outcomes over the decision planes (Bernoulli [U < p], scheme 3) and
//!    the choice planes (a one-hot pick, uniform over what the rule's alternatives allow)
//!    equals the table's, at three parameter sets. The choice planes are inputs here: drawing
//!    them is the engine's categorical choice, not counted in the gates.

use gmlg::ruleset::circuit::{CarePoint, Circuit};
use gmlg::ruleset::expand::principles::place;
use gmlg::ruleset::lattice::{
    BOND_INPUTS, BULK_KINDS, CENTRE, CTX_SUP_SE, CTX_SUP_SW, NODE_INPUTS, NodeState, OUT_FLUIDIZE,
    SIDE_M, SIDE_R, SIDE_W, bond_from_index, bond_out, momentum_of, opp,
};
use gmlg::ruleset::tables::{DET, FamilyTable, INVALID, TableSet, context_value};
use std::collections::HashMap;

fn main() {
    let mut points = Vec::new();
    let mut max_pick = 1;
    for x in 0..NODE_INPUTS {
        let s = NodeState::from_index(x);
        if !s.valid_arrived() {
            continue;
        }
        for stops in 0..64u8 {
            let st = stops & s.movers();
            let kept = s.movers() & !st;
            let placed = place(s, st);
            if placed.is_empty() {
                continue; // no room to stop these movers: the each-rule leaves it out too
            }
            max_pick = max_pick.max(placed.len());
            for (o, p) in placed.iter().enumerate() {
                points.push(CarePoint {
                    input: (x | (stops as usize) << 13) as u32,
                    branch: 0,
                    pick: o as u32,
                    code: p.encode(kept != 0),
                });
            }
        }
    }
    let pick_bits = (usize::BITS - (max_pick - 1).leading_zeros()) as u8;
    let c = Circuit::synthesize_points(19, 0, pick_bits, &points);
    println!(
        "factored each-rule: {} care points, {} variables, {} nodes, {} word operations, depth {}",
        points.len(),
        c.n_vars(),
        c.nodes.len(),
        c.operations(),
        c.depth()
    );
    let f = &gmlg::engine::builtin::tables().friction;
    let flat = &gmlg::engine::builtin::circuits()[1];
    println!(
        "built-in friction (flattened products, perch cases included): {} care points, {} nodes, {} word operations",
        Circuit::care_points(f),
        flat.nodes.len(),
        flat.operations()
    );
    measure(
        "friction (the each-rule per direction and the perch cases): 64 sites, given the 6 stop planes and the 6 centre-choice planes",
        "friction",
        structural_friction,
        check_friction,
        &[[0.5, 0.2, 0.15], [0.5, 0.5, 0.15], [0.5, 0.9, 0.15]],
    );
    measure(
        "gravity (the movers pass's turns and landings, then the rest pass's releases): 64 sites, given the decision and choice planes",
        "gravity",
        structural_gravity,
        check_gravity,
        &[[0.5, 0.2, 0.15], [0.5, 0.5, 0.15], [0.5, 0.9, 0.6]],
    );
    measure(
        "collision, `derive elastic` alone (maximum mixing by momentum class, the exchange when every set is blocked): 64 sites, given a 1/2 plane and the exchange's centre-choice planes",
        "elastic-only collision",
        structural_elastic,
        check_elastic,
        &[[0.5, 0.5, 0.15]],
    );
    measure(
        "bond (its nine cases): 64 bonds, given the decision planes",
        "bond",
        structural_bond,
        check_bond,
        &[[0.5, 0.5, 0.15], [0.2, 0.5, 0.6], [0.9, 0.5, 0.3]],
    );
}

/// Build a family's structural netlist, print its size and check it at each parameter set
/// (p_k, p_mu, p_g); panics on a disagreement.
fn measure(
    what: &str,
    family: &str,
    build: fn(&mut Net) -> Vec<usize>,
    check: fn(&Net, &[usize], [f64; 3]) -> Check,
    params: &[[f64; 3]],
) {
    let mut net = Net::default();
    let outputs = build(&mut net);
    let ops = net.ops(&outputs);
    println!(
        "structural {what}: {ops} word operations ({:.2} per site or bond)",
        ops as f64 / 64.0
    );
    for &p in params {
        let c = check(&net, &outputs, p);
        println!(
            "  against the built-in {family} table at p_k {}, p_mu {}, p_g {}: {} entries, {} lanes, largest difference in an outcome's probability {:.1e}",
            p[0], p[1], p[2], c.entries, c.lanes, c.worst
        );
        assert!(
            c.worst < 1e-9,
            "the structural {family} netlist disagrees with the table"
        );
    }
}

/// A netlist over 64-lane words, hash-consed, with constants folded; every gate is one word
/// operation.
#[derive(Default)]
struct Net {
    gates: Vec<Gate>,
    seen: HashMap<Gate, usize>,
}

#[derive(Clone, Copy, PartialEq, Eq, Hash)]
enum Gate {
    Input(usize),
    Zero,
    And(usize, usize),
    Or(usize, usize),
    /// a and not b
    AndNot(usize, usize),
    Xor(usize, usize),
    Not(usize),
}

impl Net {
    fn add(&mut self, g: Gate) -> usize {
        if let Some(&i) = self.seen.get(&g) {
            return i;
        }
        self.gates.push(g);
        self.seen.insert(g, self.gates.len() - 1);
        self.gates.len() - 1
    }
    fn zero(&mut self) -> usize {
        self.add(Gate::Zero)
    }
    fn is_zero(&self, a: usize) -> bool {
        self.gates[a] == Gate::Zero
    }
    fn and(&mut self, a: usize, b: usize) -> usize {
        if self.is_zero(a) || self.is_zero(b) {
            return self.zero();
        }
        self.add(Gate::And(a.min(b), a.max(b)))
    }
    fn or(&mut self, a: usize, b: usize) -> usize {
        match (self.is_zero(a), self.is_zero(b)) {
            (true, _) => b,
            (_, true) => a,
            _ => self.add(Gate::Or(a.min(b), a.max(b))),
        }
    }
    fn and_not(&mut self, a: usize, b: usize) -> usize {
        match (self.is_zero(a), self.is_zero(b)) {
            (true, _) => self.zero(),
            (_, true) => a,
            _ => self.add(Gate::AndNot(a, b)),
        }
    }
    /// The or of several gates, in order.
    fn or_all(&mut self, xs: &[usize]) -> usize {
        let mut acc = xs[0];
        for &x in &xs[1..] {
            acc = self.or(acc, x);
        }
        acc
    }
    fn not(&mut self, a: usize) -> usize {
        self.add(Gate::Not(a))
    }
    /// The and of several gates, in order.
    fn and_all(&mut self, xs: &[usize]) -> usize {
        let mut acc = xs[0];
        for &x in &xs[1..] {
            acc = self.and(acc, x);
        }
        acc
    }
    fn xor(&mut self, a: usize, b: usize) -> usize {
        self.add(Gate::Xor(a.min(b), a.max(b)))
    }
    /// Gates the outputs depend on.
    fn ops(&self, outputs: &[usize]) -> usize {
        let mut live = vec![false; self.gates.len()];
        let mut stack = outputs.to_vec();
        while let Some(i) = stack.pop() {
            if std::mem::replace(&mut live[i], true) {
                continue;
            }
            match self.gates[i] {
                Gate::And(a, b) | Gate::Or(a, b) | Gate::AndNot(a, b) | Gate::Xor(a, b) => {
                    stack.extend([a, b])
                }
                Gate::Not(a) => stack.push(a),
                _ => {}
            }
        }
        (0..self.gates.len())
            .filter(|&i| live[i] && !matches!(self.gates[i], Gate::Input(_) | Gate::Zero))
            .count()
    }
    fn eval(&self, inputs: &[u64]) -> Vec<u64> {
        let mut v = vec![0u64; self.gates.len()];
        for (i, g) in self.gates.iter().enumerate() {
            v[i] = match *g {
                Gate::Input(k) => inputs[k],
                Gate::Zero => 0,
                Gate::And(a, b) => v[a] & v[b],
                Gate::Or(a, b) => v[a] | v[b],
                Gate::AndNot(a, b) => v[a] & !v[b],
                Gate::Xor(a, b) => v[a] ^ v[b],
                Gate::Not(a) => !v[a],
            };
        }
        v
    }
}

/// One lane of a check: the table entry it stands for (context × inputs + input, or the
/// bond index), the probability of its decisions and choices, and its input planes.
struct Lane<const N: usize> {
    entry: usize,
    weight: f64,
    planes: [bool; N],
}

/// What a check measured.
struct Check {
    entries: usize,
    lanes: usize,
    worst: f64,
}

/// The placement's centre choices for the movers `stoppers` (one-hot, one per stopper) when
/// the centre is free and some mover stops; else the single empty choice.
fn centre_choices(stoppers: u8, centre: bool) -> Vec<u8> {
    if stoppers != 0 && !centre {
        (0..6)
            .filter(|d| stoppers & (1 << d) != 0)
            .map(|d| 1 << d)
            .collect()
    } else {
        vec![0]
    }
}

/// The netlist's gate values for up to 64 lanes, lane l in bit l.
fn eval_lanes<const N: usize>(n: &Net, chunk: &[Lane<N>]) -> Vec<u64> {
    let mut words = [0u64; N];
    for (l, lane) in chunk.iter().enumerate() {
        for (k, &b) in lane.planes.iter().enumerate() {
            words[k] |= (b as u64) << l;
        }
    }
    n.eval(&words)
}

/// A node family's outcome code from its output bits: 6 movers and the centre, 6 half-bonds,
/// and (friction) the flag.
fn node_code(bit: &dyn Fn(usize) -> bool, outputs: usize) -> u32 {
    let node = (0..7).fold(0u32, |a, i| a | (bit(i) as u32) << i);
    let hb = (0..6).fold(0u32, |a, i| a | (bit(7 + i) as u32) << i);
    let fluid = outputs > 13 && bit(13);
    node | hb << 8 | if fluid { OUT_FLUIDIZE } else { 0 }
}

/// The netlist's distribution of outcome codes per table entry (from every lane, weighted)
/// against the table's at `p` (each branch's probability shared equally by its outcomes);
/// every entry of `checked` is compared; the first few disagreements go to stderr.
#[allow(clippy::too_many_arguments)]
fn compare<const N: usize>(
    n: &Net,
    outputs: &[usize],
    lanes: &[Lane<N>],
    f: &FamilyTable,
    ts: &TableSet,
    p: [f64; 3],
    checked: &[usize],
    code: fn(&dyn Fn(usize) -> bool, usize) -> u32,
) -> Check {
    let mut got: HashMap<usize, HashMap<u32, f64>> = HashMap::new();
    for chunk in lanes.chunks(64) {
        let v = eval_lanes(n, chunk);
        for (l, lane) in chunk.iter().enumerate() {
            let bit = |o: usize| (v[outputs[o]] >> l) & 1 != 0;
            *got.entry(lane.entry)
                .or_default()
                .entry(code(&bit, outputs.len()))
                .or_default() += lane.weight;
        }
    }
    let mut worst: f64 = 0.0;
    let mut shown = 0;
    let none = HashMap::new();
    for &entry in checked {
        // An entry no lane reached has an empty distribution: it fails against the table.
        let dist = got.get(&entry).unwrap_or(&none);
        let e = f.entries[entry];
        let mut want: HashMap<u32, f64> = HashMap::new();
        for (expr, outs) in f.branches(e) {
            let q = if e & DET != 0 {
                1.0
            } else {
                ts.exprs[expr as usize].eval(p)
            };
            for o in &outs {
                *want.entry(*o).or_default() += q / outs.len() as f64;
            }
        }
        let mut bad: f64 = 0.0;
        for c in want.keys().chain(dist.keys()) {
            bad = bad.max((want.get(c).unwrap_or(&0.0) - dist.get(c).unwrap_or(&0.0)).abs());
        }
        if bad > 1e-9 && shown < 5 {
            shown += 1;
            eprintln!("  entry {entry}: table {want:?}, netlist {dist:?}");
        }
        worst = worst.max(bad);
    }
    Check {
        entries: checked.len(),
        lanes: lanes.len(),
        worst,
    }
}

/// Input planes of the structural netlist.
const IN_M: usize = 0; // 6 movers
const IN_O: usize = 6; // the centre rest particle
const IN_R: usize = 7; // 6 half-bond rests
const IN_SE: usize = 13; // supported(SE)
const IN_SW: usize = 14; // supported(SW)
const IN_S: usize = 15; // 6 stop decisions [U_d < p_mu]
const IN_C: usize = 21; // 6, one-hot: the stopper that takes the centre if it is free
const N_IN: usize = 27;

/// Friction written from its rules: each arriving mover stops (s_d) or keeps going; stoppers
/// rest on the half-bond they arrived through, except the chosen one (c_d), which takes the
/// centre when it is free; a mover that keeps going fluidizes the node, and so does a lone
/// mover arriving at a perched node (one lower diagonal supports), whatever it does. Outputs:
/// 6 movers, the centre, 6 half-bonds, the flag.
fn structural_friction(n: &mut Net) -> Vec<usize> {
    let input: Vec<usize> = (0..N_IN).map(|k| n.add(Gate::Input(k))).collect();
    let (m, o, r) = (&input[IN_M..IN_M + 6], input[IN_O], &input[IN_R..IN_R + 6]);
    let (s, c) = (&input[IN_S..IN_S + 6], &input[IN_C..IN_C + 6]);
    let stop: Vec<usize> = (0..6).map(|d| n.and(m[d], s[d])).collect();
    let keep: Vec<usize> = (0..6).map(|d| n.and_not(m[d], s[d])).collect();
    let to_centre: Vec<usize> = (0..6).map(|d| n.and_not(c[d], o)).collect();
    let mut out = keep.clone();
    let mut centre = o;
    for &t in &to_centre {
        centre = n.or(centre, t);
    }
    out.push(centre);
    for (k, &rk) in r.iter().enumerate() {
        // A stopper of direction opp(k) arrived through half-bond k.
        let a = opp(k);
        let rests = n.and_not(stop[a], to_centre[a]);
        out.push(n.or(rk, rests));
    }
    let (mut any, mut two) = (m[0], n.zero());
    for &x in &m[1..] {
        let both = n.and(any, x);
        two = n.or(two, both);
        any = n.or(any, x);
    }
    let lone = n.and_not(any, two);
    let perched = n.xor(input[IN_SE], input[IN_SW]);
    let mut fluid = n.and(perched, lone);
    for &k in &keep {
        fluid = n.or(fluid, k);
    }
    out.push(fluid);
    out
}

/// Friction's check: on every input and context, every stop vector weighted by p_mu^k
/// (1 − p_mu)^(n − k) and the centre's stopper uniform over the stoppers.
fn check_friction(n: &Net, outputs: &[usize], p: [f64; 3]) -> Check {
    let ts = gmlg::engine::builtin::tables();
    let f = &ts.friction;
    let mut lanes = Vec::new();
    let mut checked = Vec::new();
    for ci in 0..f.n_ctx as usize {
        let full = context_value(&f.ctx_bits, ci);
        for x in 0..NODE_INPUTS {
            if f.entries[ci * NODE_INPUTS + x] == INVALID {
                continue;
            }
            checked.push(ci * NODE_INPUTS + x);
            let st = NodeState::from_index(x);
            let mv = st.movers();
            for stops in (0..64u8).filter(|s| s & !mv == 0) {
                let k = stops.count_ones() as i32;
                let w = p[1].powi(k) * (1.0 - p[1]).powi(mv.count_ones() as i32 - k);
                let choices = centre_choices(stops, st.centre());
                for &c in &choices {
                    let mut planes = [false; N_IN];
                    for d in 0..6 {
                        planes[IN_M + d] = mv & (1 << d) != 0;
                        planes[IN_R + d] = st.hb & (1 << d) != 0;
                        planes[IN_S + d] = stops & (1 << d) != 0;
                        planes[IN_C + d] = c & (1 << d) != 0;
                    }
                    planes[IN_O] = st.node & CENTRE != 0;
                    planes[IN_SE] = full & CTX_SUP_SE != 0;
                    planes[IN_SW] = full & CTX_SUP_SW != 0;
                    lanes.push(Lane {
                        entry: ci * NODE_INPUTS + x,
                        weight: w / choices.len() as f64,
                        planes,
                    });
                }
            }
        }
    }
    compare(n, outputs, &lanes, f, ts, p, &checked, node_code)
}

/// Input planes of the structural gravity netlist.
const G_M: usize = 0; // 6 movers
const G_O: usize = 6; // the centre
const G_R: usize = 7; // 6 half-bond rests
const G_SE: usize = 13; // supported(SE)
const G_SW: usize = 14; // supported(SW)
const G_E: usize = 15; // empty(S)
const G_T: usize = 16; // 6 turn decisions [U_d < p_g] (N, NE, SE, -, SW, NW)
const G_L: usize = 22; // a lone falling grain lands / is trapped [U < p_mu]
const G_Q: usize = 23; // ... else scattered up NE (0) or NW (1)
const G_F: usize = 24; // a rest particle is released [U < p_g]
const G_D: usize = 25; // ... toward SE (0) or SW (1) when neither lower side supports
const G_X: usize = 26; // 7, one-hot: which rest particle goes (centre, half-bonds 0..5)
const G_IN: usize = 33;

/// Gravity written from its rules (rules/gravity.rules), two passes. Movers: a lone S mover
/// over an occupied node lands with p_mu, else rolls toward the one open lower side or, in a
/// pocket, is scattered up NE or NW; otherwise N, NE, SE, SW, NW turn down (S, SE, S, S, SW)
/// with p_g, in direction order, when the target mover slot and its half-bond are free. Rest:
/// with p_g one rest particle (the one-hot choice) leaves as a mover S over an empty node,
/// toward the only unsupported lower side, or toward either when neither supports, if that
/// mover slot is free. Outputs: 6 movers, the centre, 6 half-bonds.
fn structural_gravity(n: &mut Net) -> Vec<usize> {
    let i: Vec<usize> = (0..G_IN).map(|k| n.add(Gate::Input(k))).collect();
    let (m, o, r) = (&i[G_M..G_M + 6], i[G_O], &i[G_R..G_R + 6]);
    let (se, sw, e) = (i[G_SE], i[G_SW], i[G_E]);
    let t = &i[G_T..G_T + 6];
    let x = &i[G_X..G_X + 7];
    // Movers pass. A lone S mover: nothing else in the node.
    let mut others = o;
    for (d, &md) in m.iter().enumerate() {
        if d != 3 {
            others = n.or(others, md);
        }
    }
    for &rk in r {
        others = n.or(others, rk);
    }
    let lone_s = n.and_not(m[3], others);
    let lone_over = n.and_not(lone_s, e);
    let both = n.and(se, sw);
    let one_side = n.xor(se, sw);
    let falls_on = n.and_not(lone_over, i[G_L]); // not trapped
    let rolls = n.and(falls_on, one_side);
    let roll_se = n.and(rolls, sw); // SW supports: roll toward SE
    let roll_sw = n.and(rolls, se);
    let scatter = n.and(falls_on, both);
    let up_nw = n.and(scatter, i[G_Q]);
    let up_ne = n.and_not(scatter, i[G_Q]);
    let cased = lone_over;
    // Each-rules, where no case applies, in direction order.
    let mut mv: Vec<usize> = m.to_vec();
    for (from, to) in [(0usize, 3usize), (1, 2), (2, 3), (4, 3), (5, 4)] {
        let want = n.and(m[from], t[from]);
        let want = n.and_not(want, cased);
        let blocked = n.or(mv[to], r[to]);
        let go = n.and_not(want, blocked);
        mv[from] = n.and_not(mv[from], go);
        mv[to] = n.or(mv[to], go);
    }
    // The cases: the lone S mover leaves S for SE, SW, NE or NW.
    let rolls_off = n.or(roll_se, roll_sw);
    let goes_up = n.or(up_ne, up_nw);
    let leaves = n.or(rolls_off, goes_up);
    mv[3] = n.and_not(mv[3], leaves);
    mv[2] = n.or(mv[2], roll_se);
    mv[4] = n.or(mv[4], roll_sw);
    mv[1] = n.or(mv[1], up_ne);
    mv[5] = n.or(mv[5], up_nw);
    // Rest pass.
    let mut rest_any = o;
    for &rk in r {
        rest_any = n.or(rest_any, rk);
    }
    let fires = n.and(rest_any, i[G_F]);
    let to_s = n.and(fires, e);
    let occupied_fires = n.and_not(fires, e);
    let no_se = n.and_not(occupied_fires, se);
    let none_support = n.and_not(no_se, sw);
    let with_sw = n.and(occupied_fires, sw);
    let only_sw = n.and_not(with_sw, se);
    let with_se = n.and(occupied_fires, se);
    let only_se = n.and_not(with_se, sw);
    let either_se = n.and_not(none_support, i[G_D]);
    let either_sw = n.and(none_support, i[G_D]);
    let to_se = n.or(only_sw, either_se);
    let to_sw = n.or(only_se, either_sw);
    let mut x_any = x[0];
    for &xk in &x[1..] {
        x_any = n.or(x_any, xk);
    }
    let mut out = mv.clone();
    let mut go_any = n.zero();
    for (dir, want) in [(3usize, to_s), (2, to_se), (4, to_sw)] {
        let want = n.and(want, x_any);
        let go = n.and_not(want, mv[dir]);
        out[dir] = n.or(out[dir], go);
        go_any = n.or(go_any, go);
    }
    let take_o = n.and(go_any, x[0]);
    out.push(n.and_not(o, take_o));
    for (k, &rk) in r.iter().enumerate() {
        let take = n.and(go_any, x[1 + k]);
        out.push(n.and_not(rk, take));
    }
    out
}

/// The structural gravity netlist's distribution on every gravity input and context against
/// the built-in table's: turn and release decisions independent with p_g, landing with p_mu,
/// the scatter side with 1/2. The release's choice is what the expander's `release` and `|`
/// mean: uniform over the distinct resulting states of every alternative direction (a
/// direction whose mover slot is taken after the movers pass, or whose half-bond no removal
/// frees, gives the state unchanged), so this check takes the movers pass's output from a
/// first evaluation with no release, then enumerates the choices (direction plane, one-hot
/// particle) over that set.
fn check_gravity(n: &Net, outputs: &[usize], p: [f64; 3]) -> Check {
    let ts = gmlg::engine::builtin::tables();
    let f = &ts.gravity;
    let (p_mu, p_g) = (p[1], p[2]);
    // Stage 1: every input, context and decision vector (5 turns, land, scatter side,
    // release), weighted, with no particle chosen.
    let mut first: Vec<Lane<G_IN>> = Vec::new();
    let mut checked = Vec::new();
    for ci in 0..f.n_ctx as usize {
        let full = context_value(&f.ctx_bits, ci);
        let (se, sw, e) = (
            full & CTX_SUP_SE != 0,
            full & CTX_SUP_SW != 0,
            full & 8 != 0,
        );
        for x in 0..NODE_INPUTS {
            if f.entries[ci * NODE_INPUTS + x] == INVALID {
                continue;
            }
            checked.push(ci * NODE_INPUTS + x);
            let st = NodeState::from_index(x);
            for bits in 0..256u32 {
                let b = |k: u32| bits & (1 << k) != 0;
                let mut w = 1.0;
                for k in 0..5 {
                    w *= if b(k) { p_g } else { 1.0 - p_g };
                }
                w *= if b(5) { p_mu } else { 1.0 - p_mu };
                w *= 0.5;
                w *= if b(7) { p_g } else { 1.0 - p_g };
                let mut planes = [false; G_IN];
                for d in 0..6 {
                    planes[G_M + d] = st.node & (1 << d) != 0;
                    planes[G_R + d] = st.hb & (1 << d) != 0;
                }
                planes[G_O] = st.centre();
                planes[G_SE] = se;
                planes[G_SW] = sw;
                planes[G_E] = e;
                for (k, d) in [0usize, 1, 2, 4, 5].into_iter().enumerate() {
                    planes[G_T + d] = b(k as u32);
                }
                planes[G_L] = b(5);
                planes[G_Q] = b(6);
                planes[G_F] = b(7);
                first.push(Lane {
                    entry: ci * NODE_INPUTS + x,
                    weight: w,
                    planes,
                });
            }
        }
    }
    // Stage 2: the movers after the movers pass (the outputs with no particle chosen), then
    // the release's choices.
    let mut lanes: Vec<Lane<G_IN>> = Vec::new();
    for chunk in first.chunks(64) {
        let v = eval_lanes(n, chunk);
        for (l, lane) in chunk.iter().enumerate() {
            let (w, planes) = (lane.weight, lane.planes);
            let x = lane.entry % NODE_INPUTS;
            let moved = (0..6).fold(0u8, |a, d| a | (((v[outputs[d]] >> l) & 1) as u8) << d);
            let st = NodeState::from_index(x);
            let (se, sw, e) = (planes[G_SE], planes[G_SW], planes[G_E]);
            let alternatives: Vec<usize> = if !planes[G_F] || st.rest() == 0 {
                vec![]
            } else if e {
                vec![3]
            } else if !se && sw {
                vec![2]
            } else if se && !sw {
                vec![4]
            } else if !se && !sw {
                vec![2, 4]
            } else {
                vec![]
            };
            // (direction, particle slot) or None for the state unchanged, distinct.
            let mut choices: Vec<Option<(usize, usize)>> = Vec::new();
            for &d in &alternatives {
                let present: Vec<usize> = (0..7)
                    .filter(|&k| {
                        if k == 0 {
                            st.centre()
                        } else {
                            st.hb & (1 << (k - 1)) != 0
                        }
                    })
                    .collect();
                let valid: Vec<usize> = if moved & (1 << d) != 0 {
                    vec![]
                } else if st.hb & (1 << d) != 0 {
                    vec![1 + d]
                } else {
                    present
                };
                if valid.is_empty() && !choices.contains(&None) {
                    choices.push(None);
                }
                for k in valid {
                    choices.push(Some((d, k)));
                }
            }
            if choices.is_empty() {
                choices.push(None);
            }
            for c in &choices {
                let mut pl = planes;
                if let Some((d, k)) = c {
                    pl[G_D] = *d == 4;
                    pl[G_X + k] = true;
                }
                lanes.push(Lane {
                    entry: lane.entry,
                    weight: w / choices.len() as f64,
                    planes: pl,
                });
            }
        }
    }
    compare(n, outputs, &lanes, f, ts, p, &checked, node_code)
}

/// Input planes of the structural bond netlist: X side (mover heading along the bond, rest),
/// Y side (mover, rest, solid), whether each end is bulk, and the decisions.
const B_XM: usize = 0;
const B_XR: usize = 1;
const B_YM: usize = 2;
const B_YR: usize = 3;
const B_YW: usize = 4;
const B_BX: usize = 5;
const B_BY: usize = 6;
const B_EL: usize = 7; // an elastic impact [U < p_k] (head-on, exchange)
const B_SO: usize = 8; // a set-off at a bulk contact [U < p_k p_g]
const B_IN: usize = 9;

/// The bond family written from rules/bond.rules: a lone mover streams; two movers pass with
/// p_k, else both stop; a mover meeting a rest particle stops, and sets it off (into its
/// node) with p_k p_g if that node is bulk (fluidizing it), with p_k if it is not; a mover
/// against the wall stops. Outputs: X arriving, X rest, Y arriving, Y rest, Y wall, fluidize
/// X, fluidize Y.
fn structural_bond(n: &mut Net) -> Vec<usize> {
    let i: Vec<usize> = (0..B_IN).map(|k| n.add(Gate::Input(k))).collect();
    let (xm, xr, ym, yr, yw) = (i[B_XM], i[B_XR], i[B_YM], i[B_YR], i[B_YW]);
    let (bx, by, el, so) = (i[B_BX], i[B_BY], i[B_EL], i[B_SO]);
    let x_busy = n.or(xm, xr);
    let y_rest_or_wall = n.or(yr, yw);
    let y_busy = n.or(ym, y_rest_or_wall);
    let head_on = n.and(xm, ym);
    let bounce = n.and(head_on, el);
    let both_stop = n.and_not(head_on, el);
    // A mover meets the other end's rest particle; the chance it sets it off depends on
    // whether that end is bulk.
    let mut set_off = |bulk: usize| {
        let a = n.and(bulk, so);
        let b = n.and_not(el, bulk);
        n.or(a, b)
    };
    let (set_y, set_x) = (set_off(by), set_off(bx));
    let x_hits = n.and(xm, yr);
    let y_hits = n.and(ym, xr);
    let to_y = n.and(x_hits, set_y);
    let to_x = n.and(y_hits, set_x);
    let stream_x = n.and_not(ym, x_busy); // Y's mover streams into X
    let stream_y = n.and_not(xm, y_busy);
    let x_a = n.or_all(&[stream_x, bounce, to_x]);
    let y_a = n.or_all(&[stream_y, bounce, to_y]);
    let x_keeps = n.and_not(xr, to_x);
    let x_stops = n.and(xm, y_rest_or_wall); // against a rest particle or the wall
    let x_r = n.or_all(&[x_keeps, x_stops, both_stop]);
    let y_keeps = n.and_not(yr, to_y);
    let y_r = n.or_all(&[y_keeps, y_hits, both_stop]);
    let f_x = n.and(to_x, bx);
    let f_y = n.and(to_y, by);
    vec![x_a, x_r, y_a, y_r, yw, f_x, f_y]
}

/// The bond's check: on every bond input, the two decisions independent, [U < p_k] and
/// [U < p_k p_g].
fn check_bond(n: &Net, outputs: &[usize], p: [f64; 3]) -> Check {
    let ts = gmlg::engine::builtin::tables();
    let f = &ts.bond;
    let (p_el, p_so) = (p[0], p[0] * p[2]);
    let mut lanes = Vec::new();
    let mut checked = Vec::new();
    for idx in 0..BOND_INPUTS {
        if f.entries[idx] == INVALID {
            continue;
        }
        checked.push(idx);
        let (x, y, kx, ky) = bond_from_index(idx);
        for bits in 0..4u32 {
            let (el, so) = (bits & 1 != 0, bits & 2 != 0);
            let w = if el { p_el } else { 1.0 - p_el } * if so { p_so } else { 1.0 - p_so };
            let mut planes = [false; B_IN];
            planes[B_XM] = x == SIDE_M;
            planes[B_XR] = x == SIDE_R;
            planes[B_YM] = y == SIDE_M;
            planes[B_YR] = y == SIDE_R;
            planes[B_YW] = y == SIDE_W;
            planes[B_BX] = BULK_KINDS & (1 << kx) != 0;
            planes[B_BY] = BULK_KINDS & (1 << ky) != 0;
            planes[B_EL] = el;
            planes[B_SO] = so;
            lanes.push(Lane {
                entry: idx,
                weight: w,
                planes,
            });
        }
    }
    compare(n, outputs, &lanes, f, ts, p, &checked, bond_code)
}

/// The bond outcome code from the netlist's outputs (X arriving, X rest, Y arriving, Y rest,
/// Y wall, fluidize X, fluidize Y).
fn bond_code(bit: &dyn Fn(usize) -> bool, _outputs: usize) -> u32 {
    let side = |a: bool, r: bool, w: bool| -> u8 {
        if w {
            SIDE_W
        } else if a {
            SIDE_M
        } else if r {
            SIDE_R
        } else {
            0
        }
    };
    bond_out(
        side(bit(0), bit(1), false),
        side(bit(2), bit(3), bit(4)),
        bit(5),
        bit(6),
    )
}

/// Input planes of the elastic collision netlist.
const E_M: usize = 0; // 6 movers
const E_O: usize = 6; // the centre
const E_R: usize = 7; // 6 half-bond rests
const E_H: usize = 13; // the second of two admissible mover sets (1/2)
const E_C: usize = 14; // 6, one-hot: the blocked mover that takes the free centre (exchange)
const E_IN: usize = 20;

/// The mover sets with two or more members of equal count and momentum (each set in one
/// class), from `momentum_of`: the structure maximum mixing works on.
fn mixing_classes() -> Vec<Vec<u8>> {
    let mut classes: Vec<Vec<u8>> = Vec::new();
    for x in 0..64u8 {
        let key = (x.count_ones(), momentum_of(x));
        match classes
            .iter_mut()
            .find(|c| (c[0].count_ones(), momentum_of(c[0])) == key)
        {
            Some(c) => c.push(x),
            None => classes.push(vec![x]),
        }
    }
    classes.retain(|c| c.len() >= 2);
    assert!(
        classes.iter().all(|c| c.len() <= 3),
        "a class of more than three sets"
    );
    classes
}

/// `derive elastic` (MODEL.md §5.1) from its structure: an input in a class of two or three
/// mover sets goes to another set of its class whose departure half-bonds are free (the
/// second of two by the 1/2 plane), keeps its own set when no other is free and its own is,
/// and otherwise — or, outside every class, when a mover's way out is blocked — exchanges:
/// each blocked mover launches the rest particle in its way and rests by the placement rule
/// (the chosen one in the free centre, the others on the half-bond they arrived through).
/// Outputs: 6 movers, the centre, 6 half-bonds.
fn structural_elastic(n: &mut Net) -> Vec<usize> {
    let i: Vec<usize> = (0..E_IN).map(|k| n.add(Gate::Input(k))).collect();
    let (m, o, r, h) = (&i[E_M..E_M + 6], i[E_O], &i[E_R..E_R + 6], i[E_H]);
    let c = &i[E_C..E_C + 6];
    // Per axis (d, d + 3): neither, the first, the second, both.
    let mut axis = Vec::new();
    for k in 0..3 {
        let (a, b) = (m[k], m[k + 3]);
        let any = n.or(a, b);
        axis.push([n.not(any), n.and_not(a, b), n.and_not(b, a), n.and(a, b)]);
    }
    let is_set = |n: &mut Net, x: u8| {
        let terms: Vec<usize> = (0..3)
            .map(|k| axis[k][((x >> k) & 1 | ((x >> (k + 3)) & 1) << 1) as usize])
            .collect();
        n.and_all(&terms)
    };
    let free = |n: &mut Net, x: u8| {
        let blocks: Vec<usize> = (0..6).filter(|d| x & (1 << d) != 0).map(|d| r[d]).collect();
        let blocked = n.or_all(&blocks);
        n.not(blocked)
    };
    let zero = n.zero();
    let mut sel = [zero; 64];
    let (mut keep, mut exch, mut classed) = (zero, zero, zero);
    for class in mixing_classes() {
        let fr: Vec<usize> = class.iter().map(|&x| free(n, x)).collect();
        for (yi, &y) in class.iter().enumerate() {
            let is_y = is_set(n, y);
            classed = n.or(classed, is_y);
            let others: Vec<usize> = (0..class.len()).filter(|&k| k != yi).collect();
            let any_other = {
                let fo: Vec<usize> = others.iter().map(|&k| fr[k]).collect();
                n.or_all(&fo)
            };
            match others[..] {
                [z] => {
                    let t = n.and(is_y, fr[z]);
                    sel[class[z] as usize] = n.or(sel[class[z] as usize], t);
                }
                [z1, z2] => {
                    let both = n.and(fr[z1], fr[z2]);
                    let only1 = n.and_not(fr[z1], fr[z2]);
                    let only2 = n.and_not(fr[z2], fr[z1]);
                    let pick1 = n.and_not(both, h);
                    let pick2 = n.and(both, h);
                    let g1 = n.or(only1, pick1);
                    let g2 = n.or(only2, pick2);
                    let t1 = n.and(is_y, g1);
                    let t2 = n.and(is_y, g2);
                    sel[class[z1] as usize] = n.or(sel[class[z1] as usize], t1);
                    sel[class[z2] as usize] = n.or(sel[class[z2] as usize], t2);
                }
                _ => unreachable!("classes have two or three sets"),
            }
            let stuck = n.and_not(is_y, any_other);
            let stays = n.and(stuck, fr[yi]);
            let out = n.and_not(stuck, fr[yi]);
            keep = n.or(keep, stays);
            exch = n.or(exch, out);
        }
    }
    // Outside every class: keep the movers when their ways out are free, else exchange.
    let blocked: Vec<usize> = (0..6).map(|d| n.and(m[d], r[d])).collect();
    let any_blocked = n.or_all(&blocked);
    let lone_class = n.not(classed);
    let single_keep = n.and_not(lone_class, any_blocked);
    let single_exch = n.and(lone_class, any_blocked);
    keep = n.or(keep, single_keep);
    exch = n.or(exch, single_exch);
    let same = n.or(keep, exch); // both leave the movers as they are
    let mut out = Vec::new();
    for (d, &md) in m.iter().enumerate() {
        let mut t = n.and(same, md);
        for x in (0..64u8).filter(|x| x & (1 << d) != 0) {
            t = n.or(t, sel[x as usize]);
        }
        out.push(t);
    }
    // The exchange's rest particles.
    let launched: Vec<usize> = blocked.iter().map(|&b| n.and(exch, b)).collect();
    let to_centre: Vec<usize> = (0..6)
        .map(|d| {
            let t = n.and(launched[d], c[d]);
            n.and_not(t, o)
        })
        .collect();
    let mut centre = o;
    for &t in &to_centre {
        centre = n.or(centre, t);
    }
    out.push(centre);
    for (k, &rk) in r.iter().enumerate() {
        let a = opp(k); // a stopper of direction a arrived through half-bond k
        let stays = n.and_not(rk, launched[k]);
        let rests = n.and_not(launched[a], to_centre[a]);
        out.push(n.or(stays, rests));
    }
    out
}

/// The elastic collision's check, against the table of collision.rules reduced to `default 1
/// -> derive elastic` (compiled here with the other four built-in rule files): on every
/// input, the 1/2 plane either way and the exchange's centre choice uniform over the blocked
/// movers whose placement leaves a valid state (the expander's `exchange` keeps only those;
/// decided here from the input, not from the netlist's outputs).
fn check_elastic(n: &Net, outputs: &[usize], p: [f64; 3]) -> Check {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("rules");
    let mut sources: Vec<(String, Vec<u8>)> = gmlg::ruleset::RULE_FILES
        .iter()
        .map(|f| {
            let path = dir.join(f);
            (
                path.display().to_string(),
                std::fs::read(&path).expect("rule file"),
            )
        })
        .collect();
    sources[0].1 = b"family collision\nsymmetry D6\ninvariants mass momentum energy\ndefault\n  1 -> derive elastic\n".to_vec();
    let compiled = gmlg::ruleset::compile(&sources).expect("the elastic-only rules compile");
    let ts = &compiled.tables;
    let f = &ts.collision;
    let mut lanes = Vec::new();
    let mut checked = Vec::new();
    for x in 0..NODE_INPUTS {
        if f.entries[x] == INVALID {
            continue;
        }
        checked.push(x);
        let st = NodeState::from_index(x);
        let blocked = st.movers() & st.hb;
        for hv in [false, true] {
            let choices = centre_choices(blocked, st.centre());
            // The exchange's placement is valid when no blocked mover other than the one in
            // the centre rests on the half-bond another mover leaves through.
            let valid = |c: u8| {
                (0..6).all(|e| {
                    blocked & (1 << e) == 0 || c & (1 << e) != 0 || st.node & (1 << opp(e)) == 0
                })
            };
            let good: Vec<u8> = choices.iter().copied().filter(|&c| valid(c)).collect();
            let choices = if good.is_empty() { choices } else { good };
            for &c in &choices {
                let mut planes = [false; E_IN];
                for d in 0..6 {
                    planes[E_M + d] = st.node & (1 << d) != 0;
                    planes[E_R + d] = st.hb & (1 << d) != 0;
                    planes[E_C + d] = c & (1 << d) != 0;
                }
                planes[E_O] = st.centre();
                planes[E_H] = hv;
                lanes.push(Lane {
                    entry: x,
                    weight: 0.5 / choices.len() as f64,
                    planes,
                });
            }
        }
    }
    compare(n, outputs, &lanes, f, ts, p, &checked, node_code)
}
