//! Expansion of parsed rule files under their symmetry groups into transition tables, with
//! every check the brief asks of a rule set: probabilities summing to one and never negative,
//! the family's invariants on every expanded outcome, no conflicting claims, total coverage.
//!
//! `expand_family` walks every table input through the file's passes (`passes`: case images
//! and defaults; `each`: per-mover rules), checks each outcome (`check`) and encodes the
//! distribution (`encode`). The images come from `symmetry`, the derived outcomes from
//! `principles`; `describe` names inputs and outcomes in messages and tools.

mod check;
pub mod describe;
mod each;
mod encode;
mod passes;
pub mod principles;
mod symmetry;

pub use encode::{Encoder, branches};

use super::lattice::*;
use super::parse::{FamilyKind, Inv, Loc, Outcome, Pattern, RuleError, RuleFile};
use super::poly::{Poly, Rat};
use super::tables::{FamilyTable, INVALID, context_value};
use passes::{PassX, pass_dist, prepare_pass};
use std::collections::BTreeMap;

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

/// An outcome distribution: outcome code → probability.
type Dist = BTreeMap<u32, Poly>;

/// The file being expanded, for its messages.
struct FamilyCtx<'a> {
    file: &'a RuleFile,
    kind: FamilyKind,
}

impl FamilyCtx<'_> {
    fn err(&self, loc: Loc, msg: impl Into<String>) -> RuleError {
        self.file.err(loc, msg)
    }

    fn too_large(&self, loc: Loc) -> RuleError {
        self.err(loc, "probability expression too large")
    }

    /// Add probability `p` to outcome `code`, dropping outcomes whose total is zero.
    fn add_to(&self, dist: &mut Dist, code: u32, p: &Poly, loc: Loc) -> Result<(), RuleError> {
        let cur = dist.remove(&code).unwrap_or_default();
        let n = cur.add(p).map_err(|_| self.too_large(loc))?;
        if !n.is_zero() {
            dist.insert(code, n);
        }
        Ok(())
    }

    /// The share of each of `n` equally likely outcomes of a branch of probability `p`.
    fn share(&self, p: &Poly, n: usize, loc: Loc) -> Result<Poly, RuleError> {
        p.scale(Rat::new(1, n as i128).expect("nonzero"))
            .map_err(|_| self.too_large(loc))
    }

    /// The placements of the movers `stops` of `s` that come to rest (see `place`); an error
    /// naming `input` when there is none.
    fn place_stopped(
        &self,
        s: NodeState,
        stops: u8,
        input: NodeState,
        loc: Loc,
    ) -> Result<Vec<NodeState>, RuleError> {
        let v = principles::place(s, stops);
        if v.is_empty() {
            return Err(self.err(
                loc,
                format!(
                    "no free slot to place the stopped movers of {}",
                    input.notation()
                ),
            ));
        }
        Ok(v)
    }
}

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
    if !kind.is_node() && f.passes.len() > 1 {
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
    let mut prog = encode::Programs::default();
    let mut dists = Vec::with_capacity(n_ctx * per_ctx);
    let mut provenance = Vec::with_capacity(n_ctx * per_ctx);
    let mut by_default = 0;
    for ci in 0..n_ctx {
        let ctx = context_value(&f.context, ci);
        for input in 0..per_ctx {
            if !input_possible(kind, input, ctx) {
                entries.push(INVALID);
                dists.push(None);
                provenance.push(Provenance::default());
                continue;
            }
            let (dist, prov) = input_dist(&fc, &pxs, input, ctx)?;
            if prov
                .steps
                .iter()
                .all(|(n, _)| n == "default" || n == "each")
            {
                by_default += 1;
            }
            entries.push(prog.encode_dist(enc, &dist));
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
            prog: prog.prog,
        },
        dists,
        provenance,
        cases,
        by_default,
    })
}

/// Can this input occur (its table entry is `INVALID` otherwise)?
fn input_possible(kind: FamilyKind, input: usize, ctx: u8) -> bool {
    match kind {
        FamilyKind::Bond => true,
        FamilyKind::Support => support_from_index(input).is_some(),
        _ => input_valid(kind, NodeState::from_index(input)) && ctx_possible(ctx),
    }
}

/// The outcome distribution of one input and the cases that decided it. The bond and
/// support families have a single pass; a node family's passes run in order, each on every
/// outcome of the one before (a fluidize flag, once set, stays).
fn input_dist(
    fc: &FamilyCtx,
    pxs: &[PassX],
    input: usize,
    ctx: u8,
) -> Result<(Dist, Provenance), RuleError> {
    let f = fc.file;
    let mut prov = Provenance::default();
    if !fc.kind.is_node() {
        let (d, p) = pass_dist(fc, &f.passes[0], &pxs[0], input, ctx)?;
        prov.steps.push(p);
        return Ok((d, prov));
    }
    let mut dist = Dist::new();
    dist.insert(NodeState::from_index(input).encode(false), Poly::one());
    for (pass, px) in f.passes.iter().zip(pxs) {
        let mut next = Dist::new();
        let mut step = None;
        for (code, p) in &dist {
            let (st, fl) = NodeState::decode(*code);
            let (d, pr) = pass_dist(fc, pass, px, st.index(), ctx)?;
            if step.is_none() || st.index() == input {
                step = Some(pr);
            }
            for (c2, p2) in d {
                let c2 = if fl { c2 | OUT_FLUIDIZE } else { c2 };
                let pp = p.mul(&p2).map_err(|_| fc.too_large(pass.loc))?;
                fc.add_to(&mut next, c2, &pp, pass.loc)?;
            }
        }
        dist = next;
        prov.steps.push(step.unwrap_or_default());
    }
    Ok((dist, prov))
}
