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

use super::features::{Features, FI, FJ};
use super::nets::FastActors;
use super::{MappoError, Warm};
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
use std::sync::{Arc, Mutex};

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
    /// Actor input rows: incoming `storages * FI` per decision, junction `FJ`.
    pub rows: Vec<f32>,
    /// The deciding agent's index within the class.
    pub locals: Vec<u32>,
    /// Actions taken.
    pub actions: Vec<u32>,
    /// The critic's global state, `global_len` per decision.
    pub global: Vec<f32>,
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

/// The warm start as it decides: its incoming pick and its junction
/// choice, which the actor reads.
#[derive(Clone)]
enum Decider {
    Heuristic(Heuristic),
    Scorer(Box<Scorer>),
}

impl Decider {
    fn new(plant: &Plant, w: &Warm) -> Result<Decider, MappoError> {
        Ok(match w {
            Warm::Heuristic(h) => Decider::Heuristic(*h),
            Warm::Scorer(s) => Decider::Scorer(Box::new(
                Scorer::new(plant, s.clone(), "warm")
                    .map_err(|e| MappoError::Config(format!("--init: {e}")))?,
            )),
        })
    }

    fn incoming(&mut self, d: &Decision<'_>, rng: &mut Stream) -> u32 {
        match self {
            Decider::Heuristic(h) => h.decide(d, rng),
            Decider::Scorer(s) => s.decide(d, rng),
        }
    }

    fn cross(&mut self, d: &Decision<'_>, rng: &mut Stream) -> bool {
        match self {
            Decider::Heuristic(_) => Heuristic::JunctionRule.decide(d, rng) == 1,
            Decider::Scorer(s) => s.decide(d, rng) == 1,
        }
    }
}

/// The class actor of a MAPPO policy: logits from the shared network,
/// argmax or a sample, and (training) a record of each decision.
pub struct Actor<'a> {
    nets: Arc<FastActors>,
    feats: Features,
    warm: Decider,
    sample: bool,
    record: Option<&'a Mutex<Recording>>,
    h: Vec<f32>,
    rows: Vec<f32>,
    logits: Vec<f32>,
    global: Vec<f32>,
    name: String,
}

impl<'a> Actor<'a> {
    /// An actor over `nets` for `plant`; `warm` is what the actor started
    /// as (its choices are features); `sample` draws actions from the
    /// policy instead of taking the argmax; `record` stores every decision.
    pub fn new(
        plant: &Plant,
        nets: Arc<FastActors>,
        warm: &Warm,
        sample: bool,
        record: Option<&'a Mutex<Recording>>,
    ) -> Result<Actor<'a>, MappoError> {
        let feats = Features::new(plant);
        let ns = feats.storages();
        let warm = Decider::new(plant, warm)?;
        Ok(Actor {
            h: nets.scratch(),
            nets,
            warm,
            sample,
            record,
            rows: vec![0.0; ns.max(1) * FI],
            logits: vec![0.0; ns.max(2)],
            global: vec![0.0; feats.global_len()],
            feats,
            name: format!("mappo({})", if sample { "sampled" } else { "greedy" }),
        })
    }

    fn incoming(&mut self, d: &Decision<'_>, rng: &mut Stream) -> u32 {
        let local = d.pending.local as usize;
        let pick = self.warm.incoming(d, rng);
        let ns = self.feats.storages();
        self.feats
            .incoming_rows(&d.view, local, pick, &mut self.rows[..ns * FI]);
        let mask = self.feats.mask(local);
        let logits = &mut self.logits[..ns];
        self.nets
            .incoming_logits(&self.rows[..ns * FI], mask, &mut self.h, logits);
        if !self.sample {
            return masked_argmax(logits, mask);
        }
        if masked_softmax(logits, mask) {
            sample(logits, mask, rng)
        } else {
            pick
        }
    }

    fn junction(&mut self, d: &Decision<'_>, rng: &mut Stream) -> u32 {
        let v = &d.view;
        let cross = self.warm.cross(d, rng);
        self.feats
            .junction_row(v, d.pending.local as usize, cross, &mut self.rows[..FJ]);
        let z = self.nets.junction_logit(&self.rows[..FJ], &mut self.h);
        if self.sample {
            let p = 1.0 / (1.0 + (-z).exp());
            u32::from(rng.gen::<f32>() < p)
        } else {
            u32::from(z > 0.0)
        }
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
        let a = if junction {
            self.junction(d, rng)
        } else {
            self.incoming(d, rng)
        };
        if let Some(rec) = self.record {
            self.feats
                .global(&d.view, d.obs, Some(d.pending), &mut self.global);
            let width = if junction {
                FJ
            } else {
                self.feats.storages() * FI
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
    warm: &Warm,
    seed: u64,
) -> Result<Recording, MappoError> {
    let rec = Mutex::new(Recording {
        seed,
        ..Recording::default()
    });
    let mut sim = Sim::new(plant.clone(), seed);
    {
        let mut inc = Actor::new(plant, nets.clone(), warm, true, Some(&rec))?;
        let mut jun = Actor::new(plant, nets.clone(), warm, true, Some(&rec))?;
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
    warm: &Warm,
    seeds: &[u64],
    tick: &(dyn Fn() + Sync),
) -> Result<Vec<Recording>, MappoError> {
    seeds
        .par_iter()
        .map(|&s| {
            let r = collect(plant, nets, warm, s);
            tick();
            r
        })
        .collect()
}

/// Throughput of the actors (argmax, or sampled) on each of `seeds`, in
/// seed order, episodes in parallel.
pub fn evaluate(
    plant: &Arc<Plant>,
    nets: &Arc<FastActors>,
    warm: &Warm,
    sample: bool,
    seeds: &[u64],
    tick: &(dyn Fn() + Sync),
) -> Result<Vec<u64>, MappoError> {
    seeds
        .par_iter()
        .map(|&s| {
            let mut inc = Actor::new(plant, nets.clone(), warm, sample, None)?;
            let mut jun = Actor::new(plant, nets.clone(), warm, sample, None)?;
            let t = crate::sim::episode::run_episode(plant, s, &mut inc, &mut jun).throughput;
            tick();
            Ok(t)
        })
        .collect()
}
