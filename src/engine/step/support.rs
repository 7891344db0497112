//! The support sweep (MODEL.md §3.1): which nodes holding rest particles are bulk, from the
//! bottom up, each from its own state and its three lower neighbours' classes through the
//! support table. Full sweeps (row by row, by column strips in parallel, or AVX-512), the
//! incremental sweep of the active region, and the world's support values kept current.

use super::bulk::{B_LOOSE, B_NONE, BulkView, inner_support_index, support_input};
use super::memory::{MemCtx, contact_key, support_key, support_mem, support_sweep_mem};
#[cfg(target_arch = "x86_64")]
use super::simd;
use super::{PARALLEL_MIN_NODES, Stepper};
use crate::engine::geometry::Geo;
use crate::engine::rng::Key;
use crate::engine::rules::Rules;
use crate::engine::world::{GEOM, NO_INPUT, SupportMemory, World};
use crate::error::GmlgError;
use crate::ruleset::lattice::*;
use crate::ruleset::tables::{DET, MEMORY_OFF, MEMORY_REDRAW};
use rayon::prelude::*;
use std::sync::atomic::{AtomicU8, Ordering::Relaxed};
use std::time::Instant;

/// Support value of node (i, j) from its own state and its lower neighbours' values. A
/// random outcome (a random table without memory, `MEMORY_REDRAW`, `redraw` = this update's
/// support key) is the node's variable, as `support_mem` draws it; without `redraw` the
/// table is certain.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn support_of<B: BulkView + ?Sized>(
    g: Geo,
    node: &[u8],
    hb: &[u8],
    bulk: &B,
    rules: &Rules,
    redraw: Option<Key>,
    i: usize,
    j: usize,
) -> u8 {
    let Some(idx) = support_input(g, node, hb, bulk, i, j) else {
        return B_NONE;
    };
    let v = match redraw {
        // The counter is the node's index in the world (stride h), whatever `g.s`.
        Some(key) if !Rules::is_det(&rules.support, idx) => {
            rules.pick_with(&rules.support, idx, key.draw((i * g.h + j) as u64))
        }
        _ => {
            assert!(
                Rules::is_det(&rules.support, idx),
                "a random support entry without its key"
            );
            rules.pick_with(&rules.support, idx, 0)
        }
    };
    match v as u8 {
        0 => B_LOOSE,
        b => b,
    }
}

/// `support_of` for an inner node and a deterministic support table, without branches on
/// the node's content: the table is read for every node and the value kept where the node
/// holds rest particles.
#[inline(always)]
fn support_det_inner(
    g: Geo,
    node: &[u8],
    hb: &[u8],
    bulk: &[AtomicU8],
    rules: &Rules,
    i: usize,
    j: usize,
) -> u8 {
    let k = i * g.s + j;
    let (n, h) = (node[k], hb[k]);
    let idx = inner_support_index(g, node, hb, bulk, i, k);
    let e = rules.support.entries[idx];
    debug_assert!(e & DET != 0);
    let v = (e & 0xff) as u8;
    let v = v | ((v == 0) as u8 * B_LOOSE);
    let holds = (h & GEOM == 0) & ((n & CENTRE != 0) | (h & 0x3f != 0));
    v * holds as u8
}

/// Support sweep: bulk values, bottom up by height level. Returns the number of nodes that
/// hold rest particles but are not bulk.
fn support_sweep(
    g: Geo,
    node: &[u8],
    hb: &[u8],
    bulk: &mut [u8],
    rules: &Rules,
    redraw: Option<Key>,
) -> u64 {
    let mut loose = 0;
    for j in 0..g.h {
        for parity in 0..2 {
            let mut i = parity;
            while i < g.w {
                let b = support_of(g, node, hb, bulk, rules, redraw, i, j);
                bulk[i * g.s + j] = b;
                loose += (b == B_LOOSE) as u64;
                i += 2;
            }
        }
    }
    loose
}

