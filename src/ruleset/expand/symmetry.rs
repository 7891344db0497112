//! The symmetry groups of rule files and their action on patterns and outcomes: a case is
//! expanded into one image per group element.

use crate::ruleset::lattice::{SIDE_W, Sym, mirror_ctx};
use crate::ruleset::parse::*;

/// The elements of a symmetry.
pub(super) fn sym_group(s: SymSpec) -> Vec<Sym> {
    match s {
        SymSpec::D6 => Sym::d6(),
        SymSpec::Mirror => vec![Sym::ID, Sym::MIRROR],
        SymSpec::Swap => vec![Sym::ID, Sym::MIRROR], // MIRROR stands for the X↔Y swap in the bond family
        SymSpec::None => vec![Sym::ID],
    }
}

/// How an image was obtained, for messages.
pub(super) fn sym_name(kind: FamilyKind, s: Sym) -> String {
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

/// The image of pattern slots (see `NodePattern`): movers and half-bonds move, the centre stays.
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

pub(super) fn sym_outcome(kind: FamilyKind, g: Sym, o: &Outcome) -> Outcome {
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

pub(super) fn sym_pattern(kind: FamilyKind, g: Sym, p: &Pattern) -> Pattern {
    match p {
        Pattern::Node(n) => Pattern::Node(sym_node_pattern(g, n)),
        Pattern::Bond(b) if g.mirror => Pattern::Bond(BondPattern {
            x: b.y & !(1 << SIDE_W),
            y: b.x,
            kx: b.ky,
            ky: b.kx,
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
