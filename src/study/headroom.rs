//! How much room does a plant leave above a base policy? Two numbers to look
//! at before investing in a learned dispatcher (`mhs-des headroom`):
//!
//! 1. **The clairvoyant rollout bound** ([`bound_episode`]). At every incoming
//!    decision the plant is forked (a [`Sim`] clone carries the episode's
//!    random streams, so every fork meets the same future goods and orders),
//!    the base policy's own choice and the `k` other storages of lowest In(s)
//!    are each played `look` seconds ahead under the base policy, and the
//!    best is kept (ties: the base's). The rule sees the future. It is a
//!    probe of what one decision is worth, not a ceiling: a policy that
//!    deviates from the base at every decision can gain more than these
//!    single steps (`docs/headroom.md`, "A bound it is not"). With
//!    [`BoundConfig::futures`] the forks meet fresh random futures instead:
//!    a rule that knows the state but not what is coming.
//! 2. **The best linear rule found by direct search** ([`search_linear`]): a
//!    cross-entropy search ([`Cem`]) over the weights of a [`LinearRule`],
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

use crate::decision::{AgentClass, Decision, DispatchPolicy, Pending};
use crate::model::layout::ticks;
use crate::model::plant::{Plant, Tick};
use crate::policy::{Heuristic, PolicyError};
use crate::registry::{PolicySpec, RegistryError};
use crate::rng::{Stream, Streams};
use crate::sim::engine::Sim;
use crate::sim::episode::run_episode;
use crate::sim::kpi::Kpis;
use crate::study::cem::{Cem, CemConfig};
use crate::study::eval::run_grid;
use crate::study::stats::{paired, quantile, Paired};
use indicatif::ProgressBar;
use rayon::prelude::*;
use serde::Serialize;
use std::sync::Arc;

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

    /// What the base decides for `pd` on `sim`; neither heuristic reads the
    /// observation, so none is built.
    fn decide(&self, sim: &Sim, pd: Pending, rng: &mut Stream) -> u32 {
        let mut h = match pd.class {
            AgentClass::Incoming => self.incoming,
            AgentClass::Junction => self.junction,
        };
        let d = Decision {
            pending: pd,
            obs: &[],
            view: sim.view(),
        };
        h.decide(&d, rng)
    }

    /// One plain episode of the base (what [`run_episode`] gives).
    fn episode(&self, plant: &Arc<Plant>, seed: u64) -> (u64, bool) {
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

/// Settings of the clairvoyant rollout bound.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct BoundConfig {
    /// Seconds each fork is played ahead (to its first decision at or after
    /// that; a fork reaching the horizon first ends there).
    pub look_s: f64,
    /// Storages tried besides the base's choice, those of lowest In(s)
    /// (ties: lower index); at least the storage count less one means all.
    pub k: usize,
    /// Also improve the junction decisions: at each, the other direction is
    /// played ahead too and the better kept (ties: the base's). Off, the
    /// bound is on incoming decisions only.
    #[serde(default)]
    pub junctions: bool,
    /// 0: every fork meets the episode's own future (clairvoyant). M > 0:
    /// each candidate is played on M fresh random futures of goods, orders
    /// and policy draws ([`Sim::refresh_future`]), the same M for every
    /// candidate of a decision, and judged by its mean: a rule that knows
    /// the plant's state but not what is coming.
    #[serde(default)]
    pub futures: usize,
}

/// One decision the rollout rule judged, with what an actor would have
/// seen there: imitation data for a student of the rollout policy
/// (`headroom --teacher-out`).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TeacherRow {
    /// Episode seed.
    pub seed: u64,
    /// Tick of the decision.
    pub tick: Tick,
    /// Incoming or junction.
    pub class: AgentClass,
    /// Agent index (incoming agents first, then junctions).
    pub agent: u32,
    /// The base's action.
    pub base_action: u32,
    /// The rule's action (the base's unless a candidate did better).
    pub action: u32,
    /// Rollout throughput of the base's action: the fork's completions up
    /// to `look` (mean over the futures with [`BoundConfig::futures`]).
    pub base_value: f64,
    /// The same for the rule's action.
    pub value: f64,
    /// The best value among the other candidates tried (at a junction, the
    /// other direction's): `value - runner_up` is how sure the rule is.
    pub runner_up: f64,
    /// The agent's observation (MODEL.md; [`Sim::observe`]).
    pub obs: Vec<f32>,
}

