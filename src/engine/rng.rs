//! Random streams derived from (seed, update, stage, tile), so a run does not depend on how
//! many threads share the tiles.

use rand::{Rng, SeedableRng};
use rand_xoshiro::Xoshiro256PlusPlus;

#[inline]
pub fn splitmix(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9e3779b97f4a7c15);
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58476d1ce4e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d049bb133111eb);
    z ^ (z >> 31)
}

/// The stream of one tile in one stage of one update.
pub fn stream(seed: u64, update: u64, stage: u64, tile: u64) -> Stream {
    let k = splitmix(seed ^ splitmix(update ^ splitmix((stage << 40) ^ tile)));
    Stream(Xoshiro256PlusPlus::seed_from_u64(k))
}

/// A xoshiro256++ stream.
pub struct Stream(pub Xoshiro256PlusPlus);

impl Stream {
    #[inline(always)]
    pub fn next_u64(&mut self) -> u64 {
        self.0.next_u64()
    }
}
