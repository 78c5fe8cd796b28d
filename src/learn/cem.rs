//! The cross-entropy method: a diagonal Gaussian over a box of parameters,
//! refitted each iteration to the best candidates (the elite). Used by
//! `calibrate` (layout parameters against observed statistics) and by
//! `headroom` (the weights of linear dispatching rules).
//!
//! Deterministic for a seed: iteration `k` draws its candidates from a
//! generator seeded by `(seed, k)`, so a search resumed from its log (the
//! state after iteration `k`) continues exactly as an uninterrupted one.
//! Candidate 0 of every iteration is the current mean, so the search always
//! scores where it believes the optimum is.

use rand::{Rng, SeedableRng};
use rand_xoshiro::Xoshiro256PlusPlus;
use serde::{Deserialize, Serialize};

/// How far each refit moves the standard deviation towards the elite's.
pub(crate) const SD_SMOOTHING: f64 = 0.7;

/// How a search draws and refits.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct CemConfig {
    /// Candidates per iteration (at least 2).
    pub population: usize,
    /// Best candidates the next distribution is fitted to (1..population).
    pub elite: usize,
    /// Seed of the candidate draws.
    pub seed: u64,
    /// Smallest standard deviation, as a fraction of each parameter's range,
    /// so the search never freezes before it has converged.
    pub min_sd: f64,
}

impl Default for CemConfig {
    fn default() -> CemConfig {
        CemConfig {
            population: 16,
            elite: 4,
            seed: 1,
            min_sd: 0.01,
        }
    }
}

/// The search distribution after some iterations (what a log stores).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CemState {
    /// Iterations done.
    pub iteration: usize,
    /// Mean of each parameter.
    pub mean: Vec<f64>,
    /// Standard deviation of each parameter.
    pub sd: Vec<f64>,
    /// The best candidate seen and its loss: it takes part in every refit,
    /// so one lucky draw is never forgotten (elitism).
    pub best: Option<(Vec<f64>, f64)>,
}

/// A search over the box `lo..=hi`.
#[derive(Debug, Clone)]
pub struct Cem {
    cfg: CemConfig,
    lo: Vec<f64>,
    hi: Vec<f64>,
    state: CemState,
}

impl Cem {
    /// A search starting at `start` (clipped into the box) with a standard
    /// deviation of a quarter of each range; a parameter with `lo == hi`
    /// stays fixed.
    pub fn new(lo: Vec<f64>, hi: Vec<f64>, start: Vec<f64>, cfg: CemConfig) -> Cem {
        let mean: Vec<f64> = start
            .iter()
            .zip(lo.iter().zip(&hi))
            .map(|(&x, (&l, &h))| x.clamp(l, h))
            .collect();
        let sd = lo.iter().zip(&hi).map(|(l, h)| (h - l) / 4.0).collect();
        let cfg = CemConfig {
            population: cfg.population.max(2),
            elite: cfg.elite.clamp(1, cfg.population.max(2) - 1),
            ..cfg
        };
        Cem {
            cfg,
            lo,
            hi,
            state: CemState {
                iteration: 0,
                mean,
                sd,
                best: None,
            },
        }
    }

    /// Continues from a logged state (the box and config must be the same).
    pub fn resume(lo: Vec<f64>, hi: Vec<f64>, state: CemState, cfg: CemConfig) -> Cem {
        let mut c = Cem::new(lo, hi, state.mean.clone(), cfg);
        c.state = state;
        c
    }

    /// How it draws and refits (population and elite as clamped by [`Cem::new`]).
    pub fn config(&self) -> &CemConfig {
        &self.cfg
    }

    /// Puts the search back at a logged state (of the same box and config).
    pub(crate) fn restore(&mut self, state: CemState) {
        self.state = state;
    }

    /// The current distribution.
    pub fn state(&self) -> &CemState {
        &self.state
    }

    /// This iteration's candidates: the mean first, then Gaussian draws
    /// clipped into the box.
    pub fn ask(&self) -> Vec<Vec<f64>> {
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(
            self.cfg.seed ^ (self.state.iteration as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15),
        );
        let mut out = vec![self.state.mean.clone()];
        for _ in 1..self.cfg.population {
            out.push(
                (0..self.lo.len())
                    .map(|i| {
                        let x = self.state.mean[i] + self.state.sd[i] * gauss(&mut rng);
                        x.clamp(self.lo[i], self.hi[i])
                    })
                    .collect(),
            );
        }
        out
    }

