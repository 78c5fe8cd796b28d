//! Invariants of the engine's state, checked after every event and every
//! admission phase when a test asks for it ([`Sim::enable_checks`]): pallets
//! conserved and in exactly one place, nothing over its capacity, counters
//! consistent. O(plant) per check, so tests only.

use super::*;

impl Sim {
    /// Checks [`Sim::check_invariants`] after every event and every admission
    /// phase (slow; for tests). The first violation is kept in [`Sim::violation`].
    pub fn enable_checks(&mut self) {
        self.check = true;
    }

    /// The first invariant violation seen with checks on.
    pub fn violation(&self) -> Option<&str> {
        self.violation.as_deref()
    }

    pub(super) fn record_violation(&mut self, after: &str) {
        if self.violation.is_none() {
            if let Err(e) = self.check_invariants() {
                self.violation = Some(format!("t={} after {after}: {e}", self.now));
            }
        }
    }

    /// Checks the engine's invariants; returns the first violation found.
    /// Used by tests after every event: pallets conserved, nothing over its
    /// capacity, counters consistent.
    pub fn check_invariants(&self) -> Result<(), String> {
        let p = &*self.plant;
        let mut seen = 0usize;
        let mut where_: Vec<u8> = vec![0; self.pallets.len()];
        let mut mark = |id: u32, what: &str| -> Result<(), String> {
            let w = &mut where_[id as usize];
            if *w != 0 {
                return Err(format!("pallet {id} is in two places ({what})"));
            }
            *w = 1;
            Ok(())
        };
        for (s, seg) in self.segs.iter().enumerate() {
            if seg.len > seg.cap {
                return Err(format!("segment {s} holds {} > cap {}", seg.len, seg.cap));
            }
            for id in self.seg_pallets(s as u32) {
                mark(id, "segment")?;
                seen += 1;
            }
        }
        for (i, pt) in self.pts.iter().enumerate() {
            if pt.buf_len > pt.cap {
                return Err(format!(
                    "point {} holds {} > buffer {}",
                    p.point_name(i as u32),
                    pt.buf_len,
                    pt.cap
                ));
            }
            for id in self.buf_pallets(i as u32) {
                mark(id, "buffer")?;
                seen += 1;
            }
        }
        for jn in self.jns.iter() {
            if jn.holding != NONE {
                mark(jn.holding, "junction")?;
                seen += 1;
            }
        }
        if seen != p.pallets as usize {
            return Err(format!("{seen} pallets found, {} expected", p.pallets));
        }
        let mut per_loop = vec![0u32; p.loops.len()];
        for (s, seg) in self.segs.iter().enumerate() {
            let l = p.segments[s].loop_id;
            if l != NONE {
                per_loop[l as usize] += seg.len;
            }
        }
        for (i, pt) in self.pts.iter().enumerate() {
            per_loop[p.points[i].loop_id as usize] += pt.buf_len;
        }
        for jn in self.jns.iter() {
            if jn.holding != NONE {
                per_loop[jn.loop_id as usize] += 1;
            }
        }
        if *per_loop != *self.loop_pallets {
            return Err(format!(
                "loop counts {:?} but counted {:?}",
                self.loop_pallets, per_loop
            ));
        }
        let completions: u64 = self
            .pts
            .iter()
            .filter(|pt| pt.kind != PointKind::Incoming)
            .map(|pt| pt.completions)
            .sum();
        if completions != self.throughput {
            return Err(format!(
                "throughput {} but points completed {completions}",
                self.throughput
            ));
        }
        for k in 0..p.storages.len() {
            if self.stock[k] < 0 {
                return Err(format!("storage {k} stock {} < 0", self.stock[k]));
            }
            if (self.committed[k] as i64) > self.stock[k] {
                return Err(format!(
                    "storage {k} committed {} > stock {}",
                    self.committed[k], self.stock[k]
                ));
            }
        }
        Ok(())
    }
}
