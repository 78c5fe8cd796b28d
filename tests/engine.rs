//! Engine behaviour: exact hand-computed timelines, invariants at every event,
//! determinism, common random numbers, gridlock.

use mhs_des::decision::AgentClass;
use mhs_des::decision::{Decision, DispatchPolicy};
use mhs_des::model::layout::Layout;
use mhs_des::model::plant::{Plant, PointKind};
use mhs_des::policy::Heuristic;
use mhs_des::rng::{Stream, Streams};
use mhs_des::sim::engine::{LogKind, Sim};
use mhs_des::study::eval::{run_matrix, Contender};
use std::sync::Arc;

/// Always the same storage.
struct Fixed(u32);
impl DispatchPolicy for Fixed {
    fn name(&self) -> String {
        "fixed".into()
    }
    fn decide(&mut self, _: &Decision<'_>, _: &mut Stream) -> u32 {
        self.0
    }
}

fn spec(word: &str, class: AgentClass) -> Box<dyn DispatchPolicy> {
    Heuristic::parse(word, "three_loop")
        .unwrap()
        .build(class)
        .unwrap()
}

fn run_checked(plant: &Arc<Plant>, seed: u64, inc: &str, jun: &str) -> Sim {
    let mut sim = Sim::new(plant.clone(), seed);
    sim.enable_checks();
    sim.run(
        spec(inc, AgentClass::Incoming).as_mut(),
        spec(jun, AgentClass::Junction).as_mut(),
        &mut Streams::new(seed).policy(),
    );
    sim
}

/// tiny.ron with one pallet, goods always waiting (36000/h = one per tick on
/// average) and no orders: the pallet's life can be computed by hand.
fn one_pallet_plant() -> Arc<Plant> {
    let mut l = Layout::tiny();
    l.pallets = 1;
    l.incoming.arrivals_per_hour = 36000.0;
    l.orders.per_hour = 0.0;
    Arc::new(Plant::compile(l, "one_pallet").unwrap())
}

#[test]
fn single_pallet_timeline_is_exact() {
    // Four 25 m segments: 200 ticks each, headway 10. The pallet starts on
    // I1->S1 (largest remainder, ties to the lower index), halfway: ready at
    // 100. Empty, it passes S1 (100), S2 (300), O1 (500) and enters I1 at 700;
    // loading ends at 750 (decision: S2); it passes S1 at 950, enters S2 at
    // 1150, the put-away ends at 1250; empty again, it passes O1 at 1450 and
    // enters I1 at 1650. From then on the cycle repeats every 950 ticks.
    let plant = one_pallet_plant();
    let mut sim = Sim::new(plant.clone(), 3);
    sim.enable_log();
    sim.enable_checks();
    sim.run(
        &mut Fixed(1),
        spec("rule", AgentClass::Junction).as_mut(),
        &mut Streams::new(3).policy(),
    );
    assert_eq!(sim.violation(), None);
    let k = sim.kpis();
    let log = sim.take_log();
    let moves: Vec<(i64, LogKind, u32)> = log
        .iter()
        // The pallet's moves and decisions (not the point-state, job-start
        // and arrival records around them).
        .filter(|r| {
            matches!(
                r.kind,
                LogKind::Admit | LogKind::Enter | LogKind::Done | LogKind::Serve | LogKind::Decide
            )
        })
        .map(|r| (r.tick, r.kind, r.entity))
        .take(12)
        .collect();
    use LogKind::*;
    assert_eq!(
        moves,
        vec![
            (100, Admit, 1),
            (300, Admit, 2),
            (500, Admit, 3),
            (700, Enter, 0),
            (750, Done, 0),
            (750, Decide, 0),
            (750, Admit, 0),
            (950, Admit, 1),
            (1150, Enter, 2),
            (1250, Done, 2),
            (1250, Admit, 2),
            (1450, Admit, 3),
        ]
    );
    let decide_ticks: Vec<i64> = log
        .iter()
        .filter(|r| r.kind == Decide)
        .map(|r| r.tick)
        .collect();
    assert_eq!(decide_ticks, vec![750, 1700, 2650, 3600, 4550, 5500]);
    // Put-aways end at 1250 + 950 k; the one ending at 6000 is past the horizon.
    assert_eq!(k.throughput, 5);
    assert_eq!(k.putaways, 5);
    assert_eq!(k.shipped, 0);
    assert_eq!(k.decisions, vec![6]);
    assert_eq!(k.recirculations, 0);
    let s2 = &k.points[2];
    assert_eq!(s2.completions, 5);
    // Busy 6 x 100 ticks (the sixth put-away runs 5900..6000) of 6000.
    assert!((s2.busy - 0.1).abs() < 1e-12, "{}", s2.busy);
    let i1 = &k.points[0];
    assert!((i1.busy - 300.0 / 6000.0).abs() < 1e-12, "{}", i1.busy);
    assert_eq!(i1.completions, 6);
    assert_eq!(k.gridlock, None);
}

