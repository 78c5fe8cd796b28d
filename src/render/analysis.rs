//! The bottleneck analysis for people: a text report, a CSV of every
//! point, junction and segment, and an SVG of the plant coloured by use.

use crate::model::plant::PointKind;
use crate::render::svg::{num, ramp, ramp_legend, Anchor, Svg};
use crate::study::analyze::*;
use std::fmt::Write as _;
use std::path::Path;

/// The report as text.
pub fn analysis_text(a: &Analysis) -> String {
    let mut s = String::new();
    summary_lines(&mut s, a);
    point_table(&mut s, a);
    junction_table(&mut s, a);
    segment_table(&mut s, a);
    s
}

/// The headline: throughput, the capacity bound and its terms, the most
/// loaded resources and the notes.
fn summary_lines(s: &mut String, a: &Analysis) {
    let _ = writeln!(
        s,
        "{} under {} on {} seeds ({}..={}), {:.2} h each",
        a.layout,
        a.policy,
        a.seeds.len(),
        a.seeds.first().copied().unwrap_or(0),
        a.seeds.last().copied().unwrap_or(0),
        a.hours
    );
    let t = &a.throughput;
    let _ = writeln!(
        s,
        "throughput per episode: median {:.1} (Q1 {:.1}, Q3 {:.1}; mean {:.1}, 95 % CI [{:.1}, {:.1}]){}",
        t.median,
        t.q1,
        t.q3,
        a.throughput_mean.mean,
        a.throughput_mean.lo,
        a.throughput_mean.hi,
        if a.gridlocks > 0 {
            format!("; {} gridlocked", a.gridlocks)
        } else {
            String::new()
        }
    );
    let _ = writeln!(
        s,
        "capacity bound {:.0} /h, set by {}; achieved {:.0} /h = {} of it",
        a.bound.per_hour,
        a.bound.limiting,
        a.throughput_per_hour,
        share_of_bound(a)
    );
    let _ = writeln!(s, "  bound terms (per hour):");
    for tm in &a.bound.terms {
        let _ = writeln!(s, "    {:>8.0}  {}", tm.per_hour, tm.name);
    }
    let _ = writeln!(s, "\nmost loaded resources:");
    for (i, x) in a.binding.iter().enumerate() {
        let _ = writeln!(s, "  {}. {}", i + 1, x.text);
    }
    for n in &a.notes {
        let _ = writeln!(s, "  * {n}");
    }
}

/// A row per point: time shares, rates, buffer and recirculations.
fn point_table(s: &mut String, a: &Analysis) {
    let _ = writeln!(
        s,
        "\n  {:<6} {:<9} {:<4} {:>6} {:>7} {:>7} {:>8} {:>7} {:>8} {:>9} {:>8}",
        "point",
        "kind",
        "loop",
        "busy",
        "blocked",
        "starved",
        "jobs/h",
        "rate/h",
        "offered",
        "buf avg",
        "recirc/h"
    );
    for p in &a.points {
        let _ = writeln!(
            s,
            "  {:<6} {:<9} {:<4} {:>5.0}% {:>6.0}% {:>6.0}% {:>8.0} {:>7.0} {:>8} {:>5.2}/{:<3} {:>8.1}",
            p.name,
            p.kind,
            p.loop_name,
            p.busy * 100.0,
            p.blocked * 100.0,
            p.starved * 100.0,
            p.jobs_per_hour,
            p.rate_per_hour,
            p.offered_per_hour.map(|o| format!("{o:.0}")).unwrap_or_else(|| "-".into()),
            p.mean_buffer,
            p.buffer_cap,
            p.recirculations_per_hour
        );
    }
}

/// A row per junction and its connector.
fn junction_table(s: &mut String, a: &Analysis) {
    let _ = writeln!(
        s,
        "\n  {:<10} {:>8} {:>6} {:>8} {:>8} {:>6} {:>7} {:>8} {:>10}",
        "connector",
        "served/h",
        "busy",
        "crossed/h",
        "rate/h",
        "full",
        "mean",
        "overr/h",
        "detours/h"
    );
    for j in &a.junctions {
        let _ = writeln!(
            s,
            "  {:<10} {:>8.0} {:>5.0}% {:>9.0} {:>8.0} {:>5.0}% {:>3.1}/{:<3} {:>8.1} {:>10.1}",
            j.connector,
            j.served_per_hour,
            j.busy * 100.0,
            j.crossed_per_hour,
            j.connector_rate_per_hour,
            j.connector_full * 100.0,
            j.connector_mean,
            j.connector_cap,
            j.overrides_per_hour,
            j.detours_per_hour
        );
    }
}

