//! The node and bond stages of a full update with AVX-512 (F, BW, VBMI).
//!
//! - Bonds: 64 nodes of a column at a time, the bond table and the outcome table
//!   (`BOND_APPLY`) read by byte permutes. Only bonds whose entry is certain are applied
//!   here; their outcomes are ORed into the output, so the order in which they are applied
//!   does not matter.
//! - Nodes (a dense lattice, the branch-free path): 16 nodes at a time, the collision and
//!   gravity entries gathered; a node whose lookups are all certain is written here.
//!
//! What draws a random number (a bond, a node's gravity, or a whole node that persists, is
//! bulk with movers, draws in collision or lies on the lattice's edge) is marked and done
//! afterwards by the scalar code, which draws each node's or bond's own variable (`rng`), so
//! the result is bit-identical with the scalar stages (`tests/engine.rs`). The scalar code
//! is the portable fallback.

use super::StageCounts;
use super::bond_io::{BondIn, BondTables, ColPlan, DRAWS, GENERAL, TileOut};
use super::bulk::B_BULK;
use crate::engine::geometry::Geo;
use crate::engine::rng::Key;
use crate::engine::rules::Rules;
use crate::engine::world::{GEOM, SOLID};
use crate::ruleset::lattice::{FLUID, MOVERS, OUT_FLUIDIZE, opp};
use crate::ruleset::tables::DET;
use std::arch::x86_64::*;

/// Whether this CPU can run the AVX-512 bond pass.
pub(super) fn available() -> bool {
    is_x86_feature_detected!("avx512f")
        && is_x86_feature_detected!("avx512bw")
        && is_x86_feature_detected!("avx512vbmi")
}

#[inline]
#[target_feature(enable = "avx512f,avx512bw")]
unsafe fn load(s: &[u8], k: __mmask64) -> __m512i {
    // SAFETY (caller): `s` has at least as many bytes as `k` has low bits set.
    unsafe { _mm512_maskz_loadu_epi8(k, s.as_ptr() as *const i8) }
}

#[inline]
#[target_feature(enable = "avx512f,avx512bw")]
unsafe fn or_into(s: &mut [u8], k: __mmask64, v: __m512i) {
    // SAFETY (caller): as `load`.
    unsafe {
        let p = s.as_mut_ptr() as *mut i8;
        let old = _mm512_maskz_loadu_epi8(k, p);
        _mm512_mask_storeu_epi8(p, k, _mm512_or_si512(old, v));
    }
}

#[inline]
#[target_feature(enable = "avx512f")]
fn set(x: u8) -> __m512i {
    _mm512_set1_epi8(x as i8)
}

