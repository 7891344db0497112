//! Recording runs: MCAP (Foxglove-readable), Rerun `.rrd` and PNG frames, with a selection
//! (grain range, minimum avalanche lifetime, frame cadence) so that files stay small, and the
//! versioned messages that `gmlg replay` reads back. The message schema is in
//! `docs/RECORDING.md`.
//!
//! The experiment drivers report to an [`observer::Observer`]; a [`Recorder`] (`recorder`) is
//! the observer that selects what to keep and hands it to its [`Sink`]s; `message` holds what
//! they carry (state, frames, metrics, events, the metadata record).

pub mod mcap_out;
mod message;
pub mod observer;
pub mod png_out;
pub mod read;
mod recorder;
pub mod render;
pub mod replay;
#[cfg(feature = "rerun")]
pub mod rrd_out;

pub use message::*;
pub use recorder::*;
