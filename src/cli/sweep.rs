//! `gmlg sweep`: plan, run, local, submit, status, merge (the library side is `gmlg::sweep`).

use super::args::{MaterialArgs, RulesArg, at_least_one, probability, threads};
use super::bar;
use super::fail::{DEFAULT, Flags, flagged, usage};
use anyhow::{Context, Result};
use clap::{Args, Subcommand};
use gmlg::error::Setting;
use gmlg::io::run::Warmup;
use gmlg::sweep::slurm::{SlurmOptions, no_sbatch, on_path, sbatch};
use gmlg::sweep::{Kind, MANIFEST, PlanSpec, Sweep, TaskOutcome, TaskState, plan};
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Instant;

/// The kind of a sweep's tasks (`--kind`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum KindArg {
    Pile,
    Silo,
}

/// A plan refuses an existing directory; a pile plan's sizes are `--sizes`.
const PLAN: Flags = Flags {
    settings: &[
        (Setting::Size, "--sizes"),
        (Setting::Sizes, "--sizes"),
        (Setting::Frictions, "--pmu"),
        (Setting::Runs, "--runs"),
        (Setting::Grains, "--grains"),
        (Setting::Warmup, "--warmup"),
        (Setting::MaxUpdatesPerGrain, "--max-updates-per-grain"),
        (Setting::Rules, "--rules"),
    ],
    exists: "a plan goes into a new directory (choose another name or remove it)",
};

/// A silo plan's sizes are its widths.
const SILO_PLAN: Flags = Flags {
    settings: &[
        (Setting::Sizes, "--width"),
        (Setting::Frictions, "--pmu"),
        (Setting::Runs, "--runs"),
        (Setting::Grains, "--grains"),
        (Setting::Width, "--width"),
        (Setting::ExtraRows, "--extra-rows"),
        (Setting::Rules, "--rules"),
    ],
    exists: PLAN.exists,
};

#[derive(Subcommand)]
#[command(
    after_help = "Cluster: `gmlg sweep plan … --out DIR`, `gmlg sweep submit DIR`, then analyse DIR/merged. \
Here: `gmlg sweep plan … --out DIR`, `gmlg sweep local DIR --jobs K`, `gmlg sweep merge DIR`. \
Layout of DIR: see README (Ensembles on Slurm)."
)]
pub enum SweepCmd {
    /// Write a manifest (one task per line, seeds derived from --seed) into a new DIR; nothing else.
    Plan(SweepPlanArgs),
    /// Run one task (N defaults to $SLURM_ARRAY_TASK_ID); nothing to do if it is complete.
    Run {
        dir: PathBuf,
        /// Task index (default: $SLURM_ARRAY_TASK_ID).
        #[arg(long)]
        task: Option<usize>,
    },
    /// Run every unfinished task on this machine, K at once, with one progress bar.
    Local {
        dir: PathBuf,
        /// Tasks at once (each on one thread). Default: all cores.
        #[arg(long, value_parser = threads)]
        jobs: Option<usize>,
        /// No progress bar.
        #[arg(long)]
        quiet: bool,
    },
    /// Write DIR/slurm/array.sbatch and merge.sbatch, print them, and submit them (array, then the merge afterok).
    Submit {
        dir: PathBuf,
        /// Slurm partition.
        #[arg(long)]
        partition: Option<String>,
        /// Time limit per task (Slurm syntax, e.g. 2:00:00).
        #[arg(long)]
        time: Option<String>,
        /// At most K array tasks at once (`--array=0-N%K`).
        #[arg(long, value_parser = at_least_one::<usize>)]
        max_parallel: Option<usize>,
        /// Submit only the tasks that are missing or failed instead of the whole array
        /// (complete tasks of a whole array return at once anyway).
        #[arg(long)]
        unfinished: bool,
        /// Write and print the scripts, submit nothing.
        #[arg(long)]
        dry_run: bool,
    },
    /// done / running / missing / failed per task.
    Status {
        dir: PathBuf,
        /// One JSON object instead of the table.
        #[arg(long)]
        json: bool,
    },
    /// Merge every task into DIR/merged (index.csv, index.json, grains per size and p_mu).
    Merge {
        dir: PathBuf,
        /// Merge the tasks that are done even if others are not.
        #[arg(long)]
        partial: bool,
    },
}

