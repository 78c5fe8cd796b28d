//! The statistics a sweep reports, against values worked out by hand, and a
//! sweep's summaries against its own per-seed throughputs.

use indicatif::ProgressBar;
use mhs_des::model::layout::Layout;
use mhs_des::model::plant::Plant;
use mhs_des::sim::episode::seeds;
use mhs_des::stats::{five_number, mean_ci, paired, quantile, t975};
use mhs_des::study::eval::contenders;
use mhs_des::study::sweep::{run_sweep, Grid, Plan};

fn close(a: f64, b: f64, tol: f64) -> bool {
    (a - b).abs() <= tol
}

#[test]
fn quartiles_of_an_odd_sample_by_hand() {
    // Sorted 1 2 3 4 10, n = 5: Q1 at position (n-1)/4 = 1 -> 2, median at
    // 2 -> 3, Q3 at 3 -> 4.
    let f = five_number(&[10.0, 3.0, 1.0, 4.0, 2.0]);
    assert_eq!(
        (f.min, f.q1, f.median, f.q3, f.max),
        (1.0, 2.0, 3.0, 4.0, 10.0)
    );
}

#[test]
fn quartiles_of_an_even_sample_interpolate() {
    // Sorted 1 2 3 4, n = 4: Q1 at 0.75 -> 1 + 0.75 = 1.75, median at 1.5 ->
    // 2.5, Q3 at 2.25 -> 3.25.
    let f = five_number(&[4.0, 1.0, 3.0, 2.0]);
    assert_eq!((f.q1, f.median, f.q3), (1.75, 2.5, 3.25));
    assert!(close(quantile(&[4.0, 1.0, 3.0, 2.0], 0.1), 1.3, 1e-12));
}

#[test]
fn quartiles_of_thirty_seeds() {
    // 1..=30: Q1 at 7.25 -> 8.25, median at 14.5 -> 15.5, Q3 at 21.75 -> 22.75.
    let x: Vec<f64> = (1..=30).map(f64::from).collect();
    let f = five_number(&x);
    assert_eq!((f.q1, f.median, f.q3), (8.25, 15.5, 22.75));
}

#[test]
fn interval_of_a_small_sample_by_hand() {
    // Mean 4, variance (9+4+1+0+36)/4 = 12.5, t(0.975, 4) = 2.7764:
    // half-width 2.7764 * sqrt(12.5 / 5) = 4.389874.
    let m = mean_ci(&[1.0, 2.0, 3.0, 4.0, 10.0]);
    assert_eq!(m.mean, 4.0);
    assert!(close(m.sd, 12.5f64.sqrt(), 1e-12));
    assert!(close(m.lo, -0.389874, 1e-5), "{m:?}");
    assert!(close(m.hi, 8.389874, 1e-5), "{m:?}");
    assert_eq!(m.n, 5);
}

#[test]
fn interval_of_thirty_seeds_by_hand() {
    // sd of 1..=30 is sqrt(77.5) = 8.803408; t(0.975, 29) = 2.045230:
    // 15.5 -/+ 2.045230 * 8.803408 / sqrt(30) = [12.212753, 18.787247].
    assert!(close(t975(29), 2.045230, 1e-4));
    let x: Vec<f64> = (1..=30).map(f64::from).collect();
    let m = mean_ci(&x);
    assert!(close(m.lo, 12.212753, 2e-4), "{m:?}");
    assert!(close(m.hi, 18.787247, 2e-4), "{m:?}");
}

#[test]
fn degenerate_samples() {
    let one = mean_ci(&[7.0]);
    assert_eq!((one.mean, one.lo, one.hi, one.sd), (7.0, 7.0, 7.0, 0.0));
    assert!(mean_ci(&[]).mean.is_nan());
    assert!(five_number(&[]).median.is_nan());
}

#[test]
fn paired_improvement_by_hand() {
    // Per-seed % differences 0, +10, -10, +5: mean 1.25, sd 8.539126,
    // t(0.975, 3) = 3.1824, half-width 3.1824 * 8.539126 / 2 = 13.587457.
    let p = paired(&[100.0, 110.0, 90.0, 105.0], &[100.0; 4]);
    assert!(close(p.pct.mean, 1.25, 1e-12));
    assert!(close(p.pct.lo, 1.25 - 13.587457, 1e-5), "{p:?}");
    assert!(close(p.pct.hi, 1.25 + 13.587457, 1e-5), "{p:?}");
    assert_eq!((p.wins, p.losses), (2, 1));
    // Medians 102.5 vs 100.
    assert!(close(p.median_pct, 2.5, 1e-12));
}

#[test]
fn a_sweeps_summaries_are_the_statistics_of_its_throughputs() {
    let base = Layout::tiny();
    let grid = Grid::parse(&["pallets=4,8", "demand_scale=1,2"], &base).unwrap();
    let c = contenders(
        &["high".to_string(), "random".to_string()],
        "rule",
        &Plant::tiny(),
        Default::default(),
    )
    .unwrap()
    .0;
    let s = seeds(0, 12);
    let plan = Plan {
        contenders: &c,
        seeds: &s,
        baseline: 0,
        reference: None,
        log: &mhs_des::resume::Cells::none(),
    };
    let sw = run_sweep(&base, "tiny", &grid, plan, &ProgressBar::hidden()).unwrap();
    assert_eq!(sw.points.len(), 4);
    // tiny has 8 pallets and demand scale 1: that point is the reference.
    assert_eq!(sw.reference, 2);
    assert_eq!(sw.reference_label, "pallets=8 demand_scale=1");
    let first = sw.points.iter().find(|p| p.index == sw.reference).unwrap();
    for pt in &sw.points {
        for (ci, r) in pt.results.iter().enumerate() {
            let x: Vec<f64> = r.throughputs.iter().map(|&t| t as f64).collect();
            assert_eq!(x.len(), 12);
            assert_eq!(r.summary.throughput, five_number(&x));
            assert_eq!(r.summary.mean, mean_ci(&x));
            let base_tp: Vec<f64> = pt.results[0]
                .throughputs
                .iter()
                .map(|&t| t as f64)
                .collect();
            match &r.summary.vs_baseline {
                None => assert_eq!(ci, 0),
                Some(p) => assert_eq!(*p, paired(&x, &base_tp)),
            }
            let first_tp: Vec<f64> = first.results[ci]
                .throughputs
                .iter()
                .map(|&t| t as f64)
                .collect();
            match &r.vs_reference {
                None => assert_eq!(pt.index, first.index),
                Some(p) => assert_eq!(*p, paired(&x, &first_tp)),
            }
        }
    }
}
