//! Slurm job arrays for a sweep: `slurm/array.sbatch` (one array task per manifest task)
//! and `slurm/merge.sbatch` (the merge, after the array), and `sbatch` itself.

use super::Sweep;
use crate::error::{ErrorKind, GmlgError, Setting};
use std::path::{Path, PathBuf};

/// Slurm job settings of `gmlg sweep submit`.
#[derive(Clone, Debug, Default)]
pub struct SlurmOptions {
    pub partition: Option<String>,
    pub time: Option<String>,
    pub max_parallel: Option<usize>,
    /// Only the tasks not done (and not running) instead of the whole array.
    pub unfinished_only: bool,
    /// The gmlg executable the jobs run (absolute).
    pub exe: PathBuf,
}

/// Quote for a POSIX shell.
pub fn shell_quote(s: &str) -> String {
    format!("'{}'", s.replace('\'', r"'\''"))
}

/// `0-3,5,7-9` from sorted indices.
pub fn compress_ranges(v: &[usize]) -> String {
    let mut out = Vec::new();
    let mut i = 0;
    while i < v.len() {
        let mut j = i;
        while j + 1 < v.len() && v[j + 1] == v[j] + 1 {
            j += 1;
        }
        out.push(if i == j {
            v[i].to_string()
        } else {
            format!("{}-{}", v[i], v[j])
        });
        i = j + 1;
    }
    out.join(",")
}

/// The two batch scripts of a submission.
#[derive(Clone, Debug)]
pub struct SlurmScripts {
    pub array_path: PathBuf,
    pub array: String,
    pub merge_path: PathBuf,
    pub merge: String,
    /// The `--array` value, e.g. `0-99%10`; `None` when every task is done or running.
    pub array_spec: Option<String>,
}

/// Whether `t` is one of the time formats `sbatch --time` accepts.
fn slurm_time(t: &str) -> bool {
    if t.eq_ignore_ascii_case("unlimited") || t.eq_ignore_ascii_case("infinite") {
        return true;
    }
    let num = |s: &str| !s.is_empty() && s.len() <= 9 && s.bytes().all(|b| b.is_ascii_digit());
    let (days, rest) = match t.split_once('-') {
        Some((d, r)) => (Some(d), r),
        None => (None, t),
    };
    let parts: Vec<&str> = rest.split(':').collect();
    if !parts.iter().all(|p| num(p)) {
        return false;
    }
    match days {
        Some(d) => num(d) && (1..=3).contains(&parts.len()),
        None => (1..=3).contains(&parts.len()),
    }
}

