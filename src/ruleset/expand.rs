//! Expansion of parsed rule files under their symmetry groups into transition tables, with
//! every check the brief asks of a rule set: probabilities summing to one and never negative,
//! the family's invariants on every expanded outcome, no conflicting claims, total coverage.

use super::lattice::*;
use super::parse::*;
use super::poly::Poly;
use super::tables::*;
use std::collections::BTreeMap;

/// A case (or default, or each-rule) image under one symmetry element.
#[derive(Clone)]
struct XCase {
    /// Index into the pass's cases (usize::MAX for the default).
    case: usize,
    sym: Sym,
    pat: Pattern,
    branches: Vec<(Poly, Vec<Outcome>, Loc)>,
    keeps: Vec<Inv>,
    loc: Loc,
    name: String,
}

pub(crate) fn sym_group(s: SymSpec) -> Vec<Sym> {
    match s {
        SymSpec::D6 => Sym::d6(),
        SymSpec::Mirror => vec![Sym::ID, Sym::MIRROR],
        SymSpec::Swap => vec![Sym::ID, Sym::MIRROR], // MIRROR stands for the X↔Y swap in the bond family
        SymSpec::None => vec![Sym::ID],
    }
}

pub fn sym_name(kind: FamilyKind, s: Sym) -> String {
    if kind == FamilyKind::Bond {
        return if s.mirror {
            "swapped X↔Y".into()
        } else {
            "as written".into()
        };
    }
    match (s.rot, s.mirror) {
        (0, false) => "as written".into(),
        (0, true) => "mirrored".into(),
        (r, false) => format!("rotated by {}°", 60 * r as u32),
        (r, true) => format!("mirrored, then rotated by {}°", 60 * r as u32),
    }
}

fn sym_slots(g: Sym, v: u16) -> u16 {
    let movers = g.bits((v & 0x3f) as u8) as u16;
    let hb = g.bits(((v >> 7) & 0x3f) as u8) as u16;
    movers | (v & 0x40) | hb << 7
}

fn sym_ctx(g: Sym, c: u8) -> u8 {
    if g.mirror { mirror_ctx(c) } else { c }
}

fn sym_node_pattern(g: Sym, p: &NodePattern) -> NodePattern {
    NodePattern {
        care: sym_slots(g, p.care),
        val: sym_slots(g, p.val),
        ctx_care: sym_ctx(g, p.ctx_care),
        ctx_val: sym_ctx(g, p.ctx_val),
        movers: p.movers,
        rest: p.rest,
    }
}

fn sym_outcome(kind: FamilyKind, g: Sym, o: &Outcome) -> Outcome {
    match o {
        Outcome::Node { op, fluidize } => {
            let op = match op {
                NodeOut::Literal(v) => NodeOut::Literal(sym_slots(g, *v)),
                NodeOut::Stop(Some(m)) => NodeOut::Stop(Some(g.bits(*m))),
                NodeOut::Release(m) => NodeOut::Release(g.bits(*m)),
                other => other.clone(),
            };
            Outcome::Node {
                op,
                fluidize: *fluidize,
            }
        }
        Outcome::Bond { x, y, fx, fy } if kind == FamilyKind::Bond && g.mirror => Outcome::Bond {
            x: *y,
            y: *x,
            fx: *fy,
            fy: *fx,
        },
        other => other.clone(),
    }
}

fn sym_pattern(kind: FamilyKind, g: Sym, p: &Pattern) -> Pattern {
    match p {
        Pattern::Node(n) => Pattern::Node(sym_node_pattern(g, n)),
        Pattern::Bond(b) if g.mirror => Pattern::Bond(BondPattern {
            x: b.y & !(1 << SIDE_W),
            y: b.x,
            bx: b.by,
            by: b.bx,
        }),
        Pattern::Support(s) if g.mirror && kind == FamilyKind::Support => {
            Pattern::Support(SupportPattern {
                fluid: s.fluid,
                se: s.sw,
                s: s.s,
                sw: s.se,
            })
        }
        other => other.clone(),
    }
}

/// Does a pattern match an input? `input` is the node state slots, the bond index or the
/// support index; `ctx` the full context value.
fn matches(p: &Pattern, input: usize, ctx: u8) -> bool {
    match p {
        Pattern::Node(n) => {
            let s = NodeState::from_index(input);
            let slots = slots_of(s);
            slots & n.care == n.val
                && ctx & n.ctx_care == n.ctx_val
                && n.movers.is_none_or(|(c, k)| c.test(s.kinetic(), k))
                && n.rest.is_none_or(|(c, k)| c.test(s.rest(), k))
        }
        Pattern::Bond(b) => {
            let (x, y, bx, by) = bond_from_index(input);
            b.x & (1 << x) != 0
                && b.y & (1 << y) != 0
                && b.bx.is_none_or(|v| v == bx)
                && b.by.is_none_or(|v| v == by)
        }
        Pattern::Support(sp) => {
            let Some((fluid, se, s, sw)) = support_from_index(input) else {
                return false;
            };
            sp.fluid.is_none_or(|f| f == fluid)
                && sp.se & (1 << se) != 0
                && sp.s & (1 << s) != 0
                && sp.sw & (1 << sw) != 0
        }
    }
}

