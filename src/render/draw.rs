//! Layout drawings: loops as racetracks, points by kind, junctions, merges
//! and connectors with labels, optionally coloured by a run's utilisation.
//!
//! The layout format has no coordinates, only positions along each loop, so
//! the drawing invents a geometry: loops are racetracks in a row (wrapping
//! after four), with perimeters proportional to their lengths, and each loop
//! is rotated so that its connectors are as short as possible. The travel
//! direction is clockwise on every loop.

use crate::model::layout::Layout;
use crate::model::plant::{NodeRole, Plant, PointId, PointKind};
use crate::render::svg::{num, ramp, ramp_legend, Anchor, Svg};
use serde::Deserialize;
use std::collections::HashMap;
use std::path::Path;

/// Why a run file could not be used.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum DrawError {
    /// The file could not be read.
    #[error("{file}: cannot read: {reason}")]
    Io {
        /// The file.
        file: String,
        /// Why (in the message, so not a `source`).
        reason: std::io::Error,
    },
    /// Not the JSON `mhs-des run --json` prints.
    #[error("{file}: not the JSON that `mhs-des run --json` prints: {reason}")]
    Json {
        /// The file.
        file: String,
        /// Why (in the message, so not a `source`).
        reason: serde_json::Error,
    },
    /// The run is of another plant.
    #[error("{file}: none of its {n} points is in layout {layout} (was the run made on another layout?)")]
    NoMatch {
        /// The file.
        file: String,
        /// Points in the run.
        n: usize,
        /// The layout drawn.
        layout: String,
    },
}

/// Per-point figures read from `mhs-des run --json`.
#[derive(Debug, Clone, Deserialize)]
pub struct RunPoint {
    /// Point name.
    pub name: String,
    /// Fraction of time processing.
    pub busy: f64,
    /// Fraction of time blocked.
    #[serde(default)]
    pub blocked: f64,
    /// Fraction of time starved for empties.
    #[serde(default)]
    pub starved: f64,
}

/// Per-junction figures read from `mhs-des run --json`.
#[derive(Debug, Clone, Deserialize)]
pub struct RunJunction {
    /// Junction name.
    pub name: String,
    /// Mean pallets on its connector.
    #[serde(default)]
    pub mean_connector: f64,
    /// Overridden decisions.
    #[serde(default)]
    pub overrides: u64,
}

/// The parts of a run's KPIs a drawing uses.
#[derive(Debug, Clone, Deserialize)]
pub struct RunUse {
    /// Layout name of the run.
    #[serde(default)]
    pub layout: String,
    /// Seed of the run.
    #[serde(default)]
    pub seed: u64,
    /// Throughput of the run.
    #[serde(default)]
    pub throughput: u64,
    /// Points.
    pub points: Vec<RunPoint>,
    /// Junctions.
    #[serde(default)]
    pub junctions: Vec<RunJunction>,
}

impl RunUse {
    /// Reads a run's JSON and checks that it describes `plant`.
    pub fn load(path: &Path, plant: &Plant) -> Result<RunUse, DrawError> {
        let file = path.display().to_string();
        let text = crate::model::ronfile::read_text(path).map_err(|reason| DrawError::Io {
            file: file.clone(),
            reason,
        })?;
        let r: RunUse = serde_json::from_str(&text).map_err(|reason| DrawError::Json {
            file: file.clone(),
            reason,
        })?;
        let known = PointId::all(plant.points.len())
            .filter(|&p| r.points.iter().any(|x| x.name == plant.point_name(p)))
            .count();
        if known == 0 {
            return Err(DrawError::NoMatch {
                file,
                n: r.points.len(),
                layout: plant.name.clone(),
            });
        }
        Ok(r)
    }
}

/// A racetrack: two vertical straights joined by semicircles.
#[derive(Debug, Clone, Copy)]
struct Track {
    cx: f64,
    cy: f64,
    half: f64,
    r: f64,
}

impl Track {
    fn perimeter(&self) -> f64 {
        4.0 * self.half + 2.0 * std::f64::consts::PI * self.r
    }

