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
//! tick-stepper, [`crate::sim::oracle`], reproduce them exactly):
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

use crate::decision::{AgentClass, Decision, DispatchPolicy, Pending, View};
use crate::model::plant::{NodeRole, Plant, PointKind, Tick, NONE};
use crate::rng::{Stream, Streams};
use crate::sim::kpi::{kind_word, JunctionKpi, Kpis, LoopSeries, PointKpi};
use crate::sim::queue::{EventQueue, QueueKind};
use rand::Rng;
use std::collections::VecDeque;
use std::sync::Arc;
use table::Table;

mod checks;
mod log;
mod obs;
mod report;
mod table;

pub use log::{LogKind, LogRecord};
pub use obs::{IN_SCALE, OUT_IN_SCALE};

const NO_REQ: Tick = Tick::MAX;
const FAR_PAST: Tick = Tick::MIN / 4;

#[derive(Clone, Copy, PartialEq, Eq, Debug)]
enum End {
    Point(u32),
    Junction(u32),
    /// The loop input of a merge; the merge's output segment.
    MergeLoop(u32),
    /// The connector input of a merge; the merge's output segment.
    MergeConn(u32),
}

#[derive(Clone, Copy, PartialEq, Eq, Debug)]
enum Feed {
    Point(u32),
    Merge(u32),
    Junction(u32),
}

#[derive(Clone, Copy, PartialEq, Eq, Debug)]
enum Job {
    Idle,
    Load,
    PutAway,
    Retrieve,
    Unload,
}

#[derive(Clone, Copy, PartialEq, Eq, Debug)]
enum Server {
    Idle,
    Busy,
    /// Finished; holding the buffer's head until the exit admits it.
    Done,
}

#[derive(Clone, Copy, PartialEq, Eq, Debug)]
enum TimeState {
    Busy,
    Blocked,
    Starved,
    Idle,
}

#[derive(Clone, Copy, Debug)]
struct Pallet {
    /// Destination point, or NONE when empty.
    dest: u32,
    /// Outgoing point of the order this pallet serves (loaded retrievals and
    /// empties that reserved a retrieval), NONE otherwise.
    order_out: u32,
    /// Arrival tick of that order.
    order_tick: Tick,
}

impl Pallet {
    /// An empty pallet serving no order.
    const EMPTY: Pallet = Pallet {
        dest: NONE,
        order_out: NONE,
        order_tick: 0,
    };
}

/// One place of a segment's FIFO.
#[derive(Clone, Copy, Debug)]
struct Slot {
    /// Entry tick + travel.
    ready: Tick,
    pallet: u32,
}

/// A segment's run-time state. Its FIFO is a fixed ring of `cap` places in
/// [`Sim::slots`] (from `base`), so a move is two index operations and no
/// segment owns an allocation of its own.
#[derive(Clone)]
struct Seg {
    base: u32,
    cap: u32,
    /// Ring position of the head.
    head: u32,
    /// Pallets on the segment.
    len: u32,
    travel: Tick,
    headway: Tick,
    end: End,
    feed: Feed,
    /// Upstream segments of a merge-fed segment: [loop input, connector].
    up: [u32; 2],
    /// Loop index, NONE for a connector.
    loop_id: u32,
    last_entry: Tick,
    last_dep: Tick,
    head_at_end: bool,
    req: [Tick; 2],
    /// Sums of entry and of departure ticks: the occupancy integral up to
    /// `end` is `dep_sum - entry_sum + len * end` (connector KPIs), kept as
    /// two additions per move instead of an integral updated at every move.
    entry_sum: i64,
    dep_sum: i64,
    /// Phase 2: the class this segment admits (when its admit bit is set).
    admit_class: u8,
}

#[derive(Clone)]
struct Pt {
    kind: PointKind,
    local: u32,
    process: Tick,
    cap: u32,
    seg_in: u32,
    seg_out: u32,
    /// The buffer: a ring of `cap` places in [`Sim::pbuf`] from `buf_base`.
    buf_base: u32,
    buf_head: u32,
    buf_len: u32,
    server: Server,
    job: Job,
    completions: u64,
    retrievals: u64,
    state: TimeState,
    state_since: Tick,
    time_in: [i64; 4],
    occ_area: i64,
    occ_len: u32,
    occ_since: Tick,
    occ_max: u32,
}

#[derive(Clone, Copy, PartialEq, Eq, Debug)]
enum JState {
    Idle,
    Serving,
    /// Served; waiting for an output.
    Waiting,
}

#[derive(Clone)]
struct Jn {
    process: Tick,
    seg_in: u32,
    out: [u32; 2],
    loop_id: u32,
    state: JState,
    holding: u32,
    chosen: u8,
    req_tick: Tick,
    /// Tick of the last phase 2 that judged this junction.
    judged: Tick,
    kpi: JunctionKpi,
}

#[derive(Clone)]
struct Arrivals {
    rng: Stream,
    rate: f64,
    next: f64,
}

