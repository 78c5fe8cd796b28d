//! The reinforcement-learning environment (`mhs_des::env`): turns, rewards,
//! masks and the end of an episode, on three_loop (no candle needed).

use mhs_des::env::{Env, EnvError};
use mhs_des::model::layout::Layout;
use mhs_des::model::plant::Plant;
use std::sync::Arc;

/// three_loop cut to `minutes` of simulated time.
fn three_loop(minutes: f64) -> Arc<Plant> {
    let mut l = Layout::three_loop();
    l.horizon_s = minutes * 60.0;
    Arc::new(Plant::compile(l, "three_loop").expect("compiles"))
}

#[test]
fn env_turns_rewards_and_done() {
    let plant = three_loop(10.0);
    let mut env = Env::new(plant.clone(), 11);
    let n = plant.n_agents();
    let mut last_tp = vec![None; n];
    let mut finals = vec![0; n];
    let mut turns = 0;
    while let Some(t) = env.next_turn() {
        assert_eq!(env.observation().len(), 45);
        assert!(env.observation().iter().all(|x| (0.0..=1.0).contains(x)));
        assert_eq!(env.action_mask().len(), if t.agent < 4 { 20 } else { 2 });
        // The reward is the plant throughput since this agent's last decision.
        let want = match last_tp[t.agent] {
            Some(tp) => (env.throughput() - tp) as f32 * 0.01,
            None => 0.0,
        };
        assert!((t.reward - want).abs() < 1e-5);
        if t.done {
            finals[t.agent] += 1;
            assert_eq!(env.step(0), Err(EnvError::NoTurn));
            continue;
        }
        // Asking again without acting gives the same turn.
        assert_eq!(env.next_turn(), Some(t));
        last_tp[t.agent] = Some(env.throughput());
        env.step((turns % 2) as u32).unwrap();
        turns += 1;
    }
    assert!(turns > 1000, "{turns} decisions in 10 minutes");
    assert_eq!(finals, vec![1; n], "one final turn per agent");
    assert!(env.next_turn().is_none());
}

#[test]
fn env_rejects_actions_outside_the_mask() {
    let plant = three_loop(5.0);
    let mut env = Env::new(plant, 1);
    let t = env.next_turn().unwrap();
    let n = env.action_mask().len() as u32;
    assert!(matches!(env.step(n), Err(EnvError::BadAction { .. })));
    // Still the same turn; a valid action goes through.
    assert_eq!(env.next_turn().unwrap().agent, t.agent);
    env.step(n - 1).unwrap();
}