/// Output convention of a node family: which exclusion its outputs obey.
fn output_valid(kind: FamilyKind, s: NodeState) -> bool {
    match kind {
        FamilyKind::Friction => s.valid_arrived(),
        _ => s.valid_departing(),
    }
}

fn input_valid(kind: FamilyKind, s: NodeState) -> bool {
    match kind {
        FamilyKind::Gravity => s.valid_departing(),
        _ => s.valid_arrived(),
    }
}

/// The placement rule (MODEL.md §5.1): movers in `stoppers` come to rest; one of them, chosen
/// uniformly, at the centre if it is free; the others on the half-bond they arrived through
/// (or, if that is taken, the one they would have left through).
pub fn place(s: NodeState, stoppers: u8) -> Vec<NodeState> {
    let stoppers = stoppers & s.movers();
    if stoppers == 0 {
        return vec![s];
    }
    let base = NodeState::new(s.node & !stoppers, s.hb);
    let dirs: Vec<usize> = (0..6).filter(|d| stoppers & (1 << d) != 0).collect();
    let put = |mut st: NodeState, skip: Option<usize>| -> Option<NodeState> {
        for &d in &dirs {
            if Some(d) == skip {
                continue;
            }
            let a = opp(d);
            if st.hb & (1 << a) == 0 {
                st.hb |= 1 << a;
            } else if st.hb & (1 << d) == 0 {
                st.hb |= 1 << d;
            } else {
                return None;
            }
        }
        Some(st)
    };
    let mut out = Vec::new();
    if !base.centre() {
        for &c in &dirs {
            let st = NodeState::new(base.node | CENTRE, base.hb);
            if let Some(st) = put(st, Some(c))
                && !out.contains(&st)
            {
                out.push(st);
            }
        }
    } else if let Some(st) = put(base, None) {
        out.push(st);
    }
    out
}

/// Exchange: each mover whose way out is blocked by a rest particle launches it along its
/// own direction and comes to rest itself (placement rule).
pub fn exchange(s: NodeState) -> Vec<NodeState> {
    let b = s.movers() & s.hb;
    if b == 0 {
        return vec![s];
    }
    // The launched particles leave along the blocked directions; the blocked movers stop.
    let launched = NodeState::new(s.node, s.hb & !b);
    // Place the stopped movers as if they were movers of `launched` that stop, without
    // removing the movers (they continue as the launched particles).
    let as_stoppers = NodeState::new((launched.node & !MOVERS) | b, launched.hb);
    let placed = place(as_stoppers, b);
    placed
        .into_iter()
        .map(|p| NodeState::new(s.node & MOVERS | (p.node & CENTRE), p.hb))
        .filter(|p| p.valid_departing())
        .collect()
}

/// Maximum mixing (MODEL.md §5.1): all mover sets with the same mass, momentum and kinetic
/// energy that use free half-bonds; the input excluded when others exist; exchange when none.
pub fn derive_elastic(s: NodeState) -> Vec<NodeState> {
    let m = s.movers();
    let p = momentum_of(m);
    let n = m.count_ones();
    let a: Vec<u8> = (0u8..64)
        .filter(|&x| x.count_ones() == n && momentum_of(x) == p && x & s.hb == 0)
        .collect();
    let pick: Vec<u8> = if a.len() >= 2 {
        a.iter().copied().filter(|&x| x != m).collect()
    } else {
        a
    };
    if pick.is_empty() {
        return exchange(s);
    }
    pick.into_iter()
        .map(|x| NodeState::new(x | (s.node & CENTRE), s.hb))
        .collect()
}

/// Maximum dissipation (MODEL.md §5.1): momentum and mass kept, the fewest movers the free
/// slots allow; the stopped particles placed by the placement rule.
pub fn derive_inelastic(s: NodeState) -> Vec<NodeState> {
    let m = s.movers();
    let p = momentum_of(m);
    let n = m.count_ones();
    for k in 0..=n {
        let mut outs: Vec<NodeState> = Vec::new();
        for mp in (0u8..64).filter(|&x| x.count_ones() == k && momentum_of(x) == p && x & s.hb == 0)
        {
            let need = n - k;
            let pool = m & !mp;
            for sub in (0u8..64).filter(|&x| x & !pool == 0 && x.count_ones() == need) {
                let st = NodeState::new(s.node & !m | sub, s.hb);
                for placed in place(st, sub) {
                    let fin = NodeState::new(mp | (placed.node & CENTRE), placed.hb);
                    if fin.valid_departing() && fin.mass() == s.mass() && !outs.contains(&fin) {
                        outs.push(fin);
                    }
                }
            }
        }
        if !outs.is_empty() {
            outs.sort();
            return outs;
        }
    }
    exchange(s)
}

