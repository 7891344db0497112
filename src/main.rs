//! The `gmlg` command line.

use anyhow::{Context, Result};
use clap::{Args, Parser, Subcommand};
use gmlg::{Params, Rules, World};
use std::path::PathBuf;
use std::time::Instant;

mod analyze_cli;
mod record_cli;
mod reproduce_cli;
mod rules_cli;
mod sweep_cli;

#[derive(Parser)]
#[command(
    name = "gmlg",
    version,
    about = "Granular Media Lattice Gas: table-driven lattice gas for granular piles and avalanches"
)]
#[command(
    long_about = "Granular Media Lattice Gas (Károlyi & Kertész): grains on a triangular lattice move, collide \
with restitution p_k, stick by friction p_mu and fall under gravity p_g. The rules live in rules/*.rules; \
build.rs expands them into 128-state tables. Every simulation command takes --rules DIR to use an edited \
rule set without rebuilding."
)]
struct Cli {
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Subcommand)]
enum Cmd {
    /// Fill a box with a random gas and run it: conserved quantities, state hash, throughput.
    Gas(GasArgs),
    /// The half-pile avalanche experiment: grains dropped one by one near the closed wall.
    Pile(PileArgs),
    /// Steady filling of a closed silo: angle of repose and of marginal stability.
    Silo(SiloArgs),
    /// Run the calibration gates on a rule set: G1–G3 of MODEL.md §10 on half-piles (does it make a pile like the paper's?), G4 on the silo of V1 (the angle of repose vs p_mu).
    Gates(GatesArgs),
    /// Reproduce the paper's results V1–V7: run every experiment, analyse, write report.md.
    Reproduce(reproduce_cli::ReproduceArgs),
    /// Benchmark the standard workloads (median, min, max), optionally against the C yardstick.
    Bench(BenchArgs),
    /// Check, show and inspect rule sets.
    #[command(subcommand)]
    Rules(rules_cli::RulesCmd),
    /// Ensembles: plan a sweep of runs, run it here or as a Slurm job array, merge the results.
    #[command(subcommand)]
    Sweep(sweep_cli::SweepCmd),
    /// Analyse pile, silo and merged sweep outputs: densities, fits, spectra, the paper's figures.
    Analyze(analyze_cli::AnalyzeArgs),
    /// Read a recording (`--record FILE.mcap`): summary, exact replay check, PNG frames, Rerun.
    Replay(record_cli::ReplayArgs),
}

#[derive(Args, Clone)]
pub(crate) struct ParamArgs {
    /// Restitution p_k: probability that a collision is elastic.
    #[arg(long = "pk", default_value_t = 0.5)]
    pub(crate) p_k: f64,
    /// Friction p_mu: probability that a mover arriving at a bulk node stops.
    #[arg(long = "pmu", default_value_t = 0.5)]
    pub(crate) p_mu: f64,
    /// Gravity p_g: probability of a gravity move per update.
    #[arg(long = "pg", default_value_t = gmlg::engine::rules::DEFAULT_P_G)]
    pub(crate) p_g: f64,
    /// Use the rule set in DIR (expanded and validated at run time) instead of the built-in tables.
    #[arg(long)]
    pub(crate) rules: Option<PathBuf>,
}

impl ParamArgs {
    fn params(&self) -> Params {
        Params {
            p_k: self.p_k,
            p_mu: self.p_mu,
            p_g: self.p_g,
        }
    }
    fn check(&self) -> Result<(), String> {
        for (flag, v) in [("--pk", self.p_k), ("--pmu", self.p_mu), ("--pg", self.p_g)] {
            check_probability(flag, v)?;
        }
        Ok(())
    }
}

/// `flag v` must be a probability (NaN is not).
pub(crate) fn check_probability(flag: &str, v: f64) -> Result<(), String> {
    if (0.0..=1.0).contains(&v) {
        Ok(())
    } else {
        Err(format!("{flag} {v}: a probability must lie in [0, 1]"))
    }
}

#[derive(Args)]
struct GasArgs {
    /// Columns of the lattice.
    #[arg(long, default_value_t = 256)]
    width: usize,
    /// Rows of the lattice.
    #[arg(long, default_value_t = 256)]
    height: usize,
    /// Probability that each of a node's seven slots (six movers, the centre) holds a particle.
    #[arg(long, default_value_t = 0.2)]
    density: f64,
    /// Probability of a rest particle on each half-bond the exclusion rule leaves free.
    #[arg(long, default_value_t = 0.0)]
    rest_density: f64,
    /// Updates to run.
    #[arg(long, default_value_t = 200)]
    steps: u64,
    /// Seed of every random stream.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Worker threads (results do not depend on it). Default: all cores.
    #[arg(long)]
    threads: Option<usize>,
    /// Periodic in both directions (no walls).
    #[arg(long, conflicts_with = "closed")]
    periodic: bool,
    /// Closed box with solid walls, floor and ceiling (the default).
    #[arg(long)]
    closed: bool,
    /// Print one JSON object instead of text.
    #[arg(long)]
    json: bool,
    /// Print the time spent in each stage of the update.
    #[arg(long)]
    profile: bool,
    /// Use the scalar bond stage even where the CPU has AVX-512 (the result is the same; for
    /// measuring the vector pass against its fallback).
    #[arg(long)]
    no_simd: bool,
    #[command(flatten)]
    params: ParamArgs,
    #[command(flatten)]
    rec: record_cli::RecordArgs,
}

