//! The argument groups several commands share, and the value parsers that check a value once,
//! where it is read (clap reports a bad one as `error: invalid value … for '--flag …': why`).

use super::fail::usage;
use clap::Args;
use gmlg::engine::{DEFAULT_P_G, Params, Rules};
use std::path::{Path, PathBuf};

/// A probability in [0, 1] (negative numbers are read as values, so the range check answers).
pub fn probability(s: &str) -> Result<f64, String> {
    match s.trim().parse::<f64>() {
        Ok(v) if (0.0..=1.0).contains(&v) => Ok(v),
        Ok(_) => Err("a probability must lie in [0, 1]".into()),
        Err(_) => Err("not a number".into()),
    }
}

/// A whole number of at least 1.
pub fn at_least_one<T: std::str::FromStr + PartialOrd + From<u8>>(s: &str) -> Result<T, String> {
    match s.trim().parse::<T>() {
        Ok(v) if v >= T::from(1) => Ok(v),
        Ok(_) => Err("must be at least 1".into()),
        Err(_) => Err("not a whole number".into()),
    }
}

/// The largest image scale (pixels per node spacing): an L = 80 box is then about
/// 5 000 × 8 000 pixels, 120 MB of RGB; larger scales only ask for memory.
pub const MAX_SCALE: u32 = 64;

/// An image scale of PNG frames: 2 to [`MAX_SCALE`] pixels per node spacing.
pub fn png_scale(s: &str) -> Result<u32, String> {
    scale_in(s, 2)
}

/// An image scale of recorded frames: 1 to [`MAX_SCALE`] pixels per node spacing.
pub fn record_scale(s: &str) -> Result<u32, String> {
    scale_in(s, 1)
}

fn scale_in(s: &str, lo: u32) -> Result<u32, String> {
    match s.trim().parse::<u32>() {
        Ok(v) if (lo..=MAX_SCALE).contains(&v) => Ok(v),
        Ok(_) => Err(format!(
            "must be {lo} to {MAX_SCALE} pixels per node spacing"
        )),
        Err(_) => Err("not a whole number".into()),
    }
}

/// The most worker threads a command accepts: a few per core (more only oversubscribes).
pub fn max_threads() -> usize {
    8 * std::thread::available_parallelism().map_or(1, |n| n.get())
}

/// A number of worker threads: at least 1, at most [`max_threads`].
pub fn threads(s: &str) -> Result<usize, String> {
    let n: usize = at_least_one(s)?;
    let max = max_threads();
    if n > max {
        return Err(format!(
            "at most {max} ({} cores here; more threads only oversubscribe them)",
            max / 8
        ));
    }
    Ok(n)
}

/// A fit range `LO:HI` with 0 < LO < HI.
pub fn range(s: &str) -> Result<(f64, f64), String> {
    let (a, b) = s.split_once(':').ok_or("expected LO:HI")?;
    match (a.trim().parse::<f64>(), b.trim().parse::<f64>()) {
        (Ok(a), Ok(b)) if a > 0.0 && b > a => Ok((a, b)),
        _ => Err("expected LO:HI with 0 < LO < HI".into()),
    }
}

/// Restitution and gravity: the parameters every experiment takes besides friction.
#[derive(Args, Clone, Debug)]
pub struct MaterialArgs {
    /// Restitution p_k: probability that a collision is elastic.
    #[arg(long = "pk", default_value_t = 0.5, value_parser = probability, allow_hyphen_values = true)]
    pub p_k: f64,
    /// Gravity p_g: probability of a gravity move per update (the paper does not give it; see
    /// docs/CALIBRATION.md).
    #[arg(long = "pg", default_value_t = DEFAULT_P_G, value_parser = probability, allow_hyphen_values = true)]
    pub p_g: f64,
}

/// The three material parameters of one run.
#[derive(Args, Clone, Debug)]
pub struct ParamArgs {
    /// Friction p_mu: probability that a mover arriving at a bulk node stops.
    #[arg(long = "pmu", default_value_t = 0.5, value_parser = probability, allow_hyphen_values = true)]
    pub p_mu: f64,
    #[command(flatten)]
    pub material: MaterialArgs,
}

impl ParamArgs {
    pub fn params(&self) -> Params {
        Params {
            p_k: self.material.p_k,
            p_mu: self.p_mu,
            p_g: self.material.p_g,
        }
    }
}

/// The rule set a command runs.
#[derive(Args, Clone, Debug, Default)]
pub struct RulesArg {
    /// Use the rule set in DIR (expanded and validated at run time) instead of the built-in
    /// tables.
    #[arg(long, value_name = "DIR")]
    pub rules: Option<PathBuf>,
}

impl RulesArg {
    pub fn dir(&self) -> Option<&Path> {
        self.rules.as_deref()
    }
    /// The rules bound to `params`; a rule set that does not compile is reported with every
    /// error's file, line, column and caret.
    pub fn load(&self, params: Params) -> anyhow::Result<Rules> {
        if let Some(d) = self.dir() {
            rules_dir("--rules ", d)?;
        }
        Ok(Rules::load(self.dir(), params)?)
    }
}

/// A rule directory named on the command line (after `flag`, "" for an operand) that does not
/// exist or is not a directory: bad usage, one line, exit code 2 (as `sweep plan` says it);
/// a directory whose rule files do not compile is the compiler's to report.
pub fn rules_dir(flag: &str, d: &Path) -> anyhow::Result<()> {
    match std::fs::metadata(d) {
        Ok(m) if m.is_dir() => Ok(()),
        Ok(_) => Err(usage(format!("{flag}{}: not a directory", d.display()))),
        Err(e) => Err(usage(format!("{flag}{}: {e}", d.display()))),
    }
}
