//! How much room does a plant leave above a base policy? Two numbers to look
//! at before investing in a learned dispatcher (`mhs-des headroom`):
//!
//! 1. **The clairvoyant rollout bound** ([`bound_episode`]). At every incoming
//!    decision the plant is forked (a [`Sim`](crate::sim::engine::Sim)
//!    clone carries the episode's random streams, so every fork meets the
//!    same future goods and orders),
//!    the base policy's own choice and the `k` other storages of lowest In(s)
//!    are each played `look` seconds ahead under the base policy, and the
//!    best is kept (ties: the base's). The rule sees the future. It is a
//!    probe of what one decision is worth, not a ceiling: a policy that
//!    deviates from the base at every decision can gain more than these
//!    single steps (`docs/headroom.md`, "A bound it is not"). With
//!    [`BoundConfig::futures`] the forks meet fresh random futures instead:
//!    a rule that knows the state but not what is coming.
//! 2. **The best linear rule found by direct search** ([`search_linear`]): a
//!    cross-entropy search ([`Cem`](crate::learn::cem::Cem)) over the weights of a [`LinearRule`],
//!    scored on training seeds with common random numbers, then evaluated on
//!    the held-out seeds. A realisable improvement, not a bound: if a linear
//!    scoring rule already beats the base, the base is not the ceiling.
//!
//! Both are compared with the base on the same held-out seeds, seed by seed
//! ([`paired`]). Everything is deterministic for its arguments: episodes run
//! in parallel on rayon's pool, and results are gathered in seed order.
//!
//! # Rollouts and the bound
//! A rollout continues the base policy with a copy of the episode's policy
//! stream taken right after the base decided, so it replays exactly what the
//! base would have done from there. Then, with `look` at least the episode's
//! horizon, each kept choice's rollout value is the base's value from the
//! next decision, and the rule can never end below the base on any seed
//! (the rollout improvement property of a sequentially consistent base).
//! With a shorter `look` the forks are compared on a cut-off horizon and a
//! seed may end below the base; the bound is then a heuristic probe, still
//! clairvoyant over `look`. With `k = 0` the rule is the base, exactly.

use crate::decision::{AgentClass, DispatchPolicy};
use crate::model::plant::Plant;
use crate::policy::{Heuristic, PolicyError};
use crate::progress::Meter;
use crate::registry::{PolicySpec, RegistryError};
use crate::resume::Cells;
use crate::sim::episode::run_episode;
use crate::stats::{paired, quantile, Paired};
use linear::{check_search, rule_episodes};
use rayon::prelude::*;
use serde::Serialize;
use std::sync::Arc;

mod bound;
mod linear;

pub use bound::{bound_episode, BoundConfig, TeacherRow};
pub use linear::{
    search_linear, IterStat, LinearRule, LinearWeights, SearchConfig, SearchResult,
    GLOBAL_FEATURES, JUNCTION_FEATURES,
};

/// First training seed of the linear search (the tuning seeds, away from
/// the held-out evaluation seeds).
pub const TRAIN_SEED_BASE: u64 = crate::study::tune::TRAIN_SEED_BASE;

/// Why a headroom study could not run.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum HeadroomError {
    /// The base policy could not be named.
    #[error(transparent)]
    Registry(#[from] RegistryError),
    /// The base policy does not decide for the class it was given for.
    #[error(transparent)]
    Policy(#[from] PolicyError),
    /// The base is a checkpoint: rollouts replay the base thousands of
    /// times per episode, which only the heuristics are cheap enough for.
    #[error("the base policy must be a heuristic (got {0})")]
    NotAHeuristic(String),
    /// A count below its minimum.
    #[error("{what} must be at least {min} (got {got})")]
    TooSmall {
        /// Which argument.
        what: &'static str,
        /// Its minimum.
        min: usize,
        /// What was given.
        got: usize,
    },
    /// The elite must be a strict part of the population.
    #[error("--elite must be below --population (got elite {elite}, population {population})")]
    Elite {
        /// Elite size given.
        elite: usize,
        /// Population given.
        population: usize,
    },
    /// The look-ahead must be a positive number of seconds.
    #[error("--look must be > 0 seconds (got {0})")]
    Look(f64),
    /// Weights that do not fit the plant.
    #[error("a linear rule for this plant has {want} weights, got {got}")]
    Weights {
        /// Weights the plant needs.
        want: usize,
        /// Weights given.
        got: usize,
    },
}

/// The policy others are measured against: a heuristic for the incoming
/// agents and one for the junctions, resolved for a plant (so `high` and
/// `medium` carry that plant's tuned constants).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Base {
    /// Incoming heuristic.
    pub incoming: Heuristic,
    /// Junction heuristic.
    pub junction: Heuristic,
}

