//! Long runs of the half-pile experiment: warm-up, measurement, `grains.csv`, `run.json`,
//! atomic checkpoints and exact resume.

use crate::error::GmlgError;
use crate::pile::{Checkpoint, GrainRecord, Pile, PileConfig};
use crate::rules::Rules;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

/// How the warm-up ends.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub enum Warmup {
    Grains(u64),
    Auto,
}

/// The stationarity criterion of `--warmup auto`, as stated in `--help` and `run.json`.
pub const AUTO_CRITERION: &str = "windows of w = max(100, 5·L) grains; stationary after the first window in which at least 80% of the grains dropped left through the rim and the mean pile mass differs by at most 2% from the previous window's; at most 100 windows";

pub fn auto_window(size: usize) -> u64 {
    (5 * size as u64).max(100)
}

#[derive(Clone, Debug, Default, serde::Serialize, serde::Deserialize)]
pub struct DriverState {
    pub warming: bool,
    pub warmup_grains: u64,
    pub window_mass_prev: Option<f64>,
    pub window_mass_sum: f64,
    pub window_outflow: u64,
    pub window_count: u64,
    pub windows: u64,
    pub measured: u64,
    pub capped_measured: u64,
    pub outflow_measured: u64,
    pub updates_measured: u64,
}

/// Everything a run needs besides the rules.
#[derive(Clone, Debug)]
pub struct RunOptions {
    pub cfg: PileConfig,
    pub grains: u64,
    pub warmup: Warmup,
    pub out: PathBuf,
    pub checkpoint_every: Duration,
    pub rules_dir: Option<PathBuf>,
    pub threads: usize,
}

/// Summary written to `run.json`.
#[derive(Clone, Debug, serde::Serialize)]
pub struct RunSummary {
    pub gmlg_version: String,
    pub generator: String,
    pub rules_hash: String,
    pub rules_dir: Option<String>,
    pub size: usize,
    pub width: usize,
    pub height: usize,
    pub seed: u64,
    pub params: crate::Params,
    pub max_updates_per_grain: u64,
    pub drop_height: usize,
    pub threads: usize,
    pub warmup: String,
    pub warmup_criterion: Option<String>,
    pub warmup_grains: u64,
    pub grains_measured: u64,
    pub grains_capped: u64,
    pub outflow_measured: u64,
    pub mass_final: u64,
    pub updates_total: u64,
    pub updates_measured: u64,
    pub wall_seconds: f64,
    pub grains_per_second: f64,
    pub updates_per_second: f64,
    pub interrupted: bool,
}

fn io(ctx: String) -> impl FnOnce(std::io::Error) -> GmlgError {
    move |e| GmlgError::Io {
        context: ctx,
        source: e,
    }
}

/// Write a file atomically: a temporary name in the same directory, then rename.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), GmlgError> {
    let tmp = path.with_extension("tmp");
    std::fs::write(&tmp, bytes).map_err(io(format!("writing {}", tmp.display())))?;
    std::fs::rename(&tmp, path).map_err(io(format!(
        "renaming {} to {}",
        tmp.display(),
        path.display()
    )))
}

/// Progress reports: (grains done in this phase, total of this phase, warming up).
pub type Progress<'a> = &'a dyn Fn(u64, u64, bool);

/// Run (or resume) a pile experiment into `opts.out`.
pub fn run_pile(
    opts: &RunOptions,
    rules: &Rules,
    resume: Option<Checkpoint>,
    stop: &AtomicBool,
    progress: Progress,
) -> Result<RunSummary, GmlgError> {
    run_pile_observed(
        opts,
        rules,
        resume,
        stop,
        progress,
        &mut crate::record::NoObserver,
    )
}

