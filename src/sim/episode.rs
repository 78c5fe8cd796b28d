//! Running whole episodes: one ([`run_episode`]), or a grid of rows x seeds
//! of them in parallel ([`run_grid`]), and the seed ranges they run on.

use crate::decision::DispatchPolicy;
use crate::model::plant::Plant;
use crate::rng::Streams;
use crate::sim::engine::Sim;
use crate::sim::kpi::Kpis;
use crate::sim::{drive, Progress};
use rayon::prelude::*;
use std::sync::Arc;

/// Runs one episode of `plant` on `seed` with the given policies.
pub fn run_episode(
    plant: &Arc<Plant>,
    seed: u64,
    incoming: &mut dyn DispatchPolicy,
    junction: &mut dyn DispatchPolicy,
) -> Kpis {
    let mut sim = Sim::new(plant.clone(), seed);
    let mut rng = Streams::new(seed).policy();
    sim.run(incoming, junction, &mut rng);
    sim.kpis()
}

/// [`Sim::run`], reporting progress: calls `progress(now)` with the current
/// tick every `every` decisions and once at the end ([`crate::sim::drive`]
/// with a [`Progress`] hook). The same decisions in the same order with the
/// same observations as [`Sim::run`], so results are identical; it exists so
/// that `mhs-des run` can show how far a long horizon has got without the
/// engine knowing about progress bars.
pub fn run_with_progress(
    sim: &mut Sim,
    incoming: &mut dyn DispatchPolicy,
    junction: &mut dyn DispatchPolicy,
    rng: &mut crate::rng::Stream,
    every: u64,
    progress: &mut dyn FnMut(crate::model::plant::Tick),
) {
    let mut hooks = Progress {
        every,
        report: progress,
    };
    drive(sim, incoming, junction, rng, &mut hooks);
}

/// `f(row, seed)` for every row and every seed: per row, the seeds'
/// results in seed order. The seeds x rows parallel loop of the studies and the search recipe:
/// one flat loop over (row, seed) pairs, so a slow row does not leave cores
/// idle, gathered in order, so the results do not depend on the thread
/// count. The first error (in that order) is returned.
pub fn run_grid<R, T, E, F>(rows: &[R], seeds: &[u64], f: F) -> Result<Vec<Vec<T>>, E>
where
    R: Sync,
    T: Send,
    E: Send,
    F: Fn(&R, u64) -> Result<T, E> + Sync,
{
    let n = seeds.len();
    let flat: Vec<T> = (0..rows.len() * n)
        .into_par_iter()
        .map(|i| f(&rows[i / n], seeds[i % n]))
        .collect::<Result<_, E>>()?;
    let mut it = flat.into_iter();
    Ok((0..rows.len())
        .map(|_| it.by_ref().take(n).collect())
        .collect())
}

/// `count` consecutive seeds from `base`.
pub fn seeds(base: u64, count: usize) -> Vec<u64> {
    (0..count as u64).map(|i| base + i).collect()
}
