//! The `--set PATH=VALUES` grammar and what each path does to a layout.

use mhs_des::model::layout::{Layout, Node, NodeKind};
use mhs_des::model::params::Param;
use mhs_des::study::sweep::{parse_values, Axis, Grid, SweepError};

fn base() -> Layout {
    Layout::three_loop()
}

#[test]
fn ranges_are_inclusive_with_a_step() {
    assert_eq!(
        parse_values("300..700:50").unwrap(),
        vec![300.0, 350.0, 400.0, 450.0, 500.0, 550.0, 600.0, 650.0, 700.0]
    );
    // The end is included only when the step lands on it.
    assert_eq!(parse_values("1..10:4").unwrap(), vec![1.0, 5.0, 9.0]);
    assert_eq!(parse_values("7..7").unwrap(), vec![7.0]);
}

#[test]
fn ranges_without_a_step_count_by_one() {
    assert_eq!(
        parse_values("4..10").unwrap(),
        vec![4.0, 5.0, 6.0, 7.0, 8.0, 9.0, 10.0]
    );
}

#[test]
fn fractional_ranges_hit_round_values() {
    // 0.8 + 2 * 0.1 is 1.0000000000000002 in binary; the parser rounds it.
    let v = parse_values("0.8..1.2:0.1").unwrap();
    assert_eq!(v, vec![0.8, 0.9, 1.0, 1.1, 1.2]);
    assert_eq!(
        parse_values("0..0.3:0.1").unwrap(),
        vec![0.0, 0.1, 0.2, 0.3]
    );
}

#[test]
fn lists_and_mixed_items_keep_their_order() {
    assert_eq!(parse_values("0.8,1.0,1.2").unwrap(), vec![0.8, 1.0, 1.2]);
    assert_eq!(
        parse_values(" 2, 4..6 ,10").unwrap(),
        vec![2.0, 4.0, 5.0, 6.0, 10.0]
    );
    assert_eq!(parse_values("9,3").unwrap(), vec![9.0, 3.0]);
}

#[test]
fn bad_value_lists_say_what_is_wrong() {
    let err = |s: &str| parse_values(s).unwrap_err();
    assert!(err("").contains("no values"));
    assert!(err("1,,2").contains("empty item"));
    assert!(err("abc").contains("not a number"));
    assert!(err("1..x").contains("\"x\""));
    assert!(err("5..1").contains("after end"));
    assert!(err("1..5:0").contains("step must be > 0"));
    assert!(err("1..5:-1").contains("step must be > 0"));
    assert!(err("1,2,1").contains("appears twice"));
    assert!(err("0..1e9").contains("at most"));
    assert!(err("inf").contains("not a number"));
}

#[test]
fn a_missing_equals_sign_is_an_error() {
    let e = Axis::parse("pallets", &base()).unwrap_err();
    assert!(matches!(e, SweepError::NoEquals { .. }));
    assert!(e.to_string().contains("PATH=VALUES"), "{e}");
}

#[test]
fn unknown_paths_list_the_valid_ones() {
    let e = Axis::parse("palets=300", &base()).unwrap_err();
    let msg = e.to_string();
    assert!(matches!(e, SweepError::UnknownPath { .. }));
    for p in [
        "pallets",
        "demand_scale",
        "arrival_scale",
        "storage.buffer",
        "storage.process_s",
        "storage.initial_stock",
        "incoming.buffer",
        "outgoing.buffer",
        "connector.cap",
        "connector.speed",
        "conveyor.speed",
        "horizon_s",
    ] {
        assert!(msg.contains(p), "{p} missing from: {msg}");
    }
}

#[test]
fn unknown_connector_and_node_names_are_named() {
    let msg = Axis::parse("connector[J99].cap=4", &base())
        .unwrap_err()
        .to_string();
    assert!(msg.contains("no connector \"J99\""), "{msg}");
    assert!(msg.contains("J12, J21, J23, J32"), "{msg}");
    let msg = Axis::parse("node[S99].buffer=4", &base())
        .unwrap_err()
        .to_string();
    assert!(msg.contains("no node \"S99\""), "{msg}");
    let msg = Axis::parse("connector[J12].colour=4", &base())
        .unwrap_err()
        .to_string();
    assert!(msg.contains("cap, speed and length"), "{msg}");
}

