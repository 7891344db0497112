//! The engine: the lattice state ([`World`]), rule tables bound to parameters ([`Rules`]),
//! the built-in tables expanded from `rules/` at build time, the random variables (`rng`), and
//! the update ([`Stepper::step`]).

pub mod builtin;
pub(crate) mod geometry;
pub mod rng;
pub mod rules;
pub mod step;
pub mod world;

pub use rules::{DEFAULT_P_G, Params, Rules};
pub use step::{Profile, StageCounts, StepStats, Stepper};
pub use world::{Totals, World};
