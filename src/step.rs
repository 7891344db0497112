//! One update of the lattice (MODEL.md §3): support sweep, friction/collision, gravity,
//! propagation with bond rules, sinks. Node and bond stages run in parallel over column
//! tiles, each tile with its own random stream, so the result does not depend on threads.

use crate::rng::{Stream, stream};
use crate::rules::Rules;
use crate::ruleset::lattice::*;
use crate::ruleset::tables::DET;
use crate::world::{GEOM, SINK, SOLID, TILE_COLS, World};
use rayon::prelude::*;
use std::sync::atomic::{AtomicU8, Ordering::Relaxed};
use std::time::Instant;

#[cfg(target_arch = "x86_64")]
#[path = "step_simd.rs"]
mod simd;

/// Wall-clock time spent per stage (seconds) and the table work of each, accumulated over
/// updates.
#[derive(Clone, Copy, Debug, Default, serde::Serialize)]
pub struct Profile {
    pub updates: u64,
    pub support: f64,
    pub node: f64,
    pub bond: f64,
    pub sinks: f64,
    pub counts: StageCounts,
    /// Bond lookups (of `counts.bond`) done by the AVX-512 pass of full updates.
    pub vector_bonds: u64,
    /// Nodes whose node stage the AVX-512 pass did whole (all lookups certain).
    pub vector_nodes: u64,
}

/// Table lookups per stage, each as [lookups, lookups that drew a random number]. Gravity
/// runs in the node pass (its time is part of `Profile::node`); these counts split that pass.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize)]
pub struct StageCounts {
    /// Friction and collision.
    pub node: [u64; 2],
    pub gravity: [u64; 2],
    /// Persistence draws of fluidized nodes.
    pub persist: u64,
    /// Bond rules (propagation), walls included.
    pub bond: [u64; 2],
}

impl StageCounts {
    fn add(self, o: StageCounts) -> StageCounts {
        let a = |x: [u64; 2], y: [u64; 2]| [x[0] + y[0], x[1] + y[1]];
        StageCounts {
            node: a(self.node, o.node),
            gravity: a(self.gravity, o.gravity),
            persist: self.persist + o.persist,
            bond: a(self.bond, o.bond),
        }
    }
}

#[derive(Clone, Copy)]
struct Geo {
    w: usize,
    h: usize,
    periodic: bool,
}

impl Geo {
    #[inline(always)]
    fn nb(&self, i: usize, j: usize, d: usize) -> Option<(usize, usize)> {
        let odd = (i & 1) as isize;
        let (di, dj): (isize, isize) = match d {
            0 => (0, 1),
            1 => (1, odd),
            2 => (1, odd - 1),
            3 => (0, -1),
            4 => (-1, odd - 1),
            _ => (-1, odd),
        };
        let (mut ni, mut nj) = (i as isize + di, j as isize + dj);
        let (w, h) = (self.w as isize, self.h as isize);
        if ni < 0 || nj < 0 || ni >= w || nj >= h {
            if !self.periodic {
                return None;
            }
            // A neighbour is at most one step away: wrap without a division.
            ni += if ni < 0 {
                w
            } else if ni >= w {
                -w
            } else {
                0
            };
            nj += if nj < 0 {
                h
            } else if nj >= h {
                -h
            } else {
                0
            };
        }
        Some((ni as usize, nj as usize))
    }
    /// Lower neighbour for support and context: `Err(true)` off-lattice (counts as solid),
    /// `Err(false)` across the periodic seam below row 0 (counts as nothing).
    #[inline(always)]
    fn below(&self, i: usize, j: usize, d: usize) -> Result<usize, bool> {
        let odd = i & 1;
        let nj = j as isize - 1 + if d == 3 { 0 } else { odd as isize };
        if nj < 0 {
            return Err(!self.periodic);
        }
        let ni = match d {
            3 => i as isize,
            2 => i as isize + 1,
            _ => i as isize - 1,
        };
        let w = self.w as isize;
        let ni = if ni >= 0 && ni < w {
            ni
        } else if self.periodic {
            if ni < 0 { ni + w } else { ni - w }
        } else {
            return Err(true);
        };
        Ok(ni as usize * self.h + nj as usize)
    }
}

/// Value of the bulk array: not bulk and holding no rest particle.
pub const B_NONE: u8 = 0;
/// Holds rest particles but is not bulk (loose).
pub const B_LOOSE: u8 = 4;
/// Mask of the bulk kinds (1 bulk, 2 perched).
pub const B_BULK: u8 = 3;

/// Support class of a lower neighbour from (solid, fluid flag, bulk kind): index
/// `solid | fluid << 1 | kind << 2` (see `lattice::CLASS_NAMES`).
const CLASS_LUT: [u8; 16] = {
    let mut t = [0u8; 16];
    let mut x = 0;
    while x < 16 {
        let (solid, f, kind) = (x & 1, ((x >> 1) & 1) as u8, x >> 2);
        t[x] = if solid != 0 {
            1
        } else {
            match kind {
                0 => 0,
                1 => 2 + f,
                _ => 4 + f,
            }
        };
        x += 1;
    }
    t
};

/// Support class of the node at index `q` (on the lattice): `CLASS_LUT` of its solid bit,
/// fluid flag and bulk kind.
#[inline(always)]
fn class_at<B: BulkView + ?Sized>(node: &[u8], hb: &[u8], bulk: &B, q: usize) -> u8 {
    CLASS_LUT[((hb[q] >> 6) & 1 | (node[q] >> 7) << 1 | (bulk.at(q) & B_BULK) << 2) as usize]
}

/// Support table index of the inner node (i, j) (index `k`): its three lower neighbours
/// lie at fixed offsets.
#[inline(always)]
fn inner_support_index<B: BulkView + ?Sized>(
    g: Geo,
    node: &[u8],
    hb: &[u8],
    bulk: &B,
    i: usize,
    k: usize,
) -> usize {
    let o = i & 1;
    support_index(
        node[k] & FLUID != 0,
        class_at(node, hb, bulk, k + g.h - 1 + o),
        class_at(node, hb, bulk, k - 1),
        class_at(node, hb, bulk, k - g.h - 1 + o),
    )
}

/// Read access to bulk values: a plain slice, or shared cells in the parallel sweep.
trait BulkView {
    fn at(&self, k: usize) -> u8;
}
impl BulkView for [u8] {
    #[inline(always)]
    fn at(&self, k: usize) -> u8 {
        self[k]
    }
}
impl BulkView for [AtomicU8] {
    #[inline(always)]
    fn at(&self, k: usize) -> u8 {
        self[k].load(Relaxed)
    }
}

