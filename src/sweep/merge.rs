//! Merging a sweep: every done task's files, grouped by (kind, size or width, p_mu), into
//! `merged/` (the layout of [`super::merged`]), written into a temporary directory and
//! renamed into place. The merge holds no timings, so the same manifest merges to the same
//! bytes wherever it ran.

use super::merged::{Group, INDEX_COLUMNS, LAYOUT, MERGED, MERGED_FORMAT, MergedIndex};
use super::{Kind, Sweep, Task, TaskState};
use crate::error::{ErrorKind, GmlgError};
use crate::experiments::{driver, silo};
use crate::io::grains::{GrainsFile, RunGrains, RunKey};
use crate::io::run::RunSummary;
use crate::io::silo::{
    AngleFile, AnglesRow, AnglesSummary, MERGED_SLOPE_HEADER, angles_text, read_slope_rows,
};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// What [`Sweep::merge`] wrote.
#[derive(Clone, Debug)]
pub struct MergeReport {
    pub dir: PathBuf,
    pub tasks_merged: usize,
    pub tasks: usize,
    pub groups: usize,
}

/// The groups of a sweep: (kind, size or width, p_mu's bits) → tasks, in task order.
type Groups = BTreeMap<(Kind, usize, u64), Vec<usize>>;

impl Sweep {
    /// Merge every task into `merged/`. With `partial`, tasks that are not done are listed in
    /// the index with their status and left out of the group files (at least one must be
    /// done; nothing is written otherwise).
    pub fn merge(&self, partial: bool) -> Result<MergeReport, GmlgError> {
        let states = self.status();
        self.check_foreign(&states)?;
        let not_done: Vec<(usize, &'static str)> = states
            .iter()
            .enumerate()
            .filter(|(_, s)| **s != TaskState::Done)
            .map(|(n, s)| (n, s.name()))
            .collect();
        if not_done.len() == self.tasks.len() && partial {
            // An empty merge would read as a sweep without results.
            return Err(ErrorKind::NothingDone {
                total: self.tasks.len(),
            }
            .into());
        }
        if !not_done.is_empty() && !partial {
            return Err(ErrorKind::Incomplete {
                not_done,
                total: self.tasks.len(),
            }
            .into());
        }
        let merged = self.dir.join(MERGED);
        if let Ok(prev) = MergedIndex::read(&merged)
            && prev.sweep.sweep_id != self.header.sweep_id
        {
            return Err(GmlgError::input(
                &merged,
                format!(
                    "holds the merge of sweep {}, not of this sweep {}: move it away",
                    prev.sweep.sweep_id, self.header.sweep_id
                ),
            ));
        }
        let groups = self.groups()?;
        let tmp = self
            .dir
            .join(format!("{MERGED}.tmp-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&tmp);
        std::fs::create_dir_all(&tmp)
            .map_err(|e| GmlgError::io(format!("creating {}", tmp.display()), e))?;
        let mut group_rows = Vec::new();
        let mut group_of = vec![String::new(); self.tasks.len()];
        for ((kind, size, _), v) in &groups {
            let done: Vec<usize> = v
                .iter()
                .copied()
                .filter(|&n| states[n] == TaskState::Done)
                .collect();
            let g = self.merge_group(&tmp, *kind, *size, v, &done)?;
            for &n in v {
                group_of[n] = g.name.clone();
            }
            group_rows.push(g);
        }
        let rows = (0..self.tasks.len())
            .map(|n| self.index_row(n, &states[n], &group_of[n]))
            .collect::<Result<Vec<_>, _>>()?;
        MergedIndex {
            gmlg_sweep_merged: MERGED_FORMAT,
            sweep: self.header.clone(),
            layout: LAYOUT.into(),
            complete: not_done.is_empty(),
            tasks: rows,
            groups: group_rows,
        }
        .write(&tmp)?;
        if merged.exists() {
            std::fs::remove_dir_all(&merged)
                .map_err(|e| GmlgError::io(format!("removing {}", merged.display()), e))?;
        }
        std::fs::rename(&tmp, &merged)
            .map_err(|e| GmlgError::io(format!("renaming {}", tmp.display()), e))?;
        Ok(MergeReport {
            dir: merged,
            tasks_merged: self.tasks.len() - not_done.len(),
            tasks: self.tasks.len(),
            groups: groups.len(),
        })
    }

    /// The groups, refusing a sweep whose runs of one (kind, size, p_mu) differ in another
    /// parameter.
    fn groups(&self) -> Result<Groups, GmlgError> {
        let mut groups = Groups::new();
        for (n, t) in self.tasks.iter().enumerate() {
            groups
                .entry((t.kind(), t.size(), t.params().p_mu.to_bits()))
                .or_default()
                .push(n);
        }
        let same = |a: &Task, b: &Task| -> bool {
            let (pa, pb) = (a.params(), b.params());
            pa.p_k == pb.p_k
                && pa.p_g == pb.p_g
                && a.grains() == b.grains()
                && match (a, b) {
                    (Task::Pile(x), Task::Pile(y)) => {
                        x.warmup == y.warmup && x.max_updates_per_grain == y.max_updates_per_grain
                    }
                    (Task::Silo(x), Task::Silo(y)) => {
                        x.interval == y.interval
                            && x.sample_every == y.sample_every
                            && x.extra_rows == y.extra_rows
                    }
                    _ => false,
                }
        };
        for v in groups.values() {
            let a = &self.tasks[v[0]];
            if let Some(&b) = v.iter().find(|&&b| !same(a, &self.tasks[b])) {
                return Err(GmlgError::input(
                    self.dir.join(super::MANIFEST),
                    format!(
                        "tasks {} and {b} share {} p_mu={} but differ in another parameter (p_k, p_g, grains, warm-up, …); the merge groups runs by size and p_mu only",
                        v[0],
                        a.kind().name(),
                        a.params().p_mu
                    ),
                ));
            }
        }
        Ok(groups)
    }

    /// Write one group's files into `tmp` from its done tasks.
    fn merge_group(
        &self,
        tmp: &Path,
        kind: Kind,
        size: usize,
        tasks: &[usize],
        done: &[usize],
    ) -> Result<Group, GmlgError> {
        let t0 = &self.tasks[tasks[0]];
        let p = t0.params();
        let name = Group::name_of(kind, size, p.p_mu);
        let gdir = tmp.join(&name);
        std::fs::create_dir_all(&gdir)
            .map_err(|e| GmlgError::io(format!("creating {}", gdir.display()), e))?;
        let files = match kind {
            Kind::Pile => self.merge_piles(&gdir, done)?,
            Kind::Silo => self.merge_silos(&gdir, done)?,
        };
        Ok(Group {
            kind,
            size: (kind == Kind::Pile).then_some(size),
            width: (kind == Kind::Silo).then_some(size),
            p_mu: p.p_mu,
            p_k: p.p_k,
            p_g: p.p_g,
            grains: t0.grains(),
            warmup: match t0 {
                Task::Pile(x) => Some(x.warmup),
                Task::Silo(_) => None,
            },
            tasks: tasks.to_vec(),
            runs_done: done.len(),
            files: files.iter().map(|f| format!("{name}/{f}")).collect(),
            name,
        })
    }

    fn key(&self, n: usize) -> RunKey {
        RunKey {
            task: n,
            run: self.tasks[n].run(),
            seed: self.tasks[n].seed(),
        }
    }

    /// The group's `grains.csv`: every run's rows, read (and checked) from its task. Every
    /// task of a group must have the same header (the current one or an older one), which the
    /// merged file carries.
    fn merge_piles(&self, gdir: &Path, done: &[usize]) -> Result<Vec<&'static str>, GmlgError> {
        let mut out = GrainsFile::default();
        for (i, &n) in done.iter().enumerate() {
            let path = self.task_dir(n).join(driver::GRAINS);
            let f = GrainsFile::read(&path, false)?;
            if i > 0 && f.columns != out.columns {
                return Err(GmlgError::format(
                    &path,
                    1,
                    "another header than the group's first task",
                ));
            }
            out.columns = f.columns;
            out.runs.push(RunGrains {
                key: Some(self.key(n)),
                grains: f.runs.into_iter().flat_map(|r| r.grains).collect(),
            });
        }
        crate::io::write_file(&gdir.join(driver::GRAINS), out.to_text().as_bytes())?;
        Ok(vec![driver::GRAINS])
    }

    /// The group's `slope.csv` (every run's samples) and `angles.csv` (one row per run).
    fn merge_silos(&self, gdir: &Path, done: &[usize]) -> Result<Vec<&'static str>, GmlgError> {
        let mut slope = format!("{MERGED_SLOPE_HEADER}\n");
        let mut rows = Vec::new();
        for &n in done {
            let k = self.key(n);
            for l in read_slope_rows(&self.task_dir(n).join(silo::SLOPE))? {
                slope.push_str(&format!("{n},{},{},{l}\n", k.run, k.seed));
            }
            let a = AngleFile::read(&self.task_dir(n).join(silo::ANGLE))?;
            rows.push(AnglesRow {
                task: n,
                run: k.run,
                seed: k.seed,
                angles: a.angles.as_ref().map(AnglesSummary::from),
            });
        }
        crate::io::write_file(&gdir.join(silo::SLOPE), slope.as_bytes())?;
        crate::io::write_file(&gdir.join("angles.csv"), angles_text(&rows).as_bytes())?;
        Ok(vec![silo::SLOPE, "angles.csv"])
    }

    /// Task `n`'s row of the index: its parameters, state, output and, when done, the
    /// summary numbers of its run.
    fn index_row(
        &self,
        n: usize,
        state: &TaskState,
        group: &str,
    ) -> Result<serde_json::Map<String, serde_json::Value>, GmlgError> {
        let t = &self.tasks[n];
        let p = t.params();
        let mut row = serde_json::Map::new();
        let mut put = |k: &str, v: serde_json::Value| {
            debug_assert!(INDEX_COLUMNS.contains(&k));
            row.insert(k.to_string(), v);
        };
        put("task", n.into());
        put("kind", t.kind().name().into());
        put("run", t.run().into());
        put("seed", t.seed().into());
        match t {
            Task::Pile(x) => {
                put("size", x.size.into());
                put("warmup", x.warmup.to_string().into());
            }
            Task::Silo(x) => put("width", x.width.into()),
        }
        put("p_mu", p.p_mu.into());
        put("p_k", p.p_k.into());
        put("p_g", p.p_g.into());
        put("grains", t.grains().into());
        put("status", state.name().into());
        put("output", format!("tasks/{n:04}").into());
        put("group", group.into());
        if *state == TaskState::Done {
            match t {
                Task::Pile(_) => {
                    let r = RunSummary::read(&self.task_dir(n).join(driver::RUN))?;
                    for (k, v) in [
                        ("warmup_grains", r.warmup_grains),
                        ("grains_measured", r.grains_measured),
                        ("grains_capped", r.grains_capped),
                        ("warmup_capped", r.warmup_capped),
                        ("outflow_measured", r.outflow_measured),
                        ("mass_final", r.mass_final),
                        ("updates_total", r.updates_total),
                    ] {
                        put(k, v.into());
                    }
                }
                Task::Silo(_) => {
                    let a = AngleFile::read(&self.task_dir(n).join(silo::ANGLE))?;
                    let a = a.angles.as_ref();
                    put("angle_of_repose", a.map(|a| a.angle_of_repose).into());
                    put(
                        "angle_of_marginal_stability",
                        a.map(|a| a.angle_of_marginal_stability).into(),
                    );
                }
            }
        }
        Ok(row)
    }
}
