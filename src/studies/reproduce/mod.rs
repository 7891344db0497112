//! `gmlg reproduce`: every experiment the paper's results V1–V7 need (as local sweeps), the
//! analysis (in-process), the verdicts ([`verdicts`]) and `report.md` ([`report`]) with the
//! paper's value, ours with its uncertainty, and a verdict.

pub mod report;
pub mod verdicts;

pub use report::write_report;
pub use verdicts::{Verdict, verdicts};

use super::criteria::{SILO_FULL, SILO_QUICK};
use crate::analysis::inputs::{Inputs, LifetimeFrom};
use crate::analysis::{AnalysisOptions, AnalysisSummary, analyze};
use crate::error::GmlgError;
use crate::sweep::merged::MERGED;
use crate::sweep::run::LocalReport;
use crate::sweep::{Kind, MANIFEST, PlanSpec, Sweep, plan};
use std::path::{Path, PathBuf};

/// One experiment of the reproduction: a sweep.
#[derive(Clone, Debug)]
pub struct Experiment {
    pub name: &'static str,
    pub spec: PlanSpec,
}

/// The experiments, at quick or full (paper-like) statistics.
pub fn experiments(
    full: bool,
    rules_dir: Option<PathBuf>,
    seed: u64,
    p_k: f64,
    p_g: f64,
) -> Vec<Experiment> {
    let pile = |sizes: Vec<usize>, p_mu: Vec<f64>, runs: u32, grains: u64| {
        let mut s = PlanSpec::pile(sizes, p_mu, runs, grains);
        s.rules_dir = rules_dir.clone();
        s.master_seed = seed;
        s.p_k = p_k;
        s.p_g = p_g;
        s
    };
    // V1 in steady filling, the paper's method: rows above the heap's box let the surface
    // span the silo and rise (a heap in the bare box is still steepening at high friction).
    let mut silo = pile(
        vec![if full {
            SILO_FULL.width
        } else {
            SILO_QUICK.width
        }],
        vec![0.1, 0.3, 0.5, 0.7, 0.9],
        if full { 3 } else { 1 },
        if full {
            SILO_FULL.grains
        } else {
            SILO_QUICK.grains
        },
    );
    silo.kind = Kind::Silo;
    silo.extra_rows = if full {
        SILO_FULL.extra_rows
    } else {
        SILO_QUICK.extra_rows
    };
    vec![
        Experiment {
            name: "silo",
            spec: silo,
        },
        Experiment {
            name: "mass",
            spec: pile(
                vec![24, 48],
                vec![0.34],
                if full { 25 } else { 2 },
                if full { 12_000 } else { 1500 },
            ),
        },
        Experiment {
            name: "scaling",
            spec: pile(
                if full {
                    vec![20, 24, 48, 80]
                } else {
                    vec![12, 20, 24]
                },
                vec![0.5],
                if full { 4 } else { 1 },
                if full { 10_000 } else { 800 },
            ),
        },
        Experiment {
            name: "friction",
            spec: pile(
                vec![if full { 80 } else { 24 }],
                vec![0.5, 0.8],
                if full { 2 } else { 1 },
                if full { 8000 } else { 800 },
            ),
        },
    ]
}

/// What a reproduction is asked.
#[derive(Clone, Debug)]
pub struct ReproduceOptions {
    /// Paper-like statistics (else the quick variant: the same experiments, small).
    pub full: bool,
    pub out: PathBuf,
    /// Tasks at once.
    pub jobs: usize,
    pub rules_dir: Option<PathBuf>,
    pub seed: u64,
    pub p_k: f64,
    pub p_g: f64,
}

/// What a reproduction reports while it runs.
pub trait ReproduceProgress {
    /// An experiment's sweep starts, with this many grains to run.
    fn experiment(&self, _name: &str, _grains: u64) {}
    /// One grain of the current experiment is done.
    fn grain(&self) {}
    /// The current experiment's sweep has run.
    fn experiment_done(&self, _name: &str, _report: &LocalReport) {}
}

/// What a reproduction made.
#[derive(Clone, Debug)]
pub struct Reproduction {
    pub verdicts: Vec<Verdict>,
    pub report: PathBuf,
    pub analysis: AnalysisSummary,
    /// The runs that failed (left out of the analysis).
    pub failed: Vec<String>,
}

/// Run (or continue: finished tasks are kept) every experiment into `o.out/sweeps/`, merge
/// them, analyse them into `o.out/analysis/`, judge V1–V7 and write `report.md` and
/// `verdicts.json`.
pub fn run(
    o: &ReproduceOptions,
    progress: &(dyn ReproduceProgress + Sync),
) -> Result<Reproduction, GmlgError> {
    let t0 = std::time::Instant::now();
    let exps = experiments(o.full, o.rules_dir.clone(), o.seed, o.p_k, o.p_g);
    let mut commands = vec![format!(
        "gmlg reproduce {} --out {} --jobs {} --pk {} --pg {}{}",
        if o.full { "--full" } else { "--quick" },
        o.out.display(),
        o.jobs,
        o.p_k,
        o.p_g,
        o.rules_dir
            .as_ref()
            .map_or(String::new(), |r| format!(" --rules {}", r.display()))
    )];
    let mut merged = Vec::new();
    let mut failed = Vec::new();
    for e in &exps {
        let sw = sweep_of(&o.out, e)?;
        let all: Vec<usize> = (0..sw.tasks.len()).collect();
        progress.experiment(e.name, sw.grains_of(&all));
        let rep = sw.run_local(
            o.jobs,
            &|| progress.grain(),
            &|_, _| {},
            &std::sync::atomic::AtomicBool::new(false),
        )?;
        progress.experiment_done(e.name, &rep);
        for (n, m) in &rep.failed {
            failed.push(format!(
                "{} task {n} ({}): {m}",
                e.name,
                sw.tasks[*n].describe()
            ));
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
        merged.push(sw.dir.join(MERGED));
    }
    // The figures, as `gmlg analyze` on every merged sweep.
    let out = o.out.join("analysis");
    commands.push(format!(
        "gmlg analyze {} --out {}",
        merged
            .iter()
            .map(|m| m.display().to_string())
            .collect::<Vec<_>>()
            .join(" "),
        out.display()
    ));
    let inputs = Inputs::read(&merged, LifetimeFrom::Injection)?;
    let analysis = analyze(&inputs, &AnalysisOptions::default(), &out)?;
    let v = verdicts(&o.out);
    let pictures: Vec<_> = inputs
        .groups()
        .iter()
        .map(crate::analysis::picture::picture)
        .collect();
    let report = write_report(
        &o.out,
        &v,
        &pictures,
        &commands,
        t0.elapsed().as_secs_f64(),
        o.full,
        &failed,
    )?;
    let text = serde_json::to_string_pretty(&v).expect("verdicts serialize");
    crate::io::write_atomic(&o.out.join("verdicts.json"), text.as_bytes())?;
    Ok(Reproduction {
        verdicts: v,
        report,
        analysis,
        failed,
    })
}

/// Plan (or reuse) the sweep of an experiment under `dir/sweeps/NAME`.
pub fn sweep_of(dir: &Path, e: &Experiment) -> Result<Sweep, GmlgError> {
    let d = dir.join("sweeps").join(e.name);
    if d.join(MANIFEST).exists() {
        return Sweep::load(&d);
    }
    plan(&e.spec, &d)
}
