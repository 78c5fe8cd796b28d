//! The engine's state tables: segments (with their FIFOs), points (with their
//! buffers), junctions, pallets, the storages' stock and order book, and the
//! phase-2 bitsets. [`Tables::new`] lays them out for a plant and
//! [`Tables::check_plant_ids`] checks every id they take from it.

use super::counters::PointAcc;
use super::ring::Ring;
use super::table::Table;
use crate::model::plant::{
    JunctionId, LoopId, MergeId, NodeRole, PalletId, Plant, PointId, PointKind, SegmentId, Tick,
};
use crate::sim::kpi::JunctionKpi;
use std::collections::VecDeque;

/// "No request": later than any tick.
pub(super) const NO_REQ: Tick = Tick::MAX;
/// "Never": long enough ago that any headway has passed.
pub(super) const FAR_PAST: Tick = Tick::MIN / 4;

/// Where a segment ends.
#[derive(Clone, Copy, PartialEq, Eq, Debug)]
pub(super) enum End {
    Point(PointId),
    Junction(JunctionId),
    /// The loop input of a merge; the merge's output segment.
    MergeLoop(SegmentId),
    /// The connector input of a merge; the merge's output segment.
    MergeConn(SegmentId),
}

/// What feeds a segment.
#[derive(Clone, Copy, PartialEq, Eq, Debug)]
pub(super) enum Feed {
    Point(PointId),
    Merge(MergeId),
    Junction(JunctionId),
}

/// What a point's server does with its buffer's head.
#[derive(Clone, Copy, PartialEq, Eq, Debug)]
pub(super) enum Job {
    Idle,
    Load,
    PutAway,
    Retrieve,
    Unload,
}

/// A point's server.
#[derive(Clone, Copy, PartialEq, Eq, Debug)]
pub(super) enum Server {
    Idle,
    Busy,
    /// Finished; holding the buffer's head until the exit admits it.
    Done,
}

/// A pallet's errand.
#[derive(Clone, Copy, Debug)]
pub(super) struct Pallet {
    /// Destination point, or NONE when empty.
    pub(super) dest: PointId,
    /// Outgoing point of the order this pallet serves (loaded retrievals and
    /// empties that reserved a retrieval), NONE otherwise.
    pub(super) order_out: PointId,
    /// Arrival tick of that order.
    pub(super) order_tick: Tick,
}

impl Pallet {
    /// An empty pallet serving no order.
    pub(super) const EMPTY: Pallet = Pallet {
        dest: PointId::NONE,
        order_out: PointId::NONE,
        order_tick: 0,
    };
}

/// One place of a segment's FIFO.
#[derive(Clone, Copy, Debug)]
pub(super) struct Slot {
    /// Entry tick + travel.
    pub(super) ready: Tick,
    pub(super) pallet: PalletId,
}

/// A segment's run-time state; its FIFO is a [`Ring`] over [`Tables::slots`].
#[derive(Clone)]
pub(super) struct Seg {
    pub(super) ring: Ring,
    /// Ticks from entry to the end, unobstructed, and the least between two
    /// entries (or two departures); both from the plant.
    pub(super) travel: Tick,
    pub(super) headway: Tick,
    pub(super) end: End,
    pub(super) feed: Feed,
    /// Upstream segments of a merge-fed segment: [loop input, connector].
    pub(super) up: [SegmentId; 2],
    /// Loop index, NONE for a connector.
    pub(super) loop_id: LoopId,
    /// Ticks of the last entry and the last departure, which the headway
    /// counts from.
    pub(super) last_entry: Tick,
    pub(super) last_dep: Tick,
    /// The head has reached the end and waits there (for a point's buffer,
    /// a junction or a merge's admission).
    pub(super) head_at_end: bool,
    /// Tick of each class's pending request to enter, [`NO_REQ`] if none:
    /// class 0 is loop traffic (a pallet passing the point feeding it, a
    /// merge's loop input), class 1 the point's exit or the merge's connector.
    pub(super) req: [Tick; 2],
    /// Sums of entry and of departure ticks: the occupancy integral up to
    /// `end` is `dep_sum - entry_sum + len * end` (connector KPIs), kept as
    /// two additions per move instead of an integral updated at every move.
    pub(super) entry_sum: i64,
    pub(super) dep_sum: i64,
    /// Phase 2: the class this segment admits (when its admit bit is set).
    pub(super) admit_class: u8,
}