/// [`run_pile`], reporting the measured grains (numbered as in `grains.csv`) to `obs`; the
/// warm-up is not reported.
pub fn run_pile_observed(
    opts: &RunOptions,
    rules: &Rules,
    resume: Option<Checkpoint>,
    stop: &AtomicBool,
    progress: Progress,
    obs: &mut dyn crate::record::Observer,
) -> Result<RunSummary, GmlgError> {
    let t0 = Instant::now();
    let csv_path = opts.out.join("grains.csv");
    let ckpt_path = opts.out.join("checkpoint.json");
    let (mut pile, mut st, csv_bytes) = match &resume {
        Some(c) => {
            if c.rules_hash != format!("{:016x}", rules.set.rules_hash()) {
                return Err(GmlgError::Value(format!(
                    "the checkpoint was made with rules {} but these rules hash to {:016x}",
                    c.rules_hash,
                    rules.set.rules_hash()
                )));
            }
            let st: DriverState = serde_json::from_value(c.driver.clone())
                .map_err(|e| GmlgError::Value(format!("checkpoint driver state: {e}")))?;
            (Pile::restore(c)?, st, c.csv_bytes)
        }
        None => {
            let st = DriverState {
                warming: opts.warmup != Warmup::Grains(0),
                ..Default::default()
            };
            (Pile::new(opts.cfg.clone())?, st, 0)
        }
    };
    // grains.csv: truncate to what the checkpoint covers, then append.
    let file = std::fs::OpenOptions::new()
        .create(true)
        .write(true)
        .read(true)
        .truncate(false)
        .open(&csv_path)
        .map_err(io(format!("opening {}", csv_path.display())))?;
    file.set_len(csv_bytes)
        .map_err(io(format!("truncating {}", csv_path.display())))?;
    let mut csv = std::io::BufWriter::new(file);
    use std::io::Seek;
    csv.seek(std::io::SeekFrom::End(0))
        .map_err(io(csv_path.display().to_string()))?;
    let mut written = csv_bytes;
    if written == 0 {
        let h = format!("{}\n", GrainRecord::CSV_HEADER);
        csv.write_all(h.as_bytes())
            .map_err(io(csv_path.display().to_string()))?;
        written += h.len() as u64;
    }
    let window = auto_window(opts.cfg.size);
    let mut last_ckpt = Instant::now();
    let mut interrupted = false;
    let mut grains_this_session = 0u64;
    let updates_start = pile.world.update;
    let save = |pile: &Pile,
                st: &DriverState,
                csv: &mut std::io::BufWriter<std::fs::File>,
                written: u64|
     -> Result<(), GmlgError> {
        csv.flush().map_err(io(csv_path.display().to_string()))?;
        let c = pile.checkpoint(
            rules,
            serde_json::to_value(st).expect("state serializes"),
            written,
        );
        write_atomic(
            &ckpt_path,
            serde_json::to_string(&c)
                .expect("checkpoint serializes")
                .as_bytes(),
        )
    };
    loop {
        if st.warming {
            match opts.warmup {
                Warmup::Grains(n) if st.warmup_grains >= n => st.warming = false,
                _ => {}
            }
        }
        if !st.warming && st.measured >= opts.grains {
            break;
        }
        if stop.load(Ordering::Relaxed) {
            interrupted = true;
            break;
        }
        let u_before = pile.world.update;
        let rec = if st.warming {
            pile.drop_grain(rules)?
        } else {
            pile.drop_grain_observed(rules, st.measured, obs)?
        };
        grains_this_session += 1;
        if st.warming {
            st.warmup_grains += 1;
            if opts.warmup == Warmup::Auto {
                st.window_mass_sum += rec.mass as f64;
                st.window_outflow += rec.outflow;
                st.window_count += 1;
                if st.window_count == window {
                    let mean = st.window_mass_sum / window as f64;
                    let balanced = st.window_outflow as f64 >= 0.8 * window as f64;
                    let steady = st
                        .window_mass_prev
                        .is_some_and(|p| (mean - p).abs() <= 0.02 * mean.max(1.0));
                    st.windows += 1;
                    st.window_mass_prev = Some(mean);
                    st.window_mass_sum = 0.0;
                    st.window_outflow = 0;
                    st.window_count = 0;
                    if balanced && steady {
                        st.warming = false;
                    } else if st.windows >= 100 {
                        return Err(GmlgError::Value(format!(
                            "no stationary pile after {} grains of warm-up ({AUTO_CRITERION})",
                            st.warmup_grains
                        )));
                    }
                }
            }
            progress(
                st.warmup_grains,
                if let Warmup::Grains(n) = opts.warmup {
                    n
                } else {
                    0
                },
                true,
            );
        } else {
            let rec = GrainRecord {
                grain: st.measured,
                ..rec
            };
            let line = format!("{}\n", rec.csv());
            csv.write_all(line.as_bytes())
                .map_err(io(csv_path.display().to_string()))?;
            written += line.len() as u64;
            st.measured += 1;
            st.capped_measured += rec.capped as u64;
            st.outflow_measured += rec.outflow;
            st.updates_measured += pile.world.update - u_before;
            progress(st.measured, opts.grains, false);
        }
        if last_ckpt.elapsed() >= opts.checkpoint_every {
            save(&pile, &st, &mut csv, written)?;
            last_ckpt = Instant::now();
        }
    }
    save(&pile, &st, &mut csv, written)?;
    let secs = t0.elapsed().as_secs_f64();
    let summary = RunSummary {
        gmlg_version: crate::VERSION.into(),
        generator: crate::builtin::generator().into(),
        rules_hash: format!("{:016x}", rules.set.rules_hash()),
        rules_dir: opts.rules_dir.as_ref().map(|p| p.display().to_string()),
        size: opts.cfg.size,
        width: opts.cfg.width(),
        height: opts.cfg.height(),
        seed: opts.cfg.seed,
        params: rules.params,
        max_updates_per_grain: opts.cfg.max_updates_per_grain,
        drop_height: opts.cfg.drop_height,
        threads: opts.threads,
        warmup: match opts.warmup {
            Warmup::Grains(n) => n.to_string(),
            Warmup::Auto => "auto".into(),
        },
        warmup_criterion: (opts.warmup == Warmup::Auto).then(|| AUTO_CRITERION.to_string()),
        warmup_grains: st.warmup_grains,
        grains_measured: st.measured,
        grains_capped: st.capped_measured,
        outflow_measured: st.outflow_measured,
        mass_final: crate::pile::activity(&pile.world).0,
        updates_total: pile.world.update,
        updates_measured: st.updates_measured,
        wall_seconds: secs,
        grains_per_second: grains_this_session as f64 / secs.max(1e-9),
        updates_per_second: (pile.world.update - updates_start) as f64 / secs.max(1e-9),
        interrupted,
    };
    write_atomic(
        &opts.out.join("run.json"),
        serde_json::to_string_pretty(&summary)
            .expect("json")
            .as_bytes(),
    )?;
    let img = crate::render::render(&pile.world, 8);
    crate::render::write_png(&img, &opts.out.join("pile.png"))?;
    if !interrupted {
        let _ = std::fs::remove_file(&ckpt_path);
    }
    Ok(summary)
}

