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

/// Random bit planes: the form of a random variable a bit-sliced engine can draw (issue 20's
/// scheme 3; the engine does not use them yet, see ARCHITECTURE.md "Scheme 3").
///
/// A word is 64 sites (lanes); a slot names one random decision of each of them (a mover's
/// each-rule, a branch of a case). The decision of lane `l` is a Bernoulli variable
/// [U < t] with a 32-bit threshold t, where bit 31 − b of U is bit `l` of plane b, a 64-bit
/// value drawn for (word, slot, b). So one plane serves 64 lanes, and a bit-sliced engine
/// compares U with t bit-serially, most significant bit first, for all lanes at once,
/// stopping once every lane is decided (on average after about 7 planes for 64 lanes; 2 for
/// one lane); a table engine computes the same decision for one lane from the same planes.
pub mod planes {
    use super::{Key, splitmix};

    /// Planes per variable: the thresholds' resolution (as the tables' 32-bit thresholds).
    pub const BITS: u32 = 32;

    /// Slots per word: the counter of (word, slot) is word · SLOTS + slot.
    pub const SLOTS: u64 = 64;

    /// The planes of one (word, slot): the splitmix64 sequence seeded by the pair's own
    /// variable, so a plane costs one round of the output function.
    #[derive(Clone, Copy, Debug)]
    pub struct Planes(u64);

    impl Planes {
        #[inline(always)]
        pub fn new(key: Key, word: u64, slot: u64) -> Planes {
            debug_assert!(slot < SLOTS);
            Planes(key.draw(word * SLOTS + slot))
        }

        /// Plane `b` (0 = the most significant bit of every lane's U).
        #[inline(always)]
        pub fn plane(self, b: u32) -> u64 {
            splitmix(
                self.0
                    .wrapping_add((b as u64).wrapping_mul(0x9e3779b97f4a7c15)),
            )
        }

        /// Lane `lane`'s decision [U < t]: planes are drawn until U's and t's bits differ,
        /// or until t has no set bit left (then U ≥ t).
        #[inline]
        pub fn lane(self, lane: u32, t: u32) -> bool {
            for b in 0..BITS {
                let shift = BITS - 1 - b;
                if t & (u32::MAX >> b) == 0 {
                    return false;
                }
                let tb = (t >> shift) & 1;
                let ub = ((self.plane(b) >> lane) & 1) as u32;
                if tb != ub {
                    return tb == 1;
                }
            }
            false
        }

        /// The decisions of the lanes in `need` (bit l: lane l), each against its own
        /// threshold given bit-sliced: `t[b]` is the mask of lanes whose threshold has bit
        /// 31 − b set. Planes are drawn while some lane is undecided and can still fall below
        /// its threshold (a lane whose threshold has no set bit left is decided: U ≥ t).
        /// Returns the mask of lanes with U < t and the number of planes drawn.
        #[inline]
        pub fn word(self, need: u64, t: &[u64; BITS as usize]) -> (u64, u32) {
            // rest[b]: lanes whose threshold has a set bit at plane b or later.
            let mut rest = [0u64; BITS as usize + 1];
            for b in (0..BITS as usize).rev() {
                rest[b] = rest[b + 1] | t[b];
            }
            let (mut less, mut open) = (0u64, need);
            let mut b = 0;
            while open & rest[b] != 0 {
                let (u, tb) = (self.plane(b as u32), t[b]);
                less |= open & tb & !u;
                open &= !(u ^ tb);
                b += 1;
            }
            (less, b as u32)
        }

        /// `word` with one threshold for every lane of `need` (no sliced masks to build: the
        /// loop reads t's bits).
        #[inline]
        pub fn word_uniform(self, need: u64, t: u32) -> (u64, u32) {
            let (mut less, mut open) = (0u64, need);
            let mut b = 0;
            while b < BITS && open != 0 && t & (u32::MAX >> b) != 0 {
                let u = self.plane(b);
                if (t >> (BITS - 1 - b)) & 1 != 0 {
                    less |= open & !u;
                    open &= u;
                } else {
                    open &= !u;
                }
                b += 1;
            }
            (less, b)
        }
    }
}
