//! One update of the lattice (MODEL.md §3): support sweep, friction/collision, gravity,
//! propagation with bond rules, sinks. Node and bond stages run in parallel over column
//! tiles, each tile with its own random stream, so the result does not depend on threads.

use crate::rng::{Stream, stream};
use crate::rules::Rules;
use crate::ruleset::lattice::*;
use crate::world::{GEOM, SINK, SOLID, TILE_COLS, World};
use rayon::prelude::*;
use std::time::Instant;

/// Wall-clock time spent per stage (seconds), accumulated over updates.
#[derive(Clone, Copy, Debug, Default, serde::Serialize)]
pub struct Profile {
    pub updates: u64,
    pub support: f64,
    pub node: f64,
    pub bond: f64,
    pub sinks: f64,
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
        if self.periodic {
            ni = ni.rem_euclid(self.w as isize);
            nj = nj.rem_euclid(self.h as isize);
        } else if ni < 0 || nj < 0 || ni >= self.w as isize || nj >= self.h as isize {
            return None;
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
        let ni = if self.periodic {
            ni.rem_euclid(self.w as isize)
        } else if ni < 0 || ni >= self.w as isize {
            return Err(true);
        } else {
            ni
        };
        Ok(ni as usize * self.h + nj as usize)
    }
}

/// Support sweep: bulk flags, bottom up by height level. Returns the number of nodes that
/// hold rest particles but are not bulk.
fn support_sweep(
    g: Geo,
    node: &[u8],
    hb: &[u8],
    bulk: &mut [u8],
    rules: &Rules,
    rng: &mut Stream,
) -> u64 {
    let mut loose = 0;
    let t = &rules.support;
    for j in 0..g.h {
        for parity in 0..2 {
            let mut i = parity;
            while i < g.w {
                let k = i * g.h + j;
                let n = node[k];
                let h = hb[k];
                if h & GEOM != 0 || (n & CENTRE == 0 && h & 0x3f == 0) {
                    bulk[k] = 0;
                    i += 2;
                    continue;
                }
                let class = |d: usize| -> u8 {
                    match g.below(i, j, d) {
                        Err(true) => 1,
                        Err(false) => 0,
                        Ok(q) => {
                            if hb[q] & SOLID != 0 {
                                1
                            } else {
                                let f = (node[q] >> 7) & 1;
                                match bulk[q] {
                                    0 => 0,
                                    1 => 2 + f,
                                    _ => 4 + f,
                                }
                            }
                        }
                    }
                };
                let idx = support_index(n & FLUID != 0, class(2), class(3), class(4));
                let b = rules.pick(t, idx, rng) as u8;
                bulk[k] = b;
                loose += (b == 0) as u64;
                i += 2;
            }
        }
    }
    loose
}