    /// Point and outward unit normal at fraction `u` of the perimeter,
    /// clockwise on screen from the top of the right straight.
    fn at(&self, u: f64) -> ((f64, f64), (f64, f64)) {
        let p = self.perimeter();
        let mut d = u.rem_euclid(1.0) * p;
        let ls = 2.0 * self.half;
        let arc = std::f64::consts::PI * self.r;
        if d < ls {
            return ((self.cx + self.r, self.cy - self.half + d), (1.0, 0.0));
        }
        d -= ls;
        if d < arc {
            let th = d / self.r;
            let (c, s) = (th.cos(), th.sin());
            return (
                (self.cx + self.r * c, self.cy + self.half + self.r * s),
                (c, s),
            );
        }
        d -= arc;
        if d < ls {
            return ((self.cx - self.r, self.cy + self.half - d), (-1.0, 0.0));
        }
        d -= ls;
        let th = std::f64::consts::PI + d / self.r;
        let (c, s) = (th.cos(), th.sin());
        (
            (self.cx + self.r * c, self.cy - self.half + self.r * s),
            (c, s),
        )
    }

    fn path(&self) -> String {
        let [x0, x1, y0, y1, r] = [
            self.cx - self.r,
            self.cx + self.r,
            self.cy - self.half,
            self.cy + self.half,
            self.r,
        ]
        .map(|x| num(x, 1));
        format!(
            "M{x1} {y0} L{x1} {y1} A{r} {r} 0 0 1 {x0} {y1} L{x0} {y0} A{r} {r} 0 0 1 {x1} {y0} Z"
        )
    }
}

const ROT_STEPS: usize = 24;

/// Rotation (fraction of a lap) of each loop that keeps connectors short.
fn rotations(plant: &Plant, tracks: &[Track], frac: &[f64]) -> Vec<f64> {
    let nl = tracks.len();
    let conns: Vec<(usize, f64, usize, f64)> = plant
        .junctions
        .iter()
        .map(|j| {
            let c = &plant.segments[j.seg_cross];
            (
                plant.nodes[c.from].loop_id.index(),
                frac[c.from.index()],
                plant.nodes[c.to].loop_id.index(),
                frac[c.to.index()],
            )
        })
        .collect();
    let cost = |rot: &[usize]| -> f64 {
        conns
            .iter()
            .map(|&(la, ua, lb, ub)| {
                let (pa, _) = tracks[la].at(ua + rot[la] as f64 / ROT_STEPS as f64);
                let (pb, _) = tracks[lb].at(ub + rot[lb] as f64 / ROT_STEPS as f64);
                (pa.0 - pb.0).powi(2) + (pa.1 - pb.1).powi(2)
            })
            .sum()
    };
    let mut best = vec![0usize; nl];
    if conns.is_empty() {
        return vec![0.0; nl];
    }
    if nl <= 3 {
        let total = ROT_STEPS.pow(nl as u32);
        let mut best_c = f64::INFINITY;
        for code in 0..total {
            let mut rot = vec![0usize; nl];
            let mut c = code;
            for r in rot.iter_mut() {
                *r = c % ROT_STEPS;
                c /= ROT_STEPS;
            }
            let v = cost(&rot);
            if v < best_c - 1e-9 {
                best_c = v;
                best = rot;
            }
        }
    } else {
        // Coordinate descent: good enough for a drawing.
        for _ in 0..6 {
            for l in 0..nl {
                let mut bc = f64::INFINITY;
                let mut br = best[l];
                for r in 0..ROT_STEPS {
                    best[l] = r;
                    let v = cost(&best);
                    if v < bc - 1e-9 {
                        bc = v;
                        br = r;
                    }
                }
                best[l] = br;
            }
        }
    }
    best.iter().map(|&r| r as f64 / ROT_STEPS as f64).collect()
}

fn kind_fill(kind: Option<PointKind>) -> &'static str {
    match kind {
        Some(PointKind::Incoming) => "#1b9e77",
        Some(PointKind::Storage) => "#4477aa",
        Some(PointKind::Outgoing) => "#d95f02",
        None => "#444444",
    }
}