#[derive(Args)]
pub struct SweepPlanArgs {
    /// pile: half-pile avalanche runs (--sizes); silo: silo fillings (--width).
    #[arg(long, value_enum, default_value_t = KindArg::Pile)]
    kind: KindArg,
    /// Sizes L of the pile (comma-separated).
    #[arg(long, value_delimiter = ',')]
    sizes: Vec<usize>,
    /// Silo widths (comma-separated).
    #[arg(long, value_delimiter = ',')]
    width: Vec<usize>,
    /// Friction values p_mu (comma-separated).
    #[arg(long, value_delimiter = ',', required = true, value_parser = probability, allow_hyphen_values = true)]
    pmu: Vec<f64>,
    /// Runs per (size, p_mu), each with its own seed.
    #[arg(long, value_parser = at_least_one::<u32>)]
    runs: u32,
    /// Grains per run: measured after the warm-up (pile) or poured (silo).
    #[arg(long, value_parser = at_least_one::<u64>)]
    grains: u64,
    /// Pile warm-up: a number of grains or `auto` (see `gmlg pile --help`).
    #[arg(long, default_value = "auto")]
    warmup: Warmup,
    #[command(flatten)]
    material: MaterialArgs,
    /// Master seed: every task's seed is derived from it and the task's parameters.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Pile: cap K on updates per grain.
    #[arg(long, default_value_t = 100_000, value_parser = at_least_one::<u64>)]
    max_updates_per_grain: u64,
    /// Silo: updates between two poured grains.
    #[arg(long, default_value_t = 10, value_parser = at_least_one::<u64>)]
    interval: u64,
    /// Silo: grains between slope measurements.
    #[arg(long, default_value_t = 10, value_parser = at_least_one::<u64>)]
    sample_every: u64,
    /// Silo: rows above the default box, for steady filling (see `gmlg silo --extra-rows`; V1's
    /// protocol is `--width 40 --grains 12000 --extra-rows 80`). 0: the bare box.
    #[arg(long, default_value_t = 0)]
    extra_rows: usize,
    #[command(flatten)]
    rules: RulesArg,
    /// The new sweep directory (must not exist).
    #[arg(long)]
    out: PathBuf,
}

/// A library error of a sweep command, in its terms.
fn sweep_err(e: gmlg::GmlgError) -> anyhow::Error {
    flagged(&DEFAULT)(e)
}

fn load(d: &Path) -> Result<Sweep> {
    Sweep::load(d).map_err(sweep_err)
}

pub fn run(c: SweepCmd) -> Result<ExitCode> {
    match c {
        SweepCmd::Plan(a) => plan_cmd(a),
        SweepCmd::Run { dir, task } => run_cmd(&dir, task),
        SweepCmd::Local { dir, jobs, quiet } => local_cmd(&dir, jobs, quiet),
        SweepCmd::Submit {
            dir,
            partition,
            time,
            max_parallel,
            unfinished,
            dry_run,
        } => {
            let o = SlurmOptions {
                partition,
                time,
                max_parallel,
                unfinished_only: unfinished,
                exe: std::env::current_exe().context("finding the gmlg executable")?,
            };
            submit_cmd(&dir, &o, dry_run)
        }
        SweepCmd::Status { dir, json } => status_cmd(&dir, json),
        SweepCmd::Merge { dir, partial } => {
            let r = load(&dir)?.merge(partial).map_err(sweep_err)?;
            println!(
                "merged {} of {} tasks into {} groups -> {} (index.csv, index.json)",
                r.tasks_merged,
                r.tasks,
                r.groups,
                r.dir.display()
            );
            Ok(ExitCode::SUCCESS)
        }
    }
}

fn plan_cmd(a: SweepPlanArgs) -> Result<ExitCode> {
    let (kind, sizes, flags) = match a.kind {
        KindArg::Pile => {
            if !a.width.is_empty() {
                return Err(usage(
                    "--width is for --kind silo; a pile sweep takes --sizes",
                ));
            }
            if a.extra_rows != 0 {
                return Err(usage("--extra-rows is for --kind silo"));
            }
            (Kind::Pile, a.sizes, &PLAN)
        }
        KindArg::Silo => {
            if !a.sizes.is_empty() {
                return Err(usage(
                    "--sizes is for --kind pile; a silo sweep takes --width",
                ));
            }
            (Kind::Silo, a.width, &SILO_PLAN)
        }
    };
    let spec = PlanSpec {
        kind,
        sizes,
        p_mu: a.pmu,
        runs: a.runs,
        grains: a.grains,
        warmup: a.warmup,
        p_k: a.material.p_k,
        p_g: a.material.p_g,
        master_seed: a.seed,
        max_updates_per_grain: a.max_updates_per_grain,
        interval: a.interval,
        sample_every: a.sample_every,
        extra_rows: a.extra_rows,
        rules_dir: a.rules.rules,
    };
    let s = plan(&spec, &a.out).map_err(flagged(flags))?;
    println!(
        "planned sweep {}: {} tasks ({} sizes × {} p_mu × {} runs, master seed {}) -> {}",
        s.header.sweep_id,
        s.tasks.len(),
        spec.sizes.len(),
        spec.p_mu.len(),
        spec.runs,
        spec.master_seed,
        a.out.join(MANIFEST).display()
    );
    println!(
        "next: `gmlg sweep submit {d}` (Slurm) or `gmlg sweep local {d} --jobs K` (here)",
        d = a.out.display()
    );
    Ok(ExitCode::SUCCESS)
}