/// Release one rest particle of the node as a mover in direction `d`.
fn release(kind: FamilyKind, s: NodeState, d: usize) -> Vec<NodeState> {
    if s.node & (1 << d) != 0 {
        return vec![s];
    }
    let mut out = Vec::new();
    let mut try_push = |st: NodeState| {
        if output_valid(kind, st) && !out.contains(&st) {
            out.push(st);
        }
    };
    if s.centre() {
        try_push(NodeState::new((s.node & !CENTRE) | (1 << d), s.hb));
    }
    for e in 0..6 {
        if s.hb & (1 << e) != 0 {
            try_push(NodeState::new(s.node | (1 << d), s.hb & !(1 << e)));
        }
    }
    if out.is_empty() { vec![s] } else { out }
}

/// Release one rest particle per direction of the bit set `dirs`: the distinct resulting
/// states, equally likely alternatives (which rest particles go, and, when the node holds
/// fewer rest particles than directions, which directions get one). Every order of the
/// directions is composed, so no direction is favoured.
fn release_each(kind: FamilyKind, s: NodeState, dirs: u8) -> Vec<NodeState> {
    fn orders(ds: &[usize]) -> Vec<Vec<usize>> {
        if ds.len() <= 1 {
            return vec![ds.to_vec()];
        }
        let mut out = Vec::new();
        for (k, &d) in ds.iter().enumerate() {
            let mut rest = ds.to_vec();
            rest.remove(k);
            for mut o in orders(&rest) {
                o.insert(0, d);
                out.push(o);
            }
        }
        out
    }
    let ds: Vec<usize> = (0..6).filter(|d| dirs & (1 << d) != 0).collect();
    let mut all: Vec<NodeState> = Vec::new();
    for order in orders(&ds) {
        let mut states = vec![s];
        for &d in &order {
            let mut next: Vec<NodeState> = Vec::new();
            for st in &states {
                for o in release(kind, *st, d) {
                    if !next.contains(&o) {
                        next.push(o);
                    }
                }
            }
            states = next;
        }
        for st in states {
            if !all.contains(&st) {
                all.push(st);
            }
        }
    }
    all
}

struct FamilyCtx<'a> {
    file: &'a RuleFile,
    kind: FamilyKind,
}

type Dist = BTreeMap<u32, Poly>;

fn add_to(dist: &mut Dist, code: u32, p: &Poly, f: &RuleFile, loc: Loc) -> Result<(), RuleError> {
    let cur = dist.remove(&code).unwrap_or_default();
    let n = cur
        .add(p)
        .map_err(|_| f.err(loc, "probability expression too large"))?;
    if !n.is_zero() {
        dist.insert(code, n);
    }
    Ok(())
}

/// A readable description of a table input (`ctx`: the full context value of node families).
pub fn describe_input(kind: FamilyKind, input: usize, ctx: u8, ctx_bits: &[u8]) -> String {
    match kind {
        FamilyKind::Bond => {
            let (x, y, bx, by) = bond_from_index(input);
            format!(
                "{} {}{}{}",
                BOND_IN_NAMES[x as usize],
                BOND_IN_NAMES[y as usize],
                if bx { " bulk(X)" } else { "" },
                if by { " bulk(Y)" } else { "" }
            )
        }
        FamilyKind::Support => {
            let cls = |i: usize| CLASS_NAMES[((input >> i) & 7).min(N_CLASSES - 1)];
            format!(
                "{} SE={} S={} SW={}",
                if input & 1 == 1 {
                    "fluidized"
                } else {
                    "undisturbed"
                },
                cls(1),
                cls(4),
                cls(7)
            )
        }
        _ => {
            let mut s = format!("'{}'", NodeState::from_index(input).notation());
            for &b in ctx_bits {
                s.push_str(if ctx & (1 << b) != 0 { " " } else { " !" });
                s.push_str(CTX_NAMES[b as usize]);
            }
            s
        }
    }
}

pub fn describe_outcome(kind: FamilyKind, code: u32) -> String {
    match kind {
        FamilyKind::Bond => {
            let x = code & 3;
            let y = (code >> 2) & 3;
            let mut s = format!(
                "{} {}",
                BOND_OUT_NAMES[x as usize], BOND_OUT_NAMES[y as usize]
            );
            if code & 16 != 0 {
                s.push_str(" fluidize(X)");
            }
            if code & 32 != 0 {
                s.push_str(" fluidize(Y)");
            }
            s
        }
        FamilyKind::Support => SUPPORT_OUT_NAMES
            .get(code as usize)
            .copied()
            .unwrap_or("?")
            .into(),
        _ => {
            let (st, fl) = NodeState::decode(code);
            let mut s = st.notation();
            if fl {
                s.push_str(" fluidize");
            }
            s
        }
    }
}

