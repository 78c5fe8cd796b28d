//! What the engine can record besides its KPIs: the optional event log
//! ([`LogRecord`]) and occupancy samples of loops and segments
//! ([`Recorder`]). The log is off by default; when on, a record costs one
//! push.

use super::Sim;
use crate::model::plant::{PalletId, Plant, Tick};
use crate::sim::kpi::SAMPLE_EVERY;

/// One line of the optional event log.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
pub struct LogRecord {
    /// Tick.
    pub tick: Tick,
    /// What happened.
    pub kind: LogKind,
    /// Segment, point, junction or agent index, by kind.
    pub entity: u32,
    /// Pallet id (or [`NONE`](crate::model::plant::NONE)).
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
    /// A point started processing its buffer's head (entity = point, info =
    /// job: 0 load, 1 put-away, 2 retrieval, 3 unload).
    Start,
    /// A point's time state or buffer length changed (entity = point, info =
    /// state + 4 * pallets in the buffer; state 0 busy, 1 blocked, 2 starved,
    /// 3 idle).
    Point,
    /// An order arrived (entity = its outgoing point).
    Order,
    /// Goods arrived at an incoming point's dock (entity = point).
    Goods,
}

/// The log and the samples.
#[derive(Clone)]
pub(super) struct Recorder {
    pub(super) sample_every: Tick,
    pub(super) next_sample: Tick,
    /// `[loop][sample]` pallets on each loop.
    pub(super) loop_samples: Vec<Vec<u32>>,
    /// `[segment][sample]` pallets on each segment, when enabled.
    pub(super) seg_samples: Option<Vec<Vec<u32>>>,
    pub(super) log: Option<Vec<LogRecord>>,
}

impl Recorder {
    /// Loop samples only, no log.
    pub(super) fn new(p: &Plant) -> Recorder {
        Recorder {
            sample_every: SAMPLE_EVERY,
            next_sample: 0,
            loop_samples: vec![
                Vec::with_capacity((p.horizon / SAMPLE_EVERY + 2) as usize);
                p.loops.len()
            ],
            seg_samples: None,
            log: None,
        }
    }
}

impl Sim {
    /// Turns on the event log (see [`Sim::take_log`]).
    pub fn enable_log(&mut self) {
        self.rec.log = Some(Vec::with_capacity(1 << 16));
    }

    /// Also sample every segment's and connector's occupancy (pallets on it)
    /// with the loop samples; see [`Sim::segment_samples`].
    pub fn enable_segment_samples(&mut self) {
        self.rec.seg_samples = Some(vec![Vec::new(); self.st.segs.len()]);
    }

    /// `[segment][sample]` pallets on each segment (plant segment order),
    /// sampled every `Kpis::sample_every` ticks; None unless enabled.
    pub fn segment_samples(&self) -> Option<&Vec<Vec<u32>>> {
        self.rec.seg_samples.as_ref()
    }

    /// The pallets on every segment, head first, with the tick each reaches
    /// (or reached) the segment's end: `(segment, pallet, ready)`. At t = 0
    /// this is the initial placement, which the event log does not record.
    pub fn segment_contents(&self) -> Vec<(u32, u32, Tick)> {
        let mut out = Vec::new();
        for (s, seg) in self.st.segs.iter().enumerate() {
            for slot in seg.ring.iter(&self.st.slots) {
                out.push((s as u32, slot.pallet.raw(), slot.ready));
            }
        }
        out
    }

    /// The event log so far, left in place (empty unless enabled).
    pub fn log_records(&self) -> &[LogRecord] {
        self.rec.log.as_deref().unwrap_or_default()
    }

    /// The event log so far (empty unless enabled).
    pub fn take_log(&mut self) -> Vec<LogRecord> {
        self.rec
            .log
            .as_mut()
            .map(std::mem::take)
            .unwrap_or_default()
    }

    pub(super) fn log(&mut self, kind: LogKind, entity: u32, pallet: PalletId, info: u32) {
        if let Some(l) = self.rec.log.as_mut() {
            l.push(LogRecord {
                tick: self.now,
                kind,
                entity,
                pallet: pallet.raw(),
                info,
            });
        }
    }

    pub(super) fn sample_until(&mut self, t: Tick) {
        let r = &mut self.rec;
        while r.next_sample <= t && r.next_sample < self.plant.horizon {
            for (v, &n) in r.loop_samples.iter_mut().zip(self.st.loop_pallets.iter()) {
                v.push(n);
            }
            if let Some(ss) = r.seg_samples.as_mut() {
                for (v, seg) in ss.iter_mut().zip(self.st.segs.iter()) {
                    v.push(seg.ring.len);
                }
            }
            r.next_sample += r.sample_every;
        }
    }
}
