//! Rule circuits (issue 20, item 2): every family's table as a boolean circuit over bit
//! planes, so that a bit-sliced engine can apply a rule to 64 sites with word operations.
//!
//! **What the circuit computes.** A table entry gives, for an input x, branches (in the
//! table's order) of equally likely outcomes. The circuit is the deterministic part of that:
//! `f(x, b, o)` = outcome `o` of branch `b` of x's entry, every bit of the outcome code an
//! output. The random part — which branch, which outcome — is the circuit's *choice inputs*,
//! chosen exactly as the table engine chooses them (`engine::rules`: the branch by comparing a
//! uniform with the entry's cumulative thresholds, the outcome by `(lo · n) >> 32`), so an
//! engine that evaluates the circuit with the same choices gives the same outcome bit for bit.
//! Inputs that cannot occur (`INVALID` entries, bond and support indices past the last input)
//! and choices past an entry's branches or outcomes are don't-cares.
//!
//! **How it is built.** A reduced ordered BDD with shared nodes across the output bits: one
//! multi-terminal diagram over the care points, in which two sub-diagrams are merged when they
//! agree wherever both are cared for (the greedy don't-care assignment), then one boolean
//! diagram per output bit taken from it with the same merge, the remaining don't-cares read
//! as 0. Several variable orders are tried and the smallest diagram is kept. A node is one
//! 2-input multiplexer, `(v & hi) | (!v & lo)`: the circuit size is the number of nodes.
//!
//! **How it is checked.** [`Circuit::check`] evaluates the circuit on every care point of the
//! table, 64 at a time with the bit-sliced evaluator [`Circuit::eval_planes`], and compares
//! every outcome. `build.rs` refuses to emit a circuit that fails it; `tests/circuits.rs`
//! checks the built-in circuits and the ones synthesized at run time from the same rules.

use super::tables::{FamilyTable, INVALID};
use std::collections::HashMap;

/// What a circuit variable is.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum Var {
    /// Bit k of the table index (node families: bits 0–6 the node byte, 7–12 the half-bond
    /// rests, from 13 the context index; bond and support: their index).
    Input(u8),
    /// Bit k of the branch number.
    Branch(u8),
    /// Bit k of the outcome number inside the branch.
    Pick(u8),
}

impl Var {
    fn code(self) -> u8 {
        match self {
            Var::Input(k) => k,
            Var::Branch(k) => 64 + k,
            Var::Pick(k) => 128 + k,
        }
    }
    fn from_code(c: u8) -> Var {
        match c {
            0..64 => Var::Input(c),
            64..128 => Var::Branch(c - 64),
            _ => Var::Pick(c - 128),
        }
    }
}

/// Node id of the constant false.
pub const FALSE: u32 = 0;
/// Node id of the constant true.
pub const TRUE: u32 = 1;

/// One family's circuit: a shared reduced ordered BDD, one root per output bit.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Circuit {
    /// Bits of the table index, of the branch number, of the outcome number.
    pub input_bits: u8,
    pub branch_bits: u8,
    pub pick_bits: u8,
    /// The variables in diagram order (the first is tested at the roots).
    pub order: Vec<Var>,
    /// Node `k` has id `k + 2`: (position of its variable in `order`, id if the variable is 0,
    /// id if it is 1). Children have smaller ids, so `nodes` is in evaluation order.
    pub nodes: Vec<(u8, u32, u32)>,
    /// Per output bit: (bit of the outcome code, root id). Bits not listed are 0 in every
    /// outcome.
    pub outputs: Vec<(u8, u32)>,
}

/// A point where a function is specified: its input, branch and outcome numbers, and the
/// outcome code there (for circuits of tables other than a family's, see
/// [`Circuit::synthesize_points`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct CarePoint {
    pub input: u32,
    pub branch: u32,
    pub pick: u32,
    pub code: u32,
}

/// A care point in the canonical numbering of a [`CareSet`]: the input's bits from bit 0, the
/// branch number's from `input_bits`, the outcome number's after them; and the outcome code.
#[derive(Clone, Copy)]
struct Point {
    vars: u64,
    code: u32,
}

