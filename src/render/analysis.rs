//! The bottleneck analysis for people: a text report, a CSV of every
//! point, junction and segment, an SVG of the plant coloured by use, and the
//! JSON with every finding's sentence beside its numbers.

use crate::model::plant::PointKind;
use crate::render::report::seed_set;
use crate::render::svg::{num, ramp, ramp_legend, Anchor, Svg};
use crate::render::table::{percent, Table};
use crate::study::analyze::*;
use serde::Serialize;
use std::fmt::Write as _;
use std::path::Path;

/// The report as text.
pub fn analysis_text(a: &Analysis) -> String {
    let mut s = String::new();
    summary_lines(&mut s, a);
    let m = &a.measures;
    let tables = [
        Table::new(POINT_COLS).rows(&m.points, point_row),
        Table::new(JUNCTION_COLS).rows(&m.junctions, junction_row),
        Table::new(SEGMENT_COLS).rows(&m.segments, segment_row),
    ];
    for t in tables {
        s.push('\n');
        t.write(&mut s);
    }
    s
}

/// The columns of the report's tables (see [`Table::new`]): a row per
/// point, per junction and connector, and per segment.
const POINT_COLS: &str = "  {point:<6} {kind:<9} {loop:<4} {busy:>6} {blocked:>7} {starved:>7} {jobs/h:>8} {rate/h:>7} {offered:>8} {buf avg:>9} {recirc/h:>8}";
const JUNCTION_COLS: &str = "  {connector:<10} {served/h:>8} {busy:>6} {crossed/h:>9} {rate/h:>8} {full:>6} {mean:>7} {overr/h:>8} {detours/h:>10}";
const SEGMENT_COLS: &str =
    "  {segment:<12} {loop:<9} {cap:>4} {mean:>6} {max:>4} {full:>6} {flow/h:>7} {rate/h:>7}";

/// What `analyze --json` writes: the [`Measures`], then the findings, each
/// with its `text` (the sentence the report prints) after its numbers.
#[derive(Debug, Serialize)]
pub struct AnalysisJson<'a> {
    #[serde(flatten)]
    measures: &'a Measures,
    binding: Vec<Worded<'a, Binding>>,
    notes: Vec<Worded<'a, Note>>,
}

/// A finding and its sentence.
#[derive(Debug, Serialize)]
struct Worded<'a, T> {
    #[serde(flatten)]
    finding: &'a T,
    text: String,
}

/// The JSON form of `a` (see [`AnalysisJson`]).
pub fn analysis_json(a: &Analysis) -> AnalysisJson<'_> {
    let m = &a.measures;
    AnalysisJson {
        measures: m,
        binding: (a.findings.binding.iter())
            .map(|b| Worded {
                finding: b,
                text: binding_text(m, b),
            })
            .collect(),
        notes: (a.findings.notes.iter())
            .map(|n| Worded {
                finding: n,
                text: note_text(m, n),
            })
            .collect(),
    }
}

/// The headline: throughput, the capacity bound and its terms, the most
/// loaded resources and the notes.
fn summary_lines(s: &mut String, a: &Analysis) {
    let m = &a.measures;
    let _ = writeln!(
        s,
        "{} under {} on {}, {:.2} h each",
        m.layout,
        m.policy,
        seed_set(&m.seeds, "seeds"),
        m.hours
    );
    let t = &m.throughput;
    let _ = writeln!(
        s,
        "throughput per episode: median {:.1} (Q1 {:.1}, Q3 {:.1}; mean {:.1}, 95 % CI [{:.1}, {:.1}]){}",
        t.median,
        t.q1,
        t.q3,
        m.throughput_mean.mean,
        m.throughput_mean.lo,
        m.throughput_mean.hi,
        if m.gridlocks > 0 {
            format!("; {} gridlocked", m.gridlocks)
        } else {
            String::new()
        }
    );
    let _ = writeln!(
        s,
        "capacity bound {:.0} /h, set by {}; achieved {:.0} /h = {} of it",
        m.bound.per_hour,
        m.bound.limiting,
        m.throughput_per_hour,
        share_of_bound(m)
    );
    let _ = writeln!(s, "  bound terms (per hour):");
    for tm in &m.bound.terms {
        let _ = writeln!(s, "    {:>8.0}  {}", tm.per_hour, tm.name);
    }
    let _ = writeln!(s, "\nmost loaded resources:");
    for (i, x) in a.findings.binding.iter().enumerate() {
        let _ = writeln!(s, "  {}. {}", i + 1, binding_text(m, x));
    }
    for n in &a.findings.notes {
        let _ = writeln!(s, "  * {}", note_text(m, n));
    }
}

/// A share as a whole percentage, or `n/a`.
fn pct(x: f64) -> String {
    if x.is_finite() {
        format!("{:.0} %", x * 100.0)
    } else {
        "n/a".into()
    }
}

/// One sentence on a loaded resource.
pub fn binding_text(m: &Measures, b: &Binding) -> String {
    match b.load {
        Load::Point { point } => point_text(&m.points[point]),
        Load::Junction { junction } => {
            let j = &m.junctions[junction];
            format!(
                "Junction {} serves {:.0} pallets/h of its {:.0} /h (busy {}, blocked {}).",
                j.name,
                j.served_per_hour,
                j.service_rate_per_hour,
                pct(j.busy),
                pct(j.blocked)
            )
        }
        Load::Connector { junction, .. } => {
            let j = &m.junctions[junction];
            format!(
                "Connector {} (cap {}) is full in {} of samples, holds {:.1} pallets on average and carries {:.0} /h of its {:.0} /h; {:.0} empty-pallet decisions per hour are overridden and {:.0} loaded pallets detoured because an output was full.",
                j.connector,
                j.connector_cap,
                pct(j.connector_full),
                j.connector_mean,
                j.crossed_per_hour,
                j.connector_rate_per_hour,
                j.overrides_per_hour,
                j.detours_per_hour
            )
        }
        Load::Conveyor {
            segment,
            utilisation,
        } => {
            let g = &m.segments[segment];
            format!(
                "Loop {}'s busiest conveyor segment, {}, carries {:.0} pallets/h of the {:.0} /h its headway allows ({}) and is full in {} of samples ({:.1} of {} places used on average).",
                g.loop_name,
                g.name,
                g.flow_per_hour,
                g.rate_per_hour,
                pct(utilisation),
                pct(g.full),
                g.mean,
                g.cap
            )
        }
    }
}

