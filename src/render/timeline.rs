//! Decision traces as files and pictures: CSV out and back in, a one-line
//! summary, and the timeline of incoming agents' choices as SVG.

use crate::render::svg::{num, series_colour, Anchor, Frame, Svg};
use crate::study::trace::*;
use std::path::Path;

/// Writes a trace as CSV (one row per decision; header = [`TraceRow`]'s fields).
pub fn write_trace_csv(rows: &[TraceRow], path: &Path) -> Result<(), csv::Error> {
    let mut w = crate::atomic::csv_writer(path)?;
    for r in rows {
        w.serialize(r)?;
    }
    crate::atomic::finish_csv(w)?;
    Ok(())
}

/// Reads a trace written by [`write_trace_csv`].
pub fn read_trace_csv(path: &Path) -> Result<Vec<TraceRow>, csv::Error> {
    let bytes = crate::model::ronfile::read_bounded(path, MAX_TRACE_BYTES)?;
    let mut r = csv::Reader::from_reader(bytes.as_slice());
    r.deserialize().collect()
}

/// Largest trace CSV `timeline` reads (a one-hour trace is well under 1 MiB).
pub const MAX_TRACE_BYTES: u64 = 256 << 20;

/// Share of junction decisions overridden, and of incoming decisions sent
/// off the agent's own loop: a one-line summary of a trace.
pub fn trace_summary(rows: &[TraceRow]) -> String {
    let inc: Vec<&TraceRow> = rows.iter().filter(|r| r.class == "incoming").collect();
    let jun: Vec<&TraceRow> = rows.iter().filter(|r| r.class == "junction").collect();
    let off = inc.iter().filter(|r| r.action_loop != r.own_loop).count();
    let cross = jun.iter().filter(|r| r.action == 1).count();
    let ovr = jun.iter().filter(|r| r.overridden == Some(1)).count();
    let pc = |a: usize, b: usize| {
        if b > 0 {
            100.0 * a as f64 / b as f64
        } else {
            0.0
        }
    };
    format!(
        "{} decisions: {} incoming ({:.1} % to another loop), {} junction ({:.1} % cross, {} overridden = {:.1} %)",
        rows.len(),
        inc.len(),
        pc(off, inc.len()),
        jun.len(),
        pc(cross, jun.len()),
        ovr,
        pc(ovr, jun.len())
    )
}

/// The incoming agents' choices over time: one panel per (agent, trace),
/// agents in rows and traces in columns; x is time, y the chosen storage,
/// dots blue when the storage is on the agent's own loop and orange when it
/// is on another loop. `window` limits the time shown (seconds).
pub fn timeline_svg(traces: &[(String, Vec<TraceRow>)], window: Option<(f64, f64)>) -> String {
    let (storages, agents, t0, t1) = trace_index(traces);
    let n_st = storages.last().map_or(1, |s| s.0 as usize + 1);
    let (t0, t1) = match window {
        Some(w) => w,
        None if t0.is_finite() => (0.0, t1.max(t0 + 1.0)),
        None => (0.0, 1.0),
    };
    let cols = traces.len().max(1);
    let rows = agents.len().max(1);
    let pw = if cols == 1 { 900.0 } else { 560.0 };
    let ph = 210.0;
    let header = 70.0;
    let mut s = Svg::new(cols as f64 * pw + 30.0, header + rows as f64 * ph + 30.0);
    timeline_header(&mut s, (t0, t1));
    let bands = loop_bands(&storages);
    let xticks: Vec<(f64, String)> = crate::render::svg::nice_ticks(t0, t1, 6)
        .into_iter()
        .map(|t| (t, num(t, 0)))
        .collect();
    for (c, (label, trs)) in traces.iter().enumerate() {
        for (r, (agent, aname, aloop)) in agents.iter().enumerate() {
            let ox = 10.0 + c as f64 * pw;
            let oy = header + r as f64 * ph;
            let f = Frame::new(
                ox + 60.0,
                oy + 24.0,
                pw - 80.0,
                ph - 60.0,
                (t0, t1),
                (-0.5, n_st as f64 - 0.5),
            );
            f.draw_axes(&mut s, &xticks, 0);
            storage_rows(&mut s, &f, &bands, &storages, n_st);
            let agent = (*agent, aname.as_str(), aloop.as_str());
            agent_decisions(&mut s, &f, (label, trs), agent, (t0, t1), oy);
            s.text(
                f.left + f.width / 2.0,
                f.bottom() + 30.0,
                11.0,
                Anchor::Middle,
                "time (s)",
            );
        }
    }
    s.finish()
}

/// A storage or an agent: index, name, loop.
type Named = (u32, String, String);