impl FamilyCtx<'_> {
    fn err(&self, loc: Loc, msg: impl Into<String>) -> RuleError {
        self.file.err(loc, msg)
    }

    fn check_branch_sum(
        &self,
        probs: &[(&Poly, Loc)],
        loc: Loc,
        what: &str,
    ) -> Result<(), RuleError> {
        let mut sum = Poly::zero();
        for (p, l) in probs {
            if let Err(pt) = p.check_nonneg() {
                return Err(self.err(
                    *l,
                    format!(
                        "probability '{}' is negative at p_k={}, p_mu={}, p_g={}",
                        p, pt[0], pt[1], pt[2]
                    ),
                ));
            }
            sum = sum
                .add(p)
                .map_err(|_| self.err(*l, "probability expression too large"))?;
        }
        if sum != Poly::one() {
            return Err(self.err(
                loc,
                format!(
                    "branch probabilities of {what} sum to {sum}, not 1 for all parameter values"
                ),
            ));
        }
        Ok(())
    }

    /// All outcome codes an outcome spec gives for one input.
    fn outcome_states(
        &self,
        xc: &XCase,
        o: &Outcome,
        input: usize,
        loc: Loc,
    ) -> Result<Vec<u32>, RuleError> {
        match o {
            Outcome::Support(b) => Ok(vec![*b as u32]),
            Outcome::Bond { x, y, fx, fy } => {
                let (ix, iy, _, _) = bond_from_index(input);
                let (ox, oy) = if *x == 255 {
                    let keep = |s: u8, side: &str| -> Result<u8, RuleError> {
                        if s == SIDE_M {
                            Err(self.err(
                                loc,
                                format!(
                                    "`same` keeps no mover: the {side} side holds one (input {})",
                                    describe_input(self.kind, input, 0, &[])
                                ),
                            ))
                        } else {
                            Ok(s)
                        }
                    };
                    (keep(ix, "X")?, keep(iy, "Y")?)
                } else {
                    (*x, *y)
                };
                let _ = xc;
                Ok(vec![bond_out(ox, oy, *fx, *fy)])
            }
            Outcome::Node { op, fluidize } => {
                let s = NodeState::from_index(input);
                let states = match op {
                    NodeOut::Same => vec![s],
                    NodeOut::Literal(v) => {
                        let care = match &xc.pat {
                            Pattern::Node(n) => n.care,
                            _ => 0x1fff,
                        };
                        vec![state_of_slots((slots_of(s) & !care) | v)]
                    }
                    NodeOut::Stop(m) => {
                        let m = m.unwrap_or(MOVERS);
                        let v = place(s, m);
                        if v.is_empty() {
                            return Err(self.err(
                                loc,
                                format!(
                                    "no free slot to place the stopped movers of {}",
                                    s.notation()
                                ),
                            ));
                        }
                        v
                    }
                    NodeOut::Derive(DeriveKind::Elastic) => derive_elastic(s),
                    NodeOut::Derive(DeriveKind::Inelastic) => derive_inelastic(s),
                    NodeOut::Release(m) => release_each(self.kind, s, *m),
                };
                Ok(states.into_iter().map(|st| st.encode(*fluidize)).collect())
            }
        }
    }

    fn check_invariants(
        &self,
        xc: &XCase,
        input: usize,
        ctx: u8,
        out: u32,
        prob: &Poly,
        loc: Loc,
    ) -> Result<(), RuleError> {
        let what = || {
            format!(
                "case '{}' ({}) maps input {} to '{}'",
                xc.name,
                sym_name(self.kind, xc.sym),
                describe_input(self.kind, input, ctx, &self.file.context),
                describe_outcome(self.kind, out)
            )
        };
        let elastic = prob.at_pk_zero().is_zero();
        let (m_in, p_in, k_in, m_out, p_out, k_out) = match self.kind {
            FamilyKind::Support => return Ok(()),
            FamilyKind::Bond => {
                let (x, y, _, _) = bond_from_index(input);
                let (ox, oy) = ((out & 3) as u8, ((out >> 2) & 3) as u8);
                if (y == SIDE_W) != (oy == SIDE_W) || ox == SIDE_W {
                    return Err(self.err(
                        loc,
                        format!(
                            "{}: a wall side stays a wall and nothing else becomes one",
                            what()
                        ),
                    ));
                }
                let mass = |s: u8| (s == SIDE_M || s == SIDE_R) as i32;
                let mass_o = |s: u8| (s == SIDE_A || s == SIDE_R) as i32;
                (
                    mass(x) + mass(y),
                    ((x == SIDE_M) as i32 - (y == SIDE_M) as i32, 0),
                    (x == SIDE_M) as i32 + (y == SIDE_M) as i32,
                    mass_o(ox) + mass_o(oy),
                    ((oy == SIDE_A) as i32 - (ox == SIDE_A) as i32, 0),
                    (ox == SIDE_A) as i32 + (oy == SIDE_A) as i32,
                )
            }
            _ => {
                let s = NodeState::from_index(input);
                let (o, _) = NodeState::decode(out);
                if !output_valid(self.kind, o) {
                    let rule = if self.kind == FamilyKind::Friction {
                        "a mover with velocity c_d must have arrived through an empty half-bond d+3"
                    } else {
                        "a mover may not leave through a half-bond holding a rest particle"
                    };
                    return Err(self.err(loc, format!("{}: {rule}", what())));
                }
                let (pi, po) = (s.momentum(), o.momentum());
                (
                    s.mass() as i32,
                    pi,
                    s.kinetic() as i32,
                    o.mass() as i32,
                    po,
                    o.kinetic() as i32,
                )
            }
        };
        if m_in != m_out {
            return Err(self.err(
                loc,
                format!(
                    "{}: mass {} → {} (mass is always conserved)",
                    what(),
                    m_in,
                    m_out
                ),
            ));
        }
        if xc.keeps.contains(&Inv::Momentum) && p_in != p_out {
            return Err(self.err(
                loc,
                format!(
                    "{}: momentum ({},{}) → ({},{}) not conserved (declared invariant)",
                    what(),
                    p_in.0,
                    p_in.1,
                    p_out.0,
                    p_out.1
                ),
            ));
        }
        if xc.keeps.contains(&Inv::Energy) {
            if elastic && k_in != k_out {
                return Err(self.err(
                    loc,
                    format!("{}: kinetic energy {} → {} in an elastic branch (probability vanishing at p_k = 0)", what(), k_in, k_out),
                ));
            }
            if k_out > k_in {
                return Err(self.err(
                    loc,
                    format!("{}: kinetic energy increases {} → {}", what(), k_in, k_out),
                ));
            }
        }
        Ok(())
    }

    /// The distribution a case image gives for an input.
    fn case_dist(&self, xc: &XCase, input: usize, ctx: u8) -> Result<Dist, RuleError> {
        let mut dist = Dist::new();
        for (prob, outs, bloc) in &xc.branches {
            let mut codes: Vec<u32> = Vec::new();
            for o in outs {
                for c in self.outcome_states(xc, o, input, *bloc)? {
                    if !codes.contains(&c) {
                        codes.push(c);
                    }
                }
            }
            let share = prob
                .scale(super::poly::Rat::new(1, codes.len() as i128).expect("nonzero"))
                .map_err(|_| self.err(*bloc, "probability expression too large"))?;
            for c in codes {
                self.check_invariants(xc, input, ctx, c, prob, *bloc)?;
                add_to(&mut dist, c, &share, self.file, *bloc)?;
            }
        }
        Ok(dist)
    }
}

