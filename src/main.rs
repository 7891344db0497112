//! The `gmlg` command line: parse, dispatch to the command's module in `cli/`, and report an
//! error the one way every command does (`cli::fail`).

mod cli;

use clap::{Parser, Subcommand};
use std::process::ExitCode;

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
rule set without rebuilding. The model as implemented: docs/MODEL.md."
)]
struct Cli {
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Subcommand)]
enum Cmd {
    /// Fill a box with a random gas and run it: conserved quantities, state hash, throughput.
    Gas(cli::gas::GasArgs),
    /// The half-pile avalanche experiment: grains dropped one by one near the closed wall.
    Pile(cli::pile::PileArgs),
    /// Steady filling of a closed silo: angle of repose and of marginal stability.
    Silo(cli::silo::SiloArgs),
    /// Run the calibration gates on a rule set: G1–G3 on half-piles (does it make a pile like the paper's?), G4 on the silo of V1 (the angle of repose vs p_mu).
    Gates(cli::gates::GatesArgs),
    /// Reproduce the paper's results V1–V7: run every experiment, analyse, write report.md.
    Reproduce(cli::reproduce::ReproduceArgs),
    /// Benchmark the standard workloads (median, min, max), optionally against the C yardstick.
    Bench(cli::bench::BenchArgs),
    /// Check, show and inspect rule sets.
    #[command(subcommand)]
    Rules(cli::rules::RulesCmd),
    /// Ensembles: plan a sweep of runs, run it here or as a Slurm job array, merge the results.
    #[command(subcommand)]
    Sweep(cli::sweep::SweepCmd),
    /// Analyse pile, silo and merged sweep outputs: densities, fits, spectra, the paper's figures.
    Analyze(cli::analyze::AnalyzeArgs),
    /// Read a recording (`--record FILE.mcap`): summary, exact replay check, PNG frames, Rerun.
    Replay(cli::replay::ReplayArgs),
}

fn main() -> ExitCode {
    // Behave like a Unix tool when the reader goes away (`gmlg rules dump | head`): end
    // quietly instead of panicking on a broken pipe.
    #[cfg(unix)]
    // SAFETY: restoring the default disposition of SIGPIPE before any thread exists.
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
    let cli = match Cli::try_parse() {
        Ok(c) => c,
        Err(e) => return cli::fail::parse_error(e),
    };
    let done = match cli.cmd {
        Cmd::Gas(a) => cli::gas::run(a),
        Cmd::Pile(a) => cli::pile::run(a),
        Cmd::Silo(a) => cli::silo::run(a),
        Cmd::Gates(a) => cli::gates::run(a),
        Cmd::Bench(a) => cli::bench::run(a),
        Cmd::Reproduce(a) => cli::reproduce::run(a),
        Cmd::Rules(c) => cli::rules::run(c),
        Cmd::Sweep(c) => cli::sweep::run(c),
        Cmd::Analyze(a) => cli::analyze::run(a),
        Cmd::Replay(a) => cli::replay::run(a),
    };
    match done {
        Ok(code) => code,
        Err(e) => cli::fail::report(&e),
    }
}
