//! The paper's experiments on the engine: the half-pile driven grain by grain ([`pile`]) in
//! long runs with warm-up, checkpoints and resume ([`driver`], [`warmup`], [`checkpoint`]),
//! and the silo filled in steady state ([`silo`]); the heap's surface and its angles
//! ([`surface`]).

pub mod checkpoint;
pub mod driver;
pub mod pile;
pub mod silo;
pub mod surface;
pub mod warmup;
