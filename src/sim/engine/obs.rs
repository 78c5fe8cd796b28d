//! The agents' observation (docs/semantics.md): agent id, In(s), connector loads and
//! Out(s) - In(s), each scaled into [0, 1]. Costs O(storages + junctions)
//! per call, with no allocation; the engine builds it only for policies that
//! ask for it.

use super::Sim;

/// In(s) is divided by this and clipped at 1.
pub const IN_SCALE: f32 = 16.0;
/// Out(s) - In(s) is shifted by this, divided by twice it, and clipped to [0, 1].
pub const OUT_IN_SCALE: f32 = 16.0;

impl Sim {
    /// Writes the observation of `agent` (docs/semantics.md: id, In, connector load,
    /// Out - In, all in [0, 1]) into `out`, which must have `obs_len` entries.
    pub fn observe(&self, agent: usize, out: &mut [f32]) {
        let p = &*self.plant;
        let ns = p.storages.len();
        let na = p.n_agents();
        out[0] = if na > 1 {
            agent as f32 / (na - 1) as f32
        } else {
            0.0
        };
        for k in 0..ns {
            let i = self.in_s[k] as f32;
            out[1 + k] = (i / IN_SCALE).min(1.0);
            let d = self.out_s[k] as f32 - i;
            out[1 + ns + p.junctions.len() + k] =
                ((d + OUT_IN_SCALE) / (2.0 * OUT_IN_SCALE)).clamp(0.0, 1.0);
        }
        for (j, jn) in self.jns.iter().enumerate() {
            let c = &self.segs[jn.out[1] as usize];
            out[1 + ns + j] = c.len as f32 / c.cap as f32;
        }
    }
}
