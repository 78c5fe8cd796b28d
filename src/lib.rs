//! # mhs-des
//!
//! A discrete-event simulator of conveyor material-handling systems with
//! pluggable dispatch policies.
//!
//! Data flows one way:
//! `layout` (RON, validated) -> `plant` (compiled network) -> `engine`
//! (events) -> `policy` (decisions) -> `kpi` -> `eval` / `report`.
//!
//! ```
//! use mhs_des::{plant::Plant, policy::PolicySpec, episode::run_episode, engine::AgentClass};
//! use std::sync::Arc;
//! let plant = Arc::new(Plant::tiny());
//! let mut inc = PolicySpec::parse("high").unwrap().build(AgentClass::Incoming).unwrap();
//! let mut jun = PolicySpec::parse("rule").unwrap().build(AgentClass::Junction).unwrap();
//! let k = run_episode(&plant, 7, inc.as_mut(), jun.as_mut());
//! assert!(k.throughput > 0);
//! ```

pub mod analyze;
pub mod cli;
pub mod draw;
pub mod engine;
pub mod episode;
pub mod eval;
pub mod kpi;
pub mod layout;
pub mod marl;
pub mod oracle;
pub mod plant;
pub mod plots;
pub mod policy;
pub mod queue;
pub mod report;
pub mod rng;
pub mod ronfile;
pub mod stats;
pub mod svg;
pub mod sweep;
pub mod trace;
pub mod tune;
pub mod whatif;