    /// Refits the distribution to the `elite` candidates of lowest `loss`
    /// among these and the best seen so far (ties: earlier candidate) and
    /// moves to the next iteration. Non-finite losses (rejected candidates)
    /// rank last. The standard deviation moves only part of the way to the
    /// elite's ([`SD_SMOOTHING`]), so it does not collapse on a noisy
    /// landscape before the mean has settled.
    pub(crate) fn tell(&mut self, candidates: &[Vec<f64>], loss: &[f64]) {
        let mut candidates = candidates[..candidates.len().min(loss.len())].to_vec();
        let mut loss = loss[..candidates.len()].to_vec();
        if let Some((x, l)) = self.state.best.clone() {
            candidates.push(x);
            loss.push(l);
        }
        let mut order: Vec<usize> = (0..candidates.len()).collect();
        let key = |i: usize| {
            if loss[i].is_finite() {
                loss[i]
            } else {
                f64::INFINITY
            }
        };
        order.sort_by(|&a, &b| key(a).total_cmp(&key(b)).then(a.cmp(&b)));
        let elite: Vec<&Vec<f64>> = order
            .iter()
            .take(self.cfg.elite)
            .filter(|&&i| loss[i].is_finite())
            .map(|&i| &candidates[i])
            .collect();
        if !elite.is_empty() {
            let n = elite.len() as f64;
            for d in 0..self.lo.len() {
                let m = elite.iter().map(|c| c[d]).sum::<f64>() / n;
                let v = elite.iter().map(|c| (c[d] - m).powi(2)).sum::<f64>() / n;
                let floor = self.cfg.min_sd * (self.hi[d] - self.lo[d]);
                self.state.mean[d] = m;
                let sd = SD_SMOOTHING * v.sqrt() + (1.0 - SD_SMOOTHING) * self.state.sd[d];
                self.state.sd[d] = sd.max(floor);
            }
            let i = order[0];
            if loss[i].is_finite() {
                self.state.best = Some((candidates[i].clone(), loss[i]));
            }
        }
        self.state.iteration += 1;
    }
}

/// A standard normal draw (Box-Muller), to keep `rand_distr` out of the tree.
pub(crate) fn gauss(rng: &mut impl Rng) -> f64 {
    let u: f64 = rng.gen::<f64>().max(1e-300);
    let v: f64 = rng.gen();
    (-2.0 * u.ln()).sqrt() * (std::f64::consts::TAU * v).cos()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn finds_the_minimum_of_a_bowl() {
        let mut c = Cem::new(
            vec![-10.0, -10.0],
            vec![10.0, 10.0],
            vec![8.0, -8.0],
            CemConfig::default(),
        );
        for _ in 0..40 {
            let xs = c.ask();
            let loss: Vec<f64> = xs
                .iter()
                .map(|x| (x[0] - 3.0).powi(2) + (x[1] + 1.0).powi(2))
                .collect();
            c.tell(&xs, &loss);
        }
        let m = &c.state().mean;
        assert!(
            (m[0] - 3.0).abs() < 0.3 && (m[1] + 1.0).abs() < 0.3,
            "{m:?}"
        );
    }

    #[test]
    fn a_resumed_search_continues_identically() {
        let f = |x: &[f64]| (x[0] - 1.0).abs() + x[1].powi(2);
        let run = |split: Option<usize>| {
            let (lo, hi) = (vec![-5.0, -5.0], vec![5.0, 5.0]);
            let mut c = Cem::new(lo.clone(), hi.clone(), vec![0.0, 0.0], CemConfig::default());
            for k in 0..10 {
                if split == Some(k) {
                    let s = c.state().clone();
                    c = Cem::resume(lo.clone(), hi.clone(), s, CemConfig::default());
                }
                let xs = c.ask();
                let l: Vec<f64> = xs.iter().map(|x| f(x)).collect();
                c.tell(&xs, &l);
            }
            c.state().clone()
        };
        assert_eq!(run(None), run(Some(4)));
    }
}
