//! The `--record`/`--png` options of gas, pile and silo: what to record, and the recorder
//! that does it.

use super::args::{at_least_one, png_scale, record_scale};
use super::fail::{DEFAULT, flagged, usage};
use anyhow::{Context, Result};
use clap::Args;
use gmlg::error::{ErrorKind, GmlgError, Setting};
use gmlg::record::render::{RenderOptions, check_image};
use gmlg::record::{Meta, Recorder, Selection, Sink};
use gmlg::{Rules, World};
use std::path::{Path, PathBuf};
use std::process::ExitCode;

#[derive(Args, Clone, Debug, Default)]
#[command(next_help_heading = "Recording")]
pub struct RecordArgs {
    /// Record to FILE.mcap (Foxglove: lattice image, exact state, metrics, events) or FILE.rrd
    /// (Rerun). Replay, convert or render it with `gmlg replay`.
    #[arg(long, value_name = "FILE")]
    pub record: Option<PathBuf>,
    /// Record only grains A..B (A included, B excluded; `A..` = from A on; `N` = one grain),
    /// numbered as in grains.csv (pile) or in pouring order (silo).
    #[arg(long, value_name = "A..B")]
    pub record_grains: Option<String>,
    /// Record only avalanches that last at least T updates (pile; each avalanche's starting
    /// state is held until its lifetime is known, and a kept one is re-simulated exactly).
    #[arg(long, value_name = "T")]
    pub record_min_lifetime: Option<u64>,
    /// A lattice frame (image and exact state) every K updates, plus the first of each
    /// recorded grain; metrics and events are kept for every update. `gmlg replay`
    /// re-simulates the updates between frames exactly.
    #[arg(long, value_name = "K", default_value_t = 1, value_parser = at_least_one::<u64>)]
    pub record_every: u64,
    /// Pixels per node spacing of the recorded lattice image.
    #[arg(long, value_name = "S", default_value_t = 4, value_parser = record_scale)]
    pub record_scale: u32,
    /// Also write PNG frames into DIR (names sort in time order), under the same selection.
    #[arg(long, value_name = "DIR")]
    pub png: Option<PathBuf>,
    /// A PNG frame every K updates (plus the first of each recorded grain).
    #[arg(long, value_name = "K", default_value_t = 10, value_parser = at_least_one::<u64>)]
    pub png_every: u64,
    /// Pixels per node spacing of the PNG frames.
    #[arg(long, value_name = "S", default_value_t = 8, value_parser = png_scale)]
    pub png_scale: u32,
    /// Draw each node's net velocity as an arrow in the PNG frames.
    #[arg(long)]
    pub png_arrows: bool,
}

impl RecordArgs {
    pub fn active(&self) -> bool {
        self.record.is_some() || self.png.is_some()
    }

    /// Check the options for an experiment (`gas`, `pile`, `silo`) before anything is
    /// written: the selection, and a recording file that can be created and is not already
    /// there (unless `overwrite`).
    pub fn check(&self, experiment: &str, overwrite: Overwrite) -> Result<()> {
        self.selection(experiment)?;
        if let Some(d) = &self.png {
            png_dir(d)?;
        }
        if let Some(p) = &self.record {
            if p.exists() && overwrite == Overwrite::Resuming {
                return Err(usage(format!(
                    "--record {}: the file exists, and a resumed run never adds to or overwrites a recording: record this part into a new file (e.g. --record {})",
                    p.display(),
                    next_segment(p).display()
                )));
            }
            if p.exists() && overwrite == Overwrite::No {
                return Err(usage(format!(
                    "--record {}: the file exists; use --force to overwrite it, or record into a new file",
                    p.display()
                )));
            }
            let parent = p.parent().filter(|d| !d.as_os_str().is_empty());
            if let Some(d) = parent.filter(|d| !d.is_dir()) {
                return Err(usage(format!(
                    "--record {}: the directory {} does not exist",
                    p.display(),
                    d.display()
                )));
            }
        }
        Ok(())
    }

