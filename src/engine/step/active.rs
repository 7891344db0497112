//! The active region: which blocks of the lattice an update visits (those holding movers,
//! fluidized nodes or loose rest particles, their neighbours, and a static ring around them),
//! and the order in which the node and bond stages visit nodes, with or without it.

use super::bulk::B_LOOSE;
use crate::engine::geometry::Geo;
use crate::engine::world::World;
use crate::ruleset::lattice::CENTRE;

/// Block states of a `BlockMask`.
pub(super) const OFF: u8 = 0;
pub(super) const RING: u8 = 1;
pub(super) const ON: u8 = 2;

/// Visit the nodes of a tile as column segments with their mask
/// state: traversal blocks of `TRAVERSE`² nodes (block columns, then block rows), in each
/// column by column, and each column cut at the mask's block rows. The node and bond stages
/// sweep nodes in this order, with or without a mask; skipping static segments changes no
/// other node's random variables (they depend on their addresses only, `engine::rng`), and
/// static nodes draw none. The order is kept for locality: results do not depend on it.
#[inline]
pub(super) fn tile_segments(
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
pub(super) const TRAVERSE: usize = 8;

/// Block size of the active-region bookkeeping (columns × rows).
pub(super) const BLOCK: usize = 4;

/// Which blocks an update processes: those holding movers, fluidized nodes or loose rest
/// particles, and their neighbours.
pub(super) struct BlockMask {
    state: Vec<u8>,
    nby: usize,
}

impl BlockMask {
    #[inline(always)]
    pub(super) fn state(&self, i: usize, j: usize) -> u8 {
        self.state[(i / BLOCK) * self.nby + j / BLOCK]
    }
    /// (any ON block, any block not OFF) among the blocks of columns c0..c0 + ncols.
    pub(super) fn tile_work(&self, c0: usize, ncols: usize) -> (bool, bool) {
        let (b0, b1) = (c0 / BLOCK, (c0 + ncols).div_ceil(BLOCK));
        let s = &self.state
            [(b0 * self.nby).min(self.state.len())..(b1 * self.nby).min(self.state.len())];
        (s.contains(&ON), s.iter().any(|&x| x != OFF))
    }
    /// Whether any block meeting columns i0..i1 and rows j0..j1 is not OFF.
    #[inline]
    pub(super) fn any_in(&self, i0: usize, i1: usize, j0: usize, j1: usize) -> bool {
        (i0 / BLOCK..(i1 - 1) / BLOCK + 1).any(|bi| {
            self.state[bi * self.nby + j0 / BLOCK..bi * self.nby + (j1 - 1) / BLOCK + 1]
                .iter()
                .any(|&s| s != OFF)
        })
    }
    #[inline(always)]
    pub(super) fn on(&self, i: usize, j: usize) -> bool {
        self.state(i, j) == ON
    }
}

/// Does a node need updating (movers, a fluidized flag, or loose rest particles)?
#[inline(always)]
pub(super) fn lively(node: u8, bulk: u8) -> bool {
    node & !CENTRE != 0 || bulk == B_LOOSE
}

/// Recompute the activity of every block by a full scan.
pub(super) fn scan_activity(w: &World) -> Vec<bool> {
    let (nbx, nby) = (w.width.div_ceil(BLOCK), w.height.div_ceil(BLOCK));
    let mut act = vec![false; nbx * nby];
    let bulk = &w.support.bulk;
    for i in 0..w.width {
        for j in 0..w.height {
            let k = i * w.height + j;
            if lively(w.node[k], bulk[k]) {
                act[(i / BLOCK) * nby + j / BLOCK] = true;
            }
        }
    }
    act
}

/// Blocks to process: active ones and their neighbours (ON) and, around them, the static
/// ring (RING) whose bytes the bond stage reads.
pub(super) fn block_mask(g: Geo, block_act: &[bool]) -> (BlockMask, Vec<usize>) {
    let (nbx, nby) = (g.w.div_ceil(BLOCK), g.h.div_ceil(BLOCK));
    let mut state = vec![OFF; nbx * nby];
    let mut on = Vec::new();
    for (q, _) in block_act.iter().enumerate().filter(|(_, a)| **a) {
        let (bi, bj) = ((q / nby) as isize, (q % nby) as isize);
        for di in -2..=2isize {
            for dj in -2..=2isize {
                let (mut x, mut y) = (bi + di, bj + dj);
                if g.periodic {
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
