//! `gmlg bench`: the standard workloads, median/min/max over repetitions, and the C yardstick
//! of `../shared/baseline/` built and run in the same process run for ratios.

use crate::error::{ErrorKind, GmlgError};
use crate::experiments::pile::{Pile, PileConfig};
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
/// stationary mass at p_mu = 0.34 (about 7 000 grains at L = 48, docs/CALIBRATION.md),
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
    let key = crate::engine::rng::Key::new(1, 0, crate::engine::rng::Stage::Node);
    let mut v: Vec<f64> = (0..reps)
        .map(|_| {
            let t = Instant::now();
            let mut acc = 0u32;
            let rounds = 2000;
            for _ in 0..rounds {
                for (c, &i) in valid.iter().enumerate() {
                    acc ^= rules.pick(&rules.collision, std::hint::black_box(i), key, c as u64);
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

/// Build the C yardstick in `dir` (once per process): the executable's path. A directory
/// without `fhp.c`, or a gcc that cannot build it here, is an error before any run.
pub fn build_baseline(dir: &Path) -> Result<std::path::PathBuf, GmlgError> {
    let fail = |msg: String| -> GmlgError {
        ErrorKind::Tool {
            tool: "C baseline".into(),
            msg,
        }
        .into()
    };
    if !dir.join("fhp.c").is_file() {
        return Err(GmlgError::input(
            dir,
            "no fhp.c here: not the C yardstick's directory",
        ));
    }
    let exe = std::env::temp_dir().join(format!("gmlg-fhp-{}", std::process::id()));
    if !exe.exists() {
        let out = Command::new("gcc")
            .args(["-O3", "-march=native", "-fopenmp"])
            .arg(dir.join("fhp.c"))
            .arg("-o")
            .arg(&exe)
            .output()
            .map_err(|e| fail(format!("cannot run gcc: {e}")))?;
        if !out.status.success() {
            return Err(fail(format!(
                "gcc failed: {}",
                String::from_utf8_lossy(&out.stderr)
            )));
        }
    }
    Ok(exe)
}

/// Run the C yardstick in `dir` as `variant` on an n×n lattice: MSUPS median/min/max.
pub fn baseline(
    dir: &Path,
    variant: &str,
    n: usize,
    threads: usize,
    reps: usize,
) -> Result<Stat, GmlgError> {
    let fail = |msg: String| -> GmlgError {
        ErrorKind::Tool {
            tool: format!("C baseline {variant}"),
            msg,
        }
        .into()
    };
    let exe = build_baseline(dir)?;
    let out = Command::new(&exe)
        .args([
            variant,
            &n.to_string(),
            &n.to_string(),
            &threads.to_string(),
            &reps.to_string(),
        ])
        .output()
        .map_err(|e| fail(format!("cannot run the baseline: {e}")))?;
    let text = String::from_utf8_lossy(&out.stdout);
    let line = text
        .lines()
        .find(|l| l.contains("MSUPS"))
        .ok_or_else(|| fail(format!("no MSUPS line in: {text}")))?;
    let get = |k: &str| -> Option<f64> {
        line.split_whitespace()
            .find_map(|t| t.strip_prefix(k))
            .and_then(|v| v.parse().ok())
    };
    match (get("median="), get("min="), get("max=")) {
        (Some(median), Some(min), Some(max)) => Ok(Stat { median, min, max }),
        _ => Err(fail(format!("cannot read: {line}"))),
    }
}

/// What the standard benchmark runs.
#[derive(Clone, Debug)]
pub struct BenchOptions {
    /// Repetitions per workload.
    pub reps: usize,
    /// Include the 4096² gas (~100 MB, a minute).
    pub large: bool,
    /// The C yardstick's directory, to build and run beside.
    pub baseline: Option<std::path::PathBuf>,
}

/// The standard benchmark's rows, the ratios between them and a line for each ratio.
#[derive(Clone, Debug, serde::Serialize)]
pub struct BenchReport {
    pub rows: Vec<BenchRow>,
    pub ratios: serde_json::Map<String, serde_json::Value>,
    #[serde(skip)]
    pub lines: Vec<String>,
}

/// Run every standard workload, reporting each row as it is measured.
pub fn run_standard(
    o: &BenchOptions,
    on_row: &dyn Fn(&BenchRow),
) -> Result<BenchReport, GmlgError> {
    // The yardstick is built first: a missing or unbuildable one fails before the long runs.
    if let Some(dir) = &o.baseline {
        build_baseline(dir)?;
    }
    let mut rows: Vec<BenchRow> = Vec::new();
    let push = |rows: &mut Vec<BenchRow>, w: String, unit: &str, t: usize, v: Stat| {
        let r = BenchRow {
            workload: w,
            unit: unit.into(),
            threads: t,
            value: v,
        };
        on_row(&r);
        rows.push(r);
    };
    for (n, steps) in [(256usize, 200u64), (1024, 20)] {
        for t in [1, 2] {
            push(
                &mut rows,
                format!("gas {n}x{n} full update"),
                "MSUPS",
                t,
                gas_msups(n, t, o.reps, steps, true),
            );
        }
    }
    if crate::engine::step::simd_available() {
        push(
            &mut rows,
            "gas 1024x1024 scalar (--no-simd)".into(),
            "MSUPS",
            1,
            gas_msups(1024, 1, o.reps, 20, false),
        );
    }
    let rss_before = peak_rss_kb();
    if o.large {
        for t in [1, 2] {
            push(
                &mut rows,
                "gas 4096x4096 full update".into(),
                "MSUPS",
                t,
                gas_msups(4096, t, o.reps.min(3), 2, true),
            );
        }
    }
    let rss = peak_rss_kb();
    for t in [1, 2] {
        push(
            &mut rows,
            "stream copy 64 MiB".into(),
            "GB/s",
            t,
            stream_copy_gbs(64 << 20, t, o.reps),
        );
    }
    push(
        &mut rows,
        "collision table lookup".into(),
        "Mlookups/s",
        1,
        lookup_mps(o.reps),
    );
    for l in [24usize, 48, 80] {
        let (act, full) = pile_gps(l, pile_warm_grains(l), 300, o.reps.min(3));
        push(
            &mut rows,
            format!("pile L={l} active region"),
            "grains/s",
            1,
            act,
        );
        push(
            &mut rows,
            format!("pile L={l} full updates"),
            "grains/s",
            1,
            full,
        );
    }
    if let Some(dir) = &o.baseline {
        for v in ["tp", "naive"] {
            for t in [1, 2] {
                let s = baseline(dir, v, 1024, t, o.reps)?;
                push(
                    &mut rows,
                    format!("C baseline {v} 1024x1024"),
                    "MSUPS",
                    t,
                    s,
                );
            }
        }
    }
    let (ratios, lines) = ratios(&rows, rss_before, rss);
    Ok(BenchReport {
        rows,
        ratios,
        lines,
    })
}

/// The ratios of the rows that have a target (vs the C kernel, 2 threads vs 1, bandwidth,
/// active region vs full updates) and the peak memory, each with a line for the reader.
fn ratios(
    rows: &[BenchRow],
    rss_before: Option<u64>,
    rss: Option<u64>,
) -> (serde_json::Map<String, serde_json::Value>, Vec<String>) {
    let get = |w: &str, t: usize| {
        rows.iter()
            .find(|r| r.workload == w && r.threads == t)
            .map(|r| r.value.median)
    };
    let mut ratios = serde_json::Map::new();
    let mut lines = Vec::new();
    let ours1 = get("gas 1024x1024 full update", 1);
    let ours2 = get("gas 1024x1024 full update", 2);
    if let (Some(o), Some(c)) = (ours1, get("C baseline tp 1024x1024", 1)) {
        ratios.insert("gas1024_vs_c_tp_1thread".into(), (o / c).into());
        lines.push(format!(
            "1024² 1 thread vs C tp: {:.3}× (target ≥ 1.0)",
            o / c
        ));
    }
    if let (Some(o), Some(s)) = (ours1, get("gas 1024x1024 scalar (--no-simd)", 1)) {
        ratios.insert("gas1024_avx512_vs_scalar".into(), (o / s).into());
        lines.push(format!(
            "1024² 1 thread, AVX-512 passes vs scalar: {:.2}×",
            o / s
        ));
    }
    if let (Some(o), Some(c)) = (ours1, get("C baseline naive 1024x1024", 1)) {
        ratios.insert("gas1024_vs_c_naive_1thread".into(), (o / c).into());
        lines.push(format!("1024² 1 thread vs C naive: {:.3}×", o / c));
    }
    if let (Some(o1), Some(o2)) = (ours1, ours2) {
        ratios.insert("gas1024_2threads_vs_1".into(), (o2 / o1).into());
        lines.push(format!(
            "1024² 2 threads vs 1: {:.2}× (target ≥ 1.8)",
            o2 / o1
        ));
    }
    if let (Some(g), Some(bw)) = (
        get("gas 4096x4096 full update", 2),
        get("stream copy 64 MiB", 2),
    ) {
        // State bytes moved per site update: node+hb read, mid written and read, node+hb
        // written, the bulk byte written and read.
        let bytes = 10.0;
        let frac = g * 1e6 * bytes / (bw * 1e9);
        ratios.insert("gas4096_fraction_of_bandwidth".into(), frac.into());
        lines.push(format!("4096² 2 threads: {:.1}% of the copy bandwidth at {bytes} state bytes per site update (target ≥ 50%)", 100.0 * frac));
    }
    if let (Some(a1), Some(f1)) = (
        get("pile L=80 active region", 1),
        get("pile L=80 full updates", 1),
    ) {
        ratios.insert("pile80_active_vs_full".into(), (a1 / f1).into());
        lines.push(format!(
            "pile L=80 active region vs full updates: {:.1}× (target ≥ 20)",
            a1 / f1
        ));
    }
    if let (Some(b), Some(r)) = (rss_before, rss) {
        lines.push(format!(
            "peak RSS {} MB after the 4096² runs ({} MB before)",
            r / 1024,
            b / 1024
        ));
        ratios.insert("peak_rss_kb".into(), r.into());
    }
    (ratios, lines)
}
