//! A table set bound to parameter values: branch thresholds computed once, lookups with
//! random selectors.

use crate::engine::rng::Key;
use crate::error::{ErrorKind, GmlgError};
use crate::ruleset::lattice::NODE_INPUTS;
use crate::ruleset::tables::{DET, INVALID};
use crate::ruleset::{FamilyTable, TableSet};
use std::path::Path;

/// Material parameters (MODEL.md §6).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Params {
    /// Restitution: probability that a collision is elastic.
    pub p_k: f64,
    /// Friction: probability that a mover arriving at a bulk node stops.
    pub p_mu: f64,
    /// Gravity: probability of a gravity move per update.
    pub p_g: f64,
}

/// The default gravity parameter p_g of every command (the paper does not give it; chosen in
/// `docs/CALIBRATION.md`).
pub const DEFAULT_P_G: f64 = 0.15;

impl Default for Params {
    fn default() -> Self {
        Params {
            p_k: 0.5,
            p_mu: 0.5,
            p_g: DEFAULT_P_G,
        }
    }
}

impl Params {
    pub fn validate(&self) -> Result<(), GmlgError> {
        for (name, value) in [("p_k", self.p_k), ("p_mu", self.p_mu), ("p_g", self.p_g)] {
            if !(0.0..=1.0).contains(&value) {
                return Err(ErrorKind::Probability { name, value }.into());
            }
        }
        Ok(())
    }
}

/// One family's table ready for lookups.
#[derive(Clone)]
pub struct Lookup {
    /// `DET | outcome`, `INVALID`, or an offset into `prog`.
    pub entries: Vec<u32>,
    /// The random entries, resolved for one set of parameter values: at an entry's offset,
    /// the number of branches m ≥ 1, then for each of the first m − 1 branches its
    /// cumulative threshold (out of 2^32), its outcome count n and the n outcomes, and for
    /// the last branch (taken when no threshold is passed) n and the n outcomes. Branches of
    /// probability zero are left out.
    pub prog: Vec<u32>,
    /// Base offset of the table for each full 4-bit context value.
    pub ctx_base: [u32; 16],
}

impl Lookup {
    fn new(f: &FamilyTable, thr: &[u64]) -> Lookup {
        let mut ctx_base = [0u32; 16];
        for (c, b) in ctx_base.iter_mut().enumerate() {
            *b = (f.ctx_index(c as u8) * NODE_INPUTS) as u32;
        }
        let mut prog = Vec::new();
        let mut done = std::collections::HashMap::new();
        let entries: Vec<u32> = f
            .entries
            .iter()
            .map(|&e| {
                if e & DET != 0 {
                    return e;
                }
                *done
                    .entry(e)
                    .or_insert_with(|| resolve(&f.prog, e as usize, thr, &mut prog))
            })
            .collect();
        Lookup {
            entries,
            prog,
            ctx_base,
        }
    }
}

/// See `Rules::loose_identity`.
fn loose_identity(set: &TableSet) -> bool {
    let collision = (0..64u32).all(|h| {
        [0u32, 1 << 6].iter().all(|&c| {
            let input = (h * 128 + c) as usize;
            set.collision.entries[input] == DET | c | h << 8
        })
    });
    let gravity =
        (0..16u8).all(|c| set.gravity.entries[set.gravity.ctx_index(c) * NODE_INPUTS] == DET);
    collision && gravity
}

/// The branches of the program at `off` of a family's `prog` (branch count, then per branch a
/// header `expression | n << 16` and n outcomes) that a draw can choose at thresholds `thr`:
/// (cumulative threshold, the branch's number in the program, its outcomes). The choice for a
/// draw is the first of them whose cumulative threshold exceeds the draw, else the last; a
/// branch of probability zero is never chosen, nor one after the cumulative threshold reached
/// 1; when every branch has probability zero the first is kept.
fn chosen_branches<'a>(
    src: &'a [u32],
    mut off: usize,
    thr: &[u64],
) -> Vec<(u64, usize, &'a [u32])> {
    let nb = src[off] as usize;
    off += 1;
    let mut kept: Vec<(u64, usize, &[u32])> = Vec::new();
    let mut first: Option<&[u32]> = None;
    let mut cum = 0u64;
    for b in 0..nb {
        let h = src[off];
        let n = (h >> 16) as usize;
        let outs = &src[off + 1..off + 1 + n];
        first.get_or_insert(outs);
        let t = thr[(h & 0xffff) as usize];
        if t > 0 && kept.last().is_none_or(|&(c, _, _)| c < ONE) {
            cum += t;
            kept.push((cum, b, outs));
        }
        off += 1 + n;
    }
    if kept.is_empty() {
        kept.push((ONE, 0, first.expect("a branch program has a branch")));
    }
    kept
}

