//! The recording's messages: the lattice state (`Snapshot`), the per-node classes of a frame,
//! frames, metrics, events, the selection of what is kept and the metadata record (`Meta`),
//! with the schema version; their layout on disk is `docs/RECORDING.md`.

use crate::engine::rules::{Params, Rules};
use crate::engine::step::StepStats;
use crate::engine::world::{SINK, SOLID, World};
use crate::error::{GmlgError, Setting};

/// Version of our message schema (state, metrics, events, metadata). A reader accepts every
/// version up to its own.
pub const SCHEMA_VERSION: u32 = 1;

/// Magic string of the metadata record.
pub const MAGIC: &str = "gmlg-recording";

/// A copy of the lattice state: enough to continue a run exactly.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Snapshot {
    pub width: usize,
    pub height: usize,
    pub periodic: bool,
    pub update: u64,
    pub outflow: u64,
    pub outflow_potential: u64,
    pub node: Vec<u8>,
    pub hb: Vec<u8>,
}

impl Snapshot {
    pub fn of(w: &World) -> Snapshot {
        Snapshot {
            width: w.width,
            height: w.height,
            periodic: w.periodic,
            update: w.update,
            outflow: w.outflow,
            outflow_potential: w.outflow_potential,
            node: w.node.clone(),
            hb: w.hb.clone(),
        }
    }
    /// The same hash as [`World::state_hash`] of the world this is a copy of.
    pub fn hash(&self) -> u64 {
        crate::engine::world::state_hash(
            self.width,
            self.height,
            &self.node,
            &self.hb,
            self.outflow,
        )
    }
    /// A world in this state (validated).
    pub fn to_world(&self) -> Result<World, GmlgError> {
        let mut w = World::from_state(
            self.width,
            self.height,
            self.periodic,
            self.node.clone(),
            self.hb.clone(),
        )?;
        w.update = self.update;
        w.outflow = self.outflow;
        w.outflow_potential = self.outflow_potential;
        Ok(w)
    }
}

/// Content classes of a node, for colouring (the Rerun annotation context).
pub mod class {
    pub const EMPTY: u8 = 0;
    /// Rest particles that are not bulk (loose or perched).
    pub const REST: u8 = 1;
    /// Holds movers.
    pub const MOVING: u8 = 2;
    /// Rest particles with bulk support.
    pub const BULK: u8 = 3;
    /// Fluidized during the last update.
    pub const FLUIDIZED: u8 = 4;
    pub const SOLID: u8 = 5;
    pub const SINK: u8 = 6;
    /// (class, label, RGB) for the annotation context and legends.
    pub const ALL: [(u8, &str, [u8; 3]); 6] = [
        (REST, "rest (not bulk)", [230, 160, 40]),
        (MOVING, "moving", [220, 40, 40]),
        (BULK, "bulk", [110, 70, 20]),
        (FLUIDIZED, "fluidized", [40, 120, 230]),
        (SOLID, "wall", [120, 120, 120]),
        (SINK, "sink (rim)", [170, 210, 255]),
    ];
}

/// Classify every node (see [`class`]); `bulk` are support values from the support sweep
/// (empty: no rest particle counts as bulk).
pub fn classify(node: &[u8], hb: &[u8], bulk: &[u8]) -> Vec<u8> {
    use crate::ruleset::lattice::{CENTRE, FLUID, MOVERS};
    (0..node.len())
        .map(|k| {
            let (n, h) = (node[k], hb[k]);
            if h & SOLID != 0 {
                class::SOLID
            } else if h & SINK != 0 {
                class::SINK
            } else if n & FLUID != 0 {
                class::FLUIDIZED
            } else if n & MOVERS != 0 {
                class::MOVING
            } else if n & CENTRE != 0 || h & 0x3f != 0 {
                if bulk.get(k).copied() == Some(1) {
                    class::BULK
                } else {
                    class::REST
                }
            } else {
                class::EMPTY
            }
        })
        .collect()
}

/// One recorded lattice frame.
#[derive(Clone, Debug)]
pub struct Frame {
    pub snap: Snapshot,
    pub grain: Option<u64>,
    /// The first frame of a recorded stretch (replay starts here).
    pub key: bool,
    /// Node classes, when a sink asked for them.
    pub classes: Option<Vec<u8>>,
}

