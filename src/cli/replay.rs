//! `gmlg replay`: a recording's summary, exact replay (re-simulation checked against every
//! recorded state hash), PNG frames and conversion to Rerun.

use super::args::{at_least_one, png_scale};
use super::fail::{DEFAULT, Failure, flagged, render, usage};
use super::record::{png_dir, png_sink};
use anyhow::{Context, Result};
use clap::Args;
use gmlg::GmlgError;
use gmlg::Rules;
use gmlg::error::Setting;
use gmlg::record::Sink;
use gmlg::record::render::{RenderOptions, check_image};
use gmlg::record::replay::{ReplayOptions, check_grain, read, replay};
use std::path::PathBuf;
use std::process::ExitCode;

/// Pixels per node spacing of the images in a `--to` Rerun file.
const RRD_SCALE: u32 = 4;

/// A replay that fails (a re-simulated state disagrees, the rules cannot replay it) ends the
/// command with exit code 1; a file that cannot be read is bad input (2, as `flagged` says).
fn failed(e: GmlgError) -> anyhow::Error {
    Failure {
        msg: render(&e, &DEFAULT),
        code: 1,
    }
    .into()
}

#[derive(Args)]
#[command(
    after_help = "Without --png or --to, replay checks the recording: it re-simulates every recorded stretch from its \
key frame with the recorded seed, parameters and rules, and compares the state hash of every recorded update (and every \
recorded state byte for byte). It refuses, saying why, when the rules, the gmlg version or the random-number scheme differ from the recording's \
(--no-verify renders the recorded frames only). --info only prints the summary.\n\nExamples:\n  \
gmlg pile --size 48 --grains 3000 --record-min-lifetime 200 --record big.mcap\n  gmlg replay big.mcap --info\n  \
gmlg replay big.mcap --to big.rrd && rerun big.rrd\n  gmlg replay big.mcap --grain 1234 --png frames/ --png-every 1"
)]
pub struct ReplayArgs {
    /// A recording made with `--record FILE.mcap`.
    file: PathBuf,
    /// Print the summary only (parameters, selection, channels, grains, avalanches).
    #[arg(long)]
    info: bool,
    /// Render PNG frames into DIR.
    #[arg(long, value_name = "DIR")]
    png: Option<PathBuf>,
    /// A PNG frame every K updates (plus each stretch's first).
    #[arg(long, value_name = "K", default_value_t = 1, value_parser = at_least_one::<u64>)]
    png_every: u64,
    /// Pixels per node spacing of the PNG frames.
    #[arg(long, value_name = "S", default_value_t = 8, value_parser = png_scale)]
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

pub fn run(a: ReplayArgs) -> Result<ExitCode> {
    if let Some(d) = &a.rules {
        super::args::rules_dir("--rules ", d)?;
    }
    // The options are checked before the recording is read, and the summary printed once the
    // replay is set up: a refused invocation prints and writes nothing.
    if let Some(t) = &a.to {
        if t.extension().and_then(|e| e.to_str()) != Some("rrd") {
            return Err(usage(format!(
                "--to {}: the file name must end in .rrd",
                t.display()
            )));
        }
        if !cfg!(feature = "rerun") {
            return Err(usage(format!(
                "--to {}: this gmlg was built without the `rerun` feature",
                t.display()
            )));
        }
    }
    if let Some(d) = &a.png {
        png_dir(d)?;
    }
    let rec = read(&a.file, a.allow_truncated).map_err(flagged(&DEFAULT))?;
    if let Some(g) = a.grain {
        check_grain(&a.file, &rec, g).map_err(flagged(&DEFAULT))?;
    }
    if a.info {
        print!("{}", rec.summary());
        return Ok(ExitCode::SUCCESS);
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
    let (w, h) = (rec.meta.width, rec.meta.height);
    if a.to.is_some() {
        check_image(Setting::RecordScale, w, h, RRD_SCALE).map_err(flagged(&DEFAULT))?;
    }
    if let Some(d) = &a.png {
        let image = RenderOptions {
            scale: a.png_scale,
            arrows: a.png_arrows,
        };
        sinks.push(png_sink(d, a.png_every, image, (w, h))?);
    }
    #[cfg(feature = "rerun")]
    if let Some(t) = &a.to {
        sinks.push(Box::new(gmlg::record::rrd_out::RrdSink::create(
            t,
            a.every.unwrap_or(rec.meta.selection.every).max(1),
            RenderOptions {
                scale: RRD_SCALE,
                arrows: false,
            },
        )?));
    }
    print!("{}", rec.summary());
    let bar = super::bar(rec.metrics.len() as u64, a.quiet, "updates");
    bar.set_prefix("replay");
    let opts = ReplayOptions {
        grain: a.grain,
        verify: !a.no_verify,
    };
    let res = replay(&a.file, &rec, &rules, &opts, &mut sinks, &|done, _| {
        bar.set_position(done)
    });
    bar.finish_and_clear();
    let sum = res.map_err(failed)?;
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
    Ok(ExitCode::SUCCESS)
}
