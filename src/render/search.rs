//! The default recipe's learning curve (`train --recipe search`): CSV for
//! programs, SVG for people — per iteration of the warm and the fine stage,
//! the best candidate, the elite's mean, the search mean and the best so far
//! against tuned High on the same training seeds.

use crate::learn::search::Step;
use crate::render::curve::{curve_frame, CURVE_BOX};
use crate::render::svg::{data_range, extent, Anchor, Svg};

/// Which value of a [`Step`] a line shows.
type Pick = fn(&Step) -> f64;

/// The curve as CSV, one row per iteration.
pub fn search_csv(history: &[Step]) -> String {
    let mut s =
        String::from("stage,iteration,mean_candidate,best,elite_mean,best_so_far,high,mean_sd\n");
    for r in history {
        s.push_str(&format!(
            "{},{},{:.2},{:.2},{:.2},{:.2},{:.2},{:.5}\n",
            r.stage,
            r.iteration,
            r.mean_candidate,
            r.best,
            r.elite_mean,
            r.best_so_far,
            r.high,
            r.mean_sd
        ));
    }
    s
}

/// The curve as SVG: x is the iteration over both stages (a dashed line
/// where the fine stage starts), y the mean training throughput (from a
/// little below tuned High; lower values sit on the axis' floor).
pub fn search_svg(history: &[Step], title: &str) -> String {
    let n = history.len().max(1) as f64;
    let (_, hi) = extent(
        history
            .iter()
            .flat_map(|r| [r.mean_candidate, r.best, r.elite_mean, r.high])
            .filter(|y| y.is_finite()),
    );
    // The first iterations of a search from a poor start lie far below the
    // rest: the axis starts a little under tuned High and the best so far,
    // and lower points sit on its floor.
    let (floor, _) = extent(
        history
            .iter()
            .flat_map(|r| [0.95 * r.high, r.best_so_far])
            .filter(|y| y.is_finite()),
    );
    let yr = data_range(floor, hi.max(floor + 1.0));
    let lo = yr.0;
    let (left, top, w, h) = CURVE_BOX;
    let mut s = Svg::new(left + w + 30.0, top + h + 60.0);
    // Iterations are whole: no tick between two of them.
    let f = curve_frame(
        &mut s,
        (n, true),
        yr,
        &format!("{title}: search (mean throughput on the training seeds)"),
        "iteration (warm, then fine)",
    );
    if let Some(k) = history.iter().position(|r| r.stage == "fine") {
        let x = f.x.at(k as f64);
        s.line(
            x,
            top,
            x,
            top + h,
            "stroke=\"#888\" stroke-dasharray=\"4 3\"",
        );
    }
    let series = |pick: &dyn Fn(&Step) -> f64| -> Vec<(f64, f64)> {
        history
            .iter()
            .enumerate()
            .map(|(i, r)| (i as f64, pick(r).max(lo)))
            .filter(|p| p.1.is_finite())
            .map(|(x, y)| (f.x.at(x), f.y.at(y)))
            .collect()
    };
    let lines: [(&str, &str, Pick); 4] = [
        ("search mean", "#aaaaaa", |r| r.mean_candidate),
        ("elite mean", "#1f5fbf", |r| r.elite_mean),
        ("best so far", "#e08000", |r| r.best_so_far),
        ("tuned High", "#000000", |r| r.high),
    ];
    for (k, (label, col, pick)) in lines.iter().enumerate() {
        s.polyline(
            &series(pick),
            &format!("stroke=\"{col}\" stroke-width=\"1.5\""),
        );
        s.text_attrs(
            left + 10.0 + 150.0 * k as f64,
            top + 16.0,
            12.0,
            Anchor::Start,
            label,
            &format!("fill=\"{col}\""),
        );
    }
    s.finish()
}
