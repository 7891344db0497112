//! The lattice: offset columns with vertical bonds (MODEL.md §1), a node byte and a
//! half-bond byte per node, solid and sink geometry, and the conserved quantities.

use crate::engine::geometry::Geo;
use crate::engine::rng::splitmix;
use crate::error::{GmlgError, Setting};
use crate::ruleset::lattice::*;

/// Half-bond byte bit: the node is solid geometry (wall, floor).
pub const SOLID: u8 = 1 << 6;
/// Half-bond byte bit: the node is a sink (whatever enters is removed and counted).
pub const SINK: u8 = 1 << 7;
pub const GEOM: u8 = SOLID | SINK;

/// Largest lattice accepted (nodes), so a typo cannot ask for all memory.
pub const MAX_NODES: usize = 1 << 30;

/// Bytes of memory per node a run needs at most: state, double buffer, bulk values,
/// active-region copy, and at heights whose planes alias in the cache the support sweep's
/// padded copy of the node, half-bond and bulk planes.
pub const BYTES_PER_NODE: f64 = 10.0;

/// Refuse an experiment box too large for memory before any work, saying how much it would
/// need: `setting` = `value` asks for a `width` × `height` box, whose run also holds
/// `extra_bytes` besides the lattice (its picture; a pile's checkpoint while it is written).
pub fn check_box_memory(
    setting: Setting,
    value: impl std::fmt::Display,
    (width, height): (usize, usize),
    extra_bytes: u64,
) -> Result<(), GmlgError> {
    let nodes = width as f64 * height as f64;
    if nodes > 2e8 {
        return Err(GmlgError::setting(
            setting,
            value,
            format!(
                "the box would hold {nodes:.2e} nodes and need about {:.1} GiB",
                nodes * BYTES_PER_NODE / (1u64 << 30) as f64
            ),
        ));
    }
    crate::memory::fits((nodes * BYTES_PER_NODE) as u64 + extra_bytes).map_err(|why| {
        GmlgError::setting(setting, value, format!("the {width}×{height} box {why}"))
    })
}

/// The hash of [`World::state_hash`] from the parts of a state.
pub fn state_hash(width: usize, height: usize, node: &[u8], hb: &[u8], outflow: u64) -> u64 {
    let mut h =
        crate::ruleset::tables::fnv1a(&[width.to_le_bytes(), height.to_le_bytes()].concat());
    for (a, b) in node.chunks(4096).zip(hb.chunks(4096)) {
        h = splitmix(h ^ crate::ruleset::tables::fnv1a(a));
        h = splitmix(h ^ crate::ruleset::tables::fnv1a(b));
    }
    splitmix(h ^ outflow)
}

/// The lattice state: geometry, particles, counters and the support values. Node (i, j) is
/// stored at `i * height + j` (column-major), so a column's vertical bonds are contiguous and
/// its parity is constant. How it is updated (scratch, caches, options, profile) is the
/// [`Stepper`](crate::Stepper)'s.
#[derive(Clone, Debug)]
pub struct World {
    pub width: usize,
    pub height: usize,
    /// Periodic in both directions (no walls); otherwise off-lattice counts as solid.
    pub periodic: bool,
    /// Node byte: movers (bits 0..5), centre rest (bit 6), fluidized flag (bit 7).
    pub node: Vec<u8>,
    /// Half-bond rests (bits 0..5) and geometry (SOLID, SINK).
    pub hb: Vec<u8>,
    /// Updates done.
    pub update: u64,
    /// Particles removed by sinks so far, and the potential energy they carried.
    pub outflow: u64,
    pub outflow_potential: u64,
    pub(crate) sinks: Vec<usize>,
    /// Which nodes are bulk: what the node and bond rules of the next update read.
    pub(crate) support: Support,
}

