//! Invariants of the engine's state, checked after every event and every
//! admission phase when a test asks for it ([`Sim::enable_checks`]): pallets
//! conserved and in exactly one place, nothing over its capacity, counters
//! consistent. O(plant) per check, so tests only.

use super::*;

/// Whether checks are on, and the first violation they found.
#[derive(Clone, Default)]
pub(super) struct Checks {
    pub(super) on: bool,
    pub(super) violation: Option<String>,
}

impl Sim {
    /// Checks [`Sim::check_invariants`] after every event and every admission
    /// phase (slow; for tests). The first violation is kept in [`Sim::violation`].
    pub fn enable_checks(&mut self) {
        self.checks.on = true;
    }

    /// The first invariant violation seen with checks on.
    pub fn violation(&self) -> Option<&str> {
        self.checks.violation.as_deref()
    }

    pub(super) fn record_violation(&mut self, after: &str) {
        if self.checks.violation.is_none() {
            if let Err(e) = self.check_invariants() {
                self.checks.violation = Some(format!("t={} after {after}: {e}", self.now));
            }
        }
    }

    /// Checks the engine's invariants; returns the first violation found.
    /// Used by tests after every event: pallets conserved, nothing over its
    /// capacity, counters consistent.
    pub fn check_invariants(&self) -> Result<(), String> {
        let p = &*self.plant;
        let mut seen = 0usize;
        let mut where_: Vec<u8> = vec![0; self.st.pallets.len()];
        let mut mark = |id: PalletId, what: &str| -> Result<(), String> {
            let w = &mut where_[id.index()];
            if *w != 0 {
                return Err(format!("pallet {id} is in two places ({what})"));
            }
            *w = 1;
            Ok(())
        };
        for (s, seg) in self.st.segs.iter().enumerate() {
            if seg.ring.len > seg.ring.cap {
                return Err(format!(
                    "segment {s} holds {} > cap {}",
                    seg.ring.len, seg.ring.cap
                ));
            }
            for id in seg.ring.iter(&self.st.slots).map(|x| x.pallet) {
                mark(id, "segment")?;
                seen += 1;
            }
        }
        for (i, pt) in self.st.pts.enumerate() {
            if pt.buf.len > pt.buf.cap {
                return Err(format!(
                    "point {} holds {} > buffer {}",
                    p.point_name(i),
                    pt.buf.len,
                    pt.buf.cap
                ));
            }
            for id in pt.buf.iter(&self.st.pbuf) {
                mark(id, "buffer")?;
                seen += 1;
            }
        }
        for jn in self.st.jns.iter() {
            if !jn.holding.is_none() {
                mark(jn.holding, "junction")?;
                seen += 1;
            }
        }
        if seen != p.pallets as usize {
            return Err(format!("{seen} pallets found, {} expected", p.pallets));
        }
        let mut per_loop = vec![0u32; p.loops.len()];
        for (s, seg) in self.st.segs.enumerate() {
            if let Some(l) = p.segments[s].loop_id.get() {
                per_loop[l.index()] += seg.ring.len;
            }
        }
        for (i, pt) in self.st.pts.enumerate() {
            per_loop[p.points[i].loop_id.index()] += pt.buf.len;
        }
        for jn in self.st.jns.iter() {
            if !jn.holding.is_none() {
                per_loop[jn.loop_id.index()] += 1;
            }
        }
        if *per_loop != *self.st.loop_pallets {
            return Err(format!(
                "loop counts {:?} but counted {:?}",
                self.st.loop_pallets, per_loop
            ));
        }
        let completions: u64 = self
            .st
            .pts
            .iter()
            .filter(|pt| pt.kind != PointKind::Incoming)
            .map(|pt| pt.acc.completions)
            .sum();
        if completions != self.kpi.throughput {
            return Err(format!(
                "throughput {} but points completed {completions}",
                self.kpi.throughput
            ));
        }
        for k in 0..p.storages.len() as u32 {
            if self.st.stock[k] < 0 {
                return Err(format!("storage {k} stock {} < 0", self.st.stock[k]));
            }
            if (self.st.committed[k] as i64) > self.st.stock[k] {
                return Err(format!(
                    "storage {k} committed {} > stock {}",
                    self.st.committed[k], self.st.stock[k]
                ));
            }
        }
        Ok(())
    }
}
