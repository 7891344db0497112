//! One update of the lattice (MODEL.md §3): support sweep, friction/collision, gravity,
//! propagation with bond rules, sinks. Node and bond stages run in parallel over column
//! tiles; every random number is a function of (seed, update, stage, site) (`engine::rng`),
//! so the result does not depend on threads or on the order of visits.
//!
//! [`Stepper`] holds what an update needs besides the lattice state: the scratch buffers,
//! the active region's bookkeeping, the choice of the AVX-512 passes and the per-stage
//! [`Profile`]. A run is a function of the [`World`], the [`Rules`] and the seed; the stepper
//! only caches, so a fresh one continues any world exactly.

mod active;
mod bond;
mod bond_io;
mod bulk;
mod memory;
mod node;
#[cfg(target_arch = "x86_64")]
mod simd;
mod support;

pub use bulk::{B_BULK, B_LOOSE, B_NONE};
pub use support::{remembered_support, restore_support, support_now};

use crate::engine::geometry::Geo;
use crate::engine::rules::Rules;
use crate::engine::world::{SINK, World};
use crate::ruleset::lattice::MOVERS;
use active::{BLOCK, BlockMask, block_mask, lively, scan_activity};
use std::time::Instant;

/// Columns per tile: the unit of parallel work (a tile writes only its own columns, and the
/// spill buffer for the next tile's first). The random variables do not depend on it.
pub const TILE_COLS: usize = 16;

/// Below this many nodes to update, an update runs its tiles on the calling thread.
const PARALLEL_MIN_NODES: usize = 16384;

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

/// The scratch buffers of an update: the state after the node stage, the bits the bond stage
/// spills into the next tile, the active region's copy of its blocks before the update, the
/// row-major planes of the AVX-512 support sweep and the padded planes of the scalar one.
#[derive(Clone, Debug, Default)]
struct Buffers {
    mid_node: Vec<u8>,
    mid_hb: Vec<u8>,
    spill: Vec<[u8; 2]>,
    prev_node: Vec<u8>,
    prev_hb: Vec<u8>,
    support_rows: Vec<u8>,
    support_pad: support::PadPlanes,
}

/// What updates a [`World`] besides its state: options, caches and counters (rapier's
/// pipeline to the world's bodies). Results do not depend on it: a fresh stepper, any thread
/// count, active region or not, AVX-512 or not, continue a world bit-identically.
#[derive(Clone, Debug)]
pub struct Stepper {
    /// Update only the blocks that hold movers, fluidized nodes or loose rest particles (and
    /// their neighbours); bit-identical to full updates. Off by default (dense gases gain
    /// nothing); the pile and silo drivers turn it on.
    pub active_region: bool,
    /// Use the AVX-512 passes of full updates when the CPU has them (on by default). The
    /// result is bit-identical either way; turning it off measures the scalar path.
    pub simd: bool,
    /// Time and table work spent per stage.
    pub profile: Profile,
    /// Movers outnumbered a quarter of the nodes at the last full update (a gas): the
    /// update takes its branch-free paths, which cost more on a lattice that is mostly air.
    dense: bool,
    /// Activity of each active-region block, valid when `act_valid`.
    block_act: Vec<bool>,
    act_valid: bool,
    buf: Buffers,
    /// The incremental support sweep's work lists.
    worklist: support::Worklist,
}

impl Default for Stepper {
    fn default() -> Self {
        Stepper {
            active_region: false,
            simd: true,
            profile: Profile::default(),
            dense: false,
            block_act: Vec::new(),
            act_valid: false,
            buf: Buffers::default(),
            worklist: support::Worklist::default(),
        }
    }
}

/// What the node and bond stages of one update share.
struct Plan<'a> {
    g: Geo,
    rules: &'a Rules,
    seed: u64,
    update: u64,
    mask: Option<&'a BlockMask>,
    /// Per tile: (any ON block: node and bond stages; any ON or RING block: node stage).
    tile_work: &'a [(bool, bool)],
    /// A dense lattice in a full update: the branch-free paths.
    dense: bool,
    /// The AVX-512 passes.
    simd: bool,
    /// Run the tiles on the calling thread.
    serial: bool,
}

/// The active region of one update: the block mask and its ON blocks (in order).
struct Region {
    mask: BlockMask,
    on: Vec<usize>,
}

