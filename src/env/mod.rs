//! The reinforcement-learning environment over the engine (turns, docs/semantics.md's rewards, action masks), for the Python package; the MAPPO trainer's rollouts (on [`crate::sim::drive`]) use its rewards and masks.
//!
//! ```
//! use mhs_des::env::Env;
//! use mhs_des::model::plant::Plant;
//! use std::sync::Arc;
//! let mut env = Env::new(Arc::new(Plant::tiny()), 3);
//! let mut total = 0.0;
//! while let Some(turn) = env.next_turn() {
//!     total += turn.reward;
//!     if !turn.done {
//!         env.step(0u32).unwrap(); // always the first storage / stay
//!     }
//! }
//! assert!(total > 0.0);
//! ```
//!
//! An [`Env`] is one episode stopped at its pending decision. It can be
//! driven two ways, which may not be mixed within an episode:
//!
//! - **Step by step** (the Python AEC, parallel and vector envs):
//!   [`Env::pending`] says whose decision waits, [`Env::observe`] writes any
//!   agent's observation, [`Env::step`] answers and runs the engine to the
//!   next decision, returning the completions meanwhile; [`Env::status`] says
//!   whether the episode ran to its horizon or gridlocked.
//! - **Turn by turn** (shaped like PettingZoo's
//!   agent-environment cycle): [`Env::next_turn`] hands back whose turn it
//!   is, the reward that agent earned since its previous decision and
//!   `done = false`, with the observation and mask in [`Env::observation`]
//!   and [`Env::action_mask`]; the agent answers with [`Env::step`]. When the
//!   episode is over every agent gets one last turn, in id order, with
//!   `done = true` and its reward since its last decision; no action is
//!   expected then, and after the last of those `next_turn` returns `None`.
//!
//! Rewards follow docs/semantics.md: the plant's throughput completed between an
//! agent's decision and its next one (the last one: until the episode ends),
//! times [`REWARD_SCALE`]. An agent's first decision is preceded by reward 0
//! (nothing happened on its account yet), so summed over its turns an
//! agent's rewards are the throughput completed after its first decision.
//!
//! The action mask of an agent is static ([`action_mask`]): an incoming agent
//! may choose every storage it can reach (all of them on a valid layout,
//! which the plant compiler checks), a junction agent may stay or cross.
//!
//! **Observations.** What [`Env::observe`] and [`Env::observation`] hand
//! out is chosen once, with [`Env::with_observation`]
//! ([`Observation`]):
//!
//! - [`Observation::Paper`] (the default): the paper's vector of
//!   docs/semantics.md, `plant.obs_len()` numbers in [0, 1] for every agent
//!   (45 on three_loop): agent id, In per storage, connector loads, Out - In
//!   per storage;
//! - [`Observation::Features`]: what the rule-shaped actors and the MAPPO
//!   recipe's actors read ([`features`]): an incoming agent gets one row of
//!   [`features::NI`] = 6 scaled numbers per storage, flattened
//!   (`storages * 6` numbers: storage k's row at `6k..6k + 6`; zeros for a
//!   storage it cannot reach), a junction the [`features::NJ`] = 4 scaled
//!   numbers of its two loops. The two classes differ in size
//!   ([`Env::obs_len`]; 120 and 4 on three_loop), and every incoming row has
//!   the same meaning on every plant, so one network per class serves any
//!   plant.
//!
//! Either way [`Env::state`] writes the global state for a centralised
//! critic ([`features::Features::global`]: the paper's observation without
//! the agent id, pallets per loop, the time elapsed, who decides;
//! [`Env::state_len`] numbers, 58 on three_loop).
//!
//! Cost: [`Env::step`] is one engine run to the next decision (about 1.5 µs
//! on three_loop) and allocates nothing; [`Env::observe`] is
//! O(storages + junctions) (an incoming agent's features: O(storages x
//! storages per loop)); [`Env::reset`] builds a fresh engine
//! (allocates). [`Env`] is `Send`, so one per worker thread runs episodes in
//! parallel.