#[derive(Args)]
#[command(
    after_help = "Outputs in --out DIR: grains.csv (one row per grain after warm-up: grain, mass, lifetime, \
outflow, dissipated, potential, peak_movers, capped, lifetime_contact = lifetime minus the grain's free fall before \
it first disturbed the pile), run.json (parameters, seed, rules hash, version, totals, \
throughput), pile.png (the final pile). A checkpoint.json is written atomically every --checkpoint-every seconds and \
on Ctrl-C; `gmlg pile --resume DIR` continues and gives exactly the grains.csv of an uninterrupted run."
)]
struct PileArgs {
    /// L: support columns (the box also has a wall column and a sink column).
    #[arg(long, default_value_t = 24)]
    size: usize,
    /// Grains to measure after the warm-up.
    #[arg(long, default_value_t = 2000)]
    grains: u64,
    /// Warm-up before measuring: a number of grains, or `auto` (the criterion below).
    #[arg(long, default_value = "auto", long_help = format!("Warm-up before measuring: a number of grains, or `auto`: {}.", gmlg::driver::AUTO_CRITERION))]
    warmup: String,
    /// Cap K on updates per grain; a grain that hits it is flagged in grains.csv and counted in run.json.
    #[arg(long, default_value_t = 100_000)]
    max_updates_per_grain: u64,
    /// Seed of every random stream.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Worker threads (results do not depend on it; small piles run fastest on 1).
    #[arg(long, default_value_t = 1)]
    threads: usize,
    /// Output directory.
    #[arg(long, default_value = "pile-out")]
    out: PathBuf,
    /// Overwrite an existing output directory.
    #[arg(long)]
    force: bool,
    /// Continue the interrupted run in DIR (all other settings come from its checkpoint).
    #[arg(long, value_name = "DIR")]
    resume: Option<PathBuf>,
    /// Seconds between checkpoints.
    #[arg(long, default_value_t = 180)]
    checkpoint_every: u64,
    /// Update the whole lattice every time instead of only the active region (identical
    /// results, much slower; for benchmarks and checks).
    #[arg(long)]
    full_updates: bool,
    /// No progress bar.
    #[arg(long)]
    quiet: bool,
    #[command(flatten)]
    params: ParamArgs,
    #[command(flatten)]
    rec: record_cli::RecordArgs,
}

#[derive(Args)]
struct SiloArgs {
    /// Interior columns of the silo.
    #[arg(long, default_value_t = gmlg::reproduce::SILO_FULL.0)]
    width: usize,
    /// Grains to pour (the defaults are V1's protocol in `gmlg reproduce --full`).
    #[arg(long, default_value_t = gmlg::reproduce::SILO_FULL.1)]
    grains: u64,
    /// Updates between two poured grains.
    #[arg(long, default_value_t = 10)]
    interval: u64,
    /// Grains between slope measurements.
    #[arg(long, default_value_t = 10)]
    sample_every: u64,
    /// Rows added above the default box (1.5·W + 14 rows, room for a 60° heap against the
    /// wall): with enough of them the surface spans the silo and rises (steady filling); 0
    /// measures the heap in the bare box, which at high friction is still steepening when
    /// the box is full.
    #[arg(long, default_value_t = gmlg::reproduce::SILO_FULL.2)]
    extra_rows: usize,
    #[arg(long, default_value_t = 1)]
    seed: u64,
    #[arg(long, default_value_t = 1)]
    threads: usize,
    /// Output directory (slope.csv, angle.json, silo.png).
    #[arg(long, default_value = "silo-out")]
    out: PathBuf,
    #[arg(long)]
    force: bool,
    #[arg(long)]
    quiet: bool,
    #[command(flatten)]
    params: ParamArgs,
    #[command(flatten)]
    rec: record_cli::RecordArgs,
}

#[derive(Args)]
#[command(
    after_help = "Workloads: the full GMLG update (every rule family on) of a periodic gas at 256², 1024² and 4096² \
nodes on 1 and 2 threads (MSUPS = million site updates per second); the quasi-static pile at L = 24, 48, 80 in grains \
per second with active-region updating and with full updates (one pile warmed with 3·L² grains, about its \
stationary mass, then the same 300 grains dropped on a copy of it in each mode); the collision table lookup alone; a STREAM-style copy \
for the memory-bandwidth limit. With --baseline DIR (here ../shared/baseline) the C kernel fhp.c is built with gcc and \
its `tp` and `naive` variants run on the same 1024² lattice in the same run, and our figures are printed as ratios."
)]
struct BenchArgs {
    /// Directory of the C yardstick (fhp.c) to build and compare with.
    #[arg(long)]
    baseline: Option<PathBuf>,
    /// Repetitions per workload.
    #[arg(long, default_value_t = 5)]
    reps: usize,
    /// Skip the 4096² gas (it needs ~100 MB and a minute).
    #[arg(long)]
    no_large: bool,
    /// Print JSON.
    #[arg(long)]
    json: bool,
}

