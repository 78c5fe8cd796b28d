//! # mhs-des
//!
//! A discrete-event simulator of conveyor material-handling systems with
//! pluggable dispatch policies.
//!
//! Data flows one way, and each module imports only those above it here:
//!
//! - [`model`]: `layout` (RON, validated) -> `plant` (compiled network);
//! - [`rng`]: the seeded random streams;
//! - [`stats`]: small exact statistics (quantiles, intervals, paired comparisons);
//! - [`decision`]: what a policy sees and the [`decision::DispatchPolicy`] trait;
//! - [`sim`]: the event engine (events -> KPIs) and the decision loop ([`sim::drive`]);
//! - [`mod@env`]: the reinforcement-learning environment over the engine (turns,
//!   rewards, action masks), shared by the trainer and the Python package;
//! - [`policy`]: the paper's heuristics;
//! - [`learn`]: the learners of `mhs-des train`, both recipes (the search
//!   and the paper's MAPPO) and their shared parts (CEM, networks, PPO,
//!   rollouts, checkpoints and their serving); all but the CEM need the
//!   cargo feature `marl` (on by default; the only user of candle);
//! - [`registry`]: policy words and files -> policies;
//! - [`study`]: evaluation, sweeps, tuning, analysis, traces;
//! - [`render`]: tables, CSV/JSON, SVG charts and drawings;
//! - [`cli`]: the command line.
//!
//! ```
//! use mhs_des::{model::plant::Plant, registry::PolicySpec, sim::episode::run_episode, decision::AgentClass};
//! use std::sync::Arc;
//! let plant = Arc::new(Plant::tiny());
//! let mut inc = PolicySpec::parse("high", &plant).unwrap().build(&plant, AgentClass::Incoming).unwrap();
//! let mut jun = PolicySpec::parse("rule", &plant).unwrap().build(&plant, AgentClass::Junction).unwrap();
//! let k = run_episode(&plant, 7, inc.as_mut(), jun.as_mut());
//! assert!(k.throughput > 0);
//! ```

pub mod atomic;
pub mod cli;
pub mod decision;
pub mod env;
pub mod learn;
pub mod model;
pub mod policy;
pub mod progress;
pub mod registry;
pub mod render;
pub mod resume;
pub mod rng;
pub mod sim;
pub mod stats;
pub mod study;
