//! A training run's learning curve: CSV for programs, SVG for people
//! (training throughput per update, evaluations, best so far, and one small
//! panel per learner diagnostic: approx KL, clip fraction, explained
//! variance, entropy, gradient norm, decisions per second).

use crate::learn::paper::CurveRow;
use crate::render::svg::{data_range, extent, nice_ticks, num, Anchor, Frame, Svg};
use std::path::Path;

/// Writes the learning curve as CSV, one row per update (row 0: the
/// initial evaluation); empty cells where a value does not exist.
pub fn write_curve_csv(curve: &[CurveRow], path: &Path) -> std::io::Result<()> {
    let mut s = String::from("episode,train_throughput,eval_throughput,best_eval,policy_loss,value_loss,entropy,approx_kl,clip_frac,explained_variance,grad_norm,actor_share,transitions,decisions_per_s,seconds\n");
    for r in curve {
        let f = |x: f64, d: usize| {
            if x.is_finite() {
                format!("{x:.d$}")
            } else {
                String::new()
            }
        };
        let st = &r.stats;
        s.push_str(&format!(
            "{},{},{},{},{:.5},{:.5},{:.4},{:.6},{:.4},{:.4},{:.4},{:.3},{},{},{:.2}\n",
            r.episode,
            f(r.train_throughput, 2),
            r.eval_throughput.map(|x| f(x, 2)).unwrap_or_default(),
            f(r.best_eval, 2),
            st.policy_loss,
            st.value_loss,
            st.entropy,
            st.approx_kl,
            st.clip_frac,
            st.explained_variance,
            st.grad_norm,
            st.actor_share,
            st.transitions,
            f(r.decisions_per_s, 0),
            r.seconds
        ));
    }
    crate::atomic::write(path, s.as_bytes())
}

/// Where a learning curve is drawn: left, top, width and height of its
/// frame (the search's curve is drawn alike).
pub(crate) const CURVE_BOX: (f64, f64, f64, f64) = (70.0, 56.0, 620.0, 300.0);

/// Draws a curve's frame at [`CURVE_BOX`] for x from 0 to `xmax` (ticks at
/// whole numbers only where `whole`) and y over `yr`, its title and the x
/// axis' label; returns the frame that maps data to the page.
pub(crate) fn curve_frame(
    s: &mut Svg,
    (xmax, whole): (f64, bool),
    yr: (f64, f64),
    title: &str,
    x_label: &str,
) -> Frame {
    let (left, top, w, h) = CURVE_BOX;
    let f = Frame::new(left, top, w, h, (0.0, xmax), yr);
    let xt: Vec<(f64, String)> = nice_ticks(0.0, xmax, 6)
        .into_iter()
        .filter(|t| !whole || t.fract() == 0.0)
        .map(|t| (t, num(t, 0)))
        .collect();
    f.draw_axes(s, &xt, 0);
    s.title(15.0, title);
    s.text(
        left + w / 2.0,
        top + h + 40.0,
        12.0,
        Anchor::Middle,
        x_label,
    );
    f
}

/// The learning curve: training throughput per update (grey), evaluation
/// throughput (blue dots), best evaluation so far (orange).
pub fn curve_svg(curve: &[CurveRow], title: &str) -> String {
    let xmax = curve.iter().map(|r| r.episode).max().unwrap_or(1).max(1) as f64;
    let (lo, hi) = extent(
        curve
            .iter()
            .flat_map(|r| {
                [
                    r.train_throughput,
                    r.eval_throughput.unwrap_or(f64::NAN),
                    r.best_eval,
                ]
            })
            .filter(|y| y.is_finite()),
    );
    let yr = data_range(lo, hi.max(lo + 1.0));
    let (left, top, w, h) = CURVE_BOX;
    let (ph, pgap) = (90.0, 44.0);
    let panels_top = top + h + 70.0;
    let mut s = Svg::new(left + w + 30.0, panels_top + 2.0 * (ph + pgap) + 10.0);
    let f = curve_frame(
        &mut s,
        (xmax, false),
        yr,
        &format!("{title}: learning curve (throughput per hour)"),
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
        "stroke=\"#aaaaaa\" stroke-width=\"1.5\"",
    );
    s.polyline(
        &series(&|r| r.best_eval),
        "stroke=\"#e08000\" stroke-width=\"1.5\"",
    );
    for (x, y) in series(&|r| r.eval_throughput.unwrap_or(f64::NAN)) {
        s.circle(x, y, 3.0, "fill=\"#1f5fbf\"");
    }
    legend(
        &mut s,
        &[
            ("training episodes", "#aaaaaa"),
            ("evaluation (NA, argmax)", "#1f5fbf"),
            ("best evaluation", "#e08000"),
        ],
        170.0,
    );
    let at = PanelsAt {
        left,
        top: panels_top,
        w,
        ph,
        pgap,
    };
    diagnostics(&mut s, curve, xmax, at);
    s.finish()
}

