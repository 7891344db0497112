//! Diagnostic: what a lone grain's avalanche is made of (docs/CALIBRATION.md, round 15).
//!
//! Fills a half-pile, then drops grains and, for every grain whose avalanche has one mover at
//! most and releases nothing (peak_movers = 1, M = 0: a lone grain settling), splits its
//! lifetime into free flight (one mover, nothing fluidized or loose: the grain in the air) before
//! it first disturbs the pile or comes to rest (the drop's fall of `drop_height` nodes, and any
//! roll or rebound off the surface that touches nothing), free flight after that, updates
//! with the grain moving while flags or loose nodes remain, updates with it at rest on a loose
//! node (waiting for gravity to release it) and updates with only fluidized flags decaying; counts
//! its hops (a rest → moving transition) and how far down the slope it came to rest. For every
//! avalanche it also counts the rest particles set moving (S, summed over updates of the per-node
//! drops in the number of rest particles: releases and set-offs), and prints the distribution of
//! S per octave with the median lifetime and the share that spilled: the size side of the
//! cascade, whose exponent tells a critical branching cascade (p(S) ~ S^-3/2) from a lone run;
//! and its shape: how many columns it touched and how deep below the surface (the highest rest
//! particle of each column when the grain was dropped) it set grains moving. Its last line fits
//! p(S) ~ S^-tau_S and median T ~ S^z over the octaves S = 1-2 ... 255-510 (least squares) and
//! prints the lifetime exponent y = 1 + (tau_S - 1) / z the cascades alone would give.
//!
//! ```text
//! cargo run --release --example lone_walk -- RULES_DIR SIZE P_MU WARMUP GRAINS [SEED [P_G [P_K]]]
//! cargo run --release --example lone_walk -- rules 48 0.5 17000 3000
//! ```

use gmlg::StepStats;
use gmlg::analysis::stats::linear_fit;
use gmlg::engine::rules::{Params, Rules};
use gmlg::engine::world::World;
use gmlg::experiments::pile::{DROP_COLUMN, Pile, PileConfig, free_flight};
use gmlg::io::grains::GrainRecord;
use gmlg::record::observer::Observer;
use gmlg::ruleset::lattice::NodeState;
use std::path::Path;

fn usage() -> ! {
    eprintln!("usage: lone_walk RULES_DIR SIZE P_MU WARMUP GRAINS [SEED [P_G [P_K]]]");
    std::process::exit(2);
}

fn arg<T: std::str::FromStr>(a: &[String], i: usize) -> T {
    a.get(i)
        .and_then(|s| s.parse().ok())
        .unwrap_or_else(|| usage())
}

/// Per-update activity of the current grain, and the rest particles it set moving: how many,
/// how deep below the surface the pile had when the grain was dropped, in how many columns.
#[derive(Default)]
struct Trace {
    steps: Vec<(u64, u64, u64, bool)>,
    rest_before: Vec<u8>,
    set_moving: u64,
    /// `Pile::surface_row` of every column before the grain was injected.
    surface: Vec<usize>,
    /// Rest particles set moving by depth below that surface: 0, 1, 2, 3, 4–7, ≥ 8 rows.
    depth: [u64; 6],
    deepest: usize,
    columns: Vec<bool>,
}

impl Observer for Trace {
    fn grain_start(&mut self, _grain: u64, _key: bool) {
        self.steps.clear();
        self.set_moving = 0;
        self.depth = [0; 6];
        self.deepest = 0;
        self.columns.iter_mut().for_each(|c| *c = false);
    }
    fn before_step(&mut self, w: &World) {
        self.rest_before.clear();
        self.rest_before.extend(
            w.node
                .iter()
                .zip(&w.hb)
                .map(|(&n, &h)| NodeState::new(n, h).rest() as u8),
        );
    }
    fn after_step(&mut self, w: &World, st: &StepStats) {
        self.steps
            .push((st.movers, st.fluid, st.loose, free_flight(st)));
        for (k, ((&n, &h), &r0)) in w.node.iter().zip(&w.hb).zip(&self.rest_before).enumerate() {
            let set = r0.saturating_sub(NodeState::new(n, h).rest() as u8) as u64;
            if set > 0 {
                self.set_moving += set;
                let (i, j) = (k / w.height, k % w.height);
                let d = self.surface[i].saturating_sub(j);
                self.depth[match d {
                    0..=3 => d,
                    4..=7 => 4,
                    _ => 5,
                }] += set;
                self.deepest = self.deepest.max(d);
                self.columns[i] = true;
            }
        }
    }
}

