//! Steady filling of a closed silo (the method of the paper's Fig. 4): grains poured at one
//! point next to the left wall at a steady rate; the surface slope is fitted over time.

use super::surface::{flank_angle_robust, surface_profile};
use crate::engine::rules::Rules;
use crate::engine::world::check_box_memory;
use crate::engine::{Stepper, World};
use crate::error::{GmlgError, Setting};
use crate::io::silo::{AngleFile, Angles, SlopeSample, slope_text};
use crate::record::observer::{NoObserver, Observer};
use crate::record::render::{image_bytes, picture_scale};
use crate::ruleset::lattice::NodeState;

/// The files of a silo run directory.
pub const SLOPE: &str = "slope.csv";
pub const ANGLE: &str = "angle.json";
pub const PICTURE: &str = "silo.png";
/// Every file a silo run writes (removed from a directory that is overwritten).
pub const OUTPUTS: [&str; 3] = [SLOPE, ANGLE, PICTURE];

#[derive(Clone, Debug, serde::Serialize, serde::Deserialize)]
pub struct SiloConfig {
    /// Interior columns between the two walls.
    pub width: usize,
    pub grains: u64,
    pub seed: u64,
    /// Updates between two poured grains.
    pub interval: u64,
    /// Grains between two slope measurements.
    pub sample_every: u64,
    /// Rows above the local surface at which grains are poured.
    pub drop_height: usize,
    /// Update the whole lattice every time (no active-region updating; same results).
    #[serde(default)]
    pub full_updates: bool,
    /// Rows added above the default box (room for a 60° heap against the wall), so that the
    /// surface can span the silo wall to wall and rise: steady filling.
    #[serde(default)]
    pub extra_rows: usize,
}

impl SiloConfig {
    pub fn new(width: usize, grains: u64, seed: u64) -> SiloConfig {
        SiloConfig {
            width,
            grains,
            seed,
            interval: 10,
            sample_every: 10,
            drop_height: 4,
            full_updates: false,
            extra_rows: 0,
        }
    }
    pub fn height(&self) -> usize {
        (3 * self.width).div_ceil(2) + self.drop_height + 10 + self.extra_rows
    }
    pub fn validate(&self) -> Result<(), GmlgError> {
        if self.width < 8 {
            return Err(GmlgError::setting(
                Setting::Width,
                self.width,
                "the silo needs at least 8 columns",
            ));
        }
        // The box without its extra rows first, so that a box too tall for memory blames the
        // setting that made it so.
        let bare = SiloConfig {
            extra_rows: 0,
            ..self.clone()
        };
        let picture = |w, h| image_bytes(w, h, picture_scale(w, h));
        let (w, h) = (self.width + 2, bare.height());
        check_box_memory(Setting::Width, self.width, (w, h), picture(w, h))?;
        let h = self.height();
        check_box_memory(Setting::ExtraRows, self.extra_rows, (w, h), picture(w, h))?;
        if self.interval == 0 {
            return Err(GmlgError::setting(
                Setting::Interval,
                0,
                "must be at least 1",
            ));
        }
        if self.sample_every == 0 {
            return Err(GmlgError::setting(
                Setting::SampleEvery,
                0,
                "must be at least 1",
            ));
        }
        Ok(())
    }
}

pub const ANGLE_METHOD: &str = "slope: Theil–Sen line (the median of the slopes between every pair of columns) through the highest rest particle of each column more than 1 row above the floor, excluding the two columns next to each wall, over the flank from the highest column (the summit) to the far wall, in degrees; the first 30% of the samples are discarded as filling transient; angle of repose = mean slope; angle of marginal stability = mean of the pre-avalanche slopes (samples that are the maximum of their ±3-sample neighbourhood); uncertainties = standard error from 10 blocks (repose) and the standard error of the pre-avalanche slopes (marginal); drift = mean slope of the last third of the used samples minus that of the first third (positive while the surface still steepens: not yet steady filling)";

/// Derive the two angles from a slope series.
pub fn angles(samples: &[SlopeSample]) -> Option<Angles> {
    let skip = samples.len() * 3 / 10;
    let a: Vec<f64> = samples[skip..].iter().map(|s| s.angle).collect();
    if a.len() < 10 {
        return None;
    }
    let mean = a.iter().sum::<f64>() / a.len() as f64;
    let blocks = 10;
    let bl = a.len() / blocks;
    let bm: Vec<f64> = (0..blocks)
        .map(|b| a[b * bl..(b + 1) * bl].iter().sum::<f64>() / bl as f64)
        .collect();
    let bmean = bm.iter().sum::<f64>() / blocks as f64;
    let se = (bm.iter().map(|x| (x - bmean).powi(2)).sum::<f64>() / (blocks * (blocks - 1)) as f64)
        .sqrt();
    let peaks: Vec<f64> = (0..a.len())
        .filter(|&i| {
            let lo = i.saturating_sub(3);
            let hi = (i + 3).min(a.len() - 1);
            (lo..=hi).all(|k| a[k] <= a[i]) && (lo..=hi).any(|k| a[k] < a[i])
        })
        .map(|i| a[i])
        .collect();
    let (pm, pse) = if peaks.len() >= 2 {
        let m = peaks.iter().sum::<f64>() / peaks.len() as f64;
        let v = peaks.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (peaks.len() - 1) as f64;
        (m, (v / peaks.len() as f64).sqrt())
    } else {
        (mean, se)
    };
    let third = a.len() / 3;
    let part = |x: &[f64]| x.iter().sum::<f64>() / x.len() as f64;
    Some(Angles {
        drift: part(&a[a.len() - third..]) - part(&a[..third]),
        angle_of_repose: mean,
        repose_uncertainty: se,
        angle_of_marginal_stability: pm,
        marginal_uncertainty: pse,
        samples_used: a.len(),
        method: ANGLE_METHOD.into(),
    })
}

