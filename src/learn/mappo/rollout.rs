//! Episodes of the MAPPO actors on [`drive`]: training episodes that record
//! every decision in time order, and evaluation episodes.
//!
//! Both classes decide through one [`Actor`] each; a recording actor and the
//! `Clock` hook write into one [`Recording`] behind a mutex (uncontended:
//! one episode runs on one thread), so the decisions of every agent land in
//! one sequence in the order the plant saw them. That sequence is what the
//! returns run along (`ppo`): the plant's completions between one decision
//! and the next, whoever decides, so no agent's return depends on how
//! often it decides.

use super::features::Features;
use super::nets::FastActors;
use super::{Learn, MappoError, Warm};
use crate::decision::{AgentClass, Decision, DispatchPolicy, Pending};
use crate::learn::fast::{masked_argmax, masked_softmax, sample};
use crate::model::plant::{Plant, Tick};
use crate::policy::scorer::Scorer;
use crate::policy::Heuristic;
use crate::rng::{Stream, Streams};
use crate::sim::engine::Sim;
use crate::sim::{drive, Hooks};
use rand::Rng;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::sync::{Arc, Mutex};

/// How the kept actors act.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Serve {
    /// The most probable action.
    Greedy,
    /// A sample of the policy (from the episode's policy stream).
    Sampled,
    /// The most probable action at the incoming points, a sample at the
    /// junctions: every junction shares one actor, and such agents can do
    /// best with a mixed strategy (on paper.ron a coin at every junction is
    /// 1.7 % above the junction rule) while a storage is best picked.
    Junctions,
}

impl Serve {
    /// Whether the incoming and the junction actions are sampled.
    pub fn sampled(self) -> (bool, bool) {
        match self {
            Serve::Greedy => (false, false),
            Serve::Sampled => (true, true),
            Serve::Junctions => (false, true),
        }
    }

    /// Whether `class`'s actions are sampled.
    pub fn samples(self, class: AgentClass) -> bool {
        let (incoming, junction) = self.sampled();
        match class {
            AgentClass::Incoming => incoming,
            AgentClass::Junction => junction,
        }
    }

    /// Its name in reports.
    pub fn word(self) -> &'static str {
        match self {
            Serve::Greedy => "greedy",
            Serve::Sampled => "sampled",
            Serve::Junctions => "greedy, junctions sampled",
        }
    }
}

/// One decision of an episode, in time order.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Step {
    /// When.
    pub tick: Tick,
    /// The plant's completions so far.
    pub completions: u64,
    /// A junction's decision (else an incoming agent's).
    pub junction: bool,
    /// Its index in its class's [`Samples`].
    pub index: u32,
}

/// One class's decisions of an episode, in time order.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Samples {
    /// Actor input rows: incoming `storages * fi` per decision, junction `fj`.
    pub rows: Vec<f32>,
    /// The deciding agent's index within the class.
    pub locals: Vec<u32>,
    /// Actions taken.
    pub actions: Vec<u32>,
    /// The critic's global state, `global_len` per decision.
    pub global: Vec<f32>,
    /// Whether the actor chose it (else its assistant or its class's rule:
    /// part of the plant the returns run through, not trained on).
    pub own: Vec<bool>,
}

impl Samples {
    /// Decisions stored.
    pub fn len(&self) -> usize {
        self.actions.len()
    }

    /// None stored.
    pub fn is_empty(&self) -> bool {
        self.actions.is_empty()
    }
}

/// One training episode.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Recording {
    /// Its seed.
    pub seed: u64,
    /// Every decision in time order.
    pub steps: Vec<Step>,
    /// The incoming agents' decisions.
    pub incoming: Samples,
    /// The junctions' decisions.
    pub junction: Samples,
    /// The tick the episode ended at.
    pub end_tick: Tick,
    /// Its throughput.
    pub throughput: u64,
    /// The global state at the end (no agent deciding): the bootstrap.
    pub end_global: Vec<f32>,
}

/// Who takes a learning agent's odd decisions (`assist`): in training,
/// and in an assisted evaluation.
#[derive(Clone)]
pub enum Assistant {
    /// A heuristic at the incoming points, the junction rule at junctions.
    Heuristic(Heuristic),
    /// Another MAPPO run's actors as its checkpoint serves them (MARL*).
    Actors {
        /// Their weights.
        nets: Arc<FastActors>,
        /// How they play (never assisted themselves).
        play: Box<Play>,
        /// How its checkpoint serves them.
        serve: Serve,
    },
}