/// Support table index of node (i, j) from its own state and its lower neighbours' values,
/// or `None` when it is geometry or holds no rest particle (then it is `B_NONE`).
#[inline(always)]
fn support_input<B: BulkView + ?Sized>(
    g: Geo,
    node: &[u8],
    hb: &[u8],
    bulk: &B,
    i: usize,
    j: usize,
) -> Option<usize> {
    let k = i * g.h + j;
    let n = node[k];
    let h = hb[k];
    if h & GEOM != 0 || (n & CENTRE == 0 && h & 0x3f == 0) {
        return None;
    }
    if i >= 1 && i + 1 < g.w && j >= 1 {
        return Some(inner_support_index(g, node, hb, bulk, i, k));
    }
    let class = |d: usize| -> u8 {
        match g.below(i, j, d) {
            Err(true) => 1,
            Err(false) => 0,
            Ok(q) => class_at(node, hb, bulk, q),
        }
    };
    Some(support_index(n & FLUID != 0, class(2), class(3), class(4)))
}

/// Support value of node (i, j) from its own state and its lower neighbours' values. A
/// random outcome is drawn from `rng`, or, for a random table without memory
/// (`MEMORY_REDRAW`, `redraw` = (seed, update)), with the node's number for this update
/// (`memory_draw`), as `support_mem` draws it.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn support_of<B: BulkView + ?Sized>(
    g: Geo,
    node: &[u8],
    hb: &[u8],
    bulk: &B,
    rules: &Rules,
    rng: &mut Stream,
    redraw: Option<(u64, u64)>,
    i: usize,
    j: usize,
) -> u8 {
    let Some(idx) = support_input(g, node, hb, bulk, i, j) else {
        return B_NONE;
    };
    let v = match redraw {
        Some((seed, update)) if !Rules::is_det(&rules.support, idx) => {
            rules.pick_with(&rules.support, idx, memory_draw(seed, update, i * g.h + j))
        }
        _ => rules.pick(&rules.support, idx, rng),
    };
    match v as u8 {
        0 => B_LOOSE,
        b => b,
    }
}

/// `SupportMemory::last` of a node that held no rest particle at its last evaluation.
const NO_INPUT: u16 = u16::MAX;

/// What a support rule set with `memory` keeps between updates (allocated only then): per
/// node the support input of its last evaluation, whose outcome is the node's bulk value;
/// and the fluidized nodes with a random outcome (mode `memory`: redrawn in every update,
/// so the incremental sweep visits them even when nothing changed).
/// In mode `memory contacts`, `last` holds the contact key (`contact_key`) and `draw` the
/// node's random number.
#[derive(Clone, Debug, Default)]
pub struct SupportMemory {
    last: Vec<u16>,
    revisit: Vec<usize>,
    draw: Vec<u64>,
}

impl SupportMemory {
    fn new(n: usize, mode: u8) -> SupportMemory {
        SupportMemory {
            last: vec![NO_INPUT; n],
            revisit: Vec::new(),
            draw: if mode == crate::ruleset::tables::MEMORY_CONTACTS {
                vec![0; n]
            } else {
                Vec::new()
            },
        }
    }
}

/// The contacts of a support input: the lower neighbours' classes with the fluidized ones
/// counted as their calm kind (fbulk as bulk, fperched as perched), without the own flag.
#[inline(always)]
fn contact_key(idx: usize) -> u16 {
    let calm = |c: usize| match c {
        3 => 2,
        5 => 4,
        c => c,
    };
    (calm((idx >> 1) & 7) << 1 | calm((idx >> 4) & 7) << 4 | calm((idx >> 7) & 7) << 7) as u16
}

/// One support evaluation with memory: the rules, the mode, and the counter-based draw's key.
struct MemCtx<'a> {
    rules: &'a Rules,
    mode: u8,
    seed: u64,
    update: u64,
    last: &'a mut [u16],
    revisit: &'a mut Vec<usize>,
    draw: &'a mut [u64],
}

/// The random number of node `k`'s support draw in update `update`: a hash of (seed,
/// update, node), so the order in which nodes are visited does not matter.
#[inline(always)]
fn memory_draw(seed: u64, update: u64, k: usize) -> u64 {
    use crate::rng::splitmix;
    splitmix(seed ^ splitmix(update ^ splitmix(k as u64 ^ 0x5355_5050_4f52_5400)))
}

/// Support value of node (i, j) with memory: a certain outcome as always; a random one is
/// drawn when the node's support input differs from its last evaluation's (it newly holds
/// rest particles, its own flag or a lower neighbour's class changed) or, in mode `memory`,
/// while the node is fluidized; otherwise the node keeps its value (`bulk` at `k`, not yet
/// overwritten in this sweep).
#[inline(always)]
fn support_mem<B: BulkView + ?Sized>(
    g: Geo,
    node: &[u8],
    hb: &[u8],
    bulk: &B,
    m: &mut MemCtx,
    i: usize,
    j: usize,
) -> u8 {
    use crate::ruleset::tables::{MEMORY_CONTACTS, MEMORY_FLUID, MEMORY_REDRAW};
    let k = i * g.h + j;
    let Some(idx) = support_input(g, node, hb, bulk, i, j) else {
        m.last[k] = NO_INPUT;
        return B_NONE;
    };
    if m.mode == MEMORY_CONTACTS {
        let key = contact_key(idx);
        if m.last[k] != key {
            m.last[k] = key;
            m.draw[k] = memory_draw(m.seed, m.update, k);
        }
        let v = m.rules.pick_with(&m.rules.support, idx, m.draw[k]) as u8;
        return if v == 0 { B_LOOSE } else { v };
    }
    let e = m.rules.support.entries[idx];
    let v = if e & DET != 0 {
        (e & !DET) as u8
    } else {
        let redraw = m.mode == MEMORY_REDRAW || (idx & 1 == 1 && m.mode == MEMORY_FLUID);
        if redraw {
            m.revisit.push(k);
        }
        if m.last[k] == idx as u16 && !redraw {
            return bulk.at(k);
        }
        m.rules
            .pick_with(&m.rules.support, idx, memory_draw(m.seed, m.update, k)) as u8
    };
    m.last[k] = idx as u16;
    if v == 0 { B_LOOSE } else { v }
}