/// The throughput of one episode of the clairvoyant rollout rule (see the
/// module docs). `pb` advances by simulated ticks, to `plant.horizon`.
/// Returns the throughput and whether the episode gridlocked; with `rows`,
/// also one [`TeacherRow`] per decision that had candidates.
pub fn bound_episode(
    plant: &Arc<Plant>,
    seed: u64,
    base: &Base,
    cfg: &BoundConfig,
    pb: &ProgressBar,
    mut rows: Option<&mut Vec<TeacherRow>>,
) -> (u64, bool) {
    let look = ticks(cfg.look_s).max(1);
    let ns = plant.storages.len();
    let k = cfg.k.min(ns.saturating_sub(1));
    let mut sim = Sim::new(plant.clone(), seed);
    let mut rng = Streams::new(seed).policy();
    // Reused for every decision: the candidates, lowest In first.
    let mut order: Vec<u32> = Vec::with_capacity(ns);
    let mut shown: Tick = 0;
    let mut decision: u64 = 0;
    let mut obs = vec![0.0f32; if rows.is_some() { plant.obs_len() } else { 0 }];
    let per = cfg.futures.max(1) as f64;
    while let Some(pd) = sim.next_decision() {
        pb.inc((pd.tick - shown).max(0) as u64);
        shown = shown.max(pd.tick);
        let base_a = base.decide(&sim, pd, &mut rng);
        let mut a = base_a;
        // Rollout values of the base's action and of the kept one, when
        // candidates were compared.
        let mut judged: Option<(u64, u64, u64)> = None;
        decision += 1;
        let value = |action: u32| {
            let until = pd.tick.saturating_add(look);
            if cfg.futures == 0 {
                return rollout(&sim, action, until, base, &rng, None);
            }
            (0..cfg.futures as u64)
                .map(|j| {
                    rollout(
                        &sim,
                        action,
                        until,
                        base,
                        &rng,
                        Some(future_seed(seed, decision, j)),
                    )
                })
                .sum()
        };
        if pd.class == AgentClass::Junction && cfg.junctions {
            let other = u32::from(base_a == 0);
            let (vb, vo) = (value(base_a), value(other));
            if vo > vb {
                a = other;
            }
            judged = Some((vb, vb.max(vo), vb.min(vo)));
        } else if pd.class == AgentClass::Incoming && k > 0 {
            let vb = value(base_a);
            let (mut best, mut second) = (vb, 0);
            let v = sim.view();
            order.clear();
            order.extend((0..ns as u32).filter(|&s| s != base_a));
            order.sort_unstable_by_key(|&s| (v.in_s[s as usize], s));
            for &cand in &order[..k] {
                let tp = value(cand);
                if tp > best {
                    second = best;
                    best = tp;
                    a = cand;
                } else {
                    second = second.max(tp);
                }
            }
            judged = Some((vb, best, second));
        }
        if let (Some(rows), Some((vb, va, second))) = (rows.as_deref_mut(), judged) {
            sim.observe(pd.agent as usize, &mut obs);
            rows.push(TeacherRow {
                seed,
                tick: pd.tick,
                class: pd.class,
                agent: pd.agent,
                base_action: base_a,
                action: a,
                base_value: vb as f64 / per,
                value: va as f64 / per,
                runner_up: second as f64 / per,
                obs: obs.clone(),
            });
        }
        sim.act(a);
    }
    pb.inc((plant.horizon - shown).max(0) as u64);
    (sim.throughput(), sim.kpis().gridlock.is_some())
}

/// The seed of fresh future `j` of the `decision`-th decision of the
/// episode on `seed` (a splitmix-style mix, so nearby triples differ in
/// every bit).
fn future_seed(seed: u64, decision: u64, j: u64) -> u64 {
    let mut z = seed
        .wrapping_mul(0x9E37_79B9_7F4A_7C15)
        .wrapping_add(decision.wrapping_mul(0xBF58_476D_1CE4_E5B9))
        .wrapping_add(j.wrapping_mul(0x94D0_49BB_1331_11EB));
    z ^= z >> 31;
    z = z.wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z ^ (z >> 29)
}

/// Throughput of a fork of `sim` that answers its pending decision with
/// `action` and the base after it, up to its first decision at or after
/// `until`. Without `fresh` the fork's policy stream is a copy of the
/// episode's, so the base's own action replays the episode's future
/// exactly; with `fresh`, goods, orders and policy draws after now come from
/// that seed instead.
fn rollout(
    sim: &Sim,
    action: u32,
    until: Tick,
    base: &Base,
    rng: &Stream,
    fresh: Option<u64>,
) -> u64 {
    let mut c = sim.clone();
    let mut r = match fresh {
        None => rng.clone(),
        Some(s) => {
            c.refresh_future(s);
            Streams::new(s).policy()
        }
    };
    c.act(action);
    while let Some(pd) = c.next_decision() {
        if pd.tick >= until {
            break;
        }
        let a = base.decide(&c, pd, &mut r);
        c.act(a);
    }
    c.throughput()
}