/// A row of coloured labels along the top of the curve's frame, `step`
/// apart.
pub(crate) fn legend(s: &mut Svg, items: &[(&str, &str)], step: f64) {
    let (left, top, _, _) = CURVE_BOX;
    for (k, (label, col)) in items.iter().enumerate() {
        s.text_attrs(
            left + 10.0 + step * k as f64,
            top + 16.0,
            12.0,
            Anchor::Start,
            label,
            &format!("fill=\"{col}\""),
        );
    }
}

/// Signature of one diagnostic panel's value.
type Pick = fn(&CurveRow) -> f64;

/// Six small panels under the curve, one per learner diagnostic (rows
/// after episode 0, where an update happened).
fn diagnostics(s: &mut Svg, curve: &[CurveRow], xmax: f64, at: PanelsAt) {
    let panels: [(&str, Pick); 6] = [
        ("approx KL", |r| r.stats.approx_kl as f64),
        ("clip fraction", |r| r.stats.clip_frac as f64),
        ("explained variance", |r| r.stats.explained_variance as f64),
        ("entropy (nats)", |r| r.stats.entropy as f64),
        ("gradient norm", |r| r.stats.grad_norm as f64),
        ("decisions / s", |r| r.decisions_per_s),
    ];
    let rows: Vec<&CurveRow> = curve.iter().filter(|r| r.episode > 0).collect();
    let series: Vec<Panel> = panels
        .iter()
        .map(|(label, pick)| {
            let pts = rows.iter().map(|r| (r.episode as f64, pick(r))).collect();
            (*label, vec![pts])
        })
        .collect();
    draw_panels(s, &series, xmax, at);
}

/// One small panel: its label and its lines of `(x, y)` points.
pub(crate) type Panel<'a> = (&'a str, Vec<Vec<(f64, f64)>>);

/// Where a grid of small panels goes: left, top, total width, panel height
/// and the gap between rows.
#[derive(Debug, Clone, Copy)]
pub(crate) struct PanelsAt {
    pub(crate) left: f64,
    pub(crate) top: f64,
    pub(crate) w: f64,
    pub(crate) ph: f64,
    pub(crate) pgap: f64,
}

/// Small panels three to a row, each a label and one or more lines of
/// `(x, y)` points (non-finite ones skipped; the first line dark, the
/// second orange), x from 0 to `xmax`.
pub(crate) fn draw_panels(s: &mut Svg, panels: &[Panel], xmax: f64, at: PanelsAt) {
    let (cols, gap) = (3usize, 60.0);
    let pw = (at.w - gap * (cols as f64 - 1.0)) / cols as f64;
    for (i, (label, lines)) in panels.iter().enumerate() {
        let (cx, cy) = (i % cols, i / cols);
        let (px, py) = (
            at.left + cx as f64 * (pw + gap),
            at.top + cy as f64 * (at.ph + at.pgap),
        );
        let (lo, hi) = extent(
            lines
                .iter()
                .flatten()
                .map(|p| p.1)
                .filter(|y| y.is_finite()),
        );
        let (lo, hi) = if lo.is_finite() { (lo, hi) } else { (0.0, 1.0) };
        let span = (hi - lo).abs().max(hi.abs() * 1e-3).max(1e-6);
        let yr = data_range(lo, lo + span);
        let f = Frame::new(px, py, pw, at.ph, (0.0, xmax), yr);
        let xt: Vec<(f64, String)> = nice_ticks(0.0, xmax, 3)
            .into_iter()
            .map(|t| (t, num(t, 0)))
            .collect();
        let digits = if span >= 10.0 {
            0
        } else if span >= 0.1 {
            2
        } else {
            4
        };
        f.draw_axes(s, &xt, digits);
        s.text(px + pw / 2.0, py - 6.0, 12.0, Anchor::Middle, label);
        for (k, line) in lines.iter().enumerate() {
            let pts: Vec<(f64, f64)> = line
                .iter()
                .filter(|p| p.1.is_finite())
                .map(|&(x, y)| (f.x.at(x), f.y.at(y)))
                .collect();
            let col = if k == 0 { "#444444" } else { "#e08000" };
            s.polyline(&pts, &format!("stroke=\"{col}\" stroke-width=\"1.2\""));
        }
    }
}
