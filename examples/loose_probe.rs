//! Diagnostic for avalanches that never end (a self-sustaining loose region; docs/CALIBRATION.md).
//!
//! Fills a half-pile from empty with a rule set and counts the grains whose avalanche runs
//! long (T > 2 000, T > 20 000) or into the cap. With `--dump`, it stops at the first capped
//! grain and lists every node that holds a mover, is fluidized or is loose, with the support
//! class of its three lower neighbours: the picture of a self-sustaining fluidized block.
//!
//! ```text
//! cargo run --release --example loose_probe -- RULES_DIR SIZE P_MU CAP GRAINS [--dump]
//! cargo run --release --example loose_probe -- rules 48 0.2 100000 8000
//! ```

use gmlg::engine::rules::{Params, Rules};
use gmlg::engine::step::{B_BULK, B_LOOSE, support_now};
use gmlg::engine::world::World;
use gmlg::experiments::pile::{Pile, PileConfig};
use std::path::Path;

fn usage() -> ! {
    eprintln!("usage: loose_probe RULES_DIR SIZE P_MU CAP GRAINS [--dump]");
    std::process::exit(2);
}

fn arg<T: std::str::FromStr>(a: &[String], i: usize) -> T {
    a.get(i)
        .and_then(|s| s.parse().ok())
        .unwrap_or_else(|| usage())
}

/// The node's support class and bytes, e.g. `fbulk[nc0 h3f]` (`f`: fluidized).
fn class(w: &World, bulk: &[u8], i: usize, j: usize) -> String {
    if w.is_solid(i, j) {
        return "solid".into();
    }
    let k = w.idx(i, j);
    let kind = match bulk[k] {
        0 => "none",
        B_LOOSE => "loose",
        b if b & B_BULK == 1 => "bulk",
        _ => "perched",
    };
    let fluid = if w.node[k] & 0x80 != 0 { "f" } else { "" };
    format!("{fluid}{kind}[n{:02x} h{:02x}]", w.node[k], w.hb[k])
}

fn dump(w: &World, rules: &Rules, seed: u64) {
    let (bulk, loose) = support_now(w, rules, seed);
    println!("loose nodes: {loose}");
    for i in 0..w.width {
        for j in 0..w.height {
            let k = w.idx(i, j);
            if bulk[k] == B_LOOSE || w.node[k] & 0xbf != 0 {
                let lower: Vec<String> = [2usize, 3, 4]
                    .iter()
                    .map(|&d| match w.neighbour(i, j, d) {
                        Some((a, b)) => class(w, &bulk, a, b),
                        None => "off".into(),
                    })
                    .collect();
                println!(
                    "({i},{j}) {} SE {} S {} SW {}",
                    class(w, &bulk, i, j),
                    lower[0],
                    lower[1],
                    lower[2]
                );
            }
        }
    }
}

fn main() {
    let a: Vec<String> = std::env::args().collect();
    if a.len() < 6 {
        usage();
    }
    let dir = &a[1];
    let (size, p_mu, cap, grains): (usize, f64, u64, u64) =
        (arg(&a, 2), arg(&a, 3), arg(&a, 4), arg(&a, 5));
    let dump_at_cap = a.get(6).is_some_and(|s| s == "--dump");
    let params = Params {
        p_k: 0.5,
        p_mu,
        p_g: gmlg::engine::rules::DEFAULT_P_G,
    };
    let rules = Rules::from_dir(Path::new(dir), params).unwrap_or_else(|e| {
        eprintln!("{e}");
        std::process::exit(2)
    });
    let seed = 1;
    let mut cfg = PileConfig::new(size, seed);
    cfg.max_updates_per_grain = cap;
    let mut p = Pile::new(cfg).unwrap_or_else(|e| {
        eprintln!("{e}");
        std::process::exit(2)
    });
    let (mut long, mut very_long, mut capped, mut updates) = (0u64, 0u64, 0u64, 0u64);
    for g in 0..grains {
        let r = p.drop_grain(&rules).unwrap_or_else(|e| {
            eprintln!("grain {g}: {e}");
            std::process::exit(1)
        });
        updates += r.lifetime;
        long += (r.lifetime > 2_000) as u64;
        very_long += (r.lifetime > 20_000) as u64;
        capped += r.capped as u64;
        if r.lifetime > 2_000 {
            eprintln!(
                "grain {g}: T {} mass {} outflow {}",
                r.lifetime, r.mass, r.outflow
            );
        }
        if r.capped && dump_at_cap {
            println!("grain {g} capped at {cap} updates, pile mass {}", r.mass);
            dump(&p.world, &rules, seed);
            return;
        }
    }
    println!(
        "{dir} L {size} p_mu {p_mu}: {grains} grains, mass {}, T > 2000: {long}, T > 20000: {very_long}, capped: {capped}, updates {updates}",
        p.world.totals().mass
    );
}
