//! The best linear rule of `headroom`: a [`LinearRule`] for both agent
//! classes and its cross-entropy search ([`search_linear`]) on training
//! seeds with common random numbers. A rule decides in O(storages) with no
//! allocation; a search costs `iters x population x train_seeds` episodes.

use super::{Base, HeadroomError, TRAIN_SEED_BASE};
use crate::decision::{AgentClass, Decision, DispatchPolicy};
use crate::env::features::junction_row;
use crate::learn::cem::{Cem, CemConfig};
use crate::model::plant::{Plant, Tick};
use crate::progress::Meter;
use crate::resume::Cells;
use crate::rng::Stream;
use crate::sim::episode::run_episode;
use crate::sim::episode::run_grid;
use crate::sim::kpi::Kpis;
use rayon::prelude::*;
use serde::Serialize;
use std::sync::Arc;

/// Names of the weights every storage's score shares, in order.
pub const GLOBAL_FEATURES: [&str; 6] = crate::env::features::INCOMING_FEATURES;

/// Names of the junction weights shared by all junctions, in order.
pub const JUNCTION_FEATURES: [&str; 3] = ["demand_other_minus_own", "x_other", "x_own"];

/// The weights of a [`LinearRule`].
///
/// An incoming agent picks `argmin_s global . f(s) + storage_bias[s]`, with
/// `f(s)` = (In(s), Out(s), travel from the incoming point in units of 10 s,
/// In of the storage's loop, 1 if it is on another loop, pallets on its
/// loop / 100) ([`GLOBAL_FEATURES`]). Junction `j` crosses when
/// `own - other + junction . (demand_other - demand_own, X_other, X_own) >
/// junction_theta[j]`, `own` and `other` being the pallets on the two loops
/// and a loop's demand the sum of Out(s) - In(s) over its storages
/// (retrievals still to get an empty, less the empties put-aways will free
/// there). All zeros at the junctions is the junction rule.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct LinearWeights {
    /// Weights of [`GLOBAL_FEATURES`].
    pub global: Vec<f64>,
    /// One bias per storage.
    pub storage_bias: Vec<f64>,
    /// One crossing threshold per junction.
    pub junction_theta: Vec<f64>,
    /// Weights of [`JUNCTION_FEATURES`].
    pub junction: Vec<f64>,
}

impl LinearWeights {
    /// Number of weights for `plant`.
    pub fn dim(plant: &Plant) -> usize {
        GLOBAL_FEATURES.len()
            + plant.storages.len()
            + plant.junctions.len()
            + JUNCTION_FEATURES.len()
    }

    /// Splits a flat vector (global, biases, thresholds, junction weights).
    pub fn from_flat(plant: &Plant, w: &[f64]) -> Result<LinearWeights, HeadroomError> {
        let want = LinearWeights::dim(plant);
        if w.len() != want {
            return Err(HeadroomError::Weights { want, got: w.len() });
        }
        let (g, rest) = w.split_at(GLOBAL_FEATURES.len());
        let (b, rest) = rest.split_at(plant.storages.len());
        let (t, j) = rest.split_at(plant.junctions.len());
        Ok(LinearWeights {
            global: g.to_vec(),
            storage_bias: b.to_vec(),
            junction_theta: t.to_vec(),
            junction: j.to_vec(),
        })
    }

    /// The flat vector [`LinearWeights::from_flat`] reads.
    pub fn to_flat(&self) -> Vec<f64> {
        let mut v = self.global.clone();
        v.extend(&self.storage_bias);
        v.extend(&self.junction_theta);
        v.extend(&self.junction);
        v
    }

