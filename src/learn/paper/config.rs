//! The paper recipe's configuration (`mhs-des train --recipe paper`).
//!
//! [`TrainConfig`] holds every choice that shapes a run's result — the
//! paper's switches (assistant, hybrid, critic), network sizes, PPO's
//! hyper-parameters ([`PpoConfig`]), seeds and batch sizes — and nothing that
//! does not (output path, progress bar, thread count: a run is the same bits
//! for any of those). Every checkpoint stores it in its metadata
//! ([`crate::learn::checkpoint::Meta::config`]); `mhs-des checkpoint info FILE`
//! prints it, with the `mhs-des train` line that reproduces the run.
//!
//! Its [`Default`] is the paper's configuration (300 episodes, High
//! assisting, incoming agents only, separate critics, 3 x 64 MLPs, AdamW 1e-3,
//! gamma 0.99, clip 0.2, Monte-Carlo returns, no entropy bonus).
//! [`PpoConfig`] lives here too, so the record has no dependencies on the
//! learner ([`crate::learn::ppo`] takes it from here).

use crate::learn::net::{CriticDesign, HIDDEN, PER_STORAGE_HIDDEN};
use serde::{Deserialize, Serialize};

/// Everything that decides what a training run produces.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrainConfig {
    /// Training episodes.
    pub episodes: usize,
    /// The assistant interleaved on each agent's odd decisions: `none`, a
    /// heuristic word, or a policy file (a `.safetensors` one: MARL*).
    pub assist: String,
    /// Junction agents learn too (hybrid); otherwise they follow the rule.
    pub hybrid: bool,
    /// Only junctions learn; incoming agents follow the assistant (implies
    /// `hybrid`; not one of the paper's configurations).
    pub junctions_only: bool,
    /// Critic design.
    pub critic: CriticDesign,
    /// One actor per class instead of one per agent.
    pub share: bool,
    /// Per-storage incoming actors (ours; see [`crate::learn::features`]).
    pub per_storage: bool,
    /// Hidden width of the paper's actors and of every critic.
    pub hidden: usize,
    /// Hidden width of the per-storage actor.
    pub per_storage_hidden: usize,
    /// Run seed (initial weights, training seeds, shuffling, sampling).
    pub seed: u64,
    /// Start from this checkpoint's weights instead of a fresh
    /// initialisation (a fine-tune; `None`: from scratch).
    #[serde(default)]
    pub init: Option<String>,
    /// Episodes collected (in parallel) per PPO update.
    pub batch: usize,
    /// Evaluate every this many episodes (0: only at the end).
    pub eval_every: usize,
    /// Evaluation seeds behind each selection score.
    pub eval_seeds: usize,
    /// Select by sampled-action evaluation instead of argmax.
    pub eval_sample: bool,
    /// The learner's settings.
    pub ppo: PpoConfig,
}

impl Default for TrainConfig {
    fn default() -> TrainConfig {
        TrainConfig {
            episodes: 300,
            assist: "high".into(),
            hybrid: false,
            junctions_only: false,
            critic: CriticDesign::Separate,
            share: false,
            per_storage: false,
            hidden: HIDDEN,
            per_storage_hidden: PER_STORAGE_HIDDEN,
            seed: 0,
            init: None,
            batch: 2,
            eval_every: 10,
            eval_seeds: 30,
            eval_sample: false,
            ppo: PpoConfig::default(),
        }
    }
}

/// PPO hyper-parameters.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PpoConfig {
    /// Discount over each agent's decision sequence (paper: 0.99).
    pub gamma: f32,
    /// Discount by elapsed time instead, with this time constant in
    /// seconds (see [`crate::learn::ppo::time_discounted_returns`]); `None`: per decision, as
    /// the paper.
    pub time_horizon_s: Option<f64>,
    /// Clipping range epsilon (paper: 0.2).
    pub clip: f32,
    /// AdamW learning rate (paper: 1e-3).
    pub lr: f64,
    /// AdamW weight decay (PyTorch's default, 0.01).
    pub weight_decay: f64,
    /// Passes over each update's transitions.
    pub epochs: usize,
    /// Minibatches per pass (each takes a slice of every actor's data).
    pub minibatches: usize,
    /// Entropy bonus coefficient (0: off).
    pub entropy: f32,
    /// Normalise advantages per actor and update.
    pub adv_norm: bool,
    /// Weight of the critics' loss in the summed loss.
    pub value_coef: f32,
    /// Weight of a behaviour-cloning term, `-imitation * log pi(a|s)` on the
    /// assistant's transitions (0: off, the paper has none).
    pub imitation: f32,
    /// Rescale each minibatch's gradient to at most this global L2 norm
    /// (CleanRL's `max_grad_norm`; `None`: no clipping, as the paper).
    #[serde(default)]
    pub max_grad_norm: Option<f32>,
}

impl Default for PpoConfig {
    fn default() -> PpoConfig {
        PpoConfig {
            gamma: 0.99,
            time_horizon_s: None,
            clip: 0.2,
            lr: 1e-3,
            weight_decay: 0.01,
            epochs: 4,
            minibatches: 4,
            entropy: 0.0,
            adv_norm: false,
            value_coef: 1.0,
            imitation: 0.0,
            max_grad_norm: None,
        }
    }
}
