//! The agents' observation (docs/semantics.md): agent id, In(s), connector loads and
//! Out(s) - In(s), each scaled into [0, 1], laid out as
//! [`ObsLayout`] says. Costs O(storages + junctions) per call, with no
//! allocation; the engine builds it only for policies that ask for it.

use super::Sim;
use crate::model::plant::{ObsLayout, Plant};

/// In(s) is divided by this and clipped at 1.
pub const IN_SCALE: f32 = 16.0;
/// Out(s) - In(s) is shifted by this, divided by twice it, and clipped to [0, 1].
pub const OUT_IN_SCALE: f32 = 16.0;

/// The engine's observation part: the plant's layout and a scratch buffer
/// that [`Sim::run`] writes observations into (taken out while a policy
/// reads it, so a decision allocates nothing).
#[derive(Clone)]
pub(super) struct Observation {
    pub(super) layout: ObsLayout,
    pub(super) buf: Vec<f32>,
}

impl Observation {
    /// For `p`'s observations.
    pub(super) fn new(p: &Plant) -> Observation {
        let layout = p.obs_layout();
        Observation {
            layout,
            buf: vec![0.0; layout.len()],
        }
    }
}

impl Sim {
    /// Writes the observation of `agent` (docs/semantics.md: id, In, connector load,
    /// Out - In, all in [0, 1]) into `out`, which must have `obs_len` entries.
    pub fn observe(&self, agent: usize, out: &mut [f32]) {
        let l = self.obs.layout;
        let na = self.plant.n_agents();
        out[ObsLayout::AGENT] = if na > 1 {
            agent as f32 / (na - 1) as f32
        } else {
            0.0
        };
        for (k, (&i, &o)) in self.st.in_s.iter().zip(self.st.out_s.iter()).enumerate() {
            let i = i as f32;
            out[l.in_s(k)] = (i / IN_SCALE).min(1.0);
            let d = o as f32 - i;
            out[l.out_in(k)] = ((d + OUT_IN_SCALE) / (2.0 * OUT_IN_SCALE)).clamp(0.0, 1.0);
        }
        for (j, jn) in self.st.jns.iter().enumerate() {
            let c = &self.st.segs[jn.out[1]].ring;
            out[l.connector(j)] = c.len as f32 / c.cap as f32;
        }
    }
}
