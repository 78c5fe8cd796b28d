//! Simulating one episode: the event queue, the engine, its KPIs, a whole
//! episode in one call, and (cargo feature `oracle`, for the tests and the
//! engine bench) the independent tick-stepping oracle that checks the engine.

pub mod engine;
pub mod episode;
pub mod kpi;
#[cfg(feature = "oracle")]
#[doc(hidden)]
pub mod oracle;
pub mod queue;

pub use engine::{drive, Hooks, Progress};
