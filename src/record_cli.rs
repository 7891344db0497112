//! `--record`/`--png` options of gas, pile and silo, and `gmlg replay`.

use anyhow::{Context, Result, bail};
use clap::Args;
use gmlg::record::replay::{ReplayOptions, read, replay};
use gmlg::record::{Meta, Recorder, Selection, Sink};
use gmlg::render::RenderOptions;
use gmlg::{Rules, World};
use std::path::{Path, PathBuf};

#[derive(Args, Clone, Debug, Default)]
#[command(next_help_heading = "Recording")]
pub(crate) struct RecordArgs {
    /// Record to FILE.mcap (Foxglove: lattice image, exact state, metrics, events) or FILE.rrd
    /// (Rerun). Replay, convert or render it with `gmlg replay`.
    #[arg(long, value_name = "FILE")]
    pub(crate) record: Option<PathBuf>,
    /// Record only grains A..B (A included, B excluded; `A..` = from A on; `N` = one grain),
    /// numbered as in grains.csv (pile) or in pouring order (silo).
    #[arg(long, value_name = "A..B")]
    pub(crate) record_grains: Option<String>,
    /// Record only avalanches that last at least T updates (pile; each avalanche's starting
    /// state is held until its lifetime is known, and a kept one is re-simulated exactly).
    #[arg(long, value_name = "T")]
    pub(crate) record_min_lifetime: Option<u64>,
    /// A lattice frame (image and exact state) every K updates, plus the first of each
    /// recorded grain; metrics and events are kept for every update. `gmlg replay`
    /// re-simulates the updates between frames exactly.
    #[arg(long, value_name = "K", default_value_t = 1)]
    pub(crate) record_every: u64,
    /// Pixels per node spacing of the recorded lattice image.
    #[arg(long, value_name = "S", default_value_t = 4)]
    pub(crate) record_scale: u32,
    /// Also write PNG frames into DIR (names sort in time order), under the same selection.
    #[arg(long, value_name = "DIR")]
    pub(crate) png: Option<PathBuf>,
    /// A PNG frame every K updates (plus the first of each recorded grain).
    #[arg(long, value_name = "K", default_value_t = 10)]
    pub(crate) png_every: u64,
    /// Pixels per node spacing of the PNG frames.
    #[arg(long, value_name = "S", default_value_t = 8)]
    pub(crate) png_scale: u32,
    /// Draw each node's net velocity as an arrow in the PNG frames.
    #[arg(long)]
    pub(crate) png_arrows: bool,
}

impl RecordArgs {
    pub(crate) fn active(&self) -> bool {
        self.record.is_some() || self.png.is_some()
    }

