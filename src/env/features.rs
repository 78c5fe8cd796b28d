//! What the rule-shaped actors read (the features of `policy::scorer`, the
//! search recipe, `headroom`'s linear rule and the MAPPO actors), and the
//! global state of the MAPPO recipe's centralised critic: plant-level
//! numbers, no network, no candle. [`super::Env`] offers both to any
//! learner (`Observation::Features`, [`super::Env::state`]).
//!
//! - An incoming agent reads one row per storage, [`INCOMING_FEATURES`]:
//!   In(s), Out(s), the travel time from the agent's point in units of
//!   10 s, In of the storage's loop (X), 1 if the storage is on another
//!   loop, the pallets on its loop / 100 ([`incoming_row`]). Scaled by
//!   [`INCOMING_SCALE`] every number is of order one on the shipped plants;
//!   a storage the agent cannot reach gets a row of zeros (its action is
//!   masked).
//! - A junction reads one row, [`JUNCTION_FEATURES`]: the pallets on its own
//!   loop less the other's, the other loop's demand for empties less its
//!   own, X of the other loop and of its own ([`junction_row`]), scaled by
//!   [`JUNCTION_SCALE`].
//! - The global state ([`Features::global`]) is the paper's observation
//!   without its agent slot (In and Out - In of every storage, every
//!   connector's load, in [0, 1]), the pallets on each loop / 100, the time
//!   elapsed as a fraction of the horizon, and who decides: class and agent,
//!   one-hot (all zero when nobody does, at the end of an episode).
//!
//! Every row is the same width on every plant, so one set of weights per
//! class serves any number of storages and junctions; the global state is
//! plant-sized (a critic is used in training only).

use crate::decision::{AgentClass, Pending, View};
use crate::model::ids::PointId;
use crate::model::plant::{Plant, Tick};
use crate::sim::engine::Sim;

/// Features of an incoming agent's row for one storage, in order.
pub const INCOMING_FEATURES: [&str; 6] = [
    "in",
    "out",
    "travel_10s",
    "loop_in",
    "other_loop",
    "loop_pallets_100",
];

/// Scale of each incoming feature, so that every number is of order one on
/// the shipped plants (the scaled row is what networks read).
pub const INCOMING_SCALE: [f64; 6] = [0.25, 0.25, 0.1, 0.1, 1.0, 1.0];

/// Features of a junction's row, in order. The rule-shaped actors give the
/// first the fixed weight 1 (the junction rule is "cross when own - other
/// > 0").
pub const JUNCTION_FEATURES: [&str; 4] = [
    "own_minus_other",
    "demand_other_minus_own",
    "x_other",
    "x_own",
];

/// Scale of each junction feature.
pub const JUNCTION_SCALE: [f64; 4] = [0.05, 0.1, 0.1, 0.1];

/// Incoming features per storage.
pub const NI: usize = INCOMING_FEATURES.len();
/// Junction features.
pub const NJ: usize = JUNCTION_FEATURES.len();

/// The incoming features of storage `k` seen from an incoming point,
/// unscaled: In(k), Out(k), `travel` ticks in units of 10 s, `loop_in` (In
/// of k's loop), 1 if k is on another loop, pallets on k's loop / 100.
pub fn incoming_row(
    v: &View<'_>,
    k: usize,
    loop_in: f64,
    travel: Tick,
    other_loop: bool,
) -> [f64; NI] {
    let l = v.plant.points[v.plant.storages[k]].loop_id.index();
    [
        v.in_s[k] as f64,
        v.out_s[k] as f64,
        travel as f64 / 100.0,
        loop_in,
        f64::from(other_loop),
        v.loop_pallets[l] as f64 / 100.0,
    ]
}

/// The junction features of junction `local`, unscaled: pallets on its loop
/// less on the other, the other loop's demand for empties less its own
/// (retrievals waiting for a pallet less the loaded pallets that will free
/// one), X of the other loop and of its own.
pub fn junction_row(v: &View<'_>, local: usize) -> [f64; NJ] {
    let p = v.plant;
    let jn = &p.junctions[local];
    let (own, other) = (jn.loop_id.index(), jn.other_loop.index());
    let demand = |l: usize| -> f64 {
        p.loops[l]
            .storages
            .iter()
            .map(|&k| v.out_s[k as usize] as f64 - v.in_s[k as usize] as f64)
            .sum()
    };
    [
        v.loop_pallets[own] as f64 - v.loop_pallets[other] as f64,
        demand(other) - demand(own),
        v.loop_in(other) as f64,
        v.loop_in(own) as f64,
    ]
}

