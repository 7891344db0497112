//! The support sweep's per-node codes and its input (MODEL.md §3.1): the bulk values, the
//! support class of a lower neighbour, and the support-table index of a node from its own
//! state and its three lower neighbours. Shared by the scalar sweeps, the memory and the
//! vector passes.

use crate::engine::geometry::Geo;
use crate::engine::world::GEOM;
use crate::ruleset::lattice::*;
use std::sync::atomic::{AtomicU8, Ordering::Relaxed};

/// Value of the bulk array: not bulk and holding no rest particle.
pub const B_NONE: u8 = 0;
/// Holds rest particles but is not bulk (loose).
pub const B_LOOSE: u8 = 4;
/// Mask of the bulk kinds (1 bulk, 2 perched).
pub const B_BULK: u8 = 3;

/// Support class of a lower neighbour from (solid, fluid flag, bulk kind): index
/// `solid | fluid << 1 | kind << 2` (see `lattice::CLASS_NAMES`).
pub(super) const CLASS_LUT: [u8; 16] = {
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
pub(super) fn inner_support_index<B: BulkView + ?Sized>(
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
        class_at(node, hb, bulk, k + g.s - 1 + o),
        class_at(node, hb, bulk, k - 1),
        class_at(node, hb, bulk, k - g.s - 1 + o),
    )
}

/// Read access to bulk values: a plain slice, or shared cells in the parallel sweep.
pub(super) trait BulkView {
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
pub(super) fn support_input<B: BulkView + ?Sized>(
    g: Geo,
    node: &[u8],
    hb: &[u8],
    bulk: &B,
    i: usize,
    j: usize,
) -> Option<usize> {
    let k = i * g.s + j;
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
