//! Per-decision traces and their timeline plots.
//!
//! [`Tracer`] wraps the two policies of an episode and records, at every
//! decision, who decided, a summary of what it saw and what it chose; once
//! the episode is over, the engine's event log tells whether each junction
//! decision was carried out or overridden (the chosen output was full).
//! [`crate::render::timeline`] stores traces as CSV and draws the incoming
//! agents' choices over time, one panel per agent and trace, so that two
//! policies can be compared side by side.

use crate::decision::AgentClass;
use crate::decision::{Decision, DispatchPolicy};
use crate::model::plant::{Plant, Tick, TICKS_PER_SECOND};
use crate::rng::Stream;
use crate::sim::engine::{LogKind, LogRecord};
use serde::{Deserialize, Serialize};
use std::collections::HashMap;
use std::sync::Mutex;

/// One decision.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TraceRow {
    /// Tick of the decision.
    pub tick: Tick,
    /// The same in seconds.
    pub time_s: f64,
    /// Global agent id (incoming agents first, then junctions).
    pub agent: u32,
    /// Agent name (I1, J12, ...).
    pub agent_name: String,
    /// `incoming` or `junction`.
    pub class: String,
    /// The agent's loop.
    pub own_loop: String,
    /// Pallet decided about (from the event log; empty if unknown).
    pub pallet: Option<u32>,
    /// Action: storage index, or 0 stay / 1 cross.
    pub action: u32,
    /// Storage name, or `stay` / `cross`.
    pub action_name: String,
    /// Loop the action sends the pallet to.
    pub action_loop: String,
    /// Junctions: 1 if the chosen output was full and the pallet took the
    /// other one, 0 if carried out; empty for incoming agents (and for a
    /// junction decision still waiting at the end of the episode).
    #[serde(rename = "override")]
    pub overridden: Option<u8>,
    /// Observation summary: sum of In(s) over all storages.
    pub in_total: u32,
    /// Sum of In(s) over the agent's own loop (X_same).
    pub in_own_loop: u32,
    /// In(s) of the chosen storage before the decision (incoming only).
    pub in_chosen: Option<u32>,
    /// Out(s) - In(s) of the chosen storage before the decision (incoming only).
    pub out_minus_in_chosen: Option<i64>,
    /// Mean connector fill (pallets / cap) over all connectors.
    pub connector_fill: f64,
    /// Pallets on the agent's own loop.
    pub own_loop_pallets: u32,
    /// Pallets on the loop the junction leads to (junctions only).
    pub other_loop_pallets: Option<u32>,
}

/// Records decisions of the policies it wraps (see [`Tracer::wrap`]).
#[derive(Debug, Default)]
pub struct Tracer {
    rows: Mutex<Vec<TraceRow>>,
}

/// A policy that forwards to another and records every decision.
pub struct Recorder<'a> {
    inner: &'a mut dyn DispatchPolicy,
    tracer: &'a Tracer,
}

impl DispatchPolicy for Recorder<'_> {
    fn name(&self) -> String {
        self.inner.name()
    }

    fn decide(&mut self, d: &Decision<'_>, rng: &mut Stream) -> u32 {
        let a = self.inner.decide(d, rng);
        let row = describe(d, a);
        // A poisoned lock only means another recorder panicked; the rows
        // recorded so far are still whole.
        let mut g = self.tracer.rows.lock().unwrap_or_else(|e| e.into_inner());
        g.push(row);
        a
    }
}