pub mod features;

use crate::decision::{AgentClass, DispatchPolicy, Pending, View};
use crate::model::plant::{Plant, Tick};
use crate::rng::{Stream, Streams};
use crate::sim::engine::Sim;
use features::{Features, NJ};
use std::sync::Arc;

/// Rewards are completions times this factor (the paper's 0.01).
pub const REWARD_SCALE: f64 = 0.01;

/// Actions of a junction agent: 0 stay, 1 cross.
pub const JUNCTION_ACTIONS: usize = 2;

/// docs/semantics.md's reward for `completions` pallets completed, in f64 (what the
/// Python environments report).
pub fn reward(completions: u64) -> f64 {
    REWARD_SCALE * completions as f64
}

/// The same reward in f32, as the trainer stores it: rounded the way the
/// trainer always has (an f32 product), so training runs reproduce bit for
/// bit. It can differ from `reward(completions) as f32` in the last bit.
pub fn reward_f32(completions: u64) -> f32 {
    completions as f32 * REWARD_SCALE as f32
}

/// Throughput at each agent's last decision: what the reward of its next
/// one counts from. [`Env`] and the trainer's rollout both credit rewards
/// through it, so they hand out the same rewards.
#[derive(Debug, Clone)]
pub(crate) struct DecisionMarks(Vec<u64>);

impl DecisionMarks {
    /// `n` agents, none decided yet.
    pub(crate) fn new(n: usize) -> DecisionMarks {
        DecisionMarks(vec![u64::MAX; n])
    }

    /// No agent decided yet (a new episode).
    pub(crate) fn clear(&mut self) {
        self.0.fill(u64::MAX);
    }

    /// Agent `a` decided when the throughput was `throughput`.
    pub(crate) fn mark(&mut self, a: usize, throughput: u64) {
        self.0[a] = throughput;
    }

    /// Completions since agent `a`'s last decision, now that the throughput
    /// is `throughput` (None before its first decision).
    pub(crate) fn since(&self, a: usize, throughput: u64) -> Option<u64> {
        match self.0[a] {
            u64::MAX => None,
            t => Some(throughput - t),
        }
    }

    /// Number of agents.
    pub(crate) fn len(&self) -> usize {
        self.0.len()
    }
}

/// Number of actions of `agent` on `plant`: its storages for an incoming
/// agent, [`JUNCTION_ACTIONS`] for a junction.
pub fn n_actions(plant: &Plant, agent: usize) -> usize {
    if agent < plant.incoming.len() {
        plant.storages.len()
    } else {
        JUNCTION_ACTIONS
    }
}

/// The static action mask of `agent` on `plant` (`true`: allowed): for an
/// incoming agent, the storages reachable from its point; for a junction,
/// both outputs.
pub fn action_mask(plant: &Plant, agent: usize) -> Vec<bool> {
    let n_in = plant.incoming.len();
    if agent < n_in {
        let from = plant.points[plant.incoming[agent]].node;
        plant
            .storages
            .iter()
            .map(|&s| plant.distance(from, plant.points[s].node) != Tick::MAX)
            .collect()
    } else {
        vec![true; JUNCTION_ACTIONS]
    }
}

/// Misuse of the environment.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[non_exhaustive]
pub enum EnvError {
    /// `step` was called when no decision is pending: the episode is over.
    #[error("no decision is pending: the episode is over (call reset)")]
    NoTurn,
    /// The action is outside the agent's action space or masked out.
    #[error("action {action} is not allowed for agent {agent} ({n} actions: 0..{})", n.saturating_sub(1))]
    BadAction {
        /// The agent.
        agent: usize,
        /// The action given.
        action: i64,
        /// The agent's number of actions.
        n: usize,
    },
}

