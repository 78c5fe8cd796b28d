//! The discrete-event engine: one episode of one plant.
//!
//! [`Sim`] owns all mutable state of an episode and an event queue
//! ([`crate::sim::queue`], a calendar wheel) keyed by integer tick. Each
//! *event source* (a segment's head, a point's server, a junction, a goods
//! stream, the order stream, a segment's retry) has at most one pending event,
//! so the queue stays as small as the plant (about a hundred entries) and
//! never allocates after start. Idle ticks are never visited.
//!
//! A tick is processed in two phases, which is what makes results independent
//! of the order events happen to be scheduled in (and lets a naive
//! tick-stepper, the test-only `sim::oracle`, reproduce them exactly):
//!
//! 1. the tick's events, in canonical order: goods arrivals, order arrivals,
//!    point completions, junction completions, segment-head arrivals (each by
//!    index). A pallet reaching a point enters its buffer or *requests* the
//!    next segment; a finished point *requests* its exit.
//! 2. admissions: every segment with pending requests that has room and whose
//!    headway has passed admits one, judged on the state after phase 1: the
//!    earliest request wins, ties to loop traffic. A junction's pallet takes
//!    its chosen output, else the other (an override), else waits. All
//!    admissions of a tick are simultaneous: a place freed by one is usable
//!    from the next tick.
//!
//! See `docs/semantics.md` for every rule.
//!
//! # Cost
//!
//! On three_loop under High an hour is about 137 600 events over 35 000
//! visited ticks and about 44 M instructions (callgrind), some 320 an event,
//! none of it allocation:
//!
//! - [`Sim::next_decision`], per visited tick: one summary-word scan for the
//!   next tick, then one wheel pop per event (a trailing-zero count) and the
//!   handler; per tick, phase 2 over the dirty bitset.
//! - a segment-head arrival: O(1), a ring read and one bit marking the
//!   requested segment dirty (or the point's entry test).
//! - phase 2: O(1) per dirty segment to judge, and per admission one
//!   departure and one entry (two ring updates) and at most four wheel
//!   insertions (the new heads' arrivals, retries), each a few bit operations.
//! - [`Sim::act`] is O(1).
//! - an order arrival or a put-away: per order it assigns, a scan of the
//!   storages nearest the order's outgoing point.
//!
//! The engine's state sits in fixed-length tables (`table::Table`) that skip
//! bounds checks in release builds: every index comes from the plant, checked
//! once when the [`Sim`] is built, or from the engine's own rings. Dropping
//! the checks saved about 15 % of an hour's instructions.

use crate::decision::{AgentClass, Pending, View};
use crate::model::plant::{JunctionId, PalletId, Plant, PointId, PointKind, SegmentId, Tick, NONE};
use crate::rng::Streams;
use crate::sim::queue::{EventQueue, QueueKind};
use arrivals::Arrivals;
use checks::Checks;
use counters::Counters;
use counters::TimeState;
use log::Recorder;
use obs::Observation;
use rand::Rng;
use source::{Source, Sources};
use state::{End, Feed, JState, Job, Pallet, Server, Slot, Tables, NO_REQ};
use std::sync::Arc;

mod arrivals;
mod checks;
mod counters;
mod drive;
mod log;
mod obs;
mod report;
mod ring;
mod source;
mod state;
mod table;

pub use drive::{drive, Hooks, Progress};
pub use log::{LogKind, LogRecord};
pub use obs::{IN_SCALE, OUT_IN_SCALE};

/// One episode of a plant.
///
/// Cloning forks the episode: the copy carries the same random streams, so
/// it meets the same future goods and orders as the original. That is what
/// counterfactual and lookahead studies need (try an action on a copy, keep
/// the original); see `study::headroom`.
///
/// Its parts, each in a module of its own: the state tables (`state`), the
/// KPI accumulators (`counters`), the log and samples (`log`), the invariant
/// checks (`checks`) and the observation (`obs`); the rest is the clock, the
/// event queue (keys from `source`) and the decision in progress.
#[derive(Clone)]
pub struct Sim {
    plant: Arc<Plant>,
    horizon: Tick,
    seed: u64,
    now: Tick,
    /// Phase 1 of `now` is under way (events may remain in the queue).
    in_tick: bool,
    in_phase2: bool,
    /// A point whose `touch` is put off while a put-away finishes.
    suppress_touch: PointId,
    queue: EventQueue,
    src: Sources,
    /// Some pallet event fell beyond the horizon (so no gridlock).
    moves_after_horizon: bool,
    st: Tables,
    goods: Vec<Arrivals>,
    orders: Arrivals,
    pending: Option<Pending>,
    pending_pallet: PalletId,
    finished: bool,
    kpi: Counters,
    rec: Recorder,
    checks: Checks,
    obs: Observation,
}

