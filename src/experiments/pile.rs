//! The half-pile box and its quasi-static driving, grain by grain (MODEL.md §7.1, §8).
//!
//! Geometry: column 0 is the closed wall, columns 1..=L the support (floor row 0 solid), column
//! L+1 the sink past the open rim. Grains are dropped as S movers in column 2, `drop_height`
//! rows above the local surface; the next one only when activity has ceased.

use super::surface::surface_profile;
use crate::engine::rules::Rules;
use crate::engine::step::support_now;
use crate::engine::{StepStats, Stepper, World};
use crate::error::{GmlgError, Setting};
use crate::io::grains::GrainRecord;
use crate::record::observer::{NoObserver, Observer};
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

/// Bytes per node a pile run needs at most while it writes a checkpoint
/// (`experiments::checkpoint`): the lattice as hex text — node and half-bond bytes 4
/// characters, support values 2, `memory contacts`' random numbers 16 — held three times (the
/// checkpoint's strings, the serialized body, the sealed text). Counted in the memory check
/// before any work, so that a run that fits cannot fail at its first checkpoint.
pub const CHECKPOINT_BYTES_PER_NODE: u64 = 3 * (4 + 2 + 16);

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
            return Err(GmlgError::setting(
                Setting::Size,
                self.size,
                "the half-pile needs at least 4 support columns",
            ));
        }
        let (w, h) = (self.width(), self.height());
        crate::engine::world::check_box_memory(
            Setting::Size,
            self.size,
            (w, h),
            crate::record::render::image_bytes(w, h, crate::record::render::picture_scale(w, h))
                + (w * h) as u64 * CHECKPOINT_BYTES_PER_NODE,
        )?;
        if self.max_updates_per_grain == 0 {
            return Err(GmlgError::setting(
                Setting::MaxUpdatesPerGrain,
                0,
                "must be at least 1",
            ));
        }
        if self.drop_height == 0 {
            return Err(GmlgError::setting(
                Setting::DropHeight,
                0,
                "must be at least 1 row",
            ));
        }
        Ok(())
    }
}

/// Whether an update left the injected grain in free flight: one mover, no fluidized or loose
/// node, no outflow (the pile is quiescent when a grain is injected, so anything else means the
/// grain has touched it: stopped, been stopped by friction, set a particle off or fluidized a
/// node).
pub fn free_flight(st: &StepStats) -> bool {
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
        let (_, movers, fluid) = self.world.activity();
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
        self.drop_grain_observed(rules, g, &mut NoObserver)
    }

    /// [`Pile::drop_grain`], reporting to `obs`; `label` is the grain's number in the
    /// observer's eyes and in the returned record (the driver numbers measured grains from 0).
    pub fn drop_grain_observed(
        &mut self,
        rules: &Rules,
        label: u64,
        obs: &mut dyn Observer,
    ) -> Result<GrainRecord, GmlgError> {
        let top = self.surface_row(DROP_COLUMN);
        let j = top + self.cfg.drop_height;
        if j + 3 >= self.world.height {
            return Err(GmlgError::run(format!(
                "the pile reached the drop zone after {} grains (surface row {top} of {} in column {DROP_COLUMN}): these parameters build a tower, not a pile",
                self.grains, self.world.height
            )));
        }
        let (mass0, u0) = self.world.mass_potential();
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
        // The last update after which a particle was still moving (0: none).
        let mut last_moving = 0;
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
            if st.movers > 0 {
                last_moving = lifetime;
            }
            if st.movers == 0 && st.fluid == 0 && st.loose == 0 {
                break;
            }
            if lifetime >= self.cfg.max_updates_per_grain {
                capped = true;
                self.capped += 1;
                break;
            }
        }
        let (mass, u1) = self.world.mass_potential();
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
            lifetime_motion: (last_moving + 1).min(lifetime),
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