/// Expanded each-rule: for each direction, its branches.
type EachTable = [Option<(Vec<(Poly, EachAction, bool)>, Loc)>; 6];

fn expand_eaches(fc: &FamilyCtx, pass: &Pass) -> Result<EachTable, RuleError> {
    let mut t: EachTable = Default::default();
    for e in &pass.eaches {
        let probs: Vec<(&Poly, Loc)> = e.branches.iter().map(|b| (&b.prob, b.loc)).collect();
        if e.branches.is_empty() {
            return Err(fc.err(e.loc, "`each` rule without branches"));
        }
        fc.check_branch_sum(&probs, e.loc, "this each-rule")?;
        for g in sym_group(fc.file.symmetry) {
            for d in 0..6 {
                if e.dirs & (1 << d) == 0 {
                    continue;
                }
                let gd = g.dir(d);
                let mut br: Vec<(Poly, EachAction, bool)> = e
                    .branches
                    .iter()
                    .map(|b| {
                        let a = match b.action {
                            EachAction::Turn(x) => EachAction::Turn(g.dir(x)),
                            a => a,
                        };
                        (b.prob.clone(), a, b.fluidize)
                    })
                    .collect();
                br.sort_by(|a, b| format!("{:?}", a).cmp(&format!("{:?}", b)));
                match &t[gd] {
                    Some((old, l)) if *old != br => {
                        return Err(fc.err(
                            e.loc,
                            format!("each-rule gives direction {} other branches than the each-rule at line {}", DIR_NAMES[gd], l.line),
                        ));
                    }
                    _ => t[gd] = Some((br, e.loc)),
                }
            }
        }
    }
    Ok(t)
}

fn each_dist(
    fc: &FamilyCtx,
    t: &EachTable,
    input: usize,
    keeps: &[Inv],
    loc: Loc,
) -> Result<Dist, RuleError> {
    let s = NodeState::from_index(input);
    let dirs: Vec<usize> = (0..6).filter(|d| s.node & (1 << d) != 0).collect();
    // Enumerate every combination of branch choices.
    let choices: Vec<Vec<(Poly, EachAction, bool)>> = dirs
        .iter()
        .map(|&d| {
            t[d].as_ref()
                .map(|(b, _)| b.clone())
                .unwrap_or_else(|| vec![(Poly::one(), EachAction::Keep, false)])
        })
        .collect();
    let mut dist = Dist::new();
    let mut idx = vec![0usize; dirs.len()];
    loop {
        let mut prob = Poly::one();
        let mut stops = 0u8;
        let mut turns: Vec<(usize, usize)> = Vec::new();
        let mut fl = false;
        for (k, &d) in dirs.iter().enumerate() {
            let (p, a, f) = &choices[k][idx[k]];
            prob = prob
                .mul(p)
                .map_err(|_| fc.err(loc, "probability expression too large"))?;
            fl |= *f;
            match a {
                EachAction::Keep => {}
                EachAction::Stop => stops |= 1 << d,
                EachAction::Turn(to) => turns.push((d, *to)),
            }
        }
        if !prob.is_zero() {
            let mut st = s;
            for (from, to) in turns {
                let cand = NodeState::new((st.node & !(1 << from)) | (1 << to), st.hb);
                if st.node & (1 << to) == 0 && output_valid(fc.kind, cand) {
                    st = cand;
                }
            }
            let placed = place(st, stops);
            if placed.is_empty() {
                return Err(fc.err(
                    loc,
                    format!(
                        "no free slot to place the stopped movers of {}",
                        s.notation()
                    ),
                ));
            }
            let share = prob
                .scale(super::poly::Rat::new(1, placed.len() as i128).expect("nonzero"))
                .map_err(|_| fc.err(loc, "probability expression too large"))?;
            let xc = XCase {
                case: usize::MAX,
                sym: Sym::ID,
                pat: Pattern::Node(NodePattern {
                    care: 0,
                    val: 0,
                    ctx_care: 0,
                    ctx_val: 0,
                    movers: None,
                    rest: None,
                }),
                branches: vec![],
                keeps: keeps.to_vec(),
                loc,
                name: "each".into(),
            };
            for p in placed {
                let code = p.encode(fl);
                fc.check_invariants(&xc, input, 0, code, &prob, loc)?;
                add_to(&mut dist, code, &share, fc.file, loc)?;
            }
        }
        // advance the odometer
        let mut k = 0;
        loop {
            if k == idx.len() {
                return Ok(dist);
            }
            idx[k] += 1;
            if idx[k] < choices[k].len() {
                break;
            }
            idx[k] = 0;
            k += 1;
        }
    }
}

