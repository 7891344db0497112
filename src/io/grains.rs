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
    /// Updates from injection until the last mover came to rest (or left through the rim):
    /// the lifetime of the motion, without the updates in which fluidized flags or loose rest
    /// particles of a resting pile decay. At most `lifetime`. Absent (read as 0) in files
    /// written before the column existed.
    #[serde(default)]
    pub lifetime_motion: u64,
}

/// Which columns a `grains.csv` has: files written before a column existed still read.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, PartialOrd, Ord)]
pub enum Columns {
    /// The first eight columns (no `lifetime_contact`).
    Base,
    /// With `lifetime_contact`.
    Contact,
    /// With `lifetime_contact` and `lifetime_motion` (what this version writes).
    #[default]
    Motion,
}

impl Columns {
    /// The header of a file with these columns.
    pub fn header(self) -> &'static str {
        match self {
            Columns::Base => HEADER_V1,
            Columns::Contact => HEADER_V2,
            Columns::Motion => HEADER,
        }
    }
    fn count(self) -> usize {
        match self {
            Columns::Base => 8,
            Columns::Contact => 9,
            Columns::Motion => 10,
        }
    }
    fn of_header(h: &str) -> Option<Columns> {
        [Columns::Motion, Columns::Contact, Columns::Base]
            .into_iter()
            .find(|c| c.header() == h)
    }
}

/// The header of `grains.csv`.
pub const HEADER: &str = "grain,mass,lifetime,outflow,dissipated,potential,peak_movers,capped,lifetime_contact,lifetime_motion";
/// The header before the `lifetime_motion` column (still read everywhere).
pub const HEADER_V2: &str =
    "grain,mass,lifetime,outflow,dissipated,potential,peak_movers,capped,lifetime_contact";
/// The header before the `lifetime_contact` column (still read everywhere).
pub const HEADER_V1: &str = "grain,mass,lifetime,outflow,dissipated,potential,peak_movers,capped";
/// The leading columns of a sweep's merged `grains.csv`.
pub const MERGED_LEAD: &str = "task,run,seed";

impl GrainRecord {
    /// The row of `grains.csv` (without the newline) with the columns `cols` (a file with an
    /// older header gets the older row).
    pub fn row(&self, cols: Columns) -> String {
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
        if cols >= Columns::Contact {
            let _ = write!(s, ",{}", self.lifetime_contact);
        }
        if cols >= Columns::Motion {
            let _ = write!(s, ",{}", self.lifetime_motion);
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
            lifetime_motion: if f.len() > 9 { u(9)? } else { 0 },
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
/// file, in file order) and which columns it has.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct GrainsFile {
    pub columns: Columns,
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
        let head = if merged {
            head.strip_prefix(MERGED_LEAD)
                .and_then(|h| h.strip_prefix(','))
        } else {
            Some(head)
        };
        let Some(columns) = head.and_then(Columns::of_header) else {
            return Err(GmlgError::format(
                path,
                1,
                format!("expected the header {}", with_lead(HEADER)),
            ));
        };
        let ncol = lead + columns.count();
        let mut out = GrainsFile {
            columns,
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
        let head = self.columns.header();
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
                s.push_str(&g.row(self.columns));
                s.push('\n');
            }
        }
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_header_version_reads_and_writes_back_unchanged() {
        let rows = [
            (HEADER_V1, "0,10,5,0,3,100,2,0\n1,11,6,1,-3,100,4,1\n", 8),
            (
                HEADER_V2,
                "0,10,5,0,3,100,2,0,2\n1,11,6,1,-3,100,4,1,3\n",
                9,
            ),
            (
                HEADER,
                "0,10,5,0,3,100,2,0,2,4\n1,11,6,1,-3,100,4,1,3,6\n",
                10,
            ),
        ];
        for (head, body, n) in rows {
            let text = format!("{head}\n{body}");
            let f = GrainsFile::parse(Path::new("g.csv"), &text, false).unwrap();
            assert_eq!(f.columns.count(), n);
            assert_eq!(f.columns.header(), head);
            assert_eq!(f.to_text(), text);
            let g = &f.runs[0].grains[1];
            assert_eq!(g.lifetime_motion, if n == 10 { 6 } else { 0 });
            assert_eq!(g.lifetime_contact, if n >= 9 { 3 } else { 0 });
        }
    }

    #[test]
    fn a_row_of_the_wrong_width_for_its_header_is_an_error_naming_the_line() {
        let text = format!("{HEADER}\n0,10,5,0,3,100,2,0,2,4\n1,11,6,1,3,100,4,1,3\n");
        let e = GrainsFile::parse(Path::new("g.csv"), &text, false).unwrap_err();
        assert!(e.to_string().contains("g.csv:3"), "{e}");
    }
}
