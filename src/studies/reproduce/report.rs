//! `report.md` of a reproduction: the verdicts table, the failed runs, the notes, the plots
//! of `analysis/` and the commands that made it.

use super::verdicts::Verdict;
use crate::error::GmlgError;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// Write `report.md` with the verdicts, the plots found in `analysis/`, and the commands.
pub fn write_report(
    dir: &Path,
    v: &[Verdict],
    commands: &[String],
    seconds: f64,
    full: bool,
    failed: &[String],
) -> Result<PathBuf, GmlgError> {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "# gmlg reproduce {} — the paper's results V1–V7\n",
        if full { "--full" } else { "--quick" }
    );
    // Compute time of every task (a rerun reuses finished tasks, so this invocation's wall
    // time alone would understate it).
    let (mut task_secs, mut tasks) = (0.0, 0usize);
    for sweep in std::fs::read_dir(dir.join("sweeps"))
        .into_iter()
        .flatten()
        .flatten()
    {
        for t in std::fs::read_dir(sweep.path().join("tasks"))
            .into_iter()
            .flatten()
            .flatten()
        {
            for f in ["run.json", "angle.json"] {
                if let Ok(b) = std::fs::read(t.path().join(f))
                    && let Ok(j) = serde_json::from_slice::<serde_json::Value>(&b)
                    && let Some(w) = j["wall_seconds"].as_f64()
                {
                    task_secs += w;
                    tasks += 1;
                }
            }
        }
    }
    let _ = writeln!(
        s,
        "gmlg {}, rules hash in every run.json; {tasks} runs, {task_secs:.0} s of compute (sum over runs); this invocation took {seconds:.0} s.\n",
        crate::VERSION
    );
    let _ = writeln!(
        s,
        "| # | result | paper | measured | verdict |\n|---|---|---|---|---|"
    );
    for r in v {
        let _ = writeln!(
            s,
            "| {} | {} | {} | {} | **{}** |",
            r.id, r.result, r.paper, r.measured, r.verdict
        );
    }
    if !failed.is_empty() {
        let _ = writeln!(
            s,
            "\n**{} run(s) failed and are left out of the analysis:**\n",
            failed.len()
        );
        for f in failed {
            let _ = writeln!(s, "- {f}");
        }
    }
    let _ = writeln!(s, "\nNotes:");
    for r in v {
        if !r.note.is_empty() {
            let _ = writeln!(s, "- {}: {}", r.id, r.note);
        }
    }
    let mut pngs: Vec<String> = std::fs::read_dir(dir.join("analysis"))
        .map(|rd| {
            rd.flatten()
                .map(|e| e.file_name().to_string_lossy().to_string())
                .filter(|n| n.ends_with(".png"))
                .collect()
        })
        .unwrap_or_default();
    pngs.sort();
    if !pngs.is_empty() {
        let _ = writeln!(s, "\n## Plots\n");
        for p in pngs {
            let _ = writeln!(s, "![{p}](analysis/{p})\n");
        }
    }
    let _ = writeln!(s, "\n## Commands\n\n```sh");
    for c in commands {
        let _ = writeln!(s, "{c}");
    }
    let _ = writeln!(s, "```");
    let p = dir.join("report.md");
    crate::io::write_atomic(&p, s.as_bytes())?;
    Ok(p)
}
