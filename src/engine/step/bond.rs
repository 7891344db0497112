//! The bond stage: every bond's rule (MODEL.md §5.4, the nine configurations of its two
//! half-bonds) and streaming, tile by tile, each bond drawing its own variable
//! (`rng::bond_counter`). Bits that cross into the next tile's first column go to a spill
//! buffer, so no two tiles write the same byte.

use super::active::{BLOCK, BlockMask, ON, tile_segments};
use super::bond_io::{BOND_APPLY, BondIn, ColPlan, TileOut};
#[cfg(target_arch = "x86_64")]
use super::bond_io::{BondTables, GENERAL};
use super::bulk::B_BULK;
#[cfg(target_arch = "x86_64")]
use super::simd;
use super::{Plan, TILE_COLS};
use crate::engine::geometry::Geo;
use crate::engine::rng::{Key, Stage, bond_counter};
use crate::engine::world::{GEOM, SINK, SOLID};
use crate::ruleset::lattice::*;
use rayon::prelude::*;

/// The bond stage of one update: reads the state after the node stage (`mid`) and the bulk
/// values, writes the propagated state into `out` and the bits crossing into the next tile
/// into `spill`. Returns the bond lookups ([lookups, draws]) and those the AVX-512 pass did.
pub(super) fn stage(
    p: &Plan,
    mid: (&[u8], &[u8]),
    bulk: &[u8],
    out: (&mut [u8], &mut [u8]),
    spill: &mut [[u8; 2]],
) -> ([u64; 2], u64) {
    let g = p.g;
    let chunk = TILE_COLS * g.h;
    #[cfg(target_arch = "x86_64")]
    let simd_tables = p.simd.then(|| BondTables::new(&p.rules.bond));
    let bin = BondIn {
        g,
        rules: p.rules,
        mid_n: mid.0,
        mid_h: mid.1,
        bulk,
        skip_empty: p.rules.skip_empty_bonds(),
        mask: p.mask,
        dense: p.dense,
        key: Key::new(p.seed, p.update, Stage::Bond),
        #[cfg(target_arch = "x86_64")]
        simd: simd_tables.as_ref(),
    };
    type Chunks<'a> = (usize, ((&'a mut [u8], &'a mut [u8]), &'a mut [[u8; 2]]));
    let work = |(t, ((on, oh), sp)): Chunks| {
        if !p.tile_work[t].0 {
            return [0, 0, 0];
        }
        let ncols = on.len() / g.h;
        let mut o = TileOut {
            counts: [0, 0],
            vector: 0,
            n: on,
            h: oh,
            spill: sp,
            c0: t * TILE_COLS,
            ncols,
            hgt: g.h,
            width: g.w,
        };
        bond_tile(&bin, &mut o);
        [o.counts[0], o.counts[1], o.vector]
    };
    let add = |a: [u64; 3], b: [u64; 3]| [a[0] + b[0], a[1] + b[1], a[2] + b[2]];
    let (node, hb) = out;
    let [lookups, draws, vector] = if p.serial {
        node.chunks_mut(chunk)
            .zip(hb.chunks_mut(chunk))
            .zip(spill.chunks_mut(g.h))
            .enumerate()
            .map(work)
            .fold([0, 0, 0], add)
    } else {
        node.par_chunks_mut(chunk)
            .zip(hb.par_chunks_mut(chunk))
            .zip(spill.par_chunks_mut(g.h))
            .enumerate()
            .map(work)
            .reduce(|| [0, 0, 0], add)
    };
    ([lookups, draws], vector)
}

#[inline(always)]
fn side(n: u8, h: u8, d: usize) -> u8 {
    if n & (1 << d) != 0 {
        SIDE_M
    } else if h & (1 << d) != 0 {
        SIDE_R
    } else {
        SIDE_EMPTY
    }
}

/// Apply one side's bond outcome to node (i, j), whose half-bond on this bond is `d`.
#[inline(always)]
fn apply_side(o: &mut TileOut, i: usize, j: usize, d: usize, s: u32, fl: bool) {
    let f = if fl { FLUID } else { 0 };
    match s as u8 {
        SIDE_A => o.put(i, j, (1 << opp(d)) | f, 0),
        SIDE_R => o.put(i, j, f, 1 << d),
        _ => {
            if fl {
                o.put(i, j, f, 0)
            }
        }
    }
}

