//! Long runs of the half-pile experiment: warm-up, measurement, `grains.csv`, `run.json`,
//! atomic checkpoints and exact resume.

use crate::engine::rules::Rules;
use crate::error::GmlgError;
use crate::pile::{Checkpoint, GrainRecord, Pile, PileConfig};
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
pub const AUTO_CRITERION: &str = "windows of w = max(100, 5·L) grains; after each window, over the trailing K = max(10, ⌈4·L²/w⌉) windows (at least 4·L² grains, several of the large relaxation events, whose period grows like L²): stationary when at least 80% of the grains dropped in those K windows left through the rim and the least-squares trend of the window-mean pile mass, times the span of K·w grains, is at most 5% of the mean mass over the span (in either direction); at most 250 windows";

/// Grains per window of the `--warmup auto` criterion.
pub fn auto_window(size: usize) -> u64 {
    (5 * size as u64).max(100)
}

/// Windows in the trailing span the `--warmup auto` criterion fits a trend over.
pub fn auto_span(size: usize) -> usize {
    let w = auto_window(size);
    let l2 = (size as u64) * (size as u64);
    (4 * l2).div_ceil(w).max(10) as usize
}

/// Most windows of warm-up before `--warmup auto` gives up.
pub const AUTO_MAX_WINDOWS: u64 = 250;
/// Least fraction of the grains dropped over the span that must leave through the rim.
pub const AUTO_OUTFLOW_FRACTION: f64 = 0.8;
/// Largest fitted drift across the span, as a fraction of the span's mean mass.
pub const AUTO_MAX_DRIFT: f64 = 0.05;

/// The outcome of the `--warmup auto` test over one trailing span of windows.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct TrendTest {
    /// Windows in the span (K) and grains per window (w).
    pub windows: usize,
    pub window: u64,
    /// Mean of the window-mean masses over the span.
    pub mean_mass: f64,
    /// Least-squares slope of the window-mean mass per window, times K: the mass change the
    /// trend predicts across the K·w grains of the span.
    pub drift: f64,
    /// `drift / mean_mass`.
    pub relative_drift: f64,
    /// Grains that left through the rim over the span, per grain dropped.
    pub outflow_fraction: f64,
    pub stationary: bool,
}

impl TrendTest {
    /// One line for messages: drift, outflow balance and their limits.
    pub fn describe(&self) -> String {
        format!(
            "over the last {} windows ({} grains) the mass trend was {:+.1}% of the mean mass {:.0} (limit ±{:.0}%) and {:.0}% of the grains left through the rim (need ≥ {:.0}%)",
            self.windows,
            self.windows as u64 * self.window,
            100.0 * self.relative_drift,
            self.mean_mass,
            100.0 * AUTO_MAX_DRIFT,
            100.0 * self.outflow_fraction,
            100.0 * AUTO_OUTFLOW_FRACTION
        )
    }
}

/// The `--warmup auto` decision over window statistics: `means[i]` is the mean pile mass after
/// each grain of window i, `outflows[i]` the grains that left through the rim during it, each
/// window `window` grains long. Tests the trailing `span` windows; `None` while there are
/// fewer. A pure function, so it can be checked on synthetic series.
pub fn trend_test(means: &[f64], outflows: &[u64], window: u64, span: usize) -> Option<TrendTest> {
    assert_eq!(means.len(), outflows.len());
    if span < 2 || means.len() < span {
        return None;
    }
    let m = &means[means.len() - span..];
    let o = &outflows[outflows.len() - span..];
    let k = span as f64;
    let xbar = (k - 1.0) / 2.0;
    let mean_mass = m.iter().sum::<f64>() / k;
    let (mut sxy, mut sxx) = (0.0, 0.0);
    for (i, y) in m.iter().enumerate() {
        let x = i as f64 - xbar;
        sxy += x * (y - mean_mass);
        sxx += x * x;
    }
    let drift = sxy / sxx * k;
    let relative_drift = drift / mean_mass.max(1.0);
    let outflow_fraction = o.iter().sum::<u64>() as f64 / (k * window as f64);
    Some(TrendTest {
        windows: span,
        window,
        mean_mass,
        drift,
        relative_drift,
        outflow_fraction,
        stationary: outflow_fraction >= AUTO_OUTFLOW_FRACTION
            && relative_drift.abs() <= AUTO_MAX_DRIFT,
    })
}

