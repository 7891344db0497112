//! The tables build.rs expanded from `rules/` (the default, fast path: no parsing at run time).

#[rustfmt::skip]
#[allow(clippy::all, dead_code)]
mod generated {
    include!(concat!(env!("OUT_DIR"), "/tables.rs"));
}

use crate::ruleset::circuit::Circuit;
use crate::ruleset::poly::{Poly, Rat};
use crate::ruleset::{FamilyTable, RULE_FILES, TableSet};
use std::sync::OnceLock;

fn fam(entries: &[u32], prog: &[u32], ctx: &[u8]) -> FamilyTable {
    let n_ctx = (entries.len() / crate::ruleset::lattice::NODE_INPUTS).max(1) as u32;
    FamilyTable {
        ctx_bits: ctx.to_vec(),
        n_ctx,
        entries: entries.to_vec(),
        prog: prog.to_vec(),
    }
}

/// The built-in table set.
pub fn tables() -> &'static TableSet {
    static T: OnceLock<TableSet> = OnceLock::new();
    T.get_or_init(|| {
        use generated::*;
        let exprs = EXPRS
            .iter()
            .map(|terms| {
                let mut p = Poly::zero();
                for &(a, b, g, n, d) in terms.iter() {
                    p.terms.insert([a, b, g], Rat { num: n, den: d });
                }
                p
            })
            .collect();
        let mut support = fam(&SUPPORT_ENTRIES, &SUPPORT_PROG, SUPPORT_CTX);
        support.n_ctx = 1;
        let mut bond = fam(&BOND_ENTRIES, &BOND_PROG, BOND_CTX);
        bond.n_ctx = 1;
        TableSet {
            exprs,
            collision: fam(&COLLISION_ENTRIES, &COLLISION_PROG, COLLISION_CTX),
            friction: fam(&FRICTION_ENTRIES, &FRICTION_PROG, FRICTION_CTX),
            gravity: fam(&GRAVITY_ENTRIES, &GRAVITY_PROG, GRAVITY_CTX),
            bond,
            support,
            persist: PERSIST,
            memory: MEMORY,
            hashes: RULE_HASHES
                .iter()
                .zip(RULE_FILES)
                .map(|((_, h), n)| (n.to_string(), *h))
                .collect(),
        }
    })
}

/// Version of the generator that produced the built-in tables.
pub fn generator() -> &'static str {
    generated::GENERATOR
}

/// The built-in rule circuits, in family order (synthesized and checked by build.rs).
pub fn circuits() -> &'static [Circuit; 5] {
    static C: OnceLock<[Circuit; 5]> = OnceLock::new();
    C.get_or_init(|| {
        generated::CIRCUITS.map(|w| Circuit::from_words(w).expect("build.rs wrote a circuit"))
    })
}

/// Evaluate a built-in family's circuit (family order of `TableSet::families`) with its
/// straight-line code from build.rs: `planes` one word per variable, `out` one per output.
pub fn eval_circuit(family: usize, planes: &[u64], out: &mut [u64]) {
    fn run<const V: usize, const O: usize>(
        f: fn(&[u64; V]) -> [u64; O],
        planes: &[u64],
        out: &mut [u64],
    ) {
        let v: &[u64; V] = planes.try_into().expect("one plane per variable");
        out.copy_from_slice(&f(v));
    }
    match family {
        0 => run(generated::collision_circuit, planes, out),
        1 => run(generated::friction_circuit, planes, out),
        2 => run(generated::gravity_circuit, planes, out),
        3 => run(generated::bond_circuit, planes, out),
        _ => run(generated::support_circuit, planes, out),
    }
}