impl Region {
    /// Index ranges of the rows of ON block `q`, column by column.
    fn block_cols(&self, g: Geo, q: usize) -> impl Iterator<Item = (usize, usize)> {
        let nby = g.h.div_ceil(BLOCK);
        let (bi, bj) = (q / nby, q % nby);
        let (ja, jb) = (bj * BLOCK, ((bj + 1) * BLOCK).min(g.h));
        (bi * BLOCK..((bi + 1) * BLOCK).min(g.w)).map(move |i| (i * g.h + ja, i * g.h + jb))
    }
}

impl Stepper {
    /// A stepper for full updates (AVX-512 where the CPU has it).
    pub fn new() -> Stepper {
        Stepper::default()
    }

    /// A stepper with active-region updating on or off.
    pub fn with_active_region(active_region: bool) -> Stepper {
        Stepper {
            active_region,
            ..Stepper::default()
        }
    }

    /// Advance the world by one update.
    pub fn step(&mut self, w: &mut World, rules: &Rules, seed: u64) -> StepStats {
        self.note_edits(w);
        self.ensure_support(w, rules, seed);
        let g = w.geo();
        let region = self.active_region.then(|| self.region(w, g));
        self.prepare_buffers(w, g, region.as_ref());
        let tiles = g.w.div_ceil(TILE_COLS);
        let mask = region.as_ref().map(|r| &r.mask);
        // Tiles with work (active region): any ON block (node and bond stages), any ON or RING
        // block (node stage). A small active region runs on this thread: waking the pool for a
        // few hundred nodes costs more than it saves.
        let tile_work: Vec<(bool, bool)> = (0..tiles)
            .map(|t| mask.map_or((true, true), |m| m.tile_work(t * TILE_COLS, TILE_COLS)))
            .collect();
        let nodes = region
            .as_ref()
            .map_or(w.node.len(), |r| r.on.len() * BLOCK * BLOCK);
        let plan = Plan {
            g,
            rules,
            seed,
            update: w.update,
            mask,
            tile_work: &tile_work,
            dense: mask.is_none() && self.dense,
            // The AVX-512 passes run in full updates on a CPU that has it (same result as
            // without).
            simd: self.simd && mask.is_none() && simd_available(),
            serial: rayon::current_num_threads() == 1 || nodes < PARALLEL_MIN_NODES,
        };
        let b = &mut self.buf;
        let t1 = Instant::now();
        let (mut counts, vector_nodes) = node::stage(
            &plan,
            &w.node,
            &w.hb,
            &w.support.bulk,
            &mut b.mid_node,
            &mut b.mid_hb,
        );
        let t2 = Instant::now();
        let (bond_counts, vector_bonds) = bond::stage(
            &plan,
            (&b.mid_node, &b.mid_hb),
            &w.support.bulk,
            (&mut w.node, &mut w.hb),
            &mut b.spill,
        );
        counts.bond = bond_counts;
        merge_spill(&plan, w, &b.spill);
        let t3 = Instant::now();
        let mut out = StepStats {
            blocks: region.as_ref().map_or(0, |r| r.on.len() as u64),
            ..Default::default()
        };
        drain_sinks(w, &mut out);
        // Nodes that changed, for the incremental support of the next update.
        match &region {
            Some(r) => self.note_changes(w, g, r),
            None => w.support.all_dirty = true,
        }
        let t4 = Instant::now();
        out.loose = self.ensure_support(w, rules, seed);
        self.count_activity(w, g, region.as_ref(), &mut out);
        let p = &mut self.profile;
        p.updates += 1;
        p.node += (t2 - t1).as_secs_f64();
        p.bond += (t3 - t2).as_secs_f64();
        p.sinks += (t4 - t3).as_secs_f64();
        p.counts = p.counts.add(counts);
        p.vector_nodes += vector_nodes;
        p.vector_bonds += vector_bonds;
        out
    }

    /// Nodes edited since the last update (`World::set_state`) wake their blocks.
    fn note_edits(&mut self, w: &World) {
        if self.act_valid {
            let nby = w.height.div_ceil(BLOCK);
            for &k in &w.support.dirty {
                let (i, j) = (k / w.height, k % w.height);
                self.block_act[(i / BLOCK) * nby + j / BLOCK] = true;
            }
        }
    }

    /// The active region of this update, from the blocks' activity (rescanned when unknown)
    /// and the nodes the last support update left loose.
    fn region(&mut self, w: &mut World, g: Geo) -> Region {
        let nby = g.h.div_ceil(BLOCK);
        let nblocks = g.w.div_ceil(BLOCK) * nby;
        if self.block_act.len() != nblocks || !self.act_valid {
            self.block_act = scan_activity(w);
            self.act_valid = true;
            w.support.newly_loose.clear();
        }
        // Nodes that the support update (after an external edit) left loose.
        for k in std::mem::take(&mut w.support.newly_loose) {
            let (i, j) = (k / g.h, k % g.h);
            self.block_act[(i / BLOCK) * nby + j / BLOCK] = true;
        }
        let (mask, on) = block_mask(g, &self.block_act);
        Region { mask, on }
    }

