//! The paper's heuristics as [`DispatchPolicy`]s (the trait is in [`crate::decision`]),
//! and how to name or load one ([`Heuristic::parse`]). Checkpoints and the
//! words that name them live in [`crate::registry`], above MARL.
//!
//! A policy is asked only on decision events: an incoming point that has just
//! loaded a pallet (choose a storage) or a junction that has just served an
//! empty pallet (0 stay, 1 cross). It sees the observation of docs/semantics.md and a
//! typed [`View`] of the plant; it never mutates the plant.

use crate::decision::{AgentClass, Decision, DispatchPolicy, View};
use crate::model::plant::{LoopId, Plant};
use crate::rng::Stream;
use rand::Rng;
use serde::{Deserialize, Serialize};
use std::path::Path;
pub use tuned::{Tunable, Tuning};

pub mod scorer;
pub mod tuned;

/// Constants and choice of a heuristic, as stored in `policies/*.ron`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub enum Heuristic {
    /// Uniform over all storages.
    Random,
    /// Uniform over the storages of the incoming point's own loop.
    Low,
    /// Filter In(s) <= c1, keep the loop of least normalised X + c_l per loop
    /// hop, then argmin In(s).
    Medium {
        /// In(s) threshold.
        c1: f64,
        /// Cost per loop hop.
        c_l: f64,
    },
    /// Choose all / same / other loop by X_same vs c1 and X_other vs c2,
    /// filter In(s) <= c3, prefer the own loop, then argmin Out(s) - In(s).
    High {
        /// X_same threshold.
        c1: f64,
        /// X_other threshold.
        c2: f64,
        /// In(s) threshold.
        c3: f64,
    },
    /// Junction rule: send an empty toward the loop (of the two reachable)
    /// that holds fewer pallets; ties stay.
    JunctionRule,
    /// Junction coin flip.
    JunctionRandom,
}

impl Heuristic {
    /// The class this heuristic decides for.
    pub fn class(&self) -> AgentClass {
        match self {
            Heuristic::JunctionRule | Heuristic::JunctionRandom => AgentClass::Junction,
            _ => AgentClass::Incoming,
        }
    }
}

impl DispatchPolicy for Heuristic {
    fn needs_observation(&self) -> bool {
        false
    }

    fn name(&self) -> String {
        match self {
            Heuristic::Random => "random".into(),
            Heuristic::Low => "low".into(),
            Heuristic::Medium { .. } => "medium".into(),
            Heuristic::High { .. } => "high".into(),
            Heuristic::JunctionRule => "rule".into(),
            Heuristic::JunctionRandom => "junction-random".into(),
        }
    }

    fn decide(&mut self, d: &Decision<'_>, rng: &mut Stream) -> u32 {
        let v = &d.view;
        let plant = v.plant;
        match d.pending.class {
            AgentClass::Junction => {
                let jn = &plant.junctions[d.pending.local as usize];
                match self {
                    Heuristic::JunctionRandom => rng.gen_range(0..2),
                    _ => {
                        let own = v.loop_pallets[jn.loop_id.index()];
                        let other = v.loop_pallets[jn.other_loop.index()];
                        u32::from(other < own)
                    }
                }
            }
            AgentClass::Incoming => {
                let own = plant.points[plant.incoming[d.pending.local as usize]].loop_id;
                match *self {
                    Heuristic::Random => rng.gen_range(0..plant.storages.len() as u32),
                    Heuristic::Low => low(plant, own, rng),
                    Heuristic::Medium { c1, c_l } => medium(v, own, c1, c_l),
                    Heuristic::High { c1, c2, c3 } => high(v, own, c1, c2, c3),
                    // A junction rule asked about storages: behave as Random.
                    Heuristic::JunctionRule | Heuristic::JunctionRandom => {
                        rng.gen_range(0..plant.storages.len() as u32)
                    }
                }
            }
        }
    }
}