/// Read a checkpoint left in a run directory.
pub fn read_checkpoint(dir: &Path) -> Result<Checkpoint, GmlgError> {
    let p = dir.join("checkpoint.json");
    let b = std::fs::read(&p).map_err(io(format!(
        "reading {} (is this an interrupted run directory?)",
        p.display()
    )))?;
    serde_json::from_slice(&b)
        .map_err(|e| GmlgError::Value(format!("{}: not a valid checkpoint: {e}", p.display())))
}

/// Check an output directory before any work: refuse an existing one without `force`, a
/// file, or one that cannot be written.
pub fn prepare_out_dir(out: &Path, force: bool) -> Result<(), GmlgError> {
    if out.exists() {
        if !out.is_dir() {
            return Err(GmlgError::Value(format!(
                "--out {}: is a file, not a directory",
                out.display()
            )));
        }
        if !force {
            return Err(GmlgError::Value(format!(
                "--out {}: exists (use --force to overwrite, or --resume to continue)",
                out.display()
            )));
        }
    }
    std::fs::create_dir_all(out)
        .map_err(|e| GmlgError::Value(format!("--out {}: cannot create: {e}", out.display())))?;
    let probe = out.join(".gmlg-write-test");
    std::fs::write(&probe, b"")
        .map_err(|e| GmlgError::Value(format!("--out {}: not writable: {e}", out.display())))?;
    let _ = std::fs::remove_file(probe);
    for f in ["grains.csv", "checkpoint.json", "run.json", "pile.png"] {
        let _ = std::fs::remove_file(out.join(f));
    }
    Ok(())
}
