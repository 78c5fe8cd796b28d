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
use crate::env::features::{
    junction_facts, storage_facts, Features as Tables, INCOMING_FEATURES, JUNCTION_FACTS,
    JUNCTION_FEATURES, NI, NJ, NQ, NS, STORAGE_FACTS,
};
use crate::model::plant::Plant;

/// Numbers per incoming row (one row per storage), without the facts.
pub const FI: usize = NI + 1;
/// Numbers per junction row, without the facts.
pub const FJ: usize = NJ + 1;

/// Numbers per incoming and per junction row, with the plant's static
/// facts (`--ppo-facts`: [`STORAGE_FACTS`], [`JUNCTION_FACTS`], before the
/// last column) or without.
pub fn widths(facts: bool) -> (usize, usize) {
    if facts {
        (FI + NS, FJ + NQ)
    } else {
        (FI, FJ)
    }
}

fn names(features: &[&str], facts: &[&str], with: bool, last: &str) -> Vec<String> {
    let mut v: Vec<String> = features.iter().map(|s| s.to_string()).collect();
    if with {
        v.extend(facts.iter().map(|s| s.to_string()));
    }
    v.push(last.into());
    v
}

/// The names of an incoming row's numbers, in order (for checkpoints).
pub fn incoming_names(facts: bool) -> Vec<String> {
    names(&INCOMING_FEATURES, &STORAGE_FACTS, facts, "warm_pick")
}

/// The names of a junction row's numbers, in order (for checkpoints).
pub fn junction_names(facts: bool) -> Vec<String> {
    names(&JUNCTION_FEATURES, &JUNCTION_FACTS, facts, "rule_sign")
}

/// The plant's features with the MAPPO column added to each row, and the
/// plant's static facts where asked for.
#[derive(Debug, Clone)]
pub struct Features {
    tables: Tables,
    /// Per storage `NS` numbers, per junction `NQ` (empty without facts).
    facts: (Vec<f32>, Vec<f32>),
    fi: usize,
    fj: usize,
}

impl Features {
    /// The tables of `plant` (no facts).
    pub fn new(plant: &Plant) -> Features {
        Features::with_facts(plant, false)
    }

    /// The tables of `plant`, with its static facts in every row if
    /// `facts`: what lets one shared actor tell storages and junctions
    /// apart where the search recipe learns a constant for each.
    pub fn with_facts(plant: &Plant, facts: bool) -> Features {
        let flat = |xs: Vec<Vec<f64>>| -> Vec<f32> {
            xs.into_iter().flatten().map(|x| x as f32).collect()
        };
        let (fi, fj) = widths(facts);
        Features {
            tables: Tables::new(plant),
            facts: if facts {
                (flat(storage_facts(plant)), flat(junction_facts(plant)))
            } else {
                Default::default()
            },
            fi,
            fj,
        }
    }

    /// Numbers per incoming row.
    pub fn fi(&self) -> usize {
        self.fi
    }

    /// Numbers per junction row.
    pub fn fj(&self) -> usize {
        self.fj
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

    /// Writes incoming agent `local`'s rows (`storages * fi` numbers) into
    /// `out`; `pick` is the warm-start heuristic's choice (`u32::MAX`:
    /// none). Unreachable
    /// storages get zero rows (their logits are masked).
    pub fn incoming_rows(&mut self, v: &View<'_>, local: usize, pick: u32, out: &mut [f32]) {
        let fi = self.fi;
        self.tables.incoming_rows(v, local, fi, out);
        let sf = &self.facts.0;
        for (k, &ok) in self.tables.mask(local).iter().enumerate() {
            if !sf.is_empty() {
                let row = &mut out[k * fi + NI..k * fi + NI + NS];
                if ok {
                    row.copy_from_slice(&sf[k * NS..(k + 1) * NS]);
                } else {
                    row.fill(0.0);
                }
            }
            out[k * fi + fi - 1] = f32::from(ok && k as u32 == pick);
        }
    }

    /// Writes junction `local`'s row into `out` (`fj` numbers); `sign` is
    /// the junction rule's choice, `+1` cross, `-1` stay (`0`: none read).
    pub fn junction_row(&self, v: &View<'_>, local: usize, sign: f32, out: &mut [f32]) {
        Tables::junction_obs(v, local, out);
        let jf = &self.facts.1;
        if !jf.is_empty() {
            out[NJ..NJ + NQ].copy_from_slice(&jf[local * NQ..(local + 1) * NQ]);
        }
        out[self.fj - 1] = sign;
    }
}
