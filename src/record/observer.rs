//! What the experiment drivers report while they run: the [`Observer`] hooks, which a
//! recorder implements. The drivers depend on this module only, not on the recorder.

use crate::engine::{StepStats, World};
use crate::io::grains::GrainRecord;

/// What the experiment drivers report while they run. Every method has a no-op default.
pub trait Observer {
    /// A new grain starts (called before it is injected). `key`: its avalanche is a unit of
    /// its own (the pile) rather than overlapping others (the silo's steady pouring).
    fn grain_start(&mut self, _grain: u64, _key: bool) {}
    /// A particle configuration was put on node (i, j) outside the update rules.
    fn injected(&mut self, _w: &World, _i: usize, _j: usize) {}
    /// The world is about to be updated.
    fn before_step(&mut self, _w: &World) {}
    /// The world was updated.
    fn after_step(&mut self, _w: &World, _st: &StepStats) {}
    /// The grain's avalanche ended.
    fn grain_end(&mut self, _w: &World, _rec: &GrainRecord) {}
}

/// The observer that ignores everything.
pub struct NoObserver;
impl Observer for NoObserver {}