    /// What to record, for an experiment (`gas`, `pile`, `silo`).
    pub fn selection(&self, experiment: &str) -> Result<Selection> {
        if !self.active() && (self.record_grains.is_some() || self.record_min_lifetime.is_some()) {
            return Err(usage(
                "--record-grains and --record-min-lifetime need --record FILE or --png DIR",
            ));
        }
        if let Some(p) = &self.record {
            match p.extension().and_then(|e| e.to_str()) {
                Some("mcap") => {}
                Some("rrd") => {
                    if !cfg!(feature = "rerun") {
                        return Err(usage(format!(
                            "--record {}: this gmlg was built without the `rerun` feature; rebuild with default features or record to .mcap",
                            p.display()
                        )));
                    }
                }
                _ => {
                    return Err(usage(format!(
                        "--record {}: the file name must end in .mcap (Foxglove) or .rrd (Rerun)",
                        p.display()
                    )));
                }
            }
        }
        let grains = self
            .record_grains
            .as_deref()
            .map(Selection::parse_grains)
            .transpose()
            .map_err(flagged(&DEFAULT))?;
        match experiment {
            "gas" if grains.is_some() || self.record_min_lifetime.is_some() => {
                return Err(usage(
                    "--record-grains and --record-min-lifetime apply to pile and silo runs; a gas has no grains",
                ));
            }
            "silo" if self.record_min_lifetime.is_some() => {
                return Err(usage(
                    "--record-min-lifetime applies to the pile (the silo's avalanches overlap); use --record-grains",
                ));
            }
            _ => {}
        }
        Ok(Selection {
            grains,
            min_lifetime: self.record_min_lifetime,
            every: self.record_every,
        })
    }

    /// The recorder for a run on `w` (None when nothing is to be recorded).
    #[allow(clippy::too_many_arguments)]
    pub fn recorder(
        &self,
        experiment: &str,
        rules: &Rules,
        rules_dir: Option<&Path>,
        seed: u64,
        w: &World,
        active_region: bool,
        config: serde_json::Value,
    ) -> Result<Option<Recorder>> {
        if !self.active() {
            return Ok(None);
        }
        let sel = self.selection(experiment)?;
        if sel.min_lifetime.is_some() && rules.support_memory() != gmlg::ruleset::tables::MEMORY_OFF
        {
            return Err(usage(
                "--record-min-lifetime re-simulates each kept avalanche from its starting state, which does not hold the support memory these rules use (`memory` in support.rules): it cannot be exact; use --record-grains",
            ));
        }
        let meta = Meta::new(
            experiment,
            rules,
            rules_dir,
            seed,
            (w, active_region),
            sel.clone(),
            config,
        );
        let mut sinks: Vec<Box<dyn Sink>> = Vec::new();
        if let Some(p) = &self.record {
            check_image(Setting::RecordScale, w.width, w.height, self.record_scale)
                .map_err(flagged(&DEFAULT))?;
            sinks.push(open_sink(p, &meta, self.record_every, self.record_scale)?);
        }
        if let Some(d) = &self.png {
            let image = RenderOptions {
                scale: self.png_scale,
                arrows: self.png_arrows,
            };
            sinks.push(png_sink(d, self.png_every, image, (w.width, w.height))?);
        }
        Ok(Some(Recorder::new(sinks, sel, rules, seed, active_region)))
    }
}

/// A `--png DIR` that is a file is refused before anything is written.
pub fn png_dir(d: &Path) -> Result<()> {
    if d.exists() && !d.is_dir() {
        return Err(usage(format!(
            "--png {}: is a file, not a directory",
            d.display()
        )));
    }
    Ok(())
}

