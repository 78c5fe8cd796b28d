//! The episode replay: one self-contained HTML file (inline script and
//! style, nothing fetched) that plays an episode back on the plant's
//! drawing.
//!
//! Nothing in it is simulated again: the page rebuilds every frame from the
//! engine's event log of the run ([`crate::sim::engine::LogRecord`]),
//! embedded as columnar integer arrays, and from the engine's own samples
//! (pallets per loop and per connector). Pallets move along their segment at
//! the conveyor speed from their admission and queue at its end one
//! segment-capacity step apart, which is the engine's rule (a pallet reaches
//! the end at its entry tick plus the travel time, unless the one ahead
//! still holds it). A point's counters at a tick are the integrals the
//! engine keeps, rebuilt from the log's `Point`, `Start` and `Done` records,
//! so they equal what `mhs-des run --json` reports for a run that ends at
//! that tick.
//!
//! The drawing is [`crate::render::draw::layout_svg`]'s, and pallets follow
//! paths from the same [`crate::render::draw::geometry`].

use crate::model::plant::{Plant, Tick, NONE};
use crate::render::draw::{geometry, layout_svg, node_role};
use crate::sim::engine::{LogKind, LogRecord, Sim};
use crate::sim::kpi::Kpis;
use serde::Serialize;
use std::path::Path;

/// The page: markup, style and script, with placeholders for the data.
const TEMPLATE: &str = include_str!("replay.html");

/// At most this many log records are embedded (about 8 MB of page); a run
/// with more is replayed event by event up to where they run out, and its
/// charts still cover the whole run from the engine's samples. One hour of
/// three_loop under High is about 181 000 records (2.6 MB).
pub const MAX_RECORDS: usize = 550_000;

/// What a replay needs from one episode.
#[derive(Debug, Clone)]
pub struct Recording {
    /// The episode's KPIs at its end.
    pub kpis: Kpis,
    /// The engine's event log.
    pub log: Vec<LogRecord>,
    /// Pallets on the segments at t = 0: `(segment, pallet, ready tick)`.
    pub initial: Vec<(u32, u32, Tick)>,
    /// `[segment][sample]` pallets on each segment.
    pub segments: Vec<Vec<u32>>,
}

impl Recording {
    /// Turns on what a replay needs on a fresh episode (the event log and
    /// segment samples) and notes where its pallets start; call before the
    /// episode runs, and [`Recording::finish`] after.
    pub fn start(sim: &mut Sim) -> Vec<(u32, u32, Tick)> {
        sim.enable_log();
        sim.enable_segment_samples();
        sim.segment_contents()
    }

    /// Collects the finished episode.
    pub fn finish(sim: &mut Sim, initial: Vec<(u32, u32, Tick)>) -> Recording {
        Recording {
            kpis: sim.kpis(),
            log: sim.take_log(),
            initial,
            segments: sim.segment_samples().cloned().unwrap_or_default(),
        }
    }
}

impl Recording {
    /// The episode `env` is running, up to its current tick, if it is being
    /// recorded ([`crate::env::Env::set_record`] before its reset).
    pub fn from_env(env: &crate::env::Env) -> Option<Recording> {
        let sim = env.sim();
        Some(Recording {
            initial: env.initial_placement()?.to_vec(),
            kpis: sim.kpis(),
            log: sim.log_records().to_vec(),
            segments: sim.segment_samples().cloned().unwrap_or_default(),
        })
    }
}

/// Kind codes in the page's `k` column.
fn kind_code(k: LogKind) -> i64 {
    match k {
        LogKind::Admit => 0,
        LogKind::Enter => 1,
        LogKind::Done => 2,
        LogKind::Serve => 3,
        LogKind::Decide => 4,
        LogKind::Assign => 5,
        LogKind::Start => 6,
        LogKind::Point => 7,
        LogKind::Order => 8,
        LogKind::Goods => 9,
    }
}

fn opt(x: u32) -> i64 {
    if x == NONE {
        -1
    } else {
        x as i64
    }
}

/// The log as columns: tick deltas, kinds, entities, pallets, infos (-1
/// where a field does not apply).
#[derive(Debug, Default, Serialize)]
struct Columns {
    dt: Vec<i64>,
    k: Vec<i64>,
    e: Vec<i64>,
    p: Vec<i64>,
    i: Vec<i64>,
}

