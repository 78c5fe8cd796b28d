//! A multi-agent environment over the event engine, shaped like PettingZoo's
//! agent-environment-cycle API.
//!
//! ```
//! use mhs_des::marl::env::MarlEnv;
//! use mhs_des::model::plant::Plant;
//! use std::sync::Arc;
//! let mut env = MarlEnv::new(Arc::new(Plant::tiny()));
//! env.reset(3);
//! let mut total = 0.0;
//! while let Some(turn) = env.next_turn() {
//!     total += turn.reward;
//!     if !turn.done {
//!         env.step(0).unwrap(); // always the first storage / stay
//!     }
//! }
//! assert!(total > 0.0);
//! ```
//!
//! After [`MarlEnv::reset`], [`MarlEnv::next_turn`] runs the engine until the
//! next decision event and hands back whose turn it is, the reward that agent
//! earned since its previous decision, and `done = false`; the observation and
//! action mask of the turn are in [`MarlEnv::observation`] and
//! [`MarlEnv::action_mask`]. The agent answers with [`MarlEnv::step`]. When the
//! episode is over (horizon or gridlock), every agent gets one last turn, in id
//! order, with `done = true` and the reward since its last decision (the last
//! one "until the episode ends"); no action is expected then, and after the
//! last of those `next_turn` returns `None`.
//!
//! Rewards follow MODEL.md: the plant's throughput completed between an
//! agent's decision and its next one, times [`REWARD_SCALE`]. An agent's first
//! turn carries reward 0 (nothing happened on its account yet). Summed over an
//! agent's turns, the rewards are the throughput completed after its first
//! decision.
//!
//! Stepping allocates nothing; [`MarlEnv`] is `Send`, so one environment per
//! worker thread runs episodes in parallel.

use crate::decision::{AgentClass, Pending, View};
use crate::model::plant::{Plant, Tick};
use crate::sim::engine::Sim;
use std::sync::Arc;

/// Rewards are throughput times this factor (the paper's 0.01).
pub const REWARD_SCALE: f32 = 0.01;

/// Actions of a junction agent: 0 stay, 1 cross.
pub const JUNCTION_ACTIONS: usize = 2;

/// Misuse of the environment's turn order.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[non_exhaustive]
pub enum EnvError {
    /// `step` was called when no agent is waiting for an action.
    #[error("no agent is waiting for an action (call next_turn first, and not after done)")]
    NoTurn,
    /// The action is outside the agent's action space or masked out.
    #[error("action {action} is not allowed for agent {agent} ({n} actions)")]
    BadAction {
        /// The agent.
        agent: usize,
        /// The action given.
        action: u32,
        /// The agent's number of actions.
        n: usize,
    },
}

/// Whose turn it is.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Turn {
    /// Global agent id (incoming agents first, then junctions).
    pub agent: usize,
    /// Class of the agent.
    pub class: AgentClass,
    /// Index of the agent within its class.
    pub local: usize,
    /// Reward since the agent's previous decision (0 at its first), scaled.
    pub reward: f32,
    /// The episode is over: this is the agent's final turn, no action wanted.
    pub done: bool,
    /// Tick of the turn.
    pub tick: Tick,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Phase {
    /// `reset` was never called.
    Idle,
    /// The engine is running; `cur` is the pending decision, if any.
    Running,
    /// Final turns: the next agent to report.
    Final(usize),
    /// Everything has been reported.
    Closed,
}

/// The multi-agent environment.
pub struct MarlEnv {
    plant: Arc<Plant>,
    sim: Sim,
    phase: Phase,
    cur: Option<Pending>,
    /// Agent of the final turn being reported (phase Final).
    final_agent: Option<usize>,
    last_tp: Vec<u64>,
    decided: Vec<bool>,
    obs: Vec<f32>,
    masks: Vec<Vec<bool>>,
    cur_mask: usize,
}

impl MarlEnv {
    /// An environment for `plant` (call [`MarlEnv::reset`] before use).
    pub fn new(plant: Arc<Plant>) -> MarlEnv {
        let n = plant.n_agents();
        let masks = (0..n).map(|a| action_mask(&plant, a)).collect();
        MarlEnv {
            sim: Sim::new(plant.clone(), 0),
            obs: vec![0.0; plant.obs_len()],
            plant,
            phase: Phase::Idle,
            cur: None,
            final_agent: None,
            last_tp: vec![0; n],
            decided: vec![false; n],
            masks,
            cur_mask: 0,
        }
    }

    /// The plant.
    pub fn plant(&self) -> &Arc<Plant> {
        &self.plant
    }

    /// Starts a fresh episode on `seed` (arrivals and orders from it).
    pub fn reset(&mut self, seed: u64) {
        self.sim = Sim::new(self.plant.clone(), seed);
        self.phase = Phase::Running;
        self.cur = None;
        self.final_agent = None;
        self.last_tp.iter_mut().for_each(|x| *x = 0);
        self.decided.iter_mut().for_each(|x| *x = false);
    }

    /// Number of agents.
    pub fn n_agents(&self) -> usize {
        self.last_tp.len()
    }

    /// Number of actions of `agent` (storages for incoming, 2 for junctions).
    pub fn n_actions(&self, agent: usize) -> usize {
        self.masks[agent].len()
    }