    /// Where the search starts, in High's spirit: argmin Out(s) - In(s),
    /// with a penalty for another loop; the junction rule at the junctions.
    pub fn start(plant: &Plant) -> LinearWeights {
        let mut global = vec![0.0; GLOBAL_FEATURES.len()];
        global[0] = -1.0;
        global[1] = 1.0;
        global[4] = 2.0;
        LinearWeights {
            global,
            storage_bias: vec![0.0; plant.storages.len()],
            junction_theta: vec![0.0; plant.junctions.len()],
            junction: vec![0.0; JUNCTION_FEATURES.len()],
        }
    }

    /// The box the search stays in (flat order). Its ranges set the first
    /// spread (a quarter of each): 1.5 for the shared weights, 0.5 for the
    /// per-storage biases, 10 pallets for the thresholds, 1 for the
    /// junction weights.
    pub fn search_box(plant: &Plant) -> (Vec<f64>, Vec<f64>) {
        let mut half = vec![3.0; GLOBAL_FEATURES.len()];
        half.extend(std::iter::repeat_n(1.0, plant.storages.len()));
        half.extend(std::iter::repeat_n(20.0, plant.junctions.len()));
        half.extend(std::iter::repeat_n(2.0, JUNCTION_FEATURES.len()));
        (half.iter().map(|h| -h).collect(), half)
    }
}

/// A linear dispatching rule for both agent classes (see [`LinearWeights`]).
/// It needs no observation and allocates nothing per decision.
#[derive(Debug, Clone)]
pub struct LinearRule {
    w: LinearWeights,
    /// Scratch: In of each loop at the current decision.
    loop_in: Vec<f64>,
}

impl LinearRule {
    /// A rule with weights `w` for `plant`.
    pub fn new(plant: &Plant, w: LinearWeights) -> Result<LinearRule, HeadroomError> {
        let ok = w.global.len() == GLOBAL_FEATURES.len()
            && w.storage_bias.len() == plant.storages.len()
            && w.junction_theta.len() == plant.junctions.len()
            && w.junction.len() == JUNCTION_FEATURES.len();
        if !ok {
            return Err(HeadroomError::Weights {
                want: LinearWeights::dim(plant),
                got: w.global.len()
                    + w.storage_bias.len()
                    + w.junction_theta.len()
                    + w.junction.len(),
            });
        }
        Ok(LinearRule {
            w,
            loop_in: vec![0.0; plant.loops.len()],
        })
    }

    /// Its weights.
    pub fn weights(&self) -> &LinearWeights {
        &self.w
    }
}

impl DispatchPolicy for LinearRule {
    fn name(&self) -> String {
        "linear".into()
    }

    fn needs_observation(&self) -> bool {
        false
    }

    fn decide(&mut self, d: &Decision<'_>, _rng: &mut Stream) -> u32 {
        let v = &d.view;
        let p = v.plant;
        let w = &self.w;
        match d.pending.class {
            AgentClass::Junction => {
                // The same sums in the same order as before the features
                // were shared with the scorer: headroom's numbers keep their bits.
                let local = d.pending.local as usize;
                let g = junction_row(v, local);
                let x = g[0] + w.junction[0] * g[1] + w.junction[1] * g[2] + w.junction[2] * g[3];
                u32::from(x > w.junction_theta[local])
            }
            AgentClass::Incoming => {
                let ip = &p.points[p.incoming[d.pending.local as usize]];
                for (l, x) in self.loop_in.iter_mut().enumerate() {
                    *x = v.loop_in(l) as f64;
                }
                let g = &w.global;
                let mut best = (f64::INFINITY, 0u32);
                for (k, &point) in p.storages.iter().enumerate() {
                    let pt = &p.points[point];
                    let travel = p.distance(ip.node, pt.node);
                    if travel == Tick::MAX {
                        continue; // unreachable from here: never a choice
                    }
                    let l = pt.loop_id.index();
                    let s = w.storage_bias[k]
                        + g[0] * v.in_s[k] as f64
                        + g[1] * v.out_s[k] as f64
                        + g[2] * travel as f64 / 100.0
                        + g[3] * self.loop_in[l]
                        + g[4] * f64::from(pt.loop_id != ip.loop_id)
                        + g[5] * v.loop_pallets[l] as f64 / 100.0;
                    if s < best.0 {
                        best = (s, k as u32);
                    }
                }
                best.1
            }
        }
    }
}

