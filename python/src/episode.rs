//! One episode as the Python environments see it: the engine, the episode's
//! policy stream (for heuristics), and reward bookkeeping (MODEL.md: an
//! agent's reward for a decision is the plant throughput completed between
//! that decision and its next one, the last one until the episode ends, times
//! [`REWARD_SCALE`]).

use mhs_des::decision::{AgentClass, Pending};
use mhs_des::decision::{Decision, DispatchPolicy};
use mhs_des::model::plant::Plant;
use mhs_des::rng::{Stream, Streams};
use mhs_des::sim::engine::Sim;
use std::sync::Arc;

/// Rewards are throughput times this factor (the paper's 0.01).
pub const REWARD_SCALE: f64 = 0.01;

/// How an episode stands.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Status {
    /// A decision is pending.
    Running,
    /// The horizon was reached (PettingZoo: truncation).
    Truncated,
    /// The plant gridlocked: nothing can move again (PettingZoo: termination).
    Terminated,
}

/// An episode of a plant, stopped at its pending decision.
pub struct Episode {
    /// The plant.
    pub plant: Arc<Plant>,
    /// The engine.
    pub sim: Sim,
    /// The episode's policy stream (what `Sim::run` hands heuristics).
    pub rng: Stream,
    /// The seed of the episode.
    pub seed: u64,
    /// The decision waiting for an action (None once the episode is over).
    pub pending: Option<Pending>,
    /// Throughput when the previous step ended.
    pub mark: u64,
    /// Throughput at each agent's last decision (`u64::MAX`: not decided yet).
    pub decided_at: Vec<u64>,
    obs: Vec<f32>,
}

impl Episode {
    /// A fresh episode on `seed`, run to its first decision.
    pub fn new(plant: Arc<Plant>, seed: u64) -> Episode {
        let n = plant.n_agents();
        let mut e = Episode {
            sim: Sim::new(plant.clone(), seed),
            rng: Streams::new(seed).policy(),
            obs: vec![0.0; plant.obs_len()],
            plant,
            seed,
            pending: None,
            mark: 0,
            decided_at: vec![u64::MAX; n],
        };
        e.pending = e.sim.next_decision();
        e.mark = e.sim.throughput();
        e
    }

    /// Restarts on `seed`.
    pub fn reset(&mut self, seed: u64) {
        self.sim = Sim::new(self.plant.clone(), seed);
        self.rng = Streams::new(seed).policy();
        self.seed = seed;
        self.decided_at.iter_mut().for_each(|x| *x = u64::MAX);
        self.pending = self.sim.next_decision();
        self.mark = self.sim.throughput();
    }

    /// Where the episode stands.
    pub fn status(&self) -> Status {
        if self.pending.is_some() {
            Status::Running
        } else if self.sim.now() < self.plant.horizon {
            Status::Terminated
        } else {
            Status::Truncated
        }
    }

    /// Number of actions of agent `a`.
    pub fn n_actions(&self, a: usize) -> usize {
        if a < self.plant.incoming.len() {
            self.plant.storages.len()
        } else {
            2
        }
    }

    /// Checks an action for the pending agent.
    pub fn check(&self, action: i64) -> Result<u32, String> {
        let Some(pd) = self.pending else {
            return Err("the episode is over: call reset()".into());
        };
        let n = self.n_actions(pd.agent as usize);
        if action < 0 || action as u64 >= n as u64 {
            return Err(format!(
                "action {action} is out of range for agent {} ({n} actions: 0..{})",
                pd.agent,
                n - 1
            ));
        }
        Ok(action as u32)
    }

    /// Answers the pending decision (a checked action) and runs the engine to
    /// the next decision or the end. Returns the throughput completed
    /// meanwhile.
    pub fn act(&mut self, action: u32) -> u64 {
        if let Some(pd) = self.pending {
            self.decided_at[pd.agent as usize] = self.mark;
        }
        self.sim.act(action);
        self.pending = self.sim.next_decision();
        let tp = self.sim.throughput();
        let d = tp - self.mark;
        self.mark = tp;
        d
    }

    /// MODEL.md's reward of agent `a` for its last decision, so far: the
    /// throughput since that decision, scaled; 0 before its first decision.
    pub fn reward_since_decision(&self, a: usize) -> f64 {
        match self.decided_at[a] {
            u64::MAX => 0.0,
            t => REWARD_SCALE * (self.mark - t) as f64,
        }
    }

    /// Whether agent `a` has decided in this episode.
    pub fn has_decided(&self, a: usize) -> bool {
        self.decided_at[a] != u64::MAX
    }

    /// Writes agent `a`'s observation into `out` (`obs_len` numbers).
    pub fn observe(&self, a: usize, out: &mut [f32]) {
        self.sim.observe(a, out);
    }

    /// Asks `policy` for the pending decision, exactly as `Sim::run` does
    /// (same observation rule, the episode's policy stream).
    pub fn decide(&mut self, policy: &mut dyn DispatchPolicy) -> Option<u32> {
        let pd = self.pending?;
        if policy.needs_observation() {
            self.sim.observe(pd.agent as usize, &mut self.obs);
        }
        let d = Decision {
            pending: pd,
            obs: &self.obs,
            view: self.sim.view(),
        };
        Some(policy.decide(&d, &mut self.rng))
    }

    /// The class of the pending agent.
    pub fn pending_class(&self) -> Option<AgentClass> {
        self.pending.map(|p| p.class)
    }
}
