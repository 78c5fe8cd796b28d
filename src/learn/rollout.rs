//! Episodes for training and evaluation.
//!
//! [`collect`] plays one training episode on [`drive`]: each learning
//! agent's actor samples its actions (or, with an assistant, the actor takes
//! the agent's even decisions and the frozen assistant its odd ones), and a
//! transition is stored for an agent only on its own decision events, with
//! the reward it earned until its next decision (the last: until the end).
//! Agents of a class that does not learn (junctions outside hybrid mode)
//! follow the junction rule and store nothing. All randomness (sampling, the
//! assistant's) comes from the episode's policy stream, so goods and orders
//! are the same whatever the policies do.
//!
//! [`evaluate`] plays evaluation episodes in parallel and returns their
//! throughputs in seed order.

use super::net::NetSpec;
use super::serve::{assistant_for, MarlModel, MarlPolicy, MarlSpec};
use super::{MarlError, Result};
use crate::decision::{AgentClass, Decision, DispatchPolicy, Pending};
use crate::env::{reward_f32, DecisionMarks};
use crate::model::plant::Plant;
use crate::policy::Heuristic;
use crate::rng::{Stream, Streams};
use crate::sim::engine::Sim;
use crate::sim::episode::run_episode;
use crate::sim::{drive, Hooks};
use rayon::prelude::*;
use std::mem::take;
use std::sync::Arc;

/// One agent's decisions in one episode.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct AgentTrace {
    /// Observations, `obs_len` numbers per decision.
    pub obs: Vec<f32>,
    /// Actions taken.
    pub actions: Vec<u32>,
    /// Reward from each decision to the agent's next one (or the end).
    pub rewards: Vec<f32>,
    /// Whether each action was the actor's (false: the assistant's).
    pub by_actor: Vec<bool>,
    /// Tick of each decision.
    pub ticks: Vec<i64>,
}

impl AgentTrace {
    /// Number of stored transitions.
    pub fn len(&self) -> usize {
        self.actions.len()
    }

    /// No transitions.
    pub fn is_empty(&self) -> bool {
        self.actions.is_empty()
    }
}

/// One training episode.
#[derive(Debug, Clone, PartialEq)]
pub struct TrainingEpisode {
    /// Its seed.
    pub seed: u64,
    /// Transitions per agent (global id; empty for agents that do not learn).
    pub traces: Vec<AgentTrace>,
    /// Plant throughput of the episode.
    pub throughput: u64,
}

/// Plays one training episode on `seed` with sampled actions of `model`,
/// interleaved with `assist` if given.
pub fn collect(
    plant: &Arc<Plant>,
    model: &Arc<MarlModel>,
    assist: Option<&str>,
    seed: u64,
) -> Result<TrainingEpisode> {
    let spec = &model.actors.spec;
    let mut traces = empty_traces(spec, plant.n_agents(), plant.obs_len());
    let mut credit = Credit {
        spec,
        decided_at: DecisionMarks::new(traces.len()),
        // Taken out of the traces (with their reserved room) and put back.
        rewards: traces.iter_mut().map(|t| take(&mut t.rewards)).collect(),
    };
    let mut sim = Sim::new(plant.clone(), seed);
    {
        let (inc, jun) = traces.split_at_mut(plant.incoming.len());
        let mut inc = class_policy(plant, model, assist, AgentClass::Incoming, inc)?;
        let mut jun = class_policy(plant, model, assist, AgentClass::Junction, jun)?;
        let mut rng = Streams::new(seed).policy();
        drive(&mut sim, inc.as_mut(), jun.as_mut(), &mut rng, &mut credit);
    }
    for (t, r) in traces.iter_mut().zip(credit.rewards) {
        t.rewards = r;
    }
    Ok(TrainingEpisode {
        seed,
        traces,
        throughput: sim.throughput(),
    })
}

