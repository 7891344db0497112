//! PNG frames: one picture per recorded frame, named `frame_u<update, 12 digits>.png` so that
//! names sort in time order.

use super::render::{RenderOptions, render_state, write_png};
use super::{Frame, Sink};
use crate::error::{GmlgError, OutputProblem};
use std::path::{Path, PathBuf};

pub struct PngSink {
    dir: PathBuf,
    every: u64,
    opts: RenderOptions,
    written: u64,
}

/// File name of the frame before update `update`.
pub fn frame_name(update: u64) -> String {
    format!("frame_u{update:012}.png")
}

impl PngSink {
    /// Frames into `dir` (created if missing; refused if it is a file).
    pub fn create(dir: &Path, every: u64, opts: RenderOptions) -> Result<PngSink, GmlgError> {
        let fail = |problem| GmlgError::output_dir(dir, problem);
        if dir.exists() && !dir.is_dir() {
            return Err(fail(OutputProblem::NotADirectory));
        }
        std::fs::create_dir_all(dir).map_err(|e| fail(OutputProblem::Create(e)))?;
        Ok(PngSink {
            dir: dir.to_path_buf(),
            every: every.max(1),
            opts,
            written: 0,
        })
    }
}

impl Sink for PngSink {
    fn every(&self) -> u64 {
        self.every
    }
    fn frame(&mut self, f: &Frame) -> Result<(), GmlgError> {
        let s = &f.snap;
        let img = render_state(s.width, s.height, &s.node, &s.hb, &self.opts);
        write_png(&img, &self.dir.join(frame_name(s.update)))?;
        self.written += 1;
        Ok(())
    }
    fn finish(&mut self) -> Result<String, GmlgError> {
        Ok(format!(
            "{}: {} PNG frames",
            self.dir.display(),
            self.written
        ))
    }
}
