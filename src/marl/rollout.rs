//! Episodes for training and evaluation.
//!
//! [`collect`] plays one training episode through [`Env`]: each learning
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
use crate::decision::AgentClass;
use crate::decision::{Decision, DispatchPolicy};
use crate::env::Env;
use crate::model::plant::Plant;
use crate::policy::Heuristic;
use crate::rng::{Stream, Streams};
use crate::sim::episode::run_episode;
use rayon::prelude::*;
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
    let mut policies = EpisodePolicies::new(plant, model, assist)?;
    let mut traces = empty_traces(spec, plant.n_agents(), plant.obs_len());
    let mut env = Env::new(plant.clone(), seed);
    let mut rng = Streams::new(seed).policy();
    while let Some(turn) = env.next_turn() {
        let a = turn.agent;
        let learns = spec.learns(turn.class);
        if learns && traces[a].rewards.len() < traces[a].actions.len() {
            traces[a].rewards.push(turn.reward);
        }
        if turn.done {
            continue;
        }
        let Some(pending) = env.pending() else {
            continue;
        };
        let (action, by_actor) = {
            let d = Decision {
                pending,
                obs: env.observation(),
                view: env.view(),
            };
            policies.decide(turn.class, &d, &mut rng)
        };
        if learns {
            let t = &mut traces[a];
            t.obs.extend_from_slice(env.observation());
            t.actions.push(action);
            t.by_actor.push(by_actor);
            t.ticks.push(turn.tick);
        }
        env.step(action)?;
    }
    Ok(TrainingEpisode {
        seed,
        traces,
        throughput: env.throughput(),
    })
}

/// The policies of one training episode, per agent class.
struct EpisodePolicies {
    /// The incoming agents' actor, when incoming agents learn.
    inc_marl: Option<MarlPolicy>,
    /// What drives incoming agents that do not learn.
    inc_fixed: Option<Box<dyn DispatchPolicy>>,
    /// The junctions' actor (hybrid mode only).
    jun_marl: Option<MarlPolicy>,
    /// What drives junctions outside hybrid mode.
    rule: Heuristic,
}

impl EpisodePolicies {
    /// The actors of `model`'s learning classes (each interleaved with its
    /// `assist` assistant), the assistant for incoming agents that do not
    /// learn, the junction rule for junctions that do not.
    fn new(plant: &Arc<Plant>, model: &Arc<MarlModel>, assist: Option<&str>) -> Result<Self> {
        let spec = &model.actors.spec;
        let mut inc_marl = None;
        let mut inc_fixed = None;
        if spec.learns(AgentClass::Incoming) {
            inc_marl = Some(MarlPolicy::new(
                model.clone(),
                plant,
                AgentClass::Incoming,
                true,
                assistant(assist, plant, AgentClass::Incoming)?,
                false,
            )?);
        } else {
            inc_fixed = Some(
                assistant(assist, plant, AgentClass::Incoming)?.ok_or_else(|| {
                    MarlError::Config("incoming agents that do not learn need an assistant")
                })?,
            );
        }
        let jun_marl = if spec.hybrid {
            Some(MarlPolicy::new(
                model.clone(),
                plant,
                AgentClass::Junction,
                true,
                assistant(assist, plant, AgentClass::Junction)?,
                false,
            )?)
        } else {
            None
        };
        Ok(EpisodePolicies {
            inc_marl,
            inc_fixed,
            jun_marl,
            rule: Heuristic::JunctionRule,
        })
    }

    /// The action of an agent of `class`, and whether the actor chose it
    /// (false: an assistant or the rule).
    fn decide(&mut self, class: AgentClass, d: &Decision<'_>, rng: &mut Stream) -> (u32, bool) {
        match (class, self.jun_marl.as_mut()) {
            (AgentClass::Incoming, _) => match (self.inc_marl.as_mut(), self.inc_fixed.as_mut()) {
                (Some(p), _) => {
                    let x = p.decide(d, rng);
                    (x, p.last_by_actor())
                }
                (None, Some(p)) => (p.decide(d, rng), false),
                (None, None) => (0, false),
            },
            (AgentClass::Junction, Some(j)) => {
                let x = j.decide(d, rng);
                (x, j.last_by_actor())
            }
            (AgentClass::Junction, None) => (self.rule.decide(d, rng), false),
        }
    }
}

/// One empty trace per agent, with room reserved for a long episode's
/// decisions where the agent learns.
fn empty_traces(spec: &NetSpec, n: usize, obs_len: usize) -> Vec<AgentTrace> {
    let mut traces = vec![AgentTrace::default(); n];
    for (a, t) in traces.iter_mut().enumerate() {
        let cap = if (a < spec.n_incoming && spec.learns(AgentClass::Incoming)) || spec.hybrid {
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