#[derive(Args)]
#[command(
    after_help = "G1: a stationary half-pile for every p_mu (no tower reaching the drop zone, no flat layer with a mean \
angle below 15°, and no grain whose avalanche runs into the cap of 20 000 updates: the `capped` column counts them, warm-up \
included). G2: mean surface angle ≥ 30° at every p_mu, rising with p_mu (within 1°), and the marginal-stability \
spread (mean pre-avalanche slope minus mean slope) growing with p_mu the same way (within 1°, larger at the highest p_mu than at the lowest). G3 (L ≥ 40): largest \
droplet ≥ 5% of the mean pile mass, CV of the outflow per grain ≥ 2, at least 3 such large droplets with intervals of CV < 1 (judge it with `--grains 10000`: the L = 48 events come every ~2 000 grains). G4 (V1, as `gmlg reproduce` judges it): the closed silo filled next to its left wall in steady filling, mean angle of repose ≥ 30° at every p_mu (as printed, to 0.1°), rising (within 1°), and the gap to marginal stability growing with p_mu (within 1° from one p_mu to the next) and larger at p_mu 0.9 than at 0.1 (at the last `--silo-pmu` value than at the first). Its `drift` column is how much the slope still rose between the first and last third of a silo's measured samples: above 2° the detail notes a filling transient (not part of the verdict). Angles are slopes of the surface's flank, from its highest column to the far side: least squares for the half-piles (measured at rest), the Theil–Sen median of pairwise slopes for the silo (measured while it is poured, with a filling front on its surface)."
)]
struct GatesArgs {
    /// A small run (L = 24, p_mu 0.2/0.5/0.8, warm-up to stationarity then 1500 grains; one silo run per p_mu for G4): ~10 s; G3 is not judged.
    #[arg(long)]
    quick: bool,
    /// Sizes L (comma-separated); default 24,48 (quick: 24).
    #[arg(long, value_delimiter = ',')]
    sizes: Option<Vec<usize>>,
    /// Friction values (comma-separated); default 0.2,0.35,0.5,0.65,0.8 (quick: 0.2,0.5,0.8).
    #[arg(long, value_delimiter = ',')]
    pmu: Option<Vec<f64>>,
    /// Grains measured per run (after the warm-up).
    #[arg(long)]
    grains: Option<u64>,
    /// Most warm-up grains per run (the warm-up ends as soon as the pile is stationary by the
    /// `gmlg pile --warmup auto` criterion; a run that never is fails G1); default: the
    /// criterion's own bound.
    #[arg(long)]
    warmup: Option<u64>,
    #[arg(long = "pk", default_value_t = 0.5)]
    p_k: f64,
    #[arg(long = "pg", default_value_t = gmlg::engine::rules::DEFAULT_P_G)]
    p_g: f64,
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Only the silo gate G4 (no half-piles, G1–G3 not judged): V1 in half a minute.
    #[arg(long, conflicts_with_all = ["sizes", "quick"])]
    silo_only: bool,
    /// Silo runs per p_mu for G4, the angle of repose of V1 (the silo of `gmlg reproduce
    /// --full`: steady filling of a W = 40 silo, 12 000 grains, p_mu 0.1/0.3/0.5/0.7/0.9;
    /// ~10 s per run); default 3 (quick: 1); 0 skips G4.
    #[arg(long)]
    silo_runs: Option<u32>,
    /// Interior width of G4's silo.
    #[arg(long, default_value_t = gmlg::reproduce::SILO_FULL.0)]
    silo_width: usize,
    /// Grains poured per G4 silo run.
    #[arg(long, default_value_t = gmlg::reproduce::SILO_FULL.1)]
    silo_grains: u64,
    /// G4's friction values, comma-separated, rising (default V1's 0.1,0.3,0.5,0.7,0.9; the
    /// gap must grow from each value to the next, within 1°, and end above where it began).
    #[arg(long, value_delimiter = ',')]
    silo_pmu: Option<Vec<f64>>,
    /// Rows added above the box of G4's silo (see `gmlg silo --extra-rows`), so that the
    /// surface spans the silo and rises: steady filling, the paper's method. 0 with
    /// `--silo-grains 3000` is the bare box's heap of rounds 9–10 (still steepening at high
    /// friction).
    #[arg(long, default_value_t = gmlg::reproduce::SILO_FULL.2)]
    silo_extra_rows: usize,
    /// Rule directory to judge (default: the built-in rules).
    #[arg(long)]
    rules: Option<PathBuf>,
    /// Worker threads (runs are independent and go in parallel).
    #[arg(long)]
    threads: Option<usize>,
    /// Print JSON instead of the table.
    #[arg(long)]
    json: bool,
}