fn marker(s: &mut Svg, x: f64, y: f64, role: &str, fill: &str, title: &str) {
    s.open_group(title);
    let st = "stroke=\"#222\" stroke-width=\"1\"";
    match role {
        "incoming" => s.polygon(
            &[(x, y - 8.0), (x + 7.5, y + 5.5), (x - 7.5, y + 5.5)],
            &format!("fill=\"{fill}\" {st}"),
        ),
        "storage" => s.rect(
            x - 6.0,
            y - 6.0,
            12.0,
            12.0,
            &format!("fill=\"{fill}\" {st}"),
        ),
        "outgoing" => s.circle(x, y, 7.0, &format!("fill=\"{fill}\" {st}")),
        "junction" => s.polygon(
            &[(x, y - 8.0), (x + 8.0, y), (x, y + 8.0), (x - 8.0, y)],
            &format!("fill=\"{fill}\" {st}"),
        ),
        _ => s.circle(
            x,
            y,
            4.5,
            "fill=\"#ffffff\" stroke=\"#222\" stroke-width=\"1.5\"",
        ),
    }
    s.close_group();
}

/// An arrowhead ending just short of `to`, pointing from `from`.
fn arrowhead(s: &mut Svg, from: (f64, f64), to: (f64, f64)) {
    let (dx, dy) = (to.0 - from.0, to.1 - from.1);
    let dl = (dx * dx + dy * dy).sqrt().max(1e-9);
    let (ux, uy) = (dx / dl, dy / dl);
    let tip = (to.0 - ux * 5.0, to.1 - uy * 5.0);
    s.polygon(
        &[
            tip,
            (tip.0 - ux * 11.0 - uy * 5.5, tip.1 - uy * 11.0 + ux * 5.5),
            (tip.0 - ux * 11.0 + uy * 5.5, tip.1 - uy * 11.0 - ux * 5.5),
        ],
        "fill=\"#7b3294\"",
    );
}

/// Whether the segment a-b meets the axis-aligned box lo-hi (sampled: the
/// drawing only needs to know whether a straight connector would cross a
/// loop).
fn segment_meets_box(a: (f64, f64), b: (f64, f64), lo: (f64, f64), hi: (f64, f64)) -> bool {
    (0..=64).any(|i| {
        let t = i as f64 / 64.0;
        let (x, y) = (a.0 + (b.0 - a.0) * t, a.1 + (b.1 - a.1) * t);
        x >= lo.0 && x <= hi.0 && y >= lo.1 && y <= hi.1
    })
}

/// How a connector is drawn.
#[derive(Debug, Clone, Copy)]
pub enum ConnectorPath {
    /// Between loops side by side: a cubic curve from the junction to the
    /// merge with control points `c0`, `c1`.
    Curve {
        /// The junction.
        from: (f64, f64),
        /// First control point.
        c0: (f64, f64),
        /// Second control point.
        c1: (f64, f64),
        /// The merge.
        to: (f64, f64),
    },
    /// One that would cross other loops (a ring's closing connector, or any
    /// between loops further apart) goes around them: out of its loop's
    /// slot, along a lane below the rows, and back up to the merge.
    Around {
        /// The polyline, junction to merge.
        pts: [(f64, f64); 8],
        /// The lane's height.
        lane_y: f64,
    },
}

impl ConnectorPath {
    /// Where its label goes.
    fn label_at(&self) -> (f64, f64) {
        match *self {
            ConnectorPath::Curve { from, c0, c1, to } => (
                0.125 * from.0 + 0.375 * c0.0 + 0.375 * c1.0 + 0.125 * to.0,
                0.125 * from.1 + 0.375 * c0.1 + 0.375 * c1.1 + 0.125 * to.1,
            ),
            ConnectorPath::Around { pts, lane_y } => (0.5 * (pts[3].0 + pts[4].0), lane_y),
        }
    }