impl Base {
    /// Resolves the words of `--base` and `--junction` for `plant`.
    pub fn parse(incoming: &str, junction: &str, plant: &Plant) -> Result<Base, HeadroomError> {
        Ok(Base {
            incoming: heuristic_for(incoming, plant, AgentClass::Incoming)?,
            junction: heuristic_for(junction, plant, AgentClass::Junction)?,
        })
    }

    /// `incoming + junction`, e.g. `high + rule`.
    pub fn name(&self) -> String {
        format!("{} + {}", self.incoming.name(), self.junction.name())
    }

    /// One plain episode of the base (what [`run_episode`] gives).
    pub(crate) fn episode(&self, plant: &Arc<Plant>, seed: u64) -> (u64, bool) {
        let (mut i, mut j) = (self.incoming, self.junction);
        let k = run_episode(plant, seed, &mut i, &mut j);
        (k.throughput, k.gridlock.is_some())
    }
}

fn heuristic_for(word: &str, plant: &Plant, class: AgentClass) -> Result<Heuristic, HeadroomError> {
    match PolicySpec::parse(word, plant)? {
        PolicySpec::Heuristic(h) => {
            h.build(class)?;
            // `random` doubles as the junction coin flip, as `build` says.
            Ok(match (h, class) {
                (Heuristic::Random, AgentClass::Junction) => Heuristic::JunctionRandom,
                _ => h,
            })
        }
        #[allow(unreachable_patterns)] // only checkpoints, with feature `marl`
        other => Err(HeadroomError::NotAHeuristic(other.name())),
    }
}

/// A contender against the base on the held-out seeds.
#[derive(Debug, Clone, Serialize)]
pub struct Comparison {
    /// Throughput per held-out seed.
    pub throughput: Vec<u64>,
    /// Its median.
    pub median: f64,
    /// Seed-by-seed comparison with the base: mean paired % with its 95 %
    /// interval, the medians' %, wins and losses.
    pub vs_base: Paired,
    /// Episodes that gridlocked.
    pub gridlocks: usize,
}

impl Comparison {
    fn new(eps: &[(u64, bool)], base: &[u64]) -> Comparison {
        let throughput: Vec<u64> = eps.iter().map(|e| e.0).collect();
        let x: Vec<f64> = throughput.iter().map(|&t| t as f64).collect();
        let b: Vec<f64> = base.iter().map(|&t| t as f64).collect();
        Comparison {
            median: quantile(&x, 0.5),
            vs_base: paired(&x, &b),
            gridlocks: eps.iter().filter(|e| e.1).count(),
            throughput,
        }
    }
}

/// The bound's result.
#[derive(Debug, Clone, Serialize)]
pub struct BoundResult {
    /// How it ran, `k` capped at the storage count less one (flattened
    /// into the JSON: `look_s`, `k`, `junctions`, `futures`).
    #[serde(flatten)]
    pub config: BoundConfig,
    /// Against the base.
    pub result: Comparison,
    /// The judged decisions, seed after seed, when
    /// [`HeadroomConfig::teacher`] asked for them (not in the JSON: they
    /// go to `--teacher-out`'s CSV).
    #[serde(skip)]
    pub teacher: Vec<TeacherRow>,
}

/// The linear search's result.
#[derive(Debug, Clone, Serialize)]
pub struct LinearResult {
    /// How it searched.
    pub config: SearchConfig,
    /// What it found on the training seeds.
    pub search: SearchResult,
    /// The best rule against the base on the held-out seeds.
    pub result: Comparison,
}

/// What to run.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct HeadroomConfig {
    /// Held-out seeds every contender and the base run on.
    pub seeds: Vec<u64>,
    /// The bound, if wanted.
    pub bound: Option<BoundConfig>,
    /// The linear search, if wanted.
    pub search: Option<SearchConfig>,
    /// Keep the bound's [`TeacherRow`]s ([`BoundResult::teacher`]).
    #[serde(default)]
    pub teacher: bool,
}

/// A headroom study (what `mhs-des headroom --json` writes).
#[derive(Debug, Clone, Serialize)]
pub struct Headroom {
    /// Layout name.
    pub layout: String,
    /// Base policy, as `incoming + junction`.
    pub base_name: String,
    /// Base policy with its constants.
    pub base: Base,
    /// Held-out seeds.
    pub seeds: Vec<u64>,
    /// Base throughput per held-out seed.
    pub base_throughput: Vec<u64>,
    /// Its median.
    pub base_median: f64,
    /// Base episodes that gridlocked.
    pub base_gridlocks: usize,
    /// The clairvoyant rollout bound.
    pub bound: Option<BoundResult>,
    /// The best linear rule.
    pub linear: Option<LinearResult>,
}