impl Assistant {
    /// The assistant of `class` in one episode.
    fn build(
        &self,
        plant: &Plant,
        class: AgentClass,
    ) -> Result<Box<dyn DispatchPolicy>, MappoError> {
        Ok(match (self, class) {
            (Assistant::Heuristic(h), AgentClass::Incoming) => Box::new(*h),
            (Assistant::Heuristic(_), AgentClass::Junction) => Box::new(Heuristic::JunctionRule),
            (Assistant::Actors { nets, play, serve }, class) => Box::new(Actor::new(
                plant,
                nets.clone(),
                play,
                serve.samples(class),
                false,
                None,
            )?),
        })
    }
}

/// How a set of actors plays: what they start as (whose choices they
/// read), which classes decide, and who assists them.
#[derive(Clone)]
pub struct Play {
    /// The warm start.
    pub warm: Warm,
    /// Which classes' actors decide (the other follows the junction rule).
    pub learn: Learn,
    /// The assistant, if any.
    pub assist: Option<Assistant>,
}

impl Play {
    /// Actors that start as `warm`, both classes learning, unassisted.
    pub fn plain(warm: Warm) -> Play {
        Play {
            warm,
            learn: Learn::Both,
            assist: None,
        }
    }
}

/// The warm start as it decides: its incoming pick and its junction
/// choice, which the actor reads.
#[derive(Clone)]
enum Decider {
    None,
    Heuristic(Heuristic),
    Scorer(Box<Scorer>),
}

impl Decider {
    fn new(plant: &Plant, w: &Warm) -> Result<Decider, MappoError> {
        Ok(match w {
            Warm::None => Decider::None,
            Warm::Heuristic(h) => Decider::Heuristic(*h),
            Warm::Scorer(s) => Decider::Scorer(Box::new(
                Scorer::new(plant, s.clone(), "warm")
                    .map_err(|e| MappoError::Config(format!("--init: {e}")))?,
            )),
        })
    }

    fn incoming(&mut self, d: &Decision<'_>, rng: &mut Stream) -> u32 {
        match self {
            Decider::None => u32::MAX,
            Decider::Heuristic(h) => h.decide(d, rng),
            Decider::Scorer(s) => s.decide(d, rng),
        }
    }

    /// `+1` cross, `-1` stay, `0` for no warm start.
    fn sign(&mut self, d: &Decision<'_>, rng: &mut Stream) -> f32 {
        let cross = match self {
            Decider::None => return 0.0,
            Decider::Heuristic(_) => Heuristic::JunctionRule.decide(d, rng) == 1,
            Decider::Scorer(s) => s.decide(d, rng) == 1,
        };
        if cross {
            1.0
        } else {
            -1.0
        }
    }
}

/// The class actor of a MAPPO policy: logits from the shared network,
/// argmax or a sample, the assistant on each agent's odd decisions where
/// it assists, the junction rule where the class does not learn, and
/// (training) a record of each decision.
pub struct Actor<'a> {
    nets: Arc<FastActors>,
    feats: Features,
    warm: Decider,
    learn: Learn,
    /// Per class (incoming, junction), where it assists.
    helpers: [Option<Box<dyn DispatchPolicy>>; 2],
    /// Decisions so far per class and agent (whose turn it is).
    turns: [Vec<u32>; 2],
    sample: bool,
    record: Option<&'a Mutex<Recording>>,
    h: Vec<f32>,
    rows: Vec<f32>,
    logits: Vec<f32>,
    global: Vec<f32>,
    name: String,
}