#[inline(never)]
fn bond_tile(b: &BondIn, o: &mut TileOut) {
    let BondIn {
        g,
        mid_n,
        mid_h,
        mask,
        ..
    } = *b;
    // Carry over what propagation does not move: the centre rest particle, the flag, geometry.
    // Static blocks keep their bytes (the output buffer already holds them).
    let (c0, ncols) = (o.c0, o.ncols);
    let mut segs = Vec::new();
    tile_segments(c0, ncols, g.h, mask, |i, ja, jb, state| {
        if state == ON {
            let (k, l) = (i * g.h, (i - c0) * g.h);
            for (x, y) in o.n[l + ja..l + jb].iter_mut().zip(&mid_n[k + ja..k + jb]) {
                *x = y & (CENTRE | FLUID);
            }
            for (x, y) in o.h[l + ja..l + jb].iter_mut().zip(&mid_h[k + ja..k + jb]) {
                *x = y & GEOM;
            }
            segs.push((i, ja, jb));
        }
    });
    for s in o.spill.iter_mut() {
        *s = [0, 0];
    }
    let base = c0 * g.h;
    #[cfg(target_arch = "x86_64")]
    if let (Some(t), None) = (b.simd, mask) {
        // Full update with the AVX-512 pass: certain bonds of whole columns at once, then
        // the bonds that draw and the nodes of the general path by the scalar code.
        let mut flags = vec![0u8; ncols * g.h];
        for i in c0..c0 + ncols {
            let col = ColPlan::new(g, c0, ncols, i);
            let fl = &mut flags[(i - c0) * g.h..][..g.h];
            if col.jlo >= col.jhi {
                fl.fill(GENERAL);
                continue;
            }
            fl[..col.jlo].fill(GENERAL);
            fl[col.jhi..].fill(GENERAL);
            // SAFETY: `b.simd` is only set when the CPU has AVX-512 F, BW and VBMI.
            unsafe { simd::bond_column(b, t, o, i, &col, base, fl) };
        }
        for (i, ja, jb) in segs {
            let col = ColPlan::new(g, c0, ncols, i);
            let fl = &flags[(i - c0) * g.h..][..g.h];
            for (j, &f) in fl.iter().enumerate().take(jb).skip(ja) {
                match f {
                    0 => {}
                    GENERAL => bond_row(b, o, &col, base, i, j),
                    f => bond_fast_drawn(b, o, &col, base, i * g.h + j, f),
                }
            }
        }
        return;
    }
    for (i, ja, jb) in segs {
        let col = ColPlan::new(g, c0, ncols, i);
        for j in ja..jb {
            bond_row(b, o, &col, base, i, j);
        }
    }
}

/// The bonds of node (i, j) in directions 0..2 (and its walls), by the fast or the general
/// path.
#[inline(always)]
fn bond_row(b: &BondIn, o: &mut TileOut, col: &ColPlan, base: usize, i: usize, j: usize) {
    let BondIn { g, mid_h, mask, .. } = *b;
    if j >= col.jlo && j < col.jhi {
        let x = i * g.h + j;
        if mid_h[x] & SOLID == 0 {
            if let Some(m) = mask
                && (col.left_edge || j.is_multiple_of(BLOCK) || j % BLOCK == BLOCK - 1)
            {
                // The three lower-side neighbours, on the lattice without wrapping.
                let up = j + col.odd;
                for (d, ni, nj) in [(3, i, j - 1), (4, i - 1, up - 1), (5, i - 1, up)] {
                    if !m.on(ni, nj) {
                        o.h[x - base] |= mid_h[x] & (1 << d);
                    }
                }
            }
            bond_fast(b, o, x, base, col.off, 7);
            return;
        }
    }
    bond_general(b, o, i, j);
}

/// The bonds of the fast-path node at `x` whose entries draw (bit d of `f`: bond d), in
/// direction order; its certain bonds were applied by the AVX-512 pass.
#[cfg(target_arch = "x86_64")]
#[inline(never)]
fn bond_fast_drawn(b: &BondIn, o: &mut TileOut, col: &ColPlan, base: usize, x: usize, f: u8) {
    bond_fast(b, o, x, base, col.off, f);
}

/// Active region: a bond that node (i, j) shares with a static neighbour (directions 3..5)
/// holds no mover, so this side keeps its rest particle.
#[inline(never)]
fn keep_static_rests(g: Geo, m: &BlockMask, mid_h: &[u8], o: &mut TileOut, i: usize, j: usize) {
    let x = i * g.h + j;
    for d in 3..6 {
        if let Some((ni, nj)) = g.nb(i, j, d)
            && !m.on(ni, nj)
        {
            o.put(i, j, 0, mid_h[x] & (1 << d));
        }
    }
}

/// The bonds of an inner, non-solid node X (index `x`) in the directions d of `which` (bit
/// d; 7: all three, 0..2), whose neighbours lie at `x + off[d]` in the same tile.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn bond_fast(b: &BondIn, o: &mut TileOut, x: usize, base: usize, off: [usize; 3], which: u8) {
    let BondIn {
        mid_n, mid_h, bulk, ..
    } = *b;
    let (nx, hx) = (mid_n[x], mid_h[x]);
    // Movers, and rest particles on half-bonds without a mover.
    let (mx, rx) = (nx & MOVERS, hx & !nx & MOVERS);
    let kx = bulk[x] & B_BULK;
    let lx = x - base;
    if which & 1 != 0 {
        bond_fast_d::<0>(b, o, x + off[0], base, lx, mx, rx, kx);
    }
    if which & 2 != 0 {
        bond_fast_d::<1>(b, o, x + off[1], base, lx, mx, rx, kx);
    }
    if which & 4 != 0 {
        bond_fast_d::<2>(b, o, x + off[2], base, lx, mx, rx, kx);
    }
}