/// The first `max` records, cut back to a tick boundary so that no tick is
/// replayed half; the tick up to which the replay is complete.
fn columns(log: &[LogRecord], max: usize, end: Tick) -> (Columns, Tick) {
    let mut n = log.len().min(max);
    let mut until = end;
    if n < log.len() {
        until = log[n].tick;
        while n > 0 && log[n - 1].tick == until {
            n -= 1;
        }
    }
    let mut c = Columns::default();
    let mut last = 0;
    for r in &log[..n] {
        c.dt.push(r.tick - last);
        last = r.tick;
        c.k.push(kind_code(r.kind));
        c.e.push(r.entity as i64);
        c.p.push(opt(r.pallet));
        c.i.push(opt(r.info));
    }
    (c, until)
}

/// Junction decisions: `[decide tick, junction, action, overridden (0/1,
/// -1 still waiting), tick the pallet left]`.
fn junction_decisions(plant: &Plant, log: &[LogRecord]) -> Vec<[i64; 5]> {
    let n_in = plant.incoming.len() as u32;
    let mut out: Vec<[i64; 5]> = Vec::new();
    let mut waiting = std::collections::HashMap::new();
    for r in log {
        match r.kind {
            LogKind::Decide if r.entity >= n_in => {
                let j = r.entity - n_in;
                waiting.insert(r.pallet, out.len());
                out.push([r.tick, j as i64, r.info as i64, -1, -1]);
            }
            LogKind::Admit => {
                if let Some(k) = waiting.remove(&r.pallet) {
                    let jn = &plant.junctions[out[k][1] as usize];
                    let chosen = if out[k][2] == 1 {
                        jn.seg_cross
                    } else {
                        jn.seg_stay
                    };
                    out[k][3] = i64::from(r.entity != chosen.raw());
                    out[k][4] = r.tick;
                }
            }
            _ => {}
        }
    }
    out
}

/// Cumulative throughput and the order backlog at every sample tick (the
/// state after the events before it, as the engine samples loops).
fn count_series(plant: &Plant, log: &[LogRecord], every: Tick, n: usize) -> [Vec<u64>; 2] {
    let mut job = vec![NONE; plant.points.len()];
    let (mut tp, mut arrived, mut shipped) = (0u64, 0u64, 0u64);
    let (mut tps, mut backlog) = (Vec::with_capacity(n), Vec::with_capacity(n));
    let mut it = log.iter().peekable();
    for k in 0..n {
        let t = k as Tick * every;
        while let Some(r) = it.next_if(|r| r.tick < t) {
            match r.kind {
                LogKind::Start => job[r.entity as usize] = r.info,
                LogKind::Order => arrived += 1,
                LogKind::Done => match job[r.entity as usize] {
                    1 => tp += 1,
                    3 => {
                        tp += 1;
                        shipped += 1;
                    }
                    _ => {}
                },
                _ => {}
            }
        }
        tps.push(tp);
        backlog.push(arrived - shipped);
    }
    [tps, backlog]
}

#[derive(Debug, Serialize)]
struct SegOut {
    /// Polyline, x and y interleaved, in drawing pixels.
    path: Vec<f64>,
    cap: u32,
    travel: Tick,
    /// Loop index, -1 for a connector.
    #[serde(rename = "loop")]
    loop_id: i64,
}

#[derive(Debug, Serialize)]
struct PointOut {
    name: String,
    kind: &'static str,
    x: f64,
    y: f64,
    /// Outward normal, where buffers are drawn.
    nx: f64,
    ny: f64,
    cap: u32,
}

#[derive(Debug, Serialize)]
struct JunctionOut {
    name: String,
    x: f64,
    y: f64,
    stay: u32,
    cross: u32,
}

#[derive(Debug, Serialize)]
struct Series {
    every: Tick,
    throughput: Vec<u64>,
    backlog: Vec<u64>,
    loops: Vec<Vec<u32>>,
    connectors: Vec<Vec<u32>>,
}