    /// The path as a polyline (curves sampled), junction to merge.
    pub fn polyline(&self) -> Vec<(f64, f64)> {
        match *self {
            ConnectorPath::Curve { from, c0, c1, to } => (0..=32)
                .map(|i| {
                    let t = i as f64 / 32.0;
                    let (a, b, c, d) = (
                        (1.0 - t).powi(3),
                        3.0 * (1.0 - t).powi(2) * t,
                        3.0 * (1.0 - t) * t * t,
                        t.powi(3),
                    );
                    (
                        a * from.0 + b * c0.0 + c * c1.0 + d * to.0,
                        a * from.1 + b * c0.1 + c * c1.1 + d * to.1,
                    )
                })
                .collect(),
            ConnectorPath::Around { pts, .. } => pts.to_vec(),
        }
    }
}

/// The plant's drawing: where every loop, node and connector goes. One
/// function ([`geometry`]) computes it for both the SVG drawing and the
/// browser replay, so the two show the same plant.
#[derive(Debug, Clone)]
pub struct Geometry {
    /// Canvas width before any widening for the title.
    pub width: f64,
    /// Canvas height.
    pub height: f64,
    slot_w: f64,
    tracks: Vec<Track>,
    /// Each node's fraction of its loop, from the layout.
    frac: Vec<f64>,
    /// Each loop's rotation (fraction of a lap).
    rot: Vec<f64>,
    /// Each node's position and outward unit normal.
    pub nodes: Vec<((f64, f64), (f64, f64))>,
    /// Each junction's connector.
    pub connectors: Vec<ConnectorPath>,
}

/// Lays the plant out: racetracks in rows, rotated to keep connectors
/// short, connectors as curves or lanes around the loops between.
pub fn geometry(plant: &Plant) -> Geometry {
    let nl = plant.loops.len().max(1);
    let per_row = nl.min(4);
    let rows = nl.div_ceil(per_row);
    let max_len = plant.loops.iter().map(|l| l.length).fold(1.0, f64::max);
    // Perimeter of the longest loop in pixels.
    let pmax = 760.0;
    let radius = 62.0;
    let slot_w = 2.0 * radius + 230.0;
    let slot_h = (pmax - 2.0 * std::f64::consts::PI * radius) / 2.0 + 2.0 * radius + 150.0;
    let top = 96.0;
    let width = per_row as f64 * slot_w + 40.0;
    let height = top + rows as f64 * slot_h + 40.0;
    let tracks: Vec<Track> = plant
        .loops
        .iter()
        .enumerate()
        .map(|(i, l)| {
            let p = pmax * l.length / max_len;
            let half = ((p - 2.0 * std::f64::consts::PI * radius) / 4.0).max(10.0);
            Track {
                cx: 20.0 + slot_w * ((i % per_row) as f64 + 0.5),
                cy: top + slot_h * ((i / per_row) as f64 + 0.5) - 10.0,
                half,
                r: radius,
            }
        })
        .collect();
    let layout: &Layout = &plant.layout;
    let mut frac = vec![0.0; plant.nodes.len()];
    let mut idx = 0;
    for lp in &layout.loops {
        for n in &lp.nodes {
            frac[idx] = n.at / lp.length;
            idx += 1;
        }
    }
    let rot = rotations(plant, &tracks, &frac);
    let nodes = (0..plant.nodes.len())
        .map(|n| {
            let l = plant.nodes[n].loop_id.index();
            tracks[l].at(frac[n] + rot[l])
        })
        .collect();
    let mut g = Geometry {
        width,
        height,
        slot_w,
        tracks,
        frac,
        rot,
        nodes,
        connectors: Vec::new(),
    };
    g.connectors = connector_paths(plant, &g);
    g
}

