//! What a MAPPO run records as it goes, in its checkpoint and its state
//! file: the candidates for the kept actors and the learning curve.

use super::ppo::UpdateStats;
use serde::{Deserialize, Serialize};

/// One update's row of the learning curve (no wall-clock numbers: a run's
/// record is the same bits on any machine; see [`super::train::Timing`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CurveRow {
    /// Update, from 1.
    pub update: usize,
    /// Episodes simulated so far (training and evaluation).
    pub episodes: usize,
    /// Mean throughput of this update's (sampled) training episodes.
    pub train_throughput: f64,
    /// The update's diagnostics.
    pub stats: UpdateStats,
    /// Greedy and sampled means on the selection seeds, where evaluated.
    pub eval: Option<[f64; 2]>,
}

/// A candidate for the kept actors.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Candidate {
    /// After this many updates (0: the warm start).
    pub update: usize,
    /// Served sampled (else greedy).
    pub sampled: bool,
    /// Mean throughput on the selection seeds.
    pub mean: f64,
}
