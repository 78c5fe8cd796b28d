//! Learning dispatchers: the recipes of `mhs-des train` and the parts they
//! share, in one tree.
//!
//! **Recipes** (each a folder: the recipe in `mod.rs`, its configuration
//! in `config.rs`, stored in every checkpoint it writes; its flags are
//! declared once, in `cli::train::flags`; another recipe is another folder
//! beside these):
//!
//! - [`search`] (`--recipe search`, the default): rule-shaped actors learned
//!   by a paired cross-entropy search over their weights, selected and
//!   reported against the plant's tuned heuristics; [`search::model`] is
//!   its checkpoint (`mhs-des-scorer/1`).
//! - [`paper`] (`--recipe paper`): the paper's event-based multi-agent PPO
//!   (Monte-Carlo version), top to bottom in one loop
//!   (collect, returns and advantages, update, diagnostics, select, save).
//! - [`mappo`] (`--recipe mappo`): multi-agent PPO
//!   warm-started as the plant's tuned heuristic, with its own networks,
//!   rollouts, update and `mhs-des-mappo/1` checkpoints inside its folder
//!   (its configuration, `MappoConfig`, is in its `mod.rs`).
//!
//! **Shared parts**:
//!
//! - [`cem`]: the cross-entropy method (the search; also `study::calibrate`
//!   and `study::headroom`). The one part without candle: it builds without
//!   the `marl` feature.
//! - [`net`]: the candle networks (decentralized actors, centralized
//!   critics), their deterministic initialisation and the
//!   [`net::NetSpec`] that describes a set of them; [`features`]: the
//!   per-storage actor's rows.
//! - [`episodes`]: where the search's episodes run, behind one
//!   [`episodes::Runner`]: this machine's threads, or a remote runner whose
//!   tasks another process runs (Python's `mhs_des.train`, on Ray); an
//!   episode is pure, so the results are the same bits either way.
//! - [`fast`]: allocation-free single-sample inference of the same MLPs on
//!   weights copied out of candle (rollouts and serving).
//! - [`rollout`]: episodes with the assisted interleave, stored per agent,
//!   and evaluation episodes in parallel.
//! - [`ppo`]: returns, advantages and the clipped PPO update with its
//!   diagnostics (approx KL, clip fraction, explained variance, entropy,
//!   gradient norm); its settings are [`paper::config::PpoConfig`], plain
//!   data beside the paper recipe's configuration that embeds them.
//! - [`checkpoint`]: safetensors files with metadata, checked against the
//!   layout before anything is loaded (the MAPPO checkpoint, and the file
//!   helpers the search's checkpoint shares); [`serve`]: a MAPPO
//!   checkpoint as a [`crate::decision::DispatchPolicy`].
//!
//! The shared parts import no recipe, but for two plain-data types of the
//! paper recipe's configuration: the MAPPO checkpoint records a
//! [`paper::config::TrainConfig`] and the update takes a
//! [`paper::config::PpoConfig`] (that file imports only [`net`]'s sizes).
//!
//! The rule-shaped actors themselves are [`crate::policy::scorer`], not
//! here: they are a [`crate::decision::DispatchPolicy`] with no candle, the
//! registry and Python serve them beside the heuristics, and `policy` is
//! below this module (it imports `policy` for the assistants and the tuned
//! baselines); this tree learns and stores their weights. The environment
//! the PPO recipes train in is [`crate::env::Env`] (no candle there, so the
//! Python package shares it). Everything but [`cem`] needs the cargo
//! feature `marl`, the only user of candle.
//!
//! See `docs/training.md` for how to train and `docs/results.md` for the
//! experiments and their numbers.