/// How occupied a point is, and what it handles against its rate.
fn point_text(p: &PointUse) -> String {
    let occ = p.busy + p.blocked;
    let offered = match (p.kind, p.offered_per_hour) {
        (PointKind::Incoming, Some(o)) => format!(", {o:.0} /h of goods arrive"),
        (PointKind::Outgoing, Some(o)) => format!(", {o:.0} /h of orders are for it"),
        _ => String::new(),
    };
    let what = match p.kind {
        PointKind::Incoming => "loads",
        PointKind::Storage => "does (put-aways + retrievals)",
        PointKind::Outgoing => "ships",
    };
    format!(
        "{} ({} point on {}) is occupied {} of the time (busy {}, blocked {}{}): it {what} {:.0} /h against a rate of {:.0} /h{offered}.",
        p.name,
        p.kind,
        p.loop_name,
        pct(occ),
        pct(p.busy),
        pct(p.blocked),
        if p.starved > 0.005 {
            format!(", starved for empties {}", pct(p.starved))
        } else {
            String::new()
        },
        p.jobs_per_hour,
        p.rate_per_hour
    )
}

/// One sentence on a note.
pub fn note_text(m: &Measures, n: &Note) -> String {
    let list = |points: &[usize], each: &dyn Fn(&PointUse) -> String| {
        points
            .iter()
            .map(|&i| each(&m.points[i]))
            .collect::<Vec<_>>()
            .join(", ")
    };
    match n {
        Note::Starved { points } => format!(
            "Waiting for empty pallets: {} — work was there but no empty pallet was; more pallets, or dispatching that returns empties sooner, would help these points.",
            list(points, &|p| format!("{} {}", p.name, pct(p.starved)))
        ),
        Note::Recirculation { per_hour, points } => format!(
            "Recirculation: {:.0} loaded pallets per hour found their destination's buffer full and went round again; most at {}.",
            per_hour,
            list(points, &|p| format!(
                "{} ({:.0} /h, buffer {:.1}/{} on average)",
                p.name, p.recirculations_per_hour, p.mean_buffer, p.buffer_cap
            ))
        ),
    }
}

/// A point's row: time shares, rates, buffer and recirculations.
fn point_row(p: &PointUse) -> Vec<String> {
    let offered = p.offered_per_hour.map(|o| format!("{o:.0}"));
    vec![
        p.name.clone(),
        p.kind.to_string(),
        p.loop_name.clone(),
        percent(p.busy),
        percent(p.blocked),
        percent(p.starved),
        format!("{:.0}", p.jobs_per_hour),
        format!("{:.0}", p.rate_per_hour),
        offered.unwrap_or_else(|| "-".into()),
        format!("{:>5.2}/{:<3}", p.mean_buffer, p.buffer_cap),
        format!("{:.1}", p.recirculations_per_hour),
    ]
}

/// A junction's row, with its connector's.
fn junction_row(j: &JunctionUse) -> Vec<String> {
    vec![
        j.connector.clone(),
        format!("{:.0}", j.served_per_hour),
        percent(j.busy),
        format!("{:.0}", j.crossed_per_hour),
        format!("{:.0}", j.connector_rate_per_hour),
        percent(j.connector_full),
        format!("{:>3.1}/{:<3}", j.connector_mean, j.connector_cap),
        format!("{:.1}", j.overrides_per_hour),
        format!("{:.1}", j.detours_per_hour),
    ]
}

/// A segment's row: capacity, fill and flow.
fn segment_row(g: &SegmentUse) -> Vec<String> {
    vec![
        g.name.clone(),
        g.loop_name.clone(),
        g.cap.to_string(),
        format!("{:.1}", g.mean),
        g.max.to_string(),
        percent(g.full),
        format!("{:.0}", g.flow_per_hour),
        format!("{:.0}", g.rate_per_hour),
    ]
}

/// One CSV row per resource: `kind,name,loop,busy,blocked,starved,full,mean,cap,per_hour,rate_per_hour,recirculations_per_hour`.
pub fn write_analysis_csv(a: &Analysis, path: &Path) -> std::io::Result<()> {
    let a = &a.measures;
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
    let (a, findings) = (&a.measures, &a.findings);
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
    analysis_title(&mut s, a, findings);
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
fn analysis_title(s: &mut Svg, a: &Measures, findings: &Findings) {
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
    if let Some(b) = findings.binding.first() {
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
fn utilisation_bars(s: &mut Svg, a: &Measures, g: &AnalysisGeom) {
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
fn heat_rows(s: &mut Svg, a: &Measures, g: &AnalysisGeom) {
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
fn heat_time_axis(s: &mut Svg, a: &Measures, g: &AnalysisGeom) {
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
fn share_of_bound(a: &Measures) -> String {
    if a.fraction_of_bound.is_finite() {
        format!("{:.1} %", a.fraction_of_bound * 100.0)
    } else {
        "n/a (the bound is 0: nothing can arrive)".into()
    }
}