impl<'a> Actor<'a> {
    /// An actor over `nets` for `plant`, playing as `play` says (with its
    /// assistant only if `assisted`); `sample` draws actions from the
    /// policy instead of taking the argmax; `record` stores every decision.
    pub fn new(
        plant: &Plant,
        nets: Arc<FastActors>,
        play: &Play,
        sample: bool,
        assisted: bool,
        record: Option<&'a Mutex<Recording>>,
    ) -> Result<Actor<'a>, MappoError> {
        let feats = Features::with_facts(plant, nets.facts());
        let ns = feats.storages();
        let warm = Decider::new(plant, &play.warm)?;
        let mut helpers: [Option<Box<dyn DispatchPolicy>>; 2] = [None, None];
        if let (true, Some(a)) = (assisted, &play.assist) {
            for (k, class) in [AgentClass::Incoming, AgentClass::Junction]
                .into_iter()
                .enumerate()
            {
                helpers[k] = Some(a.build(plant, class)?);
            }
        }
        let mode = if sample { "sampled" } else { "greedy" };
        Ok(Actor {
            h: nets.scratch(),
            nets,
            warm,
            learn: play.learn,
            name: format!(
                "mappo({mode}{})",
                if helpers[0].is_some() {
                    ", assisted"
                } else {
                    ""
                }
            ),
            helpers,
            turns: Default::default(),
            sample,
            record,
            rows: vec![0.0; (ns.max(1) * feats.fi()).max(feats.fj())],
            logits: vec![0.0; ns.max(2)],
            global: vec![0.0; feats.global_len()],
            feats,
        })
    }

    /// The incoming rows into `self.rows`; the warm start's pick.
    fn incoming_rows(&mut self, d: &Decision<'_>, rng: &mut Stream) -> u32 {
        let local = d.pending.local as usize;
        let pick = self.warm.incoming(d, rng);
        let ns = self.feats.storages();
        self.feats
            .incoming_rows(&d.view, local, pick, &mut self.rows[..ns * self.feats.fi()]);
        pick
    }

    fn incoming(&mut self, d: &Decision<'_>, pick: u32, rng: &mut Stream) -> u32 {
        let local = d.pending.local as usize;
        let ns = self.feats.storages();
        let mask = self.feats.mask(local);
        let logits = &mut self.logits[..ns];
        self.nets.incoming_logits(
            &self.rows[..ns * self.feats.fi()],
            mask,
            &mut self.h,
            logits,
        );
        if !self.sample {
            return masked_argmax(logits, mask);
        }
        if masked_softmax(logits, mask) {
            sample(logits, mask, rng)
        } else if pick != u32::MAX {
            pick
        } else {
            masked_argmax(logits, mask)
        }
    }

    fn junction(&mut self, local: usize, rng: &mut Stream) -> u32 {
        let z = self
            .nets
            .junction_logit(&self.rows[..self.feats.fj()], local, &mut self.h);
        if self.sample {
            let p = 1.0 / (1.0 + (-z).exp());
            u32::from(rng.gen::<f32>() < p)
        } else {
            u32::from(z > 0.0)
        }
    }

    /// Whether this decision is the assistant's: each learning agent's
    /// odd decisions (its second, fourth, ...), where one assists.
    fn helper_turn(&mut self, c: usize, local: usize) -> bool {
        if self.helpers[c].is_none() {
            return false;
        }
        let t = &mut self.turns[c];
        if t.len() <= local {
            t.resize(local + 1, 0);
        }
        t[local] += 1;
        t[local].is_multiple_of(2)
    }

    /// The action, and whether the actor chose it (else its assistant or
    /// its class's rule).
    fn choose(&mut self, d: &Decision<'_>, rng: &mut Stream) -> (u32, bool) {
        let class = d.pending.class;
        let c = usize::from(class == AgentClass::Junction);
        let local = d.pending.local as usize;
        if class == AgentClass::Junction {
            let sign = self.warm.sign(d, rng);
            self.feats
                .junction_row(&d.view, local, sign, &mut self.rows[..self.feats.fj()]);
        }
        let pick = match class {
            AgentClass::Incoming => self.incoming_rows(d, rng),
            AgentClass::Junction => 0,
        };
        if !self.learn.learns(class) {
            return (Heuristic::JunctionRule.decide(d, rng), false);
        }
        if self.helper_turn(c, local) {
            if let Some(h) = self.helpers[c].as_mut() {
                return (h.decide(d, rng), false);
            }
        }
        let a = match class {
            AgentClass::Incoming => self.incoming(d, pick, rng),
            AgentClass::Junction => self.junction(local, rng),
        };
        (a, true)
    }
}