fn low(plant: &Plant, own: LoopId, rng: &mut Stream) -> u32 {
    let set = &plant.loops[own].storages;
    if set.is_empty() {
        return rng.gen_range(0..plant.storages.len() as u32);
    }
    set[rng.gen_range(0..set.len())]
}

/// argmin of `key` over `set`, ties to the lower storage index.
fn argmin(set: impl Iterator<Item = u32>, key: impl Fn(u32) -> i64) -> Option<u32> {
    let mut best: Option<(i64, u32)> = None;
    for k in set {
        let x = key(k);
        if best.is_none_or(|(bx, bk)| x < bx || (x == bx && k < bk)) {
            best = Some((x, k));
        }
    }
    best.map(|b| b.1)
}

/// Medium. Cost: O(storages + loops), no allocation.
fn medium(v: &View<'_>, own: LoopId, c1: f64, c_l: f64) -> u32 {
    let plant = v.plant;
    let ns = plant.storages.len() as u32;
    let passes = |k: u32| v.in_s[k as usize] as f64 <= c1;
    let any = (0..ns).any(passes);
    let keep = |k: u32| !any || passes(k);
    let nl = plant.loops.len();
    // Normalisation over the loops that hold storages.
    let (mut xmin, mut xmax) = (f64::INFINITY, f64::NEG_INFINITY);
    for l in 0..nl {
        if !plant.loops[l].storages.is_empty() {
            let x = v.loop_in(l) as f64;
            xmin = xmin.min(x);
            xmax = xmax.max(x);
        }
    }
    let mut best: Option<(f64, u32, usize)> = None;
    for l in 0..nl {
        if !plant.loops[l].storages.iter().any(|&k| keep(k)) {
            continue;
        }
        let x = v.loop_in(l) as f64;
        let norm = if xmax > xmin {
            (x - xmin) / (xmax - xmin)
        } else {
            0.0
        };
        let hops = plant.loop_hops[own.index() * nl + l];
        let cost = norm + c_l * hops as f64;
        if best.is_none_or(|(bc, bh, _)| cost < bc || (cost == bc && hops < bh)) {
            best = Some((cost, hops, l));
        }
    }
    let l = best.map(|b| b.2).unwrap_or(own.index());
    argmin(
        plant.loops[l].storages.iter().copied().filter(|&k| keep(k)),
        |k| v.in_s[k as usize] as i64,
    )
    .unwrap_or(0)
}

/// The running argmin of one candidate set: ties to the lower index because
/// storages are offered in increasing order and only a strictly smaller key
/// replaces the best.
#[derive(Clone, Copy)]
struct Best(Option<(i64, u32)>);

impl Best {
    #[inline]
    fn offer(&mut self, k: u32, x: i64) {
        if self.0.is_none_or(|(bx, _)| x < bx) {
            self.0 = Some((x, k));
        }
    }
}

/// High. Cost: one pass over the storages (O(storages + loops)), no
/// allocation.
fn high(v: &View<'_>, own: LoopId, c1: f64, c2: f64, c3: f64) -> u32 {
    let plant = v.plant;
    let x_same_n = v.loop_in(own.index());
    // Every storage is on exactly one loop, so the other loops hold the rest
    // (integer sums, exact in f64).
    let total: u32 = v.in_s.iter().sum();
    let x_same = x_same_n as f64;
    let x_other = (total - x_same_n) as f64;
    // 0 all, 1 same, 2 other. Strict comparisons; equalities fall to all.
    let branch = if x_same < c1 && x_other < c2 {
        0
    } else if x_same < c1 && x_other > c2 {
        1
    } else if x_same > c1 && x_other < c2 {
        2
    } else {
        0
    };
    // One pass for the three candidate sets: the branch's storages by In(s)
    // (used when none is light), the light ones of the own loop and all the
    // light ones by Out(s) - In(s).
    let mut by_in = Best(None);
    let mut light_same = Best(None);
    let mut light_any = Best(None);
    for (k, (&i, &l)) in v.in_s.iter().zip(&plant.storage_loop).enumerate() {
        let k = k as u32;
        let same = l == own;
        let in_branch = match branch {
            1 => same,
            2 => !same,
            _ => true,
        };
        if !in_branch {
            continue;
        }
        by_in.offer(k, i as i64);
        if i as f64 <= c3 {
            let x = v.out_s[k as usize] as i64 - i as i64;
            light_any.offer(k, x);
            if same {
                light_same.offer(k, x);
            }
        }
    }
    let pick = if light_any.0.is_none() {
        by_in
    } else if light_same.0.is_some() {
        light_same
    } else {
        light_any
    };
    pick.0.map_or(0, |b| b.1)
}