/// The certain bonds of the fast rows `col.jlo..col.jhi` of column `i`; `flags` (the
/// column's, indexed by row) receives the bonds that draw, and `GENERAL` for the nodes of a
/// 64-row chunk that holds a solid node (those take the scalar path whole).
///
/// # Safety
/// The CPU must have AVX-512 F, BW and VBMI (`available`).
#[target_feature(enable = "avx512f,avx512bw,avx512vbmi")]
pub(super) unsafe fn bond_column(
    b: &BondIn,
    t: &BondTables,
    o: &mut TileOut,
    i: usize,
    col: &ColPlan,
    base: usize,
    flags: &mut [u8],
) {
    let h = b.g.h;
    let code_t = unsafe { _mm512_loadu_si512(t.code.as_ptr() as *const _) };
    let skip = b.skip_empty;
    let mut j = col.jlo;
    while j < col.jhi {
        let len = (col.jhi - j).min(64);
        let k: __mmask64 = if len == 64 { !0 } else { (1u64 << len) - 1 };
        let x = i * h + j;
        // SAFETY: every slice below is cut to `len` bytes before its masked access (the
        // neighbours of fast rows lie on the lattice, in this tile: `ColPlan`).
        unsafe {
            let nx = load(&b.mid_n[x..x + len], k);
            let hx = load(&b.mid_h[x..x + len], k);
            if _mm512_mask_test_epi8_mask(k, hx, set(SOLID)) != 0 {
                flags[j..j + len].fill(GENERAL);
                j += len;
                continue;
            }
            let bulk_x = _mm512_mask_test_epi8_mask(k, load(&b.bulk[x..x + len], k), set(B_BULK));
            let lx = x - base;
            let mut drawn = _mm512_setzero_si512();
            for d in 0..3 {
                let od = opp(d);
                let y = x + col.off[d];
                let ny = load(&b.mid_n[y..y + len], k);
                let hy = load(&b.mid_h[y..y + len], k);
                let by = load(&b.bulk[y..y + len], k);
                let m_x = _mm512_mask_test_epi8_mask(k, nx, set(1 << d));
                let r_x = _mm512_mask_test_epi8_mask(k, hx, set(1 << d)) & !m_x;
                let two = _mm512_mask_testn_epi8_mask(k, hy, set(SOLID));
                let m_y = _mm512_mask_test_epi8_mask(two, ny, set(1 << od));
                let r_y = _mm512_mask_test_epi8_mask(two, hy, set(1 << od)) & !m_y;
                let bulk_y = _mm512_mask_test_epi8_mask(two, by, set(B_BULK));
                // Index xs + 3·ys + 12·bulk(X) + 24·bulk(Y), ys = W (3) against a wall.
                let mut idx = _mm512_maskz_mov_epi8(m_x, set(1));
                idx = _mm512_mask_add_epi8(idx, r_x, idx, set(2));
                idx = _mm512_mask_add_epi8(idx, m_y, idx, set(3));
                idx = _mm512_mask_add_epi8(idx, r_y, idx, set(6));
                idx = _mm512_mask_add_epi8(idx, k & !two, idx, set(9));
                idx = _mm512_mask_add_epi8(idx, bulk_x, idx, set(12));
                idx = _mm512_mask_add_epi8(idx, bulk_y, idx, set(24));
                let active = if skip {
                    let xs = m_x | r_x;
                    let looked = if b.dense { two } else { two & (xs | m_y | r_y) };
                    looked | (k & !two & xs)
                } else {
                    k
                };
                let e = _mm512_permutexvar_epi8(idx, code_t);
                let draws = _mm512_mask_test_epi8_mask(active, e, set(DRAWS));
                let certain = active & !draws;
                o.counts[0] += certain.count_ones() as u64;
                o.vector += certain.count_ones() as u64;
                drawn = _mm512_or_si512(drawn, _mm512_maskz_mov_epi8(draws, set(1 << d)));
                let c = _mm512_maskz_mov_epi8(certain, e);
                let tab = |p: usize| _mm512_loadu_si512(t.apply[d][p].as_ptr() as *const _);
                let a = |p: usize| _mm512_permutexvar_epi8(c, tab(p));
                or_into(&mut o.n[lx..lx + len], k, a(0));
                or_into(&mut o.h[lx..lx + len], k, a(1));
                let ly = lx + col.off[d];
                or_into(&mut o.n[ly..ly + len], two, a(2));
                or_into(&mut o.h[ly..ly + len], two, a(3));
            }
            _mm512_mask_storeu_epi8(flags[j..j + len].as_mut_ptr() as *mut i8, k, drawn);
        }
        j += len;
    }
}

/// `pend` value of a node that the scalar node stage does whole; any other value of a
/// pending node is its gravity table index (collision was certain, gravity draws).
pub(super) const PENDING_ALL: u32 = u32::MAX;

#[inline]
#[target_feature(enable = "avx512f,avx512bw")]
unsafe fn load16(s: &[u8], k: __mmask16) -> __m512i {
    // SAFETY (caller): `s` has at least as many bytes as `k` has low bits set.
    unsafe {
        _mm512_cvtepu8_epi32(_mm512_castsi512_si128(_mm512_maskz_loadu_epi8(
            k as u64,
            s.as_ptr() as *const i8,
        )))
    }
}

#[inline]
#[target_feature(enable = "avx512f")]
fn set32(x: u32) -> __m512i {
    _mm512_set1_epi32(x as i32)
}

