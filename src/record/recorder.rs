//! The recorder: an [`Observer`] that applies a [`Selection`], holds avalanches back until
//! their lifetime is known, and hands what it keeps to its [`Sink`]s.

use super::message::{Event, Frame, Metrics, Selection, Snapshot};
use super::observer::Observer;
use crate::engine::rules::Rules;
use crate::engine::step::StepStats;
use crate::engine::world::{GEOM, World};
use crate::error::GmlgError;
use crate::io::grains::GrainRecord;

/// A destination of recorded data.
pub trait Sink: Send {
    /// A frame every this many updates (plus key frames).
    fn every(&self) -> u64;
    /// Whether frames must carry node classes (costs a support sweep per frame).
    fn wants_classes(&self) -> bool {
        false
    }
    fn frame(&mut self, f: &Frame) -> Result<(), GmlgError>;
    fn metrics(&mut self, _m: &Metrics) -> Result<(), GmlgError> {
        Ok(())
    }
    fn event(&mut self, _e: &Event) -> Result<(), GmlgError> {
        Ok(())
    }
    /// Close the output; returns a line for the user (file, size, counts).
    fn finish(&mut self) -> Result<String, GmlgError>;
}

enum Item {
    Frame(Box<Frame>),
    Metrics(Metrics),
    Event(Event),
}

/// Counts of what a recorder kept.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize)]
pub struct RecordStats {
    pub frames: u64,
    pub metrics: u64,
    pub events: u64,
    pub grains_kept: u64,
    pub grains_dropped: u64,
}

/// An avalanche held back until its lifetime is known (`--record-min-lifetime`): only its
/// starting state and injection, so that grains left out cost one state copy each. A kept
/// avalanche is re-simulated from that state, exactly, into the sinks.
struct Pending {
    key: Option<Snapshot>,
    events: Vec<Event>,
}

/// The observer that records: applies the [`Selection`], holds avalanches back until their
/// lifetime is known, and feeds its sinks.
pub struct Recorder {
    sinks: Vec<Box<dyn Sink>>,
    sel: Selection,
    rules: Rules,
    seed: u64,
    /// How the run updates (kept avalanches are re-simulated the same way).
    active_region: bool,
    grain: Option<u64>,
    on: bool,
    key_due: bool,
    pending: Option<Pending>,
    error: Option<GmlgError>,
    pub stats: RecordStats,
}

impl Recorder {
    /// A recorder that starts recording at once (a gas; a pile or silo narrows it per grain),
    /// for a run with the rules, seed and active-region updating given.
    pub fn new(
        sinks: Vec<Box<dyn Sink>>,
        sel: Selection,
        rules: &Rules,
        seed: u64,
        active_region: bool,
    ) -> Recorder {
        Recorder {
            sinks,
            on: sel.grains.is_none() && sel.min_lifetime.is_none(),
            sel,
            rules: rules.clone(),
            seed,
            active_region,
            grain: None,
            key_due: true,
            pending: None,
            error: None,
            stats: RecordStats::default(),
        }
    }

    fn fail(&mut self, e: GmlgError) {
        if self.error.is_none() {
            self.error = Some(e);
        }
    }

    fn emit(&mut self, item: Item) {
        let r = match &item {
            Item::Frame(f) => {
                self.stats.frames += 1;
                let u = f.snap.update;
                self.sinks
                    .iter_mut()
                    .filter(|s| f.key || u.is_multiple_of(s.every()))
                    .try_for_each(|s| s.frame(f))
            }
            Item::Metrics(m) => {
                self.stats.metrics += 1;
                self.sinks.iter_mut().try_for_each(|s| s.metrics(m))
            }
            Item::Event(e) => {
                self.stats.events += 1;
                self.sinks.iter_mut().try_for_each(|s| s.event(e))
            }
        };
        if let Err(e) = r {
            self.fail(e);
        }
    }

