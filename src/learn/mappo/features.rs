//! What the MAPPO actors and the centralised critic read at a decision.
//!
//! The actors read the search recipe's features (`policy::scorer`: In, Out,
//! travel, the loop's In, another loop, the loop's pallets for a storage;
//! the pallet difference, demand and X of a junction's two loops), scaled to
//! order one, plus one more number per row: whether the warm-start
//! heuristic picks this storage (incoming) or `+1`/`-1` for the junction
//! rule's cross/stay (junctions). That last number is how the actor starts
//! *as* the tuned heuristic (`nets`): its logit weight starts large and the
//! network's output small. Every row is the same width on every plant, so
//! one set of weights per class serves any number of storages and
//! junctions.
//!
//! The critic reads a global state: the paper's observation without its
//! agent slot (In and Out - In of every storage, every connector's load),
//! the pallets on each loop, the time elapsed, and who decides (class and
//! agent, one-hot). It is used in training only, so it may be plant-sized.

use crate::decision::{AgentClass, Pending, View};
use crate::model::plant::{Plant, Tick};
use crate::policy::scorer::{
    incoming_row, junction_row, INCOMING_FEATURES, INCOMING_SCALE, JUNCTION_FEATURES,
    JUNCTION_SCALE, NI, NJ,
};

/// Numbers per incoming row (one row per storage).
pub const FI: usize = NI + 1;
/// Numbers per junction row.
pub const FJ: usize = NJ + 1;

/// The names of an incoming row's numbers, in order (for checkpoints).
pub fn incoming_names() -> Vec<String> {
    let mut v: Vec<String> = INCOMING_FEATURES.iter().map(|s| s.to_string()).collect();
    v.push("warm_pick".into());
    v
}

/// The names of a junction row's numbers, in order (for checkpoints).
pub fn junction_names() -> Vec<String> {
    let mut v: Vec<String> = JUNCTION_FEATURES.iter().map(|s| s.to_string()).collect();
    v.push("rule_sign".into());
    v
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
    /// `[incoming][storage]`: travel ticks, `Tick::MAX` when unreachable.
    travel: Vec<Tick>,
    /// `[incoming][storage]`: the storage is on another loop.
    other: Vec<bool>,
    /// `[incoming][storage]`: reachable.
    mask: Vec<bool>,
    /// Scratch: In of each loop at the current decision.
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

    /// Which storages incoming agent `local` can reach.
    pub fn mask(&self, local: usize) -> &[bool] {
        &self.mask[local * self.storages..(local + 1) * self.storages]
    }

    /// Writes incoming agent `local`'s rows (`storages * FI` numbers) into
    /// `out`; `pick` is the warm-start heuristic's choice. Unreachable
    /// storages get zero rows (their logits are masked).
    pub fn incoming_rows(&mut self, v: &View<'_>, local: usize, pick: u32, out: &mut [f32]) {
        for (l, x) in self.loop_in.iter_mut().enumerate() {
            *x = v.loop_in(l) as f64;
        }
        let ns = self.storages;
        for k in 0..ns {
            let row = &mut out[k * FI..(k + 1) * FI];
            let travel = self.travel[local * ns + k];
            if travel == Tick::MAX {
                row.fill(0.0);
                continue;
            }
            let l = v.plant.points[v.plant.storages[k]].loop_id.index();
            let f = incoming_row(v, k, self.loop_in[l], travel, self.other[local * ns + k]);
            for ((r, fi), sc) in row.iter_mut().zip(f).zip(INCOMING_SCALE) {
                *r = (fi * sc) as f32;
            }
            row[NI] = f32::from(k as u32 == pick);
        }
    }

    /// Writes junction `local`'s row into `out` (`FJ` numbers); `cross` is
    /// the junction rule's choice.
    pub fn junction_row(&self, v: &View<'_>, local: usize, cross: bool, out: &mut [f32]) {
        let g = junction_row(v, local);
        for ((r, gi), sc) in out.iter_mut().zip(g).zip(JUNCTION_SCALE) {
            *r = (gi * sc) as f32;
        }
        out[NJ] = if cross { 1.0 } else { -1.0 };
    }

    /// Numbers in the global state.
    pub fn global_len(&self) -> usize {
        (self.obs_len - 1) + self.loops + 1 + 2 + self.agents
    }

    /// Writes the global state into `out` (`global_len` numbers): `obs` is
    /// the engine's observation of any agent (its agent slot is skipped),
    /// `who` the deciding agent (None: the state at the horizon).
    pub fn global(&self, v: &View<'_>, obs: &[f32], who: Option<Pending>, out: &mut [f32]) {
        let mut i = 0;
        for &x in &obs[1..self.obs_len] {
            out[i] = x;
            i += 1;
        }
        for &p in v.loop_pallets {
            out[i] = p as f32 / 100.0;
            i += 1;
        }
        out[i] = v.tick as f32 / self.horizon as f32;
        i += 1;
        let tail = &mut out[i..];
        tail.fill(0.0);
        if let Some(pd) = who {
            tail[usize::from(pd.class == AgentClass::Junction)] = 1.0;
            tail[2 + pd.agent as usize] = 1.0;
        }
    }

    /// Incoming agents.
    pub fn incoming(&self) -> usize {
        self.incoming
    }
}
