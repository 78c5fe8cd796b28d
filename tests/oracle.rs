//! The event engine against the naive tick-stepped oracle (`mhs_des::sim::oracle`):
//! same decisions (tick, agent, action, observation, view) in the same order,
//! and the same KPIs, on several seeds and policies.

use mhs_des::decision::AgentClass;
use mhs_des::decision::{Decision, DispatchPolicy};
use mhs_des::model::layout::Layout;
use mhs_des::model::plant::{Plant, Tick};
use mhs_des::policy::Heuristic;
use mhs_des::rng::{Stream, Streams};
use mhs_des::sim::engine::Sim;
use mhs_des::sim::kpi::Kpis;
use mhs_des::sim::oracle::{initial_spread, run_oracle, OracleResult};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// One decision as a policy saw it.
#[derive(Debug, Clone, PartialEq)]
struct Rec {
    tick: Tick,
    view_tick: Tick,
    agent: u32,
    class: AgentClass,
    local: u32,
    action: u32,
    /// The observation, bit for bit.
    obs: Vec<u32>,
    in_s: Vec<u32>,
    out_s: Vec<u32>,
    loop_pallets: Vec<u32>,
}

/// One log shared by the recorders of both agent classes, in asking order.
type Log = Arc<Mutex<Vec<Rec>>>;

/// Records every decision and delegates to an inner policy.
struct Recorder {
    inner: Box<dyn DispatchPolicy>,
    log: Log,
}

impl Recorder {
    fn new(word: &str, class: AgentClass, log: &Log) -> Recorder {
        Recorder {
            inner: Heuristic::parse(word, "three_loop")
                .unwrap()
                .build(class)
                .unwrap(),
            log: log.clone(),
        }
    }
}

impl DispatchPolicy for Recorder {
    fn name(&self) -> String {
        format!("recorded {}", self.inner.name())
    }

    fn decide(&mut self, d: &Decision<'_>, rng: &mut Stream) -> u32 {
        let action = self.inner.decide(d, rng);
        self.log.lock().unwrap().push(Rec {
            tick: d.pending.tick,
            view_tick: d.view.tick,
            agent: d.pending.agent,
            class: d.pending.class,
            local: d.pending.local,
            action,
            obs: d.obs.iter().map(|x| x.to_bits()).collect(),
            in_s: d.view.in_s.to_vec(),
            out_s: d.view.out_s.to_vec(),
            loop_pallets: d.view.loop_pallets.to_vec(),
        });
        action
    }
}

struct Outcome {
    kpis: Kpis,
    recs: Vec<Rec>,
    elapsed: Duration,
}

fn take(log: &Log) -> Vec<Rec> {
    std::mem::take(&mut *log.lock().unwrap())
}

fn run_engine(plant: &Arc<Plant>, seed: u64, pi: &str, pj: &str) -> Outcome {
    let log = Log::default();
    let mut inc = Recorder::new(pi, AgentClass::Incoming, &log);
    let mut jun = Recorder::new(pj, AgentClass::Junction, &log);
    let t0 = Instant::now();
    let mut sim = Sim::new(plant.clone(), seed);
    sim.run(&mut inc, &mut jun, &mut Streams::new(seed).policy());
    let kpis = sim.kpis();
    let elapsed = t0.elapsed();
    Outcome {
        kpis,
        recs: take(&log),
        elapsed,
    }
}

fn run_naive(plant: &Arc<Plant>, seed: u64, pi: &str, pj: &str) -> (OracleResult, Outcome) {
    let log = Log::default();
    let mut inc = Recorder::new(pi, AgentClass::Incoming, &log);
    let mut jun = Recorder::new(pj, AgentClass::Junction, &log);
    let t0 = Instant::now();
    let res = run_oracle(plant, seed, &mut inc, &mut jun);
    let elapsed = t0.elapsed();
    let out = Outcome {
        kpis: res.kpis.clone(),
        recs: take(&log),
        elapsed,
    };
    (res, out)
}

fn close(a: f64, b: f64) -> bool {
    (a - b).abs() <= 1e-9 * (1.0 + a.abs().max(b.abs()))
}

