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
}

fn shape() -> impl Strategy<Value = Shape> {
    (
        prop::collection::vec(prop::collection::vec((0u8..3, 2.0f64..30.0), 1..6), 1..4),
        0.05f64..0.95,
        (1u32..6, 1u32..9, 1u32..9),
        (0.5f64..8.0, 1.0f64..15.0, 1.0f64..10.0, 0.1f64..2.0),
        0.0f64..1500.0,
        0.0f64..2500.0,
        (3.0f64..15.0, 1u32..7),
        0.5f64..2.5,
    )
        .prop_map(
            |(loops, pallet_frac, buffers, times, arrivals, orders, conn, speed)| Shape {
                loops,
                pallet_frac,
                buffers,
                times,
                arrivals,
                orders,
                conn,
                speed,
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

fn build(s: &Shape) -> Layout {
    let n = s.loops.len();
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
        // Connectors a -> b leave junction "J{a}_{b}" on loop a and join merge
        // "M{a}_{b}" on loop b; neighbours are joined both ways, so the plant
        // stays strongly connected.
        if li + 1 < n {
            push(
                NodeKind::Junction,
                format!("J{li}_{}", li + 1),
                4.0,
                &mut nodes,
            );
            push(
                NodeKind::Merge,
                format!("M{}_{li}", li + 1),
                4.0,
                &mut nodes,
            );
            connectors.push(Connector {
                from: format!("J{li}_{}", li + 1),
                to: format!("M{li}_{}", li + 1),
                length: s.conn.0,
                // No more than fit on it (validation refuses more).
                cap: Some(s.conn.1.min(capacity(s.conn.0, 1.25))),
                speed: None,
            });
        }
        if li > 0 {
            push(
                NodeKind::Merge,
                format!("M{}_{li}", li - 1),
                4.0,
                &mut nodes,
            );
            push(
                NodeKind::Junction,
                format!("J{li}_{}", li - 1),
                4.0,
                &mut nodes,
            );
            connectors.push(Connector {
                from: format!("J{li}_{}", li - 1),
                to: format!("M{li}_{}", li - 1),
                length: s.conn.0,
                // No more than fit on it (validation refuses more).
                cap: Some(s.conn.1.min(capacity(s.conn.0, 1.25))),
                speed: None,
            });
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
                PolicySpec::parse(inc).unwrap().build(&plant, AgentClass::Incoming).unwrap().as_mut(),
                PolicySpec::parse(jun).unwrap().build(&plant, AgentClass::Junction).unwrap().as_mut(),
                &mut Streams::new(seed).policy(),
            );
            prop_assert_eq!(sim.violation(), None);
            let k = sim.kpis();
            prop_assert_eq!(k.throughput, k.putaways + k.shipped);
            prop_assert!(k.ticks <= plant.horizon);
        }
    }
}