/// Why a policy could not be built.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum PolicyError {
    /// Not a known name nor a readable file.
    #[error(
        "unknown policy \"{0}\": use random, low, medium, high, rule, or a policies/*.ron file"
    )]
    Unknown(String),
    /// The file could not be read, or is not a valid policy description.
    #[error(transparent)]
    File(#[from] crate::model::ronfile::RonFileError),
    /// A policy for one class was given where the other was expected.
    #[error("policy \"{name}\" decides for {has:?} agents, but {wanted:?} agents were asked for")]
    WrongClass {
        /// The policy.
        name: String,
        /// Its class.
        has: AgentClass,
        /// The class asked for.
        wanted: AgentClass,
    },
    /// A plant's tuned-constants file holds another heuristic.
    #[error("{file}: expected {want} constants, found {got}")]
    NotTuned {
        /// The file.
        file: String,
        /// The heuristic the file is named for.
        want: &'static str,
        /// What it holds.
        got: String,
    },
}

impl Heuristic {
    /// Resolves a heuristic word (`random`, `low`, `medium`, `high`, `rule`,
    /// `junction-random`) or a policy file, for the plant `plant` names (a
    /// `&Plant`, or a layout name alone): `medium` and `high` take that
    /// plant's tuned constants, found by [`tuned::Search`].
    pub fn parse<'a>(
        word: &str,
        plant: impl Into<tuned::Search<'a>>,
    ) -> Result<Heuristic, PolicyError> {
        if let Some(which) = Tunable::from_word(word) {
            return Ok(plant.into().constants(which)?.0);
        }
        Ok(match word.to_ascii_lowercase().as_str() {
            "random" => Heuristic::Random,
            "low" => Heuristic::Low,
            "rule" | "junction-rule" => Heuristic::JunctionRule,
            "junction-random" => Heuristic::JunctionRandom,
            _ => {
                let path = Path::new(word);
                if !path.exists() {
                    return Err(PolicyError::Unknown(word.to_string()));
                }
                let text = crate::model::ronfile::read(path)?;
                parse_ron(&text, word)?
            }
        })
    }

    /// This heuristic as the policy of agents of `class`. Random doubles as
    /// the junction coin flip when asked for junctions.
    pub fn build(&self, class: AgentClass) -> Result<Box<dyn DispatchPolicy>, PolicyError> {
        let h = match (self, class) {
            (Heuristic::Random, AgentClass::Junction) => Heuristic::JunctionRandom,
            _ => *self,
        };
        if h.class() != class {
            return Err(PolicyError::WrongClass {
                name: h.name(),
                has: h.class(),
                wanted: class,
            });
        }
        Ok(Box::new(h))
    }
}

/// Parses a heuristic description in RON.
pub(crate) fn parse_ron(text: &str, file: &str) -> Result<Heuristic, PolicyError> {
    Ok(crate::model::ronfile::parse(text, file)?)
}

/// Writes a heuristic as a policy file.
pub fn to_ron(h: &Heuristic, comment: &str) -> String {
    let body = ron::ser::to_string(h).expect("heuristic serializes");
    format!("// {comment}\n{body}\n")
}