/// The node stage of column `i` of a dense lattice (full update, branch-free path): writes
/// `out_n`/`out_h` (the column's) for every node whose lookups are all certain; marks the
/// others in `bits` (bit j of the column's words) with `pend[j]` = its gravity index or
/// `PENDING_ALL`.
///
/// # Safety
/// The CPU must have AVX-512 F, BW and VBMI (`available`).
#[allow(clippy::too_many_arguments)]
#[target_feature(enable = "avx512f,avx512bw,avx512vbmi")]
pub(super) unsafe fn node_column(
    g: Geo,
    rules: &Rules,
    node: &[u8],
    hb: &[u8],
    bulk: &[u8],
    i: usize,
    out_n: &mut [u8],
    out_h: &mut [u8],
    pend: &mut [u32],
    bits: &mut [u64],
    counts: &mut StageCounts,
) -> u64 {
    let h = g.h;
    if i == 0 || i + 1 >= g.w {
        // Edge columns: the context looks across the lattice's edge.
        pend.fill(PENDING_ALL);
        for (w, b) in bits.iter_mut().enumerate() {
            let n = (h - 64 * w).min(64);
            *b = if n == 64 { !0 } else { (1u64 << n) - 1 };
        }
        return 0;
    }
    let use_ctx = rules.friction_ctx || rules.gravity_ctx;
    let ctx_base = unsafe { _mm512_loadu_si512(rules.gravity.ctx_base.as_ptr() as *const _) };
    let coll = rules.collision.entries.as_ptr() as *const i32;
    let grav = rules.gravity.entries.as_ptr() as *const i32;
    debug_assert!(rules.collision.entries.len() >= 64 * 128);
    let persist = rules.persist_thr > 0;
    let o = i & 1;
    let mut vector = 0;
    let mut j = 0;
    while j < h {
        let len = (h - j).min(16);
        let all: __mmask16 = if len == 16 { !0 } else { (1u16 << len) - 1 };
        // Row 0 has no node below: the scalar path.
        let k16 = if j == 0 { all & !1 } else { all };
        let k = i * h + j;
        // SAFETY: the slices are cut to `len` bytes (the lower neighbours of rows ≥ 1 of an
        // inner column lie on the lattice; row 0's lanes are masked out of every use).
        unsafe {
            let n = load16(&node[k..k + len], k16);
            let hv = load16(&hb[k..k + len], k16);
            let bu = load16(&bulk[k..k + len], k16);
            let ctx = if use_ctx {
                // Lower neighbours SE, S, SW (k ≥ h, as i ≥ 1: all on the lattice).
                let (se, s, sw) = (k + h - 1 + o, k - 1, k + o - 1 - h);
                let sup = |q: usize| {
                    _mm512_mask_test_epi32_mask(
                        k16,
                        load16(&hb[q..q + len], k16),
                        set32(SOLID as u32),
                    ) | _mm512_mask_test_epi32_mask(
                        k16,
                        load16(&bulk[q..q + len], k16),
                        set32(B_BULK as u32),
                    )
                };
                let below = _mm512_or_si512(
                    _mm512_and_si512(load16(&hb[s..s + len], k16), set32((SOLID | 0x3f) as u32)),
                    _mm512_and_si512(load16(&node[s..s + len], k16), set32(0x7f)),
                );
                let empty = _mm512_mask_testn_epi32_mask(k16, below, below);
                let mut c = _mm512_maskz_mov_epi32(sup(se), set32(1));
                c = _mm512_mask_add_epi32(c, sup(s), c, set32(2));
                c = _mm512_mask_add_epi32(c, sup(sw), c, set32(4));
                _mm512_mask_add_epi32(c, empty, c, set32(8))
            } else {
                _mm512_setzero_si512()
            };
            let geo = _mm512_mask_test_epi32_mask(k16, hv, set32(GEOM as u32));
            let bulkm = _mm512_mask_test_epi32_mask(k16, bu, set32(B_BULK as u32));
            let movers = _mm512_mask_test_epi32_mask(k16, n, set32(MOVERS as u32));
            let fluid = if persist {
                _mm512_mask_test_epi32_mask(k16, n, set32(FLUID as u32))
            } else {
                0
            };
            let mut whole = (all & !k16) | (k16 & !geo & (fluid | (bulkm & movers)));
            let loose = k16 & !geo & !bulkm & !whole;
            let s0 = _mm512_and_si512(n, set32(0x7f));
            let h0 = _mm512_and_si512(hv, set32(0x3f));
            let i1 = _mm512_or_si512(_mm512_slli_epi32(h0, 7), s0);
            let e1 = _mm512_mask_i32gather_epi32(_mm512_setzero_si512(), loose, i1, coll, 4);
            let det1 = _mm512_mask_test_epi32_mask(loose, e1, set32(DET));
            whole |= loose & !det1;
            let s1 = _mm512_and_si512(e1, set32(0x7f));
            let h1 = _mm512_and_si512(_mm512_srli_epi32(e1, 8), set32(0x3f));
            let i2 = _mm512_add_epi32(
                _mm512_permutexvar_epi32(ctx, ctx_base),
                _mm512_or_si512(_mm512_slli_epi32(h1, 7), s1),
            );
            let e2 = _mm512_mask_i32gather_epi32(_mm512_setzero_si512(), det1, i2, grav, 4);
            let det2 = _mm512_mask_test_epi32_mask(det1, e2, set32(DET));
            let drawn = det1 & !det2;
            counts.node[0] += det1.count_ones() as u64;
            counts.gravity[0] += det2.count_ones() as u64;
            // Outputs: geometry as it is; a bulk node without movers keeps its particles
            // (its flag cleared); a loose node as collision and gravity leave it.
            let fl = _mm512_mask_test_epi32_mask(det2, e2, set32(OUT_FLUIDIZE));
            let mut on = _mm512_maskz_mov_epi32(k16 & bulkm & !whole, s0);
            on = _mm512_mask_mov_epi32(on, det2, _mm512_and_si512(e2, set32(0x7f)));
            on = _mm512_mask_or_epi32(on, fl, on, set32(FLUID as u32));
            let mut oh = _mm512_maskz_mov_epi32(k16 & bulkm & !whole, h0);
            oh = _mm512_mask_mov_epi32(
                oh,
                det2,
                _mm512_and_si512(_mm512_srli_epi32(e2, 8), set32(0x3f)),
            );
            oh = _mm512_mask_mov_epi32(oh, geo, _mm512_and_si512(hv, set32(GEOM as u32)));
            let done = geo | (k16 & bulkm & !whole) | det2;
            vector += done.count_ones() as u64;
            _mm512_mask_cvtepi32_storeu_epi8(out_n[j..j + len].as_mut_ptr() as *mut i8, done, on);
            _mm512_mask_cvtepi32_storeu_epi8(out_h[j..j + len].as_mut_ptr() as *mut i8, done, oh);
            let pv = _mm512_mask_mov_epi32(set32(PENDING_ALL), drawn, i2);
            let pending = whole | drawn;
            _mm512_mask_storeu_epi32(pend[j..j + len].as_mut_ptr() as *mut i32, pending, pv);
            bits[j / 64] |= (pending as u64) << (j % 64);
        }
        j += len;
    }
    vector
}

