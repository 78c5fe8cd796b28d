//! Property tests on randomly generated valid plants: compiling never fails,
//! the engine never panics, and its invariants hold at every event.

use mhs_des::decision::AgentClass;
use mhs_des::model::layout::*;
use mhs_des::model::plant::Plant;
use mhs_des::registry::PolicySpec;
use mhs_des::rng::Streams;
use mhs_des::sim::engine::Sim;
use proptest::prelude::*;
use std::sync::Arc;

#[derive(Debug, Clone)]
struct Shape {
    loops: Vec<Vec<(u8, f64)>>, // (kind 0 I / 1 S / 2 O, gap before the node in m)
    pallet_frac: f64,
    buffers: (u32, u32, u32),
    times: (f64, f64, f64, f64),
    arrivals: f64,
    orders: f64,
    conn: (f64, u32),
    speed: f64,
    ring: bool,
}

fn shape() -> impl Strategy<Value = Shape> {
    (
        prop::collection::vec(prop::collection::vec((0u8..3, 2.0f64..30.0), 1..6), 1..=6),
        0.05f64..0.95,
        (1u32..6, 1u32..9, 1u32..9),
        (0.5f64..8.0, 1.0f64..15.0, 1.0f64..10.0, 0.1f64..2.0),
        0.0f64..1500.0,
        0.0f64..2500.0,
        (3.0f64..15.0, 1u32..7),
        (0.5f64..2.5, any::<bool>()),
    )
        .prop_map(
            |(loops, pallet_frac, buffers, times, arrivals, orders, conn, (speed, ring))| Shape {
                loops,
                pallet_frac,
                buffers,
                times,
                arrivals,
                orders,
                conn,
                speed,
                ring,
            },
        )
}

fn node(name: String, at: f64, kind: NodeKind) -> Node {
    Node {
        demand_weight: (kind == NodeKind::Outgoing).then_some(1.0),
        name,
        at,
        kind,
        process_s: None,
        buffer: None,
        stock: None,
        arrivals_per_hour: None,
    }
}

/// Connectors (from loop, to loop) of `n` loops: a chain joins neighbours
/// both ways; a ring goes one way round, 0 -> 1 -> ... -> n-1 -> 0. Both
/// keep every loop reachable from every other.
fn edges(n: usize, ring: bool) -> Vec<(usize, usize)> {
    if ring && n >= 3 {
        (0..n).map(|a| (a, (a + 1) % n)).collect()
    } else {
        (0..n.saturating_sub(1))
            .flat_map(|a| [(a, a + 1), (a + 1, a)])
            .collect()
    }
}