/// Levels per band of the strip-wise support sweep, and the narrowest strip (columns).
const SWEEP_BAND: usize = 32;
const SWEEP_STRIP: usize = 2 * SWEEP_BAND;

/// How many column strips the support sweep uses here (0: the plain serial sweep). Only
/// deterministic support tables, whose result does not depend on the order, are swept by
/// strips: strips of ≥ 64 columns keep a band's nodes in the first-level cache, and run in
/// parallel on several threads.
fn sweep_strips(g: Geo, rules: &Rules) -> usize {
    let by_node = rules.support_deterministic() || rules.support_engine_mode() == MEMORY_REDRAW;
    if g.w < SWEEP_STRIP || !by_node {
        return 0;
    }
    g.w / SWEEP_STRIP
}

/// The nodes of level `l` (level = 2j + i mod 2) in columns lo..hi (taken modulo the width).
#[allow(clippy::too_many_arguments)]
fn sweep_level(
    g: Geo,
    node: &[u8],
    hb: &[u8],
    cells: &[AtomicU8],
    rules: &Rules,
    dense: bool,
    redraw: Option<Key>,
    l: usize,
    lo: usize,
    hi: usize,
) -> u64 {
    let p = l & 1;
    let j = (l - p) / 2;
    if j >= g.h {
        return 0;
    }
    let mut loose = 0;
    let mut c = lo + ((lo & 1) ^ p);
    while c < hi {
        let i = if c >= g.w { c - g.w } else { c };
        let b = if redraw.is_none() && dense && i >= 1 && i + 1 < g.w && j >= 1 {
            support_det_inner(g, node, hb, cells, rules, i, j)
        } else {
            support_of(g, node, hb, cells, rules, redraw, i, j)
        };
        cells[i * g.s + j].store(b, Relaxed);
        loose += (b == B_LOOSE) as u64;
        c += 2;
    }
    loose
}

/// Support sweep over `strips` column strips, for deterministic support tables: bands of
/// `SWEEP_BAND` levels, each first as one trapezoid per strip (narrowing by a column per level,
/// so that it needs nothing from its neighbours' band), then as one triangle per seam between
/// strips. A node depends only on nodes one level below and at most one column away, so every
/// node finds its lower neighbours done, and the values equal the row-by-row sweep's. The
/// strips (and then the seams) of a band run in parallel when `parallel`.
#[allow(clippy::too_many_arguments)]
fn support_sweep_strips(
    g: Geo,
    node: &[u8],
    hb: &[u8],
    bulk: &mut [u8],
    rules: &Rules,
    strips: usize,
    parallel: bool,
    dense: bool,
    redraw: Option<Key>,
) -> u64 {
    assert!(strips >= 1 && g.w >= SWEEP_STRIP * strips);
    // SAFETY: AtomicU8 has the size and alignment of u8, and `bulk` is borrowed exclusively
    // for the lifetime of `cells`.
    let cells: &[AtomicU8] = unsafe { &*(bulk as *mut [u8] as *const [AtomicU8]) };
    let bounds: Vec<usize> = (0..=strips).map(|s| s * g.w / strips).collect();
    // Column of each seam: between strips, and (periodic) across the lattice's edge at 0 ≡ w.
    let seams: Vec<usize> = if g.periodic {
        (0..strips)
            .map(|s| if s == 0 { g.w } else { bounds[s] })
            .collect()
    } else {
        bounds[1..strips].to_vec()
    };
    let levels = 2 * g.h;
    let mut loose = 0;
    let mut l0 = 0;
    while l0 < levels {
        let band = SWEEP_BAND.min(levels - l0);
        let level = |l: usize, lo: usize, hi: usize| {
            sweep_level(g, node, hb, cells, rules, dense, redraw, l, lo, hi)
        };
        let trapezoid = |s: usize| {
            let (a, b) = (bounds[s], bounds[s + 1]);
            let left = g.periodic || s > 0;
            let right = g.periodic || s + 1 < strips;
            (0..band)
                .map(|t| {
                    let lo = a + if left { t } else { 0 };
                    let hi = b - if right { t } else { 0 };
                    level(l0 + t, lo, hi)
                })
                .sum::<u64>()
        };
        let triangle = |&c: &usize| (1..band).map(|t| level(l0 + t, c - t, c + t)).sum::<u64>();
        if parallel {
            loose += (0..strips).into_par_iter().map(trapezoid).sum::<u64>();
            loose += seams.par_iter().map(triangle).sum::<u64>();
        } else {
            loose += (0..strips).map(trapezoid).sum::<u64>();
            loose += seams.iter().map(triangle).sum::<u64>();
        }
        l0 += band;
    }
    loose
}