/// The care points of a table in the canonical variable numbering (inputs from bit 0,
/// branch bits from `input_bits`, pick bits after them).
struct CareSet {
    input_bits: u8,
    branch_bits: u8,
    pick_bits: u8,
    points: Vec<Point>,
}

fn bits_for(n: usize) -> u8 {
    if n <= 1 {
        0
    } else {
        (usize::BITS - (n - 1).leading_zeros()) as u8
    }
}

impl CareSet {
    fn of_points(input_bits: u8, branch_bits: u8, pick_bits: u8, pts: &[CarePoint]) -> CareSet {
        let points = pts
            .iter()
            .map(|p| Point {
                vars: p.input as u64
                    | (p.branch as u64) << input_bits
                    | (p.pick as u64) << (input_bits + branch_bits),
                code: p.code,
            })
            .collect();
        CareSet {
            input_bits,
            branch_bits,
            pick_bits,
            points,
        }
    }

    fn of(table: &FamilyTable) -> CareSet {
        let input_bits = bits_for(table.entries.len());
        // Per possible input: its branches (expression, outcomes).
        type Branches = Vec<(u32, Vec<u32>)>;
        let mut per_input: Vec<(usize, Branches)> = Vec::new();
        let (mut max_b, mut max_o) = (1, 1);
        for (x, &e) in table.entries.iter().enumerate() {
            if e == INVALID {
                continue;
            }
            let br = table.branches(e);
            max_b = max_b.max(br.len());
            for (_, outs) in &br {
                max_o = max_o.max(outs.len());
            }
            per_input.push((x, br));
        }
        let mut points = Vec::new();
        for (x, br) in per_input {
            for (b, (_, outs)) in br.iter().enumerate() {
                for (o, &code) in outs.iter().enumerate() {
                    points.push(CarePoint {
                        input: x as u32,
                        branch: b as u32,
                        pick: o as u32,
                        code,
                    });
                }
            }
        }
        CareSet::of_points(input_bits, bits_for(max_b), bits_for(max_o), &points)
    }

    fn bit_of(&self, var: Var) -> u8 {
        match var {
            Var::Input(k) => k,
            Var::Branch(k) => self.input_bits + k,
            Var::Pick(k) => self.input_bits + self.branch_bits + k,
        }
    }
}

/// A diagram manager for one order: multi-terminal nodes (leaves are outcome codes, or 0 and 1
/// for one output bit, or "don't care") with the don't-care merge.
struct Multi {
    /// Per node: `Leaf(code)`, `Dc`, or (level, lo, hi).
    nodes: Vec<MNode>,
    unique: HashMap<MNode, u32>,
    compat: HashMap<(u32, u32), bool>,
    merged: HashMap<(u32, u32), u32>,
}

#[derive(Clone, Copy, PartialEq, Eq, Hash)]
enum MNode {
    Dc,
    Leaf(u32),
    Node(u8, u32, u32),
}

const MDC: u32 = 0;