/// A row per segment: capacity, fill and flow.
fn segment_table(s: &mut String, a: &Analysis) {
    let _ = writeln!(
        s,
        "\n  {:<12} {:<9} {:>4} {:>6} {:>4} {:>6} {:>7} {:>7}",
        "segment", "loop", "cap", "mean", "max", "full", "flow/h", "rate/h"
    );
    for g in &a.segments {
        let _ = writeln!(
            s,
            "  {:<12} {:<9} {:>4} {:>6.1} {:>4} {:>5.0}% {:>7.0} {:>7.0}",
            g.name,
            g.loop_name,
            g.cap,
            g.mean,
            g.max,
            g.full * 100.0,
            g.flow_per_hour,
            g.rate_per_hour
        );
    }
}

/// One CSV row per resource: `kind,name,loop,busy,blocked,starved,full,mean,cap,per_hour,rate_per_hour,recirculations_per_hour`.
pub fn write_analysis_csv(a: &Analysis, path: &Path) -> std::io::Result<()> {
    let mut w = crate::atomic::csv_writer(path)?;
    w.write_record([
        "kind",
        "name",
        "loop",
        "busy",
        "blocked",
        "starved",
        "full",
        "mean_pallets",
        "cap",
        "per_hour",
        "rate_per_hour",
        "recirculations_per_hour",
    ])?;
    let f = |x: f64| format!("{x:.4}");
    for p in &a.points {
        w.write_record([
            p.kind.to_string(),
            p.name.clone(),
            p.loop_name.clone(),
            f(p.busy),
            f(p.blocked),
            f(p.starved),
            String::new(),
            f(p.mean_buffer),
            p.buffer_cap.to_string(),
            f(p.jobs_per_hour),
            f(p.rate_per_hour),
            f(p.recirculations_per_hour),
        ])?;
    }
    for j in &a.junctions {
        w.write_record([
            "junction".into(),
            j.name.clone(),
            String::new(),
            f(j.busy),
            f(j.blocked),
            String::new(),
            String::new(),
            String::new(),
            String::new(),
            f(j.served_per_hour),
            f(j.service_rate_per_hour),
            String::new(),
        ])?;
    }
    for g in &a.segments {
        w.write_record([
            if g.loop_name == "connector" {
                "connector".to_string()
            } else {
                "segment".to_string()
            },
            g.name.clone(),
            g.loop_name.clone(),
            String::new(),
            String::new(),
            String::new(),
            f(g.full),
            f(g.mean),
            g.cap.to_string(),
            f(g.flow_per_hour),
            f(g.rate_per_hour),
            String::new(),
        ])?;
    }
    crate::atomic::finish_csv(w)
}

/// Two panels: stacked busy / blocked / starved bars per point, and a
/// heat map of every segment's and connector's fill (pallets / capacity)
/// over time, averaged over seeds.
pub fn analysis_svg(a: &Analysis) -> String {
    let np = a.points.len().max(1);
    let bar_w = (900.0 / np as f64).clamp(14.0, 34.0);
    let left = 110.0;
    let bars_h = 200.0;
    let n_seg = a.segments.len();
    let row_h = 11.0;
    let n_t = a
        .segments
        .iter()
        .map(|g| g.occupancy.len())
        .max()
        .unwrap_or(0)
        .max(1);
    let heat_w = (np as f64 * bar_w).max(600.0);
    let cell_w = heat_w / n_t as f64;
    let width = left + heat_w.max(np as f64 * bar_w) + 170.0;
    let top1 = 80.0;
    let top2 = top1 + bars_h + 90.0;
    let g = AnalysisGeom {
        np,
        bar_w,
        left,
        bars_h,
        n_seg,
        row_h,
        n_t,
        heat_w,
        cell_w,
        top1,
        top2,
    };
    let height = top2 + n_seg as f64 * row_h + 70.0;
    let mut s = Svg::new(width, height);
    analysis_title(&mut s, a);
    utilisation_bars(&mut s, a, &g);
    utilisation_legend(&mut s, &g);
    heat_rows(&mut s, a, &g);
    heat_time_axis(&mut s, a, &g);
    s.finish()
}