/// Differences between the engine's KPIs `e` and the oracle's `o`: first the
/// fields that must be equal, then the time-in-state averages (looser, as
/// their exact definition is the engine's).
fn kpi_diffs(e: &Kpis, o: &OracleResult) -> (Vec<String>, Vec<String>) {
    let k = &o.kpis;
    let mut hard = Vec::new();
    let mut soft = Vec::new();
    macro_rules! eq {
        ($($f:ident),*) => {$(
            if e.$f != k.$f {
                hard.push(format!("{}: engine {:?} oracle {:?}", stringify!($f), e.$f, k.$f));
            }
        )*};
    }
    eq!(
        ticks,
        throughput,
        putaways,
        shipped,
        goods_arrived,
        goods_waiting,
        orders_arrived,
        orders_completed,
        orders_unassigned,
        order_backlog,
        recirculations,
        overrides,
        detours,
        decisions,
        gridlock,
        sample_every
    );
    // Lead time: the engine reports the mean in seconds.
    let mean = if k.orders_completed > 0 {
        o.lead_time_sum_ticks as f64 / k.orders_completed as f64 / 10.0
    } else {
        0.0
    };
    if !close(e.mean_lead_time_s, mean) {
        hard.push(format!(
            "mean_lead_time_s: engine {} oracle {} (sum {} ticks)",
            e.mean_lead_time_s, mean, o.lead_time_sum_ticks
        ));
    }
    if e.points.len() != k.points.len() {
        hard.push("number of points".into());
    }
    for (a, b) in e.points.iter().zip(&k.points) {
        if (a.completions, a.retrievals, a.max_buffer)
            != (b.completions, b.retrievals, b.max_buffer)
        {
            hard.push(format!(
                "point {}: engine completions/retrievals/max_buffer {}/{}/{} oracle {}/{}/{}",
                a.name,
                a.completions,
                a.retrievals,
                a.max_buffer,
                b.completions,
                b.retrievals,
                b.max_buffer
            ));
        }
        for (what, x, y) in [
            ("mean_buffer", a.mean_buffer, b.mean_buffer),
            ("busy", a.busy, b.busy),
            ("blocked", a.blocked, b.blocked),
            ("starved", a.starved, b.starved),
        ] {
            if !close(x, y) {
                soft.push(format!("point {} {what}: engine {x} oracle {y}", a.name));
            }
        }
    }
    if e.junctions.len() != k.junctions.len() {
        hard.push("number of junctions".into());
    }
    for (a, b) in e.junctions.iter().zip(&k.junctions) {
        let ea = (
            a.served,
            a.decisions,
            a.crossed,
            a.overrides,
            a.detours,
            a.blocked_ticks,
        );
        let ob = (
            b.served,
            b.decisions,
            b.crossed,
            b.overrides,
            b.detours,
            b.blocked_ticks,
        );
        if ea != ob {
            hard.push(format!(
                "junction {}: engine served/decisions/crossed/overrides/detours/blocked {:?} oracle {:?}",
                a.name, ea, ob
            ));
        }
        if !close(a.mean_connector, b.mean_connector) {
            soft.push(format!(
                "junction {} mean_connector: engine {} oracle {}",
                a.name, a.mean_connector, b.mean_connector
            ));
        }
    }
    let es: Vec<&Vec<u32>> = e.loops.iter().map(|l| &l.samples).collect();
    let os: Vec<&Vec<u32>> = k.loops.iter().map(|l| &l.samples).collect();
    if es != os {
        hard.push(format!("loop samples: engine {es:?} oracle {os:?}"));
    }
    (hard, soft)
}

/// What one comparison covered.
#[derive(Default)]
struct Tally {
    episodes: usize,
    ticks: i64,
    decisions: usize,
    throughput: u64,
    recirculations: u64,
    overrides: u64,
    detours: u64,
    junction_blocked_ticks: u64,
    gridlocks: usize,
    engine: Duration,
    oracle: Duration,
    soft: Vec<String>,
}

