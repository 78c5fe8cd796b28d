//! A deliberately naive, tick-stepped test oracle.
//!
//! [`run_oracle`] re-implements `docs/semantics.md` independently of the event
//! engine: it visits every tick `0 .. horizon-1`, scans the whole plant for
//! the events due at that tick (phase 1, in the canonical order), then scans
//! every segment for admissions (phase 2). Nothing is scheduled; every pallet,
//! segment, point and junction is a plain record that is looked at each tick,
//! as the paper's Python simulator did. It is slow (speed does not matter) and
//! exists only so that tests and benches can check [`crate::sim::engine::Sim`]:
//! on the same plant, seed and policies both must ask the same decisions with
//! the same observations and end with the same KPIs.
//!
//! Randomness is drawn exactly as semantics.md prescribes (same streams, same
//! order of draws, `libm::log`), so the oracle sees the same goods and orders
//! as the engine, and the policies get the policy stream of the same seed.

use crate::decision::{AgentClass, Pending, View};
use crate::decision::{Decision, DispatchPolicy};
use crate::model::plant::{NodeRole, Plant, PointId, PointKind, Tick, TICKS_PER_SECOND};
use crate::rng::{Stream, Streams};
use crate::sim::kpi::{JunctionKpi, Kpis, LoopSeries, PointKpi, SAMPLE_EVERY};
use rand::Rng;
use std::collections::VecDeque;
use std::sync::Arc;

/// "Long ago": the initial last entry and last departure of every segment.
const LONG_AGO: Tick = Tick::MIN / 4;

/// What the oracle measured in one episode.
#[derive(Debug, Clone, PartialEq)]
pub struct OracleResult {
    /// The KPIs, in the engine's format. `events` is not meaningful here (the
    /// oracle has no events) and is left at 0; the time-in-state figures
    /// (`mean_buffer`, `busy`, `blocked`, `starved`, `mean_connector`) are
    /// averages over ticks of the state after each tick's phase 2.
    pub kpis: Kpis,
    /// Sum over shipped orders of (completion tick - order arrival tick).
    pub lead_time_sum_ticks: Tick,
    /// Decisions asked, in the order they were asked: (tick, agent, action).
    pub decisions: Vec<(Tick, u32, u32)>,
    /// Pallets on each loop at the end (the horizon, or the frozen state of
    /// a gridlock).
    pub final_loop_pallets: Vec<u32>,
}

/// Where a pallet is headed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct PalletState {
    /// Destination point index when loaded, `None` when empty.
    dest: Option<u32>,
    /// The order it carries: the retrieval it reserved (empty, at a storage)
    /// or the order it ships (loaded for an outgoing point).
    order: Option<usize>,
}

/// One conveyor segment: a FIFO of (pallet, ready tick).
#[derive(Debug, Clone)]
struct SegState {
    queue: VecDeque<(usize, Tick)>,
    /// Arrival tick of the head at the end (fixed when it became head).
    head_arrival: Tick,
    /// Whether the head has reached the end (its arrival was processed).
    at_end: bool,
    last_entry: Tick,
    last_departure: Tick,
}

/// A point's server.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Server {
    Idle,
    /// Working on the buffer's head until this tick.
    Busy(Tick),
    /// Holding the finished head, which asked for the exit at this tick.
    Blocked(Tick),
}

#[derive(Debug, Clone)]
struct PointState {
    /// FIFO buffer; its head is the one in the server when the server is not idle.
    buffer: VecDeque<usize>,
    server: Server,
    /// Goods at the dock not yet loading (incoming).
    dock: u64,
    /// Stock (storage).
    stock: i64,
    /// Assigned retrievals not yet started (storage).
    committed: i64,
    /// Orders assigned here that no pallet has reserved yet, oldest first.
    unreserved: VecDeque<usize>,
    completions: u64,
    retrievals: u64,
    max_buffer: u32,
    sum_buffer: u64,
    busy_ticks: u64,
    blocked_ticks: u64,
    starved_ticks: u64,
}

/// A junction's state.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum JState {
    Idle,
    /// Serving this pallet until the tick.
    Busy(usize, Tick),
    /// Done with this pallet at `since`; it wants output `cross` (true: the
    /// connector).
    Done {
        pallet: usize,
        since: Tick,
        cross: bool,
    },
}

#[derive(Debug, Clone, Default)]
struct JCount {
    served: u64,
    decisions: u64,
    crossed: u64,
    overrides: u64,
    detours: u64,
    blocked_ticks: u64,
}