/// Rows per band of the transposes.
const TRANSPOSE_ROWS: usize = 32;

/// Value of a random support entry in the vector sweep's tables (real values are 0..=2).
const RANDOM_LANE: u8 = 0x80;

/// `pre` bits of a node: solid, fluid flag, holds rest particles (and is no geometry).
const PRE_SOLID: u8 = 1;
const PRE_FLUID: u8 = 2;
const PRE_HOLDS: u8 = 4;

/// The support sweep (deterministic support table) with AVX-512, row by row.
///
/// The sweep's dependencies run one level down (level = 2j + i mod 2): the even columns of
/// row j need row j − 1, the odd columns of row j need the even columns of row j and the odd
/// ones of row j − 1. So each row is two vectors' worth of independent nodes once the
/// lattice is held by rows with even and odd columns apart: `pre` (solid, fluid flag, holds
/// rest particles) and the bulk values are transposed into such row-major arrays, with a
/// virtual row below row 0 and a padding column on each side standing for what lies off the
/// lattice (solid, or nothing below a periodic lattice's row 0, or the wrapped column), then
/// swept 64 nodes at a time, the support table read by byte permutes, and the values
/// transposed back. `rows` is the scratch for the planes (about one byte per node, kept
/// between updates). Returns the number of loose nodes. Equals `support_full`'s scalar sweeps
/// (`tests/engine.rs`).
///
/// # Safety
/// The CPU must have AVX-512 F, BW and VBMI (`available`).
#[target_feature(enable = "avx512f,avx512bw,avx512vbmi")]
pub(super) unsafe fn support_sweep(
    g: Geo,
    node: &[u8],
    hb: &[u8],
    bulk: &mut [u8],
    rules: &Rules,
    rows: &mut Vec<u8>,
    redraw: Option<Key>,
) -> u64 {
    let (w, h) = (g.w, g.h);
    let half = [w.div_ceil(2), w / 2];
    // Row stride (padding column each side, room for a whole last vector), rows 0..=h (row 0
    // virtual: below the lattice). One byte per node: `pre` in bits 0..2, its value in 3..5.
    let stride = half[0] + 2 + 64;
    let plane = stride * (h + 1);
    rows.resize(2 * plane, 0);
    let (cell_e, cell_o) = rows.split_at_mut(plane);
    // Off the lattice: solid, except below row 0 of a periodic lattice (nothing).
    let below = if g.periodic { 0 } else { PRE_SOLID };
    cell_e[..stride].fill(below);
    cell_o[..stride].fill(below);
    for r in 1..=h {
        for (p, plane) in [&mut *cell_e, &mut *cell_o].into_iter().enumerate() {
            plane[r * stride] = PRE_SOLID;
            plane[r * stride + half[p] + 1] = PRE_SOLID;
        }
    }
    let parallel = rayon::current_num_threads() > 1 && w * h >= 4 * super::PARALLEL_MIN_NODES;
    transpose_in(g, node, hb, cell_e, cell_o, stride, parallel);
    if g.periodic {
        // Column −1 ≡ w − 1 (odd), column w ≡ 0 (even); w is even.
        for r in 1..=h {
            cell_o[r * stride] = cell_o[r * stride + half[1]];
            cell_e[r * stride + half[0] + 1] = cell_e[r * stride + 1];
        }
    }
    let t = unsafe { support_tables(rules, redraw.is_some()) };
    let mut lut = [0u8; 64];
    lut[..16].copy_from_slice(&super::bulk::CLASS_LUT);
    let lut = unsafe { _mm512_loadu_si512(lut.as_ptr() as *const _) };
    // Class of the nodes at `at..at + 64`: CLASS_LUT[solid | fluid << 1 | kind << 2].
    let class = |cells: &[u8], at: usize| unsafe {
        let x = _mm512_loadu_si512(cells[at..at + 64].as_ptr() as *const _);
        let x = _mm512_or_si512(
            _mm512_and_si512(x, set(PRE_SOLID | PRE_FLUID)),
            _mm512_and_si512(_mm512_srli_epi16(x, 1), set(B_BULK << 2)),
        );
        _mm512_permutexvar_epi8(x, lut)
    };
    let mut loose = 0u64;
    for r in 1..=h {
        for p in 0..2 {
            let n = half[p];
            let mut m = 0;
            while m < n {
                let len = (n - m).min(64);
                let k: __mmask64 = if len == 64 { !0 } else { (1u64 << len) - 1 };
                let at = r * stride + m + 1;
                // Lower neighbours SE, S, SW of lane m (index m + 1 in its row).
                let (se, s, sw) = if p == 0 {
                    (
                        class(cell_o, at - stride),
                        class(cell_e, at - stride),
                        class(cell_o, at - stride - 1),
                    )
                } else {
                    (
                        class(cell_e, at + 1),
                        class(cell_o, at - stride),
                        class(cell_e, at),
                    )
                };
                let own = if p == 0 { &*cell_e } else { &*cell_o };
                let own = unsafe { _mm512_loadu_si512(own[at..at + 64].as_ptr() as *const _) };
                let fluid = _mm512_srli_epi16(_mm512_and_si512(own, set(PRE_FLUID)), 1);
                let low = _mm512_or_si512(
                    _mm512_or_si512(fluid, _mm512_slli_epi16(se, 1)),
                    _mm512_slli_epi16(s, 4),
                );
                let mut v = _mm512_permutex2var_epi8(t[0].0, low, t[0].1);
                for (c, &(a, b)) in t.iter().enumerate().skip(1) {
                    let sel = _mm512_cmpeq_epi8_mask(sw, set(c as u8));
                    v = _mm512_mask_mov_epi8(v, sel, _mm512_permutex2var_epi8(a, low, b));
                }
                let holds = _mm512_test_epi8_mask(own, set(PRE_HOLDS)) & k;
                let random = _mm512_cmpeq_epi8_mask(v, set(RANDOM_LANE)) & holds;
                if random != 0
                    && let Some(key) = redraw
                {
                    // Node (2(m + l) + p, r − 1) of lane l.
                    let first = (2 * m + p) * h + (r - 1);
                    v = unsafe { draw_lanes(rules, key, v, low, sw, random, first, 2 * h) };
                }
                let zero = _mm512_cmpeq_epi8_mask(v, _mm512_setzero_si512());
                v = _mm512_mask_mov_epi8(v, zero, set(super::B_LOOSE));
                let v = _mm512_maskz_mov_epi8(holds, v);
                loose += (_mm512_cmpeq_epi8_mask(v, set(super::B_LOOSE)) & k).count_ones() as u64;
                let cell = _mm512_or_si512(
                    _mm512_and_si512(own, set(PRE_SOLID | PRE_FLUID | PRE_HOLDS)),
                    _mm512_slli_epi16(v, 3),
                );
                let out = if p == 0 { &mut *cell_e } else { &mut *cell_o };
                unsafe {
                    _mm512_mask_storeu_epi8(out[at..at + 64].as_mut_ptr() as *mut i8, k, cell)
                };
                m += len;
            }
            if g.periodic {
                // The wrapped columns, for the odd columns of this row (p = 0) and the even
                // ones of the next (p = 1).
                if p == 0 {
                    cell_e[r * stride + half[0] + 1] = cell_e[r * stride + 1];
                } else {
                    cell_o[r * stride] = cell_o[r * stride + half[1]];
                }
            }
        }
    }
    transpose_out(g, bulk, cell_e, cell_o, stride, parallel);
    loose
}

