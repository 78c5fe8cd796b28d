//! `train --recipe mappo`: multi-agent PPO on the plant's events, done as
//! CleanRL and the MAPPO paper (Yu et al. 2022) do it, warm-started *as*
//! the plant's tuned heuristic.
//!
//! - [`features`]: what the actors read (the search recipe's features per
//!   storage and junction, plus the warm heuristic's choice) and the
//!   critic's global state;
//! - [`nets`]: one actor per class shared by all its agents, the
//!   centralised critic, plain weights and their candle variables;
//! - [`rollout`]: episodes on `sim::drive`, every decision recorded in the
//!   plant's time order;
//! - [`ppo`]: returns discounted by elapsed time, GAE, the clipped update;
//! - [`train`]: the loop, top to bottom (collect, update, evaluate, select,
//!   report);
//! - [`arms`]: runs that differ in their entropy bonus, side by side, the
//!   best of them kept;
//! - [`checkpoint`]: `mhs-des-mappo/1` files and their serving;
//! - [`state`]: a run's state on disk after every update, for `--resume`;
//! - [`record`]: what a run records (candidates, the learning curve).
//!
//! The paper's configurations run on the same machinery: `assist` (a
//! heuristic, or a first run's checkpoint for MARL*, on each learning
//! agent's odd decisions), `learn` (the incoming agents alone, or both
//! classes: the paper's hybrid), `critic` (joint or one per class) and the
//! warm start `none` (from scratch).

pub mod arms;
pub mod checkpoint;
pub mod features;
pub mod nets;
pub mod ppo;
pub mod record;
pub mod rollout;
pub mod state;
pub mod train;

use crate::learn::net::CriticDesign;
use serde::{Deserialize, Serialize};

/// Why the MAPPO recipe failed.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum MappoError {
    /// A tensor operation failed.
    #[error("tensor error: {0}")]
    Candle(#[from] candle_core::Error),
    /// The warm-start heuristic could not be had.
    #[error(transparent)]
    Policy(#[from] crate::policy::PolicyError),
    /// A configuration that cannot run.
    #[error("mappo: {0}")]
    Config(String),
    /// Weights that do not fit the networks.
    #[error("mappo weights: {0}")]
    Corrupt(String),
    /// Stopped by a stop request (Ctrl-C) after this many updates.
    #[error("stopped after {0} updates")]
    Stopped(usize),
    /// The heuristics' episodes could not be run.
    #[error(transparent)]
    Runner(#[from] crate::learn::episodes::RunnerError),
}

/// What the actors start as, and whose choices they read (the pick and
/// sign columns of [`features`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum Warm {
    /// Nothing (`--warm none`, the paper's from-scratch actors): the pick
    /// and sign columns are zero, so the untrained actors are near-uniform.
    None,
    /// A tuned heuristic at the incoming points, the junction rule at the
    /// junctions.
    Heuristic(crate::policy::Heuristic),
    /// A search-recipe checkpoint's rule-shaped actors at both (`--warm
    /// FILE`).
    Scorer(crate::policy::scorer::ScorerWeights),
}

/// Every setting of a MAPPO run. Its [`Default`] is the recipe: CleanRL's
/// defaults where they apply, the rest measured (`docs/results.md`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MappoConfig {
    /// PPO updates.
    pub updates: usize,
    /// Episodes collected (in parallel) per update.
    pub episodes_per_update: usize,
    /// The warm start: `high`, `medium`, `low` (the plant's tuned constants),
    /// `best` (whichever of the two scores higher on the selection seeds),
    /// `none` (from scratch), or a search-recipe checkpoint's file (its
    /// rule-shaped actors).
    pub warm: String,
    /// Time constant of the discount, in seconds of plant time.
    pub horizon_s: f64,
    /// Time constant of GAE's lambda, in seconds.
    pub lambda_s: f64,
    /// Adam learning rate at the start (annealed linearly to 0).
    pub lr: f64,
    /// PPO clipping epsilon (also the value clip, in normalised units).
    pub clip: f32,
    /// Passes over each update's samples.
    pub epochs: usize,
    /// Minibatches per pass.
    pub minibatches: usize,
    /// Entropy bonus at the start (annealed linearly to 0): the incoming
    /// actor's, and the junction actor's unless `entropy_junction` is given.
    pub entropy: f32,
    /// Normalise advantages per minibatch and class.
    pub adv_norm: bool,
    /// Weight of the value loss.
    pub value_coef: f32,
    /// Clip each step's gradient to this global L2 norm.
    pub max_grad_norm: Option<f32>,
    /// Stop an update's epochs once the approximate KL passes this.
    pub target_kl: Option<f32>,
    /// Critic-only epochs on the first batch, before the first policy step.
    pub critic_warmup_epochs: usize,
    /// Hidden width of the actors.
    pub actor_hidden: usize,
    /// Hidden width of the critic.
    pub critic_hidden: usize,
    /// Evaluate (greedy and sampled) every this many updates.
    pub select_every: usize,
    /// Selection seeds (from 2^39, as the search recipe's).
    pub select_seeds: usize,
    /// Held-out seeds of the closing report (from 0).
    pub test_seeds: usize,
    /// Run seed (initial weights, shuffling; training seeds follow from it).
    pub seed: u64,
    /// The assistant on each learning agent's odd decisions in training:
    /// `none`, `random`, `low`, `medium`, `high` (the plant's tuned
    /// constants; the junction rule at junctions), or a MAPPO checkpoint of
    /// the plant (MARL*). Its decisions shape the returns but are not
    /// trained on (the PPO loss takes the actors' own samples only).
    #[serde(default = "no_assist", skip_serializing_if = "is_no_assist")]
    pub assist: String,
    /// Which classes learn (the other follows its rule).
    #[serde(default, skip_serializing_if = "is_default")]
    pub learn: Learn,
    /// One critic for both classes or one per class.
    #[serde(default = "joint", skip_serializing_if = "is_joint")]
    pub critic: CriticDesign,
    /// The actors' rows carry the plant's static facts (a storage's travel
    /// to and from the points and its loop's length, a junction's pallet
    /// shares; `env::features`), so one shared actor can treat storages and
    /// junctions apart where the search recipe learns a constant for each.
    ///
    /// Absent in older files, which had it off; written always, as the
    /// next two, because the default is not what an absent field means.
    #[serde(default)]
    pub facts: bool,
    /// Probability of the junction rule's action in the untrained junction
    /// actor, where training starts (0.5: a coin that still reads the
    /// rule; absent in older files, which started at
    /// `nets::WARM_PROBABILITY`). The warm-start candidate is evaluated at
    /// `nets::WARM_PROBABILITY`, where its argmax is the rule.
    #[serde(default = "warm_probability")]
    pub junction_start: f64,
    /// Selection also tries the actors greedy at the incoming points and
    /// sampled at the junctions ([`checkpoint::Serve::Junctions`]; absent
    /// in older files, which tried greedy and sampled only).
    #[serde(default)]
    pub serve_junctions: bool,
    /// The junction actor's entropy bonus at the start, where it differs
    /// from `entropy` (`None`: `entropy`, as in older files, where one
    /// bonus served both). A bonus that keeps the incoming actor from
    /// settling early also holds every junction near its coin, where the
    /// junctions' own learning is most of some plants' gain.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub entropy_junction: Option<f32>,
    /// Other entropy bonuses (in place of `entropy`) to train with, each a
    /// run of its own on the same seeds, side by side ([`arms`]); the kept
    /// actors are the best candidate of every run on the selection seeds.
    /// Which bonus suits a plant depends on the plant: one that holds the
    /// junctions near their coin is worth points on some plants and costs
    /// those whose gain is the junctions' own learning
    /// (`docs/results.md`).
    ///
    /// Absent in older files, which trained `entropy` alone; written
    /// always, because the default is not what an absent field means.
    #[serde(default)]
    pub entropy_arms: Vec<f32>,
    /// Each agent has a bias of its own added to the shared actor's logit
    /// (per storage, per junction: MAPPO's agent identity, as the search
    /// recipe's per-storage bias and per-junction threshold), starting at
    /// 0, so the start is the same with it or without. Absent in older
    /// files, which had none.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub agent_bias: bool,
    /// Training decisions a run sees at least: where `updates` updates at
    /// the first update's decisions would see fewer, it trains as many
    /// more as this needs ([`MappoConfig::updates_for`]; CleanRL's
    /// `total_timesteps`, the batch measured on the first update), so a
    /// plant whose episodes hold few decisions gets the experience of one
    /// whose episodes hold many. 0 (the default): `updates` exactly, as
    /// in older files.
    #[serde(default, skip_serializing_if = "is_default")]
    pub min_decisions: u64,
}

