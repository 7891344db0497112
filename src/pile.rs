//! The half-pile box and its quasi-static driver (MODEL.md §7–§8).
//!
//! Geometry: column 0 is the closed wall, columns 1..=L the support (floor row 0 solid), column
//! L+1 the sink past the open rim. Grains are dropped as S movers in column 2, `drop_height`
//! rows above the local surface; the next one only when activity has ceased.

use crate::engine::rules::Rules;
use crate::engine::step::support_now;
use crate::engine::{Stepper, World};
use crate::error::GmlgError;
use crate::ruleset::lattice::*;

/// Configuration of a half-pile run.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct PileConfig {
    /// L: number of support columns.
    pub size: usize,
    pub seed: u64,
    /// Cap K on updates per grain; a grain that hits it is flagged, never dropped.
    pub max_updates_per_grain: u64,
    /// Rows above the local surface at which a grain is injected.
    pub drop_height: usize,
    /// Update the whole lattice every time instead of the active region (same results).
    #[serde(default)]
    pub full_updates: bool,
}

impl PileConfig {
    pub fn new(size: usize, seed: u64) -> PileConfig {
        PileConfig {
            size,
            seed,
            max_updates_per_grain: 100_000,
            drop_height: 4,
            full_updates: false,
        }
    }
    /// Rows of the box: room for a 60° pile against the wall plus the drop zone.
    pub fn height(&self) -> usize {
        (3 * self.size).div_ceil(2) + self.drop_height + 8
    }
    pub fn width(&self) -> usize {
        self.size + 2
    }
    /// Check the configuration before any work (sizes, memory).
    pub fn validate(&self) -> Result<(), GmlgError> {
        if self.size < 4 {
            return Err(GmlgError::Size(format!(
                "--size {}: the half-pile needs at least 4 support columns",
                self.size
            )));
        }
        crate::engine::world::check_box_memory(
            &format!("--size {}: the box", self.size),
            self.width(),
            self.height(),
        )?;
        if self.max_updates_per_grain == 0 {
            return Err(GmlgError::Value(
                "--max-updates-per-grain must be at least 1".into(),
            ));
        }
        if self.drop_height == 0 {
            return Err(GmlgError::Value(
                "the drop height must be at least 1 row".into(),
            ));
        }
        Ok(())
    }
}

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
    /// Column `lifetime_contact` of grains.csv (absent, read as 0, in files written before it).
    #[serde(default)]
    pub lifetime_contact: u64,
}

impl GrainRecord {
    pub const CSV_HEADER: &'static str =
        "grain,mass,lifetime,outflow,dissipated,potential,peak_movers,capped,lifetime_contact";
    /// The header of grains.csv before the `lifetime_contact` column (still read everywhere).
    pub const CSV_HEADER_V1: &'static str =
        "grain,mass,lifetime,outflow,dissipated,potential,peak_movers,capped";
    /// Whether `h` is a grains.csv header this version reads (the current one or V1).
    pub fn known_header(h: &str) -> bool {
        h == Self::CSV_HEADER || h == Self::CSV_HEADER_V1
    }
    pub fn csv(&self) -> String {
        format!(
            "{},{},{},{},{},{},{},{},{}",
            self.grain,
            self.mass,
            self.lifetime,
            self.outflow,
            self.dissipated,
            self.potential,
            self.peak_movers,
            self.capped as u8,
            self.lifetime_contact
        )
    }
}

/// Mass, movers and fluidized nodes of the lattice, in one pass.
pub fn activity(w: &World) -> (u64, u64, u64) {
    let (mut mass, mut movers, mut fluid) = (0u64, 0u64, 0u64);
    for (n, h) in w.node.iter().zip(&w.hb) {
        mass += ((n & 0x7f).count_ones() + (h & 0x3f).count_ones()) as u64;
        movers += (n & MOVERS).count_ones() as u64;
        fluid += (n >> 7) as u64;
    }
    (mass, movers, fluid)
}

pub fn potential(w: &World) -> u64 {
    mass_potential(w).1
}

/// Mass and potential energy (sum of particle levels) of the lattice, in one pass.
pub fn mass_potential(w: &World) -> (u64, u64) {
    let (mut mass, mut u) = (0u64, 0u64);
    for (i, (col_n, col_h)) in w
        .node
        .chunks_exact(w.height)
        .zip(w.hb.chunks_exact(w.height))
        .enumerate()
    {
        // Level of row j in column i: 2j + (i mod 2).
        let (mut m, mut mj) = (0u64, 0u64);
        for (j, (n, h)) in col_n.iter().zip(col_h).enumerate() {
            let c = ((n & 0x7f).count_ones() + (h & 0x3f).count_ones()) as u64;
            m += c;
            mj += c * j as u64;
        }
        mass += m;
        u += 2 * mj + (i as u64 & 1) * m;
    }
    debug_assert_eq!(u, {
        let mut v = 0;
        for i in 0..w.width {
            for j in 0..w.height {
                let k = w.idx(i, j);
                v += ((w.node[k] & 0x7f).count_ones() + (w.hb[k] & 0x3f).count_ones()) as u64
                    * w.level(i, j);
            }
        }
        v
    });
    (mass, u)
}

