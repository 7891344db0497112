//! Long runs of the half-pile experiment: warm-up, measurement, `grains.csv`, `run.json`,
//! atomic checkpoints and exact resume.

use super::checkpoint::{CHECKPOINT, Checkpoint, write_checkpoint};
use super::pile::{Pile, PileConfig};
use super::warmup::{AUTO_CRITERION, AUTO_MAX_WINDOWS, auto_span, auto_window, trend_test};
use crate::engine::rules::Rules;
use crate::error::GmlgError;
use crate::io::grains::{Columns, GrainRecord, HEADER};
use crate::io::run::{RunSummary, TrendTest, Warmup};
use crate::record::observer::{NoObserver, Observer};
use crate::ruleset::tables::{MEMORY_CONTACTS, MEMORY_OFF};
use std::io::{Seek, Write};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

/// The files of a pile run directory.
pub const GRAINS: &str = "grains.csv";
pub const RUN: &str = "run.json";
pub const OPTIONS: &str = "options.json";
pub const PICTURE: &str = "pile.png";
/// Every file a pile run writes (removed from a directory that is overwritten).
pub const OUTPUTS: [&str; 5] = [GRAINS, CHECKPOINT, RUN, PICTURE, OPTIONS];

/// The driver's state, saved in checkpoints: warm-up windows and measurement totals.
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
    /// Count a warm-up grain; with the automatic warm-up, end the warm-up when the pile is
    /// stationary.
    fn warmup_grain(&mut self, opts: &RunOptions, rec: &GrainRecord) -> Result<(), GmlgError> {
        self.warmup_grains += 1;
        self.capped_warmup += rec.capped as u64;
        if opts.warmup == Warmup::Auto && self.auto_grain(opts.cfg.size, rec.mass, rec.outflow)? {
            self.warming = false;
        }
        Ok(())
    }

    /// Feed one warm-up grain (the pile mass after it and its outflow) to the automatic
    /// warm-up's criterion for a pile of `size` columns: `Ok(true)` when the pile is stationary, an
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
            return Err(GmlgError::run(format!(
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

/// The default time between checkpoints: what a killed run loses at most (one is also written
/// when a run starts and when its warm-up ends).
pub const CHECKPOINT_EVERY: Duration = Duration::from_secs(60);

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
    run_pile_observed(opts, rules, resume, stop, progress, &mut NoObserver)
}

/// [`run_pile`], reporting the measured grains (numbered as in `grains.csv`) to `obs`; the
/// warm-up is not reported.
pub fn run_pile_observed(
    opts: &RunOptions,
    rules: &Rules,
    resume: Option<Checkpoint>,
    stop: &AtomicBool,
    progress: Progress,
    obs: &mut dyn Observer,
) -> Result<RunSummary, GmlgError> {
    let t0 = Instant::now();
    let (mut pile, mut st) = start(opts, rules, resume.as_ref())?;
    let covered = resume.as_ref().map(|c| Covered {
        bytes: c.csv_bytes,
        hash: c.csv_hash.clone(),
        rows: st.measured,
    });
    let mut csv = GrainsOut::open(&opts.out.join(GRAINS), covered)?;
    let ckpt_path = opts.out.join(CHECKPOINT);
    let save = |pile: &Pile, st: &DriverState, csv: &mut GrainsOut| -> Result<(), GmlgError> {
        csv.flush()?;
        let c = pile.checkpoint(
            rules,
            serde_json::to_value(st).expect("state serializes"),
            csv.written,
            csv.hash,
        );
        write_checkpoint(&ckpt_path, &c)
    };
    // A checkpoint from the start (a run killed before its first timed checkpoint can still be
    // resumed) and one when the warm-up ends (the longest stretch without output).
    if resume.is_none() {
        save(&pile, &st, &mut csv)?;
    }
    let mut last_ckpt = Instant::now();
    let mut interrupted = false;
    let mut session = (0u64, pile.world.update);
    let mut warm_seen = st.warming;
    loop {
        if st.warming
            && let Warmup::Grains(n) = opts.warmup
            && st.warmup_grains >= n
        {
            st.warming = false;
        }
        if warm_seen && !st.warming {
            save(&pile, &st, &mut csv)?;
            last_ckpt = Instant::now();
            warm_seen = false;
        }
        if !st.warming && st.measured >= opts.grains {
            break;
        }
        if stop.load(Ordering::Relaxed) {
            interrupted = true;
            break;
        }
        let u_before = pile.world.update;
        if st.warming {
            let rec = pile.drop_grain(rules)?;
            st.warmup_grain(opts, &rec)?;
            let total = if let Warmup::Grains(n) = opts.warmup {
                n
            } else {
                0
            };
            progress(st.warmup_grains, total, true);
        } else {
            let rec = GrainRecord {
                grain: st.measured,
                ..pile.drop_grain_observed(rules, st.measured, obs)?
            };
            csv.push(&rec)?;
            st.measured += 1;
            st.capped_measured += rec.capped as u64;
            st.outflow_measured += rec.outflow;
            st.updates_measured += pile.world.update - u_before;
            progress(st.measured, opts.grains, false);
        }
        session.0 += 1;
        if last_ckpt.elapsed() >= opts.checkpoint_every {
            save(&pile, &st, &mut csv)?;
            last_ckpt = Instant::now();
        }
    }
    save(&pile, &st, &mut csv)?;
    let summary = summary(
        opts,
        rules,
        &pile,
        &st,
        t0.elapsed().as_secs_f64(),
        session,
        interrupted,
    );
    // run.json last: a run that has one is complete (or marked interrupted).
    let img = crate::record::render::render(
        &pile.world,
        crate::record::render::picture_scale(pile.world.width, pile.world.height),
    );
    crate::record::render::write_png(&img, &opts.out.join(PICTURE))?;
    summary.write(&opts.out.join(RUN))?;
    if !interrupted {
        let _ = std::fs::remove_file(&ckpt_path);
    }
    Ok(summary)
}

/// The pile and driver state a run starts from: fresh, or a checkpoint made with these rules.
fn start(
    opts: &RunOptions,
    rules: &Rules,
    resume: Option<&Checkpoint>,
) -> Result<(Pile, DriverState), GmlgError> {
    let Some(c) = resume else {
        let st = DriverState {
            warming: opts.warmup != Warmup::Grains(0),
            ..Default::default()
        };
        return Ok((Pile::new(opts.cfg.clone())?, st));
    };
    let path = opts.out.join(CHECKPOINT);
    let scheme = crate::engine::rng::RANDOM_SCHEME;
    if c.random_scheme != scheme {
        return Err(GmlgError::checkpoint(
            &path,
            format!(
                "made with random-number scheme {}, this gmlg draws with scheme {scheme}: the run cannot be continued exactly; start it again",
                c.random_scheme
            ),
        ));
    }
    let hash = format!("{:016x}", rules.set.rules_hash());
    if c.rules_hash != hash {
        return Err(GmlgError::checkpoint(
            &path,
            format!(
                "made with rules {} but these rules hash to {hash}",
                c.rules_hash
            ),
        ));
    }
    let mode = rules.support_memory();
    if mode != MEMORY_OFF
        && c.update > 0
        && (c.support_hex.is_none() || (mode == MEMORY_CONTACTS) != c.support_draws_hex.is_some())
    {
        return Err(GmlgError::checkpoint(
            &path,
            "these rules use support memory (`memory` in support.rules), but the checkpoint does not hold the remembered support values (or draws) they need: it cannot be continued exactly",
        ));
    }
    let st: DriverState = serde_json::from_value(c.driver.clone())
        .map_err(|e| GmlgError::checkpoint(&path, format!("driver state: {e}")))?;
    Ok((Pile::restore(c)?, st))
}

/// `run.json` of a run: `session` is (grains dropped, first update) of this invocation.
fn summary(
    opts: &RunOptions,
    rules: &Rules,
    pile: &Pile,
    st: &DriverState,
    secs: f64,
    session: (u64, u64),
    interrupted: bool,
) -> RunSummary {
    let auto = opts.warmup == Warmup::Auto;
    RunSummary {
        gmlg_version: crate::VERSION.into(),
        random_scheme: crate::engine::rng::RANDOM_SCHEME,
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
        warmup: opts.warmup,
        warmup_criterion: auto.then(|| AUTO_CRITERION.to_string()),
        warmup_trend: st.warmup_trend.filter(|_| auto),
        warmup_grains: st.warmup_grains,
        grains_measured: st.measured,
        grains_capped: st.capped_measured,
        warmup_capped: st.capped_warmup,
        outflow_measured: st.outflow_measured,
        mass_final: pile.world.activity().0,
        updates_total: pile.world.update,
        updates_measured: st.updates_measured,
        wall_seconds: secs,
        grains_per_second: session.0 as f64 / secs.max(1e-9),
        updates_per_second: (pile.world.update - session.1) as f64 / secs.max(1e-9),
        interrupted,
    }
}

/// A run's `grains.csv`, open for appending after the bytes a checkpoint covers.
struct GrainsOut {
    path: PathBuf,
    csv: std::io::BufWriter<std::fs::File>,
    /// Bytes written so far (what a checkpoint covers), and their FNV-1a 64 hash.
    written: u64,
    hash: u64,
}

/// The prefix of `grains.csv` a checkpoint covers: its length, hash and rows below the header.
struct Covered {
    bytes: u64,
    hash: String,
    rows: u64,
}

/// Check that `path` still holds the prefix `c` a checkpoint covers (length, hash, this
/// version's header, one row per measured grain); its hash.
fn check_prefix(path: &Path, c: &Covered) -> Result<u64, GmlgError> {
    use std::io::Read;
    let refuse = |what: String| {
        GmlgError::input(
            path,
            format!("{what}: the run cannot be continued exactly; start it again"),
        )
    };
    let io = |e| GmlgError::io(format!("reading {}", path.display()), e);
    let (file, len) = match std::fs::File::open(path) {
        Ok(f) => {
            let len = f.metadata().map_err(io)?.len();
            (Some(f), len)
        }
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => (None, 0),
        Err(e) => return Err(io(e)),
    };
    // A shorter file (deleted, truncated or replaced since the checkpoint) would be padded
    // with NUL bytes, a hole in the data.
    let Some(file) = file.filter(|_| len >= c.bytes) else {
        return Err(refuse(format!(
            "holds {len} bytes but the checkpoint covers the first {}; the file was truncated or replaced after the checkpoint",
            c.bytes
        )));
    };
    // The covered prefix, streamed: its hash, its first line, its rows and its last byte.
    let mut r = std::io::BufReader::with_capacity(1 << 16, file.take(c.bytes));
    let mut h = crate::ruleset::tables::fnv1a(b"");
    let (mut head, mut in_head) = (Vec::new(), true);
    let (mut newlines, mut last) = (0u64, None);
    let mut buf = vec![0u8; 1 << 16];
    loop {
        let n = r.read(&mut buf).map_err(io)?;
        if n == 0 {
            break;
        }
        let b = &buf[..n];
        h = crate::ruleset::tables::fnv1a_extend(h, b);
        if in_head {
            match b.iter().position(|&x| x == b'\n') {
                Some(k) => {
                    head.extend_from_slice(&b[..k]);
                    in_head = false;
                }
                None => head.extend_from_slice(b),
            }
        }
        newlines += b.iter().filter(|&&x| x == b'\n').count() as u64;
        last = b.last().copied();
    }
    if format!("{h:016x}") != c.hash {
        return Err(refuse(format!(
            "its first {} bytes hash to {h:016x}, not to the checkpoint's {}; the file was changed after the checkpoint",
            c.bytes, c.hash
        )));
    }
    // Rows of another version would mix two widths in one file.
    if head != HEADER.as_bytes() {
        return Err(GmlgError::format(
            path,
            1,
            format!(
                "not this version's header ({HEADER}): resuming would mix rows of two widths; start the run again"
            ),
        ));
    }
    if last != Some(b'\n') {
        return Err(refuse(
            "the checkpoint's prefix ends in the middle of a row".into(),
        ));
    }
    let rows = newlines - 1; // the header's
    if rows != c.rows {
        return Err(refuse(format!(
            "its covered part holds {rows} rows but the checkpoint's driver state counts {} measured grains",
            c.rows
        )));
    }
    Ok(h)
}

impl GrainsOut {
    /// Open `path` for a fresh run (`covered` None: a new file with the header) or to continue
    /// after the prefix a checkpoint covers, which must be there unchanged.
    fn open(path: &Path, covered: Option<Covered>) -> Result<GrainsOut, GmlgError> {
        let io = |what: &str| {
            let ctx = format!("{what} {}", path.display());
            move |e| GmlgError::io(ctx, e)
        };
        // Checked before the file is opened (and created, if it was deleted).
        let hash = match &covered {
            None => crate::ruleset::tables::fnv1a(b""),
            Some(c) => check_prefix(path, c)?,
        };
        let file = std::fs::OpenOptions::new()
            .create(true)
            .write(true)
            .read(true)
            .truncate(false)
            .open(path)
            .map_err(io("opening"))?;
        let n = covered.as_ref().map_or(0, |c| c.bytes);
        file.set_len(n).map_err(io("truncating"))?;
        let mut csv = std::io::BufWriter::new(file);
        csv.seek(std::io::SeekFrom::End(0))
            .map_err(io("seeking in"))?;
        let mut out = GrainsOut {
            path: path.to_path_buf(),
            csv,
            written: n,
            hash,
        };
        if covered.is_none() {
            out.write(&format!("{HEADER}\n"))?;
        }
        Ok(out)
    }
    fn write(&mut self, line: &str) -> Result<(), GmlgError> {
        self.csv
            .write_all(line.as_bytes())
            .map_err(|e| GmlgError::io(format!("writing {}", self.path.display()), e))?;
        self.written += line.len() as u64;
        self.hash = crate::ruleset::tables::fnv1a_extend(self.hash, line.as_bytes());
        Ok(())
    }
    fn push(&mut self, rec: &GrainRecord) -> Result<(), GmlgError> {
        self.write(&format!("{}\n", rec.row(Columns::Motion)))
    }
    /// Flush and sync: the bytes a checkpoint is about to cover are on disk (a full disk or a
    /// failed write is an error here).
    fn flush(&mut self) -> Result<(), GmlgError> {
        self.csv
            .flush()
            .and_then(|()| self.csv.get_ref().sync_data())
            .map_err(|e| GmlgError::io(format!("writing {}", self.path.display()), e))
    }
}