/// Padding rows per column of the support sweep's copy of the planes.
const PAD_ROWS: usize = 64;

/// Whether the column-major planes of a lattice this high alias in the cache: at a height
/// that is a multiple of 1 024 bytes the same row of neighbouring columns (and of the three
/// planes) falls into a few cache sets, and the sweep, which walks a level across columns,
/// evicts its own lines (ARCHITECTURE.md, "A measured layout problem").
fn aliases(g: Geo) -> bool {
    g.h.is_multiple_of(1024)
}

/// The support sweep's padded copy of the planes (stride h + `PAD_ROWS`), kept between
/// updates.
#[derive(Clone, Debug, Default)]
pub(super) struct PadPlanes {
    node: Vec<u8>,
    hb: Vec<u8>,
    bulk: Vec<u8>,
}

/// The full support sweep: by strips when `sweep_strips` allows (in parallel on several
/// threads), else row by row (a random entry drawing the node's support variable of update
/// `update`); with `simd` (the vector sweep's scratch) by the AVX-512 sweep where the CPU has
/// it. With `pad`, at a height whose planes alias (`aliases`), the scalar sweeps run on a
/// copy of the planes with a padded column stride: the same values, the copy costing a few
/// per cent of the sweep it speeds up.
#[allow(clippy::too_many_arguments)]
pub(super) fn support_full(
    g: Geo,
    node: &[u8],
    hb: &[u8],
    bulk: &mut [u8],
    rules: &Rules,
    seed: u64,
    update: u64,
    dense: bool,
    simd: Option<&mut Vec<u8>>,
    pad: Option<&mut PadPlanes>,
) -> u64 {
    // A random table without memory draws by node (`MEMORY_REDRAW`): every sweep below
    // gives the same values then, whatever its order.
    let redraw = (rules.support_engine_mode() == MEMORY_REDRAW).then(|| support_key(seed, update));
    #[cfg(target_arch = "x86_64")]
    if let Some(rows) = simd
        && simd::available()
        && (rules.support_deterministic() || redraw.is_some())
    {
        // SAFETY: the CPU has AVX-512 F, BW and VBMI.
        return unsafe { simd::support_sweep(g, node, hb, bulk, rules, rows, redraw) };
    }
    let _ = simd;
    if let Some(p) = pad
        && aliases(g)
    {
        let s = g.h + PAD_ROWS;
        let gp = Geo { s, ..g };
        if p.node.len() != g.w * s {
            // Rows h..s of a column are never read: a node reads only rows below its own.
            *p = PadPlanes {
                node: vec![0; g.w * s],
                hb: vec![0; g.w * s],
                bulk: vec![0; g.w * s],
            };
        }
        for (src, dst) in [(node, &mut p.node), (hb, &mut p.hb)] {
            for (a, z) in src.chunks_exact(g.h).zip(dst.chunks_exact_mut(s)) {
                z[..g.h].copy_from_slice(a);
            }
        }
        // A full sweep writes every node's value: the copy's old values are never read.
        let loose = support_scalar(gp, &p.node, &p.hb, &mut p.bulk, rules, dense, redraw);
        for (z, a) in bulk.chunks_exact_mut(g.h).zip(p.bulk.chunks_exact(s)) {
            z.copy_from_slice(&a[..g.h]);
        }
        return loose;
    }
    support_scalar(g, node, hb, bulk, rules, dense, redraw)
}