/// Whether an update left the injected grain in free flight: one mover, no fluidized or loose
/// node, no outflow (the pile is quiescent when a grain is injected, so anything else means the
/// grain has touched it: stopped, been stopped by friction, set a particle off or fluidized a
/// node).
pub fn free_flight(st: &crate::engine::step::StepStats) -> bool {
    st.movers == 1 && st.fluid == 0 && st.loose == 0 && st.outflow == 0
}

/// The half-pile experiment.
#[derive(Clone, Debug)]
pub struct Pile {
    pub cfg: PileConfig,
    pub world: World,
    /// How the world is updated (active region or full updates).
    pub stepper: Stepper,
    /// Grains injected so far.
    pub grains: u64,
    /// Grains whose avalanche hit the cap.
    pub capped: u64,
}

/// Column the grains are dropped into (the second from the closed wall).
pub const DROP_COLUMN: usize = 2;

impl Pile {
    pub fn new(cfg: PileConfig) -> Result<Pile, GmlgError> {
        cfg.validate()?;
        let (wd, ht) = (cfg.width(), cfg.height());
        let mut w = World::new(wd, ht, false)?;
        for j in 0..ht {
            w.set_solid(0, j);
            w.set_sink(wd - 1, j);
        }
        for i in 1..wd - 1 {
            w.set_solid(i, 0);
        }
        Ok(Pile {
            stepper: Stepper::with_active_region(!cfg.full_updates),
            cfg,
            world: w,
            grains: 0,
            capped: 0,
        })
    }

    /// Highest row in column i holding a particle (0 = the floor).
    pub fn surface_row(&self, i: usize) -> usize {
        let w = &self.world;
        (1..w.height)
            .rev()
            .find(|&j| w.state(i, j).mass() > 0)
            .unwrap_or(0)
    }

    /// Whether activity has ceased: no movers, no fluidized node, every rest particle bulk.
    pub fn quiescent(&self, rules: &Rules) -> bool {
        let (_, movers, fluid) = activity(&self.world);
        movers == 0 && fluid == 0 && support_now(&self.world, rules, self.cfg.seed).1 == 0
    }

    /// Switch active-region updating (on by default; results are identical either way).
    pub fn set_active_region(&mut self, on: bool) {
        self.stepper.active_region = on;
        self.world.invalidate();
    }

    /// Drop one grain and run until activity ceases or the cap is hit.
    pub fn drop_grain(&mut self, rules: &Rules) -> Result<GrainRecord, GmlgError> {
        let g = self.grains;
        self.drop_grain_observed(rules, g, &mut crate::record::NoObserver)
    }

    /// [`Pile::drop_grain`], reporting to `obs`; `label` is the grain's number in the
    /// observer's eyes and in the returned record (the driver numbers measured grains from 0).
    pub fn drop_grain_observed(
        &mut self,
        rules: &Rules,
        label: u64,
        obs: &mut dyn crate::record::Observer,
    ) -> Result<GrainRecord, GmlgError> {
        let top = self.surface_row(DROP_COLUMN);
        let j = top + self.cfg.drop_height;
        if j + 3 >= self.world.height {
            return Err(GmlgError::Value(format!(
                "the pile reached the drop zone after {} grains (surface row {top} of {} in column {DROP_COLUMN}): these parameters build a tower, not a pile",
                self.grains, self.world.height
            )));
        }
        let (mass0, u0) = mass_potential(&self.world);
        let out0 = (self.world.outflow, self.world.outflow_potential);
        let level = self.world.level(DROP_COLUMN, j);
        obs.grain_start(label, true);
        self.world
            .set_state(DROP_COLUMN, j, NodeState::new(1 << 3, 0));
        obs.injected(&self.world, DROP_COLUMN, j);
        self.grains += 1;
        let mut lifetime = 0;
        // Leading updates of free flight: the grain is still a lone mover and the pile
        // (quiescent before the injection) is undisturbed.
        let mut flight = 0;
        let mut in_flight = true;
        let mut peak = 1;
        let mut capped = false;
        loop {
            obs.before_step(&self.world);
            let st = self.stepper.step(&mut self.world, rules, self.cfg.seed);
            obs.after_step(&self.world, &st);
            lifetime += 1;
            in_flight = in_flight && free_flight(&st);
            if in_flight {
                flight += 1;
            }
            peak = peak.max(st.movers);
            if st.movers == 0 && st.fluid == 0 && st.loose == 0 {
                break;
            }
            if lifetime >= self.cfg.max_updates_per_grain {
                capped = true;
                self.capped += 1;
                break;
            }
        }
        let (mass, u1) = mass_potential(&self.world);
        let outflow = self.world.outflow - out0.0;
        let u_out = self.world.outflow_potential - out0.1;
        debug_assert_eq!(mass + outflow, mass0 + 1);
        let rec = GrainRecord {
            grain: label,
            mass,
            lifetime,
            outflow,
            dissipated: (u0 + level) as i64 - u1 as i64 - u_out as i64,
            potential: u1,
            peak_movers: peak,
            capped,
            lifetime_contact: lifetime - flight,
        };
        obs.grain_end(&self.world, &rec);
        Ok(rec)
    }

