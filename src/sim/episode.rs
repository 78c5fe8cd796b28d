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

/// [`Sim::run`], reporting progress: calls `progress(now)` with the current
/// tick every `every` decisions. The same decisions in the same order with
/// the same observations as [`Sim::run`] (one observation buffer, written
/// only for policies that need it), so results are identical; it exists so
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
    use crate::decision::{AgentClass, Decision};
    let needs = [incoming.needs_observation(), junction.needs_observation()];
    let mut obs = vec![0.0; sim.plant().obs_len()];
    let mut n: u64 = 0;
    while let Some(pd) = sim.next_decision() {
        if needs[(pd.class == AgentClass::Junction) as usize] {
            sim.observe(pd.agent as usize, &mut obs);
        }
        let a = {
            let d = Decision {
                pending: pd,
                obs: &obs,
                view: sim.view(),
            };
            match pd.class {
                AgentClass::Incoming => incoming.decide(&d, rng),
                AgentClass::Junction => junction.decide(&d, rng),
            }
        };
        sim.act(a);
        n += 1;
        if n.is_multiple_of(every.max(1)) {
            progress(sim.now());
        }
    }
    progress(sim.now());
}