impl MappoConfig {
    /// The updates of a run whose first update trained on `first`
    /// decisions: `updates`, or as many as `min_decisions` needs at that
    /// rate where that is more.
    pub fn updates_for(&self, first: usize) -> usize {
        match (self.min_decisions, first) {
            (0, _) | (_, 0) => self.updates,
            (d, f) => self.updates.max(d.div_ceil(f as u64) as usize),
        }
    }
}

fn warm_probability() -> f64 {
    nets::WARM_PROBABILITY
}

fn no_assist() -> String {
    "none".into()
}

fn is_no_assist(s: &String) -> bool {
    s == "none"
}

fn joint() -> CriticDesign {
    CriticDesign::Joint
}

fn is_joint(c: &CriticDesign) -> bool {
    *c == CriticDesign::Joint
}

fn is_default<T: Default + PartialEq>(x: &T) -> bool {
    *x == T::default()
}

/// Which agents' actors learn.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum Learn {
    /// Incoming agents and junctions (the paper's hybrid).
    #[default]
    Both,
    /// Incoming agents only; junctions follow the junction rule (the
    /// paper's MARL + X).
    Incoming,
}

impl Learn {
    /// Whether `class`'s actor decides (else its rule does).
    pub fn learns(self, class: crate::decision::AgentClass) -> bool {
        self == Learn::Both || class == crate::decision::AgentClass::Incoming
    }
}

impl Default for MappoConfig {
    fn default() -> MappoConfig {
        MappoConfig {
            updates: 150,
            episodes_per_update: 8,
            warm: "best".into(),
            horizon_s: 300.0,
            lambda_s: 300.0,
            lr: 3e-3,
            clip: 0.2,
            epochs: 4,
            minibatches: 4,
            entropy: 0.0,
            adv_norm: true,
            value_coef: 0.5,
            max_grad_norm: Some(0.5),
            target_kl: Some(0.02),
            critic_warmup_epochs: 10,
            actor_hidden: 16,
            critic_hidden: 64,
            select_every: 10,
            select_seeds: 20,
            test_seeds: 150,
            seed: 0,
            assist: no_assist(),
            learn: Learn::Both,
            critic: CriticDesign::Joint,
            facts: true,
            junction_start: 0.5,
            serve_junctions: true,
            entropy_junction: None,
            entropy_arms: vec![0.01],
            agent_bias: false,
            min_decisions: 0,
        }
    }
}

/// First training seed (as the search recipe's).
pub const TRAIN_SEED_BASE: u64 = 1_000_000;
/// First selection seed (as the search recipe's).
pub const SELECT_SEED_BASE: u64 = 1 << 39;
