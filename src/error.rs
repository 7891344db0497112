//! Typed errors of the library.

use crate::ruleset::RuleError;

#[derive(Debug, thiserror::Error)]
pub enum GmlgError {
    #[error("{name} = {value} is not a probability in [0, 1]")]
    Probability { name: &'static str, value: f64 },
    #[error("invalid lattice size: {0}")]
    Size(String),
    #[error("invalid value: {0}")]
    Value(String),
    #[error("rule set is invalid:\n{}", .0.iter().map(|e| e.with_caret()).collect::<Vec<_>>().join("\n"))]
    Rules(Vec<RuleError>),
    /// A recording that cannot be read or replayed.
    #[error("{path}: {msg}")]
    Recording { path: String, msg: String },
    #[error("{context}: {source}")]
    Io {
        context: String,
        source: std::io::Error,
    },
}
