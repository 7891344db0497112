//! What an analysis reads: `gmlg pile` and `gmlg silo` output directories and merged sweeps,
//! through the one reader of each file, grouped by (L, p_mu) for the piles.

use crate::error::GmlgError;
use crate::experiments::{driver, silo};
use crate::io::grains::{Columns, GrainRecord, GrainsFile};
use crate::io::run::RunSummary;
use crate::io::silo::AngleFile;
use crate::sweep::Kind;
use crate::sweep::merged::Merged;
use serde_json::{Value, json};
use std::path::Path;

/// Which lifetime T the analysis uses.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum LifetimeFrom {
    /// Column `lifetime`: updates from injection (MODEL.md §8).
    #[default]
    Injection,
    /// Column `lifetime_contact`: from the first disturbance of the pile, the grain's free
    /// fall left out (files written before the column cannot give it).
    Contact,
    /// Column `lifetime_motion`: from injection until the last mover came to rest, without
    /// the decay of fluidized flags on a resting pile (files written before the column cannot
    /// give it).
    Motion,
}

impl LifetimeFrom {
    /// The column this lifetime is read from, and the oldest columns that have it.
    fn column(self) -> (&'static str, Columns) {
        match self {
            LifetimeFrom::Injection => ("lifetime", Columns::Base),
            LifetimeFrom::Contact => ("lifetime_contact", Columns::Contact),
            LifetimeFrom::Motion => ("lifetime_motion", Columns::Motion),
        }
    }

    /// What the lifetime is, for reports.
    pub fn describe(self) -> &'static str {
        match self {
            LifetimeFrom::Injection => {
                "injection: column lifetime, updates from injection until activity ceased (MODEL.md §8)"
            }
            LifetimeFrom::Contact => {
                "contact: column lifetime_contact, updates from the first disturbance of the pile"
            }
            LifetimeFrom::Motion => {
                "motion: column lifetime_motion, updates from injection until the last mover came to rest"
            }
        }
    }
}

/// One pile run: its size, friction and per-grain columns.
#[derive(Clone, Debug)]
pub struct PileRun {
    pub size: usize,
    pub p_mu: f64,
    pub mass: Vec<f64>,
    pub lifetime: Vec<f64>,
    pub outflow: Vec<f64>,
    pub dissipated: Vec<f64>,
    /// Most particles moving at once during the grain's avalanche.
    pub peak_movers: Vec<f64>,
}

impl PileRun {
    fn of(size: usize, p_mu: f64, grains: &[GrainRecord], from: LifetimeFrom) -> PileRun {
        let col = |f: fn(&GrainRecord) -> f64| grains.iter().map(f).collect();
        PileRun {
            size,
            p_mu,
            mass: col(|g| g.mass as f64),
            lifetime: match from {
                LifetimeFrom::Injection => col(|g| g.lifetime as f64),
                LifetimeFrom::Contact => col(|g| g.lifetime_contact as f64),
                LifetimeFrom::Motion => col(|g| g.lifetime_motion as f64),
            },
            outflow: col(|g| g.outflow as f64),
            dissipated: col(|g| g.dissipated as f64),
            peak_movers: col(|g| g.peak_movers as f64),
        }
    }
}

/// The angles of one silo run.
#[derive(Clone, Copy, Debug)]
pub struct SiloRun {
    pub width: usize,
    pub p_mu: f64,
    pub repose: f64,
    pub marginal: f64,
    /// How much the slope still rose over the measured samples (`None`: not recorded).
    pub drift: Option<f64>,
}

/// Everything the analysis read, and what it says about it.
#[derive(Clone, Debug, Default)]
pub struct Inputs {
    pub lifetime_from: LifetimeFrom,
    pub piles: Vec<PileRun>,
    pub silos: Vec<SiloRun>,
    /// One JSON object per input directory (for `analysis.json`).
    pub sources: Vec<Value>,
    /// Runs left out, and why.
    pub notes: Vec<String>,
}

/// The runs of one (L, p_mu).
#[derive(Clone, Debug)]
pub struct Group<'a> {
    pub size: usize,
    pub p_mu: f64,
    pub runs: Vec<&'a PileRun>,
}

impl Group<'_> {
    /// Column `c` of every run: 0 mass, 1 lifetime, 2 outflow (droplets), 3 dissipated,
    /// 4 peak movers.
    pub fn column(&self, c: usize) -> Vec<Vec<f64>> {
        self.runs
            .iter()
            .map(|r| match c {
                0 => r.mass.clone(),
                1 => r.lifetime.clone(),
                2 => r.outflow.clone(),
                3 => r.dissipated.clone(),
                _ => r.peak_movers.clone(),
            })
            .collect()
    }
}

impl Inputs {
    /// Read every directory (pile output, silo output or merged sweep, in any mix).
    pub fn read(
        dirs: &[impl AsRef<Path>],
        lifetime_from: LifetimeFrom,
    ) -> Result<Inputs, GmlgError> {
        let mut inp = Inputs {
            lifetime_from,
            ..Default::default()
        };
        for d in dirs {
            inp.load(d.as_ref())?;
        }
        Ok(inp)
    }