/// Column of the node whose mass grew most between two states (where a lone grain settled).
fn settled_column(before: &[u8], before_hb: &[u8], w: &World) -> usize {
    let mass = |n: u8, h: u8| NodeState::new(n, h).mass();
    let mut best = (0i64, 0usize);
    for i in 0..w.width {
        for j in 0..w.height {
            let k = w.idx(i, j);
            let d = mass(w.node[k], w.hb[k]) as i64 - mass(before[k], before_hb[k]) as i64;
            if d > best.0 {
                best = (d, i);
            }
        }
    }
    best.1
}

fn main() {
    let a: Vec<String> = std::env::args().collect();
    if a.len() < 6 {
        usage();
    }
    let dir = &a[1];
    let (size, p_mu, warmup, grains): (usize, f64, u64, u64) =
        (arg(&a, 2), arg(&a, 3), arg(&a, 4), arg(&a, 5));
    let seed: u64 = if a.len() > 6 { arg(&a, 6) } else { 1 };
    let p_g: f64 = if a.len() > 7 {
        arg(&a, 7)
    } else {
        gmlg::engine::rules::DEFAULT_P_G
    };
    let p_k: f64 = if a.len() > 8 { arg(&a, 8) } else { 0.5 };
    let params = Params { p_k, p_mu, p_g };
    let rules = Rules::from_dir(Path::new(dir), params).unwrap_or_else(|e| {
        eprintln!("{e}");
        std::process::exit(2)
    });
    let mut p = Pile::new(PileConfig::new(size, seed)).unwrap_or_else(|e| {
        eprintln!("{e}");
        std::process::exit(2)
    });
    for _ in 0..warmup {
        p.drop_grain(&rules).expect("warm-up grain");
    }
    let mut tr = Trace::default();
    // Sums over lone grains: flight, moving, waiting loose, flags only; hops; distance.
    let (mut n, mut fall, mut flight, mut moving, mut waiting, mut flags) =
        (0u64, 0u64, 0u64, 0u64, 0u64, 0u64);
    let mut hops_hist = [0u64; 12];
    // Lone grains by settling distance (columns from the drop column, bins of 8): count, mean T.
    let mut by_dist = vec![(0u64, 0u64); size / 8 + 2];
    let mut several = 0u64;
    // Avalanches by the rest particles they set moving (octaves of S + 1): count, lifetimes,
    // spills.
    let mut by_size: Vec<(u64, Vec<u64>, u64, Vec<u64>)> = vec![(0, Vec::new(), 0, Vec::new()); 24];
    // And their shape: rest particles set moving by depth, sum of the deepest depth and of the
    // columns touched.
    let mut shape: Vec<([u64; 6], u64, u64)> = vec![([0; 6], 0, 0); 24];
    for g in 0..grains {
        let (nb, hb) = (p.world.node.clone(), p.world.hb.clone());
        tr.surface = (0..p.world.width).map(|i| p.surface_row(i)).collect();
        tr.columns.resize(p.world.width, false);
        let rec: GrainRecord = p.drop_grain_observed(&rules, g, &mut tr).expect("grain");
        let o = (63 - (tr.set_moving + 1).leading_zeros()) as usize;
        by_size[o].0 += 1;
        by_size[o].1.push(rec.lifetime);
        by_size[o].2 += (rec.outflow > 0) as u64;
        by_size[o].3.push(rec.lifetime_motion);
        for (a, b) in shape[o].0.iter_mut().zip(tr.depth) {
            *a += b;
        }
        shape[o].1 += tr.deepest as u64;
        shape[o].2 += tr.columns.iter().filter(|&&c| c).count() as u64;
        if rec.peak_movers > 1 || rec.outflow > 0 {
            several += 1;
            continue;
        }
        n += 1;
        let mut hops = 0usize;
        let mut prev_moving = true;
        let mut falling = true;
        for &(m, f, l, fl) in &tr.steps {
            falling = falling && fl;
            if falling {
                fall += 1;
            } else if fl {
                flight += 1;
            } else if m > 0 {
                moving += 1;
            } else if l > 0 {
                waiting += 1;
            } else if f > 0 {
                flags += 1;
            }
            if m > 0 && !prev_moving {
                hops += 1;
            }
            prev_moving = m > 0;
        }
        hops_hist[hops.min(11)] += 1;
        let c = settled_column(&nb, &hb, &p.world).saturating_sub(DROP_COLUMN);
        let b = (c / 8).min(by_dist.len() - 1);
        by_dist[b].0 += 1;
        by_dist[b].1 += rec.lifetime;
    }
    let t = (fall + flight + moving + waiting + flags) as f64;
    println!(
        "{dir} L {size} p_mu {p_mu} p_g {p_g} p_k {p_k} seed {seed}: {n} lone grains of {grains} ({several} others); mean T {:.1}",
        t / n as f64
    );
    println!(
        "lone time: free flight before the first disturbance {:.1} %, later free flight {:.1} %, moving {:.1} %, waiting on a loose node {:.1} %, flags only {:.1} % (means per grain {:.1} / {:.1} / {:.1} / {:.1} / {:.1})",
        100.0 * fall as f64 / t,
        100.0 * flight as f64 / t,
        100.0 * moving as f64 / t,
        100.0 * waiting as f64 / t,
        100.0 * flags as f64 / t,
        fall as f64 / n as f64,
        flight as f64 / n as f64,
        moving as f64 / n as f64,
        waiting as f64 / n as f64,
        flags as f64 / n as f64
    );
    print!("hops after first rest (0..10, 11+):");
    for h in hops_hist {
        print!(" {:.3}", h as f64 / n as f64);
    }
    println!();
    println!("settled columns from the drop column: share of lone grains, their mean T");
    for (b, &(c, ts)) in by_dist.iter().enumerate() {
        if c > 0 {
            println!(
                "  {:3}-{:<3} {:.3}  {:.1}",
                8 * b,
                8 * b + 7,
                c as f64 / n as f64,
                ts as f64 / c as f64
            );
        }
    }
    println!(
        "avalanches by rest particles set moving S (octaves of S + 1): count, density per unit S, median T, median T until the last mover stopped, share spilling; mean columns touched, mean deepest row below the surface, share of S at depth 0 / 1 / 2 / 3 / 4-7 / 8+"
    );
    // Least-squares slopes over the octaves S = 1-2 ... 255-510 holding at least 3 avalanches:
    // tau_S of the density, z of the median T against the octave's centre sqrt(lo * hi).
    let (mut x, mut y_density, mut y_t) = (Vec::new(), Vec::new(), Vec::new());
    for (o, (c, ts, sp, tm)) in by_size.iter_mut().enumerate() {
        if *c > 0 {
            ts.sort_unstable();
            tm.sort_unstable();
            let (d, deepest, cols) = shape[o];
            let tot = d.iter().sum::<u64>().max(1) as f64;
            let shares: Vec<String> = d
                .iter()
                .map(|&x| format!("{:.2}", x as f64 / tot))
                .collect();
            let (lo, hi) = ((1u64 << o) - 1, (2u64 << o) - 2);
            let density = *c as f64 / grains as f64 / (1u64 << o) as f64;
            let median_t = ts[ts.len() / 2];
            println!(
                "  S {:5}-{:<5} {:6}  {:.3e}  {:6}  {:6}  {:.2}  cols {:6.1}  deepest {:5.1}  {}",
                lo,
                hi,
                c,
                density,
                median_t,
                tm[tm.len() / 2],
                *sp as f64 / *c as f64,
                cols as f64 / *c as f64,
                deepest as f64 / *c as f64,
                shares.join(" / ")
            );
            if (1..=8).contains(&o) && *c >= 3 {
                x.push(((lo * hi) as f64).sqrt().ln());
                y_density.push(density.ln());
                y_t.push((median_t as f64).ln());
            }
        }
    }
    if x.len() >= 3
        && let (Some(d), Some(t)) = (linear_fit(&x, &y_density), linear_fit(&x, &y_t))
    {
        let (tau, z) = (-d.1, t.1);
        println!(
            "least squares over {} octaves of S (1-2 ... 255-510, >= 3 avalanches each): p(S) ~ S^-{tau:.2}, median T ~ S^{z:.2}, so y = 1 + (tau_S - 1) / z = {:.2}",
            x.len(),
            1.0 + (tau - 1.0) / z
        );
    }
}