/// A point's run-time state; its buffer is a [`Ring`] over [`Tables::pbuf`].
#[derive(Clone)]
pub(super) struct Pt {
    pub(super) kind: PointKind,
    /// Index within its kind: into the dock tables (incoming) or the stock
    /// and order tables (storage).
    pub(super) local: u32,
    pub(super) process: Tick,
    pub(super) seg_in: SegmentId,
    pub(super) seg_out: SegmentId,
    pub(super) buf: Ring,
    pub(super) server: Server,
    pub(super) job: Job,
    pub(super) acc: PointAcc,
}

/// A junction's server.
#[derive(Clone, Copy, PartialEq, Eq, Debug)]
pub(super) enum JState {
    Idle,
    Serving,
    /// Served; waiting for an output.
    Waiting,
}

/// A junction's run-time state.
#[derive(Clone)]
pub(super) struct Jn {
    pub(super) process: Tick,
    pub(super) seg_in: SegmentId,
    /// Outputs: [stay on the loop, the connector].
    pub(super) out: [SegmentId; 2],
    pub(super) loop_id: LoopId,
    pub(super) state: JState,
    /// The pallet served or waiting, [`PalletId::NONE`] when idle.
    pub(super) holding: PalletId,
    /// The output asked for (index into `out`), and since when.
    pub(super) chosen: u8,
    pub(super) req_tick: Tick,
    /// Tick of the last phase 2 that judged this junction.
    pub(super) judged: Tick,
    pub(super) kpi: JunctionKpi,
}

/// Every table of the engine's state, each of fixed length.
#[derive(Clone)]
pub(super) struct Tables {
    pub(super) segs: Table<Seg, SegmentId>,
    /// Every segment's FIFO places, segment after segment.
    pub(super) slots: Table<Slot>,
    pub(super) pts: Table<Pt, PointId>,
    /// Every point's buffer places, point after point.
    pub(super) pbuf: Table<PalletId>,
    pub(super) jns: Table<Jn, JunctionId>,
    pub(super) pallets: Table<Pallet, PalletId>,
    /// Bitset of segments to look at in phase 2.
    pub(super) dirty: Table<u64, usize>,
    /// Bitset of segments admitting this phase 2, and the class each admits.
    pub(super) admit_bits: Table<u64, usize>,
    /// Per incoming point: goods waiting at the dock.
    pub(super) dock: Table<u32>,
    /// Per incoming point: empties in its buffer.
    pub(super) queued_empties: Table<u32>,
    /// Per storage: stock.
    pub(super) stock: Table<i64>,
    /// Per storage: stock promised to orders.
    pub(super) committed: Table<u32>,
    /// Per storage: orders (outgoing point, tick) no pallet has reserved yet.
    pub(super) unreserved: Table<VecDeque<(PointId, Tick)>>,
    /// Per storage: In(s) and Out(s) (docs/semantics.md).
    pub(super) in_s: Table<u32>,
    pub(super) out_s: Table<u32>,
    /// Orders (outgoing point, tick) not yet assigned to a storage.
    pub(super) waiting_orders: VecDeque<(PointId, Tick)>,
    pub(super) loop_pallets: Table<u32, LoopId>,
}

impl Tables {
    /// The tables of `p` at t = 0, before any pallet is placed.
    pub(super) fn new(p: &Plant) -> Tables {
        let ns = p.storages.len();
        let (segs, n_slots) = segments(p);
        let (pts, n_buf) = points(p);
        Tables {
            segs: segs.into(),
            slots: vec![
                Slot {
                    ready: 0,
                    pallet: PalletId::NONE
                };
                n_slots as usize
            ]
            .into(),
            pts: pts.into(),
            pbuf: vec![PalletId::NONE; n_buf as usize].into(),
            jns: junctions(p).into(),
            pallets: vec![Pallet::EMPTY; p.initial.iter().map(|&n| n as usize).sum()].into(),
            dirty: vec![0; p.segments.len().div_ceil(64)].into(),
            admit_bits: vec![0; p.segments.len().div_ceil(64)].into(),
            dock: vec![0; p.incoming.len()].into(),
            queued_empties: vec![0; p.incoming.len()].into(),
            stock: p
                .storages
                .iter()
                .map(|&s| p.points[s].initial_stock as i64)
                .collect::<Vec<_>>()
                .into(),
            committed: vec![0; ns].into(),
            unreserved: (0..ns)
                .map(|_| VecDeque::with_capacity(64))
                .collect::<Vec<_>>()
                .into(),
            in_s: vec![0; ns].into(),
            out_s: vec![0; ns].into(),
            waiting_orders: VecDeque::with_capacity(1024),
            loop_pallets: vec![0; p.loops.len()].into(),
        }
    }