    /// Refuse a file without the column of the lifetime asked for.
    fn check_lifetime_column(&self, f: &GrainsFile, path: &Path) -> Result<(), GmlgError> {
        let (name, since) = self.lifetime_from.column();
        if f.columns < since {
            return Err(GmlgError::format(
                path,
                1,
                format!(
                    "no {name} column (written before it existed): this lifetime cannot be read"
                ),
            ));
        }
        Ok(())
    }

    /// Add a pile run, unless it is a run already read (the same seed and rules give the same
    /// grains: two sweeps that share a task, or one directory named twice). Of a run and a
    /// longer continuation of it, the longer is kept: a run counted twice would pass for two
    /// independent samples.
    fn push_pile(&mut self, p: PileRun, from: &Path) {
        let same_start = |a: &PileRun, b: &PileRun| {
            let n = a.mass.len().min(b.mass.len());
            a.size == b.size
                && a.p_mu == b.p_mu
                && n > 0
                && a.mass[..n] == b.mass[..n]
                && a.lifetime[..n] == b.lifetime[..n]
                && a.outflow[..n] == b.outflow[..n]
        };
        match self.piles.iter().position(|q| same_start(q, &p)) {
            Some(i) => {
                self.notes.push(format!(
                    "{}: a run of L = {}, p_mu = {} repeats one already read ({} and {} grains, the same from the start): counted once",
                    from.display(),
                    p.size,
                    p.p_mu,
                    self.piles[i].mass.len(),
                    p.mass.len()
                ));
                if p.mass.len() > self.piles[i].mass.len() {
                    self.piles[i] = p;
                }
            }
            None => self.piles.push(p),
        }
    }

    fn load(&mut self, dir: &Path) -> Result<(), GmlgError> {
        if !dir.is_dir() {
            return Err(GmlgError::input(dir, "not a directory"));
        }
        let has = |f: &str| dir.join(f).is_file();
        if has(driver::GRAINS) && has(driver::RUN) {
            let r = RunSummary::read_key(&dir.join(driver::RUN))?;
            let path = dir.join(driver::GRAINS);
            let f = GrainsFile::read(&path, false)?;
            self.check_lifetime_column(&f, &path)?;
            for run in &f.runs {
                let p = PileRun::of(r.size, r.params.p_mu, &run.grains, self.lifetime_from);
                self.push_pile(p, &path);
            }
            self.sources.push(
                json!({"dir": dir.display().to_string(), "kind": "pile", "size": r.size, "p_mu": r.params.p_mu}),
            );
        } else if has(silo::SLOPE) && has(silo::ANGLE) {
            let a = AngleFile::read(&dir.join(silo::ANGLE))?;
            match &a.angles {
                Some(g) => self.silos.push(SiloRun {
                    width: a.width,
                    p_mu: a.params.p_mu,
                    repose: g.angle_of_repose,
                    marginal: g.angle_of_marginal_stability,
                    drift: Some(g.drift),
                }),
                None => self.notes.push(format!(
                    "{}: no angles (too few slope samples); left out",
                    dir.display()
                )),
            }
            self.sources.push(
                json!({"dir": dir.display().to_string(), "kind": "silo", "width": a.width, "p_mu": a.params.p_mu}),
            );
        } else if let Some(m) = Merged::find(dir) {
            self.load_merged(dir, &m)?;
        } else {
            return Err(GmlgError::input(
                dir,
                "neither a pile output (grains.csv + run.json), a silo output (slope.csv + angle.json) nor a merged sweep (index.json)",
            ));
        }
        Ok(())
    }

    fn load_merged(&mut self, dir: &Path, merged_dir: &Path) -> Result<(), GmlgError> {
        let m = Merged::read(merged_dir)?;
        for g in &m.index.groups {
            match g.kind {
                Kind::Pile => {
                    let f = m.pile_runs(g)?;
                    self.check_lifetime_column(&f, &merged_dir.join(&g.name).join(driver::GRAINS))?;
                    for run in &f.runs {
                        let p = PileRun::of(g.extent(), g.p_mu, &run.grains, self.lifetime_from);
                        self.push_pile(p, &merged_dir.join(&g.name));
                    }
                }
                Kind::Silo => {
                    for row in m.silo_angles(g)? {
                        match row.angles {
                            Some(a) => self.silos.push(SiloRun {
                                width: g.extent(),
                                p_mu: g.p_mu,
                                repose: a.repose,
                                marginal: a.marginal,
                                drift: a.drift,
                            }),
                            None => self.notes.push(format!(
                                "{}: task {} has no angles; left out",
                                merged_dir.join(&g.name).display(),
                                row.task
                            )),
                        }
                    }
                }
            }
        }
        self.sources.push(json!({"dir": dir.display().to_string(), "kind": "merged sweep", "groups": m.index.groups.len()}));
        Ok(())
    }

    /// The pile runs by (L, p_mu), in rising L then p_mu.
    pub fn groups(&self) -> Vec<Group<'_>> {
        let mut gs: Vec<Group> = Vec::new();
        for r in &self.piles {
            match gs.iter_mut().find(|g| g.size == r.size && g.p_mu == r.p_mu) {
                Some(g) => g.runs.push(r),
                None => gs.push(Group {
                    size: r.size,
                    p_mu: r.p_mu,
                    runs: vec![r],
                }),
            }
        }
        gs.sort_by(|a, b| a.size.cmp(&b.size).then(a.p_mu.total_cmp(&b.p_mu)));
        gs
    }
}
