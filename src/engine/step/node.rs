//! The node stage: friction at bulk nodes, collision at the others and at friction's
//! survivors, then gravity on nodes that are not bulk (MODEL.md §3, steps 2–3), tile by tile;
//! each node draws its own variables (`rng::node_counter`).

use super::active::{BlockMask, ON, RING, tile_segments};
use super::bulk::B_BULK;
#[cfg(target_arch = "x86_64")]
use super::simd;
use super::{Plan, StageCounts, TILE_COLS};
use crate::engine::geometry::Geo;
use crate::engine::rng::{
    EV_COLLISION, EV_FRICTION, EV_GRAVITY, EV_PERSIST, Key, Stage, node_counter,
};
use crate::engine::rules::Rules;
use crate::engine::world::{GEOM, SOLID};
use crate::ruleset::lattice::*;
use rayon::prelude::*;

/// The node stage of one update: reads the state and the bulk values, writes the state after
/// the node rules into `mid_node`/`mid_hb`. Returns the table work and the nodes the AVX-512
/// pass did whole.
pub(super) fn stage(
    p: &Plan,
    node: &[u8],
    hb: &[u8],
    bulk: &[u8],
    mid_node: &mut [u8],
    mid_hb: &mut [u8],
) -> (StageCounts, u64) {
    let g = p.g;
    let chunk = TILE_COLS * g.h;
    let key = Key::new(p.seed, p.update, Stage::Node);
    let work = |(t, (on, oh)): (usize, (&mut [u8], &mut [u8]))| {
        let mut counts = StageCounts::default();
        if !p.tile_work[t].1 {
            return (counts, 0);
        }
        let vector = node_tile(
            g,
            p.rules,
            node,
            hb,
            bulk,
            t * TILE_COLS,
            on,
            oh,
            key,
            p.mask,
            p.dense,
            p.simd,
            &mut counts,
        );
        (counts, vector)
    };
    let add = |a: (StageCounts, u64), b: (StageCounts, u64)| (a.0.add(b.0), a.1 + b.1);
    let zero = || (StageCounts::default(), 0);
    if p.serial {
        mid_node
            .chunks_mut(chunk)
            .zip(mid_hb.chunks_mut(chunk))
            .enumerate()
            .map(work)
            .fold(zero(), add)
    } else {
        mid_node
            .par_chunks_mut(chunk)
            .zip(mid_hb.par_chunks_mut(chunk))
            .enumerate()
            .map(work)
            .reduce(zero, add)
    }
}

/// Context bits of node (i, j) from the lower neighbours (see `lattice::CTX_NAMES`).
#[inline(always)]
pub(super) fn context(g: Geo, node: &[u8], hb: &[u8], bulk: &[u8], i: usize, j: usize) -> u8 {
    if i >= 1 && i + 1 < g.w && j >= 1 {
        // Inner node: the three lower neighbours at fixed offsets.
        let k = i * g.h + j;
        let o = i & 1;
        let sup = |q: usize| -> u8 { ((hb[q] & SOLID) >> 6) | (bulk[q] & B_BULK != 0) as u8 };
        let s = k - 1;
        let empty = ((hb[s] & (SOLID | 0x3f)) | (node[s] & 0x7f) == 0) as u8;
        const { assert!(CTX_SUP_SE == 1 && CTX_SUP_S == 2 && CTX_SUP_SW == 4 && CTX_EMPTY_S == 8) };
        return (sup(k + g.h - 1 + o) | sup(s) << 1) | sup(k - g.h - 1 + o) << 2 | empty << 3;
    }
    context_general(g, node, hb, bulk, i, j)
}

#[inline(never)]
fn context_general(g: Geo, node: &[u8], hb: &[u8], bulk: &[u8], i: usize, j: usize) -> u8 {
    let sup = |d: usize| -> bool {
        match g.below(i, j, d) {
            Err(solid) => solid,
            Ok(q) => hb[q] & SOLID != 0 || bulk[q] & B_BULK != 0,
        }
    };
    let mut c = 0;
    if sup(2) {
        c |= CTX_SUP_SE;
    }
    if sup(3) {
        c |= CTX_SUP_S;
    }
    if sup(4) {
        c |= CTX_SUP_SW;
    }
    if let Ok(q) = g.below(i, j, 3)
        && hb[q] & SOLID == 0
        && node[q] & 0x7f == 0
        && hb[q] & 0x3f == 0
    {
        c |= CTX_EMPTY_S;
    }
    c
}