fn connector_paths(plant: &Plant, g: &Geometry) -> Vec<ConnectorPath> {
    let mut lanes = 0;
    let mut out = Vec::with_capacity(plant.junctions.len());
    for j in &plant.junctions {
        let c = &plant.segments[j.seg_cross];
        let ((x0, y0), (n0x, n0y)) = g.nodes[c.from.index()];
        let ((x1, y1), (n1x, n1y)) = g.nodes[c.to.index()];
        let (la, lb) = (
            plant.nodes[c.from].loop_id.index(),
            plant.nodes[c.to].loop_id.index(),
        );
        let crosses = g.tracks.iter().enumerate().any(|(l, t)| {
            l != la
                && l != lb
                && segment_meets_box(
                    (x0, y0),
                    (x1, y1),
                    (t.cx - t.r - 16.0, t.cy - t.half - t.r - 16.0),
                    (t.cx + t.r + 16.0, t.cy + t.half + t.r + 16.0),
                )
        });
        if crosses {
            let lane_y = g
                .tracks
                .iter()
                .map(|t| t.cy + t.half + t.r)
                .fold(f64::MIN, f64::max)
                + 34.0
                + 9.0 * lanes as f64;
            lanes += 1;
            let slot_w = g.slot_w;
            // The gap beside each loop's slot on the side the node faces.
            let edge = |t: &Track, x: f64| {
                if x < t.cx {
                    t.cx - slot_w / 2.0 + 12.0
                } else {
                    t.cx + slot_w / 2.0 - 12.0
                }
            };
            let p1 = (x0 + n0x * 18.0, y0 + n0y * 18.0);
            let p4 = (x1 + n1x * 18.0, y1 + n1y * 18.0);
            let (e0, e1) = (edge(&g.tracks[la], p1.0), edge(&g.tracks[lb], p4.0));
            let pts = [
                (x0, y0),
                p1,
                (e0, p1.1),
                (e0, lane_y),
                (e1, lane_y),
                (e1, p4.1),
                p4,
                (x1, y1),
            ];
            out.push(ConnectorPath::Around { pts, lane_y });
            continue;
        }
        let dist = ((x1 - x0).powi(2) + (y1 - y0).powi(2)).sqrt();
        let k = (dist * 0.45).clamp(30.0, 160.0);
        let (c0, c1) = ((x0 + n0x * k, y0 + n0y * k), (x1 + n1x * k, y1 + n1y * k));
        out.push(ConnectorPath::Curve {
            from: (x0, y0),
            c0,
            c1,
            to: (x1, y1),
        });
    }
    out
}

impl Geometry {
    /// Segment `s`'s path as a polyline from its start to its end: along its
    /// loop's racetrack (clockwise), or its connector's path.
    pub fn segment_path(&self, plant: &Plant, s: usize) -> Vec<(f64, f64)> {
        let seg = &plant.segments[s];
        if seg.is_connector() {
            return self.connectors[seg.connector_of.index()].polyline();
        }
        let l = seg.loop_id.index();
        let (a, b) = (self.frac[seg.from.index()], self.frac[seg.to.index()]);
        // The segment into a loop's first node wraps past the lap's end.
        let b = if b <= a { b + 1.0 } else { b };
        let t = &self.tracks[l];
        let n = (((b - a) * t.perimeter() / 4.0).ceil() as usize).max(2);
        (0..=n)
            .map(|i| t.at(a + (b - a) * i as f64 / n as f64 + self.rot[l]).0)
            .collect()
    }
}

/// Draws the plant. With `run`, storage, incoming and outgoing points are
/// filled by their busy fraction in that run (colour ramp) and labelled
/// with it, and connectors show their mean load.
pub fn layout_svg(plant: &Plant, run: Option<&RunUse>) -> String {
    let g = geometry(plant);
    let mut s = Svg::new(g.width, g.height);
    draw_header(&mut s, plant, run);
    draw_loops(&mut s, plant, &g);
    // Connectors under the node markers.
    let conn_use: HashMap<&str, &RunJunction> = run
        .map(|r| r.junctions.iter().map(|j| (j.name.as_str(), j)).collect())
        .unwrap_or_default();
    for (j, path) in plant.junctions.iter().zip(&g.connectors) {
        let c = &plant.segments[j.seg_cross];
        let jname = &plant.nodes[j.node].name;
        let label = match conn_use.get(jname.as_str()) {
            Some(u) => format!("cap {}, avg {:.1}", c.cap, u.mean_connector),
            None => format!("cap {}", c.cap),
        };
        draw_connector(&mut s, path, &label);
    }
    let busy: HashMap<&str, &RunPoint> = run
        .map(|r| r.points.iter().map(|p| (p.name.as_str(), p)).collect())
        .unwrap_or_default();
    for (n, info) in plant.nodes.iter().enumerate() {
        draw_node(
            &mut s,
            plant,
            n,
            g.nodes[n],
            busy.get(info.name.as_str()).copied(),
        );
    }
    s.finish()
}