fn run_cmd(dir: &Path, task: Option<usize>) -> Result<ExitCode> {
    let s = load(dir)?;
    let n = match task {
        Some(n) => n,
        None => match std::env::var("SLURM_ARRAY_TASK_ID") {
            Ok(v) => v
                .trim()
                .parse()
                .map_err(|_| usage(format!("SLURM_ARRAY_TASK_ID={v:?} is not a task index")))?,
            Err(_) => {
                return Err(usage(format!(
                    "no task given: pass --task N (0..={}) or run inside a Slurm array job (SLURM_ARRAY_TASK_ID)",
                    s.tasks.len() - 1
                )));
            }
        },
    };
    s.check_index(n).map_err(sweep_err)?;
    let what = s.tasks[n].describe();
    let stop = super::signals::catch();
    match s.run_task(n, &|| {}, stop).map_err(sweep_err)? {
        TaskOutcome::Skipped => println!(
            "task {n} ({what}): already complete in {}, nothing to do",
            s.task_dir(n).display()
        ),
        TaskOutcome::Ran(secs) => println!(
            "task {n} ({what}, seed {}): done in {secs:.1} s -> {}",
            s.tasks[n].seed(),
            s.task_dir(n).display()
        ),
        TaskOutcome::Stopped(left) => return Ok(stopped(&s, &[(n, left)])),
    }
    Ok(ExitCode::SUCCESS)
}

/// Report tasks a signal stopped (what they left, how to continue); the exit code 128 + signal.
fn stopped(s: &Sweep, tasks: &[(usize, Option<PathBuf>)]) -> ExitCode {
    let sig = super::signals::caught().unwrap_or(libc::SIGTERM);
    for (n, left) in tasks {
        let left = match left {
            Some(d) => format!(
                "its checkpoint in {}, which the next run continues",
                d.display()
            ),
            None => "nothing (it starts again)".into(),
        };
        eprintln!(
            "task {n} ({}): stopped by {}; left {left}",
            s.tasks[*n].describe(),
            super::signals::name(sig)
        );
    }
    eprintln!(
        "sweep {}: stopped; run it again (gmlg sweep local/run/submit {}) to continue",
        s.header.sweep_id,
        s.dir.display()
    );
    super::signals::exit_code(sig)
}

fn local_cmd(dir: &Path, jobs: Option<usize>, quiet: bool) -> Result<ExitCode> {
    let s = load(dir)?;
    let jobs = jobs.unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()));
    let st = s.status();
    let pending: Vec<usize> = (0..st.len()).filter(|&i| st[i].pending()).collect();
    let b = bar(s.grains_of(&pending), quiet, "grains");
    b.set_prefix(format!("sweep {} tasks", pending.len()));
    let finished = std::sync::atomic::AtomicUsize::new(0);
    let t = Instant::now();
    let stop = super::signals::catch();
    let rep = s
        .run_local(
            jobs,
            &|| b.inc(1),
            &|n, r| {
                let k = finished.fetch_add(1, std::sync::atomic::Ordering::Relaxed) + 1;
                b.set_prefix(format!("sweep {k}/{} tasks", pending.len()));
                if let Err(e) = r {
                    b.println(format!("task {n}: {e}"));
                }
            },
            stop,
        )
        .map_err(sweep_err)?;
    b.finish_and_clear();
    if super::signals::caught().is_some() {
        for (n, e) in &rep.failed {
            eprintln!("task {n}: {e}");
        }
        return Ok(stopped(&s, &rep.stopped));
    }
    println!(
        "sweep {}: {} tasks ran, {} failed, {} already done, {} running elsewhere; {:.1} s with {jobs} jobs",
        s.header.sweep_id,
        rep.ran,
        rep.failed.len(),
        s.tasks.len() - rep.pending - rep.running_elsewhere + rep.skipped,
        rep.running_elsewhere,
        t.elapsed().as_secs_f64()
    );
    if !rep.failed.is_empty() {
        for (n, e) in &rep.failed {
            eprintln!("task {n}: {e}");
        }
        return Ok(ExitCode::from(1));
    }
    Ok(ExitCode::SUCCESS)
}

