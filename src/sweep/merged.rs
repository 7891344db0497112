//! The merged layout of a sweep (`DIR/merged/`), its one writer ([`Sweep::merge`]
//! (super::Sweep::merge) builds it through these types) and reader ([`MergedIndex::read`]):
//! `index.json` and `index.csv` (one row per task), and per group of runs (kind, size or
//! width, p_mu) a directory with the runs' rows behind `task,run,seed`.

use super::{Header, Kind};
use crate::engine::Params;
use crate::error::GmlgError;
use crate::io::grains::GrainsFile;
use crate::io::run::Warmup;
use crate::io::silo::{AnglesRow, read_angles};
use std::path::{Path, PathBuf};

/// The merged directory inside a sweep directory.
pub const MERGED: &str = "merged";
pub const INDEX_JSON: &str = "index.json";
pub const INDEX_CSV: &str = "index.csv";
/// Version of the merged layout (`gmlg_sweep_merged` in `index.json`).
pub const MERGED_FORMAT: u32 = 1;
/// The columns of `index.csv` (and the keys a task's row of `index.json` may hold).
pub const INDEX_COLUMNS: [&str; 23] = [
    "task",
    "kind",
    "run",
    "seed",
    "size",
    "width",
    "p_mu",
    "p_k",
    "p_g",
    "grains",
    "warmup",
    "status",
    "output",
    "group",
    "warmup_grains",
    "grains_measured",
    "grains_capped",
    "warmup_capped",
    "outflow_measured",
    "mass_final",
    "updates_total",
    "angle_of_repose",
    "angle_of_marginal_stability",
];
/// What `index.json` says of the layout.
pub const LAYOUT: &str = "index.csv/index.json: one row per task (output relative to the sweep directory); pile/L<size>_pmu<p_mu>/grains.csv: columns task,run,seed then grains.csv's; silo/W<width>_pmu<p_mu>/slope.csv and angles.csv";

/// `index.json`.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct MergedIndex {
    pub gmlg_sweep_merged: u32,
    pub sweep: Header,
    pub layout: String,
    /// Every task done.
    pub complete: bool,
    /// One row per task (the columns of [`INDEX_COLUMNS`] that apply to it).
    pub tasks: Vec<serde_json::Map<String, serde_json::Value>>,
    pub groups: Vec<Group>,
}

/// The runs of one (kind, size or width, p_mu), all with the same other parameters.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Group {
    pub kind: Kind,
    /// The group's directory relative to `merged/`, e.g. `pile/L24_pmu0.34`.
    pub name: String,
    pub size: Option<usize>,
    pub width: Option<usize>,
    pub p_mu: f64,
    pub p_k: f64,
    pub p_g: f64,
    pub grains: u64,
    pub warmup: Option<Warmup>,
    pub tasks: Vec<usize>,
    pub runs_done: usize,
    /// The group's files, relative to `merged/`.
    pub files: Vec<String>,
}

impl Group {
    /// The directory name of a group.
    pub fn name_of(kind: Kind, size: usize, p_mu: f64) -> String {
        match kind {
            Kind::Pile => format!("pile/L{size}_pmu{p_mu}"),
            Kind::Silo => format!("silo/W{size}_pmu{p_mu}"),
        }
    }
    pub fn params(&self) -> Params {
        Params {
            p_k: self.p_k,
            p_mu: self.p_mu,
            p_g: self.p_g,
        }
    }
    /// Support columns (pile) or interior width (silo).
    pub fn extent(&self) -> usize {
        self.size.or(self.width).unwrap_or(0)
    }
}

/// A merged sweep as read: its directory and index.
#[derive(Clone, Debug)]
pub struct Merged {
    pub dir: PathBuf,
    pub index: MergedIndex,
}

impl MergedIndex {
    /// `index.json` in the merged directory `dir`.
    pub fn read(dir: &Path) -> Result<MergedIndex, GmlgError> {
        crate::io::read_json(&dir.join(INDEX_JSON))
    }
    /// `index.json` and `index.csv` into `dir`.
    pub fn write(&self, dir: &Path) -> Result<(), GmlgError> {
        let mut csv = INDEX_COLUMNS.join(",");
        csv.push('\n');
        for row in &self.tasks {
            let cells: Vec<String> = INDEX_COLUMNS
                .iter()
                .map(|c| match row.get(*c) {
                    None | Some(serde_json::Value::Null) => String::new(),
                    Some(serde_json::Value::String(s)) => s.clone(),
                    Some(v) => v.to_string(),
                })
                .collect();
            csv.push_str(&cells.join(","));
            csv.push('\n');
        }
        crate::io::write_file(&dir.join(INDEX_CSV), csv.as_bytes())?;
        crate::io::write_file(
            &dir.join(INDEX_JSON),
            crate::io::json_sorted(self).as_bytes(),
        )
    }
}

impl Merged {
    /// The merged output of a sweep: `dir` is the merged directory (holding `index.json`) or
    /// the sweep directory above it; `None` when neither holds one.
    pub fn find(dir: &Path) -> Option<PathBuf> {
        [dir.to_path_buf(), dir.join(MERGED)]
            .into_iter()
            .find(|d| d.join(INDEX_JSON).is_file())
    }
    /// Read the merged directory `dir`.
    pub fn read(dir: &Path) -> Result<Merged, GmlgError> {
        Ok(Merged {
            dir: dir.to_path_buf(),
            index: MergedIndex::read(dir)?,
        })
    }
    /// The runs of a pile group (in task order).
    pub fn pile_runs(&self, g: &Group) -> Result<GrainsFile, GmlgError> {
        GrainsFile::read(&self.dir.join(&g.name).join("grains.csv"), true)
    }
    /// The angles of a silo group's runs (in task order).
    pub fn silo_angles(&self, g: &Group) -> Result<Vec<AnglesRow>, GmlgError> {
        read_angles(&self.dir.join(&g.name).join("angles.csv"))
    }
}