/// What an [`Env`]'s agents observe (see the module docs).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub enum Observation {
    /// The paper's vector: `plant.obs_len()` numbers for every agent.
    #[default]
    Paper,
    /// The actors' features: `storages * 6` numbers for an incoming agent,
    /// 4 for a junction.
    Features,
}

impl Observation {
    /// Every option, in the order [`Observation::WORDS`] names them.
    pub const ALL: [Observation; 2] = [Observation::Paper, Observation::Features];

    /// The words [`Observation::parse`] takes.
    pub const WORDS: [&'static str; 2] = ["paper", "features"];

    /// Its word (`paper`, `features`).
    pub fn word(self) -> &'static str {
        match self {
            Observation::Paper => Self::WORDS[0],
            Observation::Features => Self::WORDS[1],
        }
    }

    /// The option named `word`.
    pub fn parse(word: &str) -> Result<Observation, UnknownObservation> {
        Self::ALL
            .into_iter()
            .find(|o| o.word() == word)
            .ok_or_else(|| UnknownObservation(word.to_string()))
    }
}

impl std::str::FromStr for Observation {
    type Err = UnknownObservation;

    fn from_str(s: &str) -> Result<Observation, UnknownObservation> {
        Observation::parse(s)
    }
}

impl std::fmt::Display for Observation {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.word())
    }
}

/// A word that names no [`Observation`].
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("unknown observation {0:?}: the choices are \"paper\" (the paper's vector) and \"features\" (the actors' features)")]
pub struct UnknownObservation(pub String);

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

/// Whose turn it is (the turn-by-turn interface).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Turn {
    /// Global agent id (incoming agents first, then junctions).
    pub agent: usize,
    /// Class of the agent.
    pub class: AgentClass,
    /// Index of the agent within its class.
    pub local: usize,
    /// Reward since the agent's previous decision (0 before its first),
    /// see [`reward_f32`].
    pub reward: f32,
    /// The episode is over: this is the agent's final turn, no action wanted.
    pub done: bool,
    /// Tick of the turn.
    pub tick: Tick,
}

/// Where the turn-by-turn interface stands.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Phase {
    /// Decisions are pending (or the end has not been noticed yet).
    Running,
    /// Final turns: `next` is the agent whose final turn comes next, `shown`
    /// whether it was handed out already.
    Final { next: usize, shown: bool },
    /// Every final turn has been handed out.
    Closed,
}

/// One episode of a plant, stopped at its pending decision.
pub struct Env {
    plant: Arc<Plant>,
    sim: Sim,
    /// The episode's policy stream (what `Sim::run` hands policies).
    rng: Stream,
    seed: u64,
    pending: Option<Pending>,
    /// Throughput when the last step ended (that is, at the pending decision).
    mark: u64,
    /// Throughput at each agent's last decision.
    decided_at: DecisionMarks,
    masks: Vec<Vec<bool>>,
    /// What the agents observe.
    kind: Observation,
    /// The tables behind the features and the global state.
    feats: Features,
    /// Observation of the current turn (filled by `next_turn`).
    obs: Vec<f32>,
    /// The paper's observation `decide` hands a policy.
    ask: Vec<f32>,
    /// The agent whose mask `action_mask` returns.
    cur: usize,
    /// `next_turn` has observed the pending decision already.
    turn_seen: bool,
    phase: Phase,
    /// Record the episodes from the next reset on (event log and segment
    /// samples, for a replay).
    record: bool,
    /// The recorded episode's initial placement (`Sim::segment_contents`
    /// at t = 0); None when it is not recorded.
    initial: Option<Vec<(u32, u32, Tick)>>,
}

impl Env {
    /// An episode of `plant` on `seed`, run to its first decision; the
    /// agents observe the paper's vector.
    pub fn new(plant: Arc<Plant>, seed: u64) -> Env {
        Env::with_observation(plant, seed, Observation::Paper)
    }