/// Where an admission of phase 2 takes its pallet from.
#[derive(Debug, Clone, Copy)]
enum Source {
    /// The head at the end of this segment (a pass-through or merge traffic).
    SegHead(usize),
    /// This point's finished pallet.
    PointExit(usize),
    /// This junction's served pallet; `other` when it is not the chosen output.
    Junction { j: usize, other: bool },
}

struct Order {
    arrival: Tick,
    /// Outgoing point index (into `plant.points`).
    point: u32,
}

struct Oracle<'a> {
    plant: &'a Plant,
    pallets: Vec<PalletState>,
    segs: Vec<SegState>,
    points: Vec<PointState>,
    junctions: Vec<JState>,
    jcount: Vec<JCount>,
    conn_sum: Vec<u64>,
    in_s: Vec<u32>,
    out_s: Vec<u32>,
    orders: Vec<Order>,
    waiting: VecDeque<usize>,
    goods_rng: Vec<Stream>,
    goods_next: Vec<f64>,
    orders_rng: Stream,
    order_next: f64,
    decisions: Vec<u64>,
    log: Vec<(Tick, u32, u32)>,
    samples: Vec<Vec<u32>>,
    throughput: u64,
    putaways: u64,
    shipped: u64,
    goods_arrived: u64,
    orders_completed: u64,
    recirculations: u64,
    lead_sum: Tick,
}

/// Pallets per loop segment at the start, in proportion to capacity, the
/// remainder one each to the largest fractional parts (ties to the lower
/// segment index); connectors get none. Recomputed here from semantics.md so
/// that the oracle does not depend on `Plant::initial`.
pub fn initial_spread(plant: &Plant) -> Vec<u32> {
    let n = plant.segments.len();
    let mut out = vec![0u32; n];
    let total: u64 = plant
        .segments
        .iter()
        .filter(|s| !s.is_connector())
        .map(|s| s.cap as u64)
        .sum();
    if total == 0 {
        return out;
    }
    let pallets = plant.pallets as u64;
    let mut given = 0u64;
    let mut frac: Vec<(u64, usize)> = Vec::new();
    for (i, s) in plant.segments.iter().enumerate() {
        if s.is_connector() {
            continue;
        }
        out[i] = (pallets * s.cap as u64 / total) as u32;
        given += out[i] as u64;
        frac.push((pallets * s.cap as u64 % total, i));
    }
    // Largest fractional part first; ties to the lower index.
    frac.sort_by(|a, b| b.0.cmp(&a.0).then(a.1.cmp(&b.1)));
    for &(_, i) in frac.iter().take((pallets - given) as usize) {
        out[i] += 1;
    }
    out
}

/// `-ln(1-u)/rate` with `u` from `rng` (infinite when the rate is not positive).
fn gap(rng: &mut Stream, rate: f64) -> f64 {
    let u: f64 = rng.gen();
    if rate > 0.0 {
        -libm::log(1.0 - u) / rate
    } else {
        f64::INFINITY
    }
}

/// The tick an arrival time falls in.
fn tick_of(time: f64) -> Tick {
    time.floor() as Tick
}