/// Where the two panels of the analysis SVG lie, shared by their parts.
#[derive(Clone, Copy)]
struct AnalysisGeom {
    /// Points (bars), at least 1.
    np: usize,
    bar_w: f64,
    left: f64,
    bars_h: f64,
    /// Segments (heat map rows).
    n_seg: usize,
    row_h: f64,
    /// Samples (heat map columns), at least 1.
    n_t: usize,
    heat_w: f64,
    cell_w: f64,
    /// Top of panel 1 (bars) and panel 2 (heat map).
    top1: f64,
    top2: f64,
}

/// The busy / blocked / starved colours of panel 1.
const SHARE_COLOURS: [(&str, &str); 3] = [
    ("busy", "#0072B2"),
    ("blocked", "#D55E00"),
    ("starved for empties", "#999999"),
];

/// The headline: throughput against the bound, and the most loaded resource.
fn analysis_title(s: &mut Svg, a: &Analysis) {
    s.text_attrs(
        14.0,
        22.0,
        16.0,
        Anchor::Start,
        &format!(
            "Bottlenecks — {} under {}, {} seeds: median {:.0}/h = {} of the {:.0}/h bound ({})",
            a.layout,
            a.policy,
            a.seeds.len(),
            a.throughput_per_hour,
            share_of_bound(a),
            a.bound.per_hour,
            a.bound.limiting
        ),
        "font-weight=\"bold\"",
    );
    if let Some(b) = a.binding.first() {
        s.text(
            14.0,
            42.0,
            12.0,
            Anchor::Start,
            &format!("Most loaded: {}", b.resource),
        );
    }
}

/// Panel 1: the time shares of every point as stacked bars.
fn utilisation_bars(s: &mut Svg, a: &Analysis, g: &AnalysisGeom) {
    let AnalysisGeom {
        np,
        bar_w,
        left,
        bars_h,
        top1,
        ..
    } = *g;
    // Panel 1: utilisation bars.
    s.text_attrs(
        left,
        top1 - 10.0,
        13.0,
        Anchor::Start,
        "Time shares per point (mean over seeds)",
        "font-weight=\"bold\"",
    );
    let y = |f: f64| top1 + bars_h * (1.0 - f);
    for t in [0.0, 0.25, 0.5, 0.75, 1.0] {
        s.line(
            left,
            y(t),
            left + np as f64 * bar_w,
            y(t),
            "stroke=\"#ddd\"",
        );
        s.text(
            left - 6.0,
            y(t) + 4.0,
            11.0,
            Anchor::End,
            &format!("{:.0} %", t * 100.0),
        );
    }
    let cols = SHARE_COLOURS;
    for (i, p) in a.points.iter().enumerate() {
        let x = left + i as f64 * bar_w;
        let mut acc = 0.0;
        s.open_group(&format!(
            "{}: busy {:.1} %, blocked {:.1} %, starved {:.1} %",
            p.name,
            p.busy * 100.0,
            p.blocked * 100.0,
            p.starved * 100.0
        ));
        for (v, (_, c)) in [p.busy, p.blocked, p.starved].iter().zip(cols) {
            let v = v.clamp(0.0, 1.0 - acc);
            s.rect(
                x + 1.5,
                y(acc + v),
                bar_w - 3.0,
                bars_h * v,
                &format!("fill=\"{c}\""),
            );
            acc += v;
        }
        s.close_group();
        s.text_attrs(
            x + bar_w / 2.0,
            top1 + bars_h + 14.0,
            10.0,
            Anchor::Middle,
            &p.name,
            &format!("fill=\"{}\"", kind_colour(p.kind)),
        );
    }
    s.rect(
        left,
        top1,
        np as f64 * bar_w,
        bars_h,
        "fill=\"none\" stroke=\"#555\"",
    );
}

/// Panel 1's legend: the share colours and the point kinds' label colours.
fn utilisation_legend(s: &mut Svg, g: &AnalysisGeom) {
    let AnalysisGeom {
        np,
        bar_w,
        left,
        top1,
        ..
    } = *g;
    let cols = SHARE_COLOURS;
    let lx = left + np as f64 * bar_w + 16.0;
    for (k, (name, c)) in cols.iter().enumerate() {
        s.rect(
            lx,
            top1 + 10.0 + 18.0 * k as f64,
            12.0,
            12.0,
            &format!("fill=\"{c}\""),
        );
        s.text(
            lx + 18.0,
            top1 + 20.0 + 18.0 * k as f64,
            11.0,
            Anchor::Start,
            name,
        );
    }
    for (k, &kind) in PointKind::ALL.iter().enumerate() {
        s.text_attrs(
            lx,
            top1 + 90.0 + 15.0 * k as f64,
            11.0,
            Anchor::Start,
            &format!("{kind} point"),
            &format!("fill=\"{}\"", kind_colour(kind)),
        );
    }
}