/// Phases of [`headroom`], for progress bars.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Phase {
    /// The base on the held-out seeds (episodes).
    Base,
    /// The bound (simulated ticks over all seeds).
    Bound,
    /// The linear search (training episodes).
    Search,
    /// The best linear rule on the held-out seeds (episodes).
    Linear,
}

impl Phase {
    /// A short label.
    pub fn label(self) -> &'static str {
        match self {
            Phase::Base => "base",
            Phase::Bound => "bound",
            Phase::Search => "search",
            Phase::Linear => "linear",
        }
    }
}

/// Runs the study: the base on the held-out seeds, then the bound and the
/// linear search if configured. `bar(phase, len)` makes each phase's
/// progress bar, which this function finishes. Every episode is a unit of
/// `cells` (keys `base/`, `bound/`, `train/`, `it{i}/{candidate}/`,
/// `linear/` + seed), so a resumed study runs only what its log lacks and
/// replays the search from the logged scores; call `cells.finish()` before
/// using the result.
pub fn headroom(
    plant: &Arc<Plant>,
    base: &Base,
    cfg: &HeadroomConfig,
    bar: &mut dyn FnMut(Phase, u64) -> Box<dyn Meter>,
    cells: &Cells,
) -> Result<Headroom, HeadroomError> {
    if cfg.seeds.is_empty() {
        return Err(HeadroomError::TooSmall {
            what: "--seeds",
            min: 1,
            got: 0,
        });
    }
    if let Some(b) = &cfg.bound {
        if !(b.look_s.is_finite() && b.look_s > 0.0) {
            return Err(HeadroomError::Look(b.look_s));
        }
    }
    if let Some(s) = &cfg.search {
        check_search(s)?;
    }
    let seeds = &cfg.seeds;
    let pb = bar(Phase::Base, seeds.len() as u64);
    let base_eps: Vec<(u64, bool)> = seeds
        .par_iter()
        .map(|&s| {
            let r = cells.cell(&format!("base/{s}"), || base.episode(plant, s));
            pb.inc(1);
            r
        })
        .collect();
    pb.finish_and_clear();
    let base_tp: Vec<u64> = base_eps.iter().map(|e| e.0).collect();
    let bound = cfg.bound.map(|b| {
        let pb = bar(
            Phase::Bound,
            seeds.len() as u64 * plant.horizon.max(0) as u64,
        );
        let runs: Vec<((u64, bool), Vec<TeacherRow>)> = seeds
            .par_iter()
            .map(|&s| {
                let key = format!("bound/{s}");
                if cells.has(&key) {
                    pb.inc(plant.horizon.max(0) as u64);
                }
                cells.cell(&key, || {
                    let mut rows = Vec::new();
                    let r =
                        bound_episode(plant, s, base, &b, &pb, cfg.teacher.then_some(&mut rows));
                    (r, rows)
                })
            })
            .collect();
        pb.finish_and_clear();
        let eps: Vec<(u64, bool)> = runs.iter().map(|r| r.0).collect();
        BoundResult {
            config: BoundConfig {
                k: b.k.min(plant.storages.len().saturating_sub(1)),
                ..b
            },
            result: Comparison::new(&eps, &base_tp),
            teacher: runs.into_iter().flat_map(|r| r.1).collect(),
        }
    });
    let linear = match &cfg.search {
        None => None,
        Some(s) => {
            let pb = bar(
                Phase::Search,
                (s.iters * s.population * s.train_seeds) as u64,
            );
            let found = search_linear(plant, base, s, &pb, cells)?;
            pb.finish_and_clear();
            let rule = LinearRule::new(plant, found.weights.clone())?;
            let pb = bar(Phase::Linear, seeds.len() as u64);
            let eps = rule_episodes(plant, &rule, base, s.incoming_only, seeds, &pb, cells);
            pb.finish_and_clear();
            Some(LinearResult {
                config: *s,
                search: found,
                result: Comparison::new(&eps, &base_tp),
            })
        }
    };
    let xs: Vec<f64> = base_tp.iter().map(|&t| t as f64).collect();
    Ok(Headroom {
        layout: plant.name.clone(),
        base_name: base.name(),
        base: *base,
        seeds: seeds.clone(),
        base_median: quantile(&xs, 0.5),
        base_gridlocks: base_eps.iter().filter(|e| e.1).count(),
        base_throughput: base_tp,
        bound,
        linear,
    })
}