impl Tally {
    fn report(&self, what: &str) {
        eprintln!(
            "{what}: {} episodes, {} ticks, {} decisions identical (throughput {}, recirculations {}, \
             overrides {}, detours {}, junction blocked ticks {}, gridlocks {}); engine {:?}, oracle {:?} ({:.1}x)",
            self.episodes,
            self.ticks,
            self.decisions,
            self.throughput,
            self.recirculations,
            self.overrides,
            self.detours,
            self.junction_blocked_ticks,
            self.gridlocks,
            self.engine,
            self.oracle,
            self.oracle.as_secs_f64() / self.engine.as_secs_f64().max(1e-9)
        );
        for s in self.soft.iter().take(20) {
            eprintln!("  time-in-state difference: {s}");
        }
        assert!(
            self.soft.is_empty(),
            "{what}: {} time-in-state differences (first shown above)",
            self.soft.len()
        );
    }
}

/// Compares the engine and the oracle on one episode: identical decisions,
/// identical KPIs, the gridlock tick included.
fn compare(
    plant: &Arc<Plant>,
    seed: u64,
    pi: &str,
    pj: &str,
    tally: &mut Tally,
) -> (Kpis, OracleResult) {
    let eng = run_engine(plant, seed, pi, pj);
    let (res, ora) = run_naive(plant, seed, pi, pj);
    let label = format!(
        "{} (horizon {}, {} pallets) seed {seed} {pi}+{pj}",
        plant.name, plant.horizon, plant.pallets
    );
    // The oracle's own log agrees with what the recorders saw.
    let own: Vec<(Tick, u32, u32)> = ora
        .recs
        .iter()
        .map(|r| (r.tick, r.agent, r.action))
        .collect();
    assert_eq!(own, res.decisions, "{label}: oracle log vs its recorders");
    if let Some(i) = (0..eng.recs.len().min(ora.recs.len())).find(|&i| eng.recs[i] != ora.recs[i]) {
        panic!(
            "{label}: decision {i} differs\n  engine {:?}\n  oracle {:?}\n  previous {:?}",
            eng.recs[i],
            ora.recs[i],
            i.checked_sub(1).map(|p| &eng.recs[p])
        );
    }
    assert_eq!(
        eng.recs.len(),
        ora.recs.len(),
        "{label}: engine asked {} decisions, oracle {}",
        eng.recs.len(),
        ora.recs.len()
    );
    let (hard, soft) = kpi_diffs(&eng.kpis, &res);
    tally
        .soft
        .extend(soft.into_iter().map(|s| format!("{label}: {s}")));
    assert!(
        hard.is_empty(),
        "{label}: KPIs differ:\n  {}",
        hard.join("\n  ")
    );
    let k = &eng.kpis;
    tally.episodes += 1;
    tally.ticks += k.ticks;
    tally.decisions += eng.recs.len();
    tally.throughput += k.throughput;
    tally.recirculations += k.recirculations;
    tally.overrides += k.overrides;
    tally.detours += k.detours;
    tally.junction_blocked_ticks += k.junctions.iter().map(|j| j.blocked_ticks).sum::<u64>();
    tally.gridlocks += usize::from(k.gridlock.is_some());
    tally.engine += eng.elapsed;
    tally.oracle += ora.elapsed;
    (eng.kpis, res)
}

/// (incoming, junction) policy pairs compared.
const POLICIES: [(&str, &str); 4] = [
    ("high", "rule"),
    ("random", "junction-random"),
    ("low", "rule"),
    ("medium", "rule"),
];

fn compare_all(plant: &Arc<Plant>, seeds: std::ops::RangeInclusive<u64>, what: &str) {
    let mut tally = Tally::default();
    for seed in seeds {
        for (pi, pj) in POLICIES {
            compare(plant, seed, pi, pj, &mut tally);
        }
    }
    tally.report(what);
}

/// The three-loop plant with a shorter horizon.
fn three_loop_for(seconds: f64) -> Layout {
    let mut l = Layout::three_loop();
    l.horizon_s = seconds;
    l
}

fn compile(l: Layout) -> Arc<Plant> {
    Arc::new(Plant::compile(l, "oracle test").unwrap())
}

#[test]
fn initial_spread_matches_the_plant() {
    for plant in [Plant::tiny(), Plant::three_loop()] {
        assert_eq!(initial_spread(&plant), plant.initial, "{}", plant.name);
    }
}

#[test]
fn tiny_full_horizon_matches_engine() {
    compare_all(&Arc::new(Plant::tiny()), 1..=4, "tiny, full horizon");
}