#[test]
fn whole_number_parameters_reject_fractions_and_negatives() {
    for spec in [
        "pallets=300.5",
        "connector.cap=4..5:0.5",
        "storage.buffer=-1",
    ] {
        let e = Axis::parse(spec, &base()).unwrap_err();
        assert!(matches!(e, SweepError::BadValues { .. }), "{spec}");
        assert!(e.to_string().contains("whole numbers"), "{spec}: {e}");
    }
    let e = Axis::parse("demand_scale=-0.5", &base()).unwrap_err();
    assert!(e.to_string().contains("cannot be negative"), "{e}");
    // Fractions are fine where the parameter is real.
    assert_eq!(
        Axis::parse("storage.process_s=7.5,10", &base())
            .unwrap()
            .values,
        vec![7.5, 10.0]
    );
}

#[test]
fn a_path_given_twice_is_an_error() {
    let e = Grid::parse(&["pallets=300", "pallets=400"], &base()).unwrap_err();
    assert!(matches!(e, SweepError::Duplicate(_)));
    assert!(matches!(
        Grid::parse::<&str>(&[], &base()).unwrap_err(),
        SweepError::Empty
    ));
}

#[test]
fn huge_grids_are_refused() {
    let e = Grid::parse(&["pallets=1..1000", "storage.buffer=1..1000"], &base()).unwrap_err();
    assert!(
        matches!(e, SweepError::TooLarge { points: 1_000_000 }),
        "{e}"
    );
}

#[test]
fn the_grid_is_the_full_product_first_axis_slowest() {
    let g = Grid::parse(&["pallets=300,400", "connector.cap=4..6"], &base()).unwrap();
    assert_eq!(g.len(), 6);
    let pts: Vec<Vec<f64>> = (0..g.len()).map(|i| g.point(i)).collect();
    assert_eq!(
        pts,
        vec![
            vec![300.0, 4.0],
            vec![300.0, 5.0],
            vec![300.0, 6.0],
            vec![400.0, 4.0],
            vec![400.0, 5.0],
            vec![400.0, 6.0],
        ]
    );
    assert_eq!(g.label(&pts[4]), "pallets=400 connector.cap=5");
    assert_eq!(g.axis_index("connector.cap").unwrap(), 1);
    assert!(matches!(
        g.axis_index("demand_scale").unwrap_err(),
        SweepError::BadX { .. }
    ));
}

#[test]
fn paths_write_the_right_fields() {
    let b = base();
    let g = Grid::parse(
        &[
            "pallets=321",
            "horizon_s=1800",
            "storage.buffer=5",
            "storage.process_s=12",
            "storage.initial_stock=30",
            "incoming.buffer=3",
            "outgoing.buffer=7",
            "connector.cap=9",
            "connector.speed=2.5",
            "conveyor.speed=1.5",
        ],
        &b,
    )
    .unwrap();
    let l = g.layout_at(&b, &g.point(0));
    assert_eq!(l.pallets, 321);
    assert_eq!(l.horizon_s, 1800.0);
    assert_eq!(l.storage.buffer, 5);
    assert_eq!(l.storage.process_s, 12.0);
    assert_eq!(l.storage.initial_stock, 30);
    assert_eq!(l.incoming.buffer, 3);
    assert_eq!(l.outgoing.buffer, 7);
    assert!(l.connectors.iter().all(|c| c.cap == Some(9)));
    assert!(l.connectors.iter().all(|c| c.speed == Some(2.5)));
    assert_eq!(l.conveyor.speed, 1.5);
    // The base is untouched.
    assert_eq!(b.pallets, 500);
}