/// Settings of the linear search.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct SearchConfig {
    /// CEM iterations.
    pub iters: usize,
    /// Candidates per iteration.
    pub population: usize,
    /// Candidates each refit keeps.
    pub elite: usize,
    /// Seed of the candidate draws.
    pub cem_seed: u64,
    /// Training seeds each candidate is scored on.
    pub train_seeds: usize,
    /// First training seed.
    pub train_seed_base: u64,
    /// Search only the incoming weights: the junctions follow the base's
    /// junction heuristic (a coin, say) and the rule's junction weights stay
    /// at zero. Off, the rule decides at the junctions too.
    #[serde(default)]
    pub incoming_only: bool,
}

impl Default for SearchConfig {
    fn default() -> SearchConfig {
        SearchConfig {
            iters: 20,
            population: 32,
            elite: 8,
            cem_seed: 1,
            train_seeds: 20,
            train_seed_base: TRAIN_SEED_BASE,
            incoming_only: false,
        }
    }
}

/// One iteration of the search, in mean throughput on the training seeds.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct IterStat {
    /// Iteration (0-based).
    pub iteration: usize,
    /// The search distribution's mean (candidate 0).
    pub mean_candidate: f64,
    /// Best candidate of the iteration.
    pub best: f64,
    /// Mean over the elite.
    pub elite_mean: f64,
}

/// What the linear search found.
#[derive(Debug, Clone, Serialize)]
pub struct SearchResult {
    /// The training seeds.
    pub train_seeds: Vec<u64>,
    /// The base's mean throughput on them.
    pub base_train_mean: f64,
    /// The best candidate's mean throughput on them.
    pub best_train_mean: f64,
    /// The best candidate of all iterations (ties: the earliest).
    pub weights: LinearWeights,
    /// One row per iteration.
    pub history: Vec<IterStat>,
}

fn mean(xs: &[u64]) -> f64 {
    xs.iter().sum::<u64>() as f64 / xs.len().max(1) as f64
}

pub(super) fn check_search(cfg: &SearchConfig) -> Result<(), HeadroomError> {
    let min = |what, min, got| {
        if got < min {
            Err(HeadroomError::TooSmall { what, min, got })
        } else {
            Ok(())
        }
    };
    min("--iters", 1, cfg.iters)?;
    min("--population", 2, cfg.population)?;
    min("--elite", 1, cfg.elite)?;
    min("--train-seeds", 1, cfg.train_seeds)?;
    if cfg.elite >= cfg.population {
        return Err(HeadroomError::Elite {
            elite: cfg.elite,
            population: cfg.population,
        });
    }
    Ok(())
}

/// One episode of `rule` at the incoming points and, at the junctions,
/// `rule` or (`incoming_only`) the base's junction heuristic.
fn rule_episode(
    plant: &Arc<Plant>,
    rule: &LinearRule,
    base: &Base,
    incoming_only: bool,
    seed: u64,
) -> Kpis {
    let mut i = rule.clone();
    if incoming_only {
        let mut j = base.junction;
        run_episode(plant, seed, &mut i, &mut j)
    } else {
        let mut j = rule.clone();
        run_episode(plant, seed, &mut i, &mut j)
    }
}

/// Throughput of [`rule_episode`] on each seed, in parallel, and whether
/// each episode gridlocked (units `linear/{seed}` of `cells`).
pub(super) fn rule_episodes(
    plant: &Arc<Plant>,
    rule: &LinearRule,
    base: &Base,
    incoming_only: bool,
    seeds: &[u64],
    pb: &dyn Meter,
    cells: &Cells,
) -> Vec<(u64, bool)> {
    seeds
        .par_iter()
        .map(|&s| {
            let r = cells.cell(&format!("linear/{s}"), || {
                let k = rule_episode(plant, rule, base, incoming_only, s);
                (k.throughput, k.gridlock.is_some())
            });
            pb.inc(1);
            r
        })
        .collect()
}