    /// Check the options for an experiment (`gas`, `pile`, `silo`).
    pub(crate) fn selection(&self, experiment: &str) -> Result<Selection, String> {
        if !self.active() && (self.record_grains.is_some() || self.record_min_lifetime.is_some()) {
            return Err(
                "--record-grains and --record-min-lifetime need --record FILE or --png DIR".into(),
            );
        }
        if self.record_every == 0 || self.png_every == 0 {
            return Err("--record-every and --png-every must be at least 1".into());
        }
        if self.record_scale < 1 || self.png_scale < 2 {
            return Err("--record-scale must be at least 1 and --png-scale at least 2".into());
        }
        if let Some(p) = &self.record {
            match p.extension().and_then(|e| e.to_str()) {
                Some("mcap") => {}
                Some("rrd") => {
                    if !cfg!(feature = "rerun") {
                        return Err(format!(
                            "--record {}: this gmlg was built without the `rerun` feature; rebuild with default features or record to .mcap",
                            p.display()
                        ));
                    }
                }
                _ => {
                    return Err(format!(
                        "--record {}: the file name must end in .mcap (Foxglove) or .rrd (Rerun)",
                        p.display()
                    ));
                }
            }
        }
        let grains = self
            .record_grains
            .as_deref()
            .map(Selection::parse_grains)
            .transpose()?;
        match experiment {
            "gas" if grains.is_some() || self.record_min_lifetime.is_some() => {
                return Err(
                    "--record-grains and --record-min-lifetime apply to pile and silo runs; a gas has no grains"
                        .into(),
                );
            }
            "silo" if self.record_min_lifetime.is_some() => {
                return Err("--record-min-lifetime applies to the pile (the silo's avalanches overlap); use --record-grains".into());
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
    pub(crate) fn recorder(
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
        let sel = self
            .selection(experiment)
            .unwrap_or_else(|m| crate::usage(m));
        if sel.min_lifetime.is_some() && rules.support_memory() != gmlg::ruleset::tables::MEMORY_OFF
        {
            bail!(
                "--record-min-lifetime re-simulates each kept avalanche from its starting state, which does not hold the support memory these rules use (`memory` in support.rules): it cannot be exact; use --record-grains"
            );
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
            sinks.push(open_sink(p, &meta, self.record_every, self.record_scale)?);
        }
        if let Some(d) = &self.png {
            sinks.push(Box::new(gmlg::record::png_out::PngSink::create(
                d,
                self.png_every,
                RenderOptions {
                    scale: self.png_scale,
                    arrows: self.png_arrows,
                },
            )?));
        }
        Ok(Some(Recorder::new(sinks, sel, rules, seed, active_region)))
    }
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
        _ => bail!(
            "{}: the file name must end in .mcap{}",
            p.display(),
            if cfg!(feature = "rerun") {
                " or .rrd"
            } else {
                " (this gmlg was built without the `rerun` feature, so no .rrd)"
            }
        ),
    }
}

/// A flag that Ctrl-C sets when `enabled` (a recorded run then ends cleanly, its file closed
/// and readable); otherwise Ctrl-C keeps its default meaning.
pub(crate) fn stop_on_ctrl_c(enabled: bool) -> std::sync::Arc<std::sync::atomic::AtomicBool> {
    let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    if enabled {
        let s = stop.clone();
        let _ = ctrlc::set_handler(move || s.store(true, std::sync::atomic::Ordering::Relaxed));
    }
    stop
}

/// Close a recorder and tell the user what was written.
pub(crate) fn finish(rec: Option<Recorder>, quiet: bool) -> Result<()> {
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

#[derive(Args)]
#[command(
    after_help = "Without --png or --to, replay checks the recording: it re-simulates every recorded stretch from its \
key frame with the recorded seed, parameters and rules, and compares the state hash of every recorded update (and every \
recorded state byte for byte). It refuses, saying why, when the rules or the gmlg version differ from the recording's \
(--no-verify renders the recorded frames only). --info only prints the summary.\n\nExamples:\n  \
gmlg pile --size 48 --grains 3000 --record-min-lifetime 200 --record big.mcap\n  gmlg replay big.mcap --info\n  \
gmlg replay big.mcap --to big.rrd && rerun big.rrd\n  gmlg replay big.mcap --grain 1234 --png frames/ --png-every 1"
)]
pub(crate) struct ReplayArgs {
    /// A recording made with `--record FILE.mcap`.
    file: PathBuf,
    /// Print the summary only (parameters, selection, channels, grains, avalanches).
    #[arg(long)]
    info: bool,
    /// Render PNG frames into DIR.
    #[arg(long, value_name = "DIR")]
    png: Option<PathBuf>,
    /// A PNG frame every K updates (plus each stretch's first).
    #[arg(long, value_name = "K", default_value_t = 1)]
    png_every: u64,
    /// Pixels per node spacing of the PNG frames.
    #[arg(long, value_name = "S", default_value_t = 8)]
    png_scale: u32,
    /// Draw each node's net velocity as an arrow in the PNG frames.
    #[arg(long)]
    png_arrows: bool,
    /// Convert to a Rerun recording FILE.rrd (open with `rerun FILE.rrd`).
    #[arg(long, value_name = "FILE.rrd")]
    to: Option<PathBuf>,
    /// Frames for --to every K updates (default: the recording's --record-every).
    #[arg(long, value_name = "K")]
    every: Option<u64>,
    /// Only the avalanche of grain N.
    #[arg(long, value_name = "N")]
    grain: Option<u64>,
    /// Rule directory the recording was made with (default: its recorded --rules directory if
    /// it still exists, else the built-in rules).
    #[arg(long, value_name = "DIR")]
    rules: Option<PathBuf>,
    /// Do not re-simulate: use the recorded frames only (for recordings of other rules or
    /// versions).
    #[arg(long)]
    no_verify: bool,
    /// Replay what is readable of a file cut short (a run killed without warning).
    #[arg(long)]
    allow_truncated: bool,
    /// No progress bar.
    #[arg(long)]
    quiet: bool,
}

pub(crate) fn run_replay(a: ReplayArgs) -> Result<()> {
    let rec = match read(&a.file, a.allow_truncated) {
        Ok(r) => r,
        Err(e) => {
            eprintln!("error: {e}");
            std::process::exit(1);
        }
    };
    print!("{}", rec.summary());
    if a.info {
        return Ok(());
    }
    let rules_dir = a.rules.clone().or_else(|| {
        rec.meta
            .rules_dir
            .as_ref()
            .map(PathBuf::from)
            .filter(|p| p.is_dir())
    });
    let rules = Rules::load(rules_dir.as_deref(), rec.meta.params)
        .with_context(|| "loading the rules for the replay".to_string())?;
    let mut sinks: Vec<Box<dyn Sink>> = Vec::new();
    if let Some(d) = &a.png {
        sinks.push(Box::new(gmlg::record::png_out::PngSink::create(
            d,
            a.png_every.max(1),
            RenderOptions {
                scale: a.png_scale.max(2),
                arrows: a.png_arrows,
            },
        )?));
    }
    if let Some(t) = &a.to {
        if t.extension().and_then(|e| e.to_str()) != Some("rrd") {
            crate::usage(format!(
                "--to {}: the file name must end in .rrd",
                t.display()
            ));
        }
        #[cfg(feature = "rerun")]
        sinks.push(Box::new(gmlg::record::rrd_out::RrdSink::create(
            t,
            a.every.unwrap_or(rec.meta.selection.every).max(1),
            RenderOptions {
                scale: 4,
                arrows: false,
            },
        )?));
        #[cfg(not(feature = "rerun"))]
        crate::usage(format!(
            "--to {}: this gmlg was built without the `rerun` feature",
            t.display()
        ));
    }
    let bar = crate::bar(rec.metrics.len() as u64, a.quiet, "updates");
    bar.set_prefix("replay");
    let opts = ReplayOptions {
        grain: a.grain,
        verify: !a.no_verify,
    };
    let res = replay(&a.file, &rec, &rules, &opts, &mut sinks, &|done, _| {
        bar.set_position(done)
    });
    bar.finish_and_clear();
    let sum = match res {
        Ok(s) => s,
        Err(e) => {
            eprintln!("error: {e}");
            std::process::exit(1);
        }
    };
    if opts.verify {
        println!(
            "exact replay: {} stretch(es), {} updates re-simulated, {} recorded state hashes and {} recorded states matched",
            sum.stretches, sum.simulated, sum.hashes_matched, sum.states_matched
        );
    } else {
        println!(
            "replayed the recorded frames only (--no-verify): {} frames",
            sum.frames_out
        );
    }
    for s in &mut sinks {
        println!("wrote {}", s.finish()?);
    }
    Ok(())
}
