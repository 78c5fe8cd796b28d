//! The KPI accumulators: the episode's counters ([`Counters`]) and each
//! point's time-in-state and occupancy integrals ([`PointAcc`]), which
//! [`super::Sim::kpis`] turns into [`crate::sim::kpi::Kpis`].

use crate::model::plant::{Plant, Tick};

/// The episode's counters.
#[derive(Clone, Default)]
pub(super) struct Counters {
    /// Decisions per agent.
    pub(super) decisions: Vec<u64>,
    /// Put-aways + shipments.
    pub(super) throughput: u64,
    pub(super) putaways: u64,
    pub(super) shipped: u64,
    pub(super) goods_arrived: u64,
    pub(super) orders_arrived: u64,
    pub(super) orders_completed: u64,
    /// Sum of the completed orders' lead times, in ticks.
    pub(super) lead_sum: i64,
    pub(super) recirculations: u64,
    /// Events handled.
    pub(super) events: u64,
    /// Tick the plant locked up at, if it did.
    pub(super) gridlock: Option<Tick>,
}

impl Counters {
    /// All zero, for `p`'s agents.
    pub(super) fn new(p: &Plant) -> Counters {
        Counters {
            decisions: vec![0; p.n_agents()],
            ..Counters::default()
        }
    }
}

/// A point's state for its time-in-state KPIs.
#[derive(Clone, Copy, PartialEq, Eq, Debug, Default)]
pub(super) enum TimeState {
    Busy,
    Blocked,
    Starved,
    #[default]
    Idle,
}

/// One point's accumulators (all zero, idle since t = 0, by default).
#[derive(Clone, Default)]
pub(super) struct PointAcc {
    pub(super) completions: u64,
    pub(super) retrievals: u64,
    /// Current state, since when, and the ticks spent in each state before.
    pub(super) state: TimeState,
    pub(super) state_since: Tick,
    pub(super) time_in: [i64; 4],
    /// Buffer occupancy integral up to `occ_since`, and the length since then.
    pub(super) occ_area: i64,
    pub(super) occ_len: u32,
    pub(super) occ_since: Tick,
    pub(super) occ_max: u32,
}