/// A one-line usage error with exit code 2.
pub(crate) fn usage(msg: impl std::fmt::Display) -> ! {
    eprintln!("error: {msg}");
    std::process::exit(2);
}

fn pool(threads: Option<usize>) -> rayon::ThreadPool {
    let n = threads.unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()));
    rayon::ThreadPoolBuilder::new()
        .num_threads(n)
        .build()
        .expect("thread pool")
}

pub(crate) fn load_rules(p: &ParamArgs) -> Result<Rules> {
    if let Err(m) = p.check() {
        usage(m);
    }
    match Rules::load(p.rules.as_deref(), p.params()) {
        Ok(r) => Ok(r),
        Err(gmlg::GmlgError::Rules(errs)) => {
            for e in errs {
                eprintln!("{}", e.with_caret());
            }
            std::process::exit(1);
        }
        Err(e) => Err(e.into()),
    }
}

fn gas(a: GasArgs) -> Result<()> {
    if a.threads == Some(0) {
        usage("--threads 0: at least one thread is needed");
    }
    if a.width == 0 || a.height == 0 {
        usage(format!(
            "--width {} --height {}: both must be positive",
            a.width, a.height
        ));
    }
    if !(0.0..=1.0).contains(&a.density) || a.density.is_nan() {
        usage(format!("--density {}: must lie in [0, 1]", a.density));
    }
    if !(0.0..=1.0).contains(&a.rest_density) || a.rest_density.is_nan() {
        usage(format!(
            "--rest-density {}: must lie in [0, 1]",
            a.rest_density
        ));
    }
    let rules = load_rules(&a.params)?;
    let made = if a.periodic {
        World::new(a.width, a.height, true)
    } else {
        World::closed_box(a.width, a.height)
    };
    let mut w = match made {
        Ok(w) => w,
        Err(e) => usage(format!("--width {} --height {}: {e}", a.width, a.height)),
    };
    w.fill_random(a.density, a.rest_density, a.seed)
        .context("filling the box")?;
    let mut stepper = gmlg::Stepper::new();
    stepper.simd = !a.no_simd;
    let before = w.totals();
    let threads = a
        .threads
        .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()));
    let mut rec = a.rec.recorder(
        "gas",
        &rules,
        a.params.rules.as_deref(),
        a.seed,
        &w,
        false,
        serde_json::json!({"width": a.width, "height": a.height, "periodic": a.periodic,
            "density": a.density, "rest_density": a.rest_density, "steps": a.steps}),
    )?;
    let stop = record_cli::stop_on_ctrl_c(rec.is_some());
    let p = pool(Some(threads));
    let t = Instant::now();
    p.install(|| {
        use gmlg::record::Observer;
        for _ in 0..a.steps {
            match &mut rec {
                Some(r) => {
                    if stop.load(std::sync::atomic::Ordering::Relaxed) {
                        break;
                    }
                    r.before_step(&w);
                    let st = stepper.step(&mut w, &rules, a.seed);
                    r.after_step(&w, &st);
                }
                None => {
                    stepper.step(&mut w, &rules, a.seed);
                }
            }
        }
    });
    let secs = t.elapsed().as_secs_f64();
    record_cli::finish(rec, a.json)?;
    let after = w.totals();
    let hash = w.state_hash();
    let msups = (a.width * a.height) as f64 * a.steps as f64 / secs.max(1e-12) / 1e6;
    if a.json {
        let j = serde_json::json!({
            "width": a.width, "height": a.height, "periodic": a.periodic, "steps": a.steps, "seed": a.seed,
            "threads": threads, "p_k": a.params.p_k, "p_mu": a.params.p_mu, "p_g": a.params.p_g,
            "rules_hash": format!("{:016x}", rules.set.rules_hash()),
            "mass_initial": before.mass, "mass_final": after.mass + w.outflow,
            "momentum_initial": [before.momentum.0, before.momentum.1],
            "momentum_final": [after.momentum.0, after.momentum.1],
            "kinetic_initial": before.kinetic, "kinetic_final": after.kinetic,
            "potential_initial": before.potential, "potential_final": after.potential,
            "state_hash": format!("{hash:016x}"), "seconds": secs, "msups": msups,
            "profile": if a.profile { serde_json::to_value(stepper.profile)? } else { serde_json::Value::Null },
        });
        println!("{j}");
    } else {
        println!(
            "gmlg gas: {}×{} {} box, {} updates, seed {}, {} thread(s), p_k={} p_mu={} p_g={}",
            a.width,
            a.height,
            if a.periodic { "periodic" } else { "closed" },
            a.steps,
            a.seed,
            threads,
            a.params.p_k,
            a.params.p_mu,
            a.params.p_g
        );
        println!(
            "{:<10} {:>12} {:>20} {:>10} {:>14}",
            "", "mass", "momentum", "kinetic", "potential"
        );
        for (name, t) in [("initial", before), ("final", after)] {
            println!(
                "{:<10} {:>12} {:>20} {:>10} {:>14}",
                name,
                t.mass,
                format!("({}, {})", t.momentum.0, t.momentum.1),
                t.kinetic,
                t.potential
            );
        }
        println!("state hash {hash:016x}");
        println!("throughput {msups:.1} MSUPS ({secs:.3} s)");
        if a.profile {
            let pr = stepper.profile;
            let tot = pr.support + pr.node + pr.bond + pr.sinks;
            let c = pr.counts;
            let sites = (w.width * w.height) as f64 * pr.updates.max(1) as f64;
            let per = |x: u64| x as f64 / sites;
            let work = |l: [u64; 2]| {
                format!(
                    "{:.3} lookups, {:.3} random draws per site update",
                    per(l[0]),
                    per(l[1])
                )
            };
            for (n, v, what) in [
                ("support sweep", pr.support, String::new()),
                (
                    "node rules",
                    pr.node,
                    format!(
                        "friction+collision {}; gravity {}; persistence {:.3} draws; \
                         {:.0} % of the nodes done whole by the AVX-512 pass",
                        work(c.node),
                        work(c.gravity),
                        per(c.persist),
                        100.0 * pr.vector_nodes as f64 / sites
                    ),
                ),
                (
                    "bonds+propagation",
                    pr.bond,
                    format!(
                        "{} ({:.0} % by the AVX-512 pass)",
                        work(c.bond),
                        100.0 * pr.vector_bonds as f64 / c.bond[0].max(1) as f64
                    ),
                ),
                ("sinks", pr.sinks, String::new()),
            ] {
                println!(
                    "  {n:<18} {:>9.3} s {:>5.1} %  {what}",
                    v,
                    100.0 * v / tot.max(1e-12)
                );
            }
            println!("  (gravity runs in the node pass: its time is part of node rules)");
        }
    }
    Ok(())
}

