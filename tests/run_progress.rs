//! `run_with_progress` (what `mhs-des run` uses to show progress) makes the
//! same episode as `Sim::run`, for policies with and without observations.

use mhs_des::decision::AgentClass;
use mhs_des::model::plant::Plant;
use mhs_des::registry::PolicySpec;
use mhs_des::rng::Streams;
use mhs_des::sim::engine::Sim;
use mhs_des::sim::episode::run_with_progress;
use std::sync::Arc;

#[test]
fn progress_runs_are_the_same_episode() {
    let plant = Arc::new(Plant::three_loop());
    let mut words = vec![("high", "rule"), ("random", "random")];
    if cfg!(feature = "marl") {
        words.push(("marl", "rule"));
    }
    for (pi, pj) in words {
        let (si, sj) = (
            PolicySpec::parse(pi, &plant).unwrap(),
            PolicySpec::parse(pj, &plant).unwrap(),
        );
        let (si, sj) = if si.has_junction_actors() {
            (si.clone(), si)
        } else {
            (si, sj)
        };
        let build = || {
            (
                si.build(&plant, AgentClass::Incoming).unwrap(),
                sj.build(&plant, AgentClass::Junction).unwrap(),
            )
        };
        let (mut a, mut b) = build();
        let mut plain = Sim::new(plant.clone(), 7);
        plain.run(a.as_mut(), b.as_mut(), &mut Streams::new(7).policy());
        let (mut a, mut b) = build();
        let mut shown = Sim::new(plant.clone(), 7);
        let mut ticks = Vec::new();
        run_with_progress(
            &mut shown,
            a.as_mut(),
            b.as_mut(),
            &mut Streams::new(7).policy(),
            500,
            &mut |t| ticks.push(t),
        );
        let (x, y) = (plain.kpis(), shown.kpis());
        assert_eq!(
            serde_json::to_string(&x).unwrap(),
            serde_json::to_string(&y).unwrap(),
            "{pi}"
        );
        assert!(
            ticks.windows(2).all(|w| w[0] <= w[1]) && ticks.len() > 2,
            "{pi}"
        );
        assert_eq!(*ticks.last().unwrap(), plant.horizon, "{pi}");
    }
}
