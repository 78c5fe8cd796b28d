//! Calibration: a fit recovers known values, and bad targets and ranges are
//! refused with messages that say what is wrong.

use indicatif::ProgressBar;
use mhs_des::learn::cem::CemConfig;
use mhs_des::model::layout::Layout;
use mhs_des::study::calibrate::{
    calibrate, layout_at, score_layout, CalibrateError, Free, Kpi, Observed, PolicyTarget,
    SearchConfig, SeedRange, Stat, Target,
};
use std::path::{Path, PathBuf};

/// Statistics of `tiny` itself under Random and Low, as a target.
fn tiny_target() -> Target {
    let mut t = Target {
        seeds: SeedRange { base: 0, count: 12 },
        hours: Some(1.0),
        junction: "rule".into(),
        tune: None,
        policies: ["random", "low"]
            .iter()
            .map(|p| PolicyTarget {
                policy: p.to_string(),
                stats: [
                    (Stat::Median, Kpi::Putaways),
                    (Stat::Median, Kpi::Shipped),
                    (Stat::Mean, Kpi::Throughput),
                ]
                .iter()
                .map(|&(stat, kpi)| Observed {
                    stat,
                    kpi,
                    value: 1.0,
                    weight: 1.0,
                })
                .collect(),
            })
            .collect(),
    };
    // Fill in the true values: the same seeds, so the truth scores 0.
    let (_, stats, _) = score_layout(Layout::tiny(), &t).unwrap();
    for p in &mut t.policies {
        for o in &mut p.stats {
            o.value = stats
                .iter()
                .find(|f| f.policy == p.policy && f.stat == o.stat && f.kpi == o.kpi)
                .unwrap()
                .value;
        }
    }
    t
}

#[test]
fn a_fit_recovers_the_goods_and_order_rates_of_tiny() {
    let base = Layout::tiny();
    let target = tiny_target();
    assert_eq!(score_layout(base.clone(), &target).unwrap().0, 0.0);
    // Start both rates far from the truth (120 goods/h, 90 orders/h).
    let mut start = base.clone();
    start.incoming.arrivals_per_hour = 200.0;
    start.orders.per_hour = 40.0;
    let free = vec![
        Free::parse("incoming.arrivals_per_hour=60..240", &start).unwrap(),
        Free::parse("orders.per_hour=30..180", &start).unwrap(),
    ];
    let cfg = SearchConfig {
        iterations: 20,
        cem: CemConfig {
            population: 16,
            elite: 4,
            seed: 3,
            min_sd: 0.01,
        },
    };
    let dir = tempfile::tempdir().unwrap();
    let log = dir.path().join("tiny.log.jsonl");
    let fit = calibrate(
        &start,
        &free,
        &target,
        cfg,
        Some(&log),
        &ProgressBar::hidden(),
    )
    .unwrap();
    let x = &fit.best.x;
    // Within 15 % of the truth on each rate.
    assert!((x[0] - 120.0).abs() < 18.0, "goods rate {x:?}");
    assert!((x[1] - 90.0).abs() < 13.5, "order rate {x:?}");
    assert!(fit.best.loss < 20.0, "loss {} at {x:?}", fit.best.loss);
    let fitted = layout_at(&start, &free, x);
    assert!(fitted.validate(None).is_empty());

    // Resuming the finished search from its log changes nothing; asking for
    // more iterations continues it.
    let again = calibrate(
        &start,
        &free,
        &target,
        cfg,
        Some(&log),
        &ProgressBar::hidden(),
    )
    .unwrap();
    for (i, (a, b)) in again.iterations.iter().zip(&fit.iterations).enumerate() {
        assert_eq!(a.state, b.state, "iteration {i} state");
        for (j, (x, y)) in a.candidates.iter().zip(&b.candidates).enumerate() {
            assert_eq!(x, y, "iteration {i} candidate {j}");
        }
    }
    assert_eq!(again, fit);
    let more = SearchConfig {
        iterations: 21,
        ..cfg
    };
    let longer = calibrate(
        &start,
        &free,
        &target,
        more,
        Some(&log),
        &ProgressBar::hidden(),
    )
    .unwrap();
    assert_eq!(longer.iterations.len(), 21);
    assert_eq!(longer.iterations[..20], fit.iterations[..]);
    // A log of another search is refused, not silently mixed in.
    let other = vec![free[0].clone()];
    let e = calibrate(
        &start,
        &other,
        &target,
        cfg,
        Some(&log),
        &ProgressBar::hidden(),
    )
    .unwrap_err();
    assert!(e.to_string().contains("another search"), "{e}");
}