/// The support table as 8 sub-tables of 128 values (the lower-left class picks one), each as
/// two vectors for `_mm512_permutex2var_epi8`. A random entry (a random table without memory,
/// drawn by node: `drawn`) reads as `RANDOM_LANE`, resolved by [`draw_lanes`].
///
/// # Safety
/// The CPU must have AVX-512 F, BW and VBMI (`available`).
#[target_feature(enable = "avx512f,avx512bw,avx512vbmi")]
unsafe fn support_tables(rules: &Rules, drawn: bool) -> Vec<(__m512i, __m512i)> {
    let mut tab = [[0u8; 128]; 8];
    for (x, &e) in rules.support.entries.iter().enumerate().take(1024) {
        tab[x >> 7][x & 127] = if e & DET != 0 {
            (e & 0xff) as u8
        } else {
            assert!(drawn, "a random support table needs its draw key");
            RANDOM_LANE
        };
    }
    tab.iter()
        .map(|q| unsafe {
            (
                _mm512_loadu_si512(q.as_ptr() as *const _),
                _mm512_loadu_si512(q[64..].as_ptr() as *const _),
            )
        })
        .collect()
}

/// The values `v` with each lane of `random` drawn as the scalar sweep draws it (the node's
/// variable of the support key `key`, as `support_mem` draws it), from its support input (`low`, and
/// `sw` the lower-left class). Lane l is node `first + l * step`.
///
/// # Safety
/// The CPU must have AVX-512 F, BW and VBMI (`available`).
#[target_feature(enable = "avx512f,avx512bw,avx512vbmi")]
#[allow(clippy::too_many_arguments)]
unsafe fn draw_lanes(
    rules: &Rules,
    key: Key,
    v: __m512i,
    low: __m512i,
    sw: __m512i,
    random: __mmask64,
    first: usize,
    step: usize,
) -> __m512i {
    let (mut va, mut la, mut sa) = ([0u8; 64], [0u8; 64], [0u8; 64]);
    unsafe {
        _mm512_storeu_si512(va.as_mut_ptr() as *mut _, v);
        _mm512_storeu_si512(la.as_mut_ptr() as *mut _, low);
        _mm512_storeu_si512(sa.as_mut_ptr() as *mut _, sw);
    }
    let mut bits = random;
    while bits != 0 {
        let l = bits.trailing_zeros() as usize;
        bits &= bits - 1;
        let x = (sa[l] as usize) << 7 | la[l] as usize;
        let draw = key.draw((first + l * step) as u64);
        va[l] = rules.pick_with(&rules.support, x, draw) as u8;
    }
    unsafe { _mm512_loadu_si512(va.as_ptr() as *const _) }
}