/// The storages and incoming agents the traces name, by index, and the
/// span of their incoming decisions' times.
fn trace_index(traces: &[(String, Vec<TraceRow>)]) -> (Vec<Named>, Vec<Named>, f64, f64) {
    // Storages by index, named from the traces themselves.
    let mut storages: Vec<(u32, String, String)> = Vec::new();
    let mut agents: Vec<(u32, String, String)> = Vec::new();
    let (mut t0, mut t1) = (f64::INFINITY, f64::NEG_INFINITY);
    for (_, rows) in traces {
        for r in rows.iter().filter(|r| r.class == "incoming") {
            if !storages.iter().any(|s| s.0 == r.action) {
                storages.push((r.action, r.action_name.clone(), r.action_loop.clone()));
            }
            if !agents.iter().any(|a| a.0 == r.agent) {
                agents.push((r.agent, r.agent_name.clone(), r.own_loop.clone()));
            }
            t0 = t0.min(r.time_s);
            t1 = t1.max(r.time_s);
        }
    }
    storages.sort();
    agents.sort();
    (storages, agents, t0, t1)
}
/// Title and legend above the panels.
fn timeline_header(s: &mut Svg, (t0, t1): (f64, f64)) {
    s.text_attrs(
        14.0,
        22.0,
        16.0,
        Anchor::Start,
        "Incoming agents' decisions over time: chosen storage per loaded pallet",
        "font-weight=\"bold\"",
    );
    let own = series_colour(0);
    let other = series_colour(1);
    s.circle(20.0, 42.0, 4.0, &format!("fill=\"{own}\""));
    s.text(
        30.0,
        46.0,
        12.0,
        Anchor::Start,
        "storage on the agent's own loop",
    );
    s.circle(240.0, 42.0, 4.0, &format!("fill=\"{other}\""));
    s.text(250.0, 46.0, 12.0, Anchor::Start, "storage on another loop");
    s.text(
        460.0,
        46.0,
        12.0,
        Anchor::Start,
        &format!(
            "time window {}–{} s; shaded bands: loops",
            num(t0, 0),
            num(t1, 0)
        ),
    );
}
/// Storage index ranges per loop, for the background bands.
fn loop_bands(storages: &[Named]) -> Vec<(String, u32, u32)> {
    let mut bands: Vec<(String, u32, u32)> = Vec::new();
    for (k, _, l) in storages {
        match bands.last_mut() {
            Some(b) if &b.0 == l && b.2 + 1 == *k => b.2 = *k,
            _ => bands.push((l.clone(), *k, *k)),
        }
    }
    bands
}
/// A panel's background: a shaded band per loop, and storage names instead
/// of index numbers on the y axis.
fn storage_rows(
    s: &mut Svg,
    f: &Frame,
    bands: &[(String, u32, u32)],
    storages: &[Named],
    n_st: usize,
) {
    for (bi, (lname, a, b)) in bands.iter().enumerate() {
        let ya = f.y.at(*a as f64 - 0.5);
        let yb = f.y.at(*b as f64 + 0.5);
        if bi % 2 == 0 {
            s.rect(f.left, yb, f.width, ya - yb, "fill=\"#eef2f7\"");
        }
        s.text(
            f.right() + 4.0,
            (ya + yb) / 2.0 + 4.0,
            10.0,
            Anchor::Start,
            lname,
        );
    }
    s.rect(
        f.left - 40.0,
        f.top - 6.0,
        39.0,
        f.height + 12.0,
        "fill=\"#ffffff\"",
    );
    let every = (n_st / 10).max(1);
    for (k, name, _) in storages
        .iter()
        .filter(|(k, _, _)| (*k as usize).is_multiple_of(every))
    {
        s.text(
            f.left - 5.0,
            f.y.at(*k as f64) + 3.5,
            9.0,
            Anchor::End,
            name,
        );
    }
}
/// One agent's decisions in one trace: its panel's title and a dot per
/// decision, coloured by whether the storage is on the agent's own loop.
fn agent_decisions(
    s: &mut Svg,
    f: &Frame,
    (label, trs): (&str, &[TraceRow]),
    (agent, aname, aloop): (u32, &str, &str),
    (t0, t1): (f64, f64),
    oy: f64,
) {
    let own = series_colour(0);
    let other = series_colour(1);
    let mine: Vec<&TraceRow> = trs
        .iter()
        .filter(|x| x.agent == agent && x.time_s >= t0 && x.time_s <= t1)
        .collect();
    let off = mine.iter().filter(|x| x.action_loop != x.own_loop).count();
    s.text_attrs(
        f.left,
        oy + 16.0,
        12.0,
        Anchor::Start,
        &format!(
            "{label} — {aname} (on {aloop}): {} decisions, {:.0} % to another loop",
            mine.len(),
            if mine.is_empty() {
                0.0
            } else {
                100.0 * off as f64 / mine.len() as f64
            }
        ),
        "font-weight=\"bold\"",
    );
    let mut own_d = String::new();
    let mut other_d = String::new();
    for x in &mine {
        let px = f.x.at(x.time_s);
        let py = f.y.at(x.action as f64);
        let d = if x.action_loop == x.own_loop {
            &mut own_d
        } else {
            &mut other_d
        };
        // Tiny squares as one path each: thousands of dots stay light.
        d.push_str(&format!("M{:.1} {:.1}h2.6v2.6h-2.6z", px - 1.3, py - 1.3));
    }
    if !own_d.is_empty() {
        s.path(&own_d, &format!("fill=\"{own}\""));
    }
    if !other_d.is_empty() {
        s.path(&other_d, &format!("fill=\"{other}\""));
    }
}