fn build(s: &Shape) -> Layout {
    let n = s.loops.len();
    let edges = edges(n, s.ring);
    let mut loops = Vec::new();
    let mut connectors = Vec::new();
    for (li, kinds) in s.loops.iter().enumerate() {
        let mut nodes = Vec::new();
        let mut at = 0.0;
        let mut push = |kind: NodeKind, name: String, gap: f64, nodes: &mut Vec<Node>| {
            nodes.push(node(name, at, kind));
            at += gap;
        };
        // Loop 0 always has one point of each kind.
        if li == 0 {
            push(NodeKind::Incoming, "I0".into(), 5.0, &mut nodes);
            push(NodeKind::Storage, "S0".into(), 5.0, &mut nodes);
            push(NodeKind::Outgoing, "O0".into(), 5.0, &mut nodes);
        }
        for (k, &(kind, gap)) in kinds.iter().enumerate() {
            let (kind, tag) = match kind {
                0 => (NodeKind::Incoming, "I"),
                1 => (NodeKind::Storage, "S"),
                _ => (NodeKind::Outgoing, "O"),
            };
            push(kind, format!("{tag}{li}_{k}"), gap, &mut nodes);
        }
        // Connector a -> b leaves junction "J{a}_{b}" on loop a and joins
        // merge "M{a}_{b}" on loop b.
        for &(a, b) in &edges {
            if a == li {
                push(NodeKind::Junction, format!("J{a}_{b}"), 4.0, &mut nodes);
                connectors.push(Connector {
                    from: format!("J{a}_{b}"),
                    to: format!("M{a}_{b}"),
                    length: s.conn.0,
                    // No more than fit on it (validation refuses more).
                    cap: Some(s.conn.1.min(capacity(s.conn.0, 1.25))),
                    speed: None,
                });
            }
            if b == li {
                push(NodeKind::Merge, format!("M{a}_{b}"), 4.0, &mut nodes);
            }
        }
        loops.push(Loop {
            name: format!("L{li}"),
            length: at + 3.0,
            speed: None,
            nodes,
        });
    }
    let mut l = Layout {
        name: "random".into(),
        horizon_s: 600.0,
        pallets: 1,
        conveyor: Conveyor {
            speed: s.speed,
            pitch: 1.25,
        },
        incoming: IncomingDefaults {
            process_s: s.times.0,
            buffer: s.buffers.0,
            arrivals_per_hour: s.arrivals,
        },
        storage: StorageDefaults {
            process_s: s.times.1,
            buffer: s.buffers.1,
            initial_stock: 3,
        },
        outgoing: OutgoingDefaults {
            process_s: s.times.2,
            buffer: s.buffers.2,
        },
        junction: JunctionDefaults {
            process_s: s.times.3,
        },
        orders: Orders {
            per_hour: s.orders,
            assignment: Assignment::NearestFreeStock,
        },
        loops,
        connectors,
    };
    let cap: u32 = l
        .loops
        .iter()
        .map(|lp| {
            let k = lp.nodes.len();
            (0..k)
                .map(|i| {
                    let len = if i + 1 < k {
                        lp.nodes[i + 1].at - lp.nodes[i].at
                    } else {
                        lp.length - lp.nodes[i].at
                    };
                    capacity(len, 1.25)
                })
                .sum::<u32>()
        })
        .sum();
    l.pallets = ((cap as f64 * s.pallet_frac) as u32).max(1);
    l
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 96, .. ProptestConfig::default() })]

    #[test]
    fn random_plants_run_and_keep_invariants(s in shape(), seed in 0u64..1000) {
        let layout = build(&s);
        let problems = layout.validate(None);
        prop_assert!(problems.is_empty(), "generator made an invalid layout: {problems:?}");
        let plant = Arc::new(Plant::compile(layout, "random").map_err(|e| TestCaseError::fail(e.to_string()))?);
        for (inc, jun) in [("random", "random"), ("high", "rule")] {
            let mut sim = Sim::new(plant.clone(), seed);
            sim.enable_checks();
            sim.run(
                PolicySpec::parse(inc, &plant).unwrap().build(&plant, AgentClass::Incoming).unwrap().as_mut(),
                PolicySpec::parse(jun, &plant).unwrap().build(&plant, AgentClass::Junction).unwrap().as_mut(),
                &mut Streams::new(seed).policy(),
            );
            prop_assert_eq!(sim.violation(), None);
            let k = sim.kpis();
            prop_assert_eq!(k.throughput, k.putaways + k.shipped);
            prop_assert!(k.ticks <= plant.horizon);
        }
    }
}

/// The generator makes what it promises: six-loop rings and chains compile,
/// with the hop counts of their topology.
#[test]
fn six_loop_rings_and_chains_compile() {
    for ring in [false, true] {
        let s = Shape {
            loops: vec![vec![(1, 6.0), (2, 6.0)]; 6],
            pallet_frac: 0.5,
            buffers: (2, 4, 4),
            times: (2.0, 5.0, 3.0, 0.5),
            arrivals: 600.0,
            orders: 900.0,
            conn: (6.0, 3),
            speed: 1.25,
            ring,
        };
        let plant = Plant::compile(build(&s), "six").unwrap();
        assert_eq!(plant.loops.len(), 6);
        let hops = |a: usize, b: usize| plant.loop_hops[a * 6 + b];
        // Loop 5 to loop 0: one hop round a ring, five down a chain.
        assert_eq!((hops(0, 5), hops(5, 0)), if ring { (5, 1) } else { (5, 5) });
        assert_eq!(plant.junctions.len(), if ring { 6 } else { 10 });
    }
}