impl Sim {
    /// A fresh episode at t = 0. Randomness for arrivals and orders comes from
    /// `seed`; policies draw from their own stream (see [`Streams`]).
    pub fn new(plant: Arc<Plant>, seed: u64) -> Sim {
        Sim::with_queue(plant, seed, QueueKind::default())
    }

    /// [`Sim::new`] with a chosen event-queue implementation (results are
    /// identical; only speed differs).
    pub fn with_queue(plant: Arc<Plant>, seed: u64, kind: QueueKind) -> Sim {
        let streams = Streams::new(seed);
        let p = &*plant;
        let src = Sources::new(p);
        let goods = p
            .incoming
            .iter()
            .enumerate()
            .map(|(i, &pi)| Arrivals::new(streams.goods(i), p.points[pi].arrival_rate_per_tick))
            .collect();
        let st = Tables::new(p);
        st.check_plant_ids(p);
        let mut sim = Sim {
            horizon: p.horizon,
            seed,
            now: 0,
            in_tick: false,
            in_phase2: false,
            suppress_touch: PointId::NONE,
            queue: EventQueue::new(src.len(), kind),
            src,
            moves_after_horizon: false,
            st,
            goods,
            orders: Arrivals::new(streams.orders(), p.order_rate_per_tick),
            pending: None,
            pending_pallet: PalletId::NONE,
            finished: false,
            kpi: Counters::new(p),
            rec: Recorder::new(p),
            checks: Checks::default(),
            obs: Observation::new(p),
            plant: plant.clone(),
        };
        sim.place_initial_pallets();
        for i in 0..sim.goods.len() {
            let t = sim.goods[i].tick();
            sim.schedule(Source::Goods(i as u32), t);
        }
        let t = sim.orders.tick();
        sim.schedule(Source::Orders, t);
        sim
    }

    fn place_initial_pallets(&mut self) {
        let plant = self.plant.clone();
        let mut id = 0;
        for (s, &n) in SegmentId::all(plant.initial.len()).zip(&plant.initial) {
            for k in 0..n as i64 {
                // Evenly spaced, the k-th nearest the end at (k + 1/2) / n of the way.
                let ready = self.st.segs[s].travel * (2 * k + 1) / (2 * n as i64);
                self.seg_push(s, PalletId::new(id), ready);
                id += 1;
            }
            if let Some(l) = plant.segments[s].loop_id.get() {
                self.st.loop_pallets[l] += n;
            }
            if n > 0 {
                self.promote(s);
            }
        }
    }

    /// Replaces the future goods and orders (every arrival after the
    /// current tick) with fresh draws from `seed`'s streams, keeping the
    /// plant's state: a fork that no longer knows what is coming, for
    /// non-clairvoyant rollouts (`study::headroom`). Goods and orders of the
    /// current tick have been handled by the time a decision is pending,
    /// since their events come first in a tick. O(streams).
    pub fn refresh_future(&mut self, seed: u64) {
        let streams = Streams::new(seed);
        let from = (self.now + 1) as f64;
        for i in 0..self.goods.len() {
            let rate = self.goods[i].rate;
            self.goods[i] = Arrivals::fresh(streams.goods(i), rate, from);
            let src = Source::Goods(i as u32);
            self.queue.cancel(self.src.key(src));
            let t = self.goods[i].tick();
            self.schedule(src, t);
        }
        self.orders = Arrivals::fresh(streams.orders(), self.orders.rate, from);
        self.queue.cancel(self.src.key(Source::Orders));
        let t = self.orders.tick();
        self.schedule(Source::Orders, t);
    }

    /// The plant.
    pub fn plant(&self) -> &Arc<Plant> {
        &self.plant
    }

    /// Current tick.
    pub fn now(&self) -> Tick {
        self.now
    }

    /// Completions counted so far (put-aways + shipments).
    pub fn throughput(&self) -> u64 {
        self.kpi.throughput
    }

    /// Whether the episode is over (horizon reached or gridlock).
    pub fn is_done(&self) -> bool {
        self.finished
    }

    /// The decision the engine waits for, if any.
    pub fn pending(&self) -> Option<Pending> {
        self.pending
    }