/// Everything the page reads.
#[derive(Debug, Serialize)]
struct Data {
    layout: String,
    title: String,
    seed: u64,
    ticks: Tick,
    horizon: Tick,
    /// The log is complete up to this tick.
    detail_until: Tick,
    note: String,
    gridlock: Option<Tick>,
    pallets: usize,
    n_incoming: usize,
    loops: Vec<String>,
    segments: Vec<SegOut>,
    points: Vec<PointOut>,
    junctions: Vec<JunctionOut>,
    /// `[segment, pallet, ready]` at t = 0, flattened.
    init: Vec<i64>,
    decisions: Vec<[i64; 5]>,
    series: Series,
    log: Columns,
}

fn r1(x: f64) -> f64 {
    (x * 10.0).round() / 10.0
}

fn plant_parts(plant: &Plant) -> (Vec<SegOut>, Vec<PointOut>, Vec<JunctionOut>) {
    let g = geometry(plant);
    let segments = (0..plant.segments.len())
        .map(|s| {
            let seg = &plant.segments[s];
            SegOut {
                path: g
                    .segment_path(plant, s)
                    .iter()
                    .flat_map(|&(x, y)| [r1(x), r1(y)])
                    .collect(),
                cap: seg.cap,
                travel: seg.travel,
                loop_id: opt(seg.loop_id.raw()),
            }
        })
        .collect();
    let points = plant
        .points
        .iter()
        .map(|pt| {
            let ((x, y), (nx, ny)) = g.nodes[pt.node.index()];
            PointOut {
                name: plant.nodes[pt.node].name.clone(),
                kind: node_role(plant, pt.node.index()).0,
                x: r1(x),
                y: r1(y),
                nx: r1(nx * 100.0) / 100.0,
                ny: r1(ny * 100.0) / 100.0,
                cap: pt.buffer,
            }
        })
        .collect();
    let junctions = plant
        .junctions
        .iter()
        .map(|j| {
            let ((x, y), _) = g.nodes[j.node.index()];
            JunctionOut {
                name: plant.nodes[j.node].name.clone(),
                x: r1(x),
                y: r1(y),
                stay: j.seg_stay.raw(),
                cross: j.seg_cross.raw(),
            }
        })
        .collect();
    (segments, points, junctions)
}

fn sampling_note(rec: &Recording, until: Tick) -> String {
    if until >= rec.kpis.ticks {
        return String::new();
    }
    format!(
        "Sampled: this run has {} log records, more than a replay holds ({}); pallets, points and counters are shown event by event up to t = {:.0} s, the charts cover the whole run ({:.0} s) from the engine's {:.0} s samples.",
        rec.log.len(),
        MAX_RECORDS,
        until as f64 / 10.0,
        rec.kpis.ticks as f64 / 10.0,
        rec.kpis.sample_every as f64 / 10.0
    )
}

fn data(plant: &Plant, rec: &Recording, title: &str, max: usize) -> Data {
    let k = &rec.kpis;
    let (log, until) = columns(&rec.log, max, k.ticks);
    let n = k.loops.first().map_or(0, |l| l.samples.len());
    let [throughput, backlog] = count_series(plant, &rec.log, k.sample_every, n);
    let connectors = plant
        .junctions
        .iter()
        .map(|j| {
            rec.segments
                .get(j.seg_cross.index())
                .cloned()
                .unwrap_or_default()
        })
        .collect();
    let (segments, points, junctions) = plant_parts(plant);
    Data {
        layout: plant.name.clone(),
        title: title.to_string(),
        seed: k.seed,
        ticks: k.ticks,
        horizon: plant.horizon,
        detail_until: until,
        note: sampling_note(rec, until),
        gridlock: k.gridlock,
        pallets: plant.pallets as usize,
        n_incoming: plant.incoming.len(),
        loops: plant.loops.iter().map(|l| l.name.clone()).collect(),
        segments,
        points,
        junctions,
        init: rec
            .initial
            .iter()
            .flat_map(|&(s, p, r)| [s as i64, p as i64, r])
            .collect(),
        decisions: junction_decisions(plant, &rec.log),
        series: Series {
            every: k.sample_every,
            throughput,
            backlog,
            loops: k.loops.iter().map(|l| l.samples.clone()).collect(),
            connectors,
        },
        log,
    }
}

