//! The episode's [`Kpis`], assembled from the engine's counters and
//! time-in-state integrals. O(plant); call once at the end.

use super::*;
use crate::model::plant::TICKS_PER_SECOND;
use crate::sim::kpi::{JunctionKpi, Kpis, LoopSeries, PointKpi};

impl Sim {
    /// The episode's KPIs (call once the episode is done; before that they
    /// describe the episode so far).
    pub fn kpis(&self) -> Kpis {
        let p = &*self.plant;
        let end = self.now.max(1);
        let points = self
            .st
            .pts
            .enumerate()
            .map(|(i, pt)| {
                let mut time_in = pt.acc.time_in;
                time_in[pt.acc.state as usize] += end - pt.acc.state_since;
                let occ = pt.acc.occ_area + pt.acc.occ_len as i64 * (end - pt.acc.occ_since);
                let f = |x: i64| x as f64 / end as f64;
                PointKpi {
                    name: p.point_name(i).to_string(),
                    kind: pt.kind,
                    completions: pt.acc.completions,
                    retrievals: pt.acc.retrievals,
                    mean_buffer: f(occ),
                    max_buffer: pt.acc.occ_max,
                    buffer_cap: pt.buf.cap,
                    busy: f(time_in[TimeState::Busy as usize]),
                    blocked: f(time_in[TimeState::Blocked as usize]),
                    starved: f(time_in[TimeState::Starved as usize]),
                }
            })
            .collect();
        let junctions: Vec<JunctionKpi> = self
            .st
            .jns
            .iter()
            .map(|jn| {
                let c = &self.st.segs[jn.out[1]];
                let occ = c.dep_sum - c.entry_sum + c.ring.len as i64 * end;
                let mut k = jn.kpi.clone();
                if jn.state == JState::Waiting {
                    k.blocked_ticks += (end - jn.req_tick).max(0) as u64;
                }
                k.mean_connector = occ as f64 / end as f64;
                k
            })
            .collect();
        let unassigned = self.st.waiting_orders.len() as u64;
        Kpis {
            layout: p.name.clone(),
            seed: self.seed,
            ticks: self.now,
            throughput: self.kpi.throughput,
            putaways: self.kpi.putaways,
            shipped: self.kpi.shipped,
            goods_arrived: self.kpi.goods_arrived,
            goods_waiting: self.st.dock.iter().map(|&d| d as u64).sum(),
            orders_arrived: self.kpi.orders_arrived,
            orders_completed: self.kpi.orders_completed,
            orders_unassigned: unassigned,
            order_backlog: self.kpi.orders_arrived - self.kpi.orders_completed,
            mean_lead_time_s: if self.kpi.orders_completed > 0 {
                self.kpi.lead_sum as f64 / self.kpi.orders_completed as f64 / TICKS_PER_SECOND
            } else {
                0.0
            },
            recirculations: self.kpi.recirculations,
            overrides: junctions.iter().map(|j| j.overrides).sum(),
            detours: junctions.iter().map(|j| j.detours).sum(),
            decisions: self.kpi.decisions.clone(),
            points,
            junctions,
            sample_every: self.rec.sample_every,
            loops: p
                .loops
                .iter()
                .zip(&self.rec.loop_samples)
                .map(|(l, s)| LoopSeries {
                    name: l.name.clone(),
                    samples: s.clone(),
                })
                .collect(),
            gridlock: self.kpi.gridlock,
            events: self.kpi.events,
        }
    }
}