    /// Surface profile: for each support column, the physical height of its highest rest
    /// particle (y = j + (i mod 2)/2, with the floor's top at 0.5).
    pub fn profile(&self) -> Vec<f64> {
        surface_profile(&self.world, 1, self.cfg.size)
    }
}

/// Highest rest particle per column in `first..=last`, as physical height above the floor.
pub fn surface_profile(w: &World, first: usize, last: usize) -> Vec<f64> {
    (first..=last)
        .map(|i| {
            let top = (1..w.height).rev().find(|&j| w.state(i, j).rest() > 0);
            match top {
                Some(j) => j as f64 + (i & 1) as f64 / 2.0,
                None => 0.0,
            }
        })
        .collect()
}

/// The (x, height) points of a profile's columns whose height is above `min_height` (column
/// `first_col + k` at x = its index times √3/2); `None` when fewer than three are, too few
/// for a line.
fn column_points(profile: &[f64], first_col: usize, min_height: f64) -> Option<Vec<(f64, f64)>> {
    let pts: Vec<(f64, f64)> = profile
        .iter()
        .enumerate()
        .filter(|(_, h)| **h > min_height)
        .map(|(k, h)| ((first_col + k) as f64 * 3f64.sqrt() / 2.0, *h))
        .collect();
    (pts.len() >= 3).then_some(pts)
}

/// Least-squares slope angle (degrees, positive when the surface falls away from the wall on
/// the left) of a profile over columns whose height is above `min_height`.
pub fn slope_angle(profile: &[f64], first_col: usize, min_height: f64) -> Option<f64> {
    let pts = column_points(profile, first_col, min_height)?;
    let n = pts.len() as f64;
    let mx = pts.iter().map(|p| p.0).sum::<f64>() / n;
    let my = pts.iter().map(|p| p.1).sum::<f64>() / n;
    let sxy: f64 = pts.iter().map(|p| (p.0 - mx) * (p.1 - my)).sum();
    let sxx: f64 = pts.iter().map(|p| (p.0 - mx).powi(2)).sum();
    if sxx == 0.0 {
        return None;
    }
    Some((-sxy / sxx).atan().to_degrees())
}

/// The summit of a profile: its highest column (the first, if several are as high).
fn summit(profile: &[f64]) -> Option<usize> {
    profile
        .iter()
        .enumerate()
        .fold(None::<(usize, f64)>, |m, (k, &h)| match m {
            Some((_, mh)) if mh >= h => m,
            _ => Some((k, h)),
        })
        .map(|m| m.0)
}

/// [`slope_angle`] of the flank that falls away from the summit: the profile from its highest
/// column (the first, if several are as high) on. A silo poured next to a wall can make a heap
/// whose summit stands a few columns from the wall, with a short slope rising toward it (the
/// impact digs a crater at the pour point); a line through the whole profile mixes the two
/// flanks and reads the angle low.
pub fn flank_angle(profile: &[f64], first_col: usize, min_height: f64) -> Option<f64> {
    let top = summit(profile)?;
    slope_angle(&profile[top..], first_col + top, min_height)
}

/// [`flank_angle`] with a robust line: the Theil–Sen slope (the median of the slopes between
/// every pair of flank columns above `min_height`) instead of least squares. A silo measured
/// while it is poured has a filling front (a fresh layer spreading up from the far wall, a
/// step in the surface) and grains resting on the flowing layer; least squares reads an exact
/// 30° lattice surface with such a front as 29.4° (docs/CALIBRATION.md round 11), the median
/// reads 30.0°.
pub fn flank_angle_robust(profile: &[f64], min_height: f64) -> Option<f64> {
    let top = summit(profile)?;
    // (Pairwise slopes do not depend on where the columns start.)
    let pts = column_points(&profile[top..], 0, min_height)?;
    let mut slopes = Vec::with_capacity(pts.len() * (pts.len() - 1) / 2);
    for (a, p) in pts.iter().enumerate() {
        for q in &pts[a + 1..] {
            slopes.push(-(q.1 - p.1) / (q.0 - p.0));
        }
    }
    slopes.sort_by(|a, b| a.total_cmp(b));
    let n = slopes.len();
    let median = if n % 2 == 1 {
        slopes[n / 2]
    } else {
        (slopes[n / 2 - 1] + slopes[n / 2]) / 2.0
    };
    Some(median.atan().to_degrees())
}