    /// Checks that every id the engine takes from the plant indexes its
    /// table, which is what lets [`Table`] skip the bounds checks. O(plant).
    pub(super) fn check_plant_ids(&self, p: &Plant) {
        for seg in self.segs.iter() {
            match seg.end {
                End::Point(x) => self.pts.check_ids("point", [x]),
                End::Junction(j) => self.jns.check_ids("junction", [j]),
                End::MergeLoop(d) | End::MergeConn(d) => self.segs.check_ids("segment", [d]),
            }
            match seg.feed {
                Feed::Point(x) => self.pts.check_ids("point", [x]),
                Feed::Junction(j) => self.jns.check_ids("junction", [j]),
                Feed::Merge(_) => {}
            }
            self.segs.check_ids("segment", seg.up);
            self.loop_pallets.check_ids("loop", [seg.loop_id]);
        }
        for pt in self.pts.iter() {
            self.segs.check_ids("segment", [pt.seg_in, pt.seg_out]);
            match pt.kind {
                PointKind::Incoming => self.dock.check_ids("incoming point", [pt.local]),
                PointKind::Storage => self.stock.check_ids("storage", [pt.local]),
                PointKind::Outgoing => {}
            }
        }
        for jn in self.jns.iter() {
            self.segs
                .check_ids("segment", [jn.seg_in, jn.out[0], jn.out[1]]);
            self.loop_pallets.check_ids("loop", [jn.loop_id]);
        }
        for pref in &p.order_pref {
            self.stock.check_ids("storage", pref.iter().copied());
        }
        let points = p.incoming.iter().chain(&p.storages).chain(&p.outgoing);
        self.pts.check_ids("point", points.copied());
    }
}

/// The segments' states, and how many FIFO places they need in all.
fn segments(p: &Plant) -> (Vec<Seg>, u32) {
    let (rings, n) = Ring::layout(p.segments.iter().map(|s| s.cap));
    let segs = p
        .segments
        .iter()
        .zip(rings)
        .map(|(s, ring)| {
            let end = match p.nodes[s.to].role {
                NodeRole::Point(x) => End::Point(x),
                NodeRole::Junction(j) => End::Junction(j),
                NodeRole::Merge(m) => {
                    let d = p.merges[m].seg_out;
                    if s.is_connector() {
                        End::MergeConn(d)
                    } else {
                        End::MergeLoop(d)
                    }
                }
            };
            let (feed, up) = match p.nodes[s.from].role {
                NodeRole::Point(x) => (Feed::Point(x), [SegmentId::NONE; 2]),
                NodeRole::Junction(j) => (Feed::Junction(j), [SegmentId::NONE; 2]),
                NodeRole::Merge(m) => {
                    let mg = &p.merges[m];
                    (Feed::Merge(m), [mg.seg_loop, mg.seg_conn])
                }
            };
            Seg {
                ring,
                travel: s.travel,
                headway: s.headway,
                end,
                feed,
                up,
                loop_id: s.loop_id,
                last_entry: FAR_PAST,
                last_dep: FAR_PAST,
                head_at_end: false,
                req: [NO_REQ; 2],
                entry_sum: 0,
                dep_sum: 0,
                admit_class: 0,
            }
        })
        .collect();
    (segs, n)
}

/// The points' states, and how many buffer places they need in all.
fn points(p: &Plant) -> (Vec<Pt>, u32) {
    let (rings, n) = Ring::layout(p.points.iter().map(|pt| pt.buffer));
    let pts = p
        .points
        .iter()
        .zip(rings)
        .map(|(pt, buf)| Pt {
            kind: pt.kind,
            local: pt.local,
            process: pt.process,
            seg_in: pt.seg_in,
            seg_out: pt.seg_out,
            buf,
            server: Server::Idle,
            job: Job::Idle,
            acc: PointAcc::default(),
        })
        .collect();
    (pts, n)
}

/// The junctions' states.
fn junctions(p: &Plant) -> Vec<Jn> {
    p.junctions
        .iter()
        .map(|j| Jn {
            process: j.process,
            seg_in: j.seg_in,
            out: [j.seg_stay, j.seg_cross],
            loop_id: j.loop_id,
            state: JState::Idle,
            holding: PalletId::NONE,
            chosen: 0,
            req_tick: 0,
            judged: FAR_PAST,
            kpi: JunctionKpi {
                name: p.nodes[j.node].name.clone(),
                ..Default::default()
            },
        })
        .collect()
}
