//! gmlg — the Granular Media Lattice Gas of Károlyi and Kertész as a table-driven cellular
//! automaton. Rule files in `rules/` are expanded by `build.rs` (through [`ruleset`]) into
//! 128-state transition tables; [`step`] updates a [`World`] by table lookups with random
//! selectors, in parallel and bit-identically for a seed whatever the number of threads.

pub mod analyze;
pub mod bench;
pub mod builtin;
pub mod driver;
pub mod error;
pub mod gates;
pub mod pile;
pub mod record;
pub mod render;
pub mod reproduce;
pub mod rng;
pub mod rules;
pub mod ruleset;
pub mod silo;
pub mod step;
pub mod sweep;
pub mod world;

pub use error::GmlgError;
pub use rules::{Params, Rules};
pub use step::{StepStats, step};
pub use world::{Totals, World};

/// Version of this crate, recorded in outputs.
pub const VERSION: &str = env!("CARGO_PKG_VERSION");
