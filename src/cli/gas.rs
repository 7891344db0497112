//! `gmlg gas`: a random gas in a periodic or closed box: conserved quantities before and
//! after, the state hash, throughput and (`--profile`) the time and table work per stage.

use super::args::{ParamArgs, RulesArg, at_least_one, probability, threads};
use super::fail::{DEFAULT, Flags, flagged};
use super::pool;
use super::record::{Overwrite, RecordArgs, finish, interrupted, stop_on_signal};
use anyhow::Result;
use clap::Args;
use gmlg::engine::Profile;
use gmlg::{Stepper, World};
use std::process::ExitCode;
use std::time::Instant;

/// The flags of `gmlg gas`.
const GAS: Flags = DEFAULT;

#[derive(Args)]
pub struct GasArgs {
    /// Columns of the lattice.
    #[arg(long, default_value_t = 256, value_parser = at_least_one::<usize>)]
    width: usize,
    /// Rows of the lattice.
    #[arg(long, default_value_t = 256, value_parser = at_least_one::<usize>)]
    height: usize,
    /// Probability that each of a node's seven slots (six movers, the centre) holds a particle.
    #[arg(long, default_value_t = 0.2, value_parser = probability, allow_hyphen_values = true)]
    density: f64,
    /// Probability of a rest particle on each half-bond the exclusion rule leaves free.
    #[arg(long, default_value_t = 0.0, value_parser = probability, allow_hyphen_values = true)]
    rest_density: f64,
    /// Updates to run.
    #[arg(long, default_value_t = 200)]
    steps: u64,
    /// Seed of every random number (each is a function of seed, update, stage and site).
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Worker threads (results do not depend on it). Default: all cores.
    #[arg(long, value_parser = threads)]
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
    rules: RulesArg,
    /// Overwrite an existing --record file.
    #[arg(long)]
    force: bool,
    #[command(flatten)]
    rec: RecordArgs,
}

pub fn run(a: GasArgs) -> Result<ExitCode> {
    a.rec.check("gas", Overwrite::forced(a.force))?;
    let rules = a.rules.load(a.params.params())?;
    let mut w = if a.periodic {
        World::new(a.width, a.height, true)
    } else {
        World::closed_box(a.width, a.height)
    }
    .map_err(flagged(&GAS))?;
    w.fill_random(a.density, a.rest_density, a.seed)?;
    let mut stepper = Stepper::new();
    stepper.simd = !a.no_simd;
    let before = w.totals();
    let threads = a
        .threads
        .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()));
    let mut rec = a.rec.recorder(
        "gas",
        &rules,
        a.rules.dir(),
        a.seed,
        &w,
        false,
        serde_json::json!({"width": a.width, "height": a.height, "periodic": a.periodic,
            "density": a.density, "rest_density": a.rest_density, "steps": a.steps}),
    )?;
    let stop = stop_on_signal(rec.is_some());
    let p = pool(Some(threads));
    let t = Instant::now();
    p.install(|| {
        use gmlg::record::observer::Observer;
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
    finish(rec, a.json)?;
    if let Some(code) = interrupted() {
        return Ok(code);
    }
    let after = w.totals();
    let hash = w.state_hash();
    let msups = (a.width * a.height) as f64 * a.steps as f64 / secs.max(1e-12) / 1e6;
    if a.json {
        let j = serde_json::json!({
            "width": a.width, "height": a.height, "periodic": a.periodic, "steps": a.steps, "seed": a.seed,
            "threads": threads, "p_k": a.params.material.p_k, "p_mu": a.params.p_mu, "p_g": a.params.material.p_g,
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
            a.params.material.p_k,
            a.params.p_mu,
            a.params.material.p_g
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
            print_profile(&stepper.profile, w.width * w.height);
        }
    }
    Ok(ExitCode::SUCCESS)
}

/// The time and table work per stage of `nodes`-node updates.
fn print_profile(pr: &Profile, nodes: usize) {
    let tot = pr.support + pr.node + pr.bond + pr.sinks;
    let c = pr.counts;
    let sites = nodes as f64 * pr.updates.max(1) as f64;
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