/// Names of the weights every storage's score shares, in order.
pub const GLOBAL_FEATURES: [&str; 6] = [
    "in",
    "out",
    "travel_10s",
    "loop_in",
    "other_loop",
    "loop_pallets_100",
];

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
                let local = d.pending.local as usize;
                let jn = &p.junctions[local];
                let (own_l, other_l) = (jn.loop_id as usize, jn.other_loop as usize);
                // Demand for empties on a loop: retrievals waiting for a
                // pallet less the loaded pallets that will free one there.
                let demand = |l: usize| -> f64 {
                    p.loops[l]
                        .storages
                        .iter()
                        .map(|&k| v.out_s[k as usize] as f64 - v.in_s[k as usize] as f64)
                        .sum()
                };
                let x = v.loop_pallets[own_l] as f64 - v.loop_pallets[other_l] as f64
                    + w.junction[0] * (demand(other_l) - demand(own_l))
                    + w.junction[1] * v.loop_in(other_l) as f64
                    + w.junction[2] * v.loop_in(own_l) as f64;
                u32::from(x > w.junction_theta[local])
            }
            AgentClass::Incoming => {
                let ip = &p.points[p.incoming[d.pending.local as usize] as usize];
                for (l, x) in self.loop_in.iter_mut().enumerate() {
                    *x = v.loop_in(l) as f64;
                }
                let g = &w.global;
                let mut best = (f64::INFINITY, 0u32);
                for (k, &point) in p.storages.iter().enumerate() {
                    let pt = &p.points[point as usize];
                    let travel = p.distance(ip.node, pt.node);
                    if travel == Tick::MAX {
                        continue; // unreachable from here: never a choice
                    }
                    let l = pt.loop_id as usize;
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

fn check_search(cfg: &SearchConfig) -> Result<(), HeadroomError> {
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

/// Throughput of `rule` (both classes) on each seed, in parallel, and
/// whether each episode gridlocked.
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

fn rule_episodes(
    plant: &Arc<Plant>,
    rule: &LinearRule,
    base: &Base,
    incoming_only: bool,
    seeds: &[u64],
    pb: &ProgressBar,
) -> Vec<(u64, bool)> {
    seeds
        .par_iter()
        .map(|&s| {
            let k = rule_episode(plant, rule, base, incoming_only, s);
            pb.inc(1);
            (k.throughput, k.gridlock.is_some())
        })
        .collect()
}

/// Searches linear rules with CEM, each candidate scored by its mean
/// throughput on the training seeds (the same seeds for all, so candidates
/// are compared on common random numbers). `pb` advances by episodes, to
/// `iters * population * train_seeds`.
pub fn search_linear(
    plant: &Arc<Plant>,
    base: &Base,
    cfg: &SearchConfig,
    pb: &ProgressBar,
) -> Result<SearchResult, HeadroomError> {
    check_search(cfg)?;
    let train: Vec<u64> = (0..cfg.train_seeds as u64)
        .map(|i| cfg.train_seed_base + i)
        .collect();
    let base_train: Vec<u64> = train
        .par_iter()
        .map(|&s| base.episode(plant, s).0)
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
        let tp = run_grid(&rules, &train, |rule, seed| {
            let k = rule_episode(plant, rule, base, cfg.incoming_only, seed);
            pb.inc(1);
            Ok::<u64, std::convert::Infallible>(k.throughput)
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
/// progress bar, which this function finishes.
pub fn headroom(
    plant: &Arc<Plant>,
    base: &Base,
    cfg: &HeadroomConfig,
    bar: &mut dyn FnMut(Phase, u64) -> ProgressBar,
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
            let r = base.episode(plant, s);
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
                let mut rows = Vec::new();
                let r = bound_episode(plant, s, base, &b, &pb, cfg.teacher.then_some(&mut rows));
                (r, rows)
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
            let found = search_linear(plant, base, s, &pb)?;
            pb.finish_and_clear();
            let rule = LinearRule::new(plant, found.weights.clone())?;
            let pb = bar(Phase::Linear, seeds.len() as u64);
            let eps = rule_episodes(plant, &rule, base, s.incoming_only, seeds, &pb);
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
