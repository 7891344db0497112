//! `gmlg reproduce`: run every experiment of the report, analyse, write `report.md`.

use crate::usage;
use anyhow::Result;
use clap::Args;
use gmlg::reproduce::*;
use std::path::PathBuf;
use std::time::Instant;

#[derive(Args)]
#[command(
    after_help = "Experiments (each a local sweep under DIR/sweeps/NAME, resumable: a rerun skips finished tasks):\n\
  silo      silo filling at p_mu 0.1 0.3 0.5 0.7 0.9 (V1)\n\
  mass      piles L = 24 and 48 at p_mu 0.34 (V2, V3; --full: 25 runs of 12 000 grains)\n\
  scaling   piles at p_mu 0.5 over several L (V4, V5, V7)\n\
  friction  the largest pile at p_mu 0.5 and 0.8 (V6)\n\
Then `gmlg analyze` on the merged sweeps into DIR/analysis (CSV, PNG, analysis.json) and DIR/report.md: for V1–V7 \
the paper's value, ours with its uncertainty and a verdict (reproduced / partly / not), the plots and the commands.\n\
--quick finishes in a few minutes on 2 cores and runs every code path; --full uses the paper's statistics."
)]
pub(crate) struct ReproduceArgs {
    /// Small statistics (the default).
    #[arg(long, conflicts_with = "full")]
    quick: bool,
    /// The paper's statistics (hours).
    #[arg(long)]
    full: bool,
    /// Output directory.
    #[arg(long, default_value = "reproduce-out")]
    out: PathBuf,
    /// Runs at once.
    #[arg(long, default_value_t = 2)]
    jobs: usize,
    /// Rule directory to use instead of the built-in rules.
    #[arg(long)]
    rules: Option<PathBuf>,
    /// Master seed of the sweeps.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Restitution p_k of every run.
    #[arg(long = "pk", default_value_t = 0.5)]
    p_k: f64,
    /// Gravity p_g of every run (the paper does not give it; see docs/CALIBRATION.md).
    #[arg(long = "pg", default_value_t = gmlg::engine::rules::DEFAULT_P_G)]
    p_g: f64,
}

pub(crate) fn run(a: ReproduceArgs) -> Result<()> {
    if a.jobs == 0 {
        usage("--jobs 0: at least one job");
    }
    if a.out.exists() && !a.out.is_dir() {
        usage(format!("--out {}: is a file", a.out.display()));
    }
    std::fs::create_dir_all(&a.out)
        .unwrap_or_else(|e| usage(format!("--out {}: {e}", a.out.display())));
    let t0 = Instant::now();
    let full = a.full;
    for (flag, v) in [("--pk", a.p_k), ("--pg", a.p_g)] {
        crate::check_probability(flag, v).unwrap_or_else(|e| usage(e));
    }
    let exps = experiments(full, a.rules.clone(), a.seed, a.p_k, a.p_g);
    let mut commands = vec![format!(
        "gmlg reproduce {} --out {} --jobs {} --pk {} --pg {}{}",
        if full { "--full" } else { "--quick" },
        a.out.display(),
        a.jobs,
        a.p_k,
        a.p_g,
        a.rules
            .as_ref()
            .map_or(String::new(), |r| format!(" --rules {}", r.display()))
    )];
    let mut merged = Vec::new();
    let mut failed = Vec::new();
    for e in &exps {
        let sw = sweep_of(&a.out, e)?;
        let pending: Vec<usize> = (0..sw.tasks.len()).collect();
        let b = indicatif::ProgressBar::new(sw.grains_of(&pending));
        b.set_style(
            indicatif::ProgressStyle::with_template("{prefix:>9} [{elapsed_precise}] {wide_bar} {pos}/{len} grains ({per_sec}, ETA {eta})")
                .expect("template"),
        );
        b.set_prefix(e.name);
        let rep = sw.run_local(a.jobs, &|| b.inc(1), &|_, _| {})?;
        b.finish();
        if !rep.failed.is_empty() {
            for (n, m) in &rep.failed {
                eprintln!("{}: task {n} failed: {m}", e.name);
                failed.push(format!(
                    "{} task {n} ({}): {m}",
                    e.name,
                    sw.tasks[*n].describe()
                ));
            }
        }
        sw.merge(!rep.failed.is_empty())?;
        commands.push(format!(
            "# {}: {} tasks, `gmlg sweep status {}`",
            e.name,
            sw.tasks.len(),
            sw.dir.display()
        ));
        for t in &sw.tasks {
            commands.push(format!("#   {}", t.describe()));
        }
        merged.push(sw.dir.join("merged"));
    }
    // The figures: `gmlg analyze` on every merged sweep.
    let exe = std::env::current_exe()?;
    let mut cmd = std::process::Command::new(&exe);
    cmd.arg("analyze");
    for m in &merged {
        cmd.arg(m);
    }
    cmd.arg("--out").arg(a.out.join("analysis"));
    commands.push(format!(
        "gmlg analyze {} --out {}",
        merged
            .iter()
            .map(|m| m.display().to_string())
            .collect::<Vec<_>>()
            .join(" "),
        a.out.join("analysis").display()
    ));
    let st = cmd.status()?;
    if !st.success() {
        eprintln!("warning: gmlg analyze exited with {st}; the report has no plots");
    }
    let v = verdicts(&a.out)?;
    let p = write_report(
        &a.out,
        &v,
        &commands,
        t0.elapsed().as_secs_f64(),
        full,
        &failed,
    )?;
    std::fs::write(
        a.out.join("verdicts.json"),
        serde_json::to_string_pretty(&v)?,
    )?;
    println!("{:<4} {:<12} measured", "", "verdict");
    for r in &v {
        println!("{:<4} {:<12} {}", r.id, r.verdict, r.measured);
    }
    println!(
        "report: {} ({:.0} s)",
        p.display(),
        t0.elapsed().as_secs_f64()
    );
    Ok(())
}