impl Arrivals {
    fn new(rng: Stream, rate: f64) -> Arrivals {
        let mut a = Arrivals {
            rng,
            rate,
            next: 0.0,
        };
        a.next = a.draw_gap();
        a
    }
    fn draw_gap(&mut self) -> f64 {
        if self.rate <= 0.0 {
            return f64::INFINITY;
        }
        let u: f64 = self.rng.gen();
        -libm::log(1.0 - u) / self.rate
    }
    /// The same stream redrawn with `rng` from time `from` on: a Poisson
    /// process forgets its past, so this is the process's future given
    /// nothing about it.
    fn fresh(rng: Stream, rate: f64, from: f64) -> Arrivals {
        let mut a = Arrivals::new(rng, rate);
        a.next += from;
        a
    }
    fn tick(&self) -> Tick {
        if self.next.is_finite() && self.next < (Tick::MAX / 4) as f64 {
            self.next.floor() as Tick
        } else {
            Tick::MAX
        }
    }
    fn advance(&mut self) {
        self.next += self.draw_gap();
    }
}

/// One episode of a plant.
///
/// Cloning forks the episode: the copy carries the same random streams, so
/// it meets the same future goods and orders as the original. That is what
/// counterfactual and lookahead studies need (try an action on a copy, keep
/// the original); see `study::headroom`.
#[derive(Clone)]
pub struct Sim {
    plant: Arc<Plant>,
    horizon: Tick,
    seed: u64,
    now: Tick,
    in_tick: bool,
    in_phase2: bool,
    suppress_touch: u32,
    queue: EventQueue,
    moves_after_horizon: bool,
    src_goods: u32,
    src_orders: u32,
    src_point: u32,
    src_junction: u32,
    src_arrive: u32,
    src_wake: u32,
    segs: Table<Seg>,
    /// Every segment's FIFO places, segment after segment.
    slots: Table<Slot>,
    pts: Table<Pt>,
    /// Every point's buffer places, point after point.
    pbuf: Table<u32>,
    jns: Table<Jn>,
    pallets: Table<Pallet>,
    /// Bitset of segments to look at in phase 2.
    dirty: Table<u64>,
    /// Bitset of segments admitting this phase 2, and the class each admits.
    admit_bits: Table<u64>,
    goods: Vec<Arrivals>,
    orders: Arrivals,
    dock: Table<u32>,
    queued_empties: Table<u32>,
    stock: Table<i64>,
    committed: Table<u32>,
    unreserved: Table<VecDeque<(u32, Tick)>>,
    in_s: Table<u32>,
    out_s: Table<u32>,
    waiting_orders: VecDeque<(u32, Tick)>,
    loop_pallets: Table<u32>,
    pending: Option<Pending>,
    pending_pallet: u32,
    decisions: Vec<u64>,
    throughput: u64,
    putaways: u64,
    shipped: u64,
    goods_arrived: u64,
    orders_arrived: u64,
    orders_completed: u64,
    lead_sum: i64,
    recirculations: u64,
    events: u64,
    gridlock: Option<Tick>,
    finished: bool,
    sample_every: Tick,
    next_sample: Tick,
    loop_samples: Vec<Vec<u32>>,
    seg_samples: Option<Vec<Vec<u32>>>,
    log: Option<Vec<LogRecord>>,
    check: bool,
    violation: Option<String>,
    obs_buf: Vec<f32>,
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
        let n_in = p.incoming.len() as u32;
        let src_goods = 0;
        let src_orders = n_in;
        let src_point = src_orders + 1;
        let src_junction = src_point + p.points.len() as u32;
        let src_arrive = src_junction + p.junctions.len() as u32;
        let src_wake = src_arrive + p.segments.len() as u32;
        let n_src = (src_wake + p.segments.len() as u32) as usize;

