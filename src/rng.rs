//! Seeded random streams.
//!
//! One `u64` seed drives an episode. Independent streams are cut from it with
//! xoshiro's `jump` (2^128 steps apart): stream 0 for policies, 1 for orders,
//! 2.. for each incoming point's goods. A policy drawing more or fewer numbers
//! therefore never changes the arrivals or orders: on one seed every policy
//! faces the same plant (common random numbers).

use rand::SeedableRng;
use rand_xoshiro::Xoshiro256PlusPlus;

/// The generator used for every stream.
pub type Stream = Xoshiro256PlusPlus;

/// The streams of one seed.
#[derive(Clone)]
pub struct Streams {
    root: Xoshiro256PlusPlus,
}

impl Streams {
    /// Streams of `seed`.
    pub fn new(seed: u64) -> Streams {
        Streams {
            root: Xoshiro256PlusPlus::seed_from_u64(seed),
        }
    }

    fn nth(&self, k: usize) -> Stream {
        let mut r = self.root.clone();
        for _ in 0..=k {
            r.jump();
        }
        r
    }

    /// Policy randomness (Random, Low, sampled actors, the assisted interleave).
    pub fn policy(&self) -> Stream {
        self.nth(0)
    }

    /// Order arrivals and their outgoing points.
    pub fn orders(&self) -> Stream {
        self.nth(1)
    }

    /// Goods arrivals at incoming point `i`.
    pub fn goods(&self, i: usize) -> Stream {
        self.nth(2 + i)
    }
}
