//! Tools to audit and edit rule tables: node drawings, full dumps with provenance, diffs of
//! two rule sets, and the audit of declared cases against the model's principles. They read
//! a `Compiled` rule set only (`gmlg rules` prints what they give).

use super::expand::describe::{describe_context, describe_outcome};
use super::expand::principles::{derive_elastic, derive_inelastic, place};
use super::lattice::*;
use super::poly::{Poly, Rat};
use super::tables::context_value;
use super::{Compiled, FamilyKind};

/// Draw a node as an ASCII hexagon: movers as arrows on their direction, rest particles on
/// their half-bonds as `o`, the centre in the middle (`(o)` occupied, `( )` free).
pub fn draw_node(s: NodeState) -> Vec<String> {
    const ARROWS: [&str; 6] = ["^", "/", "\\", "v", "/", "\\"];
    let cell = |d: usize| -> String {
        let m = if s.node & (1 << d) != 0 {
            ARROWS[d]
        } else {
            " "
        };
        let r = if s.hb & (1 << d) != 0 { "o" } else { "." };
        match d {
            0..=2 => format!("{r}{m}"),
            _ => format!("{m}{r}"),
        }
    };
    let c = if s.centre() { "(o)" } else { "( )" };
    vec![
        format!("     {}     ", cell(0)),
        format!(" {}     {} ", cell(5), cell(1)),
        format!("    {}    ", c),
        format!(" {}     {} ", cell(4), cell(2)),
        format!("     {}     ", cell(3)),
    ]
}

/// Place several drawings side by side with captions under them.
pub fn side_by_side(items: &[(Vec<String>, String)]) -> String {
    let w = items
        .iter()
        .map(|(_, c)| c.chars().count().max(13))
        .collect::<Vec<_>>();
    let mut out = String::new();
    for row in 0..5 {
        for (k, (d, _)) in items.iter().enumerate() {
            out.push_str(&format!("{:<width$}  ", d[row], width = w[k]));
        }
        out.push('\n');
    }
    for (k, (_, c)) in items.iter().enumerate() {
        out.push_str(&format!("{:<width$}  ", c, width = w[k]));
    }
    out.push('\n');
    out
}

/// Decode a table index of a node family into (context index, state).
pub fn node_input(i: usize) -> (usize, NodeState) {
    (i / NODE_INPUTS, NodeState::from_index(i % NODE_INPUTS))
}

pub fn family_index(kind: FamilyKind) -> usize {
    FamilyKind::ALL
        .iter()
        .position(|k| *k == kind)
        .expect("family")
}

/// A readable description of an input of any family.
pub fn describe_input(c: &Compiled, kind: FamilyKind, i: usize) -> String {
    let f = &c.files[family_index(kind)];
    match kind {
        FamilyKind::Bond | FamilyKind::Support => {
            super::expand::describe::describe_input(kind, i, 0, &[])
        }
        _ => {
            let (ci, s) = node_input(i);
            let ctx = context_value(&f.context, ci);
            s.notation() + &describe_context(ctx, &f.context)
        }
    }
}

/// One row of a dump: an (input, outcome) pair.
#[derive(Clone, Debug)]
pub struct DumpRow {
    pub family: String,
    pub index: usize,
    pub context: usize,
    pub half_bonds: u8,
    pub node: u8,
    pub input: String,
    pub outcome: String,
    pub outcome_code: u32,
    /// Probability of this outcome, symbolic.
    pub probability: String,
    pub branch: usize,
    pub case: String,
    pub source: String,
}

