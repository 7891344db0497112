//! The files of one run, each with its one reader and writer: `grains.csv` ([`grains`]),
//! `slope.csv`, `angle.json` and the merged `angles.csv` ([`silo`]), `run.json` and
//! `options.json` ([`run`]); and the file-system helpers they share (atomic writes, output
//! directories). The merged layout of a sweep is `sweep::merged`'s.

pub mod grains;
pub mod lock;
pub mod run;
pub mod silo;

use crate::error::{GmlgError, OutputProblem};
use std::path::Path;

/// A row of a CSV file split into its fields; its errors name the file and the line.
pub(crate) struct CsvRow<'a> {
    path: &'a Path,
    line: usize,
    pub fields: Vec<&'a str>,
}

impl<'a> CsvRow<'a> {
    /// Split `text` (line `line` of `path`), which must have `ncol` fields.
    pub(crate) fn split(
        path: &'a Path,
        line: usize,
        text: &'a str,
        ncol: usize,
    ) -> Result<Self, GmlgError> {
        let fields: Vec<&str> = text.split(',').collect();
        if fields.len() != ncol {
            return Err(GmlgError::format(
                path,
                line,
                format!("{} fields, expected {ncol}", fields.len()),
            ));
        }
        Ok(CsvRow { path, line, fields })
    }

    /// Field `k` (from 0) parsed as a `T`, described as `what` in the error ("a number").
    pub(crate) fn parse<T: std::str::FromStr>(&self, k: usize, what: &str) -> Result<T, GmlgError> {
        self.fields[k].parse().map_err(|_| {
            GmlgError::format(
                self.path,
                self.line,
                format!("field {} '{}' is not {what}", k + 1, self.fields[k]),
            )
        })
    }

    /// An error at this row.
    pub(crate) fn error(&self, msg: impl Into<String>) -> GmlgError {
        GmlgError::format(self.path, self.line, msg)
    }
}

/// The text of a file; a missing one is bad input (it names the file), other failures I/O.
pub fn read_text(path: &Path) -> Result<String, GmlgError> {
    std::fs::read_to_string(path).map_err(|e| match e.kind() {
        std::io::ErrorKind::NotFound => GmlgError::input(path, "no such file"),
        _ => GmlgError::io(format!("reading {}", path.display()), e),
    })
}

/// A JSON file as `T`; a malformed one is a [`ErrorKind::Format`] error naming the file.
pub fn read_json<T: serde::de::DeserializeOwned>(path: &Path) -> Result<T, GmlgError> {
    let text = read_text(path)?;
    serde_json::from_str(&text).map_err(|e| GmlgError::format(path, e.line(), e.to_string()))
}

/// `v` as pretty JSON with every object's keys in sorted order (the shape of every JSON file
/// gmlg writes, whatever the field order of the type).
pub fn json_sorted<T: serde::Serialize>(v: &T) -> String {
    let v = serde_json::to_value(v).expect("gmlg's output types serialize");
    serde_json::to_string_pretty(&v).expect("a JSON value serializes")
}

/// Write a file atomically: a temporary name in the same directory, synced (a full disk or a
/// failed close is an error here, not a short file later), then renamed into place. On an
/// error the temporary file is removed and `path` is left as it was.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), GmlgError> {
    use std::io::Write;
    // NAME.tmp beside NAME (not NAME with its extension replaced: `a.csv` and `a.png` would
    // share one temporary file).
    let mut name = path.file_name().unwrap_or_default().to_os_string();
    name.push(".tmp");
    let tmp = path.with_file_name(name);
    let written = std::fs::File::create(&tmp)
        .and_then(|mut f| f.write_all(bytes).and_then(|()| f.sync_all()));
    if let Err(e) = written {
        let _ = std::fs::remove_file(&tmp);
        return Err(GmlgError::io(format!("writing {}", path.display()), e));
    }
    std::fs::rename(&tmp, path).map_err(|e| {
        let _ = std::fs::remove_file(&tmp);
        GmlgError::io(
            format!("renaming {} to {}", tmp.display(), path.display()),
            e,
        )
    })
}

/// Write a file (not atomically: for files inside a directory that is itself renamed into
/// place when complete).
pub fn write_file(path: &Path, bytes: &[u8]) -> Result<(), GmlgError> {
    std::fs::write(path, bytes).map_err(|e| GmlgError::io(format!("writing {}", path.display()), e))
}

/// Check an output directory before any work and lock it for this run: refuse a file, a
/// directory another run holds (whatever `overwrite` says), an existing directory unless
/// `overwrite`, or one that cannot be written; then remove the run's own files (`outputs`)
/// from a directory being overwritten. The directory stays locked while the guard lives.
pub fn prepare_out_dir(
    out: &Path,
    overwrite: bool,
    outputs: &[&str],
) -> Result<lock::DirLock, GmlgError> {
    let fail = |problem| GmlgError::output_dir(out, problem);
    if out.exists() {
        if !out.is_dir() {
            return Err(fail(OutputProblem::NotADirectory));
        }
        lock::check_free(out)?;
        if !overwrite {
            return Err(fail(OutputProblem::Exists));
        }
    }
    std::fs::create_dir_all(out).map_err(|e| fail(OutputProblem::Create(e)))?;
    let probe = out.join(".gmlg-write-test");
    std::fs::write(&probe, b"").map_err(|e| fail(OutputProblem::NotWritable(e)))?;
    let _ = std::fs::remove_file(probe);
    let guard = lock::DirLock::acquire(out)?;
    for f in outputs {
        let _ = std::fs::remove_file(out.join(f));
    }
    Ok(guard)
}