    /// An episode of `plant` on `seed`, run to its first decision; the
    /// agents observe `kind`.
    pub fn with_observation(plant: Arc<Plant>, seed: u64, kind: Observation) -> Env {
        let n = plant.n_agents();
        let masks = (0..n).map(|a| action_mask(&plant, a)).collect();
        let feats = Features::new(&plant);
        let longest = match kind {
            Observation::Paper => plant.obs_len(),
            Observation::Features => feats.incoming_len().max(NJ),
        };
        let mut env = Env {
            sim: Sim::new(plant.clone(), seed),
            rng: Streams::new(seed).policy(),
            seed,
            obs: vec![0.0; longest],
            ask: vec![0.0; plant.obs_len()],
            kind,
            feats,
            plant,
            pending: None,
            mark: 0,
            decided_at: DecisionMarks::new(n),
            masks,
            cur: 0,
            turn_seen: false,
            phase: Phase::Running,
            record: false,
            initial: None,
        };
        env.start();
        env
    }

    /// Restarts on `seed` (goods and orders from it) and runs to the first
    /// decision.
    pub fn reset(&mut self, seed: u64) {
        self.sim = Sim::new(self.plant.clone(), seed);
        self.initial = None;
        if self.record {
            self.sim.enable_log();
            self.sim.enable_segment_samples();
            self.initial = Some(self.sim.segment_contents());
        }
        self.rng = Streams::new(seed).policy();
        self.seed = seed;
        self.decided_at.clear();
        self.start();
    }

    fn start(&mut self) {
        self.pending = self.sim.next_decision();
        self.mark = self.sim.throughput();
        self.turn_seen = false;
        self.phase = Phase::Running;
    }

    /// Whether episodes from the next [`Env::reset`] on keep the event log
    /// and segment samples a replay is made of (off by default: an hour of
    /// three_loop logs about 180 000 records).
    pub fn set_record(&mut self, on: bool) {
        self.record = on;
    }

    /// The current episode's pallets at t = 0 (`(segment, pallet, ready)`),
    /// if it is being recorded; its log is `self.sim().log_records()`.
    pub fn initial_placement(&self) -> Option<&[(u32, u32, Tick)]> {
        self.initial.as_deref()
    }

    /// The plant.
    pub fn plant(&self) -> &Arc<Plant> {
        &self.plant
    }

    /// The seed of the episode.
    pub fn seed(&self) -> u64 {
        self.seed
    }

    /// Number of agents.
    pub fn n_agents(&self) -> usize {
        self.masks.len()
    }

    /// Number of actions of `agent` (see [`n_actions`]).
    pub fn n_actions(&self, agent: usize) -> usize {
        self.masks[agent].len()
    }

    /// The static action mask of `agent` (see [`action_mask`]).
    pub fn mask_of(&self, agent: usize) -> &[bool] {
        &self.masks[agent]
    }