pub(crate) fn bar(total: u64, quiet: bool, unit: &str) -> indicatif::ProgressBar {
    if quiet {
        return indicatif::ProgressBar::hidden();
    }
    let b = if total > 0 {
        indicatif::ProgressBar::new(total)
    } else {
        indicatif::ProgressBar::new_spinner()
    };
    let tmpl = if total > 0 {
        format!(
            "{{prefix}} [{{elapsed_precise}}] {{wide_bar}} {{pos}}/{{len}} {unit} ({{per_sec}}, ETA {{eta}})"
        )
    } else {
        format!("{{prefix}} [{{elapsed_precise}}] {{spinner}} {{pos}} {unit} ({{per_sec}})")
    };
    b.set_style(indicatif::ProgressStyle::with_template(&tmpl).expect("template"));
    b
}

fn pile(a: PileArgs) -> Result<()> {
    use gmlg::driver::*;
    // Recording options are checked before the output directory is touched.
    if let Err(m) = a.rec.selection("pile") {
        usage(m);
    }
    let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    {
        let s = stop.clone();
        let _ = ctrlc::set_handler(move || s.store(true, std::sync::atomic::Ordering::Relaxed));
    }
    let (opts, rules, resume) = if let Some(dir) = &a.resume {
        let c = read_checkpoint(dir).unwrap_or_else(|e| usage(e));
        let state: DriverState = serde_json::from_value(c.driver.clone())
            .unwrap_or_else(|e| usage(format!("checkpoint: {e}")));
        let prev: serde_json::Value = std::fs::read(dir.join("options.json"))
            .ok()
            .and_then(|b| serde_json::from_slice(&b).ok())
            .unwrap_or_else(|| usage(format!("{}: options.json missing", dir.display())));
        let grains = prev["grains"].as_u64().unwrap_or(a.grains);
        let warmup = if prev["warmup"].as_str() == Some("auto") {
            Warmup::Auto
        } else {
            Warmup::Grains(
                prev["warmup"]
                    .as_str()
                    .and_then(|s| s.parse().ok())
                    .unwrap_or(0),
            )
        };
        let rules_dir = prev["rules"].as_str().map(PathBuf::from);
        let pa = ParamArgs {
            p_k: c.params.p_k,
            p_mu: c.params.p_mu,
            p_g: c.params.p_g,
            rules: rules_dir.clone(),
        };
        let rules = load_rules(&pa)?;
        let _ = state;
        let opts = RunOptions {
            cfg: c.cfg.clone(),
            grains,
            warmup,
            out: dir.clone(),
            checkpoint_every: std::time::Duration::from_secs(a.checkpoint_every),
            rules_dir,
            threads: a.threads,
        };
        (opts, rules, Some(c))
    } else {
        let warmup =
            match a.warmup.as_str() {
                "auto" => Warmup::Auto,
                s => Warmup::Grains(s.parse().unwrap_or_else(|_| {
                    usage(format!("--warmup {s}: a number of grains or `auto`"))
                })),
            };
        let mut cfg = gmlg::pile::PileConfig::new(a.size, a.seed);
        cfg.max_updates_per_grain = a.max_updates_per_grain;
        cfg.full_updates = a.full_updates;
        if let Err(e) = cfg.validate() {
            usage(e);
        }
        if a.threads == 0 {
            usage("--threads 0: at least one thread is needed");
        }
        let rules = load_rules(&a.params)?;
        prepare_out_dir(&a.out, a.force).unwrap_or_else(|e| usage(e));
        let opts_json = serde_json::json!({"grains": a.grains, "warmup": a.warmup, "rules": a.params.rules.as_ref().map(|p| p.display().to_string())});
        std::fs::write(a.out.join("options.json"), opts_json.to_string())?;
        let opts = RunOptions {
            cfg,
            grains: a.grains,
            warmup,
            out: a.out.clone(),
            checkpoint_every: std::time::Duration::from_secs(a.checkpoint_every),
            rules_dir: a.params.rules.clone(),
            threads: a.threads,
        };
        (opts, rules, None)
    };
    let warm = bar(
        if let Warmup::Grains(n) = opts.warmup {
            n
        } else {
            0
        },
        a.quiet,
        "grains",
    );
    warm.set_prefix("warm-up");
    let meas = std::sync::Mutex::new(None::<indicatif::ProgressBar>);
    let progress = |done: u64, total: u64, warming: bool| {
        if warming {
            warm.set_position(done);
        } else {
            let mut m = meas.lock().expect("bar");
            let b = m.get_or_insert_with(|| {
                warm.finish_and_clear();
                let b = bar(total, a.quiet, "grains");
                b.set_prefix(format!("L={} measuring", opts.cfg.size));
                b
            });
            b.set_position(done);
        }
    };
    let box_world = gmlg::pile::Pile::new(opts.cfg.clone())?.world;
    let mut rec = a.rec.recorder(
        "pile",
        &rules,
        opts.rules_dir.as_deref(),
        opts.cfg.seed,
        &box_world,
        !opts.cfg.full_updates,
        serde_json::to_value(&opts.cfg)?,
    )?;
    let p = pool(Some(opts.threads));
    let summary = p.install(|| match &mut rec {
        Some(r) => run_pile_observed(&opts, &rules, resume, &stop, &progress, r),
        None => run_pile(&opts, &rules, resume, &stop, &progress),
    });
    record_cli::finish(rec, a.quiet)?;
    if let Some(b) = meas.lock().expect("bar").as_ref() {
        b.finish();
    }
    let summary = match summary {
        Ok(s) => s,
        Err(e) => {
            eprintln!("error: {e}");
            std::process::exit(1);
        }
    };
    if summary.interrupted {
        eprintln!(
            "interrupted: checkpoint written; continue with `gmlg pile --resume {}`",
            opts.out.display()
        );
        std::process::exit(130);
    }
    let capped = summary.grains_capped + summary.warmup_capped;
    if capped > 0 {
        eprintln!(
            "warning: {capped} grain(s) ({} of the warm-up, {} measured) hit the cap of {} updates: their avalanches never came to rest (a self-sustaining fluidized region; docs/CALIBRATION.md, round 10)",
            summary.warmup_capped, summary.grains_capped, summary.max_updates_per_grain
        );
    }
    if !a.quiet {
        println!(
            "L={} {} grains measured after {} warm-up grains: {} capped ({} in the warm-up), outflow {}, final mass {}; {:.1} s, {:.1} grains/s, {:.0} updates/s -> {}",
            summary.size,
            summary.grains_measured,
            summary.warmup_grains,
            summary.grains_capped,
            summary.warmup_capped,
            summary.outflow_measured,
            summary.mass_final,
            summary.wall_seconds,
            summary.grains_per_second,
            summary.updates_per_second,
            opts.out.display()
        );
    }
    Ok(())
}