/// Searches linear rules with CEM, each candidate scored by its mean
/// throughput on the training seeds (the same seeds for all, so candidates
/// are compared on common random numbers). `pb` advances by episodes, to
/// `iters * population * train_seeds`. Episodes are units of `cells`
/// (`train/{seed}`, `it{i}/{candidate}/{seed}`): the search asks for the
/// same candidates whatever was logged, so a resumed search replays.
pub fn search_linear(
    plant: &Arc<Plant>,
    base: &Base,
    cfg: &SearchConfig,
    pb: &dyn Meter,
    cells: &Cells,
) -> Result<SearchResult, HeadroomError> {
    check_search(cfg)?;
    let train: Vec<u64> = (0..cfg.train_seeds as u64)
        .map(|i| cfg.train_seed_base + i)
        .collect();
    let base_train: Vec<u64> = train
        .par_iter()
        .map(|&s| cells.cell(&format!("train/{s}"), || base.episode(plant, s).0))
        .collect();
    let (mut lo, mut hi) = LinearWeights::search_box(plant);
    if cfg.incoming_only {
        // A zero-width box pins the unused junction weights at zero.
        let first = GLOBAL_FEATURES.len() + plant.storages.len();
        for d in first..lo.len() {
            (lo[d], hi[d]) = (0.0, 0.0);
        }
    }
    let mut cem = Cem::new(
        lo,
        hi,
        LinearWeights::start(plant).to_flat(),
        CemConfig {
            population: cfg.population,
            elite: cfg.elite,
            seed: cfg.cem_seed,
            ..CemConfig::default()
        },
    );
    let mut best: Option<(f64, Vec<f64>)> = None;
    let mut history = Vec::with_capacity(cfg.iters);
    for it in 0..cfg.iters {
        let cands = cem.ask();
        let rules = cands
            .iter()
            .map(|w| LinearRule::new(plant, LinearWeights::from_flat(plant, w)?))
            .collect::<Result<Vec<_>, _>>()?;
        let idx: Vec<usize> = (0..rules.len()).collect();
        let tp = run_grid(&idx, &train, |&c, seed| {
            let t = cells.cell(&format!("it{it}/{c}/{seed}"), || {
                rule_episode(plant, &rules[c], base, cfg.incoming_only, seed).throughput
            });
            pb.inc(1);
            Ok::<u64, std::convert::Infallible>(t)
        })
        .unwrap_or_else(|e| match e {});
        let score: Vec<f64> = tp.iter().map(|t| mean(t)).collect();
        let loss: Vec<f64> = score.iter().map(|s| -s).collect();
        let mut ranked: Vec<usize> = (0..score.len()).collect();
        ranked.sort_by(|&a, &b| score[b].total_cmp(&score[a]).then(a.cmp(&b)));
        let top = ranked[0];
        if best.as_ref().is_none_or(|(b, _)| score[top] > *b) {
            best = Some((score[top], cands[top].clone()));
        }
        let elite = cfg.elite.min(ranked.len());
        history.push(IterStat {
            iteration: it,
            mean_candidate: score[0],
            best: score[top],
            elite_mean: ranked[..elite].iter().map(|&i| score[i]).sum::<f64>() / elite as f64,
        });
        cem.tell(&cands, &loss);
    }
    let (best_train_mean, w) = best.unwrap_or_else(|| (f64::NAN, cem.state().mean.clone()));
    Ok(SearchResult {
        train_seeds: train,
        base_train_mean: mean(&base_train),
        best_train_mean,
        weights: LinearWeights::from_flat(plant, &w)?,
        history,
    })
}