/// The support values of a world (MODEL.md §3.1) and what keeps them current: a function of
/// the state (and, for a rule set with `memory`, of its history, which `memory` holds).
#[derive(Clone, Debug)]
pub(crate) struct Support {
    /// Per node: `B_NONE`, a bulk kind (1 bulk, 2 perched) or `B_LOOSE` (see the step's
    /// support module).
    pub(crate) bulk: Vec<u8>,
    pub(crate) memory: SupportMemory,
    /// The update the values were computed for.
    pub(crate) computed_for: Option<u64>,
    /// Nodes that hold rest particles but are not bulk.
    pub(crate) loose: u64,
    /// Nodes changed since the values were computed (edits, and the last update's changes
    /// in the active region), unless `all_dirty`.
    pub(crate) dirty: Vec<usize>,
    pub(crate) all_dirty: bool,
    /// Nodes the last incremental computation made loose (their blocks wake up).
    pub(crate) newly_loose: Vec<usize>,
}

impl Default for Support {
    fn default() -> Self {
        Support {
            bulk: Vec::new(),
            memory: SupportMemory::default(),
            computed_for: None,
            loose: 0,
            dirty: Vec::new(),
            all_dirty: true,
            newly_loose: Vec::new(),
        }
    }
}

impl Support {
    /// The values are those of update `update` and nothing changed since.
    pub(crate) fn is_current(&self, update: u64) -> bool {
        self.computed_for == Some(update) && !self.all_dirty && self.dirty.is_empty()
    }
}

/// `SupportMemory::last` of a node that held no rest particle at its last evaluation.
pub(crate) const NO_INPUT: u16 = u16::MAX;

/// What a support rule set with `memory` keeps between updates (allocated only then): per
/// node the support input of its last evaluation, whose outcome is the node's bulk value;
/// and the fluidized nodes with a random outcome (mode `memory`: redrawn in every update,
/// so the incremental sweep visits them even when nothing changed).
/// In mode `memory contacts`, `last` holds the contact key (`contact_key`) and `draw` the
/// node's random number.
#[derive(Clone, Debug, Default)]
pub(crate) struct SupportMemory {
    pub(crate) last: Vec<u16>,
    pub(crate) revisit: Vec<usize>,
    pub(crate) draw: Vec<u64>,
}

impl SupportMemory {
    pub(crate) fn new(n: usize, mode: u8) -> SupportMemory {
        SupportMemory {
            last: vec![NO_INPUT; n],
            revisit: Vec::new(),
            draw: if mode == crate::ruleset::tables::MEMORY_CONTACTS {
                vec![0; n]
            } else {
                Vec::new()
            },
        }
    }
}

/// Conserved and dissipated quantities of a state.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize)]
pub struct Totals {
    pub mass: u64,
    pub momentum: (i64, i64),
    pub kinetic: u64,
    pub potential: u64,
    pub fluidized: u64,
}

impl World {
    /// The lattice's dimensions and wrap, for neighbour look-ups.
    pub(crate) fn geo(&self) -> Geo {
        Geo {
            w: self.width,
            h: self.height,
            periodic: self.periodic,
            s: self.height,
        }
    }

    /// Check a lattice's dimensions (what [`World::new`] accepts): both sides at least 2, at
    /// most [`MAX_NODES`] nodes, an even width if periodic. Returns the number of nodes.
    pub fn check_dims(width: usize, height: usize, periodic: bool) -> Result<usize, GmlgError> {
        let dims = format!("{width}×{height}");
        if width < 2 || height < 2 {
            return Err(GmlgError::setting(
                Setting::Lattice,
                dims,
                "both sides must be at least 2",
            ));
        }
        let n = width
            .checked_mul(height)
            .filter(|n| *n <= MAX_NODES)
            .ok_or_else(|| {
                GmlgError::setting(
                    Setting::Lattice,
                    &dims,
                    format!(
                        "the nodes would need {:.1} GiB; the limit is {} nodes",
                        (width as f64 * height as f64 * BYTES_PER_NODE) / (1u64 << 30) as f64,
                        MAX_NODES
                    ),
                )
            })?;
        if periodic && !width.is_multiple_of(2) {
            return Err(GmlgError::setting(
                Setting::Lattice,
                dims,
                "a periodic lattice needs an even width",
            ));
        }
        Ok(n)
    }

