//! The KPI accumulators: the episode's counters ([`Counters`]) and each
//! point's time-in-state and occupancy integrals ([`PointAcc`]), which
//! [`super::Sim::kpis`] turns into [`crate::sim::kpi::Kpis`].

use crate::model::plant::{Plant, Tick};

/// The episode's counters.
#[derive(Clone)]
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
            throughput: 0,
            putaways: 0,
            shipped: 0,
            goods_arrived: 0,
            orders_arrived: 0,
            orders_completed: 0,
            lead_sum: 0,
            recirculations: 0,
            events: 0,
            gridlock: None,
        }
    }
}

/// A point's state for its time-in-state KPIs.
#[derive(Clone, Copy, PartialEq, Eq, Debug)]
pub(super) enum TimeState {
    Busy,
    Blocked,
    Starved,
    Idle,
}

/// One point's accumulators.
#[derive(Clone)]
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

impl Default for PointAcc {
    fn default() -> PointAcc {
        PointAcc {
            completions: 0,
            retrievals: 0,
            state: TimeState::Idle,
            state_since: 0,
            time_in: [0; 4],
            occ_area: 0,
            occ_len: 0,
            occ_since: 0,
            occ_max: 0,
        }
    }
}