/// What decides for `class` in a training episode: the class's actor
/// (interleaved with its `assist` assistant), recording into `traces` (the
/// class's agents, by index within the class), if the class learns; else
/// the assistant for incoming agents, the junction rule for junctions.
fn class_policy<'t>(
    plant: &Arc<Plant>,
    model: &Arc<MarlModel>,
    assist: Option<&str>,
    class: AgentClass,
    traces: &'t mut [AgentTrace],
) -> Result<Box<dyn DispatchPolicy + 't>> {
    let learns = model.actors.spec.learns(class);
    if !learns && class == AgentClass::Junction {
        return Ok(Box::new(Heuristic::JunctionRule));
    }
    let helper = assistant(assist, plant, class)?;
    if !learns {
        return helper.ok_or(MarlError::Config(
            "incoming agents that do not learn need an assistant",
        ));
    }
    let actor = MarlPolicy::new(model.clone(), plant, class, true, helper, false)?;
    Ok(Box::new(Learner { actor, traces }))
}

/// A learning class's actor that records each decision it takes: what its
/// agent saw, did, whether the actor or the assistant chose, and when.
struct Learner<'t> {
    actor: MarlPolicy,
    /// One per agent of the class.
    traces: &'t mut [AgentTrace],
}

impl DispatchPolicy for Learner<'_> {
    fn name(&self) -> String {
        self.actor.name()
    }

    /// Always: the observation is recorded, whatever the actor reads.
    fn needs_observation(&self) -> bool {
        true
    }

    fn decide(&mut self, d: &Decision<'_>, rng: &mut Stream) -> u32 {
        let action = self.actor.decide(d, rng);
        let t = &mut self.traces[d.pending.local as usize];
        t.obs.extend_from_slice(d.obs);
        t.actions.push(action);
        t.by_actor.push(self.actor.last_by_actor());
        t.ticks.push(d.pending.tick);
        action
    }
}

/// Rewards, as [`Env`](crate::env::Env)'s turns hand them out: each of a
/// learning agent's decisions earns the plant's completions until the
/// agent's next decision (the last: until the end), in [`reward_f32`].
struct Credit<'a> {
    spec: &'a NetSpec,
    /// Throughput at each agent's last decision.
    decided_at: DecisionMarks,
    /// Per agent.
    rewards: Vec<Vec<f32>>,
}

impl Hooks for Credit<'_> {
    fn answered(&mut self, sim: &Sim, pd: Pending, _: &[f32], action: u32, _: &Stream) -> u32 {
        if self.spec.learns(pd.class) {
            let (a, tp) = (pd.agent as usize, sim.throughput());
            if let Some(c) = self.decided_at.since(a, tp) {
                self.rewards[a].push(reward_f32(c));
            }
            self.decided_at.mark(a, tp);
        }
        action
    }

    fn finished(&mut self, sim: &Sim) {
        let tp = sim.throughput();
        for a in 0..self.decided_at.len() {
            if let Some(c) = self.decided_at.since(a, tp) {
                self.rewards[a].push(reward_f32(c));
            }
        }
    }
}

/// One empty trace per agent, with room reserved for a long episode's
/// decisions where the agent learns.
fn empty_traces(spec: &NetSpec, n: usize, obs_len: usize) -> Vec<AgentTrace> {
    let mut traces = vec![AgentTrace::default(); n];
    for (a, t) in traces.iter_mut().enumerate() {
        let cap = if (a < spec.shape.n_incoming && spec.learns(AgentClass::Incoming)) || spec.hybrid
        {
            4096
        } else {
            0
        };
        t.obs.reserve(cap * obs_len);
        t.actions.reserve(cap);
        t.rewards.reserve(cap);
        t.by_actor.reserve(cap);
        t.ticks.reserve(cap);
    }
    traces
}

/// Throughput of `spec` (junctions: the model's actors or the rule) on each
/// of `seeds`, in seed order, episodes in parallel.
pub fn evaluate(plant: &Arc<Plant>, spec: &MarlSpec, seeds: &[u64]) -> Result<Vec<u64>> {
    seeds
        .par_iter()
        .map(|&s| {
            let mut inc = spec.build(plant, AgentClass::Incoming)?;
            let mut jun = spec.build(plant, AgentClass::Junction)?;
            Ok(run_episode(plant, s, inc.as_mut(), jun.as_mut()).throughput)
        })
        .collect()
}

/// The assistant of one class for a training episode, from the `--assist`
/// word (None: no interleave).
fn assistant(
    word: Option<&str>,
    plant: &Plant,
    class: AgentClass,
) -> Result<Option<Box<dyn DispatchPolicy>>> {
    match word {
        Some(w) => assistant_for(w, plant, class),
        None => Ok(None),
    }
}