/// Resolve the branch program at `off` of a family's `prog` for thresholds `thr` into `out`
/// (format of `Lookup::prog`); returns its offset. The choice it gives for a random draw is
/// [`chosen_branches`]'s.
fn resolve(src: &[u32], off: usize, thr: &[u64], out: &mut Vec<u32>) -> u32 {
    let kept = chosen_branches(src, off, thr);
    let at = out.len() as u32;
    out.push(kept.len() as u32);
    let m = kept.len();
    for (b, (c, _, outs)) in kept.into_iter().enumerate() {
        if b + 1 < m {
            out.push(c as u32);
        }
        out.push(outs.len() as u32);
        out.extend_from_slice(outs);
    }
    at
}

/// The branch and outcome numbers, in the table's own numbering (what a rule circuit takes
/// as its choice inputs, `ruleset::circuit`), of the outcome that the random variable `r`
/// picks from `entry` of `table` at thresholds `thr`: the same outcome as [`Rules::pick`]
/// (the branch from the high half of `r`, the outcome inside it from the low half). A certain
/// entry is branch 0, outcome 0.
pub fn choice(table: &FamilyTable, entry: u32, thr: &[u64], r: u64) -> (usize, usize) {
    if entry & DET != 0 {
        return (0, 0);
    }
    let hi = r >> 32;
    let lo = r & 0xffff_ffff;
    let kept = chosen_branches(&table.prog, entry as usize, thr);
    let &(_, b, outs) = kept
        .iter()
        .find(|(c, _, _)| hi < *c)
        .unwrap_or_else(|| kept.last().expect("a kept branch"));
    (b, ((lo * outs.len() as u64) >> 32) as usize)
}

/// A table set with thresholds for one set of parameter values.
#[derive(Clone)]
pub struct Rules {
    pub set: TableSet,
    pub params: Params,
    /// Threshold of each expression, out of 2^32.
    pub thr: Vec<u64>,
    pub persist_thr: u64,
    pub collision: Lookup,
    pub friction: Lookup,
    pub gravity: Lookup,
    pub bond: Lookup,
    pub support: Lookup,
    /// Whether the friction / gravity tables depend on the context at all.
    pub friction_ctx: bool,
    pub gravity_ctx: bool,
    /// Whether the collision table leaves every node without movers as it is, and the
    /// gravity table every empty node, certainly (no draw): then the node stage may look
    /// both up for every node that is not bulk, without branching on its content.
    pub loose_identity: bool,
    /// Whether every support entry is certain (`support_deterministic`), computed once: the
    /// support code asks at every update.
    support_det: bool,
}

const ONE: u64 = 1 << 32;

impl Rules {
    pub fn new(set: TableSet, params: Params) -> Result<Rules, GmlgError> {
        params.validate()?;
        let x = [params.p_k, params.p_mu, params.p_g];
        let thr = set
            .exprs
            .iter()
            .map(|e| (e.eval(x).clamp(0.0, 1.0) * ONE as f64).round() as u64)
            .collect::<Vec<_>>();
        let persist_thr = thr[set.persist as usize];
        let support = Lookup::new(&set.support, &thr);
        Ok(Rules {
            support_det: support.entries.iter().all(|e| e & DET != 0),
            collision: Lookup::new(&set.collision, &thr),
            friction: Lookup::new(&set.friction, &thr),
            gravity: Lookup::new(&set.gravity, &thr),
            bond: Lookup::new(&set.bond, &thr),
            support,
            friction_ctx: !set.friction.ctx_bits.is_empty(),
            gravity_ctx: !set.gravity.ctx_bits.is_empty(),
            loose_identity: loose_identity(&set),
            set,
            params,
            thr,
            persist_thr,
        })
    }

    /// The built-in tables (expanded from `rules/` at build time).
    pub fn builtin(params: Params) -> Result<Rules, GmlgError> {
        Rules::new(crate::engine::builtin::tables().clone(), params)
    }

    /// Tables expanded and validated at run time from a rule directory.
    pub fn from_dir(dir: &Path, params: Params) -> Result<Rules, GmlgError> {
        let c =
            crate::ruleset::compile_dir(dir).map_err(|e| GmlgError::from(ErrorKind::Rules(e)))?;
        Rules::new(c.tables, params)
    }