/// The scalar full sweeps: by strips when `sweep_strips` allows (in parallel on several
/// threads), else row by row.
fn support_scalar(
    g: Geo,
    node: &[u8],
    hb: &[u8],
    bulk: &mut [u8],
    rules: &Rules,
    dense: bool,
    redraw: Option<Key>,
) -> u64 {
    let strips = sweep_strips(g, rules);
    if strips >= 1 {
        // A band's strips are a few thousand nodes on a small lattice: not worth a wake-up.
        let parallel =
            rayon::current_num_threads() > 1 && strips >= 2 && g.w * g.h >= 4 * PARALLEL_MIN_NODES;
        support_sweep_strips(g, node, hb, bulk, rules, strips, parallel, dense, redraw)
    } else {
        support_sweep(g, node, hb, bulk, rules, redraw)
    }
}

/// Incremental support (deterministic support tables only): re-evaluate the dirty nodes and,
/// level by level, every node above whose lower neighbours changed. Gives exactly what a full
/// sweep gives, at the cost of the change.
#[allow(clippy::too_many_arguments)]
fn support_incremental(
    g: Geo,
    node: &[u8],
    hb: &[u8],
    bulk: &mut [u8],
    rules: &Rules,
    dirty: &[usize],
    sc: &mut Worklist,
    mem_state: &mut SupportMemory,
    loose: &mut u64,
    newly_loose: &mut Vec<usize>,
    memory: Option<Key>,
) {
    let levels = 2 * g.h + 2;
    if sc.buckets.len() != levels {
        sc.buckets = vec![Vec::new(); levels];
    }
    if sc.stamp.len() != bulk.len() {
        sc.stamp = vec![0; bulk.len()];
        sc.seed_mark = vec![0; bulk.len()];
        sc.epoch = 0;
    }
    sc.epoch = sc.epoch.wrapping_add(1);
    if sc.epoch == 0 {
        sc.stamp.iter_mut().for_each(|x| *x = 0);
        sc.seed_mark.iter_mut().for_each(|x| *x = 0);
        sc.epoch = 1;
    }
    let epoch = sc.epoch;
    let mut lo = levels;
    // Queue node k at its level (once per sweep).
    let mut enqueue = |sc: &mut Worklist, k: usize| {
        let (i, j) = (k / g.h, k % g.h);
        let l = 2 * j + (i & 1);
        if sc.stamp[k] != epoch {
            sc.stamp[k] = epoch;
            sc.buckets[l].push(k);
            lo = lo.min(l);
        }
    };
    for &k in dirty {
        enqueue(sc, k);
        sc.seed_mark[k] = epoch;
    }
    // With memory: the fluidized nodes of the last evaluation, whose outcome is redrawn
    // (their state may be unchanged, so they are not dirty); their class is unchanged unless
    // their value changes.
    if memory.is_some() {
        for k in std::mem::take(&mut mem_state.revisit) {
            enqueue(sc, k);
        }
    }
    let mut mem = memory.map(|key| MemCtx::new(rules, key, mem_state));
    let mut l = lo;
    while l < levels {
        let mut bucket = std::mem::take(&mut sc.buckets[l]);
        for &k in &bucket {
            let (i, j) = (k / g.h, k % g.h);
            let old = bulk[k];
            let b = match mem.as_mut() {
                Some(m) => support_mem(g, node, hb, &*bulk, m, i, j),
                None => support_of(g, node, hb, bulk, rules, None, i, j),
            };
            bulk[k] = b;
            *loose = *loose + (b == B_LOOSE) as u64 - (old == B_LOOSE) as u64;
            if b == B_LOOSE && old != B_LOOSE {
                newly_loose.push(k);
            }
            if b != old || sc.seed_mark[k] == epoch {
                for d in [0usize, 1, 5] {
                    let up = match d {
                        0 => (j + 1 < g.h).then_some((i, j + 1)),
                        _ => g.nb(i, j, d).filter(|&(_, nj)| nj + 1 > j || !g.periodic),
                    };
                    if let Some((ni, nj)) = up {
                        let q = ni * g.h + nj;
                        let lq = 2 * nj + (ni & 1);
                        if lq > l && sc.stamp[q] != epoch {
                            sc.stamp[q] = epoch;
                            sc.buckets[lq].push(q);
                        }
                    }
                }
            }
        }
        bucket.clear();
        sc.buckets[l] = bucket;
        l += 1;
    }
}

