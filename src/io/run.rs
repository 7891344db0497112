//! A half-pile run's `run.json` (what it was and what it measured) and `options.json` (what
//! it was asked, so an interrupted run continues as asked), with the warm-up specification
//! both hold.

use crate::engine::Params;
use crate::error::{GmlgError, Setting};
use std::fmt;
use std::path::Path;
use std::str::FromStr;

/// How the warm-up of a pile ends: after a number of grains, or (`auto`) when the pile is
/// stationary by the trend test (`experiments::warmup`). Written as `auto` or the number.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Warmup {
    Grains(u64),
    Auto,
}

impl fmt::Display for Warmup {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Warmup::Grains(n) => write!(f, "{n}"),
            Warmup::Auto => f.write_str("auto"),
        }
    }
}

impl FromStr for Warmup {
    type Err = GmlgError;
    fn from_str(s: &str) -> Result<Warmup, GmlgError> {
        match s {
            "auto" => Ok(Warmup::Auto),
            n => n.parse().map(Warmup::Grains).map_err(|_| {
                GmlgError::setting(Setting::Warmup, s, "a number of grains or `auto`")
            }),
        }
    }
}

impl serde::Serialize for Warmup {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.collect_str(self)
    }
}

impl<'de> serde::Deserialize<'de> for Warmup {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Warmup, D::Error> {
        let s = String::deserialize(d)?;
        s.parse().map_err(serde::de::Error::custom)
    }
}

/// The outcome of the warm-up's trend test over one trailing span of windows.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct TrendTest {
    /// Windows in the span (K) and grains per window (w).
    pub windows: usize,
    pub window: u64,
    /// Mean of the window-mean masses over the span.
    pub mean_mass: f64,
    /// Least-squares slope of the window-mean mass per window, times K: the mass change the
    /// trend predicts across the K·w grains of the span.
    pub drift: f64,
    /// `drift / mean_mass`.
    pub relative_drift: f64,
    /// Grains that left through the rim over the span, per grain dropped.
    pub outflow_fraction: f64,
    pub stationary: bool,
}

/// `run.json`: a half-pile run's parameters, provenance and totals.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct RunSummary {
    pub gmlg_version: String,
    /// The random-number scheme (`engine::rng::RANDOM_SCHEME`; 1 when the file names none).
    #[serde(default = "crate::engine::rng::scheme_one")]
    pub random_scheme: u32,
    pub generator: String,
    pub rules_hash: String,
    pub rules_dir: Option<String>,
    pub size: usize,
    pub width: usize,
    pub height: usize,
    pub seed: u64,
    pub params: Params,
    pub max_updates_per_grain: u64,
    pub drop_height: usize,
    pub threads: usize,
    pub warmup: Warmup,
    pub warmup_criterion: Option<String>,
    /// The trend test that ended an automatic warm-up.
    pub warmup_trend: Option<TrendTest>,
    pub warmup_grains: u64,
    pub grains_measured: u64,
    pub grains_capped: u64,
    /// Warm-up grains whose avalanche hit the cap: activity that never ceased while the pile
    /// was filling (not in `grains.csv`).
    #[serde(default)]
    pub warmup_capped: u64,
    pub outflow_measured: u64,
    pub mass_final: u64,
    pub updates_total: u64,
    pub updates_measured: u64,
    pub wall_seconds: f64,
    pub grains_per_second: f64,
    pub updates_per_second: f64,
    pub interrupted: bool,
}

/// What a run was (size and parameters): the part of `run.json` an analysis needs, which
/// files written by other versions also hold.
#[derive(Clone, Copy, Debug, PartialEq, serde::Deserialize)]
pub struct RunKey {
    pub size: usize,
    pub params: Params,
}

impl RunSummary {
    pub fn read(path: &Path) -> Result<RunSummary, GmlgError> {
        super::read_json(path)
    }
    /// Only what the run was (see [`RunKey`]).
    pub fn read_key(path: &Path) -> Result<RunKey, GmlgError> {
        super::read_json(path)
    }
    pub fn write(&self, path: &Path) -> Result<(), GmlgError> {
        let text = serde_json::to_string_pretty(self).expect("a run summary serializes");
        super::write_atomic(path, text.as_bytes())
    }
}

/// `options.json`: what a pile run was asked that its checkpoint does not hold.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct PileRequest {
    pub grains: u64,
    pub warmup: Warmup,
    /// The rule-set directory (`None`: the built-in rules).
    pub rules: Option<String>,
    /// The recording the run started (absent in files of runs that recorded nothing).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub record: Option<String>,
}

impl PileRequest {
    pub fn read(path: &Path) -> Result<PileRequest, GmlgError> {
        super::read_json(path)
    }
    pub fn write(&self, path: &Path) -> Result<(), GmlgError> {
        let text = serde_json::to_string(&serde_json::to_value(self).expect("serializes"))
            .expect("serializes");
        super::write_atomic(path, text.as_bytes())
    }
}