fn draw_header(s: &mut Svg, plant: &Plant, run: Option<&RunUse>) {
    let title = format!(
        "Layout {}: {} loops, {} incoming, {} storage, {} outgoing points, {} connectors; {} pallets",
        plant.name,
        plant.loops.len(),
        plant.incoming.len(),
        plant.storages.len(),
        plant.outgoing.len(),
        plant.junctions.len(),
        plant.pallets
    );
    let subtitle = match run {
        Some(r) => format!(
            "points coloured by busy share in run of seed {} (throughput {}); connector labels: cap and mean pallets on it",
            r.seed, r.throughput
        ),
        None => "one-way loops, clockwise; connectors run from a junction (diamond) to a merge (ring) on another loop".to_string(),
    };
    s.text_attrs(
        14.0,
        24.0,
        17.0,
        Anchor::Start,
        &title,
        "font-weight=\"bold\"",
    );
    s.text(14.0, 44.0, 12.0, Anchor::Start, &subtitle);
    // Legend of shapes.
    let mut lx = 14.0;
    for (role, word, kind) in [
        ("incoming", "incoming", Some(PointKind::Incoming)),
        ("storage", "storage", Some(PointKind::Storage)),
        ("outgoing", "outgoing", Some(PointKind::Outgoing)),
        ("junction", "junction", None),
        ("merge", "merge", None),
    ] {
        marker(s, lx + 8.0, 68.0, role, kind_fill(kind), word);
        s.text(lx + 20.0, 72.0, 12.0, Anchor::Start, word);
        lx += 30.0 + 7.0 * word.len() as f64 + 10.0;
    }
    if run.is_some() {
        ramp_legend(s, lx + 30.0, 64.0, 200.0, "0 %", "100 %", "busy share");
    }
}

fn draw_loops(s: &mut Svg, plant: &Plant, g: &Geometry) {
    for (l, t) in g.tracks.iter().enumerate() {
        let lp = &plant.loops[l];
        s.path(
            &t.path(),
            "fill=\"none\" stroke=\"#c8c8c8\" stroke-width=\"9\"",
        );
        s.path(
            &t.path(),
            "fill=\"none\" stroke=\"#8a8a8a\" stroke-width=\"1\"",
        );
        // Direction chevrons between nodes.
        for k in 0..12 {
            let u = (k as f64 + 0.5) / 12.0;
            let ((x, y), (nx, ny)) = t.at(u);
            // Clockwise on screen: the tangent is the normal turned by +90 degrees.
            let (tx, ty) = (-ny, nx);
            let a = (x + tx * 4.0, y + ty * 4.0);
            let b = (x - tx * 3.0 + nx * 3.5, y - ty * 3.0 + ny * 3.5);
            let c = (x - tx * 3.0 - nx * 3.5, y - ty * 3.0 - ny * 3.5);
            s.polyline(&[b, a, c], "stroke=\"#666\" stroke-width=\"1.3\"");
        }
        let cap: u32 = lp.segments.iter().map(|&x| plant.segments[x].cap).sum();
        s.text_attrs(
            t.cx,
            t.cy - 6.0,
            18.0,
            Anchor::Middle,
            &lp.name,
            "font-weight=\"bold\"",
        );
        s.text(
            t.cx,
            t.cy + 12.0,
            11.0,
            Anchor::Middle,
            &format!("{} m", num(lp.length, 1)),
        );
        s.text(
            t.cx,
            t.cy + 26.0,
            11.0,
            Anchor::Middle,
            &format!("holds {cap}"),
        );
    }
}

