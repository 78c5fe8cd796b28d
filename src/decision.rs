//! The types both the engine and the policies need: who decides
//! ([`AgentClass`], [`Pending`]), what they see ([`View`], [`Decision`]) and
//! the [`DispatchPolicy`] trait. Below the engine and below every policy, so
//! neither imports the other.

use crate::model::plant::{Plant, Tick};
use crate::rng::Stream;

/// The two classes of decision-making agents.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum AgentClass {
    /// Chooses the storage for a freshly loaded pallet (20 actions on three_loop).
    Incoming,
    /// Chooses stay (0) or cross (1) for an empty pallet.
    Junction,
}

impl AgentClass {
    /// `incoming` or `junction`, as variable names, traces and CSVs spell it.
    pub fn word(self) -> &'static str {
        match self {
            AgentClass::Incoming => "incoming",
            AgentClass::Junction => "junction",
        }
    }
}

/// A decision the engine is waiting for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Pending {
    /// Global agent id (incoming agents first, then junctions).
    pub agent: u32,
    /// Agent class.
    pub class: AgentClass,
    /// Index within the class.
    pub local: u32,
    /// Tick of the decision.
    pub tick: Tick,
}

/// Read-only view of the plant state that policies see at a decision.
pub struct View<'a> {
    /// The compiled plant.
    pub plant: &'a Plant,
    /// In(s): loaded pallets dispatched to each storage and not yet put away.
    pub in_s: &'a [u32],
    /// Out(s): retrievals assigned to each storage whose pallet has not left it.
    pub out_s: &'a [u32],
    /// Pallets on each loop (segments, buffers, junctions).
    pub loop_pallets: &'a [u32],
    /// Current tick.
    pub tick: Tick,
}

impl View<'_> {
    /// X for loop l: sum of In(s) over its storages.
    pub fn loop_in(&self, l: usize) -> u32 {
        self.plant.loops[l]
            .storages
            .iter()
            .map(|&k| self.in_s[k as usize])
            .sum()
    }
}

/// Everything a policy may look at when asked for a decision.
pub struct Decision<'a> {
    /// Who decides, and when.
    pub pending: Pending,
    /// The agent's observation (docs/semantics.md, `plant.obs_len()` numbers in [0, 1]).
    pub obs: &'a [f32],
    /// Typed plant state for heuristics.
    pub view: View<'a>,
}

/// A dispatching rule for one or both agent classes.
pub trait DispatchPolicy: Send {
    /// Short name for reports.
    fn name(&self) -> String;
    /// The action: a storage index for an incoming agent, 0 stay / 1 cross for
    /// a junction agent. `rng` is the episode's policy stream.
    fn decide(&mut self, d: &Decision<'_>, rng: &mut Stream) -> u32;
    /// Whether `decide` reads `Decision::obs`; when false the engine may skip
    /// building it (the slice is then stale).
    fn needs_observation(&self) -> bool {
        true
    }
}