impl<'a> Oracle<'a> {
    fn new(plant: &'a Plant, seed: u64) -> Oracle<'a> {
        let streams = Streams::new(seed);
        let spread = initial_spread(plant);
        let mut pallets = Vec::new();
        let mut segs = Vec::new();
        for (s, seg) in plant.segments.iter().enumerate() {
            let n = spread[s] as i64;
            let mut queue = VecDeque::new();
            // k-th pallet from the end (k = 0 is the head).
            for k in 0..n {
                let ready = (seg.travel * (2 * k + 1)).div_euclid(2 * n);
                queue.push_back((pallets.len(), ready));
                pallets.push(PalletState {
                    dest: None,
                    order: None,
                });
            }
            let head_arrival = queue
                .front()
                .map(|&(_, r)| r.max(LONG_AGO + seg.headway))
                .unwrap_or(0);
            segs.push(SegState {
                queue,
                head_arrival,
                at_end: false,
                last_entry: LONG_AGO,
                last_departure: LONG_AGO,
            });
        }
        let points = plant
            .points
            .iter()
            .map(|p| PointState {
                buffer: VecDeque::new(),
                server: Server::Idle,
                dock: 0,
                stock: if p.kind == PointKind::Storage {
                    p.initial_stock as i64
                } else {
                    0
                },
                committed: 0,
                unreserved: VecDeque::new(),
                completions: 0,
                retrievals: 0,
                max_buffer: 0,
                sum_buffer: 0,
                busy_ticks: 0,
                blocked_ticks: 0,
                starved_ticks: 0,
            })
            .collect();
        let mut goods_rng = Vec::new();
        let mut goods_next = Vec::new();
        for (i, &p) in plant.incoming.iter().enumerate() {
            let mut r = streams.goods(i);
            let rate = plant.points[p].arrival_rate_per_tick;
            goods_next.push(gap(&mut r, rate));
            goods_rng.push(r);
        }
        let mut orders_rng = streams.orders();
        let order_next = gap(&mut orders_rng, plant.order_rate_per_tick);
        Oracle {
            plant,
            pallets,
            segs,
            points,
            junctions: vec![JState::Idle; plant.junctions.len()],
            jcount: vec![JCount::default(); plant.junctions.len()],
            conn_sum: vec![0; plant.junctions.len()],
            in_s: vec![0; plant.storages.len()],
            out_s: vec![0; plant.storages.len()],
            orders: Vec::new(),
            waiting: VecDeque::new(),
            goods_rng,
            goods_next,
            orders_rng,
            order_next,
            decisions: vec![0; plant.n_agents()],
            log: Vec::new(),
            samples: Vec::new(),
            throughput: 0,
            putaways: 0,
            shipped: 0,
            goods_arrived: 0,
            orders_completed: 0,
            recirculations: 0,
            lead_sum: 0,
        }
    }

    // ----- segments -----

    /// Whether segment `d` can admit a pallet at tick `t`.
    fn can_admit(&self, d: usize, t: Tick) -> bool {
        let seg = &self.plant.segments[d];
        let st = &self.segs[d];
        (st.queue.len() as u32) < seg.cap && t >= st.last_entry + seg.headway
    }

    /// The head of segment `s` leaves it at tick `t`; returns the pallet.
    fn depart(&mut self, s: usize, t: Tick) -> usize {
        let headway = self.plant.segments[s].headway;
        let st = &mut self.segs[s];
        assert!(st.at_end, "only a head at the end can leave segment {s}");
        let (pallet, _) = st.queue.pop_front().expect("a head");
        st.last_departure = t;
        st.at_end = false;
        if let Some(&(_, ready)) = st.queue.front() {
            st.head_arrival = ready.max(t + headway);
        }
        pallet
    }

    /// `pallet` enters segment `d` at tick `t`.
    fn enter_segment(&mut self, d: usize, pallet: usize, t: Tick) {
        let seg = &self.plant.segments[d];
        let st = &mut self.segs[d];
        let ready = t + seg.travel;
        st.queue.push_back((pallet, ready));
        st.last_entry = t;
        if st.queue.len() == 1 {
            st.head_arrival = ready.max(st.last_departure + seg.headway);
            st.at_end = false;
        }
    }

    /// The pallet at the end of segment `s`, if one is there.
    fn at_end(&self, s: usize) -> Option<usize> {
        let st = &self.segs[s];
        if st.at_end {
            st.queue.front().map(|x| x.0)
        } else {
            None
        }
    }

    // ----- points -----

    /// Empties in point `p`'s buffer that are not being loaded.
    fn idle_empties(&self, p: usize) -> u64 {
        let ps = &self.points[p];
        ps.buffer
            .iter()
            .enumerate()
            .filter(|&(i, &pal)| {
                let in_server = i == 0 && ps.server != Server::Idle;
                !in_server && self.pallets[pal].dest.is_none()
            })
            .count() as u64
    }

    /// Whether point `p` wants an empty pallet.
    fn wants_empty(&self, p: usize) -> bool {
        match self.plant.points[p].kind {
            PointKind::Incoming => self.points[p].dock > self.idle_empties(p),
            PointKind::Storage => !self.points[p].unreserved.is_empty(),
            PointKind::Outgoing => false,
        }
    }

    /// Whether `pallet`, at the end of point `p`'s input, enters it.
    fn enters(&self, p: usize, pallet: usize) -> bool {
        let pt = &self.plant.points[p];
        if self.points[p].buffer.len() as u32 >= pt.buffer {
            return false;
        }
        match self.pallets[pallet].dest {
            Some(d) => d as usize == p,
            None => self.wants_empty(p),
        }
    }

    /// Starts a job at point `p` if its server is idle and it can.
    fn try_start(&mut self, p: usize, t: Tick) {
        if self.points[p].server != Server::Idle {
            return;
        }
        let Some(&head) = self.points[p].buffer.front() else {
            return;
        };
        let pt = &self.plant.points[p];
        let until = t + pt.process;
        match pt.kind {
            PointKind::Incoming => {
                if self.pallets[head].dest.is_none() && self.points[p].dock > 0 {
                    self.points[p].dock -= 1;
                    self.points[p].server = Server::Busy(until);
                }
            }
            PointKind::Storage => {
                if self.pallets[head].dest.is_none() {
                    // A retrieval (the empty reserved an order on entering).
                    assert!(
                        self.pallets[head].order.is_some(),
                        "unreserved empty in a storage"
                    );
                    let ps = &mut self.points[p];
                    ps.stock -= 1;
                    ps.committed -= 1;
                    ps.retrievals += 1;
                }
                self.points[p].server = Server::Busy(until);
            }
            PointKind::Outgoing => {
                self.points[p].server = Server::Busy(until);
            }
        }
    }

    /// `pallet` enters point `p`'s buffer at tick `t` (it has already left
    /// the segment).
    fn enter_point(&mut self, p: usize, pallet: usize, t: Tick) {
        let kind = self.plant.points[p].kind;
        if kind == PointKind::Storage && self.pallets[pallet].dest.is_none() {
            let o = self.points[p]
                .unreserved
                .pop_front()
                .expect("an empty enters a storage only for an unreserved retrieval");
            self.pallets[pallet].order = Some(o);
        }
        let ps = &mut self.points[p];
        ps.buffer.push_back(pallet);
        ps.max_buffer = ps.max_buffer.max(ps.buffer.len() as u32);
        self.try_start(p, t);
    }

    /// Re-test: the pallet at the end of `p`'s input enters if it now can.
    fn retest(&mut self, p: usize, t: Tick) {
        let s = self.plant.points[p].seg_in.index();
        if let Some(pallet) = self.at_end(s) {
            if self.enters(p, pallet) {
                let got = self.depart(s, t);
                debug_assert_eq!(got, pallet);
                self.enter_point(p, pallet, t);
            }
        }
    }

    /// After a change of point `p`'s state: start a job if one can start,
    /// then re-test its input.
    fn settle_point(&mut self, p: usize, t: Tick) {
        self.try_start(p, t);
        self.retest(p, t);
    }

    /// Point `p` finishes its job at tick `t`.
    fn complete_point(
        &mut self,
        p: usize,
        t: Tick,
        incoming: &mut dyn DispatchPolicy,
        rng: &mut Stream,
    ) {
        let plant = self.plant;
        let pt = &plant.points[p];
        let head = *self.points[p].buffer.front().expect("a job has a pallet");
        match pt.kind {
            PointKind::Incoming => {
                let agent = pt.local;
                let action = self.ask(agent, AgentClass::Incoming, agent, t, incoming, rng);
                assert!(
                    (action as usize) < plant.storages.len(),
                    "incoming action {action} out of range"
                );
                self.pallets[head].dest = Some(plant.storages[action as usize].raw());
                self.in_s[action as usize] += 1;
                self.points[p].completions += 1;
                self.points[p].server = Server::Blocked(t);
            }
            PointKind::Storage => {
                let k = pt.local as usize;
                if self.pallets[head].dest == Some(p as u32) {
                    // Put-away.
                    self.points[p].stock += 1;
                    self.in_s[k] -= 1;
                    self.throughput += 1;
                    self.putaways += 1;
                    self.points[p].completions += 1;
                    self.pallets[head].dest = None;
                    // Waiting orders; this point's own re-test is deferred.
                    self.assign_orders(t, Some(p));
                    if let Some(o) = self.points[p].unreserved.pop_front() {
                        // Reuse: the retrieval starts at once.
                        self.pallets[head].order = Some(o);
                        let ps = &mut self.points[p];
                        ps.stock -= 1;
                        ps.committed -= 1;
                        ps.retrievals += 1;
                        ps.server = Server::Busy(t + pt.process);
                    } else {
                        self.points[p].server = Server::Blocked(t);
                    }
                } else {
                    // Retrieval: loaded for the order's outgoing point.
                    let o = self.pallets[head]
                        .order
                        .expect("a retrieval carries its order");
                    self.pallets[head].dest = Some(self.orders[o].point);
                    self.points[p].server = Server::Blocked(t);
                }
            }
            PointKind::Outgoing => {
                self.throughput += 1;
                self.shipped += 1;
                self.points[p].completions += 1;
                let o = self.pallets[head]
                    .order
                    .take()
                    .expect("a shipment has an order");
                self.lead_sum += t - self.orders[o].arrival;
                self.orders_completed += 1;
                self.pallets[head].dest = None;
                self.points[p].server = Server::Blocked(t);
            }
        }
        self.retest(p, t);
    }

    // ----- orders -----

    /// Assigns waiting orders, oldest first, while one can be. A storage that
    /// gets one is re-tested at once, except `defer` (its put-away completion
    /// re-tests it itself afterwards).
    fn assign_orders(&mut self, t: Tick, defer: Option<usize>) {
        let plant = self.plant;
        while let Some(&o) = self.waiting.front() {
            let onode = plant.points[self.orders[o].point as usize].node;
            // (distance, -free stock, storage index), smallest wins.
            let mut best: Option<(Tick, i64, usize)> = None;
            for (k, &sp) in plant.storages.iter().enumerate() {
                let ps = &self.points[sp.index()];
                let free = ps.stock - ps.committed;
                if free <= 0 {
                    continue;
                }
                let d = plant.distance(plant.points[sp].node, onode);
                let key = (d, -free, k);
                if best.is_none_or(|b| key < b) {
                    best = Some(key);
                }
            }
            let Some((_, _, k)) = best else {
                break;
            };
            self.waiting.pop_front();
            let sp = plant.storages[k].index();
            self.points[sp].unreserved.push_back(o);
            self.points[sp].committed += 1;
            self.out_s[k] += 1;
            if defer != Some(sp) {
                self.settle_point(sp, t);
            }
        }
    }

    // ----- decisions -----

    /// Pallets held by each loop: its segments, its points' buffers, its
    /// junctions (connectors belong to no loop).
    fn loop_pallets(&self) -> Vec<u32> {
        let plant = self.plant;
        let mut v = vec![0u32; plant.loops.len()];
        for (s, seg) in plant.segments.iter().enumerate() {
            if !seg.is_connector() {
                v[seg.loop_id.index()] += self.segs[s].queue.len() as u32;
            }
        }
        for (p, pt) in plant.points.iter().enumerate() {
            v[pt.loop_id.index()] += self.points[p].buffer.len() as u32;
        }
        for (j, jn) in plant.junctions.iter().enumerate() {
            if self.junctions[j] != JState::Idle {
                v[jn.loop_id.index()] += 1;
            }
        }
        v
    }

    /// The observation of agent `a` (semantics.md, "Observation").
    fn observe(&self, a: u32) -> Vec<f32> {
        let plant = self.plant;
        let agents = plant.n_agents();
        let ns = plant.storages.len();
        let mut obs = Vec::with_capacity(plant.obs_len());
        obs.push(if agents > 1 {
            a as f32 / (agents - 1) as f32
        } else {
            0.0
        });
        for k in 0..ns {
            obs.push((self.in_s[k] as f32 / 16.0).min(1.0));
        }
        for jn in &plant.junctions {
            let c = jn.seg_cross.index();
            obs.push(self.segs[c].queue.len() as f32 / plant.segments[c].cap as f32);
        }
        for k in 0..ns {
            let x = self.out_s[k] as i64 - self.in_s[k] as i64 + 16;
            obs.push((x as f32 / 32.0).clamp(0.0, 1.0));
        }
        obs
    }

    /// Asks `policy` for agent `agent`'s action at tick `t`.
    fn ask(
        &mut self,
        agent: u32,
        class: AgentClass,
        local: u32,
        t: Tick,
        policy: &mut dyn DispatchPolicy,
        rng: &mut Stream,
    ) -> u32 {
        let obs = self.observe(agent);
        let lp = self.loop_pallets();
        let pending = Pending {
            agent,
            class,
            local,
            tick: t,
        };
        let view = View {
            plant: self.plant,
            in_s: &self.in_s,
            out_s: &self.out_s,
            loop_pallets: &lp,
            tick: t,
        };
        let action = policy.decide(
            &Decision {
                pending,
                obs: &obs,
                view,
            },
            rng,
        );
        self.decisions[agent as usize] += 1;
        self.log.push((t, agent, action));
        action
    }

    // ----- one tick -----

    fn phase1(
        &mut self,
        t: Tick,
        incoming: &mut dyn DispatchPolicy,
        junction: &mut dyn DispatchPolicy,
        rng: &mut Stream,
    ) {
        let plant = self.plant;
        // 1. Goods arrivals, incoming point by index.
        for i in 0..plant.incoming.len() {
            let p = plant.incoming[i].index();
            let rate = plant.points[p].arrival_rate_per_tick;
            while tick_of(self.goods_next[i]) <= t {
                debug_assert_eq!(tick_of(self.goods_next[i]), t);
                self.points[p].dock += 1;
                self.goods_arrived += 1;
                self.goods_next[i] += gap(&mut self.goods_rng[i], rate);
                self.settle_point(p, t);
            }
        }
        // 2. Order arrivals.
        while tick_of(self.order_next) <= t {
            debug_assert_eq!(tick_of(self.order_next), t);
            let u: f64 = self.orders_rng.gen();
            let mut chosen = *plant.outgoing.last().expect("an outgoing point");
            let mut acc = 0.0;
            for &o in &plant.outgoing {
                acc += plant.points[o].demand_weight;
                if acc > u {
                    chosen = o;
                    break;
                }
            }
            self.orders.push(Order {
                arrival: t,
                point: chosen.raw(),
            });
            self.waiting.push_back(self.orders.len() - 1);
            self.order_next += gap(&mut self.orders_rng, plant.order_rate_per_tick);
            self.assign_orders(t, None);
        }
        // 3. Point completions, by point index.
        for p in 0..plant.points.len() {
            if self.points[p].server == Server::Busy(t) {
                self.complete_point(p, t, incoming, rng);
            }
        }
        // 4. Junction completions, by junction index.
        for j in 0..plant.junctions.len() {
            if let JState::Busy(pallet, until) = self.junctions[j] {
                if until != t {
                    continue;
                }
                let cross = match self.pallets[pallet].dest {
                    Some(d) => plant.route[j * plant.points.len() + d as usize] == 1,
                    None => {
                        let agent = (plant.incoming.len() + j) as u32;
                        let a = self.ask(agent, AgentClass::Junction, j as u32, t, junction, rng);
                        self.jcount[j].decisions += 1;
                        a == 1
                    }
                };
                self.junctions[j] = JState::Done {
                    pallet,
                    since: t,
                    cross,
                };
            }
        }
        // 5. Segment heads reaching their end, by segment index.
        for s in 0..plant.segments.len() {
            let st = &self.segs[s];
            if st.at_end || st.queue.is_empty() || st.head_arrival != t {
                continue;
            }
            self.segs[s].at_end = true;
            let to = plant.segments[s].to.index();
            match plant.nodes[to].role {
                NodeRole::Point(p) => self.retest(p.index(), t),
                NodeRole::Junction(j) => self.junction_take(j.index(), t),
                NodeRole::Merge(_) => {}
            }
        }
    }

    /// Junction `j`, if idle, takes the pallet at the end of its input.
    fn junction_take(&mut self, j: usize, t: Tick) {
        if self.junctions[j] != JState::Idle {
            return;
        }
        let jn = &self.plant.junctions[j];
        let s = jn.seg_in.index();
        if self.at_end(s).is_some() {
            let pallet = self.depart(s, t);
            self.junctions[j] = JState::Busy(pallet, t + jn.process);
            self.jcount[j].served += 1;
        }
    }

    fn phase2(&mut self, t: Tick) {
        let plant = self.plant;
        let mut admit: Vec<(usize, Source)> = Vec::new();
        // Decide, on the state after phase 1.
        for (d, seg) in plant.segments.iter().enumerate() {
            let from = seg.from.index();
            // (request tick, class, source)
            let mut cands: Vec<(Tick, u8, Source)> = Vec::new();
            match plant.nodes[from].role {
                NodeRole::Point(p) => {
                    let p = p.index();
                    let s_in = plant.points[p].seg_in.index();
                    if self.at_end(s_in).is_some() {
                        cands.push((self.segs[s_in].head_arrival, 0, Source::SegHead(s_in)));
                    }
                    if let Server::Blocked(since) = self.points[p].server {
                        cands.push((since, 1, Source::PointExit(p)));
                    }
                }
                NodeRole::Merge(m) => {
                    let mg = &plant.merges[m];
                    for (class, s) in [(0u8, mg.seg_loop.index()), (1u8, mg.seg_conn.index())] {
                        if self.at_end(s).is_some() {
                            cands.push((self.segs[s].head_arrival, class, Source::SegHead(s)));
                        }
                    }
                }
                NodeRole::Junction(_) => {} // below, per junction
            }
            if let Some(&(_, _, src)) = cands.iter().min_by_key(|c| (c.0, c.1)) {
                if self.can_admit(d, t) {
                    admit.push((d, src));
                }
            }
        }
        for (j, jn) in plant.junctions.iter().enumerate() {
            if let JState::Done { cross, .. } = self.junctions[j] {
                let (chosen, other) = if cross {
                    (jn.seg_cross.index(), jn.seg_stay.index())
                } else {
                    (jn.seg_stay.index(), jn.seg_cross.index())
                };
                if self.can_admit(chosen, t) {
                    admit.push((chosen, Source::Junction { j, other: false }));
                } else if self.can_admit(other, t) {
                    admit.push((other, Source::Junction { j, other: true }));
                }
            }
        }
        // Apply, in segment order.
        admit.sort_by_key(|a| a.0);
        for (d, src) in admit {
            match src {
                Source::SegHead(s) => {
                    let to = plant.segments[s].to.index();
                    let pallet = self.depart(s, t);
                    if let NodeRole::Point(p) = plant.nodes[to].role {
                        if self.pallets[pallet].dest == Some(p.raw()) {
                            self.recirculations += 1;
                        }
                    }
                    self.enter_segment(d, pallet, t);
                }
                Source::PointExit(p) => {
                    let pallet = self.points[p].buffer.pop_front().expect("an exit");
                    self.points[p].server = Server::Idle;
                    let pt = &plant.points[p];
                    if pt.kind == PointKind::Storage && self.pallets[pallet].dest.is_some() {
                        self.out_s[pt.local as usize] -= 1;
                    }
                    self.enter_segment(d, pallet, t);
                    self.settle_point(p, t);
                }
                Source::Junction { j, other } => {
                    let JState::Done { pallet, .. } = self.junctions[j] else {
                        unreachable!("a junction admission needs a served pallet")
                    };
                    let jn = &plant.junctions[j];
                    if d == jn.seg_cross.index() {
                        self.jcount[j].crossed += 1;
                    }
                    if other {
                        if self.pallets[pallet].dest.is_some() {
                            self.jcount[j].detours += 1;
                        } else {
                            self.jcount[j].overrides += 1;
                        }
                    }
                    self.junctions[j] = JState::Idle;
                    self.enter_segment(d, pallet, t);
                    self.junction_take(j, t);
                }
            }
        }
    }

    /// Adds the state after this tick's phase 2 to the time-in-state sums.
    fn accumulate(&mut self) {
        let plant = self.plant;
        for (p, pt) in plant.points.iter().enumerate() {
            let ps = &mut self.points[p];
            ps.sum_buffer += ps.buffer.len() as u64;
            match ps.server {
                Server::Busy(_) => ps.busy_ticks += 1,
                Server::Blocked(_) => ps.blocked_ticks += 1,
                Server::Idle => {
                    let starved = match pt.kind {
                        PointKind::Incoming => ps.dock > 0,
                        PointKind::Storage => !ps.unreserved.is_empty(),
                        PointKind::Outgoing => false,
                    };
                    if starved {
                        ps.starved_ticks += 1;
                    }
                }
            }
        }
        for (j, jn) in plant.junctions.iter().enumerate() {
            if matches!(self.junctions[j], JState::Done { .. }) {
                self.jcount[j].blocked_ticks += 1;
            }
            self.conn_sum[j] += self.segs[jn.seg_cross.index()].queue.len() as u64;
        }
    }

    /// Gridlock after this tick: no pallet event (segment arrival, point or
    /// junction completion, retry) is pending at any later tick, and no
    /// future arrival could move a pallet. Pending events are counted even
    /// when they fall at or after the horizon: near the end of an episode the
    /// plant is not in gridlock just because its next event is late.
    fn gridlocked(&self) -> bool {
        let plant = self.plant;
        // Segment arrivals.
        if self
            .segs
            .iter()
            .any(|st| !st.queue.is_empty() && !st.at_end)
        {
            return false;
        }
        // Point and junction completions.
        if self
            .points
            .iter()
            .any(|ps| matches!(ps.server, Server::Busy(_)))
        {
            return false;
        }
        if self
            .junctions
            .iter()
            .any(|js| matches!(js, JState::Busy(..)))
        {
            return false;
        }
        // Retries: a request whose segment has room admits once its headway passes.
        for (d, seg) in plant.segments.iter().enumerate() {
            let requested = match plant.nodes[seg.from].role {
                NodeRole::Point(p) => {
                    let pp = p.index();
                    self.at_end(plant.points[pp].seg_in.index()).is_some()
                        || matches!(self.points[pp].server, Server::Blocked(_))
                }
                NodeRole::Merge(m) => {
                    let mg = &plant.merges[m];
                    self.at_end(mg.seg_loop.index()).is_some()
                        || self.at_end(mg.seg_conn.index()).is_some()
                }
                NodeRole::Junction(j) => {
                    matches!(self.junctions[j.index()], JState::Done { .. })
                }
            };
            if requested && (self.segs[d].queue.len() as u32) < seg.cap {
                return false;
            }
        }
        // A future arrival could move an empty.
        for (p, pt) in plant.points.iter().enumerate() {
            let ps = &self.points[p];
            let room = (ps.buffer.len() as u32) < pt.buffer;
            let empty_waiting = self
                .at_end(pt.seg_in.index())
                .is_some_and(|pal| self.pallets[pal].dest.is_none());
            match pt.kind {
                PointKind::Incoming => {
                    if empty_waiting && room {
                        return false;
                    }
                    if ps.server == Server::Idle
                        && ps
                            .buffer
                            .front()
                            .is_some_and(|&pal| self.pallets[pal].dest.is_none())
                    {
                        return false;
                    }
                }
                PointKind::Storage => {
                    if empty_waiting && room && ps.stock - ps.committed > 0 {
                        return false;
                    }
                }
                PointKind::Outgoing => {}
            }
        }
        true
    }

    fn finish(self, ticks: Tick, gridlock: Option<Tick>, seed: u64) -> OracleResult {
        let plant = self.plant;
        let final_loop_pallets = self.loop_pallets();
        let tk = ticks.max(1) as f64;
        let points = plant
            .points
            .iter()
            .enumerate()
            .map(|(p, pt)| {
                let ps = &self.points[p];
                PointKpi {
                    name: plant.point_name(PointId::at(p)).to_string(),
                    kind: pt.kind,
                    completions: ps.completions,
                    retrievals: ps.retrievals,
                    mean_buffer: ps.sum_buffer as f64 / tk,
                    max_buffer: ps.max_buffer,
                    buffer_cap: pt.buffer,
                    busy: ps.busy_ticks as f64 / tk,
                    blocked: ps.blocked_ticks as f64 / tk,
                    starved: ps.starved_ticks as f64 / tk,
                }
            })
            .collect();
        let junctions: Vec<JunctionKpi> = plant
            .junctions
            .iter()
            .enumerate()
            .map(|(j, jn)| {
                let c = &self.jcount[j];
                JunctionKpi {
                    name: plant.nodes[jn.node].name.clone(),
                    served: c.served,
                    decisions: c.decisions,
                    crossed: c.crossed,
                    overrides: c.overrides,
                    detours: c.detours,
                    blocked_ticks: c.blocked_ticks,
                    mean_connector: self.conn_sum[j] as f64 / tk,
                }
            })
            .collect();
        let loops = plant
            .loops
            .iter()
            .enumerate()
            .map(|(l, li)| LoopSeries {
                name: li.name.clone(),
                samples: self.samples.iter().map(|s| s[l]).collect(),
            })
            .collect();
        let orders_arrived = self.orders.len() as u64;
        let kpis = Kpis {
            layout: plant.name.clone(),
            seed,
            ticks,
            throughput: self.throughput,
            putaways: self.putaways,
            shipped: self.shipped,
            goods_arrived: self.goods_arrived,
            goods_waiting: self.points.iter().map(|p| p.dock).sum(),
            orders_arrived,
            orders_completed: self.orders_completed,
            orders_unassigned: self.waiting.len() as u64,
            order_backlog: orders_arrived - self.orders_completed,
            mean_lead_time_s: if self.orders_completed > 0 {
                self.lead_sum as f64 / self.orders_completed as f64 / TICKS_PER_SECOND
            } else {
                0.0
            },
            recirculations: self.recirculations,
            overrides: junctions.iter().map(|j| j.overrides).sum(),
            detours: junctions.iter().map(|j| j.detours).sum(),
            decisions: self.decisions,
            points,
            junctions,
            sample_every: SAMPLE_EVERY,
            loops,
            gridlock,
            events: 0,
        };
        OracleResult {
            final_loop_pallets,
            kpis,
            lead_time_sum_ticks: self.lead_sum,
            decisions: self.log,
        }
    }
}

/// Runs one episode of `plant` on `seed` tick by tick, asking `incoming` and
/// `junction` for decisions with the policy stream `Streams::new(seed).policy()`.
///
/// Ticks `0 .. horizon-1` are visited one by one. Gridlock is tested after
/// every tick's phase 2: when no segment head is still travelling, no point or
/// junction is working, no request waits on a segment with room (a retry),
/// and no future goods or order arrival could move an empty pallet, the state
/// can never change again. The run then stops and reports that tick `t` as
/// the gridlock tick and as `ticks` (the time-in-state figures cover ticks
/// `0 .. t-1`; loop samples stop too).
pub fn run_oracle(
    plant: &Arc<Plant>,
    seed: u64,
    incoming: &mut dyn DispatchPolicy,
    junction: &mut dyn DispatchPolicy,
) -> OracleResult {
    let plant: &Plant = plant;
    let mut o = Oracle::new(plant, seed);
    let mut rng = Streams::new(seed).policy();
    let mut ticks = plant.horizon;
    let mut gridlock = None;
    for t in 0..plant.horizon {
        if t % SAMPLE_EVERY == 0 {
            let lp = o.loop_pallets();
            o.samples.push(lp);
        }
        o.phase1(t, incoming, junction, &mut rng);
        o.phase2(t);
        if o.gridlocked() {
            // The state after tick t never changes again: t ticks (0..t-1)
            // were simulated before the freeze.
            gridlock = Some(t);
            ticks = t;
            break;
        }
        o.accumulate();
    }
    o.finish(ticks, gridlock, seed)
}