/// The replay page of `rec`, an episode of `plant`; `title` names the run
/// (policies, seed). At most `max` log records are embedded
/// ([`MAX_RECORDS`] is what `mhs-des` uses).
pub fn replay_html(plant: &Plant, rec: &Recording, title: &str, max: usize) -> String {
    let d = data(plant, rec, title, max);
    // `</` would end the script element the data sits in; `<\/` is the
    // same JSON string.
    let json = serde_json::to_string(&d)
        .expect("replay data is plain numbers and strings")
        .replace("</", "<\\/");
    let svg = layout_svg(plant, None);
    let svg = svg.find("<svg").map_or(svg.as_str(), |i| &svg[i..]);
    TEMPLATE
        .replace("__TITLE__", &crate::render::svg::esc(title))
        .replacen("<!--__SVG__-->", svg, 1)
        .replacen("\"__DATA__\"", &json, 1)
}

/// Writes [`replay_html`] to `path` atomically (whole or not at all).
pub fn write_replay(
    plant: &Plant,
    rec: &Recording,
    title: &str,
    path: &Path,
) -> std::io::Result<()> {
    crate::atomic::write(path, replay_html(plant, rec, title, MAX_RECORDS).as_bytes())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::decision::AgentClass;
    use crate::registry::PolicySpec;
    use crate::rng::Streams;
    use std::sync::Arc;

    fn record(plant: &Arc<Plant>, seed: u64) -> Recording {
        let mut inc = PolicySpec::parse("high", plant)
            .and_then(|s| s.build(plant, AgentClass::Incoming))
            .expect("high");
        let mut jun = PolicySpec::junction_rule()
            .build(plant, AgentClass::Junction)
            .expect("rule");
        let mut sim = Sim::new(plant.clone(), seed);
        let initial = Recording::start(&mut sim);
        sim.run(inc.as_mut(), jun.as_mut(), &mut Streams::new(seed).policy());
        Recording::finish(&mut sim, initial)
    }

    fn embedded(html: &str) -> serde_json::Value {
        let start = html.find("id=\"replay-data\">").expect("data") + 17;
        let end = start + html[start..].find("</script>").expect("end");
        serde_json::from_str(&html[start..end]).expect("JSON")
    }

    #[test]
    fn the_page_is_self_contained_and_holds_the_log() {
        let plant = Arc::new(Plant::tiny());
        let rec = record(&plant, 2);
        let html = replay_html(&plant, &rec, "tiny <test>", MAX_RECORDS);
        assert!(!html.contains(" src="), "nothing loaded from elsewhere");
        assert!(!html.contains("https://"));
        assert!(!html.contains("href=\"http"));
        assert!(html.contains("tiny &lt;test&gt;"));
        let svg = layout_svg(&plant, None);
        assert!(
            html.contains(&svg[svg.find("<svg").expect("svg")..]),
            "the layout drawing as it is"
        );
        let d = embedded(&html);
        assert_eq!(d["log"]["k"].as_array().expect("k").len(), rec.log.len());
        assert_eq!(d["ticks"], rec.kpis.ticks);
        assert_eq!(d["note"], "");
        let init = d["init"].as_array().expect("init").len();
        assert_eq!(init, 3 * plant.pallets as usize);
    }

    #[test]
    fn series_count_what_the_engine_counted() {
        let plant = Arc::new(Plant::tiny());
        let rec = record(&plant, 5);
        let every = rec.kpis.sample_every;
        let n = (rec.kpis.ticks / every) as usize + 2;
        let [tp, backlog] = count_series(&plant, &rec.log, every, n);
        assert_eq!(*tp.last().expect("samples"), rec.kpis.throughput);
        assert_eq!(*backlog.last().expect("samples"), rec.kpis.order_backlog);
        assert!(tp.windows(2).all(|w| w[0] <= w[1]));
    }

    #[test]
    fn a_long_log_is_cut_at_a_tick_boundary_with_a_note() {
        let plant = Arc::new(Plant::tiny());
        let rec = record(&plant, 1);
        let max = rec.log.len() / 3;
        let (c, until) = columns(&rec.log, max, rec.kpis.ticks);
        assert!(c.k.len() <= max && c.k.len() > max / 2);
        let last: Tick = c.dt.iter().sum();
        assert!(last < until, "the whole of the last tick or none of it");
        assert!(rec.log.iter().filter(|r| r.tick < until).count() == c.k.len());
        let d = embedded(&replay_html(&plant, &rec, "t", max));
        assert!(d["note"].as_str().expect("note").starts_with("Sampled"));
        assert_eq!(d["detail_until"], until);
    }
}
