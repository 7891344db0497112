//! The Rerun sink (cargo feature `rerun`): a `.rrd` file to open with `rerun FILE.rrd`.
//!
//! Entities: `/lattice` (static annotation context: one class per node content),
//! `/lattice/nodes` (Points2D at the true hexagonal positions, class ids, radii growing with
//! the particle count), `/lattice/image` (the `--png` picture), `/metrics/<name>` (Scalars),
//! `/events` (TextLog). Timelines: `update` and `grain`.

use super::render::{RenderOptions, render_state};
use super::{Event, Frame, Metrics, Sink, class};
use crate::error::GmlgError;
use std::path::{Path, PathBuf};

/// Entity paths, as logged.
pub const NODES: &str = "lattice/nodes";
pub const IMAGE: &str = "lattice/image";
pub const ANNOTATIONS: &str = "lattice";
pub const EVENTS: &str = "events";
/// The metrics logged as `/metrics/<name>`.
pub const METRIC_NAMES: [&str; 6] = [
    "mass",
    "movers",
    "outflow",
    "kinetic",
    "potential",
    "fluidized",
];

pub struct RrdSink {
    path: PathBuf,
    rec: Option<rerun::RecordingStream>,
    every: u64,
    image: RenderOptions,
    frames: u64,
    metrics: u64,
    events: u64,
}

fn err(path: &Path, e: impl std::fmt::Display) -> GmlgError {
    GmlgError::io(
        format!("writing {}", path.display()),
        std::io::Error::other(e.to_string()),
    )
}

impl RrdSink {
    pub fn create(path: &Path, every: u64, image: RenderOptions) -> Result<RrdSink, GmlgError> {
        // Fail early and plainly on an unwritable path (rerun's own error is less direct).
        std::fs::File::create(path)
            .map_err(|e| GmlgError::io(format!("creating {}", path.display()), e))?;
        let rec = rerun::RecordingStreamBuilder::new("gmlg")
            .save(path)
            .map_err(|e| err(path, e))?;
        let classes: Vec<(u16, &str, rerun::Rgba32)> = class::ALL
            .iter()
            .map(|(id, label, c)| {
                (
                    *id as u16,
                    *label,
                    rerun::Rgba32::from_rgb(c[0], c[1], c[2]),
                )
            })
            .collect();
        rec.log_static(ANNOTATIONS, &rerun::AnnotationContext::new(classes))
            .map_err(|e| err(path, e))?;
        Ok(RrdSink {
            path: path.to_path_buf(),
            rec: Some(rec),
            every: every.max(1),
            image,
            frames: 0,
            metrics: 0,
            events: 0,
        })
    }

    fn rec(&self) -> Result<&rerun::RecordingStream, GmlgError> {
        self.rec
            .as_ref()
            .ok_or_else(|| err(&self.path, "the recording is already closed"))
    }

    fn time(&self, update: u64, grain: Option<u64>) -> Result<(), GmlgError> {
        let r = self.rec()?;
        r.set_time_sequence("update", update as i64);
        if let Some(g) = grain {
            r.set_time_sequence("grain", g as i64);
        }
        Ok(())
    }
}

/// Positions (lattice units, y up), class ids and radii of the nodes that hold particles or
/// geometry.
pub fn node_points(f: &Frame) -> (Vec<[f32; 2]>, Vec<u16>, Vec<f32>) {
    let s = &f.snap;
    let xs = 3f32.sqrt() / 2.0;
    let (mut pos, mut ids, mut radii) = (Vec::new(), Vec::new(), Vec::new());
    let fallback;
    let classes = match &f.classes {
        Some(c) => c,
        None => {
            fallback = super::classify(&s.node, &s.hb, &[]);
            &fallback
        }
    };
    for i in 0..s.width {
        for j in 0..s.height {
            let k = i * s.height + j;
            let c = classes[k];
            if c == class::EMPTY {
                continue;
            }
            let n = (s.node[k] & 0x7f).count_ones() + (s.hb[k] & 0x3f).count_ones();
            pos.push([
                i as f32 * xs,
                // Rerun's 2D views put y downwards: negate so the pile stands upright.
                -(j as f32 + (i & 1) as f32 / 2.0),
            ]);
            ids.push(c as u16);
            radii.push(if n == 0 {
                0.45
            } else {
                0.15 + 0.045 * n as f32
            });
        }
    }
    (pos, ids, radii)
}

impl Sink for RrdSink {
    fn every(&self) -> u64 {
        self.every
    }
    fn wants_classes(&self) -> bool {
        true
    }
    fn frame(&mut self, f: &Frame) -> Result<(), GmlgError> {
        self.time(f.snap.update, f.grain)?;
        let (pos, ids, radii) = node_points(f);
        let s = &f.snap;
        let img = render_state(s.width, s.height, &s.node, &s.hb, &self.image);
        let r = self.rec()?;
        r.log(
            NODES,
            &rerun::Points2D::new(pos)
                .with_class_ids(ids)
                .with_radii(radii),
        )
        .map_err(|e| err(&self.path, e))?;
        r.log(
            IMAGE,
            &rerun::Image::from_rgb24(img.rgb, [img.width, img.height]),
        )
        .map_err(|e| err(&self.path, e))?;
        self.frames += 1;
        Ok(())
    }
    fn metrics(&mut self, m: &Metrics) -> Result<(), GmlgError> {
        self.time(m.update, m.grain)?;
        let r = self.rec()?;
        for (name, v) in METRIC_NAMES.iter().zip([
            m.mass,
            m.movers,
            m.outflow,
            m.kinetic,
            m.potential,
            m.fluidized,
        ]) {
            r.log(format!("metrics/{name}"), &rerun::Scalars::single(v as f64))
                .map_err(|e| err(&self.path, e))?;
        }
        self.metrics += 1;
        Ok(())
    }
    fn event(&mut self, e: &Event) -> Result<(), GmlgError> {
        self.time(e.update(), e.grain())?;
        self.rec()?
            .log(EVENTS, &rerun::TextLog::new(e.text()))
            .map_err(|x| err(&self.path, x))?;
        self.events += 1;
        Ok(())
    }
    fn finish(&mut self) -> Result<String, GmlgError> {
        if let Some(r) = self.rec.take() {
            r.flush_blocking().map_err(|e| err(&self.path, e))?;
            drop(r);
            // What the sink's writes left unreported (a full disk) surfaces here.
            std::fs::File::open(&self.path)
                .and_then(|f| f.sync_all())
                .map_err(|e| GmlgError::io(format!("writing {}", self.path.display()), e))?;
        }
        let size = std::fs::metadata(&self.path).map(|m| m.len()).unwrap_or(0);
        Ok(format!(
            "{}: {} frames (points + image), {} metrics, {} events, {} (open with `rerun {}`)",
            self.path.display(),
            self.frames,
            self.metrics,
            self.events,
            super::mcap_out::human_bytes(size),
            self.path.display()
        ))
    }
}
