//! The MAPPO recipe's learning curve (`train --recipe mappo`): CSV for
//! programs, SVG for people — per update the training episodes' throughput
//! (sampled), the greedy and sampled evaluations on the selection seeds
//! against the warm start, and CleanRL's diagnostics in small panels, each
//! per class (incoming dark, junction orange).

use crate::learn::mappo::train::{CurveRow, Timing};
use crate::render::curve::{curve_frame, draw_panels, legend, Panel, PanelsAt, CURVE_BOX};
use crate::render::svg::{data_range, extent, Svg};

/// The curve as CSV, one row per update; `timings` beside it (`None` for
/// updates run before a resume); empty cells where an update was not
/// evaluated or not timed.
pub fn curve_csv(curve: &[CurveRow], timings: &[Option<Timing>]) -> String {
    let mut s = String::from(
        "update,episodes,train_throughput,eval_greedy,eval_sampled,eval_junctions_sampled,approx_kl_incoming,approx_kl_junction,clip_frac_incoming,clip_frac_junction,entropy_incoming,entropy_junction,explained_variance_incoming,explained_variance_junction,value_loss,policy_loss,epochs,grad_norm,lr,decisions_incoming,decisions_junction,decisions_per_s\n",
    );
    for (r, t) in curve
        .iter()
        .zip(timings.iter().chain(std::iter::repeat(&None)))
    {
        let st = &r.stats;
        let dps = t
            .map(|t| format!("{:.0}", t.decisions_per_s))
            .unwrap_or_default();
        let (g, sm) = match r.eval {
            Some([g, sm]) => (format!("{g:.2}"), format!("{sm:.2}")),
            None => (String::new(), String::new()),
        };
        let j = r
            .eval_junctions
            .map(|m| format!("{m:.2}"))
            .unwrap_or_default();
        s.push_str(&format!(
            "{},{},{:.2},{g},{sm},{j},{:.6},{:.6},{:.4},{:.4},{:.4},{:.4},{:.4},{:.4},{:.5},{:.5},{},{:.4},{:.6},{},{},{dps}\n",
            r.update,
            r.episodes,
            r.train_throughput,
            st.approx_kl[0],
            st.approx_kl[1],
            st.clip_frac[0],
            st.clip_frac[1],
            st.entropy[0],
            st.entropy[1],
            st.explained_variance[0],
            st.explained_variance[1],
            st.value_loss,
            st.policy_loss,
            st.epochs,
            st.grad_norm,
            st.lr,
            st.decisions[0],
            st.decisions[1],
        ));
    }
    s
}

type Pick = fn(&CurveRow) -> f64;

/// A labelled, coloured series of points.
type Series = (&'static str, &'static str, Vec<(f64, f64)>);

/// The selection evaluations: greedy, sampled, junctions sampled (empty
/// where never evaluated so).
fn evaluations(curve: &[CurveRow]) -> [Series; 3] {
    let at = |f: fn(&CurveRow) -> Option<f64>| -> Vec<(f64, f64)> {
        curve
            .iter()
            .filter_map(|r| f(r).map(|y| (r.update as f64, y)))
            .collect()
    };
    [
        (
            "selection seeds, greedy",
            "#1f5fbf",
            at(|r| r.eval.map(|e| e[0])),
        ),
        (
            "selection seeds, sampled",
            "#2a9d3a",
            at(|r| r.eval.map(|e| e[1])),
        ),
        (
            "selection seeds, junctions sampled",
            "#d9822b",
            at(|r| r.eval_junctions),
        ),
    ]
}

/// The curve as SVG: throughput per update (training grey, greedy
/// evaluation blue, sampled green, junctions sampled orange) over six
/// diagnostic panels.
pub fn curve_svg(curve: &[CurveRow], timings: &[Option<Timing>], title: &str) -> String {
    let xmax = curve.len().max(1) as f64;
    let evals = evaluations(curve);
    let train: Vec<(f64, f64)> = curve
        .iter()
        .map(|r| (r.update as f64, r.train_throughput))
        .collect();
    let (lo, hi) = extent(
        train
            .iter()
            .chain(evals.iter().flat_map(|e| &e.2))
            .map(|p| p.1)
            .filter(|y| y.is_finite()),
    );
    let yr = data_range(lo, hi.max(lo + 1.0));
    let (left, top, w, h) = CURVE_BOX;
    let (ph, pgap) = (90.0, 44.0);
    let panels_top = top + h + 70.0;
    let mut s = Svg::new(left + w + 30.0, panels_top + 2.0 * (ph + pgap) + 10.0);
    let f = curve_frame(
        &mut s,
        (xmax, true),
        yr,
        &format!("{title}: MAPPO learning curve (throughput per episode)"),
        "updates",
    );
    let page = |pts: &[(f64, f64)]| -> Vec<(f64, f64)> {
        pts.iter().map(|&(x, y)| (f.x.at(x), f.y.at(y))).collect()
    };
    s.polyline(&page(&train), "stroke=\"#aaaaaa\" stroke-width=\"1.5\"");
    for (_, col, pts) in &evals {
        s.polyline(
            &page(pts),
            &format!("stroke=\"{col}\" stroke-width=\"1.5\""),
        );
        for (x, y) in page(pts) {
            s.circle(x, y, 3.0, &format!("fill=\"{col}\""));
        }
    }
    // Greedy and sampled are always keyed; junctions sampled where tried.
    let mut keys = vec![("training episodes (sampled)", "#aaaaaa")];
    keys.extend(
        evals
            .iter()
            .enumerate()
            .filter(|(k, e)| *k < 2 || !e.2.is_empty())
            .map(|(_, e)| (e.0, e.1)),
    );
    legend(&mut s, &keys, 200.0);
    let per_class: [(&str, Pick, Pick); 4] = [
        (
            "approx KL",
            |r| r.stats.approx_kl[0] as f64,
            |r| r.stats.approx_kl[1] as f64,
        ),
        (
            "clip fraction",
            |r| r.stats.clip_frac[0] as f64,
            |r| r.stats.clip_frac[1] as f64,
        ),
        (
            "explained variance",
            |r| r.stats.explained_variance[0] as f64,
            |r| r.stats.explained_variance[1] as f64,
        ),
        (
            "entropy (nats)",
            |r| r.stats.entropy[0] as f64,
            |r| r.stats.entropy[1] as f64,
        ),
    ];
    let line =
        |p: Pick| -> Vec<(f64, f64)> { curve.iter().map(|r| (r.update as f64, p(r))).collect() };
    let mut panels: Vec<Panel> = per_class
        .iter()
        .map(|(l, a, b)| (*l, vec![line(*a), line(*b)]))
        .collect();
    panels.push(("value loss", vec![line(|r| r.stats.value_loss as f64)]));
    let dps: Vec<(f64, f64)> = curve
        .iter()
        .zip(timings)
        .map(|(r, t)| (r.update as f64, t.map_or(f64::NAN, |t| t.decisions_per_s)))
        .collect();
    panels.push(("decisions / s", vec![dps]));
    let at = PanelsAt {
        left,
        top: panels_top,
        w,
        ph,
        pgap,
    };
    draw_panels(&mut s, &panels, xmax, at);
    s.finish()
}