/// The incremental sweep's work lists: per level the nodes to re-evaluate, and per node the
/// sweep that queued it (`stamp`) or saw it edited (`seed_mark`).
#[derive(Clone, Debug, Default)]
pub(super) struct Worklist {
    buckets: Vec<Vec<usize>>,
    stamp: Vec<u32>,
    seed_mark: Vec<u32>,
    epoch: u32,
}

impl Stepper {
    /// Bring the world's support values up to date with its state (for update `w.update`):
    /// a full sweep, or the incremental one when active-region updating is on and the
    /// support table is deterministic (or draws by node). Returns the number of loose nodes.
    pub(super) fn ensure_support(&mut self, w: &mut World, rules: &Rules, seed: u64) -> u64 {
        let g = w.geo();
        let n = w.node.len();
        // A random table without memory runs on the memory path too (`MEMORY_REDRAW`): its
        // outcomes are drawn by node, so the incremental sweep gives the full sweep's values.
        let memory = rules.support_engine_mode() != MEMORY_OFF;
        let World {
            node,
            hb,
            support: sp,
            update,
            ..
        } = w;
        if sp.bulk.len() != n {
            sp.bulk = vec![0; n];
            sp.memory = SupportMemory::default();
            sp.all_dirty = true;
        }
        if memory && sp.memory.last.len() != n {
            sp.memory = SupportMemory::new(n, rules.support_engine_mode());
        }
        if sp.is_current(*update) {
            return sp.loose;
        }
        let t0 = Instant::now();
        if self.active_region
            && (memory || rules.support_deterministic())
            && !sp.all_dirty
            && sp.computed_for.is_some()
        {
            let dirty = std::mem::take(&mut sp.dirty);
            support_incremental(
                g,
                node,
                hb,
                &mut sp.bulk,
                rules,
                &dirty,
                &mut self.worklist,
                &mut sp.memory,
                &mut sp.loose,
                &mut sp.newly_loose,
                memory.then(|| support_key(seed, *update)),
            );
            sp.dirty = dirty;
            sp.dirty.clear();
        } else {
            sp.loose =
                if memory && (self.active_region || rules.support_engine_mode() != MEMORY_REDRAW) {
                    // (With active-region updating, the memory path's sweep also lists the nodes
                    // with a random outcome, which the next update's incremental sweep revisits.)
                    support_sweep_mem(
                        g,
                        node,
                        hb,
                        &mut sp.bulk,
                        &mut sp.memory,
                        rules,
                        seed,
                        *update,
                    )
                } else {
                    support_full(
                        g,
                        node,
                        hb,
                        &mut sp.bulk,
                        rules,
                        seed,
                        *update,
                        self.dense,
                        self.simd.then_some(&mut self.buf.support_rows),
                        Some(&mut self.buf.support_pad),
                    )
                };
            sp.dirty.clear();
            sp.all_dirty = false;
            self.act_valid = false;
        }
        sp.computed_for = Some(*update);
        self.profile.support += t0.elapsed().as_secs_f64();
        sp.loose
    }
}

/// Run the support sweep alone on the current state (bulk values and the count of loose
/// rest nodes), without changing the state: what the next update's support computation gives.
pub fn support_now(w: &World, rules: &Rules, seed: u64) -> (Vec<u8>, u64) {
    Stepper::new().support_values(w, rules, seed)
}

