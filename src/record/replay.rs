//! Exact replay of a recording: re-simulating between key frames from the recorded seed and
//! rules, checked against every recorded state hash and state frame, into sinks.

use super::mcap_out::StateMsg;
use super::read::{Recording, bad};
use super::{Event, Frame, Metrics, Sink, Snapshot};
use crate::engine::rules::Rules;
use crate::engine::{Stepper, World};
use crate::error::{GmlgError, RecordingProblem};
use crate::ruleset::lattice::NodeState;
use std::collections::BTreeMap;
use std::path::Path;

pub use super::read::read;

/// How to replay.
#[derive(Clone, Debug)]
pub struct ReplayOptions {
    /// Only the stretch of this grain.
    pub grain: Option<u64>,
    /// Re-simulate between key frames and check every recorded hash. Off: the recorded
    /// frames only.
    pub verify: bool,
}

/// What a replay did.
#[derive(Clone, Debug, Default, serde::Serialize)]
pub struct ReplaySummary {
    /// Updates re-simulated.
    pub simulated: u64,
    /// Recorded metrics hashes matched by the re-simulation.
    pub hashes_matched: u64,
    /// Recorded state frames matched byte for byte by the re-simulation.
    pub states_matched: u64,
    /// Frames given to the sinks.
    pub frames_out: u64,
    pub stretches: u64,
}

/// Check that exact replay is possible with these rules and this engine, or say why not.
pub fn check_replayable(rec: &Recording, rules: &Rules) -> Result<(), RecordingProblem> {
    let m = &rec.meta;
    if m.random_scheme != crate::engine::rng::RANDOM_SCHEME {
        return Err(RecordingProblem::OtherScheme {
            recorded: m.random_scheme,
            this: crate::engine::rng::RANDOM_SCHEME,
        });
    }
    if m.gmlg_version != crate::VERSION {
        return Err(RecordingProblem::OtherEngine {
            recorded: m.gmlg_version.clone(),
            this: crate::VERSION.into(),
        });
    }
    let h = format!("{:016x}", rules.set.rules_hash());
    if h != m.rules_hash {
        return Err(RecordingProblem::OtherRules {
            recorded: m.rules_hash.clone(),
            dir: Some(m.rules_dir.clone().unwrap_or_else(|| "built in".into())),
            given: h,
        });
    }
    if rules.support_memory() != crate::ruleset::tables::MEMORY_OFF {
        return Err(RecordingProblem::Memory);
    }
    if rules.params != m.params {
        return Err(RecordingProblem::OtherParams(format!(
            "recorded with p_k={} p_mu={} p_g={}, the rules given have p_k={} p_mu={} p_g={}",
            m.params.p_k,
            m.params.p_mu,
            m.params.p_g,
            rules.params.p_k,
            rules.params.p_mu,
            rules.params.p_g
        )));
    }
    Ok(())
}

/// Replay a recording into sinks: every recorded update of the selected stretches, with the
/// states between key frames re-simulated (`verify`) and checked against the recorded hashes.
/// Refuse a grain the recording does not hold, naming the ones it does.
pub fn check_grain(path: &Path, rec: &Recording, n: u64) -> Result<(), GmlgError> {
    if rec.grains().contains(&n) {
        return Ok(());
    }
    let g = rec.grains();
    Err(bad(
        path,
        format!(
            "grain {n} is not in this recording (recorded grains: {})",
            if g.is_empty() {
                "none".to_string()
            } else {
                g.iter()
                    .take(20)
                    .map(|x| x.to_string())
                    .collect::<Vec<_>>()
                    .join(", ")
            }
        ),
    ))
}

