//! What a MAPPO run records as it goes, in its checkpoint and its state
//! file: the candidates for the kept actors and the learning curve.

use super::ppo::UpdateStats;
use crate::decision::AgentClass;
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

/// How the kept actors act.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Serve {
    /// The most probable action.
    Greedy,
    /// A sample of the policy (from the episode's policy stream).
    Sampled,
    /// The most probable action at the incoming points, a sample at the
    /// junctions: every junction shares one actor, and such agents can do
    /// best with a mixed strategy (on paper.ron a coin at every junction is
    /// 1.7 % above the junction rule) while a storage is best picked.
    Junctions,
}

impl Serve {
    /// Whether the incoming and the junction actions are sampled.
    pub fn sampled(self) -> (bool, bool) {
        match self {
            Serve::Greedy => (false, false),
            Serve::Sampled => (true, true),
            Serve::Junctions => (false, true),
        }
    }

    /// Whether `class`'s actions are sampled.
    pub fn samples(self, class: AgentClass) -> bool {
        let (incoming, junction) = self.sampled();
        match class {
            AgentClass::Incoming => incoming,
            AgentClass::Junction => junction,
        }
    }

    /// Its name in reports.
    pub fn word(self) -> &'static str {
        match self {
            Serve::Greedy => "greedy",
            Serve::Sampled => "sampled",
            Serve::Junctions => "greedy, junctions sampled",
        }
    }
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