    /// Size the buffers for this lattice and, with an active region, copy its ON blocks as
    /// they are before the update (to find the nodes that change).
    fn prepare_buffers(&mut self, w: &World, g: Geo, region: Option<&Region>) {
        let b = &mut self.buf;
        let n = w.node.len();
        if b.mid_node.len() != n {
            b.mid_node = vec![0; n];
            b.mid_hb = vec![0; n];
        }
        let tiles = g.w.div_ceil(TILE_COLS);
        if b.spill.len() != tiles * g.h {
            b.spill = vec![[0, 0]; tiles * g.h];
        }
        if let Some(r) = region {
            if b.prev_node.len() != n {
                b.prev_node = vec![0; n];
                b.prev_hb = vec![0; n];
            }
            for &q in &r.on {
                for (a, z) in r.block_cols(g, q) {
                    b.prev_node[a..z].copy_from_slice(&w.node[a..z]);
                    b.prev_hb[a..z].copy_from_slice(&w.hb[a..z]);
                }
            }
        }
    }

    /// The nodes of the ON blocks that the update changed: dirty for the next support update.
    fn note_changes(&self, w: &mut World, g: Geo, r: &Region) {
        for &q in &r.on {
            for (a, z) in r.block_cols(g, q) {
                for k in a..z {
                    if w.node[k] != self.buf.prev_node[k] || w.hb[k] != self.buf.prev_hb[k] {
                        w.support.dirty.push(k);
                    }
                }
            }
        }
    }

    /// Movers and fluidized nodes after the update, and the activity of the blocks for the
    /// next one.
    fn count_activity(
        &mut self,
        w: &mut World,
        g: Geo,
        region: Option<&Region>,
        out: &mut StepStats,
    ) {
        match region {
            Some(r) if self.act_valid => {
                for &q in &r.on {
                    let mut act = false;
                    for (a, z) in r.block_cols(g, q) {
                        for k in a..z {
                            let nk = w.node[k];
                            out.movers += (nk & MOVERS).count_ones() as u64;
                            out.fluid += (nk >> 7) as u64;
                            act |= lively(nk, w.support.bulk[k]);
                        }
                    }
                    self.block_act[q] = act;
                }
                let nby = g.h.div_ceil(BLOCK);
                for k in std::mem::take(&mut w.support.newly_loose) {
                    let (i, j) = (k / g.h, k % g.h);
                    self.block_act[(i / BLOCK) * nby + j / BLOCK] = true;
                }
            }
            _ => {
                for &nk in &w.node {
                    out.movers += (nk & MOVERS).count_ones() as u64;
                    out.fluid += (nk >> 7) as u64;
                }
                self.dense = out.movers * 4 > w.node.len() as u64;
                w.support.newly_loose.clear();
            }
        }
    }
}

/// Bits that crossed into the first column of the next tile.
fn merge_spill(p: &Plan, w: &mut World, spill: &[[u8; 2]]) {
    let (g, tiles) = (p.g, p.tile_work.len());
    for t in (0..tiles).filter(|&t| p.tile_work[t].0) {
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
            let [a, b] = spill[t * g.h + j];
            w.node[col * g.h + j] |= a;
            w.hb[col * g.h + j] |= b;
        }
    }
}

/// Sinks remove what entered them (counted as outflow with its potential energy); the
/// update is done.
fn drain_sinks(w: &mut World, out: &mut StepStats) {
    let h = w.height;
    for &k in &w.sinks {
        let m = (w.node[k] & 0x7f).count_ones() as u64 + (w.hb[k] & 0x3f).count_ones() as u64;
        if m > 0 {
            let (i, j) = (k / h, k % h);
            out.outflow += m;
            out.outflow_potential += m * (2 * j as u64 + (i & 1) as u64);
        }
        w.node[k] = 0;
        w.hb[k] = SINK;
    }
    w.outflow += out.outflow;
    w.outflow_potential += out.outflow_potential;
    w.update += 1;
}

/// Whether this CPU runs the AVX-512 passes of full updates (`Stepper::simd`); elsewhere
/// the scalar stages, which give the same result, always run.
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
