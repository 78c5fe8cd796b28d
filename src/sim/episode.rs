//! Running one whole episode.

use crate::decision::DispatchPolicy;
use crate::model::plant::Plant;
use crate::rng::Streams;
use crate::sim::engine::Sim;
use crate::sim::kpi::Kpis;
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