fn describe(d: &Decision<'_>, action: u32) -> TraceRow {
    let v = &d.view;
    let p = v.plant;
    let ns = p.storages.len();
    let pd = d.pending;
    match pd.class {
        AgentClass::Incoming => {
            let point = &p.points[p.incoming[pd.local as usize]];
            let l = point.loop_id.index();
            // The engine clamps out-of-range actions the same way.
            let k = (action as usize).min(ns.saturating_sub(1));
            let st = &p.points[p.storages[k]];
            TraceRow {
                action: k as u32,
                action_name: p.point_name(p.storages[k]).to_string(),
                action_loop: p.loops[st.loop_id].name.clone(),
                in_chosen: Some(v.in_s[k]),
                out_minus_in_chosen: Some(v.out_s[k] as i64 - v.in_s[k] as i64),
                ..common(d, l)
            }
        }
        AgentClass::Junction => {
            let jn = &p.junctions[pd.local as usize];
            let c = action.min(1);
            let (l, o) = (jn.loop_id.index(), jn.other_loop.index());
            TraceRow {
                action: c,
                action_name: if c == 1 { "cross" } else { "stay" }.into(),
                action_loop: p.loops[if c == 1 { o } else { l }].name.clone(),
                other_loop_pallets: Some(v.loop_pallets[o]),
                ..common(d, l)
            }
        }
    }
}

/// The fields of a decision's row that do not depend on its class (`l`:
/// the deciding agent's loop); the class-specific ones are left empty.
fn common(d: &Decision<'_>, l: usize) -> TraceRow {
    let v = &d.view;
    let p = v.plant;
    let pd = d.pending;
    let nj = p.junctions.len();
    let conn = if nj > 0 {
        d.obs.get(p.obs_layout().connectors()).map_or(0.0, |x| {
            x.iter().map(|&f| f as f64).sum::<f64>() / nj as f64
        })
    } else {
        0.0
    };
    TraceRow {
        tick: pd.tick,
        time_s: pd.tick as f64 / TICKS_PER_SECOND,
        agent: pd.agent,
        agent_name: p.agent_name(pd.agent as usize).to_string(),
        class: pd.class.word().into(),
        own_loop: p.loops[l].name.clone(),
        pallet: None,
        action: 0,
        action_name: String::new(),
        action_loop: String::new(),
        overridden: None,
        in_total: v.in_s.iter().sum(),
        in_own_loop: v.loop_in(l),
        in_chosen: None,
        out_minus_in_chosen: None,
        connector_fill: conn,
        own_loop_pallets: v.loop_pallets[l],
        other_loop_pallets: None,
    }
}

impl Tracer {
    /// A recorder around `policy`; use one for each agent class, both from
    /// the same tracer, so that rows stay in decision order.
    pub fn wrap<'a>(&'a self, policy: &'a mut dyn DispatchPolicy) -> Recorder<'a> {
        Recorder {
            inner: policy,
            tracer: self,
        }
    }

    /// The recorded rows, completed from the episode's event log (pallet
    /// ids and junction overrides). Pass an empty log if it was not enabled.
    pub fn finish(self, plant: &Plant, log: &[LogRecord]) -> Vec<TraceRow> {
        let mut rows = self.rows.into_inner().unwrap_or_else(|e| e.into_inner());
        // The engine logs one Decide per decision, in decision order.
        let n_decide = log.iter().filter(|r| r.kind == LogKind::Decide).count();
        if n_decide != rows.len() {
            return rows;
        }
        let n_in = plant.incoming.len() as u32;
        let mut waiting: HashMap<u32, usize> = HashMap::new();
        let mut i = 0;
        for r in log {
            match r.kind {
                LogKind::Decide => {
                    rows[i].pallet = Some(r.pallet);
                    if r.entity >= n_in {
                        waiting.insert(r.pallet, i);
                    }
                    i += 1;
                }
                LogKind::Admit => {
                    if let Some(k) = waiting.remove(&r.pallet) {
                        let jn = &plant.junctions[(rows[k].agent - n_in) as usize];
                        let chosen = if rows[k].action == 1 {
                            jn.seg_cross
                        } else {
                            jn.seg_stay
                        };
                        rows[k].overridden = Some(u8::from(r.entity != chosen.raw()));
                    }
                }
                _ => {}
            }
        }
        rows
    }
}
