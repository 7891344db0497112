//! Criterion benchmarks: the full GMLG update on a gas, and the table lookup alone.

use criterion::{Criterion, black_box, criterion_group, criterion_main};
use gmlg::{Params, Rules, World, step};

fn gas_update(c: &mut Criterion) {
    let rules = Rules::builtin(Params::default()).unwrap();
    for &(n, threads) in &[(256usize, 1usize), (256, 2), (1024, 1), (1024, 2)] {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        let mut w = World::new(n, n, true).unwrap();
        w.fill_random(0.2, 0.05, 1).unwrap();
        c.bench_function(&format!("gas {n}x{n} {threads} thread(s)"), |b| {
            b.iter(|| pool.install(|| step(&mut w, &rules, 1)))
        });
    }
}

fn lookup(c: &mut Criterion) {
    let rules = Rules::builtin(Params::default()).unwrap();
    let mut rng = gmlg::rng::stream(1, 0, 0, 0);
    let valid: Vec<usize> = (0..8192)
        .filter(|&i| rules.collision.entries[i] != u32::MAX)
        .collect();
    c.bench_function("collision lookup x1024", |b| {
        b.iter(|| {
            let mut acc = 0u32;
            for &i in valid.iter().take(1024) {
                acc ^= rules.pick(&rules.collision, black_box(i), &mut rng);
            }
            acc
        })
    });
}

criterion_group!(benches, gas_update, lookup);
criterion_main!(benches);
