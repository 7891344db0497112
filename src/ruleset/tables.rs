//! The compact table encoding shared by the build-time generator and the runtime.
//!
//! An entry is one `u32`: `DET | outcome` when the input has a single certain outcome,
//! `INVALID` for an input that cannot occur, otherwise an offset into `prog`, where
//! `prog[off]` is the number of branches and each branch is a header
//! `expr_id | n_outcomes << 16` followed by its outcome codes. A branch is chosen by comparing
//! a uniform 32-bit number with cumulative thresholds computed once from the parameters;
//! then one outcome is picked uniformly.

use super::poly::Poly;

pub const DET: u32 = 1 << 31;
pub const INVALID: u32 = u32::MAX;

/// Support memory off: a random support outcome is drawn anew in every update.
pub const MEMORY_OFF: u8 = 0;
/// `memory`: a node's random support outcome is drawn when its support input (own
/// fluidized flag, lower neighbours' classes) differs from the one of its last evaluation,
/// when it newly holds rest particles, and in every update while it is fluidized; otherwise
/// kept.
pub const MEMORY_FLUID: u8 = 1;
/// `memory inputs`: drawn only when the support input differs (setting or clearing the
/// node's own fluidized flag changes it, so a disturbance redraws once at each end).
pub const MEMORY_INPUTS: u8 = 2;
/// `memory contacts`: each node keeps a random number, drawn when its contacts change (it
/// newly holds rest particles, or a lower neighbour's class changes other than by being
/// fluidized or calming down: fbulk counts as bulk, fperched as perched, and the node's own
/// flag is left out); every outcome, random or not, is read from the table with that
/// number. A contact that held through a disturbance is as strong afterwards.
pub const MEMORY_CONTACTS: u8 = 3;
/// The engine's mode for a random support table *without* memory (not a rule-file mode): every
/// random outcome is drawn anew in every update, as with memory off, from a counter-based
/// number (a hash of seed, update and node), so the incremental support can revisit just
/// the nodes with a random entry and give exactly the full sweep's values. Nothing is
/// remembered: the bulk values are a function of the state, the seed and the update.
pub const MEMORY_REDRAW: u8 = 4;

/// One family's table. Node families: `n_ctx × 64 × 128` entries, index
/// `(ctx * 64 + hb) * 128 + node`; bond: 48; support: 128.
#[derive(Clone, Debug, PartialEq, Eq, Default)]
pub struct FamilyTable {
    /// Context bits (see `lattice::CTX_NAMES`) the table depends on, ascending.
    pub ctx_bits: Vec<u8>,
    pub n_ctx: u32,
    pub entries: Vec<u32>,
    pub prog: Vec<u32>,
}

impl FamilyTable {
    /// Map a full 4-bit context value to this table's context index.
    pub fn ctx_index(&self, full: u8) -> usize {
        let mut i = 0;
        for (k, b) in self.ctx_bits.iter().enumerate() {
            if full & (1 << b) != 0 {
                i |= 1 << k;
            }
        }
        i
    }
    /// Branches of an entry: `(expr_id, outcomes)`.
    pub fn branches(&self, entry: u32) -> Vec<(u32, Vec<u32>)> {
        if entry == INVALID {
            return vec![];
        }
        if entry & DET != 0 {
            return vec![(1, vec![entry & !DET])];
        }
        let mut off = entry as usize;
        let nb = self.prog[off] as usize;
        off += 1;
        let mut v = Vec::with_capacity(nb);
        for _ in 0..nb {
            let h = self.prog[off];
            let n = (h >> 16) as usize;
            v.push((h & 0xffff, self.prog[off + 1..off + 1 + n].to_vec()));
            off += 1 + n;
        }
        v
    }
}

/// The full context value of context index `ci` of a node family reading `ctx_bits`
/// (the inverse of `FamilyTable::ctx_index`).
pub fn context_value(ctx_bits: &[u8], ci: usize) -> u8 {
    let mut ctx = 0u8;
    for (k, b) in ctx_bits.iter().enumerate() {
        if ci & (1 << k) != 0 {
            ctx |= 1 << b;
        }
    }
    ctx
}

/// Every table a run needs, with the expressions their branches refer to.
#[derive(Clone, Debug, PartialEq, Eq, Default)]
pub struct TableSet {
    pub exprs: Vec<Poly>,
    pub collision: FamilyTable,
    pub friction: FamilyTable,
    pub gravity: FamilyTable,
    pub bond: FamilyTable,
    pub support: FamilyTable,
    /// Expression id of the probability that a fluidized flag persists one more update.
    pub persist: u32,
    /// Support memory mode (`MEMORY_*`).
    pub memory: u8,
    /// (file name, FNV-1a 64 hash of its bytes), in family order.
    pub hashes: Vec<(String, u64)>,
}

pub fn fnv1a(bytes: &[u8]) -> u64 {
    fnv1a_extend(0xcbf29ce484222325, bytes)
}

/// FNV-1a 64 continued over `bytes` from the hash `h` of what came before (streaming:
/// `fnv1a_extend(fnv1a(a), b) == fnv1a(a ++ b)`).
pub fn fnv1a_extend(mut h: u64, bytes: &[u8]) -> u64 {
    for b in bytes {
        h ^= *b as u64;
        h = h.wrapping_mul(0x100000001b3);
    }
    h
}

impl TableSet {
    pub fn families(&self) -> [(&'static str, &FamilyTable); 5] {
        [
            ("collision", &self.collision),
            ("friction", &self.friction),
            ("gravity", &self.gravity),
            ("bond", &self.bond),
            ("support", &self.support),
        ]
    }
    /// A canonical byte serialization (used to prove the build-time and run-time tables equal).
    pub fn to_bytes(&self) -> Vec<u8> {
        let mut out = Vec::new();
        let w32 = |o: &mut Vec<u8>, v: u32| o.extend_from_slice(&v.to_le_bytes());
        w32(&mut out, self.exprs.len() as u32);
        for e in &self.exprs {
            w32(&mut out, e.terms.len() as u32);
            for (m, c) in &e.terms {
                out.extend_from_slice(m);
                out.extend_from_slice(&c.num.to_le_bytes());
                out.extend_from_slice(&c.den.to_le_bytes());
            }
        }
        for (_, f) in self.families() {
            w32(&mut out, f.ctx_bits.len() as u32);
            out.extend_from_slice(&f.ctx_bits);
            w32(&mut out, f.n_ctx);
            w32(&mut out, f.entries.len() as u32);
            for e in &f.entries {
                w32(&mut out, *e);
            }
            w32(&mut out, f.prog.len() as u32);
            for e in &f.prog {
                w32(&mut out, *e);
            }
        }
        w32(&mut out, self.persist);
        if self.memory != MEMORY_OFF {
            out.push(self.memory);
        }
        out
    }
    /// Hash of the whole rule set (its files' bytes), as recorded in run outputs.
    pub fn rules_hash(&self) -> u64 {
        let mut h = 0xcbf29ce484222325u64;
        for (n, v) in &self.hashes {
            h = fnv1a(&[h.to_le_bytes().as_slice(), n.as_bytes(), &v.to_le_bytes()].concat());
        }
        h
    }
}