impl Multi {
    fn new() -> Multi {
        let mut m = Multi {
            nodes: vec![],
            unique: HashMap::new(),
            compat: HashMap::new(),
            merged: HashMap::new(),
        };
        m.intern(MNode::Dc);
        m
    }
    fn intern(&mut self, n: MNode) -> u32 {
        if let Some(&i) = self.unique.get(&n) {
            return i;
        }
        let i = self.nodes.len() as u32;
        self.nodes.push(n);
        self.unique.insert(n, i);
        i
    }
    fn level(&self, a: u32) -> u8 {
        match self.nodes[a as usize] {
            MNode::Node(l, _, _) => l,
            _ => u8::MAX,
        }
    }
    /// Cofactors of `a` at `level` (a itself when it does not test that level).
    fn cof(&self, a: u32, level: u8) -> (u32, u32) {
        match self.nodes[a as usize] {
            MNode::Node(l, lo, hi) if l == level => (lo, hi),
            _ => (a, a),
        }
    }
    /// Do `a` and `b` agree wherever both are cared for?
    fn compatible(&mut self, a: u32, b: u32) -> bool {
        if a == b || a == MDC || b == MDC {
            return true;
        }
        let l = self.level(a).min(self.level(b));
        if l == u8::MAX {
            return false; // two distinct leaves
        }
        let key = (a.min(b), a.max(b));
        if let Some(&r) = self.compat.get(&key) {
            return r;
        }
        let (a0, a1) = self.cof(a, l);
        let (b0, b1) = self.cof(b, l);
        let r = self.compatible(a0, b0) && self.compatible(a1, b1);
        self.compat.insert(key, r);
        r
    }
    /// The function that is `a` where `a` is cared for and `b` elsewhere (`a`, `b` compatible).
    fn merge(&mut self, a: u32, b: u32) -> u32 {
        if a == b || b == MDC {
            return a;
        }
        if a == MDC {
            return b;
        }
        let key = (a.min(b), a.max(b));
        if let Some(&r) = self.merged.get(&key) {
            return r;
        }
        let l = self.level(a).min(self.level(b));
        let (a0, a1) = self.cof(a, l);
        let (b0, b1) = self.cof(b, l);
        let lo = self.merge(a0, b0);
        let hi = self.merge(a1, b1);
        let r = self.mk(l, lo, hi);
        self.merged.insert(key, r);
        r
    }
    fn mk(&mut self, level: u8, lo: u32, hi: u32) -> u32 {
        if lo == hi || hi == MDC {
            return lo;
        }
        if lo == MDC {
            return hi;
        }
        if self.compatible(lo, hi) {
            return self.merge(lo, hi);
        }
        self.intern(MNode::Node(level, lo, hi))
    }
    /// The diagram of the care points `pts` (all agreeing on the levels above `level`).
    fn build(&mut self, level: u8, n_levels: u8, bit: &[u8], pts: &mut [Point]) -> u32 {
        if pts.is_empty() {
            return MDC;
        }
        if level == n_levels {
            return self.intern(MNode::Leaf(pts[0].code));
        }
        let b = bit[level as usize];
        let mut k = 0;
        for i in 0..pts.len() {
            if pts[i].vars >> b & 1 == 0 {
                pts.swap(i, k);
                k += 1;
            }
        }
        let (zero, one) = pts.split_at_mut(k);
        let lo = self.build(level + 1, n_levels, bit, zero);
        let hi = self.build(level + 1, n_levels, bit, one);
        self.mk(level, lo, hi)
    }
}

impl Multi {
    /// Bit `bit` of the diagram `a` of manager `m`, as a diagram of this manager whose leaves
    /// are 0 and 1 (the same merge of don't-cares applies).
    fn project(&mut self, m: &Multi, a: u32, bit: u8, memo: &mut HashMap<u32, u32>) -> u32 {
        if let Some(&r) = memo.get(&a) {
            return r;
        }
        let r = match m.nodes[a as usize] {
            MNode::Dc => MDC,
            MNode::Leaf(code) => self.intern(MNode::Leaf(code >> bit & 1)),
            MNode::Node(l, lo, hi) => {
                let lo = self.project(m, lo, bit, memo);
                let hi = self.project(m, hi, bit, memo);
                self.mk(l, lo, hi)
            }
        };
        memo.insert(a, r);
        r
    }
}

/// The live nodes of `roots` in a manager of 0/1 leaves, don't-cares read as 0, renumbered
/// children first with ids 0 and 1 the constants.
fn finish(b: &Multi, roots: &[u32]) -> (Vec<(u8, u32, u32)>, Vec<u32>) {
    // Rebuilt and hash-consed again: reading don't-cares as 0 can make nodes equal.
    struct Out {
        nodes: Vec<(u8, u32, u32)>,
        unique: HashMap<(u8, u32, u32), u32>,
        memo: HashMap<u32, u32>,
    }
    fn go(b: &Multi, a: u32, o: &mut Out) -> u32 {
        let (l, lo, hi) = match b.nodes[a as usize] {
            MNode::Dc => return FALSE,
            MNode::Leaf(v) => return v,
            MNode::Node(l, lo, hi) => (l, lo, hi),
        };
        if let Some(&r) = o.memo.get(&a) {
            return r;
        }
        let lo = go(b, lo, o);
        let hi = go(b, hi, o);
        let r = if lo == hi {
            lo
        } else if let Some(&r) = o.unique.get(&(l, lo, hi)) {
            r
        } else {
            o.nodes.push((l, lo, hi));
            let r = o.nodes.len() as u32 + 1;
            o.unique.insert((l, lo, hi), r);
            r
        };
        o.memo.insert(a, r);
        r
    }
    let mut o = Out {
        nodes: Vec::new(),
        unique: HashMap::new(),
        memo: HashMap::new(),
    };
    let roots = roots.iter().map(|&r| go(b, r, &mut o)).collect();
    (o.nodes, roots)
}