fn draw_connector(s: &mut Svg, path: &ConnectorPath, label: &str) {
    let (mx, my) = path.label_at();
    match *path {
        ConnectorPath::Around { pts, lane_y } => {
            s.polyline(
                &pts,
                "stroke=\"#7b3294\" stroke-width=\"3\" stroke-opacity=\"0.85\" stroke-linejoin=\"round\"",
            );
            arrowhead(s, pts[6], pts[7]);
            s.rect(
                mx - 34.0,
                lane_y - 10.0,
                68.0,
                14.0,
                "fill=\"#ffffff\" fill-opacity=\"0.85\"",
            );
            s.text_attrs(
                mx,
                lane_y + 1.0,
                10.0,
                Anchor::Middle,
                label,
                "fill=\"#5e2475\"",
            );
        }
        ConnectorPath::Curve { from, c0, c1, to } => {
            s.path(
                &format!(
                    "M{} {} C{} {} {} {} {} {}",
                    num(from.0, 1),
                    num(from.1, 1),
                    num(c0.0, 1),
                    num(c0.1, 1),
                    num(c1.0, 1),
                    num(c1.1, 1),
                    num(to.0, 1),
                    num(to.1, 1)
                ),
                "fill=\"none\" stroke=\"#7b3294\" stroke-width=\"3\" stroke-opacity=\"0.85\"",
            );
            // Arrowhead at the merge, along the curve's end tangent.
            arrowhead(s, c1, to);
            s.rect(
                mx - 34.0,
                my - 10.0,
                68.0,
                14.0,
                "fill=\"#ffffff\" fill-opacity=\"0.85\"",
            );
            s.text_attrs(
                mx,
                my + 1.0,
                10.0,
                Anchor::Middle,
                label,
                "fill=\"#5e2475\"",
            );
        }
    }
}

/// A node's drawing role ("incoming", "storage", "outgoing", "junction" or
/// "merge") and its point kind.
pub fn node_role(plant: &Plant, n: usize) -> (&'static str, Option<PointKind>) {
    match plant.nodes[n].role {
        NodeRole::Point(p) => {
            let k = plant.points[p].kind;
            (
                match k {
                    PointKind::Incoming => "incoming",
                    PointKind::Storage => "storage",
                    PointKind::Outgoing => "outgoing",
                },
                Some(k),
            )
        }
        NodeRole::Junction(_) => ("junction", None),
        NodeRole::Merge(_) => ("merge", None),
    }
}

type Placed = ((f64, f64), (f64, f64));

fn draw_node(s: &mut Svg, plant: &Plant, n: usize, at: Placed, used: Option<&RunPoint>) {
    let info = &plant.nodes[n];
    let ((x, y), (nx, ny)) = at;
    let (role, kind) = node_role(plant, n);
    let fill = match (used, kind) {
        (Some(u), Some(_)) => ramp(u.busy),
        _ => kind_fill(kind).to_string(),
    };
    let title = match used {
        Some(u) => format!(
            "{} ({role}): busy {:.1} %, blocked {:.1} %, starved {:.1} %",
            info.name,
            u.busy * 100.0,
            u.blocked * 100.0,
            u.starved * 100.0
        ),
        None => format!("{} ({role})", info.name),
    };
    marker(s, x, y, role, &fill, &title);
    // Connectors leave junctions and merges outwards, so their labels
    // go inside the loop.
    let (nx, ny) = if kind.is_none() { (-nx, -ny) } else { (nx, ny) };
    let (lx, ly) = (x + nx * 14.0, y + ny * 14.0 + 4.0);
    let anchor = if nx > 0.35 {
        Anchor::Start
    } else if nx < -0.35 {
        Anchor::End
    } else {
        Anchor::Middle
    };
    let text = match (used, kind) {
        (Some(u), Some(_)) => format!("{} {:.0}%", info.name, u.busy * 100.0),
        _ => info.name.clone(),
    };
    s.text_attrs(
        lx,
        ly,
        11.0,
        anchor,
        &text,
        if kind.is_none() {
            "fill=\"#333\" font-style=\"italic\""
        } else {
            ""
        },
    );
}