pub fn replay(
    path: &Path,
    rec: &Recording,
    rules: &Rules,
    opts: &ReplayOptions,
    sinks: &mut [Box<dyn Sink>],
    progress: &dyn Fn(u64, u64),
) -> Result<ReplaySummary, GmlgError> {
    if opts.verify {
        check_replayable(rec, rules).map_err(|p| GmlgError::recording(path, p))?;
    }
    if let Some(n) = opts.grain {
        check_grain(path, rec, n)?;
    }
    let mut run = Run {
        path,
        rec,
        rules,
        grain: opts.grain,
        wants_classes: sinks.iter().any(|s| s.wants_classes()),
        sinks,
        sum: ReplaySummary::default(),
        total: rec.metrics.len().max(rec.states.len()) as u64,
        events: rec.events.iter().peekable(),
        progress,
    };
    if opts.verify {
        run.verified()?;
    } else {
        run.frames_only()?;
    }
    run.flush_events(u64::MAX)?;
    Ok(run.sum)
}

/// A replay under way: the recording, the sinks, what was done, and the events not yet passed.
struct Run<'a> {
    path: &'a Path,
    rec: &'a Recording,
    rules: &'a Rules,
    /// Only this grain's stretch.
    grain: Option<u64>,
    wants_classes: bool,
    sinks: &'a mut [Box<dyn Sink>],
    sum: ReplaySummary,
    total: u64,
    events: std::iter::Peekable<std::slice::Iter<'a, Event>>,
    progress: &'a dyn Fn(u64, u64),
}

/// What the re-simulation looks up by update: the recorded metrics, injections and state
/// frames.
struct ByUpdate<'a> {
    metrics: BTreeMap<u64, &'a Metrics>,
    injections: BTreeMap<u64, Vec<&'a Event>>,
    states: BTreeMap<u64, &'a (StateMsg, Snapshot)>,
}

impl<'a> Run<'a> {
    fn want(&self, g: Option<u64>) -> bool {
        self.grain.is_none_or(|n| g == Some(n))
    }

    /// A frame of `w` to every sink whose cadence it meets (every sink for a key frame).
    fn emit_frame(&mut self, w: &World, grain: Option<u64>, key: bool) -> Result<(), GmlgError> {
        let support = self
            .wants_classes
            .then_some((self.rules, self.rec.meta.seed));
        let f = Frame::capture(w, grain, key, support);
        let mut taken = false;
        for s in self.sinks.iter_mut() {
            if key || w.update.is_multiple_of(s.every()) {
                s.frame(&f)?;
                taken = true;
            }
        }
        self.sum.frames_out += taken as u64;
        Ok(())
    }

    /// Pass the events up to update `upto` (in update order) to the sinks.
    fn flush_events(&mut self, upto: u64) -> Result<(), GmlgError> {
        while let Some(e) = self.events.peek() {
            if e.update() > upto {
                break;
            }
            let e = self.events.next().expect("peeked");
            if self.want(e.grain()) {
                for s in self.sinks.iter_mut() {
                    s.event(e)?;
                }
            }
        }
        Ok(())
    }

    fn metrics(&mut self, m: &Metrics) -> Result<(), GmlgError> {
        for sk in self.sinks.iter_mut() {
            sk.metrics(m)?;
        }
        Ok(())
    }

    /// The recorded frames only, with the metrics and events between them.
    fn frames_only(&mut self) -> Result<(), GmlgError> {
        let rec = self.rec;
        let mut ms = rec.metrics.iter().peekable();
        for (s, snap) in &rec.states {
            if !self.want(s.grain) {
                continue;
            }
            while let Some(m) = ms.peek() {
                if m.update > snap.update {
                    break;
                }
                let m = ms.next().expect("peeked");
                if self.want(m.grain) {
                    self.metrics(m)?;
                }
            }
            self.flush_events(snap.update)?;
            let w = snap.to_world()?;
            self.emit_frame(&w, s.grain, s.key)?;
            self.sum.stretches += s.key as u64;
            (self.progress)(self.sum.frames_out, self.total);
        }
        for m in ms {
            if self.want(m.grain) {
                self.metrics(m)?;
            }
        }
        Ok(())
    }

