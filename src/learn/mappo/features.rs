//! What the MAPPO actors and the centralised critic read at a decision.
//!
//! The actors read the plant's features ([`crate::env::features`], what
//! the search recipe's actors read: In, Out, travel, the loop's In, another
//! loop, the loop's pallets for a storage; the pallet difference, demand
//! and X of a junction's two loops), scaled to order one, plus one more
//! number per row, the MAPPO recipe's own: whether the warm-start
//! heuristic picks this storage (incoming) or `+1`/`-1` for the junction
//! rule's cross/stay (junctions). That last number is how the actor starts
//! *as* the tuned heuristic (`nets`): its logit weight starts large and the
//! network's output small. Every row is the same width on every plant, so
//! one set of weights per class serves any number of storages and
//! junctions.
//!
//! The critic reads the global state of [`crate::env::features::Features::global`]
//! (the paper's observation without its agent slot, the pallets on each
//! loop, the time elapsed, and who decides, one-hot), which [`crate::env::Env::state`]
//! offers to any learner. It is used in training only, so it may be
//! plant-sized.

use crate::decision::{Pending, View};
use crate::env::features::{Features as Tables, INCOMING_FEATURES, JUNCTION_FEATURES, NI, NJ};
use crate::model::plant::Plant;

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

/// The plant's features with the MAPPO column added to each row.
#[derive(Debug, Clone)]
pub struct Features {
    tables: Tables,
}

impl Features {
    /// The tables of `plant`.
    pub fn new(plant: &Plant) -> Features {
        Features {
            tables: Tables::new(plant),
        }
    }

    /// Storages (incoming rows per decision).
    pub fn storages(&self) -> usize {
        self.tables.storages()
    }

    /// Which storages incoming agent `local` can reach.
    pub fn mask(&self, local: usize) -> &[bool] {
        self.tables.mask(local)
    }

    /// Numbers in the global state.
    pub fn global_len(&self) -> usize {
        self.tables.global_len()
    }

    /// Writes the global state into `out` (see [`Tables::global`]).
    pub fn global(&self, v: &View<'_>, obs: &[f32], who: Option<Pending>, out: &mut [f32]) {
        self.tables.global(v, obs, who, out);
    }

    /// Writes incoming agent `local`'s rows (`storages * FI` numbers) into
    /// `out`; `pick` is the warm-start heuristic's choice. Unreachable
    /// storages get zero rows (their logits are masked).
    pub fn incoming_rows(&mut self, v: &View<'_>, local: usize, pick: u32, out: &mut [f32]) {
        self.tables.incoming_rows(v, local, FI, out);
        for (k, &ok) in self.tables.mask(local).iter().enumerate() {
            out[k * FI + NI] = f32::from(ok && k as u32 == pick);
        }
    }

    /// Writes junction `local`'s row into `out` (`FJ` numbers); `cross` is
    /// the junction rule's choice.
    pub fn junction_row(&self, v: &View<'_>, local: usize, cross: bool, out: &mut [f32]) {
        Tables::junction_obs(v, local, out);
        out[NJ] = if cross { 1.0 } else { -1.0 };
    }
}
