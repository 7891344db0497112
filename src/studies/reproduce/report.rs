//! `report.md` of a reproduction: the verdicts table, the failed runs, the notes, the plots
//! of `analysis/` and the commands that made it.

use super::verdicts::Verdict;
use crate::analysis::picture::{DEFINITIONS, Picture, spill_decay};
use crate::error::GmlgError;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// Write `report.md` with the verdicts, the avalanche picture of every (L, p_mu), the plots
/// found in `analysis/`, and the commands.
#[allow(clippy::too_many_arguments)]
pub fn write_report(
    dir: &Path,
    v: &[Verdict],
    pictures: &[Picture],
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
    if !pictures.is_empty() {
        picture_section(&mut s, pictures);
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

/// The avalanche picture as a table, and how P(M > 0) falls with L.
fn picture_section(s: &mut String, pictures: &[Picture]) {
    let pct = |x: f64| format!("{:.3} %", 100.0 * x);
    let _ = writeln!(
        s,
        "\n## The avalanche picture\n\n| L | p_mu | runs × grains | P(M > 0) | outflow in big events | single-grain share | M: 99 % quantile / max of spills | empty bins of p(M) below the 99 % quantile | median T of spills |\n|---|---|---|---|---|---|---|---|---|"
    );
    for p in pictures {
        let holes = if p.holes.is_empty() {
            "none".to_string()
        } else {
            p.holes
                .iter()
                .map(|h| format!("[{:.1}, {:.1})", h.0, h.1))
                .collect::<Vec<_>>()
                .join(" ")
        };
        let _ = writeln!(
            s,
            "| {} | {} | {} × {} | {}{} | {} | {} | {} / {} | {} | {} |",
            p.size,
            p.p_mu,
            p.runs,
            p.grains / p.runs.max(1),
            pct(p.p_spill),
            p.p_spill_sd
                .map_or(String::new(), |sd| format!(" (sd {})", pct(sd))),
            p.big_share.map_or("—".into(), |b| format!("{b:.2}")),
            pct(p.single_share),
            p.q99_spill.map_or("—".into(), |q| format!("{q:.0}")),
            p.max_spill.map_or("—".into(), |q| format!("{q:.0}")),
            holes,
            p.spill_lifetime_median
                .map_or("—".into(), |t| format!("{t:.0}")),
        );
    }
    for d in spill_decay(pictures) {
        let _ = writeln!(
            s,
            "\nP(M > 0) at p_mu = {} falls as L^-k over L = {:?}: k = {:.2} from the smallest to the largest L, {:.2} by least squares.",
            d.p_mu, d.sizes, d.end_to_end, d.least_squares
        );
    }
    let _ = writeln!(s, "\nDefinitions: {DEFINITIONS}.");
}
