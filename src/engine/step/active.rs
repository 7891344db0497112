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

/// Visit the nodes of a tile as column segments with their mask state: whole columns in a full
/// update (`mask` None); else, per column of blocks, the runs of block rows of one state (OFF
/// runs skipped), each run for every column of the block column. The node and bond stages
/// sweep nodes in this order; any order gives the same result, since every random variable
/// depends on its address only (`engine::rng`) and static nodes draw none. Whole columns read
/// the column-major lattice sequentially; runs read each block state once.
#[inline]
pub(super) fn tile_segments(
    c0: usize,
    ncols: usize,
    h: usize,
    mask: Option<&BlockMask>,
    mut f: impl FnMut(usize, usize, usize, u8),
) {
    let Some(m) = mask else {
        for i in c0..c0 + ncols {
            f(i, 0, h, ON);
        }
        return;
    };
    const { assert!(super::TILE_COLS.is_multiple_of(BLOCK)) };
    let end = c0 + ncols;
    let mut i0 = c0;
    while i0 < end {
        let i1 = (i0 + BLOCK).min(end);
        let (mut ja, mut st) = (0, m.state(i0, 0));
        let mut jb = BLOCK.min(h);
        loop {
            // The state of the block row starting at jb (None past the top ends the last run).
            let next = (jb < h).then(|| m.state(i0, jb));
            if next != Some(st) {
                if st != OFF {
                    for i in i0..i1 {
                        f(i, ja, jb, st);
                    }
                }
                let Some(next) = next else { break };
                (ja, st) = (jb, next);
            }
            jb = (jb + BLOCK).min(h);
        }
        i0 = i1;
    }
}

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