#[test]
fn invariants_hold_at_every_event() {
    let three = Arc::new(Plant::three_loop());
    for (seed, inc, jun) in [
        (0, "high", "rule"),
        (1, "random", "random"),
        (2, "low", "rule"),
        (3, "medium", "random"),
    ] {
        let sim = run_checked(&three, seed, inc, jun);
        assert_eq!(sim.violation(), None, "three_loop seed {seed} {inc}/{jun}");
        let k = sim.kpis();
        assert_eq!(k.gridlock, None);
        assert_eq!(k.throughput, k.putaways + k.shipped);
        let by_points: u64 = k
            .points
            .iter()
            .filter(|p| p.kind != PointKind::Incoming)
            .map(|p| p.completions)
            .sum();
        assert_eq!(k.throughput, by_points);
        assert!(k.points.iter().all(|p| p.max_buffer <= p.buffer_cap));
        assert!(k.throughput > 3000, "{}", k.throughput);
    }
    let tiny = Arc::new(Plant::tiny());
    for seed in 0..8 {
        let sim = run_checked(&tiny, seed, "random", "rule");
        assert_eq!(sim.violation(), None, "tiny seed {seed}");
    }
}

#[test]
fn same_seed_same_bits() {
    let plant = Arc::new(Plant::three_loop());
    let go = || {
        let mut sim = Sim::new(plant.clone(), 42);
        sim.enable_log();
        sim.run(
            spec("random", AgentClass::Incoming).as_mut(),
            spec("random", AgentClass::Junction).as_mut(),
            &mut Streams::new(42).policy(),
        );
        (sim.kpis(), sim.take_log())
    };
    let (k1, l1) = go();
    let (k2, l2) = go();
    assert_eq!(k1, k2);
    assert_eq!(l1, l2);
    assert!(l1.len() > 100_000);
    let (k3, _) = {
        let mut sim = Sim::new(plant.clone(), 43);
        sim.run(
            spec("random", AgentClass::Incoming).as_mut(),
            spec("random", AgentClass::Junction).as_mut(),
            &mut Streams::new(43).policy(),
        );
        (sim.kpis(), ())
    };
    assert_ne!(
        k1.throughput, k3.throughput,
        "different seeds should differ"
    );
}

/// Plays `sim` with High and the junction rule until the first incoming
/// decision at or after `until` (left pending), or the end; `first` answers
/// the first decision instead of the policies.
fn play_until(sim: &mut Sim, until: i64, first: Option<u32>) {
    let mut inc = spec("high", AgentClass::Incoming);
    let mut jun = spec("rule", AgentClass::Junction);
    let mut rng = Streams::new(0).policy();
    let mut first = first;
    while let Some(pd) = sim.next_decision() {
        if pd.tick >= until && pd.class == AgentClass::Incoming && first.is_none() {
            break;
        }
        let a = match first.take() {
            Some(a) => a,
            None => {
                let d = Decision {
                    pending: pd,
                    obs: &[],
                    view: sim.view(),
                };
                match pd.class {
                    AgentClass::Incoming => inc.decide(&d, &mut rng),
                    AgentClass::Junction => jun.decide(&d, &mut rng),
                }
            }
        };
        sim.act(a);
    }
}

#[test]
fn a_cloned_sim_is_a_fork_of_the_same_episode() {
    let plant = Arc::new(Plant::three_loop());
    let mut whole = Sim::new(plant.clone(), 9);
    whole.enable_log();
    play_until(&mut whole, i64::MAX, None);
    let mut sim = Sim::new(plant.clone(), 9);
    sim.enable_log();
    play_until(&mut sim, 18_000, None);
    let mut fork = sim.clone();
    play_until(&mut sim, i64::MAX, None);
    play_until(&mut fork, i64::MAX, None);
    assert_eq!(sim.kpis(), whole.kpis());
    assert_eq!(fork.kpis(), whole.kpis());
    assert_eq!(fork.take_log(), whole.take_log());
    // A fork that answers the pending decision otherwise lives on its own
    // and leaves the original alone.
    let mut sim = Sim::new(plant.clone(), 9);
    play_until(&mut sim, 18_000, None);
    let mut other = sim.clone();
    play_until(&mut other, i64::MAX, Some(19));
    play_until(&mut sim, i64::MAX, None);
    assert_eq!(sim.kpis(), whole.kpis());
    assert_ne!(other.kpis(), whole.kpis());
}