    /// The decision waiting for an action (None once the episode is over).
    pub fn pending(&self) -> Option<Pending> {
        self.pending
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

    /// Checks `action` for the pending decision: in range and allowed by the
    /// agent's mask.
    pub fn check(&self, action: impl Into<i64>) -> Result<u32, EnvError> {
        let action = action.into();
        let Some(pd) = self.pending else {
            return Err(EnvError::NoTurn);
        };
        let a = pd.agent as usize;
        let mask = &self.masks[a];
        match usize::try_from(action) {
            Ok(k) if k < mask.len() && mask[k] => Ok(k as u32),
            _ => Err(EnvError::BadAction {
                agent: a,
                action,
                n: mask.len(),
            }),
        }
    }

    /// Answers the pending decision with `action` and runs the engine to the
    /// next decision or the end. Returns the completions meanwhile (every
    /// agent that has decided earns [`reward`] of them).
    pub fn step(&mut self, action: impl Into<i64>) -> Result<u64, EnvError> {
        let action = self.check(action)?;
        if let Some(pd) = self.pending {
            self.decided_at.mark(pd.agent as usize, self.mark);
        }
        self.sim.act(action);
        self.pending = self.sim.next_decision();
        self.turn_seen = false;
        let tp = self.sim.throughput();
        let d = tp - self.mark;
        self.mark = tp;
        Ok(d)
    }

    /// Completions since agent `a`'s last decision (None before its first).
    pub(crate) fn completions_since_decision(&self, a: usize) -> Option<u64> {
        self.decided_at.since(a, self.mark)
    }

    /// docs/semantics.md's reward of agent `a` for its last decision so far (0 before
    /// its first decision), in f64.
    pub fn reward_since_decision(&self, a: usize) -> f64 {
        self.completions_since_decision(a).map_or(0.0, reward)
    }

    /// Whether agent `a` has decided in this episode.
    pub fn has_decided(&self, a: usize) -> bool {
        self.decided_at.since(a, self.mark).is_some()
    }

    /// What the agents observe.
    pub fn observation_kind(&self) -> Observation {
        self.kind
    }

    /// Numbers in agent `a`'s observation: `plant.obs_len()` for every
    /// agent with [`Observation::Paper`] (45 on three_loop); with
    /// [`Observation::Features`] `storages * 6` for an incoming agent (120
    /// on three_loop) and 4 for a junction.
    pub fn obs_len(&self, a: usize) -> usize {
        match self.kind {
            Observation::Paper => self.plant.obs_len(),
            Observation::Features if a < self.feats.incoming() => self.feats.incoming_len(),
            Observation::Features => NJ,
        }
    }

    /// The longest observation of any agent.
    pub fn max_obs_len(&self) -> usize {
        self.obs.len()
    }

    /// Writes agent `a`'s observation into `out` (its first
    /// [`Env::obs_len`]`(a)` numbers; see the module docs).
    pub fn observe(&self, a: usize, out: &mut [f32]) {
        match self.kind {
            Observation::Paper => self.sim.observe(a, out),
            Observation::Features => {
                let v = self.sim.view();
                let n_in = self.feats.incoming();
                if a < n_in {
                    self.feats.incoming_obs(&v, a, out);
                } else {
                    Features::junction_obs(&v, a - n_in, out);
                }
            }
        }
    }

    /// Numbers in the global state ([`Env::state`]; 58 on three_loop).
    pub fn state_len(&self) -> usize {
        self.feats.global_len()
    }

    /// Writes the global state for a centralised critic into `out`
    /// ([`Env::state_len`] numbers, whatever the agents observe): the
    /// paper's observation without the agent id, the pallets on each loop /
    /// 100, the time elapsed / the horizon, and who decides, one-hot (class:
    /// incoming, junction; then the agent), all zero once the episode is
    /// over. It is what the MAPPO recipe's critic reads
    /// ([`features::Features::global`]).
    pub fn state(&self, out: &mut [f32]) {
        self.feats.state(&self.sim, self.pending, out);
    }

    /// Asks `policy` for the pending decision exactly as `Sim::run` does (the
    /// paper's observation only if the policy reads it, the episode's policy
    /// stream). None once the episode is over.
    pub fn decide(&mut self, policy: &mut dyn DispatchPolicy) -> Option<u32> {
        let pd = self.pending?;
        Some(self.sim.ask(policy, pd, &mut self.ask, &mut self.rng))
    }

    /// Typed plant state, for heuristics answering a decision.
    pub fn view(&self) -> View<'_> {
        self.sim.view()
    }

    /// The engine (for KPIs at the end).
    pub fn sim(&self) -> &Sim {
        &self.sim
    }

    /// Plant throughput so far.
    pub fn throughput(&self) -> u64 {
        self.sim.throughput()
    }