    /// An empty lattice with no geometry.
    pub fn new(width: usize, height: usize, periodic: bool) -> Result<World, GmlgError> {
        let n = World::check_dims(width, height, periodic)?;
        crate::memory::fits((n as f64 * BYTES_PER_NODE) as u64).map_err(|why| {
            GmlgError::setting(
                Setting::Lattice,
                format!("{width}×{height}"),
                format!("the lattice {why}"),
            )
        })?;
        Ok(World {
            width,
            height,
            periodic,
            node: vec![0; n],
            hb: vec![0; n],
            update: 0,
            outflow: 0,
            outflow_potential: 0,
            sinks: vec![],
            support: Support::default(),
        })
    }

    /// A closed box: solid walls in the first and last column, solid floor and ceiling rows.
    pub fn closed_box(width: usize, height: usize) -> Result<World, GmlgError> {
        let mut w = World::new(width, height, false)?;
        if width < 3 || height < 3 {
            return Err(GmlgError::setting(
                Setting::Lattice,
                format!("{width}×{height}"),
                "a closed box needs at least 3×3",
            ));
        }
        for i in 0..width {
            for j in 0..height {
                if i == 0 || i == width - 1 || j == 0 || j == height - 1 {
                    w.set_solid(i, j);
                }
            }
        }
        Ok(w)
    }

    #[inline]
    pub fn idx(&self, i: usize, j: usize) -> usize {
        i * self.height + j
    }

    /// Height level 2j + (i mod 2), in half units: what potential energy counts.
    #[inline]
    pub fn level(&self, i: usize, j: usize) -> u64 {
        2 * j as u64 + (i & 1) as u64
    }

    /// Neighbour of (i, j) in direction d, with periodic wrap; `None` off the lattice.
    #[inline]
    pub fn neighbour(&self, i: usize, j: usize, d: usize) -> Option<(usize, usize)> {
        self.geo().nb(i, j, d)
    }

    pub fn set_solid(&mut self, i: usize, j: usize) {
        let k = self.idx(i, j);
        self.node[k] = 0;
        self.hb[k] = SOLID;
        self.sinks.retain(|s| *s != k);
        self.support.all_dirty = true;
    }

    pub fn set_sink(&mut self, i: usize, j: usize) {
        let k = self.idx(i, j);
        self.node[k] = 0;
        self.hb[k] = SINK;
        self.support.all_dirty = true;
        if !self.sinks.contains(&k) {
            self.sinks.push(k);
            self.sinks.sort();
        }
    }

    pub fn is_solid(&self, i: usize, j: usize) -> bool {
        self.hb[self.idx(i, j)] & SOLID != 0
    }
    pub fn is_fluid(&self, i: usize, j: usize) -> bool {
        self.hb[self.idx(i, j)] & GEOM == 0
    }

    /// The particle content of a node.
    pub fn state(&self, i: usize, j: usize) -> NodeState {
        let k = self.idx(i, j);
        NodeState::new(self.node[k], self.hb[k])
    }

    /// Put a particle configuration on a fluid node (keeps its fluidized flag clear).
    pub fn set_state(&mut self, i: usize, j: usize, s: NodeState) {
        let k = self.idx(i, j);
        debug_assert!(self.hb[k] & GEOM == 0, "set_state on geometry");
        self.node[k] = s.node & 0x7f;
        self.hb[k] = (self.hb[k] & GEOM) | (s.hb & 0x3f);
        if !self.support.all_dirty {
            self.support.dirty.push(k);
        }
    }

    pub fn totals(&self) -> Totals {
        let mut t = Totals::default();
        for i in 0..self.width {
            for j in 0..self.height {
                let k = self.idx(i, j);
                let s = NodeState::new(self.node[k], self.hb[k]);
                let m = s.mass() as u64;
                t.mass += m;
                t.kinetic += s.kinetic() as u64;
                let p = s.momentum();
                t.momentum.0 += p.0 as i64;
                t.momentum.1 += p.1 as i64;
                t.potential += m * self.level(i, j);
                t.fluidized += (self.node[k] & FLUID != 0) as u64;
            }
        }
        t
    }

    /// A 64-bit hash of the full state (node and half-bond bytes, dimensions, counters).
    pub fn state_hash(&self) -> u64 {
        state_hash(self.width, self.height, &self.node, &self.hb, self.outflow)
    }