impl Frame {
    /// The frame of `w`; with `support = Some((rules, seed))` it carries node classes (one
    /// support sweep).
    pub fn capture(
        w: &World,
        grain: Option<u64>,
        key: bool,
        support: Option<(&Rules, u64)>,
    ) -> Frame {
        let classes = support.map(|(rules, seed)| {
            let (bulk, _) = crate::engine::step::support_now(w, rules, seed);
            classify(&w.node, &w.hb, &bulk)
        });
        Frame {
            snap: Snapshot::of(w),
            grain,
            key,
            classes,
        }
    }
}

/// Per-update measurements (the metrics channel).
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Metrics {
    pub update: u64,
    pub grain: Option<u64>,
    /// Particles on the lattice.
    pub mass: u64,
    /// Moving particles; each has unit speed, so this is also the kinetic energy in units of
    /// m·c²/2.
    pub movers: u64,
    pub kinetic: u64,
    /// Potential energy in units of m·g·(half a row): Σ particles × level 2j + (i mod 2).
    pub potential: u64,
    pub fluidized: u64,
    /// Nodes with rest particles that are not bulk.
    pub loose: u64,
    /// Particles that left through sinks in this update, and since the start of the run.
    pub outflow_step: u64,
    pub outflow: u64,
    /// [`World::state_hash`] after the update, hexadecimal.
    pub hash: String,
}

impl Metrics {
    pub fn of(w: &World, st: &StepStats, grain: Option<u64>) -> Metrics {
        // One branch-free pass per column (this runs after every recorded update).
        let (mut mass, mut kinetic, mut potential) = (0u64, 0u64, 0u64);
        for i in 0..w.width {
            let col = i * w.height..(i + 1) * w.height;
            let (mut m_col, mut lm_col) = (0u64, 0u64);
            for (j, (&n, &h)) in w.node[col.clone()].iter().zip(&w.hb[col]).enumerate() {
                let m = ((n & 0x7f).count_ones() + (h & 0x3f).count_ones()) as u64;
                kinetic += (n & 0x3f).count_ones() as u64;
                m_col += m;
                lm_col += m * j as u64;
            }
            mass += m_col;
            potential += 2 * lm_col + (i as u64 & 1) * m_col;
        }
        Metrics {
            update: w.update,
            grain,
            mass,
            movers: st.movers,
            kinetic,
            potential,
            fluidized: st.fluid,
            loose: st.loose,
            outflow_step: st.outflow,
            outflow: w.outflow,
            hash: format!("{:016x}", w.state_hash()),
        }
    }
}

/// Things that happen (the events channel).
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum Event {
    /// A grain was put on node (i, j) (before update `update`): its node and half-bond bytes.
    GrainInjected {
        update: u64,
        grain: Option<u64>,
        i: usize,
        j: usize,
        node: u8,
        hb: u8,
    },
    /// The avalanche of a grain ended (a row of `grains.csv`).
    AvalancheEnded {
        update: u64,
        grain: u64,
        lifetime: u64,
        outflow: u64,
        dissipated: i64,
        mass: u64,
        capped: bool,
    },
}

impl Event {
    pub fn update(&self) -> u64 {
        match self {
            Event::GrainInjected { update, .. } | Event::AvalancheEnded { update, .. } => *update,
        }
    }
    pub fn grain(&self) -> Option<u64> {
        match self {
            Event::GrainInjected { grain, .. } => *grain,
            Event::AvalancheEnded { grain, .. } => Some(*grain),
        }
    }
    /// One line for a text log.
    pub fn text(&self) -> String {
        match self {
            Event::GrainInjected { grain, i, j, .. } => match grain {
                Some(g) => format!("grain {g} injected at node ({i}, {j})"),
                None => format!("particles injected at node ({i}, {j})"),
            },
            Event::AvalancheEnded {
                grain,
                lifetime,
                outflow,
                dissipated,
                capped,
                ..
            } => format!(
                "grain {grain}: avalanche ended, T = {lifetime}, M = {outflow}, dissipated {dissipated}{}",
                if *capped { " (capped)" } else { "" }
            ),
        }
    }
}

/// Which grains and updates to keep.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Selection {
    /// Grains A..B (A included, B excluded), in the numbering of `grains.csv`.
    pub grains: Option<(u64, u64)>,
    /// Keep only avalanches at least this long (held back from their start; a kept one is
    /// re-simulated into the recording).
    pub min_lifetime: Option<u64>,
    /// A state frame every this many updates (plus the first of each recorded stretch).
    pub every: u64,
}

