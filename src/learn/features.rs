//! Per-storage inputs of the per-storage incoming actor (ours, not the
//! paper's).
//!
//! The paper's actor maps the whole 45-number observation to 20 logits, so
//! it must learn separately, for every storage, that a crowded storage is a
//! bad choice. The per-storage actor scores each storage with one small MLP
//! shared by all storages, from that storage's row of features, and the
//! softmax runs over the 20 scores: what it learns about one storage holds
//! for all, and rules like High's (filter by In, then argmin Out - In) are
//! one comparison per row. The rows are built from the docs/semantics.md
//! observation only, plus static facts of the plant (where the storage is
//! relative to the agent's incoming point), so the actor sees no more of
//! the plant state than the paper's.
//!
//! Row of storage k for incoming agent i, [`StorageFeatures::len`] numbers:
//! In(k) and Out(k) - In(k) as in the observation; the mean In over the
//! storages of k's loop; 1 if k is on i's loop; loop hops from i's loop to
//! k's, over the most hops; travel time from i's point to k, over the
//! longest such; then the connector loads of the observation.

use crate::model::plant::{ObsLayout, Plant};

/// Static features per (agent, storage) row.
const N_STATIC: usize = 3;
/// Features read from the storage's own observation entries and its loop.
const N_DYNAMIC: usize = 3;

/// Builds the per-storage rows for a plant.
#[derive(Debug, Clone, PartialEq)]
pub struct StorageFeatures {
    ns: usize,
    nj: usize,
    loop_members: Vec<Vec<usize>>,
    /// `[agent][storage][N_STATIC]`, flattened.
    stat: Vec<f32>,
}

impl StorageFeatures {
    /// The rows' builder for `plant`.
    pub fn new(plant: &Plant) -> StorageFeatures {
        let ns = plant.storages.len();
        let nl = plant.loops.len();
        let loop_of: Vec<usize> = plant
            .storages
            .iter()
            .map(|&p| plant.points[p].loop_id.index())
            .collect();
        let mut loop_members = vec![Vec::new(); nl];
        for (k, &l) in loop_of.iter().enumerate() {
            loop_members[l].push(k);
        }
        // Loops without storages have no rows to write.
        loop_members.retain(|m| !m.is_empty());
        let max_hops = plant.loop_hops.iter().copied().max().unwrap_or(0).max(1) as f32;
        let mut stat = Vec::with_capacity(plant.incoming.len() * ns * N_STATIC);
        for &ip in &plant.incoming {
            let ipt = &plant.points[ip];
            let own = ipt.loop_id.index();
            let d: Vec<f32> = plant
                .storages
                .iter()
                .map(|&p| {
                    let t = plant.distance(ipt.node, plant.points[p].node);
                    if t == crate::model::plant::Tick::MAX {
                        0.0
                    } else {
                        t as f32
                    }
                })
                .collect();
            let dmax = d.iter().copied().fold(1.0f32, f32::max);
            for (k, &l) in loop_of.iter().enumerate() {
                stat.push(f32::from(l == own));
                stat.push(plant.loop_hops[own * nl + l] as f32 / max_hops);
                stat.push(d[k] / dmax);
            }
        }
        StorageFeatures {
            ns,
            nj: plant.junctions.len(),
            loop_members,
            stat,
        }
    }

    /// Numbers per row.
    pub fn len(&self) -> usize {
        N_DYNAMIC + N_STATIC + self.nj
    }

    /// Never empty (kept for the `len` convention).
    pub fn is_empty(&self) -> bool {
        false
    }

    /// Storages (rows per observation).
    pub fn storages(&self) -> usize {
        self.ns
    }

    /// Writes the `storages() x len()` rows of incoming agent `local` with
    /// observation `obs` into `out`.
    pub fn write(&self, local: usize, obs: &[f32], out: &mut [f32]) {
        let (ns, f) = (self.ns, self.len());
        let l = ObsLayout {
            storages: ns,
            junctions: self.nj,
        };
        let conn = &obs[l.connectors()];
        let stat = &self.stat[local * ns * N_STATIC..(local + 1) * ns * N_STATIC];
        // Loop by loop, so each loop's mean In is summed once.
        for members in &self.loop_members {
            let loop_in =
                members.iter().map(|&m| obs[l.in_s(m)]).sum::<f32>() / members.len() as f32;
            for &k in members {
                let row = &mut out[k * f..(k + 1) * f];
                row[0] = obs[l.in_s(k)];
                row[1] = obs[l.out_in(k)];
                row[2] = loop_in;
                row[N_DYNAMIC..N_DYNAMIC + N_STATIC]
                    .copy_from_slice(&stat[k * N_STATIC..(k + 1) * N_STATIC]);
                row[N_DYNAMIC + N_STATIC..].copy_from_slice(conn);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rows_read_the_observation_and_the_plant() {
        let plant = Plant::three_loop();
        let f = StorageFeatures::new(&plant);
        assert_eq!(f.len(), 10);
        let mut obs = vec![0.0f32; plant.obs_len()];
        let l = plant.obs_layout();
        obs[l.in_s(0)] = 0.5; // In(S1)
        obs[l.out_in(0)] = 0.75; // Out - In of S1
        obs[l.connector(0)] = 0.25; // connector J12
        assert_eq!((l.in_s(0), l.out_in(0), l.connector(0)), (1, 25, 21));
        let mut out = vec![0.0; 20 * f.len()];
        f.write(0, &obs, &mut out);
        // S1 is on I1's loop L1, nearest of its loop after I2.
        assert_eq!(&out[..6], &[0.5, 0.75, 0.5 / 7.0, 1.0, 0.0, out[5]]);
        assert!(out[5] > 0.0 && out[5] < 1.0);
        assert_eq!(out[6], 0.25);
        // S20 (L3) from I1 (L1): two hops away, other loop.
        let r = &out[19 * 10..20 * 10];
        assert_eq!((r[3], r[4]), (0.0, 1.0));
    }
}