/// Synthesize one order's circuit.
fn synthesize_order(cs: &CareSet, order: &[Var]) -> Circuit {
    let bit: Vec<u8> = order.iter().map(|&v| cs.bit_of(v)).collect();
    let mut pts = cs.points.clone();
    let mut m = Multi::new();
    let root = m.build(0, order.len() as u8, &bit, &mut pts);
    let used = cs.points.iter().fold(0u32, |a, p| a | p.code);
    let out_bits: Vec<u8> = (0..32).filter(|b| used >> b & 1 != 0).collect();
    let mut b = Multi::new();
    let roots: Vec<u32> = out_bits
        .iter()
        .map(|&k| b.project(&m, root, k, &mut HashMap::new()))
        .collect();
    let (nodes, roots) = finish(&b, &roots);
    Circuit {
        input_bits: cs.input_bits,
        branch_bits: cs.branch_bits,
        pick_bits: cs.pick_bits,
        order: order.to_vec(),
        nodes,
        outputs: out_bits.into_iter().zip(roots).collect(),
    }
}

/// The variable orders tried, in a fixed sequence (the first of equal size wins).
fn candidate_orders(cs: &CareSet) -> Vec<Vec<Var>> {
    let inputs_hi: Vec<Var> = (0..cs.input_bits).rev().map(Var::Input).collect();
    let inputs_lo: Vec<Var> = (0..cs.input_bits).map(Var::Input).collect();
    let choice: Vec<Var> = (0..cs.branch_bits)
        .rev()
        .map(Var::Branch)
        .chain((0..cs.pick_bits).rev().map(Var::Pick))
        .collect();
    // Node families: the half-bond rests, then the node byte, then the context, each high
    // bit first (gravity's smallest of 40 group orders tried: 5 434 nodes against 6 003 for
    // the index order; collision's and friction's smallest is the index order from bit 0).
    let ib = cs.input_bits;
    let (n, h) = (7.min(ib), 13.min(ib));
    let node_first: Vec<Var> = (n..h)
        .rev()
        .chain((0..n).rev())
        .chain((h..ib).rev())
        .map(Var::Input)
        .collect();
    // By direction: for each pair of opposite directions d, d + 3, the bits d (mover),
    // 7 + d (half-bond rest) and 13 + d (a context bit, or a per-mover decision bit), then
    // the rest of the index: the bits that interact in a node's logic sit together.
    let mut by_dir: Vec<Var> = Vec::new();
    for d in [0u8, 3, 1, 4, 2, 5] {
        by_dir.extend(
            [d, 7 + d, 13 + d]
                .into_iter()
                .filter(|&k| k < ib)
                .map(Var::Input),
        );
    }
    let rest: Vec<Var> = (0..ib)
        .map(Var::Input)
        .filter(|v| !by_dir.contains(v))
        .collect();
    by_dir.extend(rest);
    let cat = |a: &[Var], b: &[Var]| [a, b].concat();
    vec![
        cat(&inputs_hi, &choice),
        cat(&inputs_lo, &choice),
        cat(&node_first, &choice),
        cat(&choice, &inputs_hi),
        cat(&choice, &inputs_lo),
        cat(&by_dir, &choice),
        cat(&choice, &by_dir),
    ]
}

/// What [`Circuit::check`] found wrong.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Mismatch {
    /// The circuit was made for a table with other numbers of (input, branch, outcome) bits.
    Shape {
        table: (u8, u8, u8),
        circuit: (u8, u8, u8),
    },
    /// At this care point the circuit gives another outcome code than the table.
    Outcome {
        input: usize,
        branch: usize,
        pick: usize,
        table: u32,
        circuit: u32,
    },
}

