//! A training run's learning curve: CSV for programs, SVG for people
//! (training throughput per update, evaluations, best so far).

use crate::marl::train::CurveRow;
use crate::render::svg::{data_range, nice_ticks, num, Anchor, Frame, Svg};
use std::path::Path;

/// Writes the learning curve as CSV.
pub fn write_curve_csv(curve: &[CurveRow], path: &Path) -> std::io::Result<()> {
    let mut s = String::from("episode,train_throughput,eval_throughput,best_eval,policy_loss,value_loss,entropy,actor_share,transitions,seconds\n");
    for r in curve {
        let f = |x: f64| {
            if x.is_finite() {
                format!("{x:.2}")
            } else {
                String::new()
            }
        };
        s.push_str(&format!(
            "{},{},{},{},{:.5},{:.5},{:.4},{:.3},{},{:.2}\n",
            r.episode,
            f(r.train_throughput),
            r.eval_throughput.map(f).unwrap_or_default(),
            f(r.best_eval),
            r.stats.policy_loss,
            r.stats.value_loss,
            r.stats.entropy,
            r.stats.actor_share,
            r.stats.transitions,
            r.seconds
        ));
    }
    std::fs::write(path, s)
}

/// The learning curve: training throughput per update (grey), evaluation
/// throughput (blue dots), best evaluation so far (orange).
pub fn curve_svg(curve: &[CurveRow], title: &str) -> String {
    let xmax = curve.iter().map(|r| r.episode).max().unwrap_or(1).max(1) as f64;
    let ys: Vec<f64> = curve
        .iter()
        .flat_map(|r| {
            [
                r.train_throughput,
                r.eval_throughput.unwrap_or(f64::NAN),
                r.best_eval,
            ]
        })
        .filter(|y| y.is_finite())
        .collect();
    let (lo, hi) = ys
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &y| {
            (a.min(y), b.max(y))
        });
    let yr = data_range(lo, hi.max(lo + 1.0));
    let (left, top, w, h) = (70.0, 56.0, 620.0, 300.0);
    let mut s = Svg::new(left + w + 30.0, top + h + 56.0);
    let f = Frame::new(left, top, w, h, (0.0, xmax), yr);
    let xt: Vec<(f64, String)> = nice_ticks(0.0, xmax, 6)
        .into_iter()
        .map(|t| (t, num(t, 0)))
        .collect();
    f.draw_axes(&mut s, &xt, 0);
    s.title(
        15.0,
        &format!("{title}: learning curve (throughput per hour)"),
    );
    s.text(
        left + w / 2.0,
        top + h + 40.0,
        12.0,
        Anchor::Middle,
        "training episodes",
    );
    let series = |pick: &dyn Fn(&CurveRow) -> f64| -> Vec<(f64, f64)> {
        curve
            .iter()
            .map(|r| (r.episode as f64, pick(r)))
            .filter(|p| p.1.is_finite())
            .map(|(x, y)| (f.x.at(x), f.y.at(y)))
            .collect()
    };
    s.polyline(
        &series(&|r| r.train_throughput),
        "fill=\"none\" stroke=\"#aaaaaa\" stroke-width=\"1.5\"",
    );
    s.polyline(
        &series(&|r| r.best_eval),
        "fill=\"none\" stroke=\"#e08000\" stroke-width=\"1.5\"",
    );
    for (x, y) in series(&|r| r.eval_throughput.unwrap_or(f64::NAN)) {
        s.circle(x, y, 3.0, "fill=\"#1f5fbf\"");
    }
    for (k, (label, col)) in [
        ("training episodes", "#aaaaaa"),
        ("evaluation (NA, argmax)", "#1f5fbf"),
        ("best evaluation", "#e08000"),
    ]
    .iter()
    .enumerate()
    {
        s.text_attrs(
            left + 10.0 + 170.0 * k as f64,
            top + 16.0,
            12.0,
            Anchor::Start,
            label,
            &format!("fill=\"{col}\""),
        );
    }
    s.finish()
}