#[test]
fn rejected_candidates_are_counted_not_fatal() {
    // Pallets beyond what tiny's loop holds make invalid layouts.
    let base = Layout::tiny();
    let free = vec![Free::parse("pallets=2..400", &base).unwrap()];
    let mut target = tiny_target();
    target.seeds.count = 2;
    let cfg = SearchConfig {
        iterations: 2,
        cem: CemConfig {
            population: 8,
            elite: 2,
            seed: 1,
            min_sd: 0.01,
        },
    };
    let fit = calibrate(&base, &free, &target, cfg, None, &ProgressBar::hidden()).unwrap();
    let n: usize = fit.rejected.iter().map(|r| r.1).sum();
    assert!(n > 0, "{:?}", fit.rejected);
    assert!(fit.best.loss.is_finite());
}

fn target_file(dir: &Path, name: &str, text: &str) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    p
}

#[test]
fn bad_targets_say_what_is_wrong() {
    let dir = tempfile::tempdir().unwrap();
    let cases = [
        ("empty.ron", "Target(seeds: (base: 0, count: 4), policies: [])", "no policies"),
        (
            "unknown.ron",
            "Target(seeds: (base: 0, count: 4), policies: [(policy: \"best\", stats: [(stat: Median, value: 10.0)])])",
            "unknown policy",
        ),
        (
            "negative.ron",
            "Target(seeds: (base: 0, count: 4), policies: [(policy: \"high\", stats: [(stat: Median, value: -5.0)])])",
            "out of range",
        ),
        (
            "nostats.ron",
            "Target(seeds: (base: 0, count: 4), policies: [(policy: \"high\", stats: [])])",
            "no statistics",
        ),
        (
            "tune.ron",
            "Target(seeds: (base: 0, count: 4), tune: Some((heuristics: [\"low\"], seeds: (base: 9, count: 2))), policies: [(policy: \"low\", stats: [(stat: Median, value: 5.0)])])",
            "no constants to tune",
        ),
        (
            "typo.ron",
            "Target(seeds: (base: 0, count: 4), policies: [(policy: \"high\", stats: [(stat: Medain, value: 5.0)])])",
            "Medain",
        ),
        ("zero.ron", "Target(seeds: (base: 0, count: 0), policies: [(policy: \"high\", stats: [(stat: Median, value: 5.0)])])", "at least 1"),
    ];
    for (name, text, want) in cases {
        let e = Target::load(&target_file(dir.path(), name, text)).unwrap_err();
        assert!(e.to_string().contains(want), "{name}: {e}");
    }
}

#[test]
fn bad_free_ranges_say_what_is_wrong() {
    let b = Layout::tiny();
    for (spec, want) in [
        ("pallets", "expected PATH=lo..hi"),
        ("palets=1..5", "unknown parameter"),
        ("pallets=9..3", "downwards"),
        ("pallets=a..3", "not a number"),
        ("conveyor.speed=-1..2", "cannot be negative"),
        ("demand_scale=0.5..2", "scales"),
        ("pallets=1", "not a range"),
    ] {
        let e = Free::parse(spec, &b).unwrap_err();
        assert!(matches!(e, CalibrateError::BadFree { .. }), "{spec}");
        assert!(e.to_string().contains(want), "{spec}: {e}");
    }
}