/// The full support sweep with memory, row by row (the draws are counter-based: the order
/// does not matter). Rebuilds the revisit list. Returns the number of loose nodes.
#[allow(clippy::too_many_arguments)]
fn support_sweep_mem(
    g: Geo,
    node: &[u8],
    hb: &[u8],
    bulk: &mut [u8],
    mem: &mut SupportMemory,
    rules: &Rules,
    seed: u64,
    update: u64,
) -> u64 {
    mem.revisit.clear();
    let mut m = MemCtx {
        rules,
        mode: rules.support_engine_mode(),
        seed,
        update,
        last: &mut mem.last,
        revisit: &mut mem.revisit,
        draw: &mut mem.draw,
    };
    let mut loose = 0;
    for j in 0..g.h {
        for parity in 0..2 {
            let mut i = parity;
            while i < g.w {
                let b = support_mem(g, node, hb, &*bulk, &mut m, i, j);
                bulk[i * g.h + j] = b;
                loose += (b == B_LOOSE) as u64;
                i += 2;
            }
        }
    }
    loose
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
    let k = i * g.h + j;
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
    rng: &mut Stream,
    redraw: Option<(u64, u64)>,
) -> u64 {
    let mut loose = 0;
    for j in 0..g.h {
        for parity in 0..2 {
            let mut i = parity;
            while i < g.w {
                let b = support_of(g, node, hb, bulk, rules, rng, redraw, i, j);
                bulk[i * g.h + j] = b;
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
    let by_node = rules.support_deterministic()
        || rules.support_engine_mode() == crate::ruleset::tables::MEMORY_REDRAW;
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
    rng: &mut Stream,
    dense: bool,
    redraw: Option<(u64, u64)>,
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
            support_of(g, node, hb, cells, rules, rng, redraw, i, j)
        };
        cells[i * g.h + j].store(b, Relaxed);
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
    redraw: Option<(u64, u64)>,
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
        let level = |rng: &mut Stream, l: usize, lo: usize, hi: usize| {
            sweep_level(g, node, hb, cells, rules, rng, dense, redraw, l, lo, hi)
        };
        let trapezoid = |s: usize| {
            let mut rng = stream(0, 0, 0, 0);
            let (a, b) = (bounds[s], bounds[s + 1]);
            let left = g.periodic || s > 0;
            let right = g.periodic || s + 1 < strips;
            (0..band)
                .map(|t| {
                    let lo = a + if left { t } else { 0 };
                    let hi = b - if right { t } else { 0 };
                    level(&mut rng, l0 + t, lo, hi)
                })
                .sum::<u64>()
        };
        let triangle = |&c: &usize| {
            let mut rng = stream(0, 0, 0, 0);
            (1..band)
                .map(|t| level(&mut rng, l0 + t, c - t, c + t))
                .sum::<u64>()
        };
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

/// The full support sweep: by strips when `sweep_strips` allows (in parallel on several
/// threads), else row by row with the stream of update `update`; with `simd` (the vector
/// sweep's scratch) by the AVX-512 sweep where the CPU has it.
#[allow(clippy::too_many_arguments)]
fn support_full(
    g: Geo,
    node: &[u8],
    hb: &[u8],
    bulk: &mut [u8],
    rules: &Rules,
    seed: u64,
    update: u64,
    dense: bool,
    simd: Option<&mut Vec<u8>>,
) -> u64 {
    // A random table without memory draws by node (`MEMORY_REDRAW`): every sweep below
    // gives the same values then, whatever its order.
    let redraw = (rules.support_engine_mode() == crate::ruleset::tables::MEMORY_REDRAW)
        .then_some((seed, update));
    #[cfg(target_arch = "x86_64")]
    if let Some(rows) = simd
        && simd::available()
        && (rules.support_deterministic() || redraw.is_some())
    {
        // SAFETY: the CPU has AVX-512 F, BW and VBMI.
        return unsafe { simd::support_sweep(g, node, hb, bulk, rules, rows, redraw) };
    }
    let _ = simd;
    let strips = sweep_strips(g, rules);
    if strips >= 1 {
        // A band's strips are a few thousand nodes on a small lattice: not worth a wake-up.
        let parallel =
            rayon::current_num_threads() > 1 && strips >= 2 && g.w * g.h >= 4 * PARALLEL_MIN_NODES;
        support_sweep_strips(g, node, hb, bulk, rules, strips, parallel, dense, redraw)
    } else {
        let mut srng = stream(seed, update, 0, 0);
        support_sweep(g, node, hb, bulk, rules, &mut srng, redraw)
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
    sc: &mut SupportScratch,
    loose: &mut u64,
    newly_loose: &mut Vec<usize>,
    memory: Option<(u64, u64)>,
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
    let mut enqueue = |sc: &mut SupportScratch, k: usize| {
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
        for k in std::mem::take(&mut sc.memory.revisit) {
            enqueue(sc, k);
        }
    }
    let mut mem = memory.map(|(seed, update)| MemCtx {
        rules,
        mode: rules.support_engine_mode(),
        seed,
        update,
        last: &mut sc.memory.last,
        revisit: &mut sc.memory.revisit,
        draw: &mut sc.memory.draw,
    });
    let mut dummy = crate::rng::stream(0, 0, 0, 0);
    let mut l = lo;
    while l < levels {
        let mut bucket = std::mem::take(&mut sc.buckets[l]);
        for &k in &bucket {
            let (i, j) = (k / g.h, k % g.h);
            let old = bulk[k];
            let b = match mem.as_mut() {
                Some(m) => support_mem(g, node, hb, &*bulk, m, i, j),
                None => support_of(g, node, hb, bulk, rules, &mut dummy, None, i, j),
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

#[derive(Clone, Debug, Default)]
pub struct SupportScratch {
    buckets: Vec<Vec<usize>>,
    stamp: Vec<u32>,
    seed_mark: Vec<u32>,
    epoch: u32,
    memory: SupportMemory,
}

/// Context bits of node (i, j) from the lower neighbours (see `lattice::CTX_NAMES`).
#[inline(always)]
fn context(g: Geo, node: &[u8], hb: &[u8], bulk: &[u8], i: usize, j: usize) -> u8 {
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
fn node_tile(
    g: Geo,
    rules: &Rules,
    node: &[u8],
    hb: &[u8],
    bulk: &[u8],
    c0: usize,
    out_n: &mut [u8],
    out_h: &mut [u8],
    rng: &mut Stream,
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
        // The AVX-512 pass: every node whose lookups are all certain, 16 at a time; then, in
        // the canonical order, the nodes left pending (`simd::node_column`).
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
        tile_segments(c0, ncols, g.h, None, |i, ja, jb, _| {
            let ci = i - c0;
            const { assert!(64 % TRAVERSE == 0) };
            let mut b = (bits[ci * words + ja / 64] >> (ja % 64)) & ((1u64 << (jb - ja)) - 1);
            while b != 0 {
                let j = ja + b.trailing_zeros() as usize;
                b &= b - 1;
                let l = ci * g.h + j;
                match pend[l] {
                    simd::PENDING_ALL => node_one(
                        g, rules, node, hb, bulk, c0, out_n, out_h, rng, counts, true, i, j,
                    ),
                    idx => {
                        // Collision was certain; gravity draws.
                        let out = rules.pick_counted(
                            &rules.gravity,
                            idx as usize,
                            rng,
                            &mut counts.gravity,
                        );
                        let fl = if out & OUT_FLUIDIZE != 0 { FLUID } else { 0 };
                        out_n[l] = (out & 0x7f) as u8 | fl;
                        out_h[l] = ((out >> 8) & 0x3f) as u8;
                    }
                }
            }
        });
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
                    rng,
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
fn node_one(
    g: Geo,
    rules: &Rules,
    node: &[u8],
    hb: &[u8],
    bulk: &[u8],
    c0: usize,
    out_n: &mut [u8],
    out_h: &mut [u8],
    rng: &mut Stream,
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
                fl = (rng.next_u64() >> 32) < rules.persist_thr;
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
                let out = rules.pick_counted(&rules.collision, input, rng, &mut counts.node);
                let g;
                (s, h, g) = gravity_pick(
                    rules,
                    ctx,
                    (out & 0x7f) as u8,
                    (out >> 8) as u8,
                    rng,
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
                            rng,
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
                                    rng,
                                    &mut counts.node,
                                );
                            }
                        }
                    } else {
                        out = rules.pick_counted(&rules.collision, input, rng, &mut counts.node);
                    }
                    s = (out & 0x7f) as u8;
                    h = ((out >> 8) & 0x3f) as u8;
                }
                if !is_bulk && (s != 0 || h != 0) {
                    let g;
                    (s, h, g) = gravity_pick(rules, ctx, s, h, rng, counts);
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
    rng: &mut Stream,
    counts: &mut StageCounts,
) -> (u8, u8, bool) {
    let input = (h & 0x3f) as usize * 128 + s as usize;
    let out = rules.pick_counted(
        &rules.gravity,
        rules.gravity.ctx_base[ctx] as usize + input,
        rng,
        &mut counts.gravity,
    );
    (
        (out & 0x7f) as u8,
        ((out >> 8) & 0x3f) as u8,
        out & OUT_FLUIDIZE != 0,
    )
}

struct TileOut<'a> {
    /// Bond lookups and random draws of this tile.
    counts: [u64; 2],
    /// Of the lookups, those done by the AVX-512 pass.
    vector: u64,
    n: &'a mut [u8],
    h: &'a mut [u8],
    spill: &'a mut [[u8; 2]],
    c0: usize,
    ncols: usize,
    hgt: usize,
    width: usize,
}

impl TileOut<'_> {
    #[inline(always)]
    fn put(&mut self, i: usize, j: usize, nbits: u8, hbits: u8) {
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

/// What the bond stage reads: the state after the node stage (`mid_*`), the bulk values,
/// whether empty bonds may be skipped (`Rules::skip_empty_bonds`), and the active-region mask.
#[derive(Clone, Copy)]
struct BondIn<'a> {
    g: Geo,
    rules: &'a Rules,
    mid_n: &'a [u8],
    mid_h: &'a [u8],
    bulk: &'a [u8],
    skip_empty: bool,
    mask: Option<&'a BlockMask>,
    /// A dense lattice (see `World::dense`): empty bonds are looked up, not skipped.
    dense: bool,
    /// The AVX-512 pass's tables, when it runs (full updates on a CPU that has it).
    #[cfg(target_arch = "x86_64")]
    simd: Option<&'a simd::BondTables>,
}

#[inline(never)]
fn bond_tile(b: &BondIn, o: &mut TileOut, rng: &mut Stream) {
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
        // the bonds that draw and the nodes of the general path in the canonical order.
        let mut flags = vec![0u8; ncols * g.h];
        for i in c0..c0 + ncols {
            let col = ColPlan::new(g, c0, ncols, i);
            let fl = &mut flags[(i - c0) * g.h..][..g.h];
            if col.jlo >= col.jhi {
                fl.fill(simd::GENERAL);
                continue;
            }
            fl[..col.jlo].fill(simd::GENERAL);
            fl[col.jhi..].fill(simd::GENERAL);
            // SAFETY: `b.simd` is only set when the CPU has AVX-512 F, BW and VBMI.
            unsafe { simd::bond_column(b, t, o, i, &col, base, fl) };
        }
        for (i, ja, jb) in segs {
            let col = ColPlan::new(g, c0, ncols, i);
            let fl = &flags[(i - c0) * g.h..][..g.h];
            for (j, &f) in fl.iter().enumerate().take(jb).skip(ja) {
                match f {
                    0 => {}
                    simd::GENERAL => bond_row(b, o, rng, &col, base, i, j),
                    f => bond_fast_drawn(b, o, rng, &col, base, i * g.h + j, f),
                }
            }
        }
        return;
    }
    for (i, ja, jb) in segs {
        let col = ColPlan::new(g, c0, ncols, i);
        for j in ja..jb {
            bond_row(b, o, rng, &col, base, i, j);
        }
    }
}

/// How the bond stage treats a column of a tile: rows jlo..jhi of a fast column take the
/// fast path (all six neighbours on the lattice without wrapping, bonds 0..2 ending inside
/// the tile), the others the general one; both draw the same random numbers in the same order.
struct ColPlan {
    jlo: usize,
    jhi: usize,
    /// Index offsets of the neighbours in directions 0..2.
    off: [usize; 3],
    left_edge: bool,
    odd: usize,
}

impl ColPlan {
    #[inline(always)]
    fn new(g: Geo, c0: usize, ncols: usize, i: usize) -> ColPlan {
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

/// The bonds of node (i, j) in directions 0..2 (and its walls), by the fast or the general
/// path.
#[inline(always)]
fn bond_row(
    b: &BondIn,
    o: &mut TileOut,
    rng: &mut Stream,
    col: &ColPlan,
    base: usize,
    i: usize,
    j: usize,
) {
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
            bond_fast(b, o, rng, x, base, col.off, 7);
            return;
        }
    }
    bond_general(b, o, rng, i, j);
}

/// The bonds of the fast-path node at `x` whose entries draw (bit d of `f`: bond d), in
/// direction order; its certain bonds were applied by the AVX-512 pass.
#[cfg(target_arch = "x86_64")]
#[inline(never)]
fn bond_fast_drawn(
    b: &BondIn,
    o: &mut TileOut,
    rng: &mut Stream,
    col: &ColPlan,
    base: usize,
    x: usize,
    f: u8,
) {
    bond_fast(b, o, rng, x, base, col.off, f);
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
static BOND_APPLY: [[[u8; 4]; 64]; 3] = bond_apply_table();

/// The bonds of an inner, non-solid node X (index `x`) in the directions d of `which` (bit
/// d; 7: all three, 0..2), whose neighbours lie at `x + off[d]` in the same tile.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn bond_fast(
    b: &BondIn,
    o: &mut TileOut,
    rng: &mut Stream,
    x: usize,
    base: usize,
    off: [usize; 3],
    which: u8,
) {
    let BondIn {
        mid_n, mid_h, bulk, ..
    } = *b;
    let (nx, hx) = (mid_n[x], mid_h[x]);
    // Movers, and rest particles on half-bonds without a mover.
    let (mx, rx) = (nx & MOVERS, hx & !nx & MOVERS);
    let bx = 12 * (bulk[x] & B_BULK != 0) as usize;
    let lx = x - base;
    if which & 1 != 0 {
        bond_fast_d::<0>(b, o, rng, x + off[0], base, lx, mx, rx, bx);
    }
    if which & 2 != 0 {
        bond_fast_d::<1>(b, o, rng, x + off[1], base, lx, mx, rx, bx);
    }
    if which & 4 != 0 {
        bond_fast_d::<2>(b, o, rng, x + off[2], base, lx, mx, rx, bx);
    }
}

/// One bond of `bond_fast`: X (output index `lx`, movers `mx`, lone rests `rx`, bulk term
/// `bx` of the bond index) and its neighbour at `y` in direction `D`.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn bond_fast_d<const D: usize>(
    b: &BondIn,
    o: &mut TileOut,
    rng: &mut Stream,
    y: usize,
    base: usize,
    lx: usize,
    mx: u8,
    rx: u8,
    bx: usize,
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
    let code = if two_sided {
        let ys = (((ny >> od) & 1) | (((hy & !ny) >> od) & 1) << 1) as usize;
        // Skipping an empty bond is a jump on the data: worth it where most bonds are empty
        // (a pile's air), not in a dense gas, where the certain empty entry is read instead.
        if xs | ys == 0 && skip_empty && !b.dense {
            return;
        }
        let by = 24 * (bulk[y] & B_BULK != 0) as usize;
        rules.pick_counted(&rules.bond, xs + 3 * ys + bx + by, rng, &mut o.counts)
    } else {
        if xs == 0 && skip_empty {
            return;
        }
        rules.pick_counted(
            &rules.bond,
            xs + 3 * SIDE_W as usize + bx,
            rng,
            &mut o.counts,
        )
    };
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
fn bond_general(b: &BondIn, o: &mut TileOut, rng: &mut Stream, i: usize, j: usize) {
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
    let wall = |o: &mut TileOut, rng: &mut Stream, i: usize, j: usize, d: usize| {
        let k = i * g.h + j;
        let zs = side(mid_n[k], mid_h[k], d);
        if zs == SIDE_EMPTY && skip_empty {
            return;
        }
        let code = rules.pick_counted(
            t,
            bond_index(zs, SIDE_W, bulk[k] & B_BULK != 0, false),
            rng,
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
                    wall(o, rng, i, j, d);
                }
            }
            Some((ni, nj)) => {
                let y = ni * g.h + nj;
                let yg = mid_h[y] & GEOM;
                if xg & SOLID != 0 {
                    if yg & SOLID == 0 {
                        wall(o, rng, ni, nj, opp(d));
                    }
                } else if yg & SOLID != 0 {
                    wall(o, rng, i, j, d);
                } else {
                    let xs = side(mid_n[x], mid_h[x], d);
                    let ys = side(mid_n[y], mid_h[y], opp(d));
                    if xs == SIDE_EMPTY && ys == SIDE_EMPTY && skip_empty {
                        continue;
                    }
                    let code = rules.pick_counted(
                        t,
                        bond_index(xs, ys, bulk[x] & B_BULK != 0, bulk[y] & B_BULK != 0),
                        rng,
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
                wall(o, rng, i, j, d);
            }
        }
    }
}

/// Block states of a `BlockMask`.
const OFF: u8 = 0;
const RING: u8 = 1;
const ON: u8 = 2;

/// Visit the nodes of a tile in the canonical order, as column segments with their mask
/// state: traversal blocks of `TRAVERSE`² nodes (block columns, then block rows), in each
/// column by column, and each column cut at the mask's block rows. The node and bond stages
/// sweep nodes in this order, with or without a mask, so skipping static segments leaves
/// every random stream unchanged (static nodes draw no random numbers).
#[inline]
fn tile_segments(
    c0: usize,
    ncols: usize,
    h: usize,
    mask: Option<&BlockMask>,
    mut f: impl FnMut(usize, usize, usize, u8),
) {
    const { assert!(TRAVERSE.is_multiple_of(BLOCK)) };
    let mut i0 = c0;
    while i0 < c0 + ncols {
        let i1 = (i0 + TRAVERSE).min(c0 + ncols);
        let mut j0 = 0;
        while j0 < h {
            let j1 = (j0 + TRAVERSE).min(h);
            match mask {
                None => {
                    for i in i0..i1 {
                        f(i, j0, j1, ON)
                    }
                }
                Some(m) => {
                    if m.any_in(i0, i1, j0, j1) {
                        for i in i0..i1 {
                            let mut ja = j0;
                            while ja < j1 {
                                let jb = (ja + BLOCK).min(j1);
                                let st = m.state(i, ja);
                                if st != OFF {
                                    f(i, ja, jb, st);
                                }
                                ja = jb;
                            }
                        }
                    }
                }
            }
            j0 = j1;
        }
        i0 = i1;
    }
}

/// Side of the square blocks in which the node and bond stages visit nodes (fixes the order
/// of the random draws).
const TRAVERSE: usize = 8;

/// Below this many nodes to update, an update runs its tiles on the calling thread.
const PARALLEL_MIN_NODES: usize = 16384;

/// Block size of the active-region bookkeeping (columns × rows).
pub const BLOCK: usize = 4;

/// Which blocks an update processes: those holding movers, fluidized nodes or loose rest
/// particles, and their neighbours.
pub(crate) struct BlockMask {
    state: Vec<u8>,
    nby: usize,
}

impl BlockMask {
    #[inline(always)]
    fn state(&self, i: usize, j: usize) -> u8 {
        self.state[(i / BLOCK) * self.nby + j / BLOCK]
    }
    /// (any ON block, any block not OFF) among the blocks of columns c0..c0 + ncols.
    fn tile_work(&self, c0: usize, ncols: usize) -> (bool, bool) {
        let (b0, b1) = (c0 / BLOCK, (c0 + ncols).div_ceil(BLOCK));
        let s = &self.state
            [(b0 * self.nby).min(self.state.len())..(b1 * self.nby).min(self.state.len())];
        (s.contains(&ON), s.iter().any(|&x| x != OFF))
    }
    /// Whether any block meeting columns i0..i1 and rows j0..j1 is not OFF.
    #[inline]
    fn any_in(&self, i0: usize, i1: usize, j0: usize, j1: usize) -> bool {
        (i0 / BLOCK..(i1 - 1) / BLOCK + 1).any(|bi| {
            self.state[bi * self.nby + j0 / BLOCK..bi * self.nby + (j1 - 1) / BLOCK + 1]
                .iter()
                .any(|&s| s != OFF)
        })
    }
    #[inline(always)]
    fn on(&self, i: usize, j: usize) -> bool {
        self.state(i, j) == ON
    }
}

/// Does a node need updating (movers, a fluidized flag, or loose rest particles)?
#[inline(always)]
fn lively(node: u8, bulk: u8) -> bool {
    node & !CENTRE != 0 || bulk == B_LOOSE
}

/// Recompute the activity of every block by a full scan.
fn scan_activity(w: &mut World) {
    let (nbx, nby) = (w.width.div_ceil(BLOCK), w.height.div_ceil(BLOCK));
    let mut act = vec![false; nbx * nby];
    let bulk = &w.scratch.bulk;
    for i in 0..w.width {
        for j in 0..w.height {
            let k = i * w.height + j;
            if lively(w.node[k], bulk[k]) {
                act[(i / BLOCK) * nby + j / BLOCK] = true;
            }
        }
    }
    w.block_act = act;
}

/// Blocks to process: active ones and their neighbours (ON) and, around them, the static
/// ring (RING) whose bytes the bond stage reads.
fn block_mask(w: &World) -> (BlockMask, Vec<usize>) {
    let (nbx, nby) = (w.width.div_ceil(BLOCK), w.height.div_ceil(BLOCK));
    let mut state = vec![OFF; nbx * nby];
    let mut on = Vec::new();
    for (q, _) in w.block_act.iter().enumerate().filter(|(_, a)| **a) {
        let (bi, bj) = ((q / nby) as isize, (q % nby) as isize);
        for di in -2..=2isize {
            for dj in -2..=2isize {
                let (mut x, mut y) = (bi + di, bj + dj);
                if w.periodic {
                    x = x.rem_euclid(nbx as isize);
                    y = y.rem_euclid(nby as isize);
                } else if x < 0 || y < 0 || x >= nbx as isize || y >= nby as isize {
                    continue;
                }
                let q = x as usize * nby + y as usize;
                let to = if di.abs() <= 1 && dj.abs() <= 1 {
                    ON
                } else {
                    RING
                };
                if to == ON && state[q] != ON {
                    on.push(q);
                }
                state[q] = state[q].max(to);
            }
        }
    }
    on.sort_unstable();
    (BlockMask { state, nby }, on)
}

/// Bring the bulk values up to date with the state (for update `w.update`): a full sweep, or
/// the incremental one when active-region updating is on and the support table is
/// deterministic. Returns the number of loose nodes.
pub fn ensure_support(w: &mut World, rules: &Rules, seed: u64) -> u64 {
    let g = Geo {
        w: w.width,
        h: w.height,
        periodic: w.periodic,
    };
    let n = w.node.len();
    // A random table without memory runs on the memory path too (`MEMORY_REDRAW`): its
    // outcomes are drawn by node, so the incremental sweep gives the full sweep's values.
    let memory = rules.support_engine_mode() != crate::ruleset::tables::MEMORY_OFF;
    let sc = &mut w.scratch;
    if sc.bulk.len() != n {
        sc.bulk = vec![0; n];
        sc.support.memory = SupportMemory::default();
        w.all_dirty = true;
    }
    if memory && sc.support.memory.last.len() != n {
        sc.support.memory = SupportMemory::new(n, rules.support_engine_mode());
    }
    let fresh = w.support_for == Some(w.update) && !w.all_dirty && w.dirty.is_empty();
    if fresh {
        return w.loose;
    }
    let t0 = Instant::now();
    if w.active_region
        && (memory || rules.support_deterministic())
        && !w.all_dirty
        && w.support_for.is_some()
    {
        let dirty = std::mem::take(&mut w.dirty);
        support_incremental(
            g,
            &w.node,
            &w.hb,
            &mut sc.bulk,
            rules,
            &dirty,
            &mut sc.support,
            &mut w.loose,
            &mut w.newly_loose,
            memory.then_some((seed, w.update)),
        );
        w.dirty = dirty;
        w.dirty.clear();
    } else if memory
        && (w.active_region || rules.support_engine_mode() != crate::ruleset::tables::MEMORY_REDRAW)
    {
        // (With active-region updating, the memory path's sweep also lists the nodes with
        // a random outcome, which the next update's incremental sweep revisits.)
        w.loose = support_sweep_mem(
            g,
            &w.node,
            &w.hb,
            &mut sc.bulk,
            &mut sc.support.memory,
            rules,
            seed,
            w.update,
        );
        w.dirty.clear();
        w.all_dirty = false;
        w.act_valid = false;
    } else {
        w.loose = support_full(
            g,
            &w.node,
            &w.hb,
            &mut sc.bulk,
            rules,
            seed,
            w.update,
            w.dense,
            w.simd.then_some(&mut sc.support_rows),
        );
        w.dirty.clear();
        w.all_dirty = false;
        w.act_valid = false;
    }
    w.support_for = Some(w.update);
    w.profile.support += t0.elapsed().as_secs_f64();
    w.loose
}

/// Activity after an update.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct StepStats {
    /// Nodes that hold rest particles but are not bulk, after the update.
    pub loose: u64,
    /// Particles removed by sinks in this update, and their potential energy.
    pub outflow: u64,
    pub outflow_potential: u64,
    /// Blocks processed (active-region updating), or 0 for a full update.
    pub blocks: u64,
    /// Movers and fluidized nodes after the update.
    pub movers: u64,
    pub fluid: u64,
}

/// Advance the world by one update.
pub fn step(w: &mut World, rules: &Rules, seed: u64) -> StepStats {
    ensure_support(w, rules, seed);
    let g = Geo {
        w: w.width,
        h: w.height,
        periodic: w.periodic,
    };
    let n = w.node.len();
    let nblocks = w.width.div_ceil(BLOCK) * w.height.div_ceil(BLOCK);
    if w.active_region && (w.block_act.len() != nblocks || !w.act_valid) {
        scan_activity(w);
        w.act_valid = true;
        w.newly_loose.clear();
    }
    if w.active_region {
        // Nodes that the support update (after an external edit) left loose.
        let nby = w.height.div_ceil(BLOCK);
        for k in std::mem::take(&mut w.newly_loose) {
            let (i, j) = (k / w.height, k % w.height);
            w.block_act[(i / BLOCK) * nby + j / BLOCK] = true;
        }
    }
    let (mask, on_blocks) = if w.active_region {
        let (m, on) = block_mask(w);
        (Some(m), on)
    } else {
        (None, vec![])
    };
    let blocks = on_blocks.len() as u64;
    let nby = g.h.div_ceil(BLOCK);
    // Rows of each ON block, column by column.
    let block_cols = |q: usize| {
        let (bi, bj) = (q / nby, q % nby);
        let (ja, jb) = (bj * BLOCK, ((bj + 1) * BLOCK).min(g.h));
        (bi * BLOCK..((bi + 1) * BLOCK).min(g.w)).map(move |i| (i * g.h + ja, i * g.h + jb))
    };
    let sc = &mut w.scratch;
    if sc.mid_node.len() != n {
        sc.mid_node = vec![0; n];
        sc.mid_hb = vec![0; n];
    }
    let tiles = w.width.div_ceil(TILE_COLS);
    if sc.spill.len() != tiles * w.height {
        sc.spill = vec![[0, 0]; tiles * w.height];
    }
    if mask.is_some() {
        if sc.prev_node.len() != n {
            sc.prev_node = vec![0; n];
            sc.prev_hb = vec![0; n];
        }
        for &q in &on_blocks {
            for (a, b) in block_cols(q) {
                sc.prev_node[a..b].copy_from_slice(&w.node[a..b]);
                sc.prev_hb[a..b].copy_from_slice(&w.hb[a..b]);
            }
        }
    }
    let update = w.update;
    let t1 = Instant::now();
    let chunk = TILE_COLS * g.h;
    let mask = mask.as_ref();
    // Tiles with work (active region): any ON block (node and bond stages), any ON or RING
    // block (node stage). A small active region runs on this thread: waking the pool for a
    // few hundred nodes costs more than it saves.
    let tile_work: Vec<(bool, bool)> = (0..tiles)
        .map(|t| mask.map_or((true, true), |m| m.tile_work(t * TILE_COLS, TILE_COLS)))
        .collect();
    let mut stage_counts;
    let dense = mask.is_none() && w.dense;
    // The AVX-512 passes run in full updates on a CPU that has it (same result as without).
    let use_simd = w.simd && mask.is_none() && simd_available();
    let serial = rayon::current_num_threads() == 1
        || mask.map_or(n, |_| on_blocks.len() * BLOCK * BLOCK) < PARALLEL_MIN_NODES;
    {
        let (node, hb, bulk) = (&w.node, &w.hb, &sc.bulk);
        let work = |(t, (on, oh)): (usize, (&mut [u8], &mut [u8]))| {
            let mut counts = StageCounts::default();
            if !tile_work[t].1 {
                return (counts, 0);
            }
            let mut rng = stream(seed, update, 1, t as u64);
            let vector = node_tile(
                g,
                rules,
                node,
                hb,
                bulk,
                t * TILE_COLS,
                on,
                oh,
                &mut rng,
                mask,
                dense,
                use_simd,
                &mut counts,
            );
            (counts, vector)
        };
        let add = |a: (StageCounts, u64), b: (StageCounts, u64)| (a.0.add(b.0), a.1 + b.1);
        let zero = || (StageCounts::default(), 0);
        let vector;
        (stage_counts, vector) = if serial {
            sc.mid_node
                .chunks_mut(chunk)
                .zip(sc.mid_hb.chunks_mut(chunk))
                .enumerate()
                .map(work)
                .fold(zero(), add)
        } else {
            sc.mid_node
                .par_chunks_mut(chunk)
                .zip(sc.mid_hb.par_chunks_mut(chunk))
                .enumerate()
                .map(work)
                .reduce(zero, add)
        };
        w.profile.vector_nodes += vector;
    }
    let t2 = Instant::now();
    let skip_empty = rules.skip_empty_bonds();
    #[cfg(target_arch = "x86_64")]
    let simd_tables = use_simd.then(|| simd::BondTables::new(&rules.bond));
    {
        let bin = BondIn {
            g,
            rules,
            mid_n: &sc.mid_node,
            mid_h: &sc.mid_hb,
            bulk: &sc.bulk,
            skip_empty,
            mask,
            dense,
            #[cfg(target_arch = "x86_64")]
            simd: simd_tables.as_ref(),
        };
        type Chunks<'a> = (usize, ((&'a mut [u8], &'a mut [u8]), &'a mut [[u8; 2]]));
        let work = |(t, ((on, oh), sp)): Chunks| {
            if !tile_work[t].0 {
                return [0, 0, 0];
            }
            let mut rng = stream(seed, update, 2, t as u64);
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
            bond_tile(&bin, &mut o, &mut rng);
            [o.counts[0], o.counts[1], o.vector]
        };
        let add = |a: [u64; 3], b: [u64; 3]| [a[0] + b[0], a[1] + b[1], a[2] + b[2]];
        let [lookups, draws, vector] = if serial {
            w.node
                .chunks_mut(chunk)
                .zip(w.hb.chunks_mut(chunk))
                .zip(sc.spill.chunks_mut(g.h))
                .enumerate()
                .map(work)
                .fold([0, 0, 0], add)
        } else {
            w.node
                .par_chunks_mut(chunk)
                .zip(w.hb.par_chunks_mut(chunk))
                .zip(sc.spill.par_chunks_mut(g.h))
                .enumerate()
                .map(work)
                .reduce(|| [0, 0, 0], add)
        };
        stage_counts.bond = [lookups, draws];
        w.profile.vector_bonds += vector;
    }
    // Bits that crossed into the first column of the next tile.
    for t in (0..tiles).filter(|&t| tile_work[t].0) {
        let next = ((t + 1) * TILE_COLS).min(g.w);
        let col = if next >= g.w {
            if !g.periodic {
                continue;
            }
            0
        } else {
            next
        };
        for j in 0..g.h {
            let [a, b] = sc.spill[t * g.h + j];
            w.node[col * g.h + j] |= a;
            w.hb[col * g.h + j] |= b;
        }
    }
    let t3 = Instant::now();
    let mut out = StepStats {
        blocks,
        ..Default::default()
    };
    for &k in &w.sinks {
        let m = (w.node[k] & 0x7f).count_ones() as u64 + (w.hb[k] & 0x3f).count_ones() as u64;
        if m > 0 {
            let (i, j) = (k / g.h, k % g.h);
            out.outflow += m;
            out.outflow_potential += m * (2 * j as u64 + (i & 1) as u64);
        }
        w.node[k] = 0;
        w.hb[k] = SINK;
    }
    w.outflow += out.outflow;
    w.outflow_potential += out.outflow_potential;
    w.update += 1;
    // Nodes that changed, for the incremental support of the next update.
    if mask.is_some() {
        let sc = &w.scratch;
        for &q in &on_blocks {
            for (a, b) in block_cols(q) {
                for k in a..b {
                    if w.node[k] != sc.prev_node[k] || w.hb[k] != sc.prev_hb[k] {
                        w.dirty.push(k);
                    }
                }
            }
        }
    } else {
        w.all_dirty = true;
    }
    let t4 = Instant::now();
    out.loose = ensure_support(w, rules, seed);
    // Movers, fluidized nodes, and the activity of the blocks for the next update.
    if mask.is_some() && w.act_valid {
        for &q in &on_blocks {
            let mut act = false;
            for (a, b) in block_cols(q) {
                for k in a..b {
                    let nk = w.node[k];
                    out.movers += (nk & MOVERS).count_ones() as u64;
                    out.fluid += (nk >> 7) as u64;
                    act |= lively(nk, w.scratch.bulk[k]);
                }
            }
            w.block_act[q] = act;
        }
        for k in std::mem::take(&mut w.newly_loose) {
            let (i, j) = (k / g.h, k % g.h);
            w.block_act[(i / BLOCK) * nby + j / BLOCK] = true;
        }
    } else {
        for &nk in &w.node {
            out.movers += (nk & MOVERS).count_ones() as u64;
            out.fluid += (nk >> 7) as u64;
        }
        w.dense = out.movers * 4 > n as u64;
        w.newly_loose.clear();
    }
    let p = &mut w.profile;
    p.updates += 1;
    p.node += (t2 - t1).as_secs_f64();
    p.bond += (t3 - t2).as_secs_f64();
    p.sinks += (t4 - t3).as_secs_f64();
    p.counts = p.counts.add(stage_counts);
    out
}

/// Whether this CPU runs the AVX-512 bond pass of full updates (`World::simd`); elsewhere
/// the scalar bond stage, which gives the same result, always runs.
pub fn simd_available() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        simd::available()
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

/// Run the support sweep alone on the current state (bulk values and the count of loose
/// rest nodes), without changing the state: a full sweep with the stream the next update uses.
pub fn support_now(w: &World, rules: &Rules, seed: u64) -> (Vec<u8>, u64) {
    let g = Geo {
        w: w.width,
        h: w.height,
        periodic: w.periodic,
    };
    let n = w.node.len();
    if rules.support_engine_mode() != crate::ruleset::tables::MEMORY_OFF {
        // The values depend on the memory (or, without memory, on draws by node): the
        // world's own when current, else a sweep from a copy of it (what the next update's
        // support computation gives).
        let sc = &w.scratch;
        let have = sc.bulk.len() == n;
        if have && w.support_for == Some(w.update) && !w.all_dirty && w.dirty.is_empty() {
            return (sc.bulk.clone(), w.loose);
        }
        let mut bulk = if have { sc.bulk.clone() } else { vec![0u8; n] };
        let mut mem = if have && sc.support.memory.last.len() == n {
            sc.support.memory.clone()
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
        w.dense,
        w.simd.then_some(&mut Vec::new()),
    );
    (bulk, loose)
}

/// The support values a rule set with `memory` carries from one update to the next (what a
/// checkpoint must save to continue exactly): the bulk array of the last support
/// computation, when it is current for the next update, and in mode `memory contacts` the
/// nodes' random numbers; `None` when there is none.
pub fn remembered_support(w: &World) -> Option<(&[u8], Option<&[u64]>)> {
    let current = w.scratch.bulk.len() == w.node.len()
        && w.support_for == Some(w.update)
        && !w.all_dirty
        && w.dirty.is_empty();
    let draw = &w.scratch.support.memory.draw;
    current.then_some((
        &w.scratch.bulk[..],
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
) -> Result<(), crate::error::GmlgError> {
    let g = Geo {
        w: w.width,
        h: w.height,
        periodic: w.periodic,
    };
    let n = w.node.len();
    if bulk.len() != n || bulk.iter().any(|&b| b > B_LOOSE || b == 3) {
        return Err(crate::error::GmlgError::Value(
            "saved support values are corrupt (wrong size or values)".into(),
        ));
    }
    let mut last = vec![NO_INPUT; n];
    let mut revisit = Vec::new();
    for i in 0..g.w {
        for j in 0..g.h {
            let k = i * g.h + j;
            let input = support_input(g, &w.node, &w.hb, &bulk[..], i, j);
            if input.is_none() != (bulk[k] == B_NONE) {
                return Err(crate::error::GmlgError::Value(format!(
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
    w.loose = bulk.iter().filter(|&&b| b == B_LOOSE).count() as u64;
    w.scratch.bulk = bulk;
    if draw.as_ref().is_some_and(|d| d.len() != n) {
        return Err(crate::error::GmlgError::Value(
            "saved support draws have the wrong size".into(),
        ));
    }
    w.scratch.support.memory = SupportMemory {
        last,
        revisit,
        draw: draw.unwrap_or_default(),
    };
    w.support_for = Some(w.update);
    w.all_dirty = false;
    w.dirty.clear();
    w.act_valid = false;
    Ok(())
}