impl DispatchPolicy for Actor<'_> {
    fn name(&self) -> String {
        self.name.clone()
    }

    /// Only a recording actor reads the observation (the critic's state).
    fn needs_observation(&self) -> bool {
        self.record.is_some()
    }

    fn decide(&mut self, d: &Decision<'_>, rng: &mut Stream) -> u32 {
        let junction = d.pending.class == AgentClass::Junction;
        let (a, own) = self.choose(d, rng);
        if let Some(rec) = self.record {
            self.feats
                .global(&d.view, d.obs, Some(d.pending), &mut self.global);
            let width = if junction {
                self.feats.fj()
            } else {
                self.feats.storages() * self.feats.fi()
            };
            let mut r = rec.lock().unwrap_or_else(|e| e.into_inner());
            let s = if junction {
                &mut r.junction
            } else {
                &mut r.incoming
            };
            s.rows.extend_from_slice(&self.rows[..width]);
            s.locals.push(d.pending.local);
            s.actions.push(a);
            s.own.push(own);
            s.global.extend_from_slice(&self.global);
        }
        a
    }
}

/// The hook that puts each decision into the time-ordered sequence and
/// takes the state at the end.
struct Clock<'a> {
    rec: &'a Mutex<Recording>,
    feats: Features,
    obs: Vec<f32>,
}

impl Hooks for Clock<'_> {
    fn answered(&mut self, sim: &Sim, pd: Pending, _: &[f32], action: u32, _: &Stream) -> u32 {
        let mut r = self.rec.lock().unwrap_or_else(|e| e.into_inner());
        let junction = pd.class == AgentClass::Junction;
        let n = if junction {
            r.junction.len()
        } else {
            r.incoming.len()
        };
        r.steps.push(Step {
            tick: pd.tick,
            completions: sim.throughput(),
            junction,
            index: n.saturating_sub(1) as u32,
        });
        action
    }

    fn finished(&mut self, sim: &Sim) {
        sim.observe(0, &mut self.obs);
        let mut g = vec![0.0; self.feats.global_len()];
        self.feats.global(&sim.view(), &self.obs, None, &mut g);
        let mut r = self.rec.lock().unwrap_or_else(|e| e.into_inner());
        r.end_tick = sim.now();
        r.throughput = sim.throughput();
        r.end_global = g;
    }
}

/// Plays one training episode on `seed`, both classes sampling from
/// `nets`, and returns its record.
pub fn collect(
    plant: &Arc<Plant>,
    nets: &Arc<FastActors>,
    play: &Play,
    seed: u64,
) -> Result<Recording, MappoError> {
    let rec = Mutex::new(Recording {
        seed,
        ..Recording::default()
    });
    let mut sim = Sim::new(plant.clone(), seed);
    {
        let mut inc = Actor::new(plant, nets.clone(), play, true, true, Some(&rec))?;
        let mut jun = Actor::new(plant, nets.clone(), play, true, true, Some(&rec))?;
        let mut clock = Clock {
            rec: &rec,
            feats: Features::new(plant),
            obs: vec![0.0; plant.obs_len()],
        };
        let mut rng = Streams::new(seed).policy();
        drive(&mut sim, &mut inc, &mut jun, &mut rng, &mut clock);
    }
    Ok(rec.into_inner().unwrap_or_else(|e| e.into_inner()))
}

/// Training episodes on `seeds`, in parallel, in seed order.
pub fn collect_all(
    plant: &Arc<Plant>,
    nets: &Arc<FastActors>,
    play: &Play,
    seeds: &[u64],
    tick: &(dyn Fn() + Sync),
) -> Result<Vec<Recording>, MappoError> {
    seeds
        .par_iter()
        .map(|&s| {
            let r = collect(plant, nets, play, s);
            tick();
            r
        })
        .collect()
}

/// Throughput of the actors (served as `serve`; with their assistant if
/// `assisted`) on each of `seeds`, in seed order, episodes in parallel.
pub fn evaluate(
    plant: &Arc<Plant>,
    nets: &Arc<FastActors>,
    play: &Play,
    (serve, assisted): (Serve, bool),
    seeds: &[u64],
    tick: &(dyn Fn() + Sync),
) -> Result<Vec<u64>, MappoError> {
    seeds
        .par_iter()
        .map(|&s| {
            let (si, sj) = serve.sampled();
            let mut inc = Actor::new(plant, nets.clone(), play, si, assisted, None)?;
            let mut jun = Actor::new(plant, nets.clone(), play, sj, assisted, None)?;
            let t = crate::sim::episode::run_episode(plant, s, &mut inc, &mut jun).throughput;
            tick();
            Ok(t)
        })
        .collect()
}
