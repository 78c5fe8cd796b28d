//! [`Arrivals`]: a Poisson stream of goods or orders, drawn from its own
//! random stream.

use crate::model::plant::Tick;
use crate::rng::Stream;
use rand::Rng;

/// A Poisson arrival process in continuous time, read at tick resolution.
#[derive(Clone)]
pub(super) struct Arrivals {
    pub(super) rng: Stream,
    pub(super) rate: f64,
    next: f64,
}

impl Arrivals {
    /// The process of `rate` per tick from t = 0.
    pub(super) fn new(rng: Stream, rate: f64) -> Arrivals {
        let mut a = Arrivals {
            rng,
            rate,
            next: 0.0,
        };
        a.next = a.draw_gap();
        a
    }

    fn draw_gap(&mut self) -> f64 {
        if self.rate <= 0.0 {
            return f64::INFINITY;
        }
        let u: f64 = self.rng.gen();
        -libm::log(1.0 - u) / self.rate
    }

    /// The same stream redrawn with `rng` from time `from` on: a Poisson
    /// process forgets its past, so this is the process's future given
    /// nothing about it.
    pub(super) fn fresh(rng: Stream, rate: f64, from: f64) -> Arrivals {
        let mut a = Arrivals::new(rng, rate);
        a.next += from;
        a
    }

    /// Tick of the next arrival (`Tick::MAX` for never).
    pub(super) fn tick(&self) -> Tick {
        if self.next.is_finite() && self.next < (Tick::MAX / 4) as f64 {
            self.next.floor() as Tick
        } else {
            Tick::MAX
        }
    }

    /// Moves on to the arrival after the next.
    pub(super) fn advance(&mut self) {
        self.next += self.draw_gap();
    }
}