/// A `--png DIR` that cannot be used, named by its flag (the library's error is about an
/// output directory, which the commands otherwise call `--out`).
pub fn png_err(e: GmlgError) -> anyhow::Error {
    match e.kind() {
        ErrorKind::OutputDir { path, problem } => {
            usage(format!("--png {}: {problem}", path.display()))
        }
        _ => flagged(&DEFAULT)(e),
    }
}

/// The `--png DIR` sink of frames of a `width` × `height` lattice, its pictures' memory
/// checked first.
pub fn png_sink(
    dir: &Path,
    every: u64,
    image: RenderOptions,
    (width, height): (usize, usize),
) -> Result<Box<dyn Sink>> {
    check_image(Setting::PngScale, width, height, image.scale).map_err(flagged(&DEFAULT))?;
    Ok(Box::new(
        gmlg::record::png_out::PngSink::create(dir, every, image).map_err(png_err)?,
    ))
}

/// Whether `--record` may replace an existing file.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Overwrite {
    No,
    /// `--force`.
    Yes,
    /// A resumed run: never (its recording so far is in that file).
    Resuming,
}

impl Overwrite {
    pub fn forced(force: bool) -> Overwrite {
        if force { Overwrite::Yes } else { Overwrite::No }
    }
}

/// The first free `STEM-K.EXT` (K = 2, 3, …) beside `p`: the next segment of a recording.
fn next_segment(p: &Path) -> PathBuf {
    let stem = p
        .file_stem()
        .map_or_else(String::new, |s| s.to_string_lossy().into_owned());
    let ext = p
        .extension()
        .map_or_else(String::new, |e| format!(".{}", e.to_string_lossy()));
    (2..)
        .map(|k| p.with_file_name(format!("{stem}-{k}{ext}")))
        .find(|c| !c.exists())
        .expect("a free name")
}

/// An MCAP or Rerun sink by the file's extension.
fn open_sink(p: &Path, meta: &Meta, every: u64, scale: u32) -> Result<Box<dyn Sink>> {
    let image = RenderOptions {
        scale,
        arrows: false,
    };
    match p.extension().and_then(|e| e.to_str()) {
        Some("mcap") => Ok(Box::new(gmlg::record::mcap_out::McapSink::create(
            p, meta, every, image,
        )?)),
        #[cfg(feature = "rerun")]
        Some("rrd") => Ok(Box::new(gmlg::record::rrd_out::RrdSink::create(
            p, every, image,
        )?)),
        _ => Err(usage(format!(
            "{}: the file name must end in .mcap{}",
            p.display(),
            if cfg!(feature = "rerun") {
                " or .rrd"
            } else {
                " (this gmlg was built without the `rerun` feature, so no .rrd)"
            }
        ))),
    }
}

/// The flag that SIGINT, SIGTERM or SIGHUP sets in a recorded run (which then ends cleanly,
/// its file closed and readable); without a recording the signals keep their default meaning.
pub fn stop_on_signal(recording: bool) -> &'static std::sync::atomic::AtomicBool {
    super::signals::catch_if(recording)
}

/// After a recorded run: the exit code and message if a signal stopped it (the recording is
/// closed; the run's other outputs are not written, since they would describe a partial run).
pub fn interrupted() -> Option<ExitCode> {
    let sig = super::signals::caught()?;
    eprintln!(
        "interrupted by {}: the recording is closed and readable; no other outputs written",
        super::signals::name(sig)
    );
    Some(super::signals::exit_code(sig))
}

/// Close a recorder and tell the user what was written.
pub fn finish(rec: Option<Recorder>, quiet: bool) -> Result<()> {
    if let Some(r) = rec {
        let stats = r.stats;
        let lines = r.finish().context("finishing the recording")?;
        if !quiet {
            for l in lines {
                eprintln!("recorded {l}");
            }
            if stats.grains_dropped > 0 || stats.grains_kept > 0 {
                eprintln!(
                    "recorded grains: {} kept, {} left out by the selection",
                    stats.grains_kept, stats.grains_dropped
                );
            }
        }
    }
    Ok(())
}