impl Default for Selection {
    fn default() -> Self {
        Selection {
            grains: None,
            min_lifetime: None,
            every: 1,
        }
    }
}

impl Selection {
    /// Parse `A..B`, `A..` or `N` (one grain).
    pub fn parse_grains(s: &str) -> Result<(u64, u64), GmlgError> {
        let bad = || {
            GmlgError::setting(
                Setting::RecordGrains,
                s,
                "expected A..B (grains A to B-1 of grains.csv), A.. or N",
            )
        };
        let num = |t: &str| t.trim().parse::<u64>().map_err(|_| bad());
        let (a, b) = match s.split_once("..") {
            Some((a, b)) if b.trim().is_empty() => (num(a)?, u64::MAX),
            Some((a, b)) => (num(a)?, num(b)?),
            None => {
                let n = num(s)?;
                (n, n + 1)
            }
        };
        if b <= a {
            return Err(GmlgError::setting(
                Setting::RecordGrains,
                s,
                "the range is empty (B must exceed A)",
            ));
        }
        Ok((a, b))
    }
    pub fn wants_grain(&self, g: u64) -> bool {
        self.grains.is_none_or(|(a, b)| (a..b).contains(&g))
    }
}

/// Everything a recording says about the run that made it (the metadata record).
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Meta {
    pub magic: String,
    pub schema_version: u32,
    pub gmlg_version: String,
    /// The random-number scheme the run drew with (`engine::rng::RANDOM_SCHEME`); files that
    /// name none are of scheme 1.
    #[serde(default = "crate::engine::rng::scheme_one")]
    pub random_scheme: u32,
    pub generator: String,
    /// `gas`, `pile` or `silo`.
    pub experiment: String,
    pub rules_hash: String,
    pub rules_dir: Option<String>,
    pub params: Params,
    pub seed: u64,
    pub width: usize,
    pub height: usize,
    pub periodic: bool,
    /// Whether the run used active-region updating (results are identical either way).
    pub active_region: bool,
    pub selection: Selection,
    /// The experiment's configuration (PileConfig, SiloConfig, gas options).
    pub config: serde_json::Value,
    /// The command line.
    pub command: Vec<String>,
}

/// The experiments a recording can be of.
pub const EXPERIMENTS: [&str; 3] = ["gas", "pile", "silo"];

impl Meta {
    /// What is wrong with metadata read from a file, if anything: the experiment, the
    /// parameters, the lattice and the frame interval, checked as a run checks them.
    pub fn validate(&self) -> Result<(), String> {
        if !EXPERIMENTS.contains(&self.experiment.as_str()) {
            return Err(format!(
                "experiment {:?} is not one of {}",
                self.experiment,
                EXPERIMENTS.join(", ")
            ));
        }
        self.params.validate().map_err(|e| e.to_string())?;
        World::check_dims(self.width, self.height, self.periodic).map_err(|e| e.to_string())?;
        if self.selection.every == 0 {
            return Err("a state frame every 0 updates".into());
        }
        if let Some((a, b)) = self.selection.grains
            && a >= b
        {
            return Err(format!("the grain range {a}..{b} is empty"));
        }
        if self.rules_hash.len() != 16 || !self.rules_hash.bytes().all(|c| c.is_ascii_hexdigit()) {
            return Err(format!(
                "rules hash {:?} is not 16 hex digits",
                self.rules_hash
            ));
        }
        Ok(())
    }

    pub fn new(
        experiment: &str,
        rules: &Rules,
        rules_dir: Option<&std::path::Path>,
        seed: u64,
        (w, active_region): (&World, bool),
        selection: Selection,
        config: serde_json::Value,
    ) -> Meta {
        Meta {
            magic: MAGIC.into(),
            schema_version: SCHEMA_VERSION,
            gmlg_version: crate::VERSION.into(),
            random_scheme: crate::engine::rng::RANDOM_SCHEME,
            generator: crate::engine::builtin::generator().into(),
            experiment: experiment.into(),
            rules_hash: format!("{:016x}", rules.set.rules_hash()),
            rules_dir: rules_dir.map(|p| p.display().to_string()),
            params: rules.params,
            seed,
            width: w.width,
            height: w.height,
            periodic: w.periodic,
            active_region,
            selection,
            config,
            command: std::env::args().collect(),
        }
    }
}