    /// Every wanted stretch re-simulated from its key frame, checked against the recording.
    fn verified(&mut self) -> Result<(), GmlgError> {
        let rec = self.rec;
        let mut by = ByUpdate {
            metrics: rec.metrics.iter().map(|m| (m.update, m)).collect(),
            injections: BTreeMap::new(),
            states: rec.states.iter().map(|s| (s.1.update, s)).collect(),
        };
        for e in &rec.events {
            if matches!(e, Event::GrainInjected { .. }) {
                by.injections.entry(e.update()).or_default().push(e);
            }
        }
        let mut done_upto: Option<u64> = None;
        for (s, snap) in &rec.states {
            // Frames inside a stretch already replayed were checked and emitted there.
            if !self.want(s.grain) || done_upto.is_some_and(|u| snap.update <= u) {
                continue;
            }
            done_upto = Some(self.stretch(s, snap, &by)?);
            (self.progress)(self.sum.frames_out, self.total);
        }
        Ok(())
    }

    /// Re-simulate one stretch from its key frame; returns the update it ended at.
    fn stretch(&mut self, s: &StateMsg, snap: &Snapshot, by: &ByUpdate) -> Result<u64, GmlgError> {
        let mut w = snap.to_world()?;
        let mut stepper = Stepper::with_active_region(self.rec.meta.active_region);
        self.sum.stretches += 1;
        self.flush_events(snap.update)?;
        self.emit_frame(&w, s.grain, true)?;
        let mut grain = s.grain;
        loop {
            let u = w.update;
            let Some(m) = by.metrics.get(&(u + 1)) else {
                break;
            };
            if !self.want(m.grain) {
                break;
            }
            stepper.step(&mut w, self.rules, self.rec.meta.seed);
            self.sum.simulated += 1;
            let h = format!("{:016x}", w.state_hash());
            if h != m.hash {
                return Err(self.diverged(format!(
                    "exact replay diverged at update {}: the recording says state hash {}, the re-simulation gives {h}",
                    u + 1,
                    m.hash
                )));
            }
            self.sum.hashes_matched += 1;
            self.metrics(m)?;
            if let Some((ns, _)) = by.states.get(&(u + 1))
                && ns.key
                && !self.want(ns.grain)
            {
                // The next grain is not wanted: end on this grain's final state, before the
                // next injection.
                self.emit_frame(&w, grain, false)?;
                break;
            }
            for e in by.injections.get(&(u + 1)).into_iter().flatten() {
                if let Some(g) = self.inject(&mut w, e, u + 1)? {
                    grain = g;
                }
            }
            self.flush_events(u + 1)?;
            if let Some((ns, nsnap)) = by.states.get(&(u + 1)) {
                if nsnap.node != w.node || nsnap.hb != w.hb || nsnap.outflow != w.outflow {
                    return Err(self.diverged(format!(
                        "exact replay diverged at update {}: the recorded state frame differs from the re-simulated one",
                        u + 1
                    )));
                }
                self.sum.states_matched += 1;
                grain = ns.grain;
            }
            self.emit_frame(&w, grain, false)?;
            (self.progress)(self.sum.frames_out, self.total);
        }
        Ok(w.update)
    }

    /// Put a recorded injection on the re-simulated world; its grain.
    fn inject(
        &self,
        w: &mut World,
        e: &Event,
        update: u64,
    ) -> Result<Option<Option<u64>>, GmlgError> {
        let Event::GrainInjected {
            i,
            j,
            node,
            hb,
            grain,
            ..
        } = e
        else {
            return Ok(None);
        };
        if *i >= w.width || *j >= w.height || !w.is_fluid(*i, *j) {
            return Err(bad(
                self.path,
                format!(
                    "injection at update {update} on node ({i}, {j}) is outside the fluid lattice"
                ),
            ));
        }
        w.set_state(*i, *j, NodeState::new(*node, *hb));
        Ok(Some(*grain))
    }

    fn diverged(&self, msg: String) -> GmlgError {
        GmlgError::recording(self.path, RecordingProblem::Mismatch(msg))
    }
}
