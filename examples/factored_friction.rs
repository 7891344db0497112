//! How large is friction's circuit when its each-rule is given in factored form, one stop
//! decision bit per mover direction as an input (scheme 3's reading of an each-rule), rather
//! than as the flattened product the table holds? Prints both sizes (ARCHITECTURE.md "Rule
//! circuits").
//!
//!     cargo run --release --no-default-features --example factored_friction
//!
//! Inputs: the 13 bits of a node input (node byte, half-bond rests) and 6 stop bits (bit d:
//! the mover of direction d stops; bits of absent movers must not matter, so every one of
//! the 64 vectors is a care point); the outcome number picks among the placements of the
//! stopped movers (`principles::place`, equally likely). Movers that keep going fluidize the
//! node. This is friction's each-rule alone (rules/friction.rules without its perch cases).
//!
//! Then the same family written as multi-level logic from the rules' structure (a netlist of
//! and / or / and-not / xor over bit planes, per mover direction as the each-rule is), with
//! the perch cases, and its distribution of outcomes checked against the built-in friction
//! table on every input and context at three values of p_mu: the stop decisions are one
//! Bernoulli plane per direction ([U_d < p_mu], scheme 3) and the placement's choice a one-hot
//! plane per direction (which stopper takes the free centre, uniform over the stoppers).

use gmlg::ruleset::circuit::{CarePoint, Circuit};
use gmlg::ruleset::expand::principles::place;
use gmlg::ruleset::lattice::{
    CENTRE, CTX_SUP_SE, CTX_SUP_SW, NODE_INPUTS, NodeState, OUT_FLUIDIZE, opp,
};
use gmlg::ruleset::tables::{DET, INVALID};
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
    let mut net = Net::default();
    let outputs = structural_friction(&mut net);
    let ops = net.ops(&outputs);
    println!(
        "structural friction (the each-rule per direction and the perch cases as and / or / and-not / xor gates): {ops} word operations for 64 sites ({:.2} a site), given the 6 stop planes and the 6 centre-choice planes",
        ops as f64 / 64.0
    );
    for p_mu in [0.2, 0.5, 0.9] {
        let (entries, lanes, worst) = check_structural(&net, &outputs, [0.5, p_mu, 0.15]);
        println!(
            "  against the built-in friction table at p_mu {p_mu}: {entries} entries, {lanes} lanes, largest difference in an outcome's probability {worst:.1e}"
        );
        assert!(
            worst < 1e-9,
            "the structural netlist disagrees with the table"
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
            if let Gate::And(a, b) | Gate::Or(a, b) | Gate::AndNot(a, b) | Gate::Xor(a, b) =
                self.gates[i]
            {
                stack.extend([a, b]);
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
            };
        }
        v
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

/// One lane of the check: a context, an input, the probability of its stop and centre
/// choices, and its input planes.
struct Lane {
    ctx: usize,
    x: usize,
    weight: f64,
    planes: [bool; N_IN],
}

/// The structural netlist's distribution of outcomes on every friction input and context
/// against the built-in table's at parameters `p` (p_k, p_mu, p_g): the stop decisions
/// independent with p_mu, the centre's stopper uniform. Returns (entries, lanes evaluated,
/// largest difference in an outcome's probability).
fn check_structural(n: &Net, outputs: &[usize], p: [f64; 3]) -> (usize, usize, f64) {
    let ts = gmlg::engine::builtin::tables();
    let f = &ts.friction;
    let mut lanes = Vec::new();
    let mut entries = 0;
    for ci in 0..f.n_ctx as usize {
        let full: u8 = f
            .ctx_bits
            .iter()
            .enumerate()
            .filter(|(k, _)| ci & (1 << k) != 0)
            .fold(0, |a, (_, &b)| a | 1 << b);
        for x in 0..NODE_INPUTS {
            if f.entries[ci * NODE_INPUTS + x] == INVALID {
                continue;
            }
            entries += 1;
            let st = NodeState::from_index(x);
            let mv = st.movers();
            for stops in (0..64u8).filter(|s| s & !mv == 0) {
                let k = stops.count_ones() as i32;
                let w = p[1].powi(k) * (1.0 - p[1]).powi(mv.count_ones() as i32 - k);
                let choices: Vec<u8> = if stops != 0 && !st.centre() {
                    (0..6)
                        .filter(|d| stops & (1 << d) != 0)
                        .map(|d| 1 << d)
                        .collect()
                } else {
                    vec![0]
                };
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
                        ctx: ci,
                        x,
                        weight: w / choices.len() as f64,
                        planes,
                    });
                }
            }
        }
    }
    let mut got: HashMap<(usize, usize), HashMap<u32, f64>> = HashMap::new();
    for chunk in lanes.chunks(64) {
        let mut words = [0u64; N_IN];
        for (l, lane) in chunk.iter().enumerate() {
            for (k, &b) in lane.planes.iter().enumerate() {
                words[k] |= (b as u64) << l;
            }
        }
        let v = n.eval(&words);
        for (l, lane) in chunk.iter().enumerate() {
            let bit = |o: usize| (v[outputs[o]] >> l) & 1 != 0;
            let node = (0..7).fold(0u32, |a, i| a | (bit(i) as u32) << i);
            let hb = (0..6).fold(0u32, |a, i| a | (bit(7 + i) as u32) << i);
            let code = node | hb << 8 | if bit(13) { OUT_FLUIDIZE } else { 0 };
            *got.entry((lane.ctx, lane.x))
                .or_default()
                .entry(code)
                .or_default() += lane.weight;
        }
    }
    let mut worst: f64 = 0.0;
    for ((ci, x), dist) in &got {
        let e = f.entries[ci * NODE_INPUTS + x];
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
        for code in want.keys().chain(dist.keys()) {
            let d = (want.get(code).unwrap_or(&0.0) - dist.get(code).unwrap_or(&0.0)).abs();
            worst = worst.max(d);
        }
    }
    (entries, lanes.len(), worst)
}
