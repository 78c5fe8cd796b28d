//! Studies over many seeds: evaluation tables, parameter sweeps, tuning of
//! the heuristics, bottleneck analysis, decision traces and the headroom
//! above a base policy. Each is a function from a plant and policies to
//! data; printing and files are in [`crate::render`] and [`crate::cli`].

pub mod analyze;
pub mod calibrate;
pub mod eval;
pub mod headroom;
pub mod sweep;
pub mod trace;
pub mod tune;