    /// What policies may look at.
    pub fn view(&self) -> View<'_> {
        View {
            plant: &self.plant,
            in_s: &self.st.in_s,
            out_s: &self.st.out_s,
            loop_pallets: &self.st.loop_pallets,
            tick: self.now,
        }
    }

    /// Whether no pallet source (point, junction, segment head or retry) has
    /// an event pending. O(1) while the queue holds more events than there are
    /// goods and order streams (nearly always), else O(streams).
    fn no_pallet_event(&self) -> bool {
        let n = self.queue.len();
        let first = self.src.first_pallet_key();
        n <= first as usize
            && (0..first)
                .filter(|&s| self.queue.scheduled(s).is_some())
                .count()
                == n
    }

    /// Schedules `src` at `tick`, keeping the earlier one if already scheduled.
    /// Cost: one wheel insertion (a few bit operations).
    #[inline(always)]
    fn schedule(&mut self, src: Source, tick: Tick) {
        if tick >= self.horizon {
            if tick != Tick::MAX && src.is_pallet() {
                // A pallet will move, just not within this episode.
                self.moves_after_horizon = true;
            }
            return;
        }
        self.queue.schedule_min(self.src.key(src), tick);
    }

    /// Runs until the next decision (returned) or the end of the episode (None).
    /// Call [`Sim::act`] before calling this again.
    pub fn next_decision(&mut self) -> Option<Pending> {
        if let Some(p) = self.pending {
            return Some(p);
        }
        while !self.finished {
            if self.in_tick {
                // Phase 1: the tick's events, in source order.
                while let Some(src) = self.queue.pop_now() {
                    self.kpi.events += 1;
                    self.handle(src);
                    if self.checks.on {
                        self.record_violation("event");
                    }
                    if self.pending.is_some() {
                        return self.pending;
                    }
                }
                self.in_phase2 = true;
                self.phase2();
                self.in_phase2 = false;
                if self.checks.on {
                    self.record_violation("admissions");
                }
                self.in_tick = false;
            }
            let next = self.queue.next_tick().unwrap_or(self.plant.horizon);
            if !self.moves_after_horizon && self.no_pallet_event() && !self.can_ever_move() {
                self.kpi.gridlock = Some(self.now);
                self.finish(self.now);
                break;
            }
            if next >= self.plant.horizon {
                self.finish(self.plant.horizon);
                break;
            }
            if next >= self.rec.next_sample {
                self.sample_until(next);
            }
            self.queue.advance_to(next);
            self.now = next;
            self.in_tick = true;
        }
        None
    }

    /// Answers the pending decision with `action` (a storage index for an
    /// incoming agent; 0 stay / 1 cross for a junction). Out-of-range actions
    /// are clamped to the last valid one.
    pub fn act(&mut self, action: u32) {
        let Some(pd) = self.pending.take() else {
            return;
        };
        self.kpi.decisions[pd.agent as usize] += 1;
        self.log(LogKind::Decide, pd.agent, self.pending_pallet, action);
        match pd.class {
            AgentClass::Incoming => {
                let k = action.min(self.plant.storages.len() as u32 - 1);
                let p = self.plant.incoming[pd.local as usize];
                let pallet = self.pending_pallet;
                self.st.pallets[pallet].dest = self.plant.storages[k as usize];
                self.st.in_s[k] += 1;
                self.point_finished(p);
            }
            AgentClass::Junction => {
                let c = action.min(1) as u8;
                let j = JunctionId::new(pd.local);
                self.st.jns[j].kpi.decisions += 1;
                self.junction_request(j, c);
            }
        }
        self.pending_pallet = PalletId::NONE;
    }

    /// Handles the event of queue key `key`.
    fn handle(&mut self, key: u32) {
        match self.src.source(key) {
            Source::Arrive(s) => self.head_arrives(s),
            Source::Wake(s) => self.mark_dirty(s),
            Source::Goods(i) => self.goods_arrive(i),
            Source::Orders => self.orders_arrive(),
            Source::Point(p) => self.point_done(p),
            Source::Junction(j) => self.junction_done(j),
        }
    }

    /// The tick's goods arrive at the i-th incoming point.
    fn goods_arrive(&mut self, i: u32) {
        let t = self.now;
        let gi = i as usize;
        while self.goods[gi].tick() == t {
            self.st.dock[i] += 1;
            self.kpi.goods_arrived += 1;
            self.log(
                LogKind::Goods,
                self.plant.incoming[gi].raw(),
                PalletId::NONE,
                NONE,
            );
            self.goods[gi].advance();
        }
        let nt = self.goods[gi].tick();
        self.schedule(Source::Goods(i), nt);
        let p = self.plant.incoming[gi];
        self.start_job(p);
        self.touch(p);
    }

    /// The tick's orders arrive, each assigned to a storage if one has stock.
    fn orders_arrive(&mut self) {
        let t = self.now;
        while self.orders.tick() == t {
            let u: f64 = self.orders.rng.gen();
            self.orders.advance();
            let o = self.pick_outgoing(u);
            self.kpi.orders_arrived += 1;
            self.log(LogKind::Order, o.raw(), PalletId::NONE, NONE);
            self.st.waiting_orders.push_back((o, t));
            self.assign_waiting();
        }
        let nt = self.orders.tick();
        self.schedule(Source::Orders, nt);
    }

    fn pick_outgoing(&self, u: f64) -> PointId {
        let p = &*self.plant;
        let mut acc = 0.0;
        for &o in &p.outgoing {
            acc += p.points[o].demand_weight;
            if u < acc {
                return o;
            }
        }
        *p.outgoing
            .last()
            .expect("validated: at least one outgoing point")
    }

    /// Assigns waiting orders, oldest first, while some storage has free stock.
    fn assign_waiting(&mut self) {
        while let Some(&(o, tick)) = self.st.waiting_orders.front() {
            let Some(k) = self.nearest_free_stock(o) else {
                break;
            };
            self.st.waiting_orders.pop_front();
            self.st.unreserved[k].push_back((o, tick));
            self.st.committed[k] += 1;
            self.st.out_s[k] += 1;
            self.log(LogKind::Assign, k, PalletId::NONE, o.raw());
            let sp = self.plant.storages[k as usize];
            self.touch(sp);
        }
    }

    fn nearest_free_stock(&self, o: PointId) -> Option<u32> {
        let p = &*self.plant;
        let ol = p.points[o].local as usize;
        let mut best: Option<(Tick, i64, u32)> = None;
        for (idx, &k) in p.order_pref[ol].iter().enumerate() {
            let d = p.order_dist[ol][idx];
            if let Some((bd, _, _)) = best {
                if d > bd {
                    break;
                }
            }
            let free = self.st.stock[k] - self.st.committed[k] as i64;
            if free > 0 {
                match best {
                    Some((_, bf, bk)) if free < bf || (free == bf && k > bk) => {}
                    _ => best = Some((d, free, k)),
                }
            }
        }
        best.map(|b| b.2)
    }

    #[inline(always)]
    fn wants_empty(&self, p: PointId) -> bool {
        let pt = &self.st.pts[p];
        match pt.kind {
            PointKind::Incoming => self.st.dock[pt.local] > self.st.queued_empties[pt.local],
            PointKind::Storage => !self.st.unreserved[pt.local].is_empty(),
            PointKind::Outgoing => false,
        }
    }

    #[inline(always)]
    fn can_enter(&self, p: PointId, pallet: PalletId) -> bool {
        let pt = &self.st.pts[p];
        if !pt.buf.has_room() {
            return false;
        }
        let dest = self.st.pallets[pallet].dest;
        dest == p || (dest.is_none() && self.wants_empty(p))
    }

    /// The head of segment s: (pallet, ready tick). O(1); s must be non-empty.
    #[inline(always)]
    fn seg_front(&self, s: SegmentId) -> Slot {
        self.st.segs[s].ring.front(&self.st.slots)
    }

    /// Appends a pallet to segment s's FIFO (no bookkeeping). O(1).
    #[inline(always)]
    fn seg_push(&mut self, s: SegmentId, pallet: PalletId, ready: Tick) {
        let st = &mut self.st;
        st.segs[s].ring.push(&mut st.slots, Slot { ready, pallet });
    }

    /// The head of point p's buffer. O(1); the buffer must be non-empty.
    #[inline]
    fn buf_front(&self, p: PointId) -> PalletId {
        self.st.pts[p].buf.front(&self.st.pbuf)
    }

    /// Removes the head of segment s (it has just left at `now`). O(1): the
    /// ring pop, the occupancy integral, and at most two wheel insertions
    /// (the new head's arrival, a retry).
    #[inline(always)]
    fn depart(&mut self, s: SegmentId) -> PalletId {
        let t = self.now;
        let seg = &mut self.st.segs[s];
        let pallet = seg.ring.pop(&self.st.slots).pallet;
        seg.dep_sum += t;
        seg.last_dep = t;
        seg.head_at_end = false;
        self.promote(s);
        // Room appeared: a waiting request may now be admitted.
        if self.has_request(s) {
            if !self.in_phase2 {
                self.mark_dirty(s);
            } else {
                let seg = &self.st.segs[s];
                let w = (t + 1).max(seg.last_entry + seg.headway);
                self.schedule(Source::Wake(s), w);
            }
        }
        pallet
    }

    #[inline(always)]
    fn has_request(&self, s: SegmentId) -> bool {
        let seg = &self.st.segs[s];
        match seg.feed {
            Feed::Junction(j) => self.st.jns[j].state == JState::Waiting,
            _ => seg.req[0] != NO_REQ || seg.req[1] != NO_REQ,
        }
    }

    /// Schedules the arrival of s's new head, if any. O(1).
    #[inline(always)]
    fn promote(&mut self, s: SegmentId) {
        let seg = &self.st.segs[s];
        if seg.ring.len > 0 {
            let ready = seg.ring.front(&self.st.slots).ready;
            let at = ready.max(seg.last_dep + seg.headway);
            // The previous head's arrival has fired (it departed from the
            // end), so nothing is scheduled for this source.
            debug_assert!(self
                .queue
                .scheduled(self.src.key(Source::Arrive(s)))
                .is_none());
            self.schedule(Source::Arrive(s), at);
        }
    }

    /// Asks phase 2 to look at s. O(1): one bit.
    #[inline(always)]
    fn mark_dirty(&mut self, s: SegmentId) {
        self.st.dirty[s.index() / 64] |= 1 << (s.raw() % 64);
    }

    /// A pallet enters segment s at `now`. O(1).
    #[inline(always)]
    fn push_into(&mut self, s: SegmentId, pallet: PalletId) {
        let t = self.now;
        let seg = &mut self.st.segs[s];
        seg.entry_sum += t;
        seg.last_entry = t;
        let ready = t + seg.travel;
        self.seg_push(s, pallet, ready);
        if self.st.segs[s].ring.len == 1 {
            self.promote(s);
        }
        if self.rec.log.is_some() {
            let dest = self.st.pallets[pallet].dest;
            self.log(LogKind::Admit, s.raw(), pallet, dest.raw());
        }
    }

    #[inline(always)]
    fn head_arrives(&mut self, s: SegmentId) {
        let t = self.now;
        self.st.segs[s].head_at_end = true;
        let pallet = self.seg_front(s).pallet;
        match self.st.segs[s].end {
            End::Point(p) => {
                if self.can_enter(p, pallet) {
                    self.enter_point(p);
                } else {
                    let d = self.st.pts[p].seg_out;
                    self.st.segs[d].req[0] = t;
                    self.mark_dirty(d);
                }
            }
            End::Junction(j) => {
                if self.st.jns[j].state == JState::Idle {
                    self.start_service(j);
                }
            }
            End::MergeLoop(d) => {
                self.st.segs[d].req[0] = t;
                self.mark_dirty(d);
            }
            End::MergeConn(d) => {
                self.st.segs[d].req[1] = t;
                self.mark_dirty(d);
            }
        }
    }

    /// The head of p's input segment enters p's buffer.
    fn enter_point(&mut self, p: PointId) {
        let s = self.st.pts[p].seg_in;
        let pallet = self.depart(s);
        let st = &mut self.st;
        st.pts[p].buf.push(&mut st.pbuf, pallet);
        let pt = &self.st.pts[p];
        let kind = pt.kind;
        let local = pt.local;
        if self.st.pallets[pallet].dest.is_none() {
            match kind {
                PointKind::Incoming => self.st.queued_empties[local] += 1,
                PointKind::Storage => {
                    let (o, tick) = self.st.unreserved[local]
                        .pop_front()
                        .expect("an empty enters a storage only for a retrieval");
                    let pl = &mut self.st.pallets[pallet];
                    pl.order_out = o;
                    pl.order_tick = tick;
                }
                PointKind::Outgoing => {}
            }
        }
        self.log(LogKind::Enter, p.raw(), pallet, NONE);
        self.start_job(p);
        self.touch(p);
    }

    /// Starts processing the buffer's head if the server is free.
    fn start_job(&mut self, p: PointId) {
        let pt = &self.st.pts[p];
        if pt.server != Server::Idle {
            return;
        }
        if pt.buf.len == 0 {
            return;
        }
        let head = self.buf_front(p);
        let local = pt.local;
        let job = match pt.kind {
            PointKind::Incoming => {
                if self.st.dock[local] == 0 {
                    return;
                }
                self.st.dock[local] -= 1;
                self.st.queued_empties[local] -= 1;
                Job::Load
            }
            PointKind::Storage => {
                if self.st.pallets[head].dest == p {
                    Job::PutAway
                } else {
                    self.st.stock[local] -= 1;
                    self.st.committed[local] -= 1;
                    Job::Retrieve
                }
            }
            PointKind::Outgoing => Job::Unload,
        };
        let pt = &mut self.st.pts[p];
        if job == Job::Retrieve {
            pt.acc.retrievals += 1;
        }
        pt.server = Server::Busy;
        pt.job = job;
        let done = self.now + pt.process;
        self.schedule(Source::Point(p), done);
        self.log(LogKind::Start, p.raw(), head, job as u32 - 1);
    }

    fn point_done(&mut self, p: PointId) {
        let t = self.now;
        let pallet = self.buf_front(p);
        self.log(LogKind::Done, p.raw(), pallet, NONE);
        let local = self.st.pts[p].local;
        match self.st.pts[p].job {
            Job::Load => {
                self.st.pts[p].acc.completions += 1;
                self.pending = Some(Pending {
                    agent: local,
                    class: AgentClass::Incoming,
                    local,
                    tick: t,
                });
                self.pending_pallet = pallet;
                // `act` finishes this event.
            }
            Job::PutAway => {
                self.st.pts[p].acc.completions += 1;
                self.st.stock[local] += 1;
                self.st.in_s[local] -= 1;
                self.kpi.throughput += 1;
                self.kpi.putaways += 1;
                self.st.pallets[pallet].dest = PointId::NONE;
                // Rule 5: assignment, then the reuse test, then re-tests.
                self.suppress_touch = p;
                self.assign_waiting();
                self.suppress_touch = PointId::NONE;
                if let Some((o, tick)) = self.st.unreserved[local].pop_front() {
                    let pl = &mut self.st.pallets[pallet];
                    pl.order_out = o;
                    pl.order_tick = tick;
                    let pt = &mut self.st.pts[p];
                    pt.server = Server::Idle;
                    self.start_job(p);
                } else {
                    self.point_finished(p);
                }
                self.touch(p);
            }
            Job::Retrieve => {
                let pl = &mut self.st.pallets[pallet];
                pl.dest = pl.order_out;
                self.point_finished(p);
            }
            Job::Unload => {
                self.st.pts[p].acc.completions += 1;
                self.kpi.throughput += 1;
                self.kpi.shipped += 1;
                self.kpi.orders_completed += 1;
                let pl = &mut self.st.pallets[pallet];
                self.kpi.lead_sum += t - pl.order_tick;
                *pl = Pallet::EMPTY;
                self.point_finished(p);
            }
            Job::Idle => unreachable!("a completion is scheduled only for a busy point"),
        }
    }

    /// The head of p is finished and asks for the exit.
    fn point_finished(&mut self, p: PointId) {
        let t = self.now;
        let pt = &mut self.st.pts[p];
        pt.server = Server::Done;
        let d = pt.seg_out;
        self.st.segs[d].req[1] = t;
        self.mark_dirty(d);
        self.touch(p);
    }

    /// Keeps time-in-state and occupancy integrals, and re-tests the pallet
    /// waiting at p's entrance: a point's state just changed.
    fn touch(&mut self, p: PointId) {
        if p == self.suppress_touch {
            return;
        }
        let t = self.now;
        let s = self.st.pts[p].seg_in;
        let seg = &self.st.segs[s];
        if seg.head_at_end {
            let head = self.seg_front(s).pallet;
            if self.can_enter(p, head) {
                let d = self.st.pts[p].seg_out;
                self.st.segs[d].req[0] = NO_REQ;
                self.enter_point(p);
                return; // enter_point touched p again
            }
        }
        // Starvation is asked only of an idle server (the usual case is busy
        // or blocked).
        let state = match self.st.pts[p].server {
            Server::Busy => TimeState::Busy,
            Server::Done => TimeState::Blocked,
            Server::Idle if self.wants_empty(p) => TimeState::Starved,
            Server::Idle => TimeState::Idle,
        };
        let pt = &mut self.st.pts[p];
        let mut changed = false;
        if state != pt.acc.state {
            pt.acc.time_in[pt.acc.state as usize] += t - pt.acc.state_since;
            pt.acc.state = state;
            pt.acc.state_since = t;
            changed = true;
        }
        let len = pt.buf.len;
        if len != pt.acc.occ_len {
            pt.acc.occ_area += pt.acc.occ_len as i64 * (t - pt.acc.occ_since);
            pt.acc.occ_len = len;
            pt.acc.occ_since = t;
            pt.acc.occ_max = pt.acc.occ_max.max(len);
            changed = true;
        }
        if changed {
            // What the point's time-in-state and occupancy integrals see,
            // so that a replay can rebuild its KPIs at any tick.
            self.log(
                LogKind::Point,
                p.raw(),
                PalletId::NONE,
                state as u32 + 4 * len,
            );
        }
    }

    fn start_service(&mut self, j: JunctionId) {
        let s = self.st.jns[j].seg_in;
        let pallet = self.depart(s);
        let jn = &mut self.st.jns[j];
        jn.state = JState::Serving;
        jn.holding = pallet;
        jn.kpi.served += 1;
        let done = self.now + jn.process;
        self.log(LogKind::Serve, j.raw(), pallet, NONE);
        self.schedule(Source::Junction(j), done);
    }

    fn junction_done(&mut self, j: JunctionId) {
        let jn = &self.st.jns[j];
        let pallet = jn.holding;
        let dest = self.st.pallets[pallet].dest;
        if dest.is_none() {
            let n_in = self.plant.incoming.len() as u32;
            self.pending = Some(Pending {
                agent: n_in + j.raw(),
                class: AgentClass::Junction,
                local: j.raw(),
                tick: self.now,
            });
            self.pending_pallet = pallet;
        } else {
            let np = self.plant.points.len();
            let c = self.plant.route[j.index() * np + dest.index()];
            self.junction_request(j, c);
        }
    }

    fn junction_request(&mut self, j: JunctionId, c: u8) {
        let t = self.now;
        let jn = &mut self.st.jns[j];
        jn.state = JState::Waiting;
        jn.chosen = c;
        jn.req_tick = t;
        let [a, b] = jn.out;
        self.mark_dirty(a);
        self.mark_dirty(b);
    }

    #[inline(always)]
    fn can_admit(&self, s: SegmentId) -> bool {
        let seg = &self.st.segs[s];
        seg.ring.has_room() && self.now >= seg.last_entry + seg.headway
    }

    /// Ticks until s could admit, if only its headway stops it.
    #[inline(always)]
    fn headway_wake(&mut self, s: SegmentId) {
        let seg = &self.st.segs[s];
        if seg.ring.has_room() && self.now < seg.last_entry + seg.headway {
            let w = seg.last_entry + seg.headway;
            self.schedule(Source::Wake(s), w);
        }
    }

    /// Phase 2 (admissions). Cost: O(dirty segments) to judge, then one
    /// [`Sim::admit`] per admission, in segment order (bit order of the
    /// bitsets, so no sort).
    fn phase2(&mut self) {
        if self.st.dirty.iter().all(|&w| w == 0) {
            return;
        }
        // Decide every admission on the state after phase 1 ...
        for wi in 0..self.st.dirty.len() {
            let mut w = std::mem::take(&mut self.st.dirty[wi]);
            while w != 0 {
                let s = SegmentId::new((wi * 64) as u32 + w.trailing_zeros());
                w &= w - 1;
                self.judge(s);
            }
        }
        // ... then apply them together, in segment order.
        for wi in 0..self.st.admit_bits.len() {
            let mut w = std::mem::take(&mut self.st.admit_bits[wi]);
            while w != 0 {
                let s = SegmentId::new((wi * 64) as u32 + w.trailing_zeros());
                w &= w - 1;
                let c = self.st.segs[s].admit_class;
                self.admit(s, c);
            }
        }
    }

    /// Phase 2's decision for dirty segment s: records an admission (segment
    /// and class) or schedules a retry at the end of a headway. O(1).
    #[inline(always)]
    fn judge(&mut self, s: SegmentId) {
        match self.st.segs[s].feed {
            Feed::Junction(j) => {
                let now = self.now;
                let jn = &mut self.st.jns[j];
                // Both outputs may be dirty; judge the junction once.
                if jn.state != JState::Waiting || jn.judged == now {
                    return;
                }
                jn.judged = now;
                let chosen = jn.out[jn.chosen as usize];
                let other = jn.out[1 - jn.chosen as usize];
                if self.can_admit(chosen) {
                    self.record_admit(chosen, 0);
                } else if self.can_admit(other) {
                    self.record_admit(other, 1);
                } else {
                    self.headway_wake(chosen);
                    self.headway_wake(other);
                }
            }
            _ => {
                let seg = &self.st.segs[s];
                if seg.req[0].min(seg.req[1]) == NO_REQ {
                    return;
                }
                if self.can_admit(s) {
                    let c = u8::from(seg.req[1] < seg.req[0]);
                    self.record_admit(s, c);
                } else {
                    self.headway_wake(s);
                }
            }
        }
    }

    #[inline(always)]
    fn record_admit(&mut self, s: SegmentId, c: u8) {
        self.st.admit_bits[s.index() / 64] |= 1 << (s.raw() % 64);
        self.st.segs[s].admit_class = c;
    }

    fn admit(&mut self, s: SegmentId, c: u8) {
        let t = self.now;
        match self.st.segs[s].feed {
            Feed::Point(p) if c == 0 => {
                self.st.segs[s].req[0] = NO_REQ;
                let u = self.st.pts[p].seg_in;
                let pallet = self.depart(u);
                if self.st.pallets[pallet].dest == p {
                    self.kpi.recirculations += 1;
                }
                self.push_into(s, pallet);
            }
            Feed::Point(p) => {
                self.st.segs[s].req[1] = NO_REQ;
                let st = &mut self.st;
                let pallet = st.pts[p].buf.pop(&st.pbuf);
                let pt = &mut self.st.pts[p];
                pt.server = Server::Idle;
                pt.job = Job::Idle;
                if pt.kind == PointKind::Storage && !self.st.pallets[pallet].dest.is_none() {
                    self.st.out_s[pt.local] -= 1;
                }
                self.push_into(s, pallet);
                self.start_job(p);
                self.touch(p);
            }
            Feed::Merge(_) => {
                self.st.segs[s].req[c as usize] = NO_REQ;
                let u = self.st.segs[s].up[c as usize];
                let pallet = self.depart(u);
                if c == 1 {
                    let l = self.st.segs[s].loop_id;
                    self.st.loop_pallets[l] += 1;
                }
                self.push_into(s, pallet);
            }
            Feed::Junction(j) => {
                let jn = &mut self.st.jns[j];
                let pallet = jn.holding;
                let took = u8::from(jn.out[1] == s);
                if took != jn.chosen {
                    if self.st.pallets[pallet].dest.is_none() {
                        jn.kpi.overrides += 1;
                    } else {
                        jn.kpi.detours += 1;
                    }
                }
                jn.kpi.blocked_ticks += (t - jn.req_tick) as u64;
                if took == 1 {
                    jn.kpi.crossed += 1;
                    let l = jn.loop_id;
                    self.st.loop_pallets[l] -= 1;
                }
                jn.state = JState::Idle;
                jn.holding = PalletId::NONE;
                let u = jn.seg_in;
                self.push_into(s, pallet);
                if self.st.segs[u].head_at_end {
                    self.start_service(j);
                }
            }
        }
        // A loser may still wait for this segment: retry after the headway,
        // unless the segment is now full (its next departure wakes it).
        if self.has_request(s) && self.st.segs[s].ring.has_room() {
            let seg = &self.st.segs[s];
            let w = t + seg.headway;
            self.schedule(Source::Wake(s), w);
        }
    }

    /// With no pallet event pending, only goods or orders can move a pallet:
    /// an empty waiting at an incoming point with room, or at a storage with
    /// free stock and room.
    fn can_ever_move(&self) -> bool {
        let p = &*self.plant;
        for (pi, pt) in self.st.pts.iter().enumerate() {
            let seg = &self.st.segs[pt.seg_in];
            if !seg.head_at_end || !pt.buf.has_room() || seg.ring.len == 0 {
                continue;
            }
            let head = self.seg_front(pt.seg_in).pallet;
            if !self.st.pallets[head].dest.is_none() {
                continue;
            }
            match pt.kind {
                PointKind::Incoming if p.points[pi].arrival_rate_per_tick > 0.0 => return true,
                PointKind::Storage => {
                    let l = pt.local;
                    if self.st.stock[l] - (self.st.committed[l] as i64) > 0
                        && p.order_rate_per_tick > 0.0
                    {
                        return true;
                    }
                }
                _ => {}
            }
        }
        false
    }

    fn finish(&mut self, end: Tick) {
        self.finished = true;
        self.sample_until(end.min(self.plant.horizon - 1));
        self.now = end;
    }
}