#[allow(clippy::too_many_arguments)]
#[inline(never)]
pub(super) fn node_tile(
    g: Geo,
    rules: &Rules,
    node: &[u8],
    hb: &[u8],
    bulk: &[u8],
    c0: usize,
    out_n: &mut [u8],
    out_h: &mut [u8],
    key: Key,
    mask: Option<&BlockMask>,
    dense: bool,
    simd: bool,
    counts: &mut StageCounts,
) -> u64 {
    let ncols = out_n.len() / g.h;
    // Branch-free for loose nodes on a dense lattice (a gas: most nodes hold particles); a
    // pile is mostly air, which the branches skip cheaply.
    let branch_free = dense && rules.loose_identity;
    #[cfg(target_arch = "x86_64")]
    if simd && branch_free && mask.is_none() {
        // The AVX-512 pass: every node whose lookups are all certain, 16 at a time; then the
        // nodes left pending (`simd::node_column`).
        let words = g.h.div_ceil(64);
        let mut pend = vec![0u32; ncols * g.h];
        let mut bits = vec![0u64; ncols * words];
        let mut vector = 0;
        for i in c0..c0 + ncols {
            let ci = i - c0;
            let (l0, l1) = (ci * g.h, (ci + 1) * g.h);
            // SAFETY: `simd` is only set when the CPU has AVX-512 F, BW and VBMI.
            vector += unsafe {
                simd::node_column(
                    g,
                    rules,
                    node,
                    hb,
                    bulk,
                    i,
                    &mut out_n[l0..l1],
                    &mut out_h[l0..l1],
                    &mut pend[l0..l1],
                    &mut bits[ci * words..(ci + 1) * words],
                    counts,
                )
            };
        }
        for (ci, wb) in bits.chunks(words).enumerate() {
            let i = c0 + ci;
            for (w, &word) in wb.iter().enumerate() {
                // Bit r of word w: row 64·w + r (rows past the height never pending).
                let rows = (g.h - 64 * w).min(64);
                let mut b = word & (u64::MAX >> (64 - rows));
                while b != 0 {
                    let j = 64 * w + b.trailing_zeros() as usize;
                    b &= b - 1;
                    let l = ci * g.h + j;
                    match pend[l] {
                        simd::PENDING_ALL => node_one(
                            g, rules, node, hb, bulk, c0, out_n, out_h, key, counts, true, i, j,
                        ),
                        idx => {
                            // Collision was certain; gravity draws.
                            let out = rules.pick_counted(
                                &rules.gravity,
                                idx as usize,
                                key,
                                node_counter(i * g.h + j, EV_GRAVITY),
                                &mut counts.gravity,
                            );
                            let fl = if out & OUT_FLUIDIZE != 0 { FLUID } else { 0 };
                            out_n[l] = (out & 0x7f) as u8 | fl;
                            out_h[l] = ((out >> 8) & 0x3f) as u8;
                        }
                    }
                }
            }
        }
        return vector;
    }
    let _ = simd;
    tile_segments(c0, ncols, g.h, mask, |i, ja, jb, state| {
        if state == ON {
            for j in ja..jb {
                node_one(
                    g,
                    rules,
                    node,
                    hb,
                    bulk,
                    c0,
                    out_n,
                    out_h,
                    key,
                    counts,
                    branch_free,
                    i,
                    j,
                );
            }
        } else if state == RING {
            // Static, but read by the bond stage of a neighbouring active block.
            let (k, l) = (i * g.h, (i - c0) * g.h);
            out_n[l + ja..l + jb].copy_from_slice(&node[k + ja..k + jb]);
            out_h[l + ja..l + jb].copy_from_slice(&hb[k + ja..k + jb]);
        }
    });
    0
}

