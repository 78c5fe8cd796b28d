//! Event-based multi-agent PPO (the paper's "Asynchronous event-based
//! multi-agent PPO", Monte-Carlo version) for the dispatching agents.
//!
//! The environment it trains in is [`crate::env::Env`] (no candle there, so
//! the Python package shares it): one agent turn at a time with its
//! observation, action mask, reward since its last decision and `done`.
//!
//! - [`net`]: the candle networks (decentralized actors, centralized
//!   critics), their deterministic initialisation and the
//!   [`net::NetSpec`] that describes a set of them.
//! - [`fast`]: allocation-free single-sample inference of the same MLPs on
//!   weights copied out of candle (rollouts and serving).
//! - [`config`]: the one typed training configuration, stored in every
//!   checkpoint.
//! - [`checkpoint`]: safetensors files with metadata, checked against the
//!   layout before anything is loaded.
//! - [`rollout`]: episodes with the assisted interleave, stored per agent.
//! - [`ppo`]: Monte-Carlo returns, advantages and the clipped PPO update
//!   with its diagnostics (approx KL, clip fraction, explained variance,
//!   entropy, gradient norm).
//! - [`train`]: the `mhs-des train` loop, top to bottom in one function
//!   (collect, returns/advantages, update, diagnostics, select, save).
//! - [`serve`]: a checkpoint as a [`crate::decision::DispatchPolicy`].
//!
//! See `docs/results.md` for the experiments and their numbers.

pub mod checkpoint;
pub mod config;
pub mod fast;
pub mod features;
pub mod net;
pub mod ppo;
pub mod rollout;
pub mod scorer;
pub mod serve;
pub mod train;

// Private import, visible to the child modules as `super::env` (checkpoint.rs
// names `super::env::JUNCTION_ACTIONS`).
use crate::env;
use std::path::PathBuf;

/// Why a MARL operation failed.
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
    Env(#[from] env::EnvError),
}

/// Result type of this module.
pub type Result<T> = std::result::Result<T, MarlError>;