impl Sweep {
    /// Write `slurm/array.sbatch` and `slurm/merge.sbatch` (and create `slurm/logs/`).
    pub fn write_slurm_scripts(&self, o: &SlurmOptions) -> Result<SlurmScripts, GmlgError> {
        for (setting, v) in [(Setting::Partition, &o.partition), (Setting::Time, &o.time)] {
            if let Some(v) = v
                && (v.is_empty()
                    || !v
                        .chars()
                        .all(|c| c.is_ascii_alphanumeric() || "_.,:-+".contains(c)))
            {
                return Err(GmlgError::setting(
                    setting,
                    format!("{v:?}"),
                    "use letters, digits and _ . , : - + only",
                ));
            }
        }
        if let Some(t) = &o.time
            && !slurm_time(t)
        {
            return Err(GmlgError::setting(
                Setting::Time,
                t,
                "not a Slurm time limit: MINUTES, MINUTES:SECONDS, HOURS:MINUTES:SECONDS, DAYS-HOURS, DAYS-HOURS:MINUTES or DAYS-HOURS:MINUTES:SECONDS",
            ));
        }
        if o.max_parallel == Some(0) {
            return Err(GmlgError::setting(
                Setting::MaxParallel,
                0,
                "at least one task at a time",
            ));
        }
        let dir = std::fs::canonicalize(&self.dir)
            .map_err(|e| GmlgError::io(format!("resolving {}", self.dir.display()), e))?;
        let slurm = dir.join("slurm");
        let logs = slurm.join("logs");
        std::fs::create_dir_all(&logs)
            .map_err(|e| GmlgError::io(format!("creating {}", logs.display()), e))?;
        let n = self.tasks.len();
        let idx: Vec<usize> = if o.unfinished_only {
            let st = self.status();
            self.check_foreign(&st)?;
            (0..n).filter(|&i| st[i].pending()).collect()
        } else {
            (0..n).collect()
        };
        let array_spec = (!idx.is_empty()).then(|| {
            let base = if idx.len() == n {
                format!("0-{}", n - 1)
            } else {
                compress_ranges(&idx)
            };
            match o.max_parallel {
                Some(k) => format!("{base}%{k}"),
                None => base,
            }
        });
        let exe = shell_quote(&o.exe.display().to_string());
        let d = shell_quote(&dir.display().to_string());
        let id8 = &self.header.sweep_id[..8.min(self.header.sweep_id.len())];
        let mut common = String::new();
        if let Some(p) = &o.partition {
            common.push_str(&format!("#SBATCH --partition={p}\n"));
        }
        if let Some(t) = &o.time {
            common.push_str(&format!("#SBATCH --time={t}\n"));
        }
        let array = format!(
            "#!/bin/bash\n\
             # gmlg sweep {id}: one array task per manifest task ({n} tasks). Written by `gmlg sweep submit`.\n\
             # A task that is already complete returns at once, so resubmitting redoes only what is missing.\n\
             #SBATCH --job-name=gmlg-{id8}\n\
             #SBATCH --array={spec}\n\
             #SBATCH --ntasks=1\n\
             #SBATCH --cpus-per-task=1\n\
             #SBATCH --output={logs}/task-%a-job-%A.out\n\
             # SIGTERM a minute before the time limit: a pile task checkpoints, and a resubmission\n\
             # continues it from there.\n\
             #SBATCH --signal=B:TERM@60\n\
             {common}\
             set -euo pipefail\n\
             exec {exe} sweep run {d}\n",
            id = self.header.sweep_id,
            spec = array_spec.as_deref().unwrap_or("none"),
            logs = logs.display(),
        );
        let merge = format!(
            "#!/bin/bash\n\
             # gmlg sweep {id}: merge every task into {dir}/merged (submitted with --dependency=afterok on the array).\n\
             #SBATCH --job-name=gmlg-{id8}-merge\n\
             #SBATCH --ntasks=1\n\
             #SBATCH --cpus-per-task=1\n\
             #SBATCH --output={logs}/merge-job-%j.out\n\
             {common}\
             set -euo pipefail\n\
             exec {exe} sweep merge {d}\n",
            id = self.header.sweep_id,
            dir = dir.display(),
            logs = logs.display(),
        );
        let array_path = slurm.join("array.sbatch");
        let merge_path = slurm.join("merge.sbatch");
        crate::io::write_atomic(&array_path, array.as_bytes())?;
        crate::io::write_atomic(&merge_path, merge.as_bytes())?;
        Ok(SlurmScripts {
            array_path,
            array,
            merge_path,
            merge,
            array_spec,
        })
    }
}

/// Whether `prog` is an executable file on `PATH`.
pub fn on_path(prog: &str) -> bool {
    std::env::var_os("PATH").is_some_and(|p| {
        std::env::split_paths(&p).any(|d| {
            let f = d.join(prog);
            f.is_file()
                && std::fs::metadata(&f).is_ok_and(|m| {
                    use std::os::unix::fs::PermissionsExt;
                    m.permissions().mode() & 0o111 != 0
                })
        })
    })
}

/// The error of a missing `sbatch` (the CLI adds what to do instead).
pub fn no_sbatch() -> GmlgError {
    ErrorKind::ToolMissing {
        tool: "sbatch".into(),
        msg: "submit from a Slurm login node (or load its module)".into(),
    }
    .into()
}

/// `sbatch --parsable [--dependency=…] SCRIPT`: the job id.
pub fn sbatch(script: &Path, dependency: Option<&str>) -> Result<String, GmlgError> {
    let mut c = std::process::Command::new("sbatch");
    c.arg("--parsable");
    if let Some(d) = dependency {
        c.arg(format!("--dependency={d}"));
    }
    c.arg(script);
    let o = c.output().map_err(|e| {
        if e.kind() == std::io::ErrorKind::NotFound {
            no_sbatch()
        } else {
            GmlgError::io("running sbatch", e)
        }
    })?;
    if !o.status.success() {
        return Err(ErrorKind::Tool {
            tool: "sbatch".into(),
            msg: format!(
                "{} refused the job: {}",
                script.display(),
                String::from_utf8_lossy(&o.stderr).trim()
            ),
        }
        .into());
    }
    let out = String::from_utf8_lossy(&o.stdout);
    let id = out
        .trim()
        .split(';')
        .next()
        .unwrap_or("")
        .trim()
        .to_string();
    if id.is_empty() || !id.chars().all(|c| c.is_ascii_digit()) {
        return Err(ErrorKind::Tool {
            tool: "sbatch".into(),
            msg: format!("printed {out:?}, not a job id"),
        }
        .into());
    }
    Ok(id)
}
