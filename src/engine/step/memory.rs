//! Support with memory (`memory` in support.rules, and random tables without it, which draw
//! by node): a random outcome is the support stage's variable of the node (`engine::rng`), so
//! the order in which nodes are visited does not matter, and (with memory) kept per node with the input
//! of its last evaluation in the world's `SupportMemory`.

use super::bulk::{B_LOOSE, B_NONE, BulkView, support_input};
use crate::engine::geometry::Geo;
use crate::engine::rng::{Key, Stage};
use crate::engine::rules::Rules;
use crate::engine::world::{NO_INPUT, SupportMemory};
use crate::ruleset::tables::DET;

/// The contacts of a support input: the lower neighbours' classes with the fluidized ones
/// counted as their calm kind (fbulk as bulk, fperched as perched), without the own flag.
#[inline(always)]
pub(super) fn contact_key(idx: usize) -> u16 {
    let calm = |c: usize| match c {
        3 => 2,
        5 => 4,
        c => c,
    };
    (calm((idx >> 1) & 7) << 1 | calm((idx >> 4) & 7) << 4 | calm((idx >> 7) & 7) << 7) as u16
}

/// One support evaluation with memory: the rules, the mode, and the counter-based draw's key.
pub(super) struct MemCtx<'a> {
    pub(super) rules: &'a Rules,
    pub(super) mode: u8,
    /// The support stage's key of this update (a node draws its variable `k`).
    pub(super) key: Key,
    pub(super) last: &'a mut [u16],
    pub(super) revisit: &'a mut Vec<usize>,
    pub(super) draw: &'a mut [u64],
}

impl<'a> MemCtx<'a> {
    /// The memory context of the update whose support key is `key`, over `mem`'s buffers.
    pub(super) fn new(rules: &'a Rules, key: Key, mem: &'a mut SupportMemory) -> Self {
        MemCtx {
            rules,
            mode: rules.support_engine_mode(),
            key,
            last: &mut mem.last,
            revisit: &mut mem.revisit,
            draw: &mut mem.draw,
        }
    }
}

/// The support key of update `update`: node k's support draw is its variable `k`.
#[inline]
pub(super) fn support_key(seed: u64, update: u64) -> Key {
    Key::new(seed, update, Stage::Support)
}

/// Support value of node (i, j) with memory: a certain outcome as always; a random one is
/// drawn when the node's support input differs from its last evaluation's (it newly holds
/// rest particles, its own flag or a lower neighbour's class changed) or, in mode `memory`,
/// while the node is fluidized; otherwise the node keeps its value (`bulk` at `k`, not yet
/// overwritten in this sweep).
#[inline(always)]
pub(super) fn support_mem<B: BulkView + ?Sized>(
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
            m.draw[k] = m.key.draw(k as u64);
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
            .pick_with(&m.rules.support, idx, m.key.draw(k as u64)) as u8
    };
    m.last[k] = idx as u16;
    if v == 0 { B_LOOSE } else { v }
}

/// The full support sweep with memory, row by row (the draws are counter-based: the order
/// does not matter). Rebuilds the revisit list. Returns the number of loose nodes.
#[allow(clippy::too_many_arguments)]
pub(super) fn support_sweep_mem(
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
    let mut m = MemCtx::new(rules, support_key(seed, update), mem);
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