impl std::fmt::Display for Mismatch {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Mismatch::Shape { table, circuit } => write!(
                f,
                "the table has {table:?} (input, branch, outcome) bits, the circuit {circuit:?}"
            ),
            Mismatch::Outcome {
                input,
                branch,
                pick,
                table,
                circuit,
            } => write!(
                f,
                "input {input} branch {branch} outcome {pick}: the table gives {table:#x}, the circuit {circuit:#x}"
            ),
        }
    }
}

impl Circuit {
    /// The smallest circuit of the orders tried for a family's table.
    pub fn synthesize(table: &FamilyTable) -> Circuit {
        Circuit::smallest(&CareSet::of(table))
    }

    fn smallest(cs: &CareSet) -> Circuit {
        candidate_orders(cs)
            .iter()
            .map(|o| synthesize_order(cs, o))
            .min_by_key(|c| c.nodes.len())
            .expect("at least one order")
    }

    /// The smallest circuit of the orders tried for a function given on `points` (inputs of
    /// `input_bits` bits, branch and outcome numbers of `branch_bits` and `pick_bits`), every
    /// other point a don't-care: the synthesis of [`Circuit::synthesize`] for a table in
    /// another form (e.g. with one decision bit per mover as its input).
    pub fn synthesize_points(
        input_bits: u8,
        branch_bits: u8,
        pick_bits: u8,
        points: &[CarePoint],
    ) -> Circuit {
        Circuit::smallest(&CareSet::of_points(
            input_bits,
            branch_bits,
            pick_bits,
            points,
        ))
    }

    /// Number of variables (one bit plane each).
    pub fn n_vars(&self) -> usize {
        self.order.len()
    }

    /// The value of every variable, in `order`, for input `x`, branch `b`, outcome `o`, as
    /// the bits of a word (bit i = variable `order[i]`).
    pub fn assignment(&self, x: usize, b: usize, o: usize) -> u64 {
        let mut a = 0u64;
        for (i, v) in self.order.iter().enumerate() {
            let bit = match *v {
                Var::Input(k) => x >> k & 1,
                Var::Branch(k) => b >> k & 1,
                Var::Pick(k) => o >> k & 1,
            };
            a |= (bit as u64) << i;
        }
        a
    }

    /// Evaluate the circuit on 64 lanes at once: `planes[i]` holds variable `order[i]` of
    /// every lane; returns one word per output (in `outputs` order).
    pub fn eval_planes(&self, planes: &[u64]) -> Vec<u64> {
        debug_assert_eq!(planes.len(), self.order.len());
        let mut val = Vec::with_capacity(self.nodes.len() + 2);
        val.push(0u64);
        val.push(!0u64);
        for &(v, lo, hi) in &self.nodes {
            let p = planes[v as usize];
            val.push((val[hi as usize] & p) | (val[lo as usize] & !p));
        }
        self.outputs.iter().map(|&(_, r)| val[r as usize]).collect()
    }

    /// The outcome code of one lane (the scalar evaluation, a walk from each root).
    pub fn eval(&self, x: usize, b: usize, o: usize) -> u32 {
        let a = self.assignment(x, b, o);
        let mut code = 0u32;
        for &(bit, root) in &self.outputs {
            let mut id = root;
            while id > TRUE {
                let (v, lo, hi) = self.nodes[id as usize - 2];
                id = if a >> v & 1 != 0 { hi } else { lo };
            }
            code |= id << bit;
        }
        code
    }