fn silo(a: SiloArgs) -> Result<()> {
    let mut cfg = gmlg::silo::SiloConfig::new(a.width, a.grains, a.seed);
    cfg.interval = a.interval;
    cfg.sample_every = a.sample_every;
    cfg.extra_rows = a.extra_rows;
    if let Err(e) = cfg.validate() {
        usage(e);
    }
    if a.threads == 0 {
        usage("--threads 0: at least one thread is needed");
    }
    let rules = load_rules(&a.params)?;
    gmlg::driver::prepare_out_dir(&a.out, a.force).unwrap_or_else(|e| usage(e));
    let b = bar(a.grains, a.quiet, "grains");
    b.set_prefix(format!("silo W={}", a.width));
    let t = Instant::now();
    let mut rec = a.rec.recorder(
        "silo",
        &rules,
        a.params.rules.as_deref(),
        a.seed,
        &gmlg::silo::silo_world(&cfg)?,
        !cfg.full_updates,
        serde_json::to_value(&cfg)?,
    )?;
    let stop = record_cli::stop_on_ctrl_c(rec.is_some());
    let (w, samples) = pool(Some(a.threads)).install(|| match &mut rec {
        Some(r) => gmlg::silo::run_silo_observed(&cfg, &rules, &|g| b.set_position(g), &stop, r),
        None => gmlg::silo::run_silo(&cfg, &rules, &|g| b.set_position(g)),
    })?;
    b.finish_and_clear();
    record_cli::finish(rec, a.quiet)?;
    let ang = gmlg::silo::write_outputs(
        &a.out,
        &cfg,
        &rules,
        &w,
        &samples,
        t.elapsed().as_secs_f64(),
    )?;
    match ang {
        Some(g) => println!(
            "silo W={} p_mu={}: angle of repose {:.1} ± {:.1}°, marginal stability {:.1} ± {:.1}° ({} samples) -> {}",
            a.width,
            a.params.p_mu,
            g.angle_of_repose,
            g.repose_uncertainty,
            g.angle_of_marginal_stability,
            g.marginal_uncertainty,
            g.samples_used,
            a.out.display()
        ),
        None => println!(
            "silo: too few slope samples ({}) for an angle; pour more grains",
            samples.len()
        ),
    }
    Ok(())
}

