//! Runs many three_loop episodes under High, for profilers:
//! `cargo run --release --example profile_episode -- 50`.

use mhs_des::{
    decision::AgentClass, model::plant::Plant, registry::PolicySpec, sim::episode::run_episode,
};
use std::sync::Arc;

fn main() {
    let n: u64 = std::env::args()
        .nth(1)
        .and_then(|s| s.parse().ok())
        .unwrap_or(20);
    let plant = Arc::new(Plant::three_loop());
    let spec = PolicySpec::parse("high", &plant).expect("embedded");
    let rule = PolicySpec::parse("rule", &plant).expect("embedded");
    let t0 = std::time::Instant::now();
    let mut events = 0;
    let mut tp = 0;
    for seed in 0..n {
        let mut inc = spec.build(&plant, AgentClass::Incoming).expect("incoming");
        let mut jun = rule.build(&plant, AgentClass::Junction).expect("junction");
        let k = run_episode(&plant, seed, inc.as_mut(), jun.as_mut());
        events += k.events;
        tp += k.throughput;
    }
    let dt = t0.elapsed().as_secs_f64();
    println!(
        "{n} episodes: {:.2} ms/episode, {:.0} events/episode, {:.1} M events/s, mean throughput {:.1}",
        dt * 1e3 / n as f64,
        events as f64 / n as f64,
        events as f64 / dt / 1e6,
        tp as f64 / n as f64
    );
}
