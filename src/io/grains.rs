//! `grains.csv`: one row per measured grain of a half-pile run, and the merged form of a
//! sweep (the same rows behind `task,run,seed`). The one reader and writer of both.

use crate::error::GmlgError;
use std::fmt::Write as _;
use std::path::Path;

/// What one grain did (one row of `grains.csv`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct GrainRecord {
    pub grain: u64,
    /// Particles on the lattice after the avalanche.
    pub mass: u64,
    /// Lifetime T: updates from injection until activity ceased (or the cap).
    pub lifetime: u64,
    /// Droplet mass M: particles that left through the rim.
    pub outflow: u64,
    /// Potential energy before (pile + grain) minus after minus what the droplets carried out.
    pub dissipated: i64,
    pub potential: u64,
    pub peak_movers: u64,
    pub capped: bool,
    /// Lifetime counted from the first disturbance of the pile: `lifetime` minus the leading
    /// updates in which the injected grain was still in free flight (after each of them the
    /// lattice held exactly one mover, no fluidized node, no loose node, and nothing had left).
    /// Absent (read as 0) in files written before the column existed.
    #[serde(default)]
    pub lifetime_contact: u64,
}

/// The header of `grains.csv`.
pub const HEADER: &str =
    "grain,mass,lifetime,outflow,dissipated,potential,peak_movers,capped,lifetime_contact";
/// The header before the `lifetime_contact` column (still read everywhere).
pub const HEADER_V1: &str = "grain,mass,lifetime,outflow,dissipated,potential,peak_movers,capped";
/// The leading columns of a sweep's merged `grains.csv`.
pub const MERGED_LEAD: &str = "task,run,seed";

impl GrainRecord {
    /// The row of `grains.csv` (without the newline); without the `lifetime_contact` column
    /// when `contact` is false (a file with the old header).
    pub fn row(&self, contact: bool) -> String {
        let mut s = format!(
            "{},{},{},{},{},{},{},{}",
            self.grain,
            self.mass,
            self.lifetime,
            self.outflow,
            self.dissipated,
            self.potential,
            self.peak_movers,
            self.capped as u8,
        );
        if contact {
            let _ = write!(s, ",{}", self.lifetime_contact);
        }
        s
    }

    fn parse(f: &[&str]) -> Result<GrainRecord, String> {
        let u = |k: usize| -> Result<u64, String> {
            f[k].parse::<u64>()
                .map_err(|_| format!("field {} '{}' is not a whole number", k + 1, f[k]))
        };
        Ok(GrainRecord {
            grain: u(0)?,
            mass: u(1)?,
            lifetime: u(2)?,
            outflow: u(3)?,
            dissipated: f[4]
                .parse::<i64>()
                .map_err(|_| format!("field 5 '{}' is not a whole number", f[4]))?,
            potential: u(5)?,
            peak_movers: u(6)?,
            capped: match f[7] {
                "0" => false,
                "1" => true,
                x => return Err(format!("field 8 '{x}' is not 0 or 1")),
            },
            lifetime_contact: if f.len() > 8 { u(8)? } else { 0 },
        })
    }
}

/// Which run of a sweep a merged row belongs to.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct RunKey {
    pub task: usize,
    pub run: u32,
    pub seed: u64,
}

/// The grains of one run, in order.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct RunGrains {
    /// The run in a merged file (`None` in a run's own `grains.csv`).
    pub key: Option<RunKey>,
    pub grains: Vec<GrainRecord>,
}

/// A `grains.csv` as read: its runs (one for a run's own file, one per task of a merged
/// file, in file order) and whether it has the `lifetime_contact` column.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct GrainsFile {
    pub contact: bool,
    pub runs: Vec<RunGrains>,
}

impl GrainsFile {
    /// Read a run's `grains.csv` (`merged` false) or a sweep's merged one. Every row must be
    /// complete: a malformed header, a short or cut-off row or a field that is not a number is
    /// an error naming the file and line.
    pub fn read(path: &Path, merged: bool) -> Result<GrainsFile, GmlgError> {
        let text = super::read_text(path)?;
        Self::parse(path, &text, merged)
    }

    /// [`GrainsFile::read`] on text already read (`path` names it in errors).
    pub fn parse(path: &Path, text: &str, merged: bool) -> Result<GrainsFile, GmlgError> {
        let lead = if merged { 3 } else { 0 };
        let with_lead = |h: &str| {
            if merged {
                format!("{MERGED_LEAD},{h}")
            } else {
                h.to_string()
            }
        };
        let mut lines = text.split_inclusive('\n');
        let head = lines.next().unwrap_or_default().trim_end();
        let contact = if head == with_lead(HEADER) {
            true
        } else if head == with_lead(HEADER_V1) {
            false
        } else {
            return Err(GmlgError::format(
                path,
                1,
                format!("expected the header {}", with_lead(HEADER)),
            ));
        };
        let ncol = lead + 8 + contact as usize;
        let mut out = GrainsFile {
            contact,
            runs: Vec::new(),
        };
        for (i, raw) in lines.enumerate() {
            let line = i + 2;
            if !raw.ends_with('\n') {
                return Err(GmlgError::format(
                    path,
                    line,
                    "the last row is cut off (no newline)",
                ));
            }
            let l = raw.trim_end();
            if l.is_empty() {
                continue;
            }
            let row = super::CsvRow::split(path, line, l, ncol)?;
            let key = if merged {
                let whole = "a whole number";
                Some(RunKey {
                    task: row.parse(0, whole)?,
                    run: row.parse(1, whole)?,
                    seed: row.parse(2, whole)?,
                })
            } else {
                None
            };
            let rec = GrainRecord::parse(&row.fields[lead..]).map_err(|m| row.error(m))?;
            match out.runs.last_mut() {
                Some(r) if r.key == key => r.grains.push(rec),
                _ => out.runs.push(RunGrains {
                    key,
                    grains: vec![rec],
                }),
            }
        }
        Ok(out)
    }

    /// The file's text (a run's own file when the runs have no key, else merged).
    pub fn to_text(&self) -> String {
        let merged = self.runs.iter().any(|r| r.key.is_some());
        let head = if self.contact { HEADER } else { HEADER_V1 };
        let mut s = if merged {
            format!("{MERGED_LEAD},{head}\n")
        } else {
            format!("{head}\n")
        };
        for r in &self.runs {
            for g in &r.grains {
                if let Some(k) = r.key {
                    let _ = write!(s, "{},{},{},", k.task, k.run, k.seed);
                }
                s.push_str(&g.row(self.contact));
                s.push('\n');
            }
        }
        s
    }
}