/// Static facts of a storage, the same at every decision: what a
/// generalist (`train --family`) reads in place of the per-storage biases a
/// per-plant search learns. Each is relative to the plant's mean over its
/// storages (`x / mean - 1`), so it says how this storage differs from the
/// others, whatever the plant's size: the mean travel time from it to the
/// outgoing points, from the incoming points to it, and its loop's length.
pub const STORAGE_FACTS: [&str; 3] = ["out_travel_rel", "in_travel_rel", "loop_length_rel"];

/// Static facts of a junction, in tens of pallets, what a generalist reads
/// in place of the per-junction thresholds: how many more pallets its own
/// loop holds than the other at the same density along all loops, and how
/// many more it would hold if the pallets went where empties are asked for
/// (half by the incoming points, which load putaways, half by the
/// storages, which load retrievals: each loop's share of both).
pub const JUNCTION_FACTS: [&str; 2] = ["fair_share_diff_10", "demand_share_diff_10"];

/// Storage facts.
pub const NS: usize = STORAGE_FACTS.len();
/// Junction facts.
pub const NQ: usize = JUNCTION_FACTS.len();

/// `xs[i] / mean(xs) - 1` (all zero where the mean is not positive).
fn relative(xs: Vec<f64>) -> Vec<f64> {
    let mean = xs.iter().sum::<f64>() / xs.len().max(1) as f64;
    xs.into_iter()
        .map(|x| if mean > 0.0 { x / mean - 1.0 } else { 0.0 })
        .collect()
}

/// The mean static travel ticks over the `(from, to)` point pairs (pairs
/// with no path left out).
fn mean_travel(p: &Plant, pairs: impl Iterator<Item = (PointId, PointId)>) -> f64 {
    let node = |q: PointId| p.points[q].node;
    let ds: Vec<f64> = pairs
        .map(|(a, b)| p.distance(node(a), node(b)))
        .filter(|&d| d != Tick::MAX)
        .map(|d| d as f64)
        .collect();
    ds.iter().sum::<f64>() / ds.len().max(1) as f64
}

/// [`STORAGE_FACTS`] of every storage of `p`, in action order.
pub fn storage_facts(p: &Plant) -> Vec<Vec<f64>> {
    let to_out = |&s: &PointId| mean_travel(p, p.outgoing.iter().map(|&o| (s, o)));
    let from_in = |&s: &PointId| mean_travel(p, p.incoming.iter().map(|&i| (i, s)));
    let out = relative(p.storages.iter().map(to_out).collect());
    let inn = relative(p.storages.iter().map(from_in).collect());
    let len = relative(
        p.storage_loop
            .iter()
            .map(|l| p.loops[l.index()].length)
            .collect(),
    );
    (0..p.storages.len())
        .map(|k| vec![out[k], inn[k], len[k]])
        .collect()
}

/// [`JUNCTION_FACTS`] of every junction of `p`, in agent order.
pub fn junction_facts(p: &Plant) -> Vec<Vec<f64>> {
    let total: f64 = p.loops.iter().map(|l| l.length).sum();
    let storages = p.storages.len().max(1) as f64;
    let incoming = p.incoming.len().max(1) as f64;
    let pallets = f64::from(p.pallets);
    let points_on = |l: usize| {
        let on = p
            .incoming
            .iter()
            .filter(|&&q| p.points[q].loop_id.index() == l);
        on.count() as f64
    };
    let demand = |l: usize| {
        0.5 * points_on(l) / incoming + 0.5 * p.loops[l].storages.len() as f64 / storages
    };
    p.junctions
        .iter()
        .map(|j| {
            let (a, b) = (j.loop_id.index(), j.other_loop.index());
            let fair = if total > 0.0 {
                pallets * (p.loops[a].length - p.loops[b].length) / total
            } else {
                0.0
            };
            let share = pallets * (demand(a) - demand(b));
            vec![fair / 10.0, share / 10.0]
        })
        .collect()
}

