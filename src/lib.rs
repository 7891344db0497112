//! gmlg — the Granular Media Lattice Gas of Károlyi and Kertész as a table-driven cellular
//! automaton. Rule files in `rules/` are expanded by `build.rs` (through [`ruleset`]) into
//! 128-state transition tables; [`step`] updates a [`World`] by table lookups with random
//! selectors, in parallel and bit-identically for a seed whatever the number of threads.

pub mod analyze;
pub mod audit;
pub mod bench;
pub mod driver;
pub mod engine;
pub mod error;
pub mod gates;
pub mod pile;
pub mod record;
pub mod render;
pub mod reproduce;
pub mod ruleset;
pub mod silo;
pub mod sweep;

pub use engine::{Params, Rules, StepStats, Stepper, Totals, World};
pub use error::GmlgError;

/// Version of this crate, recorded in outputs.
pub const VERSION: &str = env!("CARGO_PKG_VERSION");