impl Stepper {
    /// [`support_now`], with this stepper's choice of the AVX-512 sweep.
    pub fn support_values(&self, w: &World, rules: &Rules, seed: u64) -> (Vec<u8>, u64) {
        let g = w.geo();
        let n = w.node.len();
        let sp = &w.support;
        if rules.support_engine_mode() != MEMORY_OFF {
            // The values depend on the memory (or, without memory, on draws by node): the
            // world's own when current, else a sweep from a copy of it.
            let have = sp.bulk.len() == n;
            if have && sp.is_current(w.update) {
                return (sp.bulk.clone(), sp.loose);
            }
            let mut bulk = if have { sp.bulk.clone() } else { vec![0u8; n] };
            let mut mem = if have && sp.memory.last.len() == n {
                sp.memory.clone()
            } else {
                SupportMemory::new(n, rules.support_engine_mode())
            };
            let loose = support_sweep_mem(
                g, &w.node, &w.hb, &mut bulk, &mut mem, rules, seed, w.update,
            );
            return (bulk, loose);
        }
        let mut bulk = vec![0u8; n];
        let loose = support_full(
            g,
            &w.node,
            &w.hb,
            &mut bulk,
            rules,
            seed,
            w.update,
            self.dense,
            self.simd.then_some(&mut Vec::new()),
            // Unpadded: a one-off sweep, and the reference the padded one is tested against.
            None,
        );
        (bulk, loose)
    }
}

/// The support values a rule set with `memory` carries from one update to the next (what a
/// checkpoint must save to continue exactly): the bulk array of the last support
/// computation, when it is current for the next update, and in mode `memory contacts` the
/// nodes' random numbers; `None` when there is none.
pub fn remembered_support(w: &World) -> Option<(&[u8], Option<&[u64]>)> {
    let sp = &w.support;
    let current = sp.bulk.len() == w.node.len() && sp.is_current(w.update);
    let draw = &sp.memory.draw;
    current.then_some((
        &sp.bulk[..],
        (draw.len() == w.node.len()).then_some(&draw[..]),
    ))
}

/// Restore remembered support values (from [`remembered_support`], on the same state):
/// the memory of every node is its present support input (or its contact key), which is
/// what it was after the support computation that produced the values. Every fluidized node
/// holding rest particles is revisited (a superset of the list the run had: a revisit that
/// finds its input unchanged and no redraw due gives the kept value).
pub fn restore_support(
    w: &mut World,
    bulk: Vec<u8>,
    draw: Option<Vec<u64>>,
) -> Result<(), GmlgError> {
    let g = w.geo();
    let n = w.node.len();
    if bulk.len() != n || bulk.iter().any(|&b| b > B_LOOSE || b == 3) {
        return Err(GmlgError::state(
            "saved support values are corrupt (wrong size or values)",
        ));
    }
    let mut last = vec![NO_INPUT; n];
    let mut revisit = Vec::new();
    for i in 0..g.w {
        for j in 0..g.h {
            let k = i * g.h + j;
            let input = support_input(g, &w.node, &w.hb, &bulk[..], i, j);
            if input.is_none() != (bulk[k] == B_NONE) {
                return Err(GmlgError::state(format!(
                    "saved support values do not match the state at node ({i}, {j})"
                )));
            }
            if let Some(idx) = input {
                last[k] = if draw.is_some() {
                    contact_key(idx)
                } else {
                    idx as u16
                };
                if idx & 1 == 1 {
                    revisit.push(k);
                }
            }
        }
    }
    let sp = &mut w.support;
    sp.loose = bulk.iter().filter(|&&b| b == B_LOOSE).count() as u64;
    sp.bulk = bulk;
    if draw.as_ref().is_some_and(|d| d.len() != n) {
        return Err(GmlgError::state("saved support draws have the wrong size"));
    }
    sp.memory = SupportMemory {
        last,
        revisit,
        draw: draw.unwrap_or_default(),
    };
    sp.computed_for = Some(w.update);
    sp.all_dirty = false;
    sp.dirty.clear();
    Ok(())
}