/// A checkpoint of a pile run: enough to continue exactly (random streams are derived from
/// seed and update counter, so the state and counters are all there is).
#[derive(Clone, Debug, serde::Serialize, serde::Deserialize)]
pub struct Checkpoint {
    pub magic: String,
    pub version: String,
    pub rules_hash: String,
    pub cfg: PileConfig,
    pub params: crate::Params,
    pub grains: u64,
    pub capped: u64,
    pub update: u64,
    pub outflow: u64,
    pub outflow_potential: u64,
    /// Grains of the warm-up still to run (None once measuring), and warm-up state.
    pub driver: serde_json::Value,
    /// Bytes of grains.csv covered by this checkpoint.
    pub csv_bytes: u64,
    pub node_hex: String,
    pub hb_hex: String,
    /// The support values of a rule set with support `memory` (they are part of the state
    /// then: a node keeps its drawn outcome); absent otherwise.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub support_hex: Option<String>,
    /// With `memory contacts`: each node's random number (8 bytes little-endian per node).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub support_draws_hex: Option<String>,
}

fn hex(b: &[u8]) -> String {
    let mut s = String::with_capacity(b.len() * 2);
    for x in b {
        s.push_str(&format!("{x:02x}"));
    }
    s
}

fn unhex(s: &str) -> Option<Vec<u8>> {
    if !s.len().is_multiple_of(2) {
        return None;
    }
    (0..s.len())
        .step_by(2)
        .map(|i| u8::from_str_radix(s.get(i..i + 2)?, 16).ok())
        .collect()
}

impl Pile {
    pub fn checkpoint(
        &self,
        rules: &Rules,
        driver: serde_json::Value,
        csv_bytes: u64,
    ) -> Checkpoint {
        let remembered = (rules.support_memory() != crate::ruleset::tables::MEMORY_OFF)
            .then(|| crate::engine::step::remembered_support(&self.world))
            .flatten();
        Checkpoint {
            magic: "gmlg-pile-checkpoint".into(),
            version: crate::VERSION.into(),
            rules_hash: format!("{:016x}", rules.set.rules_hash()),
            cfg: self.cfg.clone(),
            params: rules.params,
            grains: self.grains,
            capped: self.capped,
            update: self.world.update,
            outflow: self.world.outflow,
            outflow_potential: self.world.outflow_potential,
            driver,
            csv_bytes,
            node_hex: hex(&self.world.node),
            hb_hex: hex(&self.world.hb),
            support_hex: remembered.map(|(b, _)| hex(b)),
            support_draws_hex: remembered.and_then(|(_, d)| {
                d.map(|d| hex(&d.iter().flat_map(|x| x.to_le_bytes()).collect::<Vec<u8>>()))
            }),
        }
    }

    pub fn restore(c: &Checkpoint) -> Result<Pile, GmlgError> {
        if c.magic != "gmlg-pile-checkpoint" {
            return Err(GmlgError::Value("not a gmlg pile checkpoint".into()));
        }
        let mut p = Pile::new(c.cfg.clone())?;
        let node = unhex(&c.node_hex)
            .ok_or_else(|| GmlgError::Value("checkpoint state is corrupt".into()))?;
        let hb = unhex(&c.hb_hex)
            .ok_or_else(|| GmlgError::Value("checkpoint state is corrupt".into()))?;
        if node.len() != p.world.node.len() || hb.len() != p.world.hb.len() {
            return Err(GmlgError::Value(
                "checkpoint state has the wrong size".into(),
            ));
        }
        p.world.node = node;
        p.world.hb = hb;
        p.world.update = c.update;
        p.world.invalidate();
        p.world.outflow = c.outflow;
        p.world.outflow_potential = c.outflow_potential;
        if let Some(sh) = &c.support_hex {
            let bulk = unhex(sh)
                .ok_or_else(|| GmlgError::Value("checkpoint support values are corrupt".into()))?;
            let draws = match &c.support_draws_hex {
                None => None,
                Some(h) => Some(
                    unhex(h)
                        .filter(|b| b.len().is_multiple_of(8))
                        .ok_or_else(|| {
                            GmlgError::Value("checkpoint support draws are corrupt".into())
                        })?
                        .chunks(8)
                        .map(|c| u64::from_le_bytes(c.try_into().expect("8 bytes")))
                        .collect(),
                ),
            };
            crate::engine::step::restore_support(&mut p.world, bulk, draws)?;
        }
        p.grains = c.grains;
        p.capped = c.capped;
        Ok(p)
    }
}