/// The silo: a closed box, walls in columns 0 and width+1, floor row 0.
pub fn silo_world(cfg: &SiloConfig) -> Result<World, GmlgError> {
    cfg.validate()?;
    let (wd, ht) = (cfg.width + 2, cfg.height());
    let mut w = World::new(wd, ht, false)?;
    for j in 0..ht {
        w.set_solid(0, j);
        w.set_solid(wd - 1, j);
    }
    for i in 0..wd {
        w.set_solid(i, 0);
    }
    Ok(w)
}

/// Fill the silo and measure the slope; `progress(grains)` is called after each grain.
pub fn run_silo(
    cfg: &SiloConfig,
    rules: &Rules,
    progress: &dyn Fn(u64),
) -> Result<(World, Vec<SlopeSample>), GmlgError> {
    let stop = std::sync::atomic::AtomicBool::new(false);
    run_silo_observed(cfg, rules, progress, &stop, &mut NoObserver)
}

/// [`run_silo`], reporting to `obs` and stopping early (after a whole grain's interval) when
/// `stop` is set.
pub fn run_silo_observed(
    cfg: &SiloConfig,
    rules: &Rules,
    progress: &dyn Fn(u64),
    stop: &std::sync::atomic::AtomicBool,
    obs: &mut dyn Observer,
) -> Result<(World, Vec<SlopeSample>), GmlgError> {
    let mut w = silo_world(cfg)?;
    let mut stepper = Stepper::with_active_region(!cfg.full_updates);
    let col = 2;
    let mut samples = Vec::new();
    for g in 0..cfg.grains {
        let top = (1..w.height)
            .rev()
            .find(|&j| w.state(col, j).mass() > 0)
            .unwrap_or(0);
        let j = top + cfg.drop_height;
        if j + 3 >= w.height {
            break; // the silo is full
        }
        if stop.load(std::sync::atomic::Ordering::Relaxed) {
            break;
        }
        obs.grain_start(g, false);
        if w.state(col, j).mass() == 0 {
            w.set_state(col, j, NodeState::new(1 << 3, 0));
            obs.injected(&w, col, j);
        }
        for _ in 0..cfg.interval {
            obs.before_step(&w);
            let st = stepper.step(&mut w, rules, cfg.seed);
            obs.after_step(&w, &st);
        }
        if (g + 1) % cfg.sample_every == 0 {
            let prof = surface_profile(&w, 3, cfg.width - 2);
            if let Some(a) = flank_angle_robust(&prof, 1.0) {
                samples.push(SlopeSample {
                    grain: g + 1,
                    update: w.update,
                    angle: a,
                });
            }
        }
        progress(g + 1);
    }
    Ok((w, samples))
}

/// Write a silo run's outputs into `dir`: `slope.csv`, `angle.json` (parameters, rules hash,
/// wall time and the angles) and `silo.png`. Returns the angles (None: too few samples).
pub fn write_outputs(
    dir: &std::path::Path,
    cfg: &SiloConfig,
    rules: &Rules,
    world: &World,
    samples: &[SlopeSample],
    wall_seconds: f64,
) -> Result<Option<Angles>, GmlgError> {
    crate::io::write_atomic(&dir.join(SLOPE), slope_text(samples).as_bytes())?;
    let ang = angles(samples);
    AngleFile {
        gmlg_version: crate::VERSION.into(),
        rules_hash: format!("{:016x}", rules.set.rules_hash()),
        width: cfg.width,
        height: cfg.height(),
        grains: cfg.grains,
        interval: cfg.interval,
        seed: cfg.seed,
        params: rules.params,
        samples: samples.len(),
        wall_seconds,
        angles: ang.clone(),
    }
    .write(&dir.join(ANGLE))?;
    let img = crate::record::render::render(
        world,
        crate::record::render::picture_scale(world.width, world.height),
    );
    crate::record::render::write_png(&img, &dir.join(PICTURE))?;
    Ok(ang)
}
