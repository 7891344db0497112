//! `gmlg bench`: the standard workloads, median/min/max over repetitions, and the C yardstick
//! of `../shared/baseline/` built and run in the same process run for ratios.

use crate::pile::{Pile, PileConfig};
use crate::{Params, Rules, World};
use std::path::Path;
use std::process::Command;
use std::time::Instant;

/// Median, min and max of a set of figures.
#[derive(Clone, Debug, serde::Serialize)]
pub struct Stat {
    pub median: f64,
    pub min: f64,
    pub max: f64,
}

impl Stat {
    pub fn of(v: &mut [f64]) -> Stat {
        v.sort_by(|a, b| a.partial_cmp(b).unwrap_or(std::cmp::Ordering::Equal));
        let n = v.len();
        let median = if n % 2 == 1 {
            v[n / 2]
        } else {
            0.5 * (v[n / 2 - 1] + v[n / 2])
        };
        Stat {
            median,
            min: v[0],
            max: v[n - 1],
        }
    }
}

#[derive(Clone, Debug, serde::Serialize)]
pub struct BenchRow {
    pub workload: String,
    pub unit: String,
    pub threads: usize,
    pub value: Stat,
}

fn pool(n: usize) -> rayon::ThreadPool {
    rayon::ThreadPoolBuilder::new()
        .num_threads(n)
        .build()
        .expect("pool")
}

/// The parameters of the gas and lookup workloads: fixed (p_g = 0.1, the default when the
/// README's numbers were measured), so that results stay comparable when defaults change.
const GAS_PARAMS: Params = Params {
    p_k: 0.5,
    p_mu: 0.5,
    p_g: 0.1,
};

/// Full GMLG update of a periodic gas (all rule families on), million site updates per second;
/// `simd`: with the AVX-512 passes where the CPU has them (`Stepper::simd`), else the scalar
/// stages alone (the same result).
pub fn gas_msups(n: usize, threads: usize, reps: usize, steps: u64, simd: bool) -> Stat {
    let rules = Rules::builtin(GAS_PARAMS).expect("rules");
    let mut w = World::new(n, n, true).expect("world");
    w.fill_random(0.2, 0.05, 1).expect("fill");
    let mut stepper = crate::Stepper::new();
    stepper.simd = simd;
    let p = pool(threads);
    p.install(|| stepper.step(&mut w, &rules, 1));
    let mut v: Vec<f64> = (0..reps)
        .map(|_| {
            let t = Instant::now();
            p.install(|| {
                for _ in 0..steps {
                    stepper.step(&mut w, &rules, 1);
                }
            });
            (n * n) as f64 * steps as f64 / t.elapsed().as_secs_f64() / 1e6
        })
        .collect();
    Stat::of(&mut v)
}

/// Grains a bench pile of size L is warmed with before it is measured: 3·L², about its
/// stationary mass at p_mu = 0.34 (7 052 grains at L = 48 in `docs/CALIBRATION.md`, round 3),
/// so that the measured grains fall on a grown, quasi-static pile and set off its avalanches.
pub fn pile_warm_grains(size: usize) -> u64 {
    3 * (size * size) as u64
}

/// Quasi-static pile, grains per second, with active-region updating and with full updates:
/// one pile is warmed with `warm` grains (active region; both modes give the same state), then
/// each repetition drops the same `grains` grains on a copy of it in each mode.
pub fn pile_gps(size: usize, warm: u64, grains: u64, reps: usize) -> (Stat, Stat) {
    let rules = Rules::builtin(Params {
        p_k: 0.5,
        p_mu: 0.34,
        p_g: 0.1,
    })
    .expect("rules");
    let mut p = Pile::new(PileConfig::new(size, 1)).expect("pile");
    for _ in 0..warm {
        let _ = p.drop_grain(&rules);
    }
    let run = |active: bool| {
        let mut v: Vec<f64> = (0..reps)
            .map(|_| {
                let mut q = p.clone();
                q.set_active_region(active);
                let t = Instant::now();
                for _ in 0..grains {
                    let _ = q.drop_grain(&rules);
                }
                grains as f64 / t.elapsed().as_secs_f64()
            })
            .collect();
        Stat::of(&mut v)
    };
    (run(true), run(false))
}