#[allow(clippy::too_many_arguments)]
#[inline(always)]
pub(super) fn node_one(
    g: Geo,
    rules: &Rules,
    node: &[u8],
    hb: &[u8],
    bulk: &[u8],
    c0: usize,
    out_n: &mut [u8],
    out_h: &mut [u8],
    key: Key,
    counts: &mut StageCounts,
    branch_free: bool,
    i: usize,
    j: usize,
) {
    {
        {
            let ci = i - c0;
            let k = i * g.h + j;
            let l = ci * g.h + j;
            let geo = hb[k] & GEOM;
            if geo != 0 {
                out_n[l] = 0;
                out_h[l] = geo;
                return;
            }
            let n = node[k];
            let mut h = hb[k] & 0x3f;
            let mut fl = false;
            if n & FLUID != 0 && rules.persist_thr > 0 {
                fl = (key.draw(node_counter(k, EV_PERSIST)) >> 32) < rules.persist_thr;
                counts.persist += 1;
            }
            let mut s = n & 0x7f;
            let is_bulk = bulk[k] & B_BULK != 0;
            if !is_bulk && branch_free {
                // Not bulk: collision, then gravity, for every node. The tables leave a
                // node without movers (collision) and an empty node (gravity) as they are,
                // without a draw, so this equals the branches below without their
                // data-dependent jumps.
                let ctx = if rules.friction_ctx || rules.gravity_ctx {
                    context(g, node, hb, bulk, i, j) as usize
                } else {
                    0
                };
                let input = (h as usize) * 128 + s as usize;
                let out = rules.pick_counted(
                    &rules.collision,
                    input,
                    key,
                    node_counter(k, EV_COLLISION),
                    &mut counts.node,
                );
                let g;
                (s, h, g) = gravity_pick(
                    rules,
                    ctx,
                    (out & 0x7f) as u8,
                    (out >> 8) as u8,
                    (key, node_counter(k, EV_GRAVITY)),
                    counts,
                );
                fl |= g;
            } else if s & MOVERS != 0 || (!is_bulk && (s != 0 || h != 0)) {
                let ctx = if rules.friction_ctx || (!is_bulk && rules.gravity_ctx) {
                    context(g, node, hb, bulk, i, j) as usize
                } else {
                    0
                };
                if s & MOVERS != 0 {
                    let input = (h as usize) * 128 + s as usize;
                    let mut out;
                    if is_bulk {
                        out = rules.pick_counted(
                            &rules.friction,
                            rules.friction.ctx_base[ctx] as usize + input,
                            key,
                            node_counter(k, EV_FRICTION),
                            &mut counts.node,
                        );
                        if out & OUT_FLUIDIZE != 0 {
                            fl = true;
                            if out & MOVERS as u32 != 0 {
                                let inp =
                                    ((out >> 8) & 0x3f) as usize * 128 + (out & 0x7f) as usize;
                                out = rules.pick_counted(
                                    &rules.collision,
                                    inp,
                                    key,
                                    node_counter(k, EV_COLLISION),
                                    &mut counts.node,
                                );
                            }
                        }
                    } else {
                        out = rules.pick_counted(
                            &rules.collision,
                            input,
                            key,
                            node_counter(k, EV_COLLISION),
                            &mut counts.node,
                        );
                    }
                    s = (out & 0x7f) as u8;
                    h = ((out >> 8) & 0x3f) as u8;
                }
                if !is_bulk && (s != 0 || h != 0) {
                    let g;
                    (s, h, g) =
                        gravity_pick(rules, ctx, s, h, (key, node_counter(k, EV_GRAVITY)), counts);
                    fl |= g;
                }
            }
            out_n[l] = s | if fl { FLUID } else { 0 };
            out_h[l] = h;
        }
    }
}

/// The gravity lookup of a node that is not bulk: its new (movers and centre, half-bond
/// rests) and whether it is fluidized.
#[inline(always)]
fn gravity_pick(
    rules: &Rules,
    ctx: usize,
    s: u8,
    h: u8,
    (key, counter): (Key, u64),
    counts: &mut StageCounts,
) -> (u8, u8, bool) {
    let input = (h & 0x3f) as usize * 128 + s as usize;
    let out = rules.pick_counted(
        &rules.gravity,
        rules.gravity.ctx_base[ctx] as usize + input,
        key,
        counter,
        &mut counts.gravity,
    );
    (
        (out & 0x7f) as u8,
        ((out >> 8) & 0x3f) as u8,
        out & OUT_FLUIDIZE != 0,
    )
}