/// Context bits of node (i, j) from the lower neighbours (see `lattice::CTX_NAMES`).
#[inline]
fn context(g: Geo, node: &[u8], hb: &[u8], bulk: &[u8], i: usize, j: usize) -> u8 {
    let sup = |d: usize| -> bool {
        match g.below(i, j, d) {
            Err(solid) => solid,
            Ok(q) => hb[q] & SOLID != 0 || bulk[q] != 0,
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
) {
    let ncols = out_n.len() / g.h;
    for ci in 0..ncols {
        let i = c0 + ci;
        for j in 0..g.h {
            let k = i * g.h + j;
            let l = ci * g.h + j;
            let geo = hb[k] & GEOM;
            if geo != 0 {
                out_n[l] = 0;
                out_h[l] = geo;
                continue;
            }
            let n = node[k];
            let mut h = hb[k] & 0x3f;
            let mut fl = false;
            if n & FLUID != 0 && rules.persist_thr > 0 {
                fl = (rng.next_u64() >> 32) < rules.persist_thr;
            }
            let mut s = n & 0x7f;
            let is_bulk = bulk[k] != 0;
            if s & MOVERS != 0 || (!is_bulk && (s != 0 || h != 0)) {
                let ctx = if rules.friction_ctx || (!is_bulk && rules.gravity_ctx) {
                    context(g, node, hb, bulk, i, j) as usize
                } else {
                    0
                };
                if s & MOVERS != 0 {
                    let input = (h as usize) * 128 + s as usize;
                    let mut out;
                    if is_bulk {
                        out = rules.pick(
                            &rules.friction,
                            rules.friction.ctx_base[ctx] as usize + input,
                            rng,
                        );
                        if out & OUT_FLUIDIZE != 0 {
                            fl = true;
                            if out & MOVERS as u32 != 0 {
                                let inp =
                                    ((out >> 8) & 0x3f) as usize * 128 + (out & 0x7f) as usize;
                                out = rules.pick(&rules.collision, inp, rng);
                            }
                        }
                    } else {
                        out = rules.pick(&rules.collision, input, rng);
                    }
                    s = (out & 0x7f) as u8;
                    h = ((out >> 8) & 0x3f) as u8;
                }
                if !is_bulk && (s != 0 || h != 0) {
                    let input = (h as usize) * 128 + s as usize;
                    let out = rules.pick(
                        &rules.gravity,
                        rules.gravity.ctx_base[ctx] as usize + input,
                        rng,
                    );
                    fl |= out & OUT_FLUIDIZE != 0;
                    s = (out & 0x7f) as u8;
                    h = ((out >> 8) & 0x3f) as u8;
                }
            }
            out_n[l] = s | if fl { FLUID } else { 0 };
            out_h[l] = h;
        }
    }
}

struct TileOut<'a> {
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

#[allow(clippy::too_many_arguments)]
fn bond_tile(
    g: Geo,
    rules: &Rules,
    mid_n: &[u8],
    mid_h: &[u8],
    bulk: &[u8],
    o: &mut TileOut,
    rng: &mut Stream,
    skip_empty: bool,
) {
    // Carry over what propagation does not move: the centre rest particle, the flag, geometry.
    for ci in 0..o.ncols {
        for j in 0..g.h {
            let k = (o.c0 + ci) * g.h + j;
            let l = ci * g.h + j;
            o.n[l] = mid_n[k] & (CENTRE | FLUID);
            o.h[l] = mid_h[k] & GEOM;
        }
    }
    for s in o.spill.iter_mut() {
        *s = [0, 0];
    }
    let t = &rules.bond;
    let wall = |o: &mut TileOut, rng: &mut Stream, i: usize, j: usize, d: usize| {
        let k = i * g.h + j;
        let zs = side(mid_n[k], mid_h[k], d);
        if zs == SIDE_EMPTY && skip_empty {
            return;
        }
        let code = rules.pick(t, bond_index(zs, SIDE_W, bulk[k] != 0, false), rng);
        apply_side(o, i, j, d, code & 3, code & 16 != 0);
    };
    for ci in 0..o.ncols {
        let i = o.c0 + ci;
        for j in 0..g.h {
            let x = i * g.h + j;
            let xg = mid_h[x] & GEOM;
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
                            let code =
                                rules.pick(t, bond_index(xs, ys, bulk[x] != 0, bulk[y] != 0), rng);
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
    }
}

/// Activity after an update.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct StepStats {
    /// Nodes that held rest particles but were not bulk at the start of the update.
    pub loose: u64,
    /// Particles removed by sinks in this update, and their potential energy.
    pub outflow: u64,
    pub outflow_potential: u64,
}

/// Advance the world by one update.
pub fn step(w: &mut World, rules: &Rules, seed: u64) -> StepStats {
    let g = Geo {
        w: w.width,
        h: w.height,
        periodic: w.periodic,
    };
    let n = w.node.len();
    let sc = &mut w.scratch;
    if sc.bulk.len() != n {
        sc.bulk = vec![0; n];
        sc.mid_node = vec![0; n];
        sc.mid_hb = vec![0; n];
    }
    let tiles = w.width.div_ceil(TILE_COLS);
    if sc.spill.len() != tiles * w.height {
        sc.spill = vec![[0, 0]; tiles * w.height];
    }
    let update = w.update;
    let t0 = Instant::now();
    let mut srng = stream(seed, update, 0, 0);
    let loose = support_sweep(g, &w.node, &w.hb, &mut sc.bulk, rules, &mut srng);
    let t1 = Instant::now();

    let chunk = TILE_COLS * g.h;
    {
        let (node, hb, bulk) = (&w.node, &w.hb, &sc.bulk);
        sc.mid_node
            .par_chunks_mut(chunk)
            .zip(sc.mid_hb.par_chunks_mut(chunk))
            .enumerate()
            .for_each(|(t, (on, oh))| {
                let mut rng = stream(seed, update, 1, t as u64);
                node_tile(g, rules, node, hb, bulk, t * TILE_COLS, on, oh, &mut rng);
            });
    }
    let t2 = Instant::now();

    let skip_empty = rules.skip_empty_bonds();
    {
        let (mid_n, mid_h, bulk) = (&sc.mid_node, &sc.mid_hb, &sc.bulk);
        w.node
            .par_chunks_mut(chunk)
            .zip(w.hb.par_chunks_mut(chunk))
            .zip(sc.spill.par_chunks_mut(g.h))
            .enumerate()
            .for_each(|(t, ((on, oh), sp))| {
                let mut rng = stream(seed, update, 2, t as u64);
                let ncols = on.len() / g.h;
                let mut o = TileOut {
                    n: on,
                    h: oh,
                    spill: sp,
                    c0: t * TILE_COLS,
                    ncols,
                    hgt: g.h,
                    width: g.w,
                };
                bond_tile(g, rules, mid_n, mid_h, bulk, &mut o, &mut rng, skip_empty);
            });
    }
    // Bits that crossed into the first column of the next tile.
    for t in 0..tiles {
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
        loose,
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
    let t4 = Instant::now();
    let p = &mut w.profile;
    p.updates += 1;
    p.support += (t1 - t0).as_secs_f64();
    p.node += (t2 - t1).as_secs_f64();
    p.bond += (t3 - t2).as_secs_f64();
    p.sinks += (t4 - t3).as_secs_f64();
    out
}

/// Run the support sweep alone on the current state (bulk flags and the count of loose
/// rest nodes), without changing the state. Uses the stream the next update would use.
pub fn support_now(w: &World, rules: &Rules, seed: u64) -> (Vec<u8>, u64) {
    let g = Geo {
        w: w.width,
        h: w.height,
        periodic: w.periodic,
    };
    let mut bulk = vec![0u8; w.node.len()];
    let mut srng = stream(seed, w.update, 0, 0);
    let loose = support_sweep(g, &w.node, &w.hb, &mut bulk, rules, &mut srng);
    (bulk, loose)
}
