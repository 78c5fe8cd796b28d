use mhs_des::{engine::AgentClass, episode::run_episode, plant::Plant, policy::PolicySpec};
use std::sync::Arc;
fn main() {
    let plant = Arc::new(Plant::three_loop());
    print!("{}", plant.summary());
    for name in ["random", "low", "medium", "high"] {
        let mut inc = PolicySpec::parse(name).unwrap().build(AgentClass::Incoming).unwrap();
        let mut jun = PolicySpec::parse("rule").unwrap().build(AgentClass::Junction).unwrap();
        let t0 = std::time::Instant::now();
        let k = run_episode(&plant, 1, inc.as_mut(), jun.as_mut());
        let dt = t0.elapsed();
        println!("{name}: {} in {:?}", k.throughput, dt);
        if name == "high" { print!("{}", k.summary()); }
    }
}