/// Every (input, outcome) of every family, with provenance.
pub fn dump(c: &Compiled) -> Vec<DumpRow> {
    let mut rows = Vec::new();
    for (fi, (f, x)) in c.files.iter().zip(&c.expanded).enumerate() {
        let kind = FamilyKind::ALL[fi];
        for (i, d) in x.dists.iter().enumerate() {
            let Some(d) = d else { continue };
            let prov = &x.provenance[i];
            let case = prov
                .steps
                .iter()
                .map(|(n, _)| n.clone())
                .collect::<Vec<_>>()
                .join(" + ");
            let source = prov
                .steps
                .iter()
                .map(|(_, l)| format!("{}:{l}", f.path))
                .collect::<Vec<_>>()
                .join(" + ");
            let (ctx, hb, node) = if kind.is_node() {
                let (ctx, s) = node_input(i);
                (ctx, s.hb, s.node)
            } else {
                (0, 0, 0)
            };
            // Group outcomes into branches exactly as the table encodes them.
            let groups = super::expand::branches(d.iter().map(|(o, p)| (o, p)));
            for (b, (p, outs)) in groups.iter().enumerate() {
                for o in outs {
                    rows.push(DumpRow {
                        family: kind.name().into(),
                        index: i,
                        context: ctx,
                        half_bonds: hb,
                        node,
                        input: describe_input(c, kind, i),
                        outcome: describe_outcome(kind, *o),
                        outcome_code: *o,
                        probability: p.to_string(),
                        branch: b,
                        case: case.clone(),
                        source: source.clone(),
                    });
                }
            }
        }
    }
    rows
}

/// An input whose outcomes differ between two rule sets.
#[derive(Clone, Debug)]
pub struct DiffEntry {
    pub family: FamilyKind,
    pub index: usize,
    pub input: String,
    pub a: Vec<(u32, Poly)>,
    pub b: Vec<(u32, Poly)>,
}

/// Every input whose outcomes or probabilities differ between two compiled rule sets.
pub fn diff(a: &Compiled, b: &Compiled) -> Vec<DiffEntry> {
    let mut out = Vec::new();
    for (fi, kind) in FamilyKind::ALL.iter().enumerate() {
        let (xa, xb) = (&a.expanded[fi], &b.expanded[fi]);
        let n = xa.dists.len().max(xb.dists.len());
        // Node families with different context lists are compared input by input in the
        // first set's layout; other layouts are reported per input as well.
        let same_layout = !kind.is_node() || a.files[fi].context == b.files[fi].context;
        for i in 0..n {
            let da = xa.dists.get(i).cloned().flatten().unwrap_or_default();
            let db = if same_layout {
                xb.dists.get(i).cloned().flatten().unwrap_or_default()
            } else {
                vec![]
            };
            if da != db {
                out.push(DiffEntry {
                    family: *kind,
                    index: i,
                    input: describe_input(a, *kind, i),
                    a: da,
                    b: db,
                });
            }
        }
    }
    out
}

fn uniform(states: &[NodeState], p: &Poly, fl: bool, out: &mut Vec<(u32, Poly)>) {
    let share = p
        .scale(Rat::new(1, states.len() as i128).expect("nonzero"))
        .expect("small");
    for s in states {
        let code = s.encode(fl);
        match out.iter_mut().find(|(c, _)| *c == code) {
            Some(e) => e.1 = e.1.add(&share).expect("small"),
            None => out.push((code, share.clone())),
        }
    }
}