fn gates(a: GatesArgs) -> Result<()> {
    let mut c = if a.quick {
        gmlg::gates::GateConfig::quick()
    } else {
        gmlg::gates::GateConfig::standard()
    };
    if let Some(s) = a.sizes {
        c.sizes = s;
    }
    if let Some(m) = a.pmu {
        c.p_mu = m;
    }
    if let Some(g) = a.grains {
        c.grains = g;
    }
    if let Some(w) = a.warmup {
        c.warmup = Some(w);
    }
    c.p_k = a.p_k;
    c.p_g = a.p_g;
    c.seed = a.seed;
    if let Some(s) = c.silo.as_mut() {
        s.runs = a.silo_runs.unwrap_or(s.runs);
        s.width = a.silo_width;
        s.grains = a.silo_grains;
        s.extra_rows = a.silo_extra_rows;
        if let Some(m) = &a.silo_pmu {
            s.p_mu = m.clone();
        }
    }
    if let Some(m) = &a.silo_pmu {
        if m.len() < 2 {
            usage("--silo-pmu: G4 needs at least two friction values");
        }
        for &x in m {
            check_probability("--silo-pmu", x).unwrap_or_else(|e| usage(e));
        }
        if m.windows(2).any(|w| w[1] <= w[0]) {
            usage("--silo-pmu: the values must rise");
        }
    }
    if a.silo_only {
        c.sizes.clear();
        if a.silo_runs == Some(0) {
            usage("--silo-only with --silo-runs 0 runs nothing");
        }
    }
    if c.silo.as_ref().is_some_and(|s| s.runs == 0) {
        c.silo = None;
    }
    if let Some(s) = &c.silo
        && let Err(e) = s.config(c.seed).validate()
    {
        // The silo's own message names `silo`'s flags; here they are the `--silo-…` ones.
        let e = e
            .to_string()
            .replace("--width", "--silo-width")
            .replace("--grains", "--silo-grains");
        usage(format!("G4's silo: {e}"));
    }
    let pa = ParamArgs {
        p_k: a.p_k,
        p_mu: 0.5,
        p_g: a.p_g,
        rules: a.rules.clone(),
    };
    for &m in &c.p_mu {
        check_probability("--pmu", m).unwrap_or_else(|e| usage(e));
    }
    if c.sizes.iter().any(|&l| l < 4) {
        usage("--sizes: every L must be at least 4");
    }
    let rules = load_rules(&pa)?;
    let b = bar(c.jobs(), a.json, "runs");
    b.set_prefix("gates");
    let t = Instant::now();
    let report =
        pool(a.threads).install(|| gmlg::gates::run_gates(&rules.set, &c, &|| b.inc(1)))?;
    b.finish_and_clear();
    let (runs, gates) = (&report.runs, &report.gates);
    if a.json {
        println!(
            "{}",
            serde_json::json!({"config": c, "runs": runs, "silo": report.silo, "gates": gates, "rules_hash": format!("{:016x}", rules.set.rules_hash()), "seconds": t.elapsed().as_secs_f64()})
        );
        return Ok(());
    }
    println!(
        "gmlg gates on {} (rules hash {:016x}), p_k={} p_g={}, {:.0} s",
        a.rules
            .as_ref()
            .map_or("built-in rules".to_string(), |p| p.display().to_string()),
        rules.set.rules_hash(),
        c.p_k,
        c.p_g,
        t.elapsed().as_secs_f64()
    );
    if !runs.is_empty() {
        println!(
            "half-piles (G1–G3): warm-up {} + {} grains per run",
            c.warmup.map_or(
                "to stationarity (`--warmup auto`)".to_string(),
                |w| format!("to stationarity, at most {w}")
            ),
            c.grains,
        );
        println!(
            "{:>4} {:>5} {:>6} {:>7} {:>7} {:>8} {:>7} {:>8} {:>7} {:>6} {:>6} {:>7} {:>6}",
            "L",
            "p_mu",
            "shape",
            "warmup",
            "angle",
            "marginal",
            "spread",
            "mass",
            "max M",
            "CV(M)",
            "large",
            "mean T",
            "capped"
        );
        for r in runs {
            println!(
                "{:>4} {:>5} {:>6} {:>6}{} {:>7.1} {:>8.1} {:>7.1} {:>8.0} {:>7} {:>6.1} {:>6} {:>7.1} {:>6}",
                r.size,
                r.p_mu,
                r.shape,
                r.warmup_grains,
                if r.stationary { " " } else { "!" },
                r.angle,
                r.marginal,
                r.spread,
                r.mean_mass,
                r.max_outflow,
                r.outflow_cv,
                r.large_events,
                r.mean_lifetime,
                r.capped
            );
        }
    }
    if let Some(s) = &c.silo {
        println!(
            "silo (G4): W = {}, {} grains, {} run(s) per p_mu{}",
            s.width,
            s.grains,
            s.runs,
            if s.extra_rows > 0 {
                format!(", {} extra rows", s.extra_rows)
            } else {
                String::new()
            }
        );
        println!(
            "{:>5} {:>7} {:>8} {:>6} {:>9} {:>6}",
            "p_mu", "repose", "marginal", "gap", "repose sd", "drift"
        );
        for r in &report.silo {
            println!(
                "{:>5} {:>7.1} {:>8.1} {:>6.1} {:>9} {:>+6.1}",
                r.p_mu,
                r.repose,
                r.marginal,
                r.gap,
                if r.repose_sd.is_nan() {
                    "–".to_string()
                } else {
                    format!("{:.1}", r.repose_sd)
                },
                r.drift
            );
        }
    }
    for g in gates {
        println!(
            "{} {}: {}",
            if g.pass { "PASS" } else { "FAIL" },
            g.name,
            g.detail
        );
    }
    Ok(())
}