        let mut base = 0u32;
        let segs: Vec<Seg> = p
            .segments
            .iter()
            .map(|s| {
                let to = &p.nodes[s.to as usize];
                let end = match to.role {
                    NodeRole::Point(x) => End::Point(x),
                    NodeRole::Junction(j) => End::Junction(j),
                    NodeRole::Merge(m) => {
                        let d = p.merges[m as usize].seg_out;
                        if s.is_connector() {
                            End::MergeConn(d)
                        } else {
                            End::MergeLoop(d)
                        }
                    }
                };
                let (feed, up) = match p.nodes[s.from as usize].role {
                    NodeRole::Point(x) => (Feed::Point(x), [NONE; 2]),
                    NodeRole::Junction(j) => (Feed::Junction(j), [NONE; 2]),
                    NodeRole::Merge(m) => {
                        let mg = &p.merges[m as usize];
                        (Feed::Merge(m), [mg.seg_loop, mg.seg_conn])
                    }
                };
                let seg = Seg {
                    base,
                    cap: s.cap,
                    head: 0,
                    len: 0,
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
                };
                base += s.cap;
                seg
            })
            .collect();
        let slots = vec![
            Slot {
                ready: 0,
                pallet: NONE
            };
            base as usize
        ];
        let mut pbase = 0u32;
        let pts: Vec<Pt> = p
            .points
            .iter()
            .map(|pt| Pt {
                kind: pt.kind,
                local: pt.local,
                process: pt.process,
                cap: pt.buffer,
                seg_in: pt.seg_in,
                seg_out: pt.seg_out,
                buf_base: {
                    pbase += pt.buffer;
                    pbase - pt.buffer
                },
                buf_head: 0,
                buf_len: 0,
                server: Server::Idle,
                job: Job::Idle,
                completions: 0,
                retrievals: 0,
                state: TimeState::Idle,
                state_since: 0,
                time_in: [0; 4],
                occ_area: 0,
                occ_len: 0,
                occ_since: 0,
                occ_max: 0,
            })
            .collect();
        let jns: Vec<Jn> = p
            .junctions
            .iter()
            .map(|j| Jn {
                process: j.process,
                seg_in: j.seg_in,
                out: [j.seg_stay, j.seg_cross],
                loop_id: j.loop_id,
                state: JState::Idle,
                holding: NONE,
                chosen: 0,
                req_tick: 0,
                judged: FAR_PAST,
                kpi: JunctionKpi {
                    name: p.nodes[j.node as usize].name.clone(),
                    ..Default::default()
                },
            })
            .collect();
        let goods = p
            .incoming
            .iter()
            .enumerate()
            .map(|(i, &pi)| {
                Arrivals::new(
                    streams.goods(i),
                    p.points[pi as usize].arrival_rate_per_tick,
                )
            })
            .collect();
        let orders = Arrivals::new(streams.orders(), p.order_rate_per_tick);
        let ns = p.storages.len();
        let sample_every = 600;
        let mut sim = Sim {
            horizon: p.horizon,
            seed,
            now: 0,
            in_tick: false,
            in_phase2: false,
            suppress_touch: NONE,
            queue: EventQueue::new(n_src, kind),
            moves_after_horizon: false,
            src_goods,
            src_orders,
            src_point,
            src_junction,
            src_arrive,
            src_wake,
            segs: segs.into(),
            slots: slots.into(),
            pts: pts.into(),
            pbuf: vec![NONE; pbase as usize].into(),
            jns: jns.into(),
            pallets: vec![Pallet::EMPTY; p.initial.iter().map(|&n| n as usize).sum()].into(),
            dirty: vec![0; p.segments.len().div_ceil(64)].into(),
            admit_bits: vec![0; p.segments.len().div_ceil(64)].into(),
            goods,
            orders,
            dock: vec![0; p.incoming.len()].into(),
            queued_empties: vec![0; p.incoming.len()].into(),
            stock: p
                .storages
                .iter()
                .map(|&s| p.points[s as usize].initial_stock as i64)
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
            pending: None,
            pending_pallet: NONE,
            decisions: vec![0; p.n_agents()],
            throughput: 0,
            putaways: 0,
            shipped: 0,
            goods_arrived: 0,
            orders_arrived: 0,
            orders_completed: 0,
            lead_sum: 0,
            recirculations: 0,
            events: 0,
            gridlock: None,
            finished: false,
            sample_every,
            next_sample: 0,
            loop_samples: vec![
                Vec::with_capacity((p.horizon / sample_every + 2) as usize);
                p.loops.len()
            ],
            seg_samples: None,
            log: None,
            check: false,
            violation: None,
            obs_buf: vec![0.0; p.obs_len()],
            plant: plant.clone(),
        };
        sim.check_plant_ids();
        sim.place_initial_pallets();
        for i in 0..sim.goods.len() {
            let t = sim.goods[i].tick();
            sim.schedule(sim.src_goods + i as u32, t);
        }
        let t = sim.orders.tick();
        sim.schedule(sim.src_orders, t);
        sim
    }

    /// Checks that every id the engine takes from the plant indexes its
    /// table, which is what lets [`Table`] skip the bounds checks. O(plant).
    fn check_plant_ids(&self) {
        let p = &*self.plant;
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
        }
        for seg in self.segs.iter() {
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

    fn place_initial_pallets(&mut self) {
        let plant = self.plant.clone();
        let mut id = 0;
        for (s, &n) in plant.initial.iter().enumerate() {
            for k in 0..n as i64 {
                // Evenly spaced, the k-th nearest the end at (k + 1/2) / n of the way.
                let ready = self.segs[s].travel * (2 * k + 1) / (2 * n as i64);
                self.seg_push(s as u32, id, ready);
                id += 1;
            }
            let l = plant.segments[s].loop_id;
            if l != NONE {
                self.loop_pallets[l as usize] += n;
            }
            if n > 0 {
                self.promote(s as u32);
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
            let src = self.src_goods + i as u32;
            self.queue.cancel(src);
            let t = self.goods[i].tick();
            self.schedule(src, t);
        }
        self.orders = Arrivals::fresh(streams.orders(), self.orders.rate, from);
        self.queue.cancel(self.src_orders);
        let t = self.orders.tick();
        self.schedule(self.src_orders, t);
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
        self.throughput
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
            in_s: &self.in_s,
            out_s: &self.out_s,
            loop_pallets: &self.loop_pallets,
            tick: self.now,
        }
    }

    fn is_pallet_src(&self, src: u32) -> bool {
        src >= self.src_point
    }

    /// Whether no pallet source (point, junction, segment head or retry) has
    /// an event pending. O(1) while the queue holds more events than there are
    /// goods and order streams (nearly always), else O(streams).
    fn no_pallet_event(&self) -> bool {
        let n = self.queue.len();
        n <= self.src_point as usize
            && (0..self.src_point)
                .filter(|&s| self.queue.scheduled(s).is_some())
                .count()
                == n
    }

    /// Schedules `src` at `tick`, keeping the earlier one if already scheduled.
    /// Cost: one wheel insertion (a few bit operations).
    #[inline(always)]
    fn schedule(&mut self, src: u32, tick: Tick) {
        if tick >= self.horizon {
            if tick != Tick::MAX && self.is_pallet_src(src) {
                // A pallet will move, just not within this episode.
                self.moves_after_horizon = true;
            }
            return;
        }
        self.queue.schedule_min(src, tick);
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
                    self.events += 1;
                    self.handle(src);
                    if self.check {
                        self.record_violation("event");
                    }
                    if self.pending.is_some() {
                        return self.pending;
                    }
                }
                self.in_phase2 = true;
                self.phase2();
                self.in_phase2 = false;
                if self.check {
                    self.record_violation("admissions");
                }
                self.in_tick = false;
            }
            let next = self.queue.next_tick().unwrap_or(self.plant.horizon);
            if !self.moves_after_horizon && self.no_pallet_event() && !self.can_ever_move() {
                self.gridlock = Some(self.now);
                self.finish(self.now);
                break;
            }
            if next >= self.plant.horizon {
                self.finish(self.plant.horizon);
                break;
            }
            if next >= self.next_sample {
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
        self.decisions[pd.agent as usize] += 1;
        self.log(LogKind::Decide, pd.agent, self.pending_pallet, action);
        match pd.class {
            AgentClass::Incoming => {
                let k = action.min(self.plant.storages.len() as u32 - 1);
                let p = self.plant.incoming[pd.local as usize];
                let pallet = self.pending_pallet;
                self.pallets[pallet as usize].dest = self.plant.storages[k as usize];
                self.in_s[k as usize] += 1;
                self.point_finished(p);
            }
            AgentClass::Junction => {
                let c = action.min(1) as u8;
                self.jns[pd.local as usize].kpi.decisions += 1;
                self.junction_request(pd.local, c);
            }
        }
        self.pending_pallet = NONE;
    }

    /// Runs the episode to its end with the given policies.
    pub fn run(
        &mut self,
        incoming: &mut dyn DispatchPolicy,
        junction: &mut dyn DispatchPolicy,
        rng: &mut Stream,
    ) {
        let needs = [incoming.needs_observation(), junction.needs_observation()];
        while let Some(pd) = self.next_decision() {
            let mut obs = std::mem::take(&mut self.obs_buf);
            if needs[(pd.class == AgentClass::Junction) as usize] {
                self.observe(pd.agent as usize, &mut obs);
            }
            let a = {
                let d = Decision {
                    pending: pd,
                    obs: &obs,
                    view: self.view(),
                };
                match pd.class {
                    AgentClass::Incoming => incoming.decide(&d, rng),
                    AgentClass::Junction => junction.decide(&d, rng),
                }
            };
            self.obs_buf = obs;
            self.act(a);
        }
    }

    fn handle(&mut self, src: u32) {
        let t = self.now;
        // Segment heads are most events: test them first.
        if src >= self.src_arrive {
            if src < self.src_wake {
                self.head_arrives(src - self.src_arrive);
            } else {
                self.mark_dirty(src - self.src_wake);
            }
        } else if src < self.src_orders {
            let i = (src - self.src_goods) as usize;
            while self.goods[i].tick() == t {
                self.dock[i] += 1;
                self.goods_arrived += 1;
                self.log(LogKind::Goods, self.plant.incoming[i], NONE, NONE);
                self.goods[i].advance();
            }
            let nt = self.goods[i].tick();
            self.schedule(src, nt);
            let p = self.plant.incoming[i];
            self.start_job(p);
            self.touch(p);
        } else if src == self.src_orders {
            while self.orders.tick() == t {
                let u: f64 = self.orders.rng.gen();
                self.orders.advance();
                let o = self.pick_outgoing(u);
                self.orders_arrived += 1;
                self.log(LogKind::Order, o, NONE, NONE);
                self.waiting_orders.push_back((o, t));
                self.assign_waiting();
            }
            let nt = self.orders.tick();
            self.schedule(src, nt);
        } else if src < self.src_junction {
            self.point_done(src - self.src_point);
        } else {
            self.junction_done(src - self.src_junction);
        }
    }

    fn pick_outgoing(&self, u: f64) -> u32 {
        let p = &*self.plant;
        let mut acc = 0.0;
        for &o in &p.outgoing {
            acc += p.points[o as usize].demand_weight;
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
        while let Some(&(o, tick)) = self.waiting_orders.front() {
            let Some(k) = self.nearest_free_stock(o) else {
                break;
            };
            self.waiting_orders.pop_front();
            self.unreserved[k as usize].push_back((o, tick));
            self.committed[k as usize] += 1;
            self.out_s[k as usize] += 1;
            self.log(LogKind::Assign, k, NONE, o);
            let sp = self.plant.storages[k as usize];
            self.touch(sp);
        }
    }

    fn nearest_free_stock(&self, o: u32) -> Option<u32> {
        let p = &*self.plant;
        let ol = p.points[o as usize].local as usize;
        let mut best: Option<(Tick, i64, u32)> = None;
        for (idx, &k) in p.order_pref[ol].iter().enumerate() {
            let d = p.order_dist[ol][idx];
            if let Some((bd, _, _)) = best {
                if d > bd {
                    break;
                }
            }
            let free = self.stock[k as usize] - self.committed[k as usize] as i64;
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
    fn wants_empty(&self, p: u32) -> bool {
        let pt = &self.pts[p as usize];
        match pt.kind {
            PointKind::Incoming => {
                self.dock[pt.local as usize] > self.queued_empties[pt.local as usize]
            }
            PointKind::Storage => !self.unreserved[pt.local as usize].is_empty(),
            PointKind::Outgoing => false,
        }
    }

    #[inline(always)]
    fn can_enter(&self, p: u32, pallet: u32) -> bool {
        let pt = &self.pts[p as usize];
        if pt.buf_len >= pt.cap {
            return false;
        }
        let dest = self.pallets[pallet as usize].dest;
        dest == p || (dest == NONE && self.wants_empty(p))
    }

    /// The head of segment s: (pallet, ready tick). O(1); s must be non-empty.
    #[inline(always)]
    fn seg_front(&self, s: u32) -> Slot {
        let seg = &self.segs[s as usize];
        debug_assert!(seg.len > 0, "segment {s} has a head");
        self.slots[(seg.base + seg.head) as usize]
    }

    /// Appends a pallet to segment s's FIFO (no bookkeeping). O(1).
    #[inline(always)]
    fn seg_push(&mut self, s: u32, pallet: u32, ready: Tick) {
        let seg = &mut self.segs[s as usize];
        debug_assert!(seg.len < seg.cap);
        let mut at = seg.head + seg.len;
        if at >= seg.cap {
            at -= seg.cap;
        }
        seg.len += 1;
        self.slots[(seg.base + at) as usize] = Slot { ready, pallet };
    }

    /// The pallets on segment s, head first (for checks; O(len)).
    fn seg_pallets(&self, s: u32) -> impl Iterator<Item = u32> + '_ {
        let seg = &self.segs[s as usize];
        (0..seg.len).map(move |i| {
            let at = (seg.head + i) % seg.cap;
            self.slots[(seg.base + at) as usize].pallet
        })
    }

    /// The head of point p's buffer. O(1); the buffer must be non-empty.
    #[inline]
    fn buf_front(&self, p: u32) -> u32 {
        let pt = &self.pts[p as usize];
        debug_assert!(pt.buf_len > 0, "point {p} has a head");
        self.pbuf[(pt.buf_base + pt.buf_head) as usize]
    }

    /// Appends a pallet to point p's buffer. O(1).
    #[inline]
    fn buf_push(&mut self, p: u32, pallet: u32) {
        let pt = &mut self.pts[p as usize];
        debug_assert!(pt.buf_len < pt.cap);
        let mut at = pt.buf_head + pt.buf_len;
        if at >= pt.cap {
            at -= pt.cap;
        }
        pt.buf_len += 1;
        self.pbuf[(pt.buf_base + at) as usize] = pallet;
    }

    /// Removes and returns the head of point p's buffer. O(1).
    #[inline]
    fn buf_pop(&mut self, p: u32) -> u32 {
        let pallet = self.buf_front(p);
        let pt = &mut self.pts[p as usize];
        pt.buf_head += 1;
        if pt.buf_head == pt.cap {
            pt.buf_head = 0;
        }
        pt.buf_len -= 1;
        pallet
    }

    /// The pallets in point p's buffer, head first (for checks; O(len)).
    fn buf_pallets(&self, p: u32) -> impl Iterator<Item = u32> + '_ {
        let pt = &self.pts[p as usize];
        (0..pt.buf_len).map(move |i| {
            let at = (pt.buf_head + i) % pt.cap;
            self.pbuf[(pt.buf_base + at) as usize]
        })
    }

    /// Removes the head of segment s (it has just left at `now`). O(1): the
    /// ring pop, the occupancy integral, and at most two wheel insertions
    /// (the new head's arrival, a retry).
    #[inline(always)]
    fn depart(&mut self, s: u32) -> u32 {
        let t = self.now;
        let seg = &mut self.segs[s as usize];
        debug_assert!(seg.len > 0, "departing segment has a head");
        let pallet = self.slots[(seg.base + seg.head) as usize].pallet;
        seg.dep_sum += t;
        seg.head += 1;
        if seg.head == seg.cap {
            seg.head = 0;
        }
        seg.len -= 1;
        seg.last_dep = t;
        seg.head_at_end = false;
        self.promote(s);
        // Room appeared: a waiting request may now be admitted.
        if self.has_request(s) {
            if !self.in_phase2 {
                self.mark_dirty(s);
            } else {
                let seg = &self.segs[s as usize];
                let w = (t + 1).max(seg.last_entry + seg.headway);
                self.schedule(self.src_wake + s, w);
            }
        }
        pallet
    }

    #[inline(always)]
    fn has_request(&self, s: u32) -> bool {
        let seg = &self.segs[s as usize];
        match seg.feed {
            Feed::Junction(j) => self.jns[j as usize].state == JState::Waiting,
            _ => seg.req[0] != NO_REQ || seg.req[1] != NO_REQ,
        }
    }

    /// Schedules the arrival of s's new head, if any. O(1).
    #[inline(always)]
    fn promote(&mut self, s: u32) {
        let seg = &self.segs[s as usize];
        if seg.len > 0 {
            let ready = self.slots[(seg.base + seg.head) as usize].ready;
            let at = ready.max(seg.last_dep + seg.headway);
            // The previous head's arrival has fired (it departed from the
            // end), so nothing is scheduled for this source.
            debug_assert!(self.queue.scheduled(self.src_arrive + s).is_none());
            self.schedule(self.src_arrive + s, at);
        }
    }

    /// Asks phase 2 to look at s. O(1): one bit.
    #[inline(always)]
    fn mark_dirty(&mut self, s: u32) {
        self.dirty[s as usize / 64] |= 1 << (s % 64);
    }

    /// A pallet enters segment s at `now`. O(1).
    #[inline(always)]
    fn push_into(&mut self, s: u32, pallet: u32) {
        let t = self.now;
        let seg = &mut self.segs[s as usize];
        seg.entry_sum += t;
        seg.last_entry = t;
        let ready = t + seg.travel;
        self.seg_push(s, pallet, ready);
        if self.segs[s as usize].len == 1 {
            self.promote(s);
        }
        if self.log.is_some() {
            let dest = self.pallets[pallet as usize].dest;
            self.log(LogKind::Admit, s, pallet, dest);
        }
    }

    #[inline(always)]
    fn head_arrives(&mut self, s: u32) {
        let t = self.now;
        self.segs[s as usize].head_at_end = true;
        let pallet = self.seg_front(s).pallet;
        match self.segs[s as usize].end {
            End::Point(p) => {
                if self.can_enter(p, pallet) {
                    self.enter_point(p);
                } else {
                    let d = self.pts[p as usize].seg_out;
                    self.segs[d as usize].req[0] = t;
                    self.mark_dirty(d);
                }
            }
            End::Junction(j) => {
                if self.jns[j as usize].state == JState::Idle {
                    self.start_service(j);
                }
            }
            End::MergeLoop(d) => {
                self.segs[d as usize].req[0] = t;
                self.mark_dirty(d);
            }
            End::MergeConn(d) => {
                self.segs[d as usize].req[1] = t;
                self.mark_dirty(d);
            }
        }
    }

    /// The head of p's input segment enters p's buffer.
    fn enter_point(&mut self, p: u32) {
        let s = self.pts[p as usize].seg_in;
        let pallet = self.depart(s);
        self.buf_push(p, pallet);
        let pt = &self.pts[p as usize];
        let kind = pt.kind;
        let local = pt.local as usize;
        if self.pallets[pallet as usize].dest == NONE {
            match kind {
                PointKind::Incoming => self.queued_empties[local] += 1,
                PointKind::Storage => {
                    let (o, tick) = self.unreserved[local]
                        .pop_front()
                        .expect("an empty enters a storage only for a retrieval");
                    let pl = &mut self.pallets[pallet as usize];
                    pl.order_out = o;
                    pl.order_tick = tick;
                }
                PointKind::Outgoing => {}
            }
        }
        self.log(LogKind::Enter, p, pallet, NONE);
        self.start_job(p);
        self.touch(p);
    }

    /// Starts processing the buffer's head if the server is free.
    fn start_job(&mut self, p: u32) {
        let pt = &self.pts[p as usize];
        if pt.server != Server::Idle {
            return;
        }
        if pt.buf_len == 0 {
            return;
        }
        let head = self.buf_front(p);
        let local = pt.local as usize;
        let job = match pt.kind {
            PointKind::Incoming => {
                if self.dock[local] == 0 {
                    return;
                }
                self.dock[local] -= 1;
                self.queued_empties[local] -= 1;
                Job::Load
            }
            PointKind::Storage => {
                if self.pallets[head as usize].dest == p {
                    Job::PutAway
                } else {
                    self.stock[local] -= 1;
                    self.committed[local] -= 1;
                    Job::Retrieve
                }
            }
            PointKind::Outgoing => Job::Unload,
        };
        let pt = &mut self.pts[p as usize];
        if job == Job::Retrieve {
            pt.retrievals += 1;
        }
        pt.server = Server::Busy;
        pt.job = job;
        let done = self.now + pt.process;
        self.schedule(self.src_point + p, done);
        self.log(LogKind::Start, p, head, job as u32 - 1);
    }

    fn point_done(&mut self, p: u32) {
        let t = self.now;
        let pallet = self.buf_front(p);
        self.log(LogKind::Done, p, pallet, NONE);
        let local = self.pts[p as usize].local as usize;
        match self.pts[p as usize].job {
            Job::Load => {
                self.pts[p as usize].completions += 1;
                self.pending = Some(Pending {
                    agent: local as u32,
                    class: AgentClass::Incoming,
                    local: local as u32,
                    tick: t,
                });
                self.pending_pallet = pallet;
                // `act` finishes this event.
            }
            Job::PutAway => {
                self.pts[p as usize].completions += 1;
                self.stock[local] += 1;
                self.in_s[local] -= 1;
                self.throughput += 1;
                self.putaways += 1;
                self.pallets[pallet as usize].dest = NONE;
                // Rule 5: assignment, then the reuse test, then re-tests.
                self.suppress_touch = p;
                self.assign_waiting();
                self.suppress_touch = NONE;
                if let Some((o, tick)) = self.unreserved[local].pop_front() {
                    let pl = &mut self.pallets[pallet as usize];
                    pl.order_out = o;
                    pl.order_tick = tick;
                    let pt = &mut self.pts[p as usize];
                    pt.server = Server::Idle;
                    self.start_job(p);
                } else {
                    self.point_finished(p);
                }
                self.touch(p);
            }
            Job::Retrieve => {
                let pl = &mut self.pallets[pallet as usize];
                pl.dest = pl.order_out;
                self.point_finished(p);
            }
            Job::Unload => {
                self.pts[p as usize].completions += 1;
                self.throughput += 1;
                self.shipped += 1;
                self.orders_completed += 1;
                let pl = &mut self.pallets[pallet as usize];
                self.lead_sum += t - pl.order_tick;
                *pl = Pallet::EMPTY;
                self.point_finished(p);
            }
            Job::Idle => unreachable!("a completion is scheduled only for a busy point"),
        }
    }

    /// The head of p is finished and asks for the exit.
    fn point_finished(&mut self, p: u32) {
        let t = self.now;
        let pt = &mut self.pts[p as usize];
        pt.server = Server::Done;
        let d = pt.seg_out;
        self.segs[d as usize].req[1] = t;
        self.mark_dirty(d);
        self.touch(p);
    }

    /// Keeps time-in-state and occupancy integrals, and re-tests the pallet
    /// waiting at p's entrance: a point's state just changed.
    fn touch(&mut self, p: u32) {
        if p == self.suppress_touch {
            return;
        }
        let t = self.now;
        let s = self.pts[p as usize].seg_in;
        let seg = &self.segs[s as usize];
        if seg.head_at_end {
            let head = self.seg_front(s).pallet;
            if self.can_enter(p, head) {
                let d = self.pts[p as usize].seg_out;
                self.segs[d as usize].req[0] = NO_REQ;
                self.enter_point(p);
                return; // enter_point touched p again
            }
        }
        // Starvation is asked only of an idle server (the usual case is busy
        // or blocked).
        let state = match self.pts[p as usize].server {
            Server::Busy => TimeState::Busy,
            Server::Done => TimeState::Blocked,
            Server::Idle if self.wants_empty(p) => TimeState::Starved,
            Server::Idle => TimeState::Idle,
        };
        let pt = &mut self.pts[p as usize];
        let mut changed = false;
        if state != pt.state {
            pt.time_in[pt.state as usize] += t - pt.state_since;
            pt.state = state;
            pt.state_since = t;
            changed = true;
        }
        let len = pt.buf_len;
        if len != pt.occ_len {
            pt.occ_area += pt.occ_len as i64 * (t - pt.occ_since);
            pt.occ_len = len;
            pt.occ_since = t;
            pt.occ_max = pt.occ_max.max(len);
            changed = true;
        }
        if changed {
            // What the point's time-in-state and occupancy integrals see,
            // so that a replay can rebuild its KPIs at any tick.
            self.log(LogKind::Point, p, NONE, state as u32 + 4 * len);
        }
    }

    fn start_service(&mut self, j: u32) {
        let s = self.jns[j as usize].seg_in;
        let pallet = self.depart(s);
        let jn = &mut self.jns[j as usize];
        jn.state = JState::Serving;
        jn.holding = pallet;
        jn.kpi.served += 1;
        let done = self.now + jn.process;
        self.log(LogKind::Serve, j, pallet, NONE);
        self.schedule(self.src_junction + j, done);
    }

    fn junction_done(&mut self, j: u32) {
        let jn = &self.jns[j as usize];
        let pallet = jn.holding;
        let dest = self.pallets[pallet as usize].dest;
        if dest == NONE {
            let n_in = self.plant.incoming.len() as u32;
            self.pending = Some(Pending {
                agent: n_in + j,
                class: AgentClass::Junction,
                local: j,
                tick: self.now,
            });
            self.pending_pallet = pallet;
        } else {
            let np = self.plant.points.len();
            let c = self.plant.route[j as usize * np + dest as usize];
            self.junction_request(j, c);
        }
    }

    fn junction_request(&mut self, j: u32, c: u8) {
        let t = self.now;
        let jn = &mut self.jns[j as usize];
        jn.state = JState::Waiting;
        jn.chosen = c;
        jn.req_tick = t;
        let [a, b] = jn.out;
        self.mark_dirty(a);
        self.mark_dirty(b);
    }

    #[inline(always)]
    fn can_admit(&self, s: u32) -> bool {
        let seg = &self.segs[s as usize];
        seg.len < seg.cap && self.now >= seg.last_entry + seg.headway
    }

    /// Ticks until s could admit, if only its headway stops it.
    #[inline(always)]
    fn headway_wake(&mut self, s: u32) {
        let seg = &self.segs[s as usize];
        if seg.len < seg.cap && self.now < seg.last_entry + seg.headway {
            let w = seg.last_entry + seg.headway;
            self.schedule(self.src_wake + s, w);
        }
    }

    /// Phase 2 (admissions). Cost: O(dirty segments) to judge, then one
    /// [`Sim::admit`] per admission, in segment order (bit order of the
    /// bitsets, so no sort).
    fn phase2(&mut self) {
        if self.dirty.iter().all(|&w| w == 0) {
            return;
        }
        // Decide every admission on the state after phase 1 ...
        for wi in 0..self.dirty.len() {
            let mut w = std::mem::take(&mut self.dirty[wi]);
            while w != 0 {
                let s = (wi * 64) as u32 + w.trailing_zeros();
                w &= w - 1;
                self.judge(s);
            }
        }
        // ... then apply them together, in segment order.
        for wi in 0..self.admit_bits.len() {
            let mut w = std::mem::take(&mut self.admit_bits[wi]);
            while w != 0 {
                let s = (wi * 64) as u32 + w.trailing_zeros();
                w &= w - 1;
                let c = self.segs[s as usize].admit_class;
                self.admit(s, c);
            }
        }
    }

    /// Phase 2's decision for dirty segment s: records an admission (segment
    /// and class) or schedules a retry at the end of a headway. O(1).
    #[inline(always)]
    fn judge(&mut self, s: u32) {
        match self.segs[s as usize].feed {
            Feed::Junction(j) => {
                let now = self.now;
                let jn = &mut self.jns[j as usize];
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
                let seg = &self.segs[s as usize];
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
    fn record_admit(&mut self, s: u32, c: u8) {
        self.admit_bits[s as usize / 64] |= 1 << (s % 64);
        self.segs[s as usize].admit_class = c;
    }

    fn admit(&mut self, s: u32, c: u8) {
        let t = self.now;
        match self.segs[s as usize].feed {
            Feed::Point(p) if c == 0 => {
                self.segs[s as usize].req[0] = NO_REQ;
                let u = self.pts[p as usize].seg_in;
                let pallet = self.depart(u);
                if self.pallets[pallet as usize].dest == p {
                    self.recirculations += 1;
                }
                self.push_into(s, pallet);
            }
            Feed::Point(p) => {
                self.segs[s as usize].req[1] = NO_REQ;
                let pallet = self.buf_pop(p);
                let pt = &mut self.pts[p as usize];
                pt.server = Server::Idle;
                pt.job = Job::Idle;
                if pt.kind == PointKind::Storage && self.pallets[pallet as usize].dest != NONE {
                    self.out_s[pt.local as usize] -= 1;
                }
                self.push_into(s, pallet);
                self.start_job(p);
                self.touch(p);
            }
            Feed::Merge(_) => {
                self.segs[s as usize].req[c as usize] = NO_REQ;
                let u = self.segs[s as usize].up[c as usize];
                let pallet = self.depart(u);
                if c == 1 {
                    let l = self.segs[s as usize].loop_id;
                    self.loop_pallets[l as usize] += 1;
                }
                self.push_into(s, pallet);
            }
            Feed::Junction(j) => {
                let jn = &mut self.jns[j as usize];
                let pallet = jn.holding;
                let took = u8::from(jn.out[1] == s);
                if took != jn.chosen {
                    if self.pallets[pallet as usize].dest == NONE {
                        jn.kpi.overrides += 1;
                    } else {
                        jn.kpi.detours += 1;
                    }
                }
                jn.kpi.blocked_ticks += (t - jn.req_tick) as u64;
                if took == 1 {
                    jn.kpi.crossed += 1;
                    let l = jn.loop_id;
                    self.loop_pallets[l as usize] -= 1;
                }
                jn.state = JState::Idle;
                jn.holding = NONE;
                let u = jn.seg_in;
                self.push_into(s, pallet);
                if self.segs[u as usize].head_at_end {
                    self.start_service(j);
                }
            }
        }
        // A loser may still wait for this segment: retry after the headway,
        // unless the segment is now full (its next departure wakes it).
        if self.has_request(s) && self.segs[s as usize].len < self.segs[s as usize].cap {
            let seg = &self.segs[s as usize];
            let w = t + seg.headway;
            self.schedule(self.src_wake + s, w);
        }
    }

    /// With no pallet event pending, only goods or orders can move a pallet:
    /// an empty waiting at an incoming point with room, or at a storage with
    /// free stock and room.
    fn can_ever_move(&self) -> bool {
        let p = &*self.plant;
        for (pi, pt) in self.pts.iter().enumerate() {
            let seg = &self.segs[pt.seg_in as usize];
            if !seg.head_at_end || pt.buf_len >= pt.cap || seg.len == 0 {
                continue;
            }
            let head = self.seg_front(pt.seg_in).pallet;
            if self.pallets[head as usize].dest != NONE {
                continue;
            }
            match pt.kind {
                PointKind::Incoming if p.points[pi].arrival_rate_per_tick > 0.0 => return true,
                PointKind::Storage => {
                    let l = pt.local as usize;
                    if self.stock[l] - (self.committed[l] as i64) > 0 && p.order_rate_per_tick > 0.0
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