/// Provenance of one expanded entry: which case of each pass decided it.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct Provenance {
    /// Per pass: case name ("default", "each") and the line it starts on.
    pub steps: Vec<(String, usize)>,
}

/// A fully expanded family with per-entry provenance (for auditing tools).
pub struct ExpandedFamily {
    pub table: FamilyTable,
    /// Per input (in table order): its outcome distribution.
    pub dists: Vec<Option<Vec<(u32, Poly)>>>,
    pub provenance: Vec<Provenance>,
    pub cases: usize,
    pub by_default: usize,
}

struct PassX {
    xcases: Vec<XCase>,
    eaches: Option<EachTable>,
    default: Option<XCase>,
    default_each: bool,
    default_loc: Loc,
}

fn prepare_pass(fc: &FamilyCtx, pass: &Pass) -> Result<PassX, RuleError> {
    let f = fc.file;
    let mut xcases = Vec::new();
    for (ci, c) in pass.cases.iter().enumerate() {
        let Some((pat, _)) = &c.pattern else {
            return Err(fc.err(c.loc, format!("case '{}' has no `when` line", c.name)));
        };
        if c.branches.is_empty() {
            return Err(fc.err(
                c.loc,
                format!("case '{}' has no branches (`EXPR -> OUTCOME`)", c.name),
            ));
        }
        let probs: Vec<(&Poly, Loc)> = c.branches.iter().map(|b| (&b.prob, b.loc)).collect();
        fc.check_branch_sum(&probs, c.loc, &format!("case '{}'", c.name))?;
        let sym = c.symmetry.unwrap_or(f.symmetry);
        if let Pattern::Node(n) = pat
            && n.ctx_care != 0
            && sym == SymSpec::D6
        {
            return Err(fc.err(c.loc, format!("case '{}' depends on the context (gravity's direction) and cannot be rotated: give it `symmetry mirror` or `symmetry none`", c.name)));
        }
        for g in sym_group(sym) {
            xcases.push(XCase {
                case: ci,
                sym: g,
                pat: sym_pattern(fc.kind, g, pat),
                branches: c
                    .branches
                    .iter()
                    .map(|b| {
                        (
                            b.prob.clone(),
                            b.outcomes
                                .iter()
                                .map(|(o, _)| sym_outcome(fc.kind, g, o))
                                .collect(),
                            b.loc,
                        )
                    })
                    .collect(),
                keeps: c.keeps.clone().unwrap_or_else(|| f.invariants.clone()),
                loc: c.loc,
                name: c.name.clone(),
            });
        }
    }
    let eaches = if pass.eaches.is_empty() {
        None
    } else {
        Some(expand_eaches(fc, pass)?)
    };
    let mut default = None;
    let mut default_each = false;
    let mut default_loc = pass.loc;
    match &pass.default {
        None => {
            if eaches.is_some() {
                default_each = true;
            }
        }
        Some((rule, loc)) => {
            default_loc = *loc;
            let any = match fc.kind {
                FamilyKind::Bond => Pattern::Bond(BondPattern {
                    x: 7,
                    y: 15,
                    bx: None,
                    by: None,
                }),
                FamilyKind::Support => Pattern::Support(SupportPattern {
                    fluid: None,
                    se: 0x3f,
                    s: 0x3f,
                    sw: 0x3f,
                }),
                _ => Pattern::Node(NodePattern {
                    care: 0,
                    val: 0,
                    ctx_care: 0,
                    ctx_val: 0,
                    movers: None,
                    rest: None,
                }),
            };
            let mk = |branches| XCase {
                case: usize::MAX,
                sym: Sym::ID,
                pat: any.clone(),
                branches,
                keeps: f.invariants.clone(),
                loc: *loc,
                name: "default".into(),
            };
            match rule {
                DefaultRule::Same => {
                    let o = if fc.kind == FamilyKind::Bond {
                        Outcome::Bond {
                            x: 255,
                            y: 255,
                            fx: false,
                            fy: false,
                        }
                    } else {
                        Outcome::Node {
                            op: NodeOut::Same,
                            fluidize: false,
                        }
                    };
                    default = Some(mk(vec![(Poly::one(), vec![o], *loc)]));
                }
                DefaultRule::Support(b) => {
                    default = Some(mk(vec![(Poly::one(), vec![Outcome::Support(*b)], *loc)]))
                }
                DefaultRule::Each => {
                    if eaches.is_none() {
                        return Err(fc.err(*loc, "`default each` but this pass has no each-rules"));
                    }
                    default_each = true;
                }
                DefaultRule::Branches(bs) => {
                    if bs.is_empty() {
                        return Err(fc.err(*loc, "`default` without branches (write `default same` or branch lines below it)"));
                    }
                    let probs: Vec<(&Poly, Loc)> = bs.iter().map(|b| (&b.prob, b.loc)).collect();
                    fc.check_branch_sum(&probs, *loc, "the default")?;
                    default = Some(mk(bs
                        .iter()
                        .map(|b| {
                            (
                                b.prob.clone(),
                                b.outcomes.iter().map(|(o, _)| o.clone()).collect(),
                                b.loc,
                            )
                        })
                        .collect()));
                }
            }
            if eaches.is_some() && !default_each {
                return Err(fc.err(*loc, "a pass with each-rules uses them as its default; remove this default or write `default each`"));
            }
        }
    }
    Ok(PassX {
        xcases,
        eaches,
        default,
        default_each,
        default_loc,
    })
}