    /// Re-simulate a held-back avalanche from its start up to `end` (the live world at the
    /// avalanche's end), recording every update; the end states must agree exactly.
    fn replay_pending(&mut self, p: Pending, end: &World) -> Result<(), GmlgError> {
        let Some(key) = p.key else {
            return Ok(());
        };
        let mut w = key.to_world()?;
        let mut stepper = crate::engine::Stepper::with_active_region(self.active_region);
        for e in p.events {
            self.emit(Item::Event(e));
        }
        self.key_due = true;
        while w.update < end.update {
            self.before_step(&w);
            let st = stepper.step(&mut w, &self.rules, self.seed);
            self.after_step(&w, &st);
        }
        if w.node != end.node || w.hb != end.hb || w.update != end.update {
            return Err(GmlgError::run(format!(
                "recording: the re-simulated avalanche of grain {:?} ended in another state than the run (update {})",
                self.grain, end.update
            )));
        }
        Ok(())
    }

    /// Close every sink; the first error met while recording, if any, is returned here. (An
    /// avalanche still held back, of a run stopped inside it, is left out: its lifetime is
    /// unknown.)
    pub fn finish(mut self) -> Result<Vec<String>, GmlgError> {
        let mut lines = Vec::new();
        for s in &mut self.sinks {
            lines.push(s.finish()?);
        }
        match self.error {
            Some(e) => Err(e),
            None => Ok(lines),
        }
    }
}

impl Observer for Recorder {
    fn grain_start(&mut self, grain: u64, key: bool) {
        let was = self.on;
        self.grain = Some(grain);
        self.on = self.sel.wants_grain(grain);
        if self.on && (key || !was) {
            self.key_due = true;
        }
        if self.on && self.sel.min_lifetime.is_some() {
            self.pending = Some(Pending {
                key: None,
                events: Vec::new(),
            });
        }
    }

    fn injected(&mut self, w: &World, i: usize, j: usize) {
        if !self.on {
            return;
        }
        let k = w.idx(i, j);
        let e = Event::GrainInjected {
            update: w.update,
            grain: self.grain,
            i,
            j,
            node: w.node[k],
            hb: w.hb[k] & !GEOM,
        };
        match &mut self.pending {
            Some(p) => p.events.push(e),
            None => self.emit(Item::Event(e)),
        }
    }

    fn before_step(&mut self, w: &World) {
        if !self.on {
            return;
        }
        if let Some(p) = &mut self.pending {
            if p.key.is_none() {
                p.key = Some(Snapshot::of(w));
            }
            return;
        }
        let key = std::mem::take(&mut self.key_due);
        if !key
            && !self
                .sinks
                .iter()
                .any(|s| w.update.is_multiple_of(s.every()))
        {
            return;
        }
        let support = self
            .sinks
            .iter()
            .any(|s| s.wants_classes())
            .then_some((&self.rules, self.seed));
        let f = Frame::capture(w, self.grain, key, support);
        self.emit(Item::Frame(Box::new(f)));
    }

    fn after_step(&mut self, w: &World, st: &StepStats) {
        if self.on && self.pending.is_none() {
            self.emit(Item::Metrics(Metrics::of(w, st, self.grain)));
        }
    }

    fn grain_end(&mut self, w: &World, rec: &GrainRecord) {
        if !self.on {
            return;
        }
        let end = Event::AvalancheEnded {
            update: w.update,
            grain: rec.grain,
            lifetime: rec.lifetime,
            outflow: rec.outflow,
            dissipated: rec.dissipated,
            mass: rec.mass,
            capped: rec.capped,
        };
        if let Some(p) = self.pending.take() {
            if self.sel.min_lifetime.is_none_or(|t| rec.lifetime >= t) {
                self.stats.grains_kept += 1;
                if let Err(e) = self.replay_pending(p, w) {
                    self.fail(e);
                }
                self.emit(Item::Event(end));
            } else {
                self.stats.grains_dropped += 1;
            }
        } else {
            self.emit(Item::Event(end));
            self.stats.grains_kept += 1;
        }
        self.on = false;
    }
}