    /// Runs to the next turn (the turn-by-turn interface). Calling it again
    /// without [`Env::step`] returns the same turn; after a `done` turn it
    /// moves on to the next agent's final turn. `None` once every final turn
    /// is out.
    pub fn next_turn(&mut self) -> Option<Turn> {
        loop {
            match self.phase {
                Phase::Closed => return None,
                Phase::Running => match self.pending {
                    Some(pd) => {
                        let a = pd.agent as usize;
                        if !self.turn_seen {
                            self.observe_turn(a);
                            self.cur = a;
                            self.turn_seen = true;
                        }
                        return Some(self.turn_of(a, pd.tick, false));
                    }
                    None => {
                        self.phase = Phase::Final {
                            next: 0,
                            shown: false,
                        }
                    }
                },
                Phase::Final { next, shown: true } => {
                    // The previous final turn was seen: move on.
                    self.phase = Phase::Final {
                        next: next + 1,
                        shown: false,
                    };
                }
                Phase::Final { next, shown: false } => {
                    if next >= self.n_agents() {
                        self.phase = Phase::Closed;
                        return None;
                    }
                    self.phase = Phase::Final { next, shown: true };
                    self.observe_turn(next);
                    self.cur = next;
                    return Some(self.turn_of(next, self.sim.now(), true));
                }
            }
        }
    }

    /// Writes agent `a`'s observation as the current turn's.
    fn observe_turn(&mut self, a: usize) {
        let mut obs = std::mem::take(&mut self.obs);
        let n = self.obs_len(a);
        self.observe(a, &mut obs[..n]);
        self.obs = obs;
    }

    /// Observation of the current turn (after [`Env::next_turn`];
    /// [`Env::obs_len`] of its agent).
    pub fn observation(&self) -> &[f32] {
        &self.obs[..self.obs_len(self.cur)]
    }

    /// Action mask of the current turn's agent (after [`Env::next_turn`]).
    pub fn action_mask(&self) -> &[bool] {
        &self.masks[self.cur]
    }

