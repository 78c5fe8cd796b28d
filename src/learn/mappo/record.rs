//! What a MAPPO run records as it goes, in its checkpoint and its state
//! file: the candidates for the kept actors and the learning curve.

use super::ppo::UpdateStats;
pub use super::rollout::Serve;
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
    /// The mean served greedy at the incoming points and sampled at the
    /// junctions, where evaluated so (absent in older files).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub eval_junctions: Option<f64>,
}

/// A candidate for the kept actors.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(from = "CandidateFile", into = "CandidateFile")]
pub struct Candidate {
    /// After this many updates (0: the warm start).
    pub update: usize,
    /// How it was served.
    pub serve: Serve,
    /// Mean throughput on the selection seeds.
    pub mean: f64,
}

/// A candidate as files store it (`sampled`, and `junctions` only where
/// the junctions alone were sampled, absent in older files).
#[derive(Serialize, Deserialize)]
struct CandidateFile {
    update: usize,
    sampled: bool,
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    junctions: bool,
    mean: f64,
}

impl From<CandidateFile> for Candidate {
    fn from(f: CandidateFile) -> Candidate {
        let serve = match (f.sampled, f.junctions) {
            (true, _) => Serve::Sampled,
            (false, true) => Serve::Junctions,
            (false, false) => Serve::Greedy,
        };
        Candidate {
            update: f.update,
            serve,
            mean: f.mean,
        }
    }
}

impl From<Candidate> for CandidateFile {
    fn from(c: Candidate) -> CandidateFile {
        CandidateFile {
            update: c.update,
            sampled: c.serve == Serve::Sampled,
            junctions: c.serve == Serve::Junctions,
            mean: c.mean,
        }
    }
}

/// A run of several entropy bonuses ([`super::MappoConfig::entropy_arms`]):
/// each one's best candidate, and which was kept.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Arms {
    /// Each arm's bonus (the configuration's `entropy` first) and its best
    /// candidate on the selection seeds.
    pub runs: Vec<(f32, Candidate)>,
    /// The arm whose candidate was kept (the first of the best).
    pub kept: usize,
}