#[test]
fn thread_count_does_not_change_results() {
    let plant = Arc::new(Plant::three_loop());
    let cs = vec![
        Contender::with_rule("random", &plant).unwrap(),
        Contender::with_rule("high", &plant).unwrap(),
    ];
    let seeds: Vec<u64> = (0..6).collect();
    let pb = indicatif::ProgressBar::hidden();
    let on = |threads| {
        let log = mhs_des::resume::Cells::none();
        rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap()
            .install(|| run_matrix(&plant, &cs, &seeds, &pb, (&log, "")).unwrap())
    };
    let (one, two) = (on(1), on(2));
    assert_eq!(one, two);
}

#[test]
fn policies_face_the_same_goods_and_orders() {
    let plant = Arc::new(Plant::three_loop());
    for seed in [5, 6] {
        let a = run_checked(&plant, seed, "random", "rule").kpis();
        let b = run_checked(&plant, seed, "high", "random").kpis();
        assert_eq!(a.goods_arrived, b.goods_arrived);
        assert_eq!(a.orders_arrived, b.orders_arrived);
        assert_ne!(a.throughput, b.throughput);
    }
}

#[test]
fn full_loop_without_arrivals_gridlocks_and_stops() {
    let mut l = Layout::tiny();
    l.pallets = 80; // every segment full: no head can pass
    l.incoming.arrivals_per_hour = 0.0;
    l.orders.per_hour = 0.0;
    let plant = Arc::new(Plant::compile(l, "jam").unwrap());
    let sim = run_checked(&plant, 0, "high", "rule");
    let k = sim.kpis();
    let t = k
        .gridlock
        .expect("a full loop with nothing to do is gridlocked");
    assert!(t < 1000, "detected at {t}");
    assert_eq!(k.throughput, 0);
    // With goods arriving, the incoming point drains the loop: no gridlock.
    let mut l = Layout::tiny();
    l.pallets = 80;
    let plant = Arc::new(Plant::compile(l, "busy").unwrap());
    let sim = run_checked(&plant, 0, "high", "rule");
    assert_eq!(sim.violation(), None);
    assert_eq!(sim.kpis().gridlock, None);
}

#[test]
fn observation_is_in_range_and_shaped() {
    let plant = Arc::new(Plant::three_loop());
    let mut sim = Sim::new(plant.clone(), 9);
    let mut obs = vec![0.0f32; plant.obs_len()];
    let mut high = spec("high", AgentClass::Incoming);
    let mut rng = Streams::new(9).policy();
    let mut n = 0;
    while let Some(pd) = sim.next_decision() {
        sim.observe(pd.agent as usize, &mut obs);
        assert!(obs.iter().all(|x| (0.0..=1.0).contains(x)), "{obs:?}");
        assert!((obs[0] - pd.agent as f32 / 7.0).abs() < 1e-6);
        let a = match pd.class {
            AgentClass::Incoming => {
                let d = Decision {
                    pending: pd,
                    obs: &obs,
                    view: sim.view(),
                };
                high.decide(&d, &mut rng)
            }
            AgentClass::Junction => 0,
        };
        sim.act(a);
        n += 1;
    }
    assert!(n > 1000);
    assert!(sim.is_done());
}

#[test]
fn heap_and_wheel_queues_agree() {
    use mhs_des::sim::queue::QueueKind;
    let plant = Arc::new(Plant::three_loop());
    let go = |kind: QueueKind| {
        let mut sim = Sim::with_queue(plant.clone(), 11, kind);
        sim.enable_log();
        sim.run(
            spec("random", AgentClass::Incoming).as_mut(),
            spec("rule", AgentClass::Junction).as_mut(),
            &mut Streams::new(11).policy(),
        );
        (sim.kpis(), sim.take_log())
    };
    let (kw, lw) = go(QueueKind::Wheel);
    let (kh, lh) = go(QueueKind::Heap);
    assert_eq!(kw, kh);
    assert_eq!(lw, lh);
}