/// Panel 2: every segment's fill over time, a row per segment, loops apart.
fn heat_rows(s: &mut Svg, a: &Analysis, g: &AnalysisGeom) {
    let AnalysisGeom {
        left,
        n_seg,
        row_h,
        heat_w,
        cell_w,
        top2,
        ..
    } = *g;
    // Panel 2: occupancy heat map.
    s.text_attrs(
        left,
        top2 - 28.0,
        13.0,
        Anchor::Start,
        &format!(
            "Segment fill over time (pallets / capacity, mean over seeds, sampled every {} s)",
            num(a.sample_every_s, 1)
        ),
        "font-weight=\"bold\"",
    );
    let mut prev_loop = String::new();
    for (r, g) in a.segments.iter().enumerate() {
        let yy = top2 + r as f64 * row_h;
        if g.loop_name != prev_loop && r > 0 {
            s.line(
                left - 100.0,
                yy,
                left + heat_w,
                yy,
                "stroke=\"#333\" stroke-width=\"1.2\"",
            );
        }
        if g.loop_name != prev_loop {
            s.text_attrs(
                left + heat_w + 8.0,
                yy + 9.0,
                11.0,
                Anchor::Start,
                &g.loop_name,
                "font-weight=\"bold\"",
            );
            prev_loop = g.loop_name.clone();
        }
        s.text(left - 6.0, yy + 9.0, 9.0, Anchor::End, &g.name);
        let cap = g.cap.max(1) as f64;
        for (t, v) in g.occupancy.iter().enumerate() {
            let f = v / cap;
            s.rect(
                left + t as f64 * cell_w,
                yy,
                cell_w + 0.3,
                row_h,
                &format!("fill=\"{}\"", ramp(f)),
            );
        }
    }
    s.rect(
        left,
        top2,
        heat_w,
        n_seg as f64 * row_h,
        "fill=\"none\" stroke=\"#555\"",
    );
}

/// Panel 2's time axis (minutes) and its colour ramp.
fn heat_time_axis(s: &mut Svg, a: &Analysis, g: &AnalysisGeom) {
    let AnalysisGeom {
        left,
        n_seg,
        row_h,
        n_t,
        heat_w,
        top2,
        ..
    } = *g;
    let minutes = n_t as f64 * a.sample_every_s / 60.0;
    let step = if minutes > 90.0 { 30.0 } else { 10.0 };
    let mut m = 0.0;
    while m <= minutes + 1e-9 {
        let x = left + m / minutes * heat_w;
        s.line(
            x,
            top2 + n_seg as f64 * row_h,
            x,
            top2 + n_seg as f64 * row_h + 4.0,
            "stroke=\"#555\"",
        );
        s.text(
            x,
            top2 + n_seg as f64 * row_h + 16.0,
            10.0,
            Anchor::Middle,
            &format!("{m:.0}"),
        );
        m += step;
    }
    s.text(
        left + heat_w / 2.0,
        top2 + n_seg as f64 * row_h + 32.0,
        11.0,
        Anchor::Middle,
        "minutes into the episode",
    );
    ramp_legend(
        s,
        left + heat_w - 200.0,
        top2 - 50.0,
        200.0,
        "empty",
        "full",
        "fill",
    );
}

/// Text colour for a point kind.
pub fn kind_colour(kind: PointKind) -> &'static str {
    match kind {
        PointKind::Incoming => "#1b7837",
        PointKind::Storage => "#2166ac",
        PointKind::Outgoing => "#b2182b",
    }
}

/// The achieved share of the capacity bound, or why there is none (a bound
/// of 0 /h: nothing arrives), instead of "NaN %".
fn share_of_bound(a: &Analysis) -> String {
    if a.fraction_of_bound.is_finite() {
        format!("{:.1} %", a.fraction_of_bound * 100.0)
    } else {
        "n/a (the bound is 0: nothing can arrive)".into()
    }
}
