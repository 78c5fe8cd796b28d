//! Sweeps are deterministic, use common random numbers, agree with plain
//! episodes, and skip invalid grid points.

use indicatif::ProgressBar;
use mhs_des::decision::AgentClass;
use mhs_des::model::layout::Layout;
use mhs_des::model::plant::Plant;
use mhs_des::sim::episode::run_episode;
use mhs_des::sim::episode::seeds;
use mhs_des::study::eval::contenders;
use mhs_des::study::sweep::{run_sweep, Grid, Plan, Sweep, SweepError};
use std::sync::Arc;

fn sweep_on(threads: usize, base: &Layout, specs: &[&str], n_seeds: usize) -> Sweep {
    let grid = Grid::parse(specs, base).unwrap();
    let c = contenders(
        &["high".to_string(), "low".to_string()],
        "rule",
        &Plant::tiny(),
        Default::default(),
    )
    .unwrap()
    .0;
    let s = seeds(100, n_seeds);
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .unwrap();
    let plan = Plan {
        contenders: &c,
        seeds: &s,
        baseline: 0,
        reference: None,
        log: &mhs_des::resume::Cells::none(),
    };
    pool.install(|| run_sweep(base, "test", &grid, plan, &ProgressBar::hidden()))
        .unwrap()
}

#[test]
fn a_sweep_is_deterministic_across_runs_and_thread_counts() {
    let base = Layout::tiny();
    let specs = ["pallets=4..8:2", "storage.buffer=2,3"];
    let a = sweep_on(1, &base, &specs, 10);
    let b = sweep_on(3, &base, &specs, 10);
    let c = sweep_on(2, &base, &specs, 10);
    let ja = serde_json::to_string(&a).unwrap();
    assert_eq!(ja, serde_json::to_string(&b).unwrap());
    assert_eq!(ja, serde_json::to_string(&c).unwrap());
    assert_eq!(a.points.len(), 6);
}

#[test]
fn three_loop_sweep_is_deterministic() {
    let base = Layout::three_loop();
    let specs = ["pallets=300,500", "connector.cap=4"];
    let a = sweep_on(1, &base, &specs, 2);
    let b = sweep_on(2, &base, &specs, 2);
    assert_eq!(
        serde_json::to_string(&a).unwrap(),
        serde_json::to_string(&b).unwrap()
    );
}

#[test]
fn every_point_is_the_plain_episode_of_its_layout_on_the_same_seeds() {
    let base = Layout::tiny();
    let specs = ["pallets=4,6", "demand_scale=0.5,1.5"];
    let sw = sweep_on(2, &base, &specs, 5);
    let grid = Grid::parse(&specs, &base).unwrap();
    assert!(sw.seeds.iter().copied().eq(100..105));
    for pt in &sw.points {
        let layout = grid.layout_at(&base, &pt.values);
        let plant = Arc::new(Plant::compile(layout, "check").unwrap());
        for (word, r) in ["high", "low"].iter().zip(&pt.results) {
            let spec = mhs_des::registry::PolicySpec::parse(word, &plant).unwrap();
            let j = mhs_des::registry::PolicySpec::parse("rule", &plant).unwrap();
            let got: Vec<u64> = sw
                .seeds
                .iter()
                .map(|&s| {
                    let mut inc = spec.build(&plant, AgentClass::Incoming).unwrap();
                    let mut jun = j.build(&plant, AgentClass::Junction).unwrap();
                    run_episode(&plant, s, inc.as_mut(), jun.as_mut()).throughput
                })
                .collect();
            assert_eq!(got, r.throughputs, "{word} at {:?}", pt.values);
        }
    }
}

#[test]
fn common_random_numbers_same_layout_same_numbers() {
    // Two grid points that describe the same plant must give identical
    // episodes: only the parameter may differ between points.
    let base = Layout::tiny();
    let sw = sweep_on(2, &base, &["storage.process_s=10,10.0001"], 6);
    // 10.0001 s rounds to the same 100 ticks.
    assert_eq!(
        sw.points[0].results[0].throughputs,
        sw.points[1].results[0].throughputs
    );
    let p = sw.points[1].results[0].vs_reference.unwrap();
    assert_eq!((p.wins, p.losses, p.pct.mean), (0, 0, 0.0));
}

#[test]
fn invalid_points_are_skipped_with_the_layout_problem() {
    let base = Layout::tiny();
    // tiny's loop holds 80 pallets.
    let sw = sweep_on(2, &base, &["pallets=8,81,200"], 3);
    assert_eq!(sw.points.len(), 1);
    assert_eq!(sw.skipped.len(), 2);
    assert_eq!(sw.skipped[0].values, vec![81.0]);
    assert!(
        sw.skipped[0].reason.contains("81 pallets do not fit"),
        "{}",
        sw.skipped[0].reason
    );
}

#[test]
fn a_sweep_with_no_valid_point_fails_with_the_layout_error() {
    let base = Layout::tiny();
    let grid = Grid::parse(&["storage.buffer=0"], &base).unwrap();
    let c = contenders(
        &["high".to_string()],
        "rule",
        &Plant::tiny(),
        Default::default(),
    )
    .unwrap()
    .0;
    let plan = Plan {
        contenders: &c,
        seeds: &[1],
        baseline: 0,
        reference: None,
        log: &mhs_des::resume::Cells::none(),
    };
    let e = run_sweep(&base, "t", &grid, plan, &ProgressBar::hidden()).unwrap_err();
    assert!(matches!(e, SweepError::AllInvalid { .. }));
    let msg = e.to_string();
    assert!(msg.contains("storage.buffer=0"), "{msg}");
    assert!(msg.contains("must be at least 1"), "{msg}");
}

#[test]
fn csv_has_one_row_per_point_and_policy() {
    let base = Layout::tiny();
    let sw = sweep_on(2, &base, &["pallets=4,81"], 3);
    let tmpd = tempfile::tempdir().unwrap();
    let dir = tmpd.path();
    let p = dir.join("s.csv");
    mhs_des::render::sweep::write_sweep_csv(&sw, &p).unwrap();
    let mut r = csv::Reader::from_path(&p).unwrap();
    let head = r.headers().unwrap().clone();
    assert_eq!(&head[1], "pallets");
    let rows: Vec<csv::StringRecord> = r.records().map(|x| x.unwrap()).collect();
    // Two policies at the valid point, one row for the invalid one.
    assert_eq!(rows.len(), 3);
    assert!(rows.iter().all(|x| x.len() == head.len()));
    assert_eq!(&rows[2][3], "invalid");
}

#[test]
fn the_reference_point_is_the_base_layout_or_the_one_asked_for() {
    let base = Layout::three_loop();
    let g = Grid::parse(&["pallets=300..500:100", "connector.cap=4,6"], &base).unwrap();
    // three_loop: 500 pallets, caps 6.
    assert_eq!(g.base_point(&base), Some(5));
    assert_eq!(g.parse_point("connector.cap=4, pallets=400").unwrap(), 2);
    for bad in [
        "pallets=400",
        "pallets=450,connector.cap=4",
        "x=1,pallets=400",
        "pallets",
    ] {
        let e = g.parse_point(bad).unwrap_err();
        assert!(matches!(e, SweepError::BadReference { .. }), "{bad}");
    }
    let scaled = Grid::parse(&["demand_scale=0.8,1.2"], &base).unwrap();
    assert_eq!(scaled.base_point(&base), None);
}