/// `row * scale`, rounded to f32, into `out`.
fn scaled<const N: usize>(row: [f64; N], scale: [f64; N], out: &mut [f32]) {
    for ((r, f), sc) in out.iter_mut().zip(row).zip(scale) {
        *r = (f * sc) as f32;
    }
}

/// The plant's static tables behind the features, and scratch.
#[derive(Debug, Clone)]
pub struct Features {
    storages: usize,
    loops: usize,
    incoming: usize,
    agents: usize,
    horizon: Tick,
    obs_len: usize,
    /// `[storage]`: its loop.
    storage_loop: Vec<usize>,
    /// `[incoming][storage]`: travel ticks, `Tick::MAX` when unreachable.
    travel: Vec<Tick>,
    /// `[incoming][storage]`: the storage is on another loop.
    other: Vec<bool>,
    /// `[incoming][storage]`: reachable.
    mask: Vec<bool>,
    /// Scratch: In of each loop at the current decision
    /// ([`Features::read_loops`]).
    loop_in: Vec<f64>,
}

impl Features {
    /// The tables of `plant`.
    pub fn new(plant: &Plant) -> Features {
        let mut travel = Vec::new();
        let mut other = Vec::new();
        for &i in &plant.incoming {
            let ip = &plant.points[i];
            for &s in &plant.storages {
                let pt = &plant.points[s];
                travel.push(plant.distance(ip.node, pt.node));
                other.push(pt.loop_id != ip.loop_id);
            }
        }
        Features {
            storages: plant.storages.len(),
            loops: plant.loops.len(),
            incoming: plant.incoming.len(),
            agents: plant.n_agents(),
            horizon: plant.horizon.max(1),
            obs_len: plant.obs_len(),
            storage_loop: plant
                .storages
                .iter()
                .map(|&s| plant.points[s].loop_id.index())
                .collect(),
            mask: travel.iter().map(|&t| t != Tick::MAX).collect(),
            travel,
            other,
            loop_in: vec![0.0; plant.loops.len()],
        }
    }

    /// Storages (incoming rows per decision).
    pub fn storages(&self) -> usize {
        self.storages
    }

    /// Incoming agents.
    pub fn incoming(&self) -> usize {
        self.incoming
    }

    /// Numbers an incoming agent reads: `storages * NI`.
    pub fn incoming_len(&self) -> usize {
        self.storages * NI
    }

    /// Which storages incoming agent `local` can reach.
    pub fn mask(&self, local: usize) -> &[bool] {
        &self.mask[local * self.storages..(local + 1) * self.storages]
    }

    /// Reads the In of each loop at `v` (what [`Features::incoming_raw`]
    /// and [`Features::incoming_rows`] use).
    pub fn read_loops(&mut self, v: &View<'_>) {
        for (l, x) in self.loop_in.iter_mut().enumerate() {
            *x = v.loop_in(l) as f64;
        }
    }

    /// Incoming agent `local`'s unscaled features of storage `k`, `None`
    /// when `k` is unreachable from it; the loops' In are those of the last
    /// [`Features::read_loops`].
    pub fn incoming_raw(&self, v: &View<'_>, local: usize, k: usize) -> Option<[f64; NI]> {
        self.raw_with(v, local, k, self.loop_in[self.storage_loop[k]])
    }

    fn raw_with(&self, v: &View<'_>, local: usize, k: usize, loop_in: f64) -> Option<[f64; NI]> {
        let i = local * self.storages + k;
        let travel = self.travel[i];
        (travel != Tick::MAX).then(|| incoming_row(v, k, loop_in, travel, self.other[i]))
    }

    /// Writes incoming agent `local`'s scaled rows into `out`: storage `k`'s
    /// `NI` numbers at `out[k * stride..]` (`stride >= NI`; the numbers
    /// between rows are left alone), zeros for an unreachable storage.
    pub fn incoming_rows(&mut self, v: &View<'_>, local: usize, stride: usize, out: &mut [f32]) {
        self.read_loops(v);
        let loop_in = &self.loop_in;
        self.rows_with(v, local, |l| loop_in[l], stride, out);
    }