    /// Check the circuit against `table` on every care point (every possible input, every
    /// branch and outcome of its entry), 64 points per bit-sliced evaluation.
    pub fn check(&self, table: &FamilyTable) -> Result<(), Mismatch> {
        let cs = CareSet::of(table);
        let shape = (cs.input_bits, cs.branch_bits, cs.pick_bits);
        let own = (self.input_bits, self.branch_bits, self.pick_bits);
        if shape != own {
            return Err(Mismatch::Shape {
                table: shape,
                circuit: own,
            });
        }
        let split = |p: &Point| {
            let x = (p.vars & ((1u64 << cs.input_bits) - 1)) as usize;
            let b = (p.vars >> cs.input_bits & ((1u64 << cs.branch_bits) - 1)) as usize;
            let o = (p.vars >> (cs.input_bits + cs.branch_bits)) as usize;
            (x, b, o)
        };
        for chunk in cs.points.chunks(64) {
            let mut planes = vec![0u64; self.order.len()];
            for (lane, p) in chunk.iter().enumerate() {
                let (x, b, o) = split(p);
                let a = self.assignment(x, b, o);
                for (i, pl) in planes.iter_mut().enumerate() {
                    *pl |= (a >> i & 1) << lane;
                }
            }
            let out = self.eval_planes(&planes);
            for (lane, p) in chunk.iter().enumerate() {
                let mut code = 0u32;
                for (k, &(bit, _)) in self.outputs.iter().enumerate() {
                    code |= ((out[k] >> lane & 1) as u32) << bit;
                }
                if code != p.code {
                    let (input, branch, pick) = split(p);
                    return Err(Mismatch::Outcome {
                        input,
                        branch,
                        pick,
                        table: p.code,
                        circuit: code,
                    });
                }
            }
        }
        Ok(())
    }

    /// A canonical serialization (to compare build-time and run-time circuits).
    pub fn to_words(&self) -> Vec<u32> {
        let mut w = vec![
            self.input_bits as u32,
            self.branch_bits as u32,
            self.pick_bits as u32,
            self.order.len() as u32,
        ];
        w.extend(self.order.iter().map(|v| v.code() as u32));
        w.push(self.nodes.len() as u32);
        for &(v, lo, hi) in &self.nodes {
            w.extend([v as u32, lo, hi]);
        }
        w.push(self.outputs.len() as u32);
        for &(b, r) in &self.outputs {
            w.extend([b as u32, r]);
        }
        w
    }

    /// The inverse of [`Circuit::to_words`] (`None` for words it did not write).
    pub fn from_words(w: &[u32]) -> Option<Circuit> {
        let mut it = w.iter().copied();
        let mut next = || it.next();
        let (ib, bb, pb) = (next()? as u8, next()? as u8, next()? as u8);
        let nv = next()? as usize;
        let mut order = Vec::with_capacity(nv);
        for _ in 0..nv {
            order.push(Var::from_code(u8::try_from(next()?).ok()?));
        }
        let nn = next()? as usize;
        let mut nodes = Vec::with_capacity(nn);
        for k in 0..nn {
            let (v, lo, hi) = (next()?, next()?, next()?);
            if v as usize >= nv || lo as usize >= k + 2 || hi as usize >= k + 2 {
                return None;
            }
            nodes.push((v as u8, lo, hi));
        }
        let no = next()? as usize;
        let mut outputs = Vec::with_capacity(no);
        for _ in 0..no {
            let (b, r) = (next()?, next()?);
            if b >= 32 || r as usize >= nn + 2 {
                return None;
            }
            outputs.push((b as u8, r));
        }
        if next().is_some() {
            return None;
        }
        Some(Circuit {
            input_bits: ib,
            branch_bits: bb,
            pick_bits: pb,
            order,
            nodes,
            outputs,
        })
    }

    /// The longest path from a root to a constant (the depth of the multiplexer network).
    pub fn depth(&self) -> usize {
        let mut d = vec![0usize; self.nodes.len() + 2];
        for (k, &(_, lo, hi)) in self.nodes.iter().enumerate() {
            d[k + 2] = 1 + d[lo as usize].max(d[hi as usize]);
        }
        self.outputs
            .iter()
            .map(|&(_, r)| d[r as usize])
            .max()
            .unwrap_or(0)
    }

    /// Word operations of one evaluation (what the straight-line code of build.rs executes):
    /// a multiplexer is three (and, and-not, or), a node with one constant child one, a node
    /// that is its variable or its negation at most one.
    pub fn operations(&self) -> usize {
        self.nodes
            .iter()
            .map(|&(_, lo, hi)| match (lo, hi) {
                (FALSE, TRUE) => 0,
                (TRUE, FALSE) => 1,
                (FALSE | TRUE, _) | (_, FALSE | TRUE) => 1,
                _ => 3,
            })
            .sum()
    }

    /// The number of care points (what [`Circuit::check`] compares).
    pub fn care_points(table: &FamilyTable) -> usize {
        CareSet::of(table).points.len()
    }
}
