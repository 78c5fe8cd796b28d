//! Simulating one episode: the event queue, the engine, its KPIs, a whole
//! episode in one call, and the independent tick-stepping oracle that
//! checks the engine.

pub mod engine;
pub mod episode;
pub mod kpi;
pub mod oracle;
pub mod queue;