    /// [`Features::incoming_rows`] packed (`stride = NI`), without scratch:
    /// the observation [`super::Env`] hands out (`incoming_len` numbers).
    pub fn incoming_obs(&self, v: &View<'_>, local: usize, out: &mut [f32]) {
        self.rows_with(v, local, |l| v.loop_in(l) as f64, NI, out);
    }

    fn rows_with(
        &self,
        v: &View<'_>,
        local: usize,
        loop_in: impl Fn(usize) -> f64,
        stride: usize,
        out: &mut [f32],
    ) {
        for k in 0..self.storages {
            let row = &mut out[k * stride..k * stride + NI];
            match self.raw_with(v, local, k, loop_in(self.storage_loop[k])) {
                Some(f) => scaled(f, INCOMING_SCALE, row),
                None => row.fill(0.0),
            }
        }
    }

    /// Writes junction `local`'s scaled row into `out` (`NJ` numbers).
    pub fn junction_obs(v: &View<'_>, local: usize, out: &mut [f32]) {
        scaled(junction_row(v, local), JUNCTION_SCALE, &mut out[..NJ]);
    }

    /// Numbers in the global state.
    pub fn global_len(&self) -> usize {
        (self.obs_len - 1) + self.loops + 1 + 2 + self.agents
    }

    /// Writes the global state into `out` (`global_len` numbers): `obs` is
    /// the engine's observation of any agent (its agent slot is skipped),
    /// `who` the deciding agent (None: nobody, as at the horizon).
    pub fn global(&self, v: &View<'_>, obs: &[f32], who: Option<Pending>, out: &mut [f32]) {
        let n = self.obs_len - 1;
        out[..n].copy_from_slice(&obs[1..self.obs_len]);
        self.global_tail(v, who, &mut out[n..]);
    }

    /// [`Features::global`] of `sim`'s state, without scratch.
    pub fn state(&self, sim: &Sim, who: Option<Pending>, out: &mut [f32]) {
        let n = self.obs_len - 1;
        sim.observe(0, &mut out[..self.obs_len]);
        out.copy_within(1..self.obs_len, 0);
        self.global_tail(&sim.view(), who, &mut out[n..]);
    }

    /// The global state after the paper's observation: pallets per loop,
    /// time, who decides.
    fn global_tail(&self, v: &View<'_>, who: Option<Pending>, out: &mut [f32]) {
        let (pallets, rest) = out.split_at_mut(self.loops);
        for (o, &p) in pallets.iter_mut().zip(v.loop_pallets) {
            *o = p as f32 / 100.0;
        }
        rest[0] = v.tick as f32 / self.horizon as f32;
        let tail = &mut rest[1..3 + self.agents];
        tail.fill(0.0);
        if let Some(pd) = who {
            tail[usize::from(pd.class == AgentClass::Junction)] = 1.0;
            tail[2 + pd.agent as usize] = 1.0;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::Arc;

    #[test]
    fn rows_at_a_stride_are_the_packed_rows_and_leave_the_gaps_alone() {
        let plant = Arc::new(Plant::three_loop());
        let mut sim = Sim::new(plant.clone(), 3);
        let mut f = Features::new(&plant);
        let ns = f.storages();
        let (mut packed, mut wide) = (vec![0.0; ns * NI], vec![7.0; ns * (NI + 2)]);
        for _ in 0..500 {
            let pd = sim.next_decision().unwrap();
            if pd.class == AgentClass::Incoming {
                let v = sim.view();
                let local = pd.local as usize;
                f.incoming_obs(&v, local, &mut packed);
                f.incoming_rows(&v, local, NI + 2, &mut wide);
                for k in 0..ns {
                    let w = &wide[k * (NI + 2)..(k + 1) * (NI + 2)];
                    assert_eq!(&w[..NI], &packed[k * NI..(k + 1) * NI]);
                    assert_eq!(&w[NI..], &[7.0, 7.0]);
                    let raw = f.incoming_raw(&v, local, k);
                    assert_eq!(raw.is_some(), f.mask(local)[k]);
                }
            }
            sim.act(0);
        }
    }
}