#[test]
fn scales_multiply_and_are_applied_last() {
    let b = base();
    // Given first, the scale still multiplies the rate set after it.
    let g = Grid::parse(
        &[
            "demand_scale=1.5",
            "orders.per_hour=1000",
            "arrival_scale=0.5",
        ],
        &b,
    )
    .unwrap();
    let l = g.layout_at(&b, &g.point(0));
    assert_eq!(l.orders.per_hour, 1500.0);
    assert_eq!(
        l.incoming.arrivals_per_hour,
        b.incoming.arrivals_per_hour * 0.5
    );
}

#[test]
fn plant_wide_paths_also_rewrite_node_overrides() {
    let mut b = base();
    let s3 = b.loops[0]
        .nodes
        .iter_mut()
        .find(|n| n.name == "S3")
        .unwrap();
    s3.buffer = Some(2);
    let i1 = b.loops[0]
        .nodes
        .iter_mut()
        .find(|n| n.name == "I1")
        .unwrap();
    i1.arrivals_per_hour = Some(100.0);
    let g = Grid::parse(&["storage.buffer=6", "arrival_scale=2"], &b).unwrap();
    let l = g.layout_at(&b, &g.point(0));
    let node = |name: &str| {
        l.loops
            .iter()
            .flat_map(|lp| lp.nodes.iter())
            .find(|n| n.name == name)
            .unwrap()
            .clone()
    };
    assert_eq!(node("S3").buffer, Some(6));
    assert_eq!(node("S4").buffer, None);
    assert_eq!(node("I1").arrivals_per_hour, Some(200.0));
}

#[test]
fn single_connectors_and_nodes_can_be_swept() {
    let b = base();
    let g = Grid::parse(
        &[
            "connector[J23].cap=2",
            "connector[0].length=20",
            "node[S3].buffer=3",
        ],
        &b,
    )
    .unwrap();
    let l = g.layout_at(&b, &g.point(0));
    let caps: Vec<Option<u32>> = l.connectors.iter().map(|c| c.cap).collect();
    // J23 is the third connector; the others keep theirs.
    assert_eq!(caps, vec![Some(6), Some(6), Some(2), Some(6)]);
    assert_eq!(l.connectors[0].length, 20.0);
    assert_eq!(l.connectors[1].length, b.connectors[1].length);
    let s3 = l.loops[0].nodes.iter().find(|n| n.name == "S3").unwrap();
    assert_eq!(s3.buffer, Some(3));
    assert_eq!(s3.kind, NodeKind::Storage);
    assert!(matches!(g.axes[2].param, Param::Node(0, _, _)));
}

#[test]
fn a_loop_length_scales_its_node_positions() {
    let b = Layout::tiny();
    let p = Param::parse("loop[L1].length", &b).unwrap();
    assert_eq!(p.get(&b), Some(100.0));
    let mut l = b.clone();
    p.apply(&mut l, 150.0);
    assert_eq!(l.loops[0].length, 150.0);
    let at: Vec<f64> = l.loops[0].nodes.iter().map(|n| n.at).collect();
    assert_eq!(at, vec![0.0, 37.5, 75.0, 112.5]);
    // By index too, and the result is a valid layout.
    assert_eq!(Param::parse("loop[0].length", &b).unwrap(), p);
    assert!(l.validate(None).is_empty());
}

#[test]
fn one_node_moves_and_a_loop_gets_its_own_speed() {
    let b = Layout::tiny();
    let at = Param::parse("node[S2].at", &b).unwrap();
    let mut l = b.clone();
    at.apply(&mut l, 60.0);
    assert_eq!(l.loops[0].nodes[2].at, 60.0);
    let sp = Param::parse("loop[L1].speed", &b).unwrap();
    assert_eq!(sp.get(&b), Some(1.25));
    sp.apply(&mut l, 2.0);
    assert_eq!(l.loops[0].speed, Some(2.0));
}