#[derive(Clone, Debug, Default, serde::Serialize, serde::Deserialize)]
pub struct DriverState {
    pub warming: bool,
    pub warmup_grains: u64,
    pub window_mass_sum: f64,
    pub window_outflow: u64,
    pub window_count: u64,
    pub windows: u64,
    /// Mean mass and outflow of every finished warm-up window (`--warmup auto`).
    #[serde(default)]
    pub window_means: Vec<f64>,
    #[serde(default)]
    pub window_outflows: Vec<u64>,
    /// The last trend test of the warm-up (the one that ended it, when it ended).
    #[serde(default)]
    pub warmup_trend: Option<TrendTest>,
    pub measured: u64,
    pub capped_measured: u64,
    /// Warm-up grains whose avalanche hit the cap (they are not in `grains.csv`).
    #[serde(default)]
    pub capped_warmup: u64,
    pub outflow_measured: u64,
    pub updates_measured: u64,
}

impl DriverState {
    /// Feed one warm-up grain (the pile mass after it and its outflow) to the `--warmup auto`
    /// criterion for a pile of `size` columns: `Ok(true)` when the pile is stationary, an
    /// error when [`AUTO_MAX_WINDOWS`] windows have passed without.
    pub fn auto_grain(&mut self, size: usize, mass: u64, outflow: u64) -> Result<bool, GmlgError> {
        let window = auto_window(size);
        self.window_mass_sum += mass as f64;
        self.window_outflow += outflow;
        self.window_count += 1;
        if self.window_count < window {
            return Ok(false);
        }
        self.window_means
            .push(self.window_mass_sum / self.window_count as f64);
        self.window_outflows.push(self.window_outflow);
        self.windows += 1;
        self.window_mass_sum = 0.0;
        self.window_outflow = 0;
        self.window_count = 0;
        let t = trend_test(
            &self.window_means,
            &self.window_outflows,
            window,
            auto_span(size),
        );
        if t.is_some() {
            self.warmup_trend = t;
        }
        if t.is_some_and(|t| t.stationary) {
            return Ok(true);
        }
        if self.windows >= AUTO_MAX_WINDOWS {
            return Err(GmlgError::Value(format!(
                "no stationary pile after {} grains of warm-up ({} windows of {window}): {}; the criterion: {AUTO_CRITERION}",
                self.windows * window,
                self.windows,
                self.warmup_trend
                    .map_or("too few windows for a trend".to_string(), |t| t.describe()),
            )));
        }
        Ok(false)
    }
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
    /// The trend test that ended an automatic warm-up (`--warmup auto`).
    pub warmup_trend: Option<TrendTest>,
    pub warmup_grains: u64,
    pub grains_measured: u64,
    pub grains_capped: u64,
    /// Warm-up grains whose avalanche hit the cap: activity that never ceased while the pile
    /// was filling (not in `grains.csv`).
    #[serde(default)]
    pub warmup_capped: u64,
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
            let mode = rules.support_memory();
            if mode != crate::ruleset::tables::MEMORY_OFF
                && c.update > 0
                && (c.support_hex.is_none()
                    || (mode == crate::ruleset::tables::MEMORY_CONTACTS)
                        != c.support_draws_hex.is_some())
            {
                return Err(GmlgError::Value(
                    "these rules use support memory (`memory` in support.rules), but the checkpoint does not hold the remembered support values (or draws) they need: it cannot be continued exactly".into(),
                ));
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
            st.capped_warmup += rec.capped as u64;
            if opts.warmup == Warmup::Auto && st.auto_grain(opts.cfg.size, rec.mass, rec.outflow)? {
                st.warming = false;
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
        generator: crate::engine::builtin::generator().into(),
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
        warmup_trend: st.warmup_trend.filter(|_| opts.warmup == Warmup::Auto),
        warmup_grains: st.warmup_grains,
        grains_measured: st.measured,
        grains_capped: st.capped_measured,
        warmup_capped: st.capped_warmup,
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