/// One bond of `bond_fast`: X (output index `lx`, movers `mx`, lone rests `rx`, kind `kx`)
/// and its neighbour at `y` in direction `D`.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn bond_fast_d<const D: usize>(
    b: &BondIn,
    o: &mut TileOut,
    y: usize,
    base: usize,
    lx: usize,
    mx: u8,
    rx: u8,
    kx: u8,
) {
    let BondIn {
        rules,
        mid_n,
        mid_h,
        bulk,
        skip_empty,
        ..
    } = *b;
    const { assert!(SIDE_M == 1 && SIDE_R == 2 && SIDE_W == 3 && SIDE_EMPTY == 0) };
    let xs = (((mx >> D) & 1) | (((rx >> D) & 1) << 1)) as usize;
    let (ny, hy) = (mid_n[y], mid_h[y]);
    let od = opp(D);
    let two_sided = hy & SOLID == 0;
    let input = if two_sided {
        let ys = (((ny >> od) & 1) | (((hy & !ny) >> od) & 1) << 1) as usize;
        // Skipping an empty bond is a jump on the data: worth it where most bonds are empty
        // (a pile's air), not in a dense gas, where the certain empty entry is read instead.
        if xs | ys == 0 && skip_empty && !b.dense {
            return;
        }
        bond_index(xs as u8, ys as u8, kx, bulk[y] & B_BULK)
    } else {
        if xs == 0 && skip_empty {
            return;
        }
        bond_index(xs as u8, SIDE_W, kx, 0)
    };
    // X (index lx + base) owns the bond in direction D, against Y or the wall.
    let code = rules.pick_counted(
        &rules.bond,
        input,
        b.key,
        bond_counter(lx + base, D),
        &mut o.counts,
    );
    let a = BOND_APPLY[D][(code & 63) as usize];
    o.n[lx] |= a[0];
    o.h[lx] |= a[1];
    if two_sided {
        let ly = y - base;
        o.n[ly] |= a[2];
        o.h[ly] |= a[3];
    }
}

/// The bonds of node (i, j) in directions 0..2, and its walls, in the general case.
fn bond_general(b: &BondIn, o: &mut TileOut, i: usize, j: usize) {
    let BondIn {
        g,
        rules,
        mid_n,
        mid_h,
        bulk,
        skip_empty,
        mask,
        ..
    } = *b;
    let t = &rules.bond;
    let wall = |o: &mut TileOut, i: usize, j: usize, d: usize| {
        let k = i * g.h + j;
        let zs = side(mid_n[k], mid_h[k], d);
        if zs == SIDE_EMPTY && skip_empty {
            return;
        }
        let code = rules.pick_counted(
            t,
            bond_index(zs, SIDE_W, bulk[k] & B_BULK, 0),
            b.key,
            bond_counter(k, d),
            &mut o.counts,
        );
        apply_side(o, i, j, d, code & 3, code & 16 != 0);
    };
    let x = i * g.h + j;
    let xg = mid_h[x] & GEOM;
    if let Some(m) = mask
        && xg & SOLID == 0
    {
        // Bonds owned by a static neighbour hold no mover (static blocks border only
        // blocks without movers): this side keeps its rest particle.
        keep_static_rests(g, m, mid_h, o, i, j);
    }
    for d in 0..3 {
        match g.nb(i, j, d) {
            None => {
                if xg == 0 || xg == SINK {
                    wall(o, i, j, d);
                }
            }
            Some((ni, nj)) => {
                let y = ni * g.h + nj;
                let yg = mid_h[y] & GEOM;
                if xg & SOLID != 0 {
                    if yg & SOLID == 0 {
                        wall(o, ni, nj, opp(d));
                    }
                } else if yg & SOLID != 0 {
                    wall(o, i, j, d);
                } else {
                    let xs = side(mid_n[x], mid_h[x], d);
                    let ys = side(mid_n[y], mid_h[y], opp(d));
                    if xs == SIDE_EMPTY && ys == SIDE_EMPTY && skip_empty {
                        continue;
                    }
                    let code = rules.pick_counted(
                        t,
                        bond_index(xs, ys, bulk[x] & B_BULK, bulk[y] & B_BULK),
                        b.key,
                        bond_counter(x, d),
                        &mut o.counts,
                    );
                    apply_side(o, i, j, d, code & 3, code & 16 != 0);
                    apply_side(o, ni, nj, opp(d), (code >> 2) & 3, code & 32 != 0);
                }
            }
        }
    }
    if !g.periodic && xg & SOLID == 0 {
        for d in 3..6 {
            if g.nb(i, j, d).is_none() {
                wall(o, i, j, d);
            }
        }
    }
}
