//! What the bond stage reads and writes, shared by its scalar path (`bond`) and its AVX-512
//! pass (`simd`): the input (`BondIn`), a tile's output (`TileOut`), the plan of a column
//! (`ColPlan`), what each outcome code ORs into the two nodes (`BOND_APPLY`), and the bond
//! table in the AVX-512 pass's layout (`BondTables`). Both paths depend on this file, neither
//! on the other's internals.

use super::BLOCK;
use super::active::BlockMask;
use crate::engine::geometry::Geo;
use crate::engine::rng::Key;
use crate::engine::rules::Rules;
use crate::ruleset::lattice::*;
#[cfg(target_arch = "x86_64")]
use crate::ruleset::tables::{DET, INVALID};

pub(super) struct TileOut<'a> {
    /// Bond lookups and random draws of this tile.
    pub(super) counts: [u64; 2],
    /// Of the lookups, those done by the AVX-512 pass.
    pub(super) vector: u64,
    pub(super) n: &'a mut [u8],
    pub(super) h: &'a mut [u8],
    pub(super) spill: &'a mut [[u8; 2]],
    pub(super) c0: usize,
    pub(super) ncols: usize,
    pub(super) hgt: usize,
    pub(super) width: usize,
}

impl TileOut<'_> {
    #[inline(always)]
    pub(super) fn put(&mut self, i: usize, j: usize, nbits: u8, hbits: u8) {
        if i >= self.c0 && i < self.c0 + self.ncols {
            let l = (i - self.c0) * self.hgt + j;
            self.n[l] |= nbits;
            self.h[l] |= hbits;
        } else {
            debug_assert_eq!(i, (self.c0 + self.ncols) % self.width);
            self.spill[j][0] |= nbits;
            self.spill[j][1] |= hbits;
        }
    }
}

/// What the bond stage reads: the state after the node stage (`mid_*`), the bulk values,
/// whether empty bonds may be skipped (`Rules::skip_empty_bonds`), and the active-region mask.
#[derive(Clone, Copy)]
pub(super) struct BondIn<'a> {
    pub(super) g: Geo,
    pub(super) rules: &'a Rules,
    pub(super) mid_n: &'a [u8],
    pub(super) mid_h: &'a [u8],
    pub(super) bulk: &'a [u8],
    pub(super) skip_empty: bool,
    pub(super) mask: Option<&'a BlockMask>,
    /// A dense lattice (see `World::dense`): empty bonds are looked up, not skipped.
    pub(super) dense: bool,
    /// The bond stage's random key (a bond draws its variable `bond_counter(owner, d)`).
    pub(super) key: Key,
    /// The AVX-512 pass's tables, when it runs (full updates on a CPU that has it).
    #[cfg(target_arch = "x86_64")]
    pub(super) simd: Option<&'a BondTables>,
}

/// How the bond stage treats a column of a tile: rows jlo..jhi of a fast column take the
/// fast path (all six neighbours on the lattice without wrapping, bonds 0..2 ending inside
/// the tile), the others the general one; both draw the same variable for a bond.
pub(super) struct ColPlan {
    pub(super) jlo: usize,
    pub(super) jhi: usize,
    /// Index offsets of the neighbours in directions 0..2.
    pub(super) off: [usize; 3],
    pub(super) left_edge: bool,
    pub(super) odd: usize,
}

impl ColPlan {
    #[inline(always)]
    pub(super) fn new(g: Geo, c0: usize, ncols: usize, i: usize) -> ColPlan {
        let fast = i >= 1 && i + 1 < g.w && i + 1 < c0 + ncols && g.h >= 2;
        let (jlo, jhi) = if fast { (1, g.h - 1) } else { (g.h, g.h) };
        let odd = i & 1;
        ColPlan {
            jlo,
            jhi,
            off: [1, g.h + odd, g.h + odd - 1],
            left_edge: i.is_multiple_of(BLOCK),
            odd,
        }
    }
}

/// What one bond outcome code (6 bits) ORs into the two nodes of a bond in direction `d`:
/// (X movers/flag, X half-bonds, Y movers/flag, Y half-bonds).
const fn bond_apply_table() -> [[[u8; 4]; 64]; 3] {
    // One side's (movers/flag, half-bonds) for outcome `side`: A brings a mover with velocity
    // `arrive`, R leaves a rest particle on half-bond `rest`.
    const fn side_apply(side: u8, fl: bool, arrive: usize, rest: usize) -> [u8; 2] {
        let mut e = [0u8; 2];
        if side == SIDE_A {
            e[0] = 1 << arrive;
        } else if side == SIDE_R {
            e[1] = 1 << rest;
        }
        if fl {
            e[0] |= FLUID;
        }
        e
    }
    let mut t = [[[0u8; 4]; 64]; 3];
    let mut d = 0;
    while d < 3 {
        let mut c = 0;
        while c < 64 {
            let x = side_apply((c & 3) as u8, c & 16 != 0, opp(d), d);
            let y = side_apply(((c >> 2) & 3) as u8, c & 32 != 0, d, opp(d));
            t[d][c] = [x[0], x[1], y[0], y[1]];
            c += 1;
        }
        d += 1;
    }
    t
}
pub(super) static BOND_APPLY: [[[u8; 4]; 64]; 3] = bond_apply_table();

/// Flag of a node that takes the scalar path whole (bits 0..2 of a flag: its bonds 0..2
/// whose entries draw).
#[cfg(target_arch = "x86_64")]
pub(super) const GENERAL: u8 = 8;

/// The bond table as 64 bytes (outcome code of a certain entry, `DRAWS` for an entry that
/// draws or is invalid), and `BOND_APPLY` transposed into 64-byte tables per direction and
/// output byte.
#[cfg(target_arch = "x86_64")]
pub(super) struct BondTables {
    pub(super) code: [u8; 64],
    pub(super) apply: [[[u8; 64]; 4]; 3],
}

#[cfg(target_arch = "x86_64")]
pub(super) const DRAWS: u8 = 0x80;

#[cfg(target_arch = "x86_64")]
impl BondTables {
    pub(super) fn new(bond: &crate::engine::rules::Lookup) -> BondTables {
        // The vector pass indexes xs + 3·ys + 12·bulk(X) + 24·bulk(Y) (a bulk bit, not the
        // kind): an entry is certain there only when every kind its bulk bit stands for (bulk
        // and perched) has the same certain outcome; otherwise the bond takes the scalar path,
        // which reads the full table.
        let mut code = [DRAWS; 64];
        for (i, c) in code.iter_mut().enumerate().take(48) {
            let (xs, ys, bx, by) = (i % 3, (i / 3) % 4, (i / 12) % 2, i / 24);
            let kinds = |b: usize| if b == 0 { 0..1u8 } else { 1..3u8 };
            let mut one = None;
            let mut agree = true;
            for kx in kinds(bx) {
                for ky in kinds(by) {
                    let e = bond.entries[bond_index(xs as u8, ys as u8, kx, ky)];
                    agree &= e & DET != 0 && e != INVALID && *one.get_or_insert(e) == e;
                }
            }
            if agree && let Some(e) = one {
                *c = (e & 63) as u8;
            }
        }
        let mut apply = [[[0u8; 64]; 4]; 3];
        for (d, per_d) in apply.iter_mut().enumerate() {
            for (p, t) in per_d.iter_mut().enumerate() {
                for (c, v) in t.iter_mut().enumerate() {
                    *v = BOND_APPLY[d][c][p];
                }
            }
        }
        BondTables { code, apply }
    }
}
