//! Key performance indicators of one episode.
//!
//! The engine fills plain counters and time-in-state integrals while it runs;
//! [`Kpis`] is the finished, serialisable summary of one episode
//! (`crate::render::report::kpi_summary` writes it for people).

use crate::model::plant::{PointKind, Tick, TICKS_PER_SECOND};
use serde::{Deserialize, Serialize};

/// Ticks between two occupancy samples ([`Kpis::loops`]): one a minute.
pub const SAMPLE_EVERY: Tick = 60 * TICKS_PER_SECOND as Tick;

/// Per-point figures.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct PointKpi {
    /// Point name.
    pub name: String,
    /// Kind (serialised as its word).
    pub kind: PointKind,
    /// Completions counted in throughput: put-aways (storage), shipments
    /// (outgoing); loadings for incoming points (not part of throughput).
    pub completions: u64,
    /// Retrievals started (storage).
    pub retrievals: u64,
    /// Mean pallets in the buffer over the episode.
    pub mean_buffer: f64,
    /// Most pallets in the buffer at once.
    pub max_buffer: u32,
    /// Buffer capacity.
    pub buffer_cap: u32,
    /// Fraction of time processing.
    pub busy: f64,
    /// Fraction of time holding a finished pallet the exit cannot take.
    pub blocked: f64,
    /// Fraction of time idle while work waits for an empty pallet (incoming:
    /// goods at the dock; storage: retrievals without a pallet).
    pub starved: f64,
}

/// Per-junction figures.
#[derive(Debug, Clone, Default, Serialize, Deserialize, PartialEq)]
pub struct JunctionKpi {
    /// Junction name.
    pub name: String,
    /// Pallets served.
    pub served: u64,
    /// Empty-pallet decisions asked of the junction agent.
    pub decisions: u64,
    /// Pallets sent onto the connector.
    pub crossed: u64,
    /// Empty-pallet decisions overridden because the chosen output was full.
    pub overrides: u64,
    /// Loaded pallets sent off their shortest path because its next hop was full.
    pub detours: u64,
    /// Ticks a served pallet waited because neither output could take it, or
    /// the chosen one was full and the other too.
    pub blocked_ticks: u64,
    /// Mean pallets on the connector.
    pub mean_connector: f64,
}

/// Pallets on each loop over time.
#[derive(Debug, Clone, Default, Serialize, Deserialize, PartialEq)]
pub struct LoopSeries {
    /// Loop name.
    pub name: String,
    /// Pallets on the loop (segments, point buffers, junctions) at each sample.
    pub samples: Vec<u32>,
}

/// Everything measured in one episode.
#[derive(Debug, Clone, Default, Serialize, Deserialize, PartialEq)]
pub struct Kpis {
    /// Layout name.
    pub layout: String,
    /// Seed of the episode.
    pub seed: u64,
    /// Ticks simulated (the horizon, or the gridlock tick).
    pub ticks: Tick,
    /// Put-aways + shipments.
    pub throughput: u64,
    /// Put-aways completed at storage points.
    pub putaways: u64,
    /// Pallets completed at outgoing points.
    pub shipped: u64,
    /// Goods that arrived at the docks.
    pub goods_arrived: u64,
    /// Goods still at the docks at the end.
    pub goods_waiting: u64,
    /// Orders that arrived.
    pub orders_arrived: u64,
    /// Orders shipped.
    pub orders_completed: u64,
    /// Orders not yet assigned to a storage at the end (no free stock).
    pub orders_unassigned: u64,
    /// Orders arrived but not shipped at the end.
    pub order_backlog: u64,
    /// Mean arrival-to-shipment time of shipped orders, seconds.
    pub mean_lead_time_s: f64,
    /// Loaded pallets that passed their destination because its buffer was full.
    pub recirculations: u64,
    /// Sum of junction overrides (empty decisions overridden).
    pub overrides: u64,
    /// Sum of junction detours (loaded pallets off their shortest path).
    pub detours: u64,
    /// Decisions per agent (incoming agents first, then junctions).
    pub decisions: Vec<u64>,
    /// Per point.
    pub points: Vec<PointKpi>,
    /// Per junction.
    pub junctions: Vec<JunctionKpi>,
    /// Ticks between loop samples.
    pub sample_every: Tick,
    /// Pallets per loop over time.
    pub loops: Vec<LoopSeries>,
    /// Tick at which the plant gridlocked, if it did.
    pub gridlock: Option<Tick>,
    /// Events processed.
    pub events: u64,
}