/// The table lookup alone: million collision-table picks per second.
pub fn lookup_mps(reps: usize) -> Stat {
    let rules = Rules::builtin(GAS_PARAMS).expect("rules");
    let valid: Vec<usize> = (0..8192)
        .filter(|&i| rules.collision.entries[i] != u32::MAX)
        .collect();
    let mut rng = crate::engine::rng::stream(1, 0, 0, 0);
    let mut v: Vec<f64> = (0..reps)
        .map(|_| {
            let t = Instant::now();
            let mut acc = 0u32;
            let rounds = 2000;
            for _ in 0..rounds {
                for &i in &valid {
                    acc ^= rules.pick(&rules.collision, std::hint::black_box(i), &mut rng);
                }
            }
            std::hint::black_box(acc);
            (rounds * valid.len()) as f64 / t.elapsed().as_secs_f64() / 1e6
        })
        .collect();
    Stat::of(&mut v)
}

/// A STREAM-style copy of `bytes` bytes: GB/s.
pub fn stream_copy_gbs(bytes: usize, threads: usize, reps: usize) -> Stat {
    use rayon::prelude::*;
    let a = vec![1u8; bytes];
    let mut b = vec![0u8; bytes];
    let p = pool(threads);
    let chunk = bytes.div_ceil(threads * 8).max(1 << 16);
    let mut v: Vec<f64> = (0..reps)
        .map(|_| {
            let t = Instant::now();
            p.install(|| {
                b.par_chunks_mut(chunk)
                    .zip(a.par_chunks(chunk))
                    .for_each(|(d, s)| d.copy_from_slice(s))
            });
            2.0 * bytes as f64 / t.elapsed().as_secs_f64() / 1e9
        })
        .collect();
    std::hint::black_box(&b);
    Stat::of(&mut v)
}

/// Peak resident set size of this process (kB), from /proc.
pub fn peak_rss_kb() -> Option<u64> {
    let s = std::fs::read_to_string("/proc/self/status").ok()?;
    s.lines()
        .find(|l| l.starts_with("VmHWM:"))?
        .split_whitespace()
        .nth(1)?
        .parse()
        .ok()
}

/// Build the C yardstick in `dir` and run `variant` on an n×n lattice: MSUPS median/min/max.
pub fn baseline(
    dir: &Path,
    variant: &str,
    n: usize,
    threads: usize,
    reps: usize,
) -> Result<Stat, String> {
    let exe = std::env::temp_dir().join(format!("gmlg-fhp-{}", std::process::id()));
    if !exe.exists() {
        let out = Command::new("gcc")
            .args(["-O3", "-march=native", "-fopenmp"])
            .arg(dir.join("fhp.c"))
            .arg("-o")
            .arg(&exe)
            .output()
            .map_err(|e| format!("cannot run gcc: {e}"))?;
        if !out.status.success() {
            return Err(format!(
                "gcc failed: {}",
                String::from_utf8_lossy(&out.stderr)
            ));
        }
    }
    let out = Command::new(&exe)
        .args([
            variant,
            &n.to_string(),
            &n.to_string(),
            &threads.to_string(),
            &reps.to_string(),
        ])
        .output()
        .map_err(|e| format!("cannot run the baseline: {e}"))?;
    let text = String::from_utf8_lossy(&out.stdout);
    let line = text
        .lines()
        .find(|l| l.contains("MSUPS"))
        .ok_or_else(|| format!("no MSUPS line in: {text}"))?;
    let get = |k: &str| -> Option<f64> {
        line.split_whitespace()
            .find_map(|t| t.strip_prefix(k))
            .and_then(|v| v.parse().ok())
    };
    match (get("median="), get("min="), get("max=")) {
        (Some(median), Some(min), Some(max)) => Ok(Stat { median, min, max }),
        _ => Err(format!("cannot read: {line}")),
    }
}