fn submit_cmd(dir: &Path, o: &SlurmOptions, dry_run: bool) -> Result<ExitCode> {
    let s = load(dir)?;
    if !dry_run && !on_path("sbatch") {
        return Err(sweep_err(no_sbatch()));
    }
    let sc = s.write_slurm_scripts(o).map_err(sweep_err)?;
    println!("==> {} <==\n{}", sc.array_path.display(), sc.array);
    println!("==> {} <==\n{}", sc.merge_path.display(), sc.merge);
    if dry_run {
        println!(
            "dry run: nothing submitted; submit with `sbatch --parsable {}` then `sbatch --dependency=afterok:JOBID {}`",
            sc.array_path.display(),
            sc.merge_path.display()
        );
        return Ok(ExitCode::SUCCESS);
    }
    let (array_job, dep) = match &sc.array_spec {
        Some(spec) => {
            let j = sbatch(&sc.array_path, None).map_err(sweep_err)?;
            println!("submitted array job {j} (tasks {spec})");
            (Some(j.clone()), Some(format!("afterok:{j}")))
        }
        None => {
            println!("every task is done or running: no array job");
            (None, None)
        }
    };
    let m = sbatch(&sc.merge_path, dep.as_deref()).map_err(sweep_err)?;
    println!(
        "submitted merge job {m}{}",
        dep.as_ref()
            .map_or(String::new(), |d| format!(" (dependency {d})"))
    );
    let rec = serde_json::json!({
        "array_job": array_job, "array": sc.array_spec, "merge_job": m,
        "submitted_unix": std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map_or(0, |d| d.as_secs()),
    });
    use std::io::Write;
    let mut f = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(dir.join("slurm").join("submissions.jsonl"))?;
    writeln!(f, "{rec}")?;
    println!(
        "watch with `squeue -j {}` or `gmlg sweep status {}`",
        array_job.map_or(m.clone(), |a| format!("{a},{m}")),
        dir.display()
    );
    Ok(ExitCode::SUCCESS)
}

fn status_cmd(dir: &Path, json: bool) -> Result<ExitCode> {
    let s = load(dir)?;
    let st = s.status();
    let count = |name: &str| st.iter().filter(|x| x.name() == name).count();
    let detail = |x: &TaskState| match x {
        TaskState::Running(d)
        | TaskState::Failed(d)
        | TaskState::Foreign(d)
        | TaskState::Damaged(d)
        | TaskState::Interrupted(d) => Some(d.clone()),
        _ => None,
    };
    if json {
        let tasks: Vec<_> = st
            .iter()
            .enumerate()
            .map(|(n, x)| {
                serde_json::json!({"task": n, "status": x.name(), "detail": detail(x), "what": s.tasks[n].describe()})
            })
            .collect();
        println!(
            "{}",
            serde_json::json!({"sweep_id": s.header.sweep_id, "tasks": tasks,
                "random_scheme": s.header.random_scheme, "runnable": s.check_scheme().is_ok(),
                "done": count("done"), "running": count("running"), "missing": count("missing"),
                "failed": count("failed"), "foreign": count("foreign"), "damaged": count("damaged"),
                "interrupted": count("interrupted")})
        );
        return Ok(ExitCode::SUCCESS);
    }
    for (n, x) in st.iter().enumerate() {
        let d = detail(x).map_or(String::new(), |d| format!("  {d}"));
        println!("{n:>5} {:<11} {}{d}", x.name(), s.tasks[n].describe());
    }
    println!(
        "sweep {}: {} tasks: {} done, {} running, {} missing, {} failed{}",
        s.header.sweep_id,
        st.len(),
        count("done"),
        count("running"),
        count("missing"),
        count("failed"),
        [
            ("foreign", "with output of another sweep"),
            ("damaged", "damaged (to be rerun)"),
            (
                "interrupted",
                "interrupted (the next run continues their checkpoints)"
            ),
        ]
        .iter()
        .filter(|(name, _)| count(name) > 0)
        .map(|(name, what)| format!(", {} {what}", count(name)))
        .collect::<String>()
    );
    if let Err(e) = s.check_scheme() {
        // Its tasks can be listed and merged, not run by this gmlg.
        println!("not runnable here: {e}");
    }
    Ok(ExitCode::SUCCESS)
}
