//! Running one whole episode.

use crate::decision::DispatchPolicy;
use crate::model::plant::Plant;
use crate::rng::Streams;
use crate::sim::engine::Sim;
use crate::sim::kpi::Kpis;
use crate::sim::{drive, Progress};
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