#[test]
fn three_loop_short_horizon_matches_engine() {
    compare_all(&compile(three_loop_for(300.0)), 1..=4, "three_loop, 300 s");
}

#[test]
fn three_loop_full_hour_matches_engine() {
    compare_all(&Arc::new(Plant::three_loop()), 1..=2, "three_loop, 1 h");
}

/// Congested variants: connectors of cap 1 or 2, pallets up to the loops'
/// capacity, slow junctions, small storage buffers, high order rates. They
/// exercise overrides, detours, blocked junctions, merges under load,
/// recirculations and unassigned orders.
#[test]
fn congested_three_loop_matches_engine() {
    let cap = Plant::three_loop().loop_capacity();
    let mut tally = Tally::default();
    for (pallets, conn_cap, junction_s, orders, buffer) in [
        (cap, 1u32, 0.5, 2400.0, 8u32),
        (cap - 20, 2, 5.0, 2400.0, 8),
        (500, 1, 0.5, 4000.0, 2),
        (300, 6, 0.5, 2400.0, 1),
    ] {
        let mut l = three_loop_for(600.0);
        l.pallets = pallets;
        l.junction.process_s = junction_s;
        l.orders.per_hour = orders;
        l.storage.buffer = buffer;
        for c in l.connectors.iter_mut() {
            c.cap = Some(conn_cap);
        }
        let plant = compile(l);
        for seed in 1..=2 {
            for (pi, pj) in POLICIES {
                compare(&plant, seed, pi, pj, &mut tally);
            }
        }
    }
    tally.report("three_loop congested, 600 s");
    assert!(tally.overrides > 0 && tally.detours > 0 && tally.junction_blocked_ticks > 0);
}

/// Dense tiny variants (up to the loop's 80 places, small buffers, little or
/// no stock, many orders), some of which end in gridlock.
///
/// The gridlock tick is compared exactly too: both report the tick after
/// which the state is frozen (a retry is never scheduled on a full segment).
#[test]
fn dense_tiny_and_gridlock_match_engine() {
    let mut tally = Tally::default();
    let mut gridlocks = Vec::new();
    for (pallets, buf, stock) in [(80u32, 1u32, 0u32), (80, 3, 0), (79, 1, 2), (80, 4, 5)] {
        let mut l = Layout::tiny();
        l.pallets = pallets;
        l.incoming.buffer = buf;
        l.storage.buffer = buf;
        l.outgoing.buffer = buf;
        l.storage.initial_stock = stock;
        l.orders.per_hour = 400.0;
        let plant = compile(l);
        for seed in 1..=4 {
            for (pi, pj) in POLICIES {
                let (e, o) = compare(&plant, seed, pi, pj, &mut tally);
                let label = format!(
                    "tiny {pallets} pallets buffers {buf} stock {stock} seed {seed} {pi}+{pj}"
                );
                match (e.gridlock, o.kpis.gridlock) {
                    (None, None) => {}
                    (Some(ge), Some(go)) => {
                        assert_eq!(ge, go, "{label}: gridlock engine {ge} oracle {go}");
                        gridlocks.push(format!("{label}: engine {ge}, oracle {go}"));
                    }
                    (ge, go) => panic!("{label}: gridlock engine {ge:?} oracle {go:?}"),
                }
            }
        }
    }
    for g in &gridlocks {
        eprintln!("  gridlock {g}");
    }
    tally.report("tiny dense, full horizon");
    assert!(!gridlocks.is_empty(), "no variant gridlocked any more");
}

/// The four-loop one-way ring (`layouts/ring4.ron`): connectors that close
/// a cycle, routes that cross three connectors, and a congested variant.
#[test]
fn four_loop_ring_matches_engine() {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("layouts/ring4.ron");
    let ring = Plant::load(&path).unwrap();
    assert_eq!((ring.loops.len(), ring.junctions.len()), (4, 4));
    let mut l = ring.layout.clone();
    l.horizon_s = 900.0;
    compare_all(&compile(l.clone()), 1..=3, "ring4, 900 s");
    l.pallets = 230;
    l.orders.per_hour = 1500.0;
    for c in l.connectors.iter_mut() {
        c.cap = Some(2);
    }
    compare_all(&compile(l), 1..=2, "ring4 congested, 900 s");
}
