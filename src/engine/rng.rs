//! The random-number scheme: every random variable of a run is a pure function of (seed,
//! update, stage, counter), where the counter names the site or bond and the event. No
//! variable depends on which other variables were drawn before it, so a run does not depend
//! on the traversal order, the thread count, the active region or the engine
//! (ARCHITECTURE.md, "Random numbers").
//!
//! A stage's key is splitmix's finalizer folded over (stage tag, update, seed); a variable is
//! `splitmix(key ^ splitmix(counter))`. Within a stage distinct counters give distinct
//! values (both steps are bijections of 64 bits); across stages and updates the inner values
//! of two variables coincide only by chance (2⁻⁶⁴ per pair).

/// The version of this scheme, carried by recordings and checkpoints: a file made under
/// another scheme cannot be continued or replayed exactly. Scheme 1 drew from per-tile
/// xoshiro256++ streams in a canonical order; files that name no scheme are of scheme 1.
pub const RANDOM_SCHEME: u32 = 2;

/// The scheme of a file that names none (serde's default for the `random_scheme` fields).
pub fn scheme_one() -> u32 {
    1
}

/// splitmix64's output function (a bijection of 64 bits with full avalanche).
#[inline(always)]
pub fn splitmix(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9e3779b97f4a7c15);
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58476d1ce4e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d049bb133111eb);
    z ^ (z >> 31)
}

/// The stages that draw, each with its own key (tags are ASCII, so they read in a dump).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[repr(u64)]
pub enum Stage {
    /// The support sweep: counter = node.
    Support = 0x5355_5050_4f52_5400,
    /// The node stage: counters by [`node_counter`].
    Node = 0x4e4f_4445_0000_0000,
    /// The bond stage: counters by [`bond_counter`].
    Bond = 0x424f_4e44_0000_0000,
    /// Filling a lattice with a random gas (`World::fill_random`, update 0): counter =
    /// node · 16 + slot.
    Fill = 0x4649_4c4c_0000_0000,
}

/// Draws of one node in the node stage, by event ([`node_counter`]).
pub const NODE_EVENTS: u64 = 4;
pub const EV_PERSIST: u64 = 0;
pub const EV_FRICTION: u64 = 1;
pub const EV_COLLISION: u64 = 2;
pub const EV_GRAVITY: u64 = 3;

/// The key of one stage of one update.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Key(u64);

impl Key {
    #[inline]
    pub fn new(seed: u64, update: u64, stage: Stage) -> Key {
        Key(splitmix(seed ^ splitmix(update ^ splitmix(stage as u64))))
    }

    /// The random variable with this counter.
    #[inline(always)]
    pub fn draw(self, counter: u64) -> u64 {
        splitmix(self.0 ^ splitmix(counter))
    }
}

/// The counter of event `ev` of node `k` in the node stage.
#[inline(always)]
pub fn node_counter(k: usize, ev: u64) -> u64 {
    k as u64 * NODE_EVENTS + ev
}

/// The counter of the bond of node `k` in direction `d` (0..6) in the bond stage. A bond
/// between two nodes is owned by the end that sees it in a direction 0..2, so both ends
/// agree on it; a wall's bond by its non-solid node.
#[inline(always)]
pub fn bond_counter(k: usize, d: usize) -> u64 {
    k as u64 * 6 + d as u64
}