    /// Runs the engine to the next turn. Calling it again without
    /// [`MarlEnv::step`] returns the same turn; after a `done` turn it moves on
    /// to the next agent's final turn. `None` once all final turns are out
    /// (or before any `reset`).
    pub fn next_turn(&mut self) -> Option<Turn> {
        match self.phase {
            Phase::Idle | Phase::Closed => None,
            Phase::Running => {
                if let Some(pd) = self.cur {
                    return Some(self.turn_of(
                        pd.agent as usize,
                        pd.tick,
                        false,
                        self.reward_of(pd.agent as usize),
                    ));
                }
                match self.sim.next_decision() {
                    Some(pd) => {
                        self.cur = Some(pd);
                        let a = pd.agent as usize;
                        self.sim.observe(a, &mut self.obs);
                        self.cur_mask = a;
                        Some(self.turn_of(a, pd.tick, false, self.reward_of(a)))
                    }
                    None => {
                        self.phase = Phase::Final(0);
                        self.next_turn()
                    }
                }
            }
            Phase::Final(k) => {
                if self.final_agent == Some(k) {
                    // The previous final turn was seen: move on.
                    self.phase = Phase::Final(k + 1);
                    return self.next_turn();
                }
                if k >= self.n_agents() {
                    self.phase = Phase::Closed;
                    self.final_agent = None;
                    return None;
                }
                self.final_agent = Some(k);
                self.sim.observe(k, &mut self.obs);
                self.cur_mask = k;
                let r = self.reward_of(k);
                Some(self.turn_of(k, self.sim.now(), true, r))
            }
        }
    }

    /// Answers the current turn with `action`.
    pub fn step(&mut self, action: u32) -> Result<(), EnvError> {
        let Some(pd) = self.cur else {
            return Err(EnvError::NoTurn);
        };
        let a = pd.agent as usize;
        let mask = &self.masks[a];
        if action as usize >= mask.len() || !mask[action as usize] {
            return Err(EnvError::BadAction {
                agent: a,
                action,
                n: mask.len(),
            });
        }
        self.last_tp[a] = self.sim.throughput();
        self.decided[a] = true;
        self.cur = None;
        self.sim.act(action);
        Ok(())
    }

    /// Observation of the current turn (MODEL.md's 45 numbers on three_loop).
    pub fn observation(&self) -> &[f32] {
        &self.obs
    }

    /// Action mask of the current turn: `true` where the action is allowed.
    /// An incoming agent may choose every storage it can reach (all of them
    /// on a valid layout); a junction agent may stay or cross.
    pub fn action_mask(&self) -> &[bool] {
        &self.masks[self.cur_mask]
    }

    /// The static action mask of `agent`.
    pub fn mask_of(&self, agent: usize) -> &[bool] {
        &self.masks[agent]
    }

    /// Typed plant state, for heuristics answering a turn.
    pub fn view(&self) -> View<'_> {
        self.sim.view()
    }

    /// The decision the engine waits for, if any.
    pub fn pending(&self) -> Option<Pending> {
        self.cur
    }

    /// The engine (for KPIs at the end).
    pub fn sim(&self) -> &Sim {
        &self.sim
    }

    /// Plant throughput so far.
    pub fn throughput(&self) -> u64 {
        self.sim.throughput()
    }

    fn reward_of(&self, a: usize) -> f32 {
        if self.decided[a] {
            (self.sim.throughput() - self.last_tp[a]) as f32 * REWARD_SCALE
        } else {
            0.0
        }
    }

    fn turn_of(&self, agent: usize, tick: Tick, done: bool, reward: f32) -> Turn {
        let n_in = self.plant.incoming.len();
        let (class, local) = if agent < n_in {
            (AgentClass::Incoming, agent)
        } else {
            (AgentClass::Junction, agent - n_in)
        };
        Turn {
            agent,
            class,
            local,
            reward,
            done,
            tick,
        }
    }
}

/// The static action mask of `agent` on `plant`: for an incoming agent, the
/// storages reachable from its point; for a junction, both outputs.
pub fn action_mask(plant: &Plant, agent: usize) -> Vec<bool> {
    let n_in = plant.incoming.len();
    if agent < n_in {
        let from = plant.points[plant.incoming[agent] as usize].node;
        plant
            .storages
            .iter()
            .map(|&s| plant.distance(from, plant.points[s as usize].node) != Tick::MAX)
            .collect()
    } else {
        vec![true; JUNCTION_ACTIONS]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn assert_send<T: Send>() {}

    #[test]
    fn env_is_send() {
        assert_send::<MarlEnv>();
    }

    #[test]
    fn rewards_sum_to_throughput_after_first_decisions() {
        let plant = Arc::new(Plant::tiny());
        let mut env = MarlEnv::new(plant);
        env.reset(5);
        let mut sum = 0.0f64;
        let mut first_tp = None;
        let mut finals = 0;
        while let Some(t) = env.next_turn() {
            sum += t.reward as f64;
            if t.done {
                finals += 1;
            } else {
                if first_tp.is_none() {
                    first_tp = Some(env.throughput());
                }
                env.step(1).unwrap();
            }
        }
        assert_eq!(finals, env.n_agents());
        let want = (env.throughput() - first_tp.unwrap()) as f64 * 0.01;
        assert!((sum - want).abs() < 1e-4, "{sum} vs {want}");
        assert_eq!(env.step(0), Err(EnvError::NoTurn));
    }
}