    /// A lattice from recorded bytes (a checkpoint, a recording's state frame): checks the
    /// sizes and that geometry nodes hold no particles, and rebuilds the sink list.
    pub fn from_state(
        width: usize,
        height: usize,
        periodic: bool,
        node: Vec<u8>,
        hb: Vec<u8>,
    ) -> Result<World, GmlgError> {
        let mut w = World::new(width, height, periodic)?;
        if node.len() != w.node.len() || hb.len() != w.hb.len() {
            return Err(GmlgError::state(format!(
                "{width}×{height} needs {} node and half-bond bytes, got {} and {}",
                w.node.len(),
                node.len(),
                hb.len()
            )));
        }
        for (k, (&n, &h)) in node.iter().zip(&hb).enumerate() {
            let geom = h & GEOM;
            if geom == GEOM || (geom != 0 && (n != 0 || h & 0x3f != 0)) {
                return Err(GmlgError::state(format!(
                    "node ({}, {}): geometry byte {h:#04x} with node byte {n:#04x} is not a valid state",
                    k / height,
                    k % height
                )));
            }
            if h & SINK != 0 {
                w.sinks.push(k);
            }
        }
        w.node = node;
        w.hb = hb;
        w.support.all_dirty = true;
        Ok(w)
    }

    /// Fill every fluid node at random: each of the seven node slots (six movers, centre) is
    /// occupied with probability `density`; then each half-bond rest with probability
    /// `rest_density` where the exclusion rule allows it (no mover arrived through it).
    pub fn fill_random(
        &mut self,
        density: f64,
        rest_density: f64,
        seed: u64,
    ) -> Result<(), GmlgError> {
        for (setting, v) in [
            (Setting::Density, density),
            (Setting::RestDensity, rest_density),
        ] {
            if !(0.0..=1.0).contains(&v) {
                return Err(GmlgError::setting(setting, v, "must lie in [0, 1]"));
            }
        }
        self.support.all_dirty = true;
        // Slot b's variable of node k: counter 16·k + b (movers and centre 0..6, the rest on
        // half-bond d at 8 + d).
        let key = crate::engine::rng::Key::new(seed, 0, crate::engine::rng::Stage::Fill);
        let slot = |k: usize, b: usize| key.draw(16 * k as u64 + b as u64) >> 32;
        let t1 = (density * 4294967296.0) as u64;
        let t2 = (rest_density * 4294967296.0) as u64;
        for k in 0..self.node.len() {
            if self.hb[k] & GEOM != 0 {
                continue;
            }
            let mut n = 0u8;
            for b in 0..7 {
                if slot(k, b) < t1 {
                    n |= 1 << b;
                }
            }
            let mut h = 0u8;
            for d in 0..6 {
                if n & (1 << opp(d)) == 0 && slot(k, 8 + d) < t2 {
                    h |= 1 << d;
                }
            }
            self.node[k] = n;
            self.hb[k] = h;
        }
        Ok(())
    }

    /// Declare that `node`/`hb` were edited directly: the next update recomputes all support.
    pub fn invalidate(&mut self) {
        self.support.all_dirty = true;
    }

    /// Mass, movers and fluidized nodes of the lattice, in one pass.
    pub fn activity(&self) -> (u64, u64, u64) {
        let (mut mass, mut movers, mut fluid) = (0u64, 0u64, 0u64);
        for (n, h) in self.node.iter().zip(&self.hb) {
            mass += ((n & 0x7f).count_ones() + (h & 0x3f).count_ones()) as u64;
            movers += (n & MOVERS).count_ones() as u64;
            fluid += (n >> 7) as u64;
        }
        (mass, movers, fluid)
    }

    /// Mass and potential energy (sum of particle levels) of the lattice, in one pass.
    pub fn mass_potential(&self) -> (u64, u64) {
        let (mut mass, mut u) = (0u64, 0u64);
        for (i, (col_n, col_h)) in self
            .node
            .chunks_exact(self.height)
            .zip(self.hb.chunks_exact(self.height))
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
            for i in 0..self.width {
                for j in 0..self.height {
                    let k = self.idx(i, j);
                    v += ((self.node[k] & 0x7f).count_ones() + (self.hb[k] & 0x3f).count_ones())
                        as u64
                        * self.level(i, j);
                }
            }
            v
        });
        (mass, u)
    }
}