pub mod cem;
#[cfg(feature = "marl")]
pub mod checkpoint;
#[cfg(feature = "marl")]
pub mod episodes;
#[cfg(feature = "marl")]
pub mod fast;
#[cfg(feature = "marl")]
pub mod features;
#[cfg(feature = "marl")]
pub mod mappo;
#[cfg(feature = "marl")]
pub mod net;
#[cfg(feature = "marl")]
pub mod paper;
#[cfg(feature = "marl")]
pub mod ppo;
#[cfg(feature = "marl")]
pub mod rollout;
#[cfg(feature = "marl")]
pub mod search;
#[cfg(feature = "marl")]
pub mod serve;

#[cfg(feature = "marl")]
use std::path::PathBuf;

/// Why a MARL operation failed.
#[cfg(feature = "marl")]
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum MarlError {
    /// A tensor operation failed.
    #[error("tensor error: {0}")]
    Candle(#[from] candle_core::Error),
    /// A file could not be read or written.
    #[error("{path}: {reason}")]
    Io {
        /// The file.
        path: PathBuf,
        /// Why (in the message, so not a `source`).
        reason: std::io::Error,
    },
    /// A checkpoint file is not a valid mhs-des MARL checkpoint.
    #[error("{path}: not a valid MARL checkpoint: {why}")]
    Corrupt {
        /// The file.
        path: String,
        /// What is wrong.
        why: String,
    },
    /// A checkpoint does not fit the plant it is used on.
    #[error("{path}: checkpoint was trained for {want}, but the plant is {got}")]
    Mismatch {
        /// The file.
        path: String,
        /// What the checkpoint expects.
        want: String,
        /// What the plant has.
        got: String,
    },
    /// A checkpoint that cannot serve a plant other than its own.
    #[error("{path}: cannot run on {to:?}: {why}")]
    Transfer {
        /// The checkpoint.
        path: String,
        /// The plant it was asked to run on.
        to: String,
        /// What stands in the way.
        why: String,
    },
    /// A training configuration that cannot run (a user's choice: fatal for
    /// that run, nothing else).
    #[error("invalid training configuration: {0}")]
    Config(&'static str),
    /// A set of tensors that is not the networks it claims to be.
    #[error("the tensors {found:?} do not match the networks' variables {expected:?}")]
    WrongVariables {
        /// Names found.
        found: Vec<String>,
        /// Names expected.
        expected: Vec<String>,
    },
    /// A tensor of the wrong shape for its variable.
    #[error("tensor {name} has shape {found:?}, the networks need {expected:?}")]
    WrongShape {
        /// The variable.
        name: String,
        /// Its shape in the file.
        found: Vec<usize>,
        /// The shape the networks need.
        expected: Vec<usize>,
    },
    /// Training ended without an evaluation to keep.
    #[error("no checkpoint was taken (evaluate at least once: --eval-every)")]
    NoCheckpoint,
    /// An internal invariant broke: a bug in mhs-des, not in the input.
    #[error("internal error (please report): {0}")]
    Internal(String),
    /// A policy (assistant) could not be built.
    #[error(transparent)]
    Policy(#[from] crate::policy::PolicyError),
    /// An assistant word is neither a heuristic nor a checkpoint.
    #[error(
        "assistant \"{word}\" is neither a heuristic nor a readable checkpoint or policy file"
    )]
    Assistant {
        /// The word.
        word: String,
    },
    /// The assistant recorded in a checkpoint cannot be used.
    #[error("{checkpoint}: this checkpoint was trained with the assistant \"{word}\", which cannot be used here: {reason}")]
    CheckpointAssistant {
        /// The checkpoint.
        checkpoint: String,
        /// The assistant word it records.
        word: String,
        /// Why it cannot be used (in the message, so not a `source`).
        reason: Box<MarlError>,
    },
    /// `marl` was asked for but this build ships no checkpoint.
    #[error("this build has no shipped checkpoint (policies/marl.safetensors)")]
    NoShipped,
    /// The environment was driven out of order.
    #[error(transparent)]
    Env(#[from] crate::env::EnvError),
}

/// Result type of this module.
#[cfg(feature = "marl")]
pub type Result<T> = std::result::Result<T, MarlError>;