#[test]
fn unknown_loops_and_fields_say_what_exists() {
    let b = Layout::tiny();
    let e = Param::parse("loop[L9].length", &b).unwrap_err();
    assert!(e.to_string().contains("loops: L1"), "{e}");
    let e = Param::parse("loop[L1].width", &b).unwrap_err();
    assert!(e.to_string().contains("length and speed"), "{e}");
    assert!(Param::parse("pallets", &b)
        .unwrap()
        .check_value(2.5)
        .is_err());
    assert!(Param::parse("node[S1].at", &b)
        .unwrap()
        .check_value(-1.0)
        .is_err());
}

/// What one kind-default path names: the kind, the node field (its
/// `node[N].` name and value) and the layout's default.
type KindDefault = (
    &'static str,
    NodeKind,
    &'static str,
    fn(&Node) -> Option<f64>,
    fn(&Layout) -> f64,
);

#[test]
fn kind_defaults_read_and_write_their_field_and_only_their_kinds_overrides() {
    let cases: [KindDefault; 9] = [
        (
            "incoming.buffer",
            NodeKind::Incoming,
            "buffer",
            |n| n.buffer.map(f64::from),
            |l| f64::from(l.incoming.buffer),
        ),
        (
            "incoming.process_s",
            NodeKind::Incoming,
            "process_s",
            |n| n.process_s,
            |l| l.incoming.process_s,
        ),
        (
            "incoming.arrivals_per_hour",
            NodeKind::Incoming,
            "arrivals_per_hour",
            |n| n.arrivals_per_hour,
            |l| l.incoming.arrivals_per_hour,
        ),
        (
            "storage.buffer",
            NodeKind::Storage,
            "buffer",
            |n| n.buffer.map(f64::from),
            |l| f64::from(l.storage.buffer),
        ),
        (
            "storage.process_s",
            NodeKind::Storage,
            "process_s",
            |n| n.process_s,
            |l| l.storage.process_s,
        ),
        (
            "storage.initial_stock",
            NodeKind::Storage,
            "stock",
            |n| n.stock.map(f64::from),
            |l| f64::from(l.storage.initial_stock),
        ),
        (
            "outgoing.buffer",
            NodeKind::Outgoing,
            "buffer",
            |n| n.buffer.map(f64::from),
            |l| f64::from(l.outgoing.buffer),
        ),
        (
            "outgoing.process_s",
            NodeKind::Outgoing,
            "process_s",
            |n| n.process_s,
            |l| l.outgoing.process_s,
        ),
        (
            "junction.process_s",
            NodeKind::Junction,
            "process_s",
            |n| n.process_s,
            |l| l.junction.process_s,
        ),
    ];
    let b = base();
    // Every node overrides every field with 1.
    let mut ones = b.clone();
    for n in ones.loops.iter_mut().flat_map(|lp| lp.nodes.iter_mut()) {
        (n.buffer, n.stock) = (Some(1), Some(1));
        (n.process_s, n.arrivals_per_hour) = (Some(1.0), Some(1.0));
    }
    for (path, kind, field, value, default) in cases {
        let p = Param::parse(path, &b).unwrap();
        assert_eq!(p.get(&b), Some(default(&b)), "{path}");
        // A node of the kind without an override reads the default.
        let n = b
            .loops
            .iter()
            .flat_map(|lp| &lp.nodes)
            .find(|n| n.kind == kind)
            .unwrap();
        let np = Param::parse(&format!("node[{}].{field}", n.name), &b).unwrap();
        assert_eq!(value(n), None, "{path}");
        assert_eq!(np.get(&b), Some(default(&b)), "{path}");
        let mut l = ones.clone();
        p.apply(&mut l, 7.0);
        assert_eq!(default(&l), 7.0, "{path}");
        assert_eq!(p.get(&l), Some(7.0), "{path}");
        for n in l.loops.iter().flat_map(|lp| &lp.nodes) {
            let want = if n.kind == kind { 7.0 } else { 1.0 };
            assert_eq!(value(n), Some(want), "{path} on {}", n.name);
        }
    }
}