/// The distribution the model's principles give for an input, where MODEL.md states one:
/// collision (maximum mixing / maximum dissipation / exchange), friction (each mover stops
/// with p_mu), bond rules (MODEL.md §5.4), support (MODEL.md §3.1 starting point).
pub fn principle(kind: FamilyKind, i: usize) -> Option<Vec<(u32, Poly)>> {
    let pk = Poly::var(0);
    let pmu = Poly::var(1);
    let one = Poly::one();
    let mut out: Vec<(u32, Poly)> = Vec::new();
    match kind {
        FamilyKind::Collision => {
            let s = NodeState::from_index(i % NODE_INPUTS);
            uniform(&derive_elastic(s), &pk, false, &mut out);
            uniform(&derive_inelastic(s), &one.sub(&pk).ok()?, false, &mut out);
        }
        FamilyKind::Friction => {
            let s = NodeState::from_index(i % NODE_INPUTS);
            let m = s.movers();
            let keep = one.sub(&pmu).ok()?;
            for stop in 0u8..64 {
                if stop & !m != 0 {
                    continue;
                }
                let mut p = Poly::one();
                for d in 0..6 {
                    if m & (1 << d) != 0 {
                        p = p
                            .mul(if stop & (1 << d) != 0 { &pmu } else { &keep })
                            .ok()?;
                    }
                }
                uniform(&place(s, stop), &p, stop != m, &mut out);
            }
        }
        FamilyKind::Bond => {
            let (x, y, kx, ky) = bond_from_index(i);
            let (bx, by) = (kx != 0, ky != 0);
            let mut put =
                |a: u8, b: u8, fx: bool, fy: bool, p: Poly| out.push((bond_out(a, b, fx, fy), p));
            let q = one.sub(&pmu).ok()?;
            match (x, y) {
                (SIDE_M, SIDE_EMPTY) => put(SIDE_EMPTY, SIDE_A, false, false, one),
                (SIDE_EMPTY, SIDE_M) => put(SIDE_A, SIDE_EMPTY, false, false, one),
                (SIDE_M, SIDE_M) => {
                    put(SIDE_A, SIDE_A, false, false, pk.clone());
                    put(SIDE_R, SIDE_R, false, false, one.sub(&pk).ok()?);
                }
                (SIDE_M, SIDE_R) if by => {
                    put(SIDE_R, SIDE_R, false, false, pmu);
                    put(SIDE_R, SIDE_A, false, true, q);
                }
                (SIDE_M, SIDE_R) => put(SIDE_R, SIDE_A, false, false, one),
                (SIDE_R, SIDE_M) if bx => {
                    put(SIDE_R, SIDE_R, false, false, pmu);
                    put(SIDE_A, SIDE_R, true, false, q);
                }
                (SIDE_R, SIDE_M) => put(SIDE_A, SIDE_R, false, false, one),
                (SIDE_M, SIDE_W) => {
                    put(SIDE_R, SIDE_W, false, false, pmu);
                    put(SIDE_A, SIDE_W, false, false, q);
                }
                (a, b) => put(a, b, false, false, one),
            }
        }
        FamilyKind::Support => {
            let (fl, se, s, sw) = support_from_index(i)?;
            let firm = |c: u8| matches!(CLASS_NAMES[c as usize], "solid" | "bulk" | "perched");
            let bulk = if fl {
                firm(se) && firm(sw)
            } else {
                (firm(se) as u8 + firm(s) as u8 + firm(sw) as u8) >= 2
            };
            out.push((bulk as u32, one));
        }
        FamilyKind::Gravity => return None,
    }
    out.retain(|(_, p)| !p.is_zero());
    out.sort_by_key(|(c, _)| *c);
    Some(out)
}

/// Entries whose declared outcomes deviate from the principles: (family, index, input,
/// provenance, table distribution, principle distribution).
pub fn audit(c: &Compiled) -> Vec<(DiffEntry, String)> {
    let mut out = Vec::new();
    for (fi, kind) in FamilyKind::ALL.iter().enumerate() {
        let x = &c.expanded[fi];
        for (i, d) in x.dists.iter().enumerate() {
            let Some(d) = d else { continue };
            let Some(mut want) = principle(*kind, i) else {
                continue;
            };
            let mut got = d.clone();
            got.sort_by_key(|(c, _)| *c);
            want.sort_by_key(|(c, _)| *c);
            // The support family may answer `perched` where the principle says bulk.
            if *kind == FamilyKind::Support {
                for g in got.iter_mut() {
                    if g.0 == 2 {
                        g.0 = 1;
                    }
                }
            }
            if got != want {
                let prov = x.provenance[i]
                    .steps
                    .iter()
                    .map(|(n, l)| format!("{n} ({}:{l})", c.files[fi].path))
                    .collect::<Vec<_>>()
                    .join(" + ");
                out.push((
                    DiffEntry {
                        family: *kind,
                        index: i,
                        input: describe_input(c, *kind, i),
                        a: got,
                        b: want,
                    },
                    prov,
                ));
            }
        }
    }
    out
}
