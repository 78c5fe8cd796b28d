//! What the engine can record besides its KPIs: the optional event log
//! ([`LogRecord`]) and occupancy samples of loops and segments. Off by
//! default; when on, a log record costs one push.

use super::*;

/// One line of the optional event log.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
pub struct LogRecord {
    /// Tick.
    pub tick: Tick,
    /// What happened.
    pub kind: LogKind,
    /// Segment, point, junction or agent index, by kind.
    pub entity: u32,
    /// Pallet id (or [`NONE`]).
    pub pallet: u32,
    /// Extra: destination point, action, or source.
    pub info: u32,
}

/// Kinds of logged events.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
pub enum LogKind {
    /// A pallet entered a segment (entity = segment, info = destination point).
    Admit,
    /// A pallet entered a point's buffer (entity = point).
    Enter,
    /// A point finished processing (entity = point).
    Done,
    /// A junction started serving (entity = junction).
    Serve,
    /// An agent decided (entity = agent, info = action).
    Decide,
    /// An order was assigned (entity = storage action, info = outgoing point).
    Assign,
}

impl Sim {
    /// Turns on the event log (see [`Sim::take_log`]).
    pub fn enable_log(&mut self) {
        self.log = Some(Vec::with_capacity(1 << 16));
    }

    /// Also sample every segment's and connector's occupancy (pallets on it)
    /// with the loop samples; see [`Sim::segment_samples`].
    pub fn enable_segment_samples(&mut self) {
        self.seg_samples = Some(vec![Vec::new(); self.segs.len()]);
    }

    /// `[segment][sample]` pallets on each segment (plant segment order),
    /// sampled every `Kpis::sample_every` ticks; None unless enabled.
    pub fn segment_samples(&self) -> Option<&Vec<Vec<u32>>> {
        self.seg_samples.as_ref()
    }

    /// The event log so far (empty unless enabled).
    pub fn take_log(&mut self) -> Vec<LogRecord> {
        self.log.as_mut().map(std::mem::take).unwrap_or_default()
    }

    pub(super) fn log(&mut self, kind: LogKind, entity: u32, pallet: u32, info: u32) {
        if let Some(l) = self.log.as_mut() {
            l.push(LogRecord {
                tick: self.now,
                kind,
                entity,
                pallet,
                info,
            });
        }
    }

    pub(super) fn sample_until(&mut self, t: Tick) {
        while self.next_sample <= t && self.next_sample < self.plant.horizon {
            for (l, v) in self.loop_samples.iter_mut().enumerate() {
                v.push(self.loop_pallets[l]);
            }
            if let Some(ss) = self.seg_samples.as_mut() {
                for (s, v) in ss.iter_mut().enumerate() {
                    v.push(self.segs[s].len);
                }
            }
            self.next_sample += self.sample_every;
        }
    }
}
