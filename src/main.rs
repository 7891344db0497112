//! The `gmlg` command line.

use anyhow::{Context, Result};
use clap::{Args, Parser, Subcommand};
use gmlg::ruleset::lattice::NodeState;
use gmlg::{Params, Rules, World};
use std::path::PathBuf;
use std::time::Instant;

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
    /// Check, show and inspect rule sets.
    #[command(subcommand)]
    Rules(RulesCmd),
}

#[derive(Args, Clone)]
struct ParamArgs {
    /// Restitution p_k: probability that a collision is elastic.
    #[arg(long = "pk", default_value_t = 0.5)]
    p_k: f64,
    /// Friction p_mu: probability that a mover arriving at a bulk node stops.
    #[arg(long = "pmu", default_value_t = 0.5)]
    p_mu: f64,
    /// Gravity p_g: probability of a gravity move per update.
    #[arg(long = "pg", default_value_t = 0.1)]
    p_g: f64,
    /// Use the rule set in DIR (expanded and validated at run time) instead of the built-in tables.
    #[arg(long)]
    rules: Option<PathBuf>,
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
            if !(0.0..=1.0).contains(&v) || v.is_nan() {
                return Err(format!("{flag} {v}: a probability must lie in [0, 1]"));
            }
        }
        Ok(())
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
    #[command(flatten)]
    params: ParamArgs,
}

#[derive(Subcommand)]
enum RulesCmd {
    /// Parse, expand and validate a rule set with the same code build.rs uses.
    Check {
        /// Rule directory (default: rules/ of this source tree's built-in set).
        #[arg(long)]
        rules: Option<PathBuf>,
    },
    /// Show every outcome of one node state in a family.
    Show {
        /// Node state: a number (decimal, 0b…, 0x…) = hb·128 + node byte, or a notation such
        /// as "N S rNE" (movers N NE SE S SW NW, centre o, half-bond rest rN…rNW).
        state: String,
        /// Family: collision, friction or gravity.
        #[arg(long, default_value = "collision")]
        family: String,
        /// Context value (bits: 1 supported(SE), 2 supported(S), 4 supported(SW), 8 empty(S)).
        #[arg(long, default_value_t = 0)]
        ctx: u8,
        #[command(flatten)]
        params: ParamArgs,
    },
}

/// A one-line usage error with exit code 2.
fn usage(msg: impl std::fmt::Display) -> ! {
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

fn load_rules(p: &ParamArgs) -> Result<Rules> {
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
    let before = w.totals();
    let threads = a
        .threads
        .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()));
    let p = pool(Some(threads));
    let t = Instant::now();
    p.install(|| {
        for _ in 0..a.steps {
            gmlg::step(&mut w, &rules, a.seed);
        }
    });
    let secs = t.elapsed().as_secs_f64();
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
            "profile": if a.profile { serde_json::to_value(w.profile)? } else { serde_json::Value::Null },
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
            let pr = w.profile;
            let tot = pr.support + pr.node + pr.bond + pr.sinks;
            for (n, v) in [
                ("support sweep", pr.support),
                ("node rules", pr.node),
                ("bonds+propagation", pr.bond),
                ("sinks", pr.sinks),
            ] {
                println!(
                    "  {n:<18} {:>9.3} s {:>5.1} %",
                    v,
                    100.0 * v / tot.max(1e-12)
                );
            }
        }
    }
    Ok(())
}

fn parse_state(s: &str) -> Result<NodeState, String> {
    let t = s.trim();
    let num = if let Some(b) = t.strip_prefix("0b") {
        u32::from_str_radix(b, 2).ok()
    } else if let Some(x) = t.strip_prefix("0x") {
        u32::from_str_radix(x, 16).ok()
    } else {
        t.parse::<u32>().ok()
    };
    if let Some(n) = num {
        if n >= 8192 {
            return Err(format!(
                "state {n} is out of range (0..8191 = hb·128 + node byte)"
            ));
        }
        return Ok(NodeState::from_index(n as usize));
    }
    let mut st = NodeState::new(0, 0);
    for tok in t.split_whitespace() {
        if tok == "-" {
            continue;
        }
        if tok == "o" {
            st.node |= 1 << 6;
        } else if let Some(d) = tok
            .strip_prefix('r')
            .and_then(gmlg::ruleset::lattice::dir_from_name)
        {
            st.hb |= 1 << d;
        } else if let Some(d) = gmlg::ruleset::lattice::dir_from_name(tok) {
            st.node |= 1 << d;
        } else {
            return Err(format!(
                "unknown token '{tok}' in state (movers N NE SE S SW NW, centre o, rest rN…rNW)"
            ));
        }
    }
    Ok(st)
}

fn rules_cmd(c: RulesCmd) -> Result<()> {
    match c {
        RulesCmd::Check { rules } => {
            let dir = rules
                .unwrap_or_else(|| PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/rules")));
            match gmlg::ruleset::compile_dir(&dir) {
                Ok(c) => {
                    println!(
                        "{}: valid rule set (rules hash {:016x})",
                        dir.display(),
                        c.tables.rules_hash()
                    );
                    for (f, x) in c.files.iter().zip(&c.expanded) {
                        let valid = x.dists.iter().filter(|d| d.is_some()).count();
                        println!(
                            "  {:<10} {:>3} cases, {:>6} inputs expanded ({} contexts), {:>6} by the default, invariants: {:?}",
                            f.family.name(),
                            x.cases,
                            valid,
                            x.table.n_ctx,
                            x.by_default,
                            f.invariants
                        );
                    }
                    Ok(())
                }
                Err(errs) => {
                    for e in &errs {
                        eprintln!("{}", e.with_caret());
                    }
                    std::process::exit(1);
                }
            }
        }
        RulesCmd::Show {
            state,
            family,
            ctx,
            params,
        } => {
            let st = parse_state(&state).unwrap_or_else(|m| usage(m));
            let rules = load_rules(&params)?;
            let (t, kind) = match family.as_str() {
                "collision" => (&rules.set.collision, gmlg::ruleset::FamilyKind::Collision),
                "friction" => (&rules.set.friction, gmlg::ruleset::FamilyKind::Friction),
                "gravity" => (&rules.set.gravity, gmlg::ruleset::FamilyKind::Gravity),
                o => usage(format!("--family {o}: one of collision, friction, gravity")),
            };
            let idx = t.ctx_index(ctx) * gmlg::ruleset::lattice::NODE_INPUTS + st.index();
            println!(
                "{} input '{}' (index {})",
                kind.name(),
                st.notation(),
                st.index()
            );
            let e = t.entries[idx];
            if e == gmlg::ruleset::tables::INVALID {
                println!("  not a valid input (exclusion rule)");
                return Ok(());
            }
            for (id, outs) in t.branches(e) {
                let p = &rules.set.exprs[id as usize];
                for o in outs {
                    println!(
                        "  {:<28} p = {:<24} = {:.4}",
                        gmlg::ruleset::describe_outcome(kind, o),
                        p.to_string(),
                        p.eval([params.p_k, params.p_mu, params.p_g])
                    );
                }
            }
            Ok(())
        }
    }
}

fn main() -> Result<()> {
    let cli = Cli::parse();
    match cli.cmd {
        Cmd::Gas(a) => gas(a),
        Cmd::Rules(c) => rules_cmd(c),
    }
}
