//! A silo run's files: `slope.csv` (the slope time series), `angle.json` (parameters and the
//! two angles), and a sweep's merged `slope.csv` and `angles.csv` (one row per run). The one
//! reader and writer of each.

use crate::engine::Params;
use crate::error::GmlgError;
use std::fmt::Write as _;
use std::path::Path;

/// One slope measurement (a row of `slope.csv`).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct SlopeSample {
    pub grain: u64,
    pub update: u64,
    /// Degrees.
    pub angle: f64,
}

/// The header of a run's `slope.csv`.
pub const SLOPE_HEADER: &str = "grain,update,angle_deg";

/// The angles of a slope time series (the `angles` object of `angle.json`).
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Angles {
    pub angle_of_repose: f64,
    pub repose_uncertainty: f64,
    pub angle_of_marginal_stability: f64,
    pub marginal_uncertainty: f64,
    pub samples_used: usize,
    /// Mean slope of the last third of the used samples minus that of the first third: near
    /// zero for a silo filling in steady state, positive while the surface still steepens.
    #[serde(default)]
    pub drift: f64,
    pub method: String,
}

/// `angle.json`: what a silo run was and the angles it measured (`None`: too few samples).
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct AngleFile {
    pub gmlg_version: String,
    pub rules_hash: String,
    pub width: usize,
    pub height: usize,
    pub grains: u64,
    pub interval: u64,
    pub seed: u64,
    pub params: Params,
    pub samples: usize,
    pub wall_seconds: f64,
    pub angles: Option<Angles>,
}

impl AngleFile {
    pub fn read(path: &Path) -> Result<AngleFile, GmlgError> {
        super::read_json(path)
    }
    pub fn write(&self, path: &Path) -> Result<(), GmlgError> {
        super::write_atomic(path, super::json_sorted(self).as_bytes())
    }
}

/// `slope.csv`'s text.
pub fn slope_text(samples: &[SlopeSample]) -> String {
    let mut s = format!("{SLOPE_HEADER}\n");
    for x in samples {
        let _ = writeln!(s, "{},{},{:.4}", x.grain, x.update, x.angle);
    }
    s
}

/// The rows of a run's `slope.csv`, as written (grain, update, angle text).
pub fn read_slope_rows(path: &Path) -> Result<Vec<String>, GmlgError> {
    let text = super::read_text(path)?;
    let mut lines = text.lines();
    if lines.next() != Some(SLOPE_HEADER) {
        return Err(GmlgError::format(
            path,
            1,
            format!("expected the header {SLOPE_HEADER}"),
        ));
    }
    lines
        .enumerate()
        .map(|(i, l)| {
            let f: Vec<&str> = l.split(',').collect();
            let ok = f.len() == 3
                && f[0].parse::<u64>().is_ok()
                && f[1].parse::<u64>().is_ok()
                && f[2].parse::<f64>().is_ok();
            if ok {
                Ok(l.to_string())
            } else {
                Err(GmlgError::format(
                    path,
                    i + 2,
                    "expected grain,update,angle_deg",
                ))
            }
        })
        .collect()
}

/// The header of a sweep's merged `slope.csv`.
pub const MERGED_SLOPE_HEADER: &str = "task,run,seed,grain,update,angle_deg";

/// The header of a sweep's merged `angles.csv`.
pub const ANGLES_HEADER: &str = "task,run,seed,angle_of_repose,repose_uncertainty,angle_of_marginal_stability,marginal_uncertainty,samples_used,drift";

/// One row of a merged `angles.csv`: a run and its angles (`None`: too few samples).
#[derive(Clone, Debug, PartialEq)]
pub struct AnglesRow {
    pub task: usize,
    pub run: u32,
    pub seed: u64,
    pub angles: Option<AnglesSummary>,
}

/// The numbers of [`Angles`] that `angles.csv` keeps (drift: `None` in files written before
/// it was recorded).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AnglesSummary {
    pub repose: f64,
    pub repose_uncertainty: f64,
    pub marginal: f64,
    pub marginal_uncertainty: f64,
    pub samples_used: usize,
    pub drift: Option<f64>,
}

impl From<&Angles> for AnglesSummary {
    fn from(a: &Angles) -> Self {
        AnglesSummary {
            repose: a.angle_of_repose,
            repose_uncertainty: a.repose_uncertainty,
            marginal: a.angle_of_marginal_stability,
            marginal_uncertainty: a.marginal_uncertainty,
            samples_used: a.samples_used,
            drift: Some(a.drift),
        }
    }
}

/// `angles.csv`'s text.
pub fn angles_text(rows: &[AnglesRow]) -> String {
    let mut s = format!("{ANGLES_HEADER}\n");
    for r in rows {
        let _ = write!(s, "{},{},{},", r.task, r.run, r.seed);
        match &r.angles {
            Some(a) => {
                let _ = writeln!(
                    s,
                    "{},{},{},{},{},{}",
                    a.repose,
                    a.repose_uncertainty,
                    a.marginal,
                    a.marginal_uncertainty,
                    a.samples_used,
                    a.drift.map_or(String::new(), |d| d.to_string())
                );
            }
            None => s.push_str(",,,,,\n"),
        }
    }
    s
}

/// Read a merged `angles.csv` (also those written before the drift column).
pub fn read_angles(path: &Path) -> Result<Vec<AnglesRow>, GmlgError> {
    let text = super::read_text(path)?;
    let mut lines = text.lines();
    let head = lines.next().unwrap_or_default();
    let old = ANGLES_HEADER.trim_end_matches(",drift");
    let ncol = if head == ANGLES_HEADER {
        9
    } else if head == old {
        8
    } else {
        return Err(GmlgError::format(
            path,
            1,
            format!("expected the header {ANGLES_HEADER}"),
        ));
    };
    lines
        .enumerate()
        .map(|(i, l)| {
            let line = i + 2;
            let row = super::CsvRow::split(path, line, l, ncol)?;
            let f = &row.fields;
            let num = |k: usize| row.parse::<f64>(k, "a number");
            let angles = if f[3].is_empty() {
                None
            } else {
                Some(AnglesSummary {
                    repose: num(3)?,
                    repose_uncertainty: num(4)?,
                    marginal: num(5)?,
                    marginal_uncertainty: num(6)?,
                    samples_used: row.parse(7, "a number")?,
                    drift: if ncol == 9 && !f[8].is_empty() {
                        Some(num(8)?)
                    } else {
                        None
                    },
                })
            };
            Ok(AnglesRow {
                task: row.parse(0, "a number")?,
                run: row.parse(1, "a number")?,
                seed: row.parse(2, "a number")?,
                angles,
            })
        })
        .collect()
}
