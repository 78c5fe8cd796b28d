//! The paper's heuristics as [`DispatchPolicy`]s (the trait is in [`crate::decision`]),
//! and how to name or load one ([`Heuristic::parse`]). Checkpoints and the
//! words that name them live in [`crate::registry`], above MARL.
//!
//! A policy is asked only on decision events: an incoming point that has just
//! loaded a pallet (choose a storage) or a junction that has just served an
//! empty pallet (0 stay, 1 cross). It sees the observation of MODEL.md and a
//! typed [`View`] of the plant; it never mutates the plant.

use crate::decision::{AgentClass, Decision, DispatchPolicy, View};
use crate::model::plant::Plant;
use crate::rng::Stream;
use rand::Rng;
use serde::{Deserialize, Serialize};
use std::path::Path;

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
                        let own = v.loop_pallets[jn.loop_id as usize];
                        let other = v.loop_pallets[jn.other_loop as usize];
                        u32::from(other < own)
                    }
                }
            }
            AgentClass::Incoming => {
                let own = plant.points[plant.incoming[d.pending.local as usize] as usize].loop_id;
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

fn low(plant: &Plant, own: u32, rng: &mut Stream) -> u32 {
    let set = &plant.loops[own as usize].storages;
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

fn medium(v: &View<'_>, own: u32, c1: f64, c_l: f64) -> u32 {
    let plant = v.plant;
    let ns = plant.storages.len() as u32;
    let passes = |k: u32| v.in_s[k as usize] as f64 <= c1;
    let any = (0..ns).any(passes);
    let keep = |k: u32| !any || passes(k);
    let nl = plant.loops.len();
    let xs: Vec<f64> = (0..nl)
        .filter(|&l| !plant.loops[l].storages.is_empty())
        .map(|l| v.loop_in(l) as f64)
        .collect();
    let xmin = xs.iter().cloned().fold(f64::INFINITY, f64::min);
    let xmax = xs.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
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
        let hops = plant.loop_hops[own as usize * nl + l];
        let cost = norm + c_l * hops as f64;
        if best.is_none_or(|(bc, bh, _)| cost < bc || (cost == bc && hops < bh)) {
            best = Some((cost, hops, l));
        }
    }
    let l = best.map(|b| b.2).unwrap_or(own as usize);
    argmin(
        plant.loops[l].storages.iter().copied().filter(|&k| keep(k)),
        |k| v.in_s[k as usize] as i64,
    )
    .unwrap_or(0)
}

fn high(v: &View<'_>, own: u32, c1: f64, c2: f64, c3: f64) -> u32 {
    let plant = v.plant;
    let ns = plant.storages.len() as u32;
    let same = |k: u32| plant.points[plant.storages[k as usize] as usize].loop_id == own;
    let x_same = v.loop_in(own as usize) as f64;
    let x_other: f64 = (0..plant.loops.len())
        .filter(|&l| l != own as usize)
        .map(|l| v.loop_in(l) as f64)
        .sum();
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
    let in_branch = |k: u32| match branch {
        1 => same(k),
        2 => !same(k),
        _ => true,
    };
    let light = |k: u32| in_branch(k) && v.in_s[k as usize] as f64 <= c3;
    let any_light = (0..ns).any(light);
    if !any_light {
        return argmin((0..ns).filter(|&k| in_branch(k)), |k| {
            v.in_s[k as usize] as i64
        })
        .unwrap_or(0);
    }
    let any_light_same = (0..ns).any(|k| light(k) && same(k));
    let keep = |k: u32| light(k) && (!any_light_same || same(k));
    argmin((0..ns).filter(|&k| keep(k)), |k| {
        v.out_s[k as usize] as i64 - v.in_s[k as usize] as i64
    })
    .unwrap_or(0)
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
}

/// Embedded default constants (`policies/high.ron`).
pub const HIGH_RON: &str = include_str!("../../policies/high.ron");
/// Embedded default constants (`policies/medium.ron`).
pub const MEDIUM_RON: &str = include_str!("../../policies/medium.ron");

impl Heuristic {
    /// Resolves a heuristic word (`random`, `low`, `medium`, `high`, `rule`,
    /// `junction-random`) or a `policies/*.ron` file.
    pub fn parse(word: &str) -> Result<Heuristic, PolicyError> {
        Ok(match word.to_ascii_lowercase().as_str() {
            "random" => Heuristic::Random,
            "low" => Heuristic::Low,
            "medium" => parse_ron(MEDIUM_RON, "policies/medium.ron")?,
            "high" => parse_ron(HIGH_RON, "policies/high.ron")?,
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
pub fn parse_ron(text: &str, file: &str) -> Result<Heuristic, PolicyError> {
    Ok(crate::model::ronfile::parse(text, file)?)
}

/// Writes a heuristic as a policy file.
pub fn to_ron(h: &Heuristic, comment: &str) -> String {
    let body = ron::ser::to_string(h).expect("heuristic serializes");
    format!("// {comment}\n{body}\n")
}