fn main() -> Result<()> {
    // Behave like a Unix tool when the reader goes away (`gmlg rules dump | head`): end
    // quietly instead of panicking on a broken pipe.
    #[cfg(unix)]
    // SAFETY: restoring the default disposition of SIGPIPE before any thread exists.
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
    let cli = Cli::parse();
    match cli.cmd {
        Cmd::Gas(a) => gas(a),
        Cmd::Pile(a) => pile(a),
        Cmd::Silo(a) => silo(a),
        Cmd::Gates(a) => gates(a),
        Cmd::Bench(a) => bench(a),
        Cmd::Reproduce(a) => reproduce_cli::run(a),
        Cmd::Rules(c) => rules_cli::run(c),
        Cmd::Sweep(c) => sweep_cli::run(c),
        Cmd::Analyze(a) => analyze_cli::run(a),
        Cmd::Replay(a) => record_cli::run_replay(a),
    }
}

fn bench(a: BenchArgs) -> Result<()> {
    use gmlg::bench::*;
    if a.reps == 0 {
        usage("--reps 0: at least one repetition");
    }
    let mut rows: Vec<BenchRow> = Vec::new();
    let json = a.json;
    let push = |rows: &mut Vec<BenchRow>, w: String, unit: &str, t: usize, v: Stat| {
        let r = BenchRow {
            workload: w,
            unit: unit.into(),
            threads: t,
            value: v,
        };
        if !json {
            println!(
                "{:<36} {:>3} thr {:>10.1} {:<12} (min {:.1}, max {:.1})",
                r.workload, r.threads, r.value.median, r.unit, r.value.min, r.value.max
            );
        }
        rows.push(r);
    };
    for (n, steps) in [(256usize, 200u64), (1024, 20)] {
        for t in [1, 2] {
            push(
                &mut rows,
                format!("gas {n}x{n} full update"),
                "MSUPS",
                t,
                gas_msups(n, t, a.reps, steps, true),
            );
        }
    }
    if gmlg::engine::step::simd_available() {
        push(
            &mut rows,
            "gas 1024x1024 scalar (--no-simd)".into(),
            "MSUPS",
            1,
            gas_msups(1024, 1, a.reps, 20, false),
        );
    }
    let rss_before = peak_rss_kb();
    if !a.no_large {
        for t in [1, 2] {
            push(
                &mut rows,
                "gas 4096x4096 full update".into(),
                "MSUPS",
                t,
                gas_msups(4096, t, a.reps.min(3), 2, true),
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
            stream_copy_gbs(64 << 20, t, a.reps),
        );
    }
    push(
        &mut rows,
        "collision table lookup".into(),
        "Mlookups/s",
        1,
        lookup_mps(a.reps),
    );
    for l in [24usize, 48, 80] {
        let (act, full) = pile_gps(l, pile_warm_grains(l), 300, a.reps.min(3));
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
    if let Some(dir) = &a.baseline {
        for v in ["tp", "naive"] {
            for t in [1, 2] {
                match baseline(dir, v, 1024, t, a.reps) {
                    Ok(s) => push(
                        &mut rows,
                        format!("C baseline {v} 1024x1024"),
                        "MSUPS",
                        t,
                        s,
                    ),
                    Err(e) => eprintln!("baseline {v}: {e}"),
                }
            }
        }
    }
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
    if a.json {
        println!("{}", serde_json::json!({"rows": rows, "ratios": ratios}));
    } else {
        for l in lines {
            println!("{l}");
        }
    }
    Ok(())
}