fn pass_dist(
    fc: &FamilyCtx,
    pass: &Pass,
    px: &PassX,
    input: usize,
    ctx: u8,
) -> Result<(Dist, (String, usize)), RuleError> {
    let mut found: Option<(Dist, &XCase)> = None;
    for xc in &px.xcases {
        if !matches(&xc.pat, input, ctx) {
            continue;
        }
        let d = fc.case_dist(xc, input, ctx)?;
        match &found {
            None => found = Some((d, xc)),
            Some((d0, x0)) => {
                if *d0 != d {
                    let msg = if x0.case == xc.case {
                        format!(
                            "case '{}' is not invariant under its symmetry: its images ({} and {}) give input {} different outcomes; restrict the pattern or use a smaller symmetry",
                            xc.name,
                            sym_name(fc.kind, x0.sym),
                            sym_name(fc.kind, xc.sym),
                            describe_input(fc.kind, input, ctx, &fc.file.context)
                        )
                    } else {
                        format!(
                            "case '{}' ({}) claims input {} that case '{}' (line {}, {}) already claims with other outcomes",
                            xc.name,
                            sym_name(fc.kind, xc.sym),
                            describe_input(fc.kind, input, ctx, &fc.file.context),
                            x0.name,
                            x0.loc.line,
                            sym_name(fc.kind, x0.sym)
                        )
                    };
                    return Err(fc.err(xc.loc, msg));
                }
            }
        }
    }
    if let Some((d, xc)) = found {
        return Ok((d, (xc.name.clone(), xc.loc.line)));
    }
    if px.default_each {
        let t = px.eaches.as_ref().expect("each table");
        let d = each_dist(fc, t, input, &fc.file.invariants, px.default_loc)?;
        return Ok((d, ("each".into(), px.default_loc.line)));
    }
    if let Some(xc) = &px.default {
        let d = fc.case_dist(xc, input, ctx)?;
        return Ok((d, ("default".into(), xc.loc.line)));
    }
    Err(fc.err(
        pass.loc,
        format!(
            "input {} is claimed by no case and pass '{}' declares no default",
            describe_input(fc.kind, input, ctx, &fc.file.context),
            pass.name
        ),
    ))
}

/// Builder of the compact table encoding, shared by all families of one table set.
pub struct Encoder {
    pub exprs: Vec<Poly>,
    expr_ids: BTreeMap<Poly, u32>,
}

impl Default for Encoder {
    fn default() -> Self {
        Self::new()
    }
}

impl Encoder {
    pub fn new() -> Self {
        let mut e = Encoder {
            exprs: vec![],
            expr_ids: BTreeMap::new(),
        };
        e.expr(&Poly::zero());
        e.expr(&Poly::one());
        e
    }
    pub fn expr(&mut self, p: &Poly) -> u32 {
        if let Some(i) = self.expr_ids.get(p) {
            return *i;
        }
        let i = self.exprs.len() as u32;
        self.exprs.push(p.clone());
        self.expr_ids.insert(p.clone(), i);
        i
    }
}

