//! gmlg — the Granular Media Lattice Gas of Károlyi and Kertész as a table-driven cellular
//! automaton. Rule files in `rules/` are expanded by `build.rs` (through [`ruleset`]) into
//! 128-state transition tables; the [`engine`] updates a [`World`] by table lookups with
//! random selectors ([`Stepper::step`]), in parallel and bit-identically for a seed whatever
//! the number of threads.
//!
//! The data flow, one module each: [`ruleset`] (rule files → tables) → [`engine`] (tables +
//! parameters → updates) → [`experiments`] (the half-pile and the silo) → [`io`] (their
//! files) → [`record`] (recordings and replay) → [`sweep`] (ensembles) → [`analysis`]
//! (statistics and figures) → [`studies`] (the gates, the reproduction of the paper, the
//! benchmarks).

pub mod analysis;
pub mod engine;
pub mod error;
pub mod experiments;
pub mod io;
pub mod memory;
pub mod record;
pub mod ruleset;
pub mod studies;
pub mod sweep;

pub use engine::{Params, Rules, StepStats, Stepper, Totals, World};
pub use error::{ErrorKind, GmlgError};

/// Version of this crate, recorded in outputs.
pub const VERSION: &str = env!("CARGO_PKG_VERSION");