/// The `pre` planes from the column-major state: column i = 2m + p, row j → plane p, row
/// j + 1, index m + 1. By bands of rows (so the rows written stay in the cache), on several
/// threads when `parallel`.
fn transpose_in(
    g: Geo,
    node: &[u8],
    hb: &[u8],
    pre_e: &mut [u8],
    pre_o: &mut [u8],
    stride: usize,
    parallel: bool,
) {
    use crate::ruleset::lattice::CENTRE;
    use rayon::prelude::*;
    let (w, h) = (g.w, g.h);
    let band = |(b, (ce, co)): (usize, (&mut [u8], &mut [u8]))| {
        let j0 = b * TRANSPOSE_ROWS;
        let j1 = (j0 + TRANSPOSE_ROWS).min(h);
        for i in 0..w {
            let (p, m) = (i & 1, i / 2 + 1);
            let plane = if p == 0 { &mut *ce } else { &mut *co };
            let (cn, ch) = (&node[i * h + j0..i * h + j1], &hb[i * h + j0..i * h + j1]);
            for (t, (&n, &x)) in cn.iter().zip(ch).enumerate() {
                let holds =
                    (x & crate::engine::world::GEOM == 0) & ((n & CENTRE) | (x & 0x3f) != 0);
                plane[t * stride + m] = (x >> 6) & PRE_SOLID | (n >> 7) << 1 | (holds as u8) << 2;
            }
        }
    };
    let rows = TRANSPOSE_ROWS * stride;
    let (e, o) = (&mut pre_e[stride..], &mut pre_o[stride..]);
    if parallel {
        e.par_chunks_mut(rows)
            .zip(o.par_chunks_mut(rows))
            .enumerate()
            .for_each(band);
    } else {
        e.chunks_mut(rows)
            .zip(o.chunks_mut(rows))
            .enumerate()
            .for_each(band);
    }
}

/// The bulk values (bits 3..5 of the cells) back from the planes into the column-major array (by groups of columns,
/// on several threads when `parallel`).
fn transpose_out(
    g: Geo,
    bulk: &mut [u8],
    val_e: &[u8],
    val_o: &[u8],
    stride: usize,
    parallel: bool,
) {
    use rayon::prelude::*;
    const COLS: usize = 16;
    let h = g.h;
    let group = |(c, cols): (usize, &mut [u8])| {
        for j0 in (0..h).step_by(TRANSPOSE_ROWS) {
            let j1 = (j0 + TRANSPOSE_ROWS).min(h);
            for (q, col) in cols.chunks_mut(h).enumerate() {
                let i = c * COLS + q;
                let (p, m) = (i & 1, i / 2 + 1);
                let plane = if p == 0 { val_e } else { val_o };
                for (t, b) in col[j0..j1].iter_mut().enumerate() {
                    *b = plane[(j0 + t + 1) * stride + m] >> 3;
                }
            }
        }
    };
    if parallel {
        bulk.par_chunks_mut(COLS * h).enumerate().for_each(group);
    } else {
        bulk.chunks_mut(COLS * h).enumerate().for_each(group);
    }
}