fn encode_dist(
    enc: &mut Encoder,
    dist: &Dist,
    prog: &mut Vec<u32>,
    progs: &mut BTreeMap<Vec<u32>, u32>,
) -> u32 {
    let mut groups: BTreeMap<Poly, Vec<u32>> = BTreeMap::new();
    for (c, p) in dist {
        groups.entry(p.clone()).or_default().push(*c);
    }
    if groups.len() == 1 {
        let (_, outs) = groups.iter().next().expect("one group");
        if outs.len() == 1 {
            return DET | outs[0];
        }
    }
    let mut branches: Vec<(u32, Vec<u32>)> = groups
        .iter()
        .map(|(p, outs)| {
            // A branch's probability is the total over its (equally likely) outcomes.
            let total = p
                .scale(super::poly::Rat::int(outs.len() as i128))
                .expect("small polynomial");
            (enc.expr(&total), outs.clone())
        })
        .collect();
    branches.sort_by_key(|b| b.1[0]);
    let mut code = vec![branches.len() as u32];
    for (id, outs) in branches {
        code.push(id | (outs.len() as u32) << 16);
        code.extend(outs);
    }
    if let Some(off) = progs.get(&code) {
        return *off;
    }
    let off = prog.len() as u32;
    prog.extend(&code);
    progs.insert(code, off);
    off
}

/// Expand one parsed file into its table.
pub fn expand_family(f: &RuleFile, enc: &mut Encoder) -> Result<ExpandedFamily, RuleError> {
    let kind = f.family;
    let fc = FamilyCtx { file: f, kind };
    if f.passes.is_empty() {
        return Err(f.err(
            f.family_loc,
            format!(
                "the {} family declares no case, each-rule or default",
                kind.name()
            ),
        ));
    }
    if matches!(kind, FamilyKind::Bond | FamilyKind::Support) && f.passes.len() > 1 {
        return Err(f.err(
            f.passes[1].loc,
            format!("the {} family has a single pass", kind.name()),
        ));
    }
    let pxs: Vec<PassX> = f
        .passes
        .iter()
        .map(|p| prepare_pass(&fc, p))
        .collect::<Result<_, _>>()?;
    let (n_ctx, per_ctx) = match kind {
        FamilyKind::Bond => (1, BOND_INPUTS),
        FamilyKind::Support => (1, SUPPORT_INPUTS),
        _ => (1usize << f.context.len(), NODE_INPUTS),
    };
    let mut entries = Vec::with_capacity(n_ctx * per_ctx);
    let mut prog = Vec::new();
    let mut progs = BTreeMap::new();
    let mut dists = Vec::with_capacity(n_ctx * per_ctx);
    let mut provenance = Vec::with_capacity(n_ctx * per_ctx);
    let mut by_default = 0;
    for ci in 0..n_ctx {
        let mut ctx = 0u8;
        for (k, b) in f.context.iter().enumerate() {
            if ci & (1 << k) != 0 {
                ctx |= 1 << b;
            }
        }
        for input in 0..per_ctx {
            let valid = match kind {
                FamilyKind::Bond => true,
                FamilyKind::Support => support_from_index(input).is_some(),
                _ => input_valid(kind, NodeState::from_index(input)) && ctx_possible(ctx),
            };
            if !valid {
                entries.push(INVALID);
                dists.push(None);
                provenance.push(Provenance::default());
                continue;
            }
            let mut dist: Dist = BTreeMap::new();
            dist.insert(
                match kind {
                    FamilyKind::Bond | FamilyKind::Support => u32::MAX,
                    _ => NodeState::from_index(input).encode(false),
                },
                Poly::one(),
            );
            let mut prov = Provenance::default();
            if matches!(kind, FamilyKind::Bond | FamilyKind::Support) {
                let (d, p) = pass_dist(&fc, &f.passes[0], &pxs[0], input, ctx)?;
                dist = d;
                prov.steps.push(p);
            } else {
                for (pi, pass) in f.passes.iter().enumerate() {
                    let mut next = Dist::new();
                    let mut step = None;
                    for (code, p) in &dist {
                        let (st, fl) = NodeState::decode(*code);
                        let (d, pr) = pass_dist(&fc, pass, &pxs[pi], st.index(), ctx)?;
                        if step.is_none() || st.index() == input {
                            step = Some(pr);
                        }
                        for (c2, p2) in d {
                            let c2 = if fl { c2 | OUT_FLUIDIZE } else { c2 };
                            let pp = p
                                .mul(&p2)
                                .map_err(|_| f.err(pass.loc, "probability expression too large"))?;
                            add_to(&mut next, c2, &pp, f, pass.loc)?;
                        }
                    }
                    dist = next;
                    prov.steps.push(step.unwrap_or_default());
                }
            }
            if prov
                .steps
                .iter()
                .all(|(n, _)| n == "default" || n == "each")
            {
                by_default += 1;
            }
            entries.push(encode_dist(enc, &dist, &mut prog, &mut progs));
            dists.push(Some(dist.into_iter().collect()));
            provenance.push(prov);
        }
    }
    let cases = f.passes.iter().map(|p| p.cases.len()).sum();
    Ok(ExpandedFamily {
        table: FamilyTable {
            ctx_bits: f.context.clone(),
            n_ctx: n_ctx as u32,
            entries,
            prog,
        },
        dists,
        provenance,
        cases,
        by_default,
    })
}
