//! Criterion benchmarks: the full GMLG update on a gas (256², 1024², 4096²; 1 and 2
//! threads), the pile workload in grains (L = 24, 48, 80), the table lookup alone, and the
//! random decisions of 64 sites under scheme 2 and as scheme 3's bit planes, and the rule
//! circuits against table lookups for 64 sites.
//! `gmlg bench` runs the same workloads with median/min/max and the C yardstick.

use criterion::{Criterion, black_box, criterion_group, criterion_main};
use gmlg::experiments::pile::{Pile, PileConfig};
use gmlg::{Params, Rules, Stepper, World};

fn gas_update(c: &mut Criterion) {
    let rules = Rules::builtin(Params::default()).unwrap();
    let mut g = c.benchmark_group("gas full update");
    g.sample_size(10);
    for &n in &[256usize, 1024, 4096] {
        for threads in [1usize, 2] {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap();
            let mut w = World::new(n, n, true).unwrap();
            w.fill_random(0.2, 0.05, 1).unwrap();
            let mut stepper = Stepper::new();
            g.bench_function(format!("{n}x{n} {threads} thread(s)"), |b| {
                b.iter(|| pool.install(|| stepper.step(&mut w, &rules, 1)))
            });
        }
    }
    g.finish();
}

fn pile_grains(c: &mut Criterion) {
    let rules = Rules::builtin(Params {
        p_k: 0.5,
        p_mu: 0.34,
        p_g: 0.1,
    })
    .unwrap();
    let mut g = c.benchmark_group("pile grain");
    g.sample_size(20);
    for &l in &[24usize, 48, 80] {
        let mut p = Pile::new(PileConfig::new(l, 1)).unwrap();
        for _ in 0..(60 * l) {
            p.drop_grain(&rules).unwrap();
        }
        g.bench_function(format!("L={l} one grain (active region)"), |b| {
            b.iter(|| p.drop_grain(&rules).unwrap())
        });
    }
    g.finish();
}

fn lookup(c: &mut Criterion) {
    let rules = Rules::builtin(Params::default()).unwrap();
    let key = gmlg::engine::rng::Key::new(1, 0, gmlg::engine::rng::Stage::Node);
    let valid: Vec<usize> = (0..8192)
        .filter(|&i| rules.collision.entries[i] != u32::MAX)
        .collect();
    c.bench_function("collision lookup x1024", |b| {
        b.iter(|| {
            let mut acc = 0u32;
            for (c, &i) in valid.iter().take(1024).enumerate() {
                acc ^= rules.pick(&rules.collision, black_box(i), key, c as u64);
            }
            acc
        })
    });
}

/// Random decisions for 64 sites: scheme 2's one variable per site, against scheme 3's bit
/// planes (ARCHITECTURE.md "Scheme 3"), bit-sliced for a word and lane by lane.
fn random_planes(c: &mut Criterion) {
    use gmlg::engine::rng::planes::Planes;
    use gmlg::engine::rng::{Key, Stage};
    let key = Key::new(1, 7, Stage::Node);
    let t = (0.15f64 * 4294967296.0) as u32;
    let mut g = c.benchmark_group("random decisions of 64 sites");
    g.bench_function("scheme 2: one variable per site", |b| {
        let mut w = 0u64;
        b.iter(|| {
            w += 1;
            (0..64u64).fold(0u64, |m, l| {
                m | (((key.draw(w * 64 + l) >> 32) < t as u64) as u64) << l
            })
        })
    });
    g.bench_function("bit planes, bit-sliced word", |b| {
        let mut w = 0u64;
        b.iter(|| {
            w += 1;
            black_box(Planes::new(key, w, 3).word_uniform(u64::MAX, t))
        })
    });
    g.bench_function("bit planes, lane by lane", |b| {
        let mut w = 0u64;
        b.iter(|| {
            w += 1;
            let p = Planes::new(key, w, 3);
            (0..64u32).fold(0u64, |m, l| m | (p.lane(l, t) as u64) << l)
        })
    });
    g.finish();
}

/// One family applied to 64 sites: the rule circuit's straight-line code from build.rs on one
/// word of bit planes, its interpreter, and 64 table lookups (`Rules::pick_with`, a random
/// variable per site) on valid inputs (ARCHITECTURE.md "Rule circuits").
fn circuits(c: &mut Criterion) {
    use gmlg::engine::builtin;
    let rules = Rules::builtin(Params::default()).unwrap();
    let lookups = [&rules.collision, &rules.friction, &rules.gravity];
    let mut g = c.benchmark_group("rule circuits, 64 sites");
    for (k, (name, f)) in builtin::tables().families().into_iter().take(3).enumerate() {
        let circuit = &builtin::circuits()[k];
        let valid: Vec<usize> = (0..f.entries.len())
            .filter(|&i| f.entries[i] != u32::MAX)
            .step_by(7)
            .take(64)
            .collect();
        let mut s = 1u64;
        let planes: Vec<u64> = (0..circuit.n_vars())
            .map(|_| {
                s = s
                    .wrapping_mul(6364136223846793005)
                    .wrapping_add(1442695040888963407);
                s
            })
            .collect();
        let mut out = vec![0u64; circuit.outputs.len()];
        g.bench_function(format!("{name}: circuit, straight-line code"), |b| {
            b.iter(|| {
                builtin::eval_circuit(k, black_box(&planes), &mut out);
                out[0]
            })
        });
        g.bench_function(format!("{name}: circuit, interpreted"), |b| {
            b.iter(|| circuit.eval_planes(black_box(&planes))[0])
        });
        g.bench_function(format!("{name}: 64 table lookups"), |b| {
            let mut r = 0u64;
            b.iter(|| {
                let mut acc = 0u32;
                for &i in &valid {
                    r = r.wrapping_add(0x9e3779b97f4a7c15);
                    acc ^= rules.pick_with(lookups[k], black_box(i), r);
                }
                acc
            })
        });
    }
    g.finish();
}

criterion_group!(
    benches,
    gas_update,
    pile_grains,
    lookup,
    random_planes,
    circuits
);
criterion_main!(benches);
