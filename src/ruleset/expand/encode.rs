//! The compact encoding of distributions (layout in `tables`): an entry is a certain outcome
//! or the offset of a branch program; expressions are numbered once for the whole table set.

use super::Dist;
use crate::ruleset::poly::{Poly, Rat};
use crate::ruleset::tables::DET;
use std::collections::BTreeMap;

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
    /// The id of an expression, numbering it if it is new.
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

/// The outcomes of a distribution (given in ascending order) grouped by their probability:
/// each group is one branch of equally likely outcomes.
fn by_probability<'a>(
    dist: impl IntoIterator<Item = (&'a u32, &'a Poly)>,
) -> BTreeMap<&'a Poly, Vec<u32>> {
    let mut groups: BTreeMap<&Poly, Vec<u32>> = BTreeMap::new();
    for (c, p) in dist {
        groups.entry(p).or_default().push(*c);
    }
    groups
}

/// The branches of a distribution (given in ascending outcome order) as the tables encode
/// them: (probability of each outcome, outcomes), in the order of their first outcome.
pub fn branches<'a>(dist: impl IntoIterator<Item = (&'a u32, &'a Poly)>) -> Vec<(Poly, Vec<u32>)> {
    let mut v: Vec<(Poly, Vec<u32>)> = by_probability(dist)
        .into_iter()
        .map(|(p, outs)| (p.clone(), outs))
        .collect();
    v.sort_by_key(|b| b.1[0]);
    v
}

/// The branch programs of one family's table, each distinct program stored once.
#[derive(Default)]
pub(super) struct Programs {
    pub(super) prog: Vec<u32>,
    offsets: BTreeMap<Vec<u32>, u32>,
}

impl Programs {
    /// The table entry of a distribution.
    pub(super) fn encode_dist(&mut self, enc: &mut Encoder, dist: &Dist) -> u32 {
        let groups = by_probability(dist);
        if groups.len() == 1
            && let Some([out]) = groups.values().next().map(Vec::as_slice)
        {
            return DET | out;
        }
        // Expressions are numbered in the order of the probabilities (the ids are in the
        // tables); the branches are stored in the order of their first outcome.
        let mut branches: Vec<(u32, Vec<u32>)> = groups
            .into_iter()
            .map(|(p, outs)| {
                // A branch's probability is the total over its (equally likely) outcomes.
                let total = p
                    .scale(Rat::int(outs.len() as i128))
                    .expect("small polynomial");
                (enc.expr(&total), outs)
            })
            .collect();
        branches.sort_by_key(|b| b.1[0]);
        let mut code = vec![branches.len() as u32];
        for (id, outs) in branches {
            code.push(id | (outs.len() as u32) << 16);
            code.extend(outs);
        }
        if let Some(off) = self.offsets.get(&code) {
            return *off;
        }
        let off = self.prog.len() as u32;
        self.prog.extend(&code);
        self.offsets.insert(code, off);
        off
    }
}