    fn turn_of(&self, agent: usize, tick: Tick, done: bool) -> Turn {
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
            reward: self
                .completions_since_decision(agent)
                .map_or(0.0, reward_f32),
            done,
            tick,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn assert_send<T: Send>() {}

    #[test]
    fn env_is_send() {
        assert_send::<Env>();
    }

    #[test]
    fn one_scale() {
        // The f32 factor the trainer multiplies by is the f32 literal 0.01.
        assert_eq!((REWARD_SCALE as f32).to_bits(), 0.01f32.to_bits());
        assert_eq!(reward(3), 0.01 * 3.0);
        assert_eq!(reward_f32(3), 3.0f32 * 0.01f32);
    }

    #[test]
    fn rewards_sum_to_throughput_after_first_decisions() {
        let plant = Arc::new(Plant::tiny());
        let mut env = Env::new(plant, 5);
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
                env.step(1u32).unwrap();
            }
        }
        assert_eq!(finals, env.n_agents());
        let want = (env.throughput() - first_tp.unwrap()) as f64 * 0.01;
        assert!((sum - want).abs() < 1e-4, "{sum} vs {want}");
        assert_eq!(env.step(0), Err(EnvError::NoTurn));
    }

    #[test]
    fn step_by_step_rewards_match_turns() {
        // The two interfaces agree: per-step completions credited to every
        // agent that has decided add up to each agent's turn rewards.
        let plant = Arc::new(Plant::tiny());
        let mut a = Env::new(plant.clone(), 9);
        let mut b = Env::new(plant, 9);
        let n = a.n_agents();
        let mut acc = vec![0u64; n];
        while let Some(t) = a.next_turn() {
            if t.done {
                break;
            }
            let pd = b.pending().unwrap();
            assert_eq!(pd.agent as usize, t.agent);
            if b.has_decided(t.agent) {
                assert_eq!(reward_f32(acc[t.agent]), t.reward);
            }
            acc[t.agent] = 0;
            let d = b.step(0).unwrap();
            for (i, x) in acc.iter_mut().enumerate() {
                if b.has_decided(i) {
                    *x += d;
                }
            }
            a.step(0).unwrap();
        }
        assert_eq!(b.pending(), None);
        for (i, &x) in acc.iter().enumerate() {
            assert_eq!(b.completions_since_decision(i).unwrap_or(0), x);
        }
    }

    #[test]
    fn observation_words() {
        for o in Observation::ALL {
            assert_eq!(Observation::parse(o.word()), Ok(o));
            assert_eq!(o.to_string().parse::<Observation>(), Ok(o));
        }
        assert_eq!(Observation::default(), Observation::Paper);
        let e = Observation::parse("papers").unwrap_err().to_string();
        assert!(e.contains("\"papers\"") && e.contains("paper") && e.contains("features"));
    }

    /// Runs `env` to its `n`-th decision with alternating actions.
    fn run_to(env: &mut Env, n: usize) {
        for i in 0..n {
            let a = env.pending().unwrap().agent as usize;
            let k = (0..env.n_actions(a))
                .filter(|&k| env.mask_of(a)[k])
                .nth(i % 2)
                .unwrap_or(0);
            env.step(k as u32).unwrap();
        }
    }

    #[test]
    fn features_are_the_scorer_rows_of_the_plant_at_a_decision() {
        use features::{incoming_row, junction_row, INCOMING_SCALE, JUNCTION_SCALE, NI};
        let plant = Arc::new(Plant::three_loop());
        let mut env = Env::with_observation(plant.clone(), 4, Observation::Features);
        let mut paper = Env::new(plant.clone(), 4);
        assert_eq!(env.observation_kind(), Observation::Features);
        let (ns, n_in) = (plant.storages.len(), plant.incoming.len());
        assert_eq!(
            (env.obs_len(0), env.obs_len(n_in), env.max_obs_len()),
            (ns * NI, 4, ns * NI)
        );
        assert_eq!((paper.obs_len(0), paper.obs_len(n_in)), (45, 45));
        let mut out = vec![f32::NAN; ns * NI];
        for step in 0..40 {
            run_to(&mut env, 25);
            run_to(&mut paper, 25);
            let v = env.view();
            // Both agents of both classes, deciding or not.
            for a in 0..env.n_agents() {
                out.fill(f32::NAN);
                env.observe(a, &mut out);
                let n = env.obs_len(a);
                assert!(out[n..].iter().all(|x| x.is_nan()), "wrote past obs_len");
                if a >= n_in {
                    let g = junction_row(&v, a - n_in);
                    for i in 0..4 {
                        assert_eq!(out[i], (g[i] * JUNCTION_SCALE[i]) as f32);
                    }
                    continue;
                }
                let from = &plant.points[plant.incoming[a]];
                for k in 0..ns {
                    let row = &out[k * NI..(k + 1) * NI];
                    let to = &plant.points[plant.storages[k]];
                    let travel = plant.distance(from.node, to.node);
                    assert_eq!(travel != Tick::MAX, env.mask_of(a)[k]);
                    if travel == Tick::MAX {
                        assert!(row.iter().all(|&x| x == 0.0));
                        continue;
                    }
                    let x = v.loop_in(to.loop_id.index()) as f64;
                    let f = incoming_row(&v, k, x, travel, to.loop_id != from.loop_id);
                    for i in 0..NI {
                        assert_eq!(
                            row[i],
                            (f[i] * INCOMING_SCALE[i]) as f32,
                            "step {step} agent {a} storage {k}"
                        );
                    }
                    assert_eq!(row[0], v.in_s[k] as f32 * 0.25);
                    assert_eq!(row[1], v.out_s[k] as f32 * 0.25);
                }
            }
            // The option changes what is observed, not the episode.
            assert_eq!(env.pending(), paper.pending());
            assert_eq!(env.throughput(), paper.throughput());
            let mut s = vec![0.0; env.state_len()];
            let mut t = vec![1.0; paper.state_len()];
            env.state(&mut s);
            paper.state(&mut t);
            assert_eq!(s, t);
        }
    }

    /// A policy that reads the paper's observation and stays.
    struct ReadsPaper;

    impl DispatchPolicy for ReadsPaper {
        fn name(&self) -> String {
            "reads-paper".into()
        }

        fn needs_observation(&self) -> bool {
            true
        }

        fn decide(&mut self, d: &crate::decision::Decision<'_>, _: &mut Stream) -> u32 {
            assert_eq!(d.obs.len(), d.view.plant.obs_len());
            0
        }
    }

    #[test]
    fn turns_hand_out_each_class_its_own_length() {
        let plant = Arc::new(Plant::three_loop());
        let mut env = Env::with_observation(plant.clone(), 2, Observation::Features);
        let mut seen = [false; 2];
        let mut out = vec![0.0; env.max_obs_len()];
        for _ in 0..200 {
            let t = env.next_turn().unwrap();
            let n = env.obs_len(t.agent);
            assert_eq!(env.observation().len(), n);
            env.observe(t.agent, &mut out);
            assert_eq!(env.observation(), &out[..n]);
            seen[usize::from(t.class == AgentClass::Junction)] = true;
            // Asking a heuristic leaves the turn's observation alone.
            let a = env.decide(&mut ReadsPaper).unwrap();
            assert_eq!(env.observation(), &out[..n]);
            env.step(a).unwrap();
        }
        assert_eq!(seen, [true, true]);
    }

    #[test]
    fn the_state_is_the_paper_observation_pallets_time_and_who() {
        let plant = Arc::new(Plant::three_loop());
        let mut env = Env::new(plant.clone(), 7);
        let (na, nl) = (plant.n_agents(), plant.loops.len());
        let len = plant.obs_len() - 1 + nl + 1 + 2 + na;
        assert_eq!(env.state_len(), len);
        assert_eq!(len, 58);
        let mut obs = vec![0.0; plant.obs_len()];
        let mut s = vec![f32::NAN; len];
        for _ in 0..30 {
            run_to(&mut env, 37);
            let pd = env.pending().unwrap();
            env.state(&mut s);
            env.observe(pd.agent as usize, &mut obs);
            let n = plant.obs_len() - 1;
            assert_eq!(&s[..n], &obs[1..]);
            let v = env.view();
            for l in 0..nl {
                assert_eq!(s[n + l], v.loop_pallets[l] as f32 / 100.0);
            }
            assert_eq!(s[n + nl], v.tick as f32 / plant.horizon as f32);
            let who = &s[n + nl + 1..];
            let junction = pd.class == AgentClass::Junction;
            assert_eq!(who[..2], [f32::from(!junction), f32::from(junction)]);
            let mut one = vec![0.0; na];
            one[pd.agent as usize] = 1.0;
            assert_eq!(&who[2..], &one[..]);
        }
        // At the end nobody decides.
        while env.pending().is_some() {
            env.step(0).unwrap();
        }
        env.state(&mut s);
        assert!(s[len - 2 - na..].iter().all(|&x| x == 0.0));
        assert_eq!(s[len - 3 - na], 1.0, "the whole horizon has elapsed");
    }

    #[test]
    fn bad_actions_are_typed() {
        let mut env = Env::new(Arc::new(Plant::tiny()), 1);
        let a = env.pending().unwrap().agent as usize;
        let n = env.n_actions(a);
        assert_eq!(
            env.step(-1),
            Err(EnvError::BadAction {
                agent: a,
                action: -1,
                n
            })
        );
        assert!(matches!(
            env.step(n as i64),
            Err(EnvError::BadAction { .. })
        ));
        assert!(env.step(0).is_ok());
    }
}