    /// Built-in tables unless a directory is given.
    pub fn load(dir: Option<&Path>, params: Params) -> Result<Rules, GmlgError> {
        match dir {
            Some(d) => Rules::from_dir(d, params),
            None => Rules::builtin(params),
        }
    }

    /// Choose an outcome of entry `idx` of a table; a random entry draws the variable
    /// `counter` of `key` (only then is it computed).
    #[inline(always)]
    pub fn pick(&self, t: &Lookup, idx: usize, key: Key, counter: u64) -> u32 {
        let e = t.entries[idx];
        if e & DET != 0 {
            debug_assert!(e != INVALID, "invalid input reached a table");
            return e & !DET;
        }
        Self::pick_draw(&t.prog, e as usize, key.draw(counter))
    }

    /// [`Rules::pick`], counting the lookup in `c[0]` and, when it draws a random number,
    /// the draw in `c[1]`.
    #[inline(always)]
    pub fn pick_counted(
        &self,
        t: &Lookup,
        idx: usize,
        key: Key,
        counter: u64,
        c: &mut [u64; 2],
    ) -> u32 {
        c[0] += 1;
        let e = t.entries[idx];
        if e & DET != 0 {
            debug_assert!(e != INVALID, "invalid input reached a table");
            return e & !DET;
        }
        c[1] += 1;
        Self::pick_draw(&t.prog, e as usize, key.draw(counter))
    }

    /// [`Rules::pick`] with the random number `r` given: the support stage's variable, which
    /// the caller computes or, with support memory, keeps from an earlier update.
    #[inline(always)]
    pub fn pick_with(&self, t: &Lookup, idx: usize, r: u64) -> u32 {
        let e = t.entries[idx];
        if e & DET != 0 {
            debug_assert!(e != INVALID, "invalid input reached a table");
            return e & !DET;
        }
        Self::pick_draw(&t.prog, e as usize, r)
    }

    #[inline(always)]
    fn pick_draw(prog: &[u32], mut off: usize, r: u64) -> u32 {
        let hi = (r >> 32) as u32;
        let lo = r & 0xffff_ffff;
        let m = prog[off];
        off += 1;
        for _ in 1..m {
            let (c, n) = (prog[off], prog[off + 1] as u64);
            if hi < c {
                return prog[off + 2 + ((lo * n) >> 32) as usize];
            }
            off += 2 + n as usize;
        }
        let n = prog[off] as u64;
        prog[off + 1 + ((lo * n) >> 32) as usize]
    }

    /// Whether bonds with both sides empty (or empty against a wall) can be skipped: true
    /// when the bond table leaves them empty with no flag, as mass conservation implies.
    pub fn skip_empty_bonds(&self) -> bool {
        use crate::ruleset::lattice::*;
        [SIDE_EMPTY, SIDE_W].iter().all(|&y| {
            (0..N_BOND_KINDS as u8).all(|bx| {
                (0..N_BOND_KINDS as u8).all(|by| {
                    let e = self.bond.entries[bond_index(SIDE_EMPTY, y, bx, by)];
                    e & DET != 0 && (e & !DET) == bond_out(SIDE_EMPTY, y, false, false)
                })
            })
        })
    }

    /// Whether every support entry is certain (no random draw), so support can be updated
    /// incrementally with exactly the result of a full sweep.
    pub fn support_deterministic(&self) -> bool {
        self.support_det
    }

    /// The support memory mode in effect (`ruleset::tables::MEMORY_*`): the rule set's
    /// `memory` line, or off when the support table draws no random number (then there is
    /// nothing to remember and the run is the plain one).
    pub fn support_memory(&self) -> u8 {
        if self.support_deterministic() {
            crate::ruleset::tables::MEMORY_OFF
        } else {
            self.set.memory
        }
    }

    /// The mode the engine's support computation runs in: [`Rules::support_memory`], except
    /// that a random table without memory runs as `MEMORY_REDRAW` (every random outcome
    /// redrawn in every update, counter-based, so that it can be updated incrementally).
    pub fn support_engine_mode(&self) -> u8 {
        use crate::ruleset::tables::{MEMORY_OFF, MEMORY_REDRAW};
        match self.support_memory() {
            MEMORY_OFF if !self.support_deterministic() => MEMORY_REDRAW,
            m => m,
        }
    }

    /// Whether an entry needs a random number at these parameter values.
    #[inline(always)]
    pub fn is_det(t: &Lookup, idx: usize) -> bool {
        t.entries[idx] & DET != 0
    }
}
