//! Parameter sweeps: a grid of layout variants, each evaluated under one or
//! more policies on the same seeds.
//!
//! A sweep is given as `--set PATH=VALUES` options. `PATH` names a layout
//! parameter ([`PATHS`] lists them; `docs/what-if.md` explains each), `VALUES`
//! is a comma-separated list whose items are numbers or inclusive ranges
//! `a..b` (step 1) and `a..b:step`. Several `--set` make the full grid (the
//! first one varies slowest). Settings are applied to a copy of the base
//! layout in the order given, multiplying scales (`demand_scale`,
//! `arrival_scale`) last, so they scale whatever the other settings left.
//!
//! Every grid point runs on the same seeds (common random numbers): the
//! difference between two points on one seed comes from the parameter, not
//! from different arrivals, so paired comparisons between points are sharp.
//! A grid point whose layout fails validation (say, more pallets than the
//! loops hold) is reported and skipped; the sweep fails only if every point
//! is invalid.

use crate::model::layout::{capacity, Layout, LayoutError, NodeKind};
use crate::model::plant::Plant;
use crate::registry::PolicySpec;
use crate::registry::RegistryError;
use crate::render::svg::num;
use crate::study::eval::{run_matrix, summarize, Contender, Summary};
use crate::study::stats::{paired, Paired};
use indicatif::ProgressBar;
use rayon::prelude::*;
use serde::Serialize;
use std::fmt::Write as _;
use std::path::Path;
use std::sync::Arc;

/// Most values one `--set` may produce.
pub const MAX_VALUES: usize = 10_000;
/// Most grid points a sweep may have.
pub const MAX_POINTS: usize = 100_000;

/// Every parameter path, with what it changes. Paths with `[NAME]` take a
/// connector's junction name (or its 0-based index) or a node name.
pub const PATHS: &[(&str, &str)] = &[
    ("pallets", "pallets in the plant (whole number)"),
    ("horizon_s", "episode length, seconds"),
    ("demand_scale", "multiplies orders.per_hour"),
    (
        "arrival_scale",
        "multiplies every incoming point's goods rate (defaults and per-node overrides)",
    ),
    ("orders.per_hour", "shipping orders per hour, whole plant"),
    (
        "conveyor.speed",
        "belt speed of every loop, m/s (per-loop overrides included)",
    ),
    ("conveyor.pitch", "pallet pitch, m"),
    ("incoming.buffer", "buffer of every incoming point (whole number)"),
    ("incoming.process_s", "loading time of every incoming point, s"),
    (
        "incoming.arrivals_per_hour",
        "goods per hour at every incoming point",
    ),
    ("storage.buffer", "buffer of every storage point (whole number)"),
    (
        "storage.process_s",
        "put-away/retrieval time of every storage point, s",
    ),
    (
        "storage.initial_stock",
        "initial stock of every storage point (whole number)",
    ),
    ("outgoing.buffer", "buffer of every outgoing point (whole number)"),
    ("outgoing.process_s", "unloading time of every outgoing point, s"),
    ("junction.process_s", "service time of every junction, s"),
    ("connector.cap", "pallet limit of every connector (whole number)"),
    ("connector.speed", "speed of every connector, m/s"),
    ("connector.length", "length of every connector, m"),
    (
        "connector[J].cap, connector[J].speed, connector[J].length",
        "one connector, named by its junction (e.g. connector[J12].cap) or index",
    ),
    (
        "node[N].buffer, node[N].process_s, node[N].stock, node[N].arrivals_per_hour, node[N].demand_weight",
        "one node's override (e.g. node[S3].buffer)",
    ),
];

/// Why a sweep could not be set up or run.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum SweepError {
    /// A `--set` without `=`.
    #[error("--set \"{spec}\": expected PATH=VALUES, e.g. pallets=300..700:50 or demand_scale=0.8,1.0,1.2")]
    NoEquals {
        /// The option as given.
        spec: String,
    },
    /// A path that names no parameter.
    #[error("--set \"{spec}\": unknown parameter \"{path}\"{hint}; valid parameters:\n{valid}")]
    UnknownPath {
        /// The option as given.
        spec: String,
        /// The path part.
        path: String,
        /// Extra detail (unknown connector or node name).
        hint: String,
        /// The list of valid paths, one per line.
        valid: String,
    },
    /// Values that do not parse or do not fit the parameter.
    #[error("--set \"{spec}\": {reason}")]
    BadValues {
        /// The option as given.
        spec: String,
        /// What is wrong.
        reason: String,
    },
    /// The same path in two `--set`.
    #[error("parameter \"{0}\" is set twice; give all its values in one --set")]
    Duplicate(String),
    /// No `--set` at all.
    #[error("nothing to sweep: give at least one --set PATH=VALUES (see `mhs-des sweep --list`)")]
    Empty,
    /// The grid is too large to be meant.
    #[error("the grid has {points} points; at most {MAX_POINTS} are allowed")]
    TooLarge {
        /// Points the grid would have.
        points: u128,
    },
    /// `--x` names no swept parameter.
    #[error("--x \"{x}\" is not one of the swept parameters ({axes})")]
    BadX {
        /// The option.
        x: String,
        /// The swept paths.
        axes: String,
    },
    /// `--reference` names no (valid) grid point.
    #[error("--reference \"{text}\": {reason}")]
    BadReference {
        /// The option.
        text: String,
        /// What is wrong.
        reason: String,
    },
    /// Every grid point's layout is invalid.
    #[error("every grid point is an invalid layout; the first ({point}): {reason}")]
    AllInvalid {
        /// The first point, as `path=value` pairs.
        point: String,
        /// Its layout problems.
        reason: String,
    },
    /// A policy could not be built.
    #[error(transparent)]
    Policy(#[from] RegistryError),
    /// A policy does not fit one grid point's plant.
    #[error("grid point {point}: {reason}; a checkpoint serves only the layout it was trained on (its horizon may differ), so leave it out of --policies here")]
    PointPolicy {
        /// The point, as `path=value` pairs.
        point: String,
        /// Why the policy does not fit (in the message, so not a `source`).
        reason: Box<RegistryError>,
    },
}

/// Fields of a node that can be swept.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum NodeField {
    /// Buffer override.
    Buffer,
    /// Processing time override.
    ProcessS,
    /// Initial stock override.
    Stock,
    /// Goods rate override.
    ArrivalsPerHour,
    /// Share of orders.
    DemandWeight,
}

/// Fields of a connector that can be swept.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ConnField {
    /// Pallet limit.
    Cap,
    /// Speed.
    Speed,
    /// Length.
    Length,
}

/// A resolved parameter path.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Param {
    /// `pallets`.
    Pallets,
    /// `horizon_s`.
    HorizonS,
    /// `demand_scale`.
    DemandScale,
    /// `arrival_scale`.
    ArrivalScale,
    /// `orders.per_hour`.
    OrdersPerHour,
    /// `conveyor.speed`.
    ConveyorSpeed,
    /// `conveyor.pitch`.
    ConveyorPitch,
    /// `incoming.buffer`.
    IncomingBuffer,
    /// `incoming.process_s`.
    IncomingProcessS,
    /// `incoming.arrivals_per_hour`.
    IncomingArrivals,
    /// `storage.buffer`.
    StorageBuffer,
    /// `storage.process_s`.
    StorageProcessS,
    /// `storage.initial_stock`.
    StorageInitialStock,
    /// `outgoing.buffer`.
    OutgoingBuffer,
    /// `outgoing.process_s`.
    OutgoingProcessS,
    /// `junction.process_s`.
    JunctionProcessS,
    /// `connector.*` (None: every connector) or `connector[J].*`.
    Connector(Option<usize>, ConnField),
    /// `node[N].*`: loop index, node index, field.
    Node(usize, usize, NodeField),
}

impl Param {
    /// Resolves `path` against `layout` (for connector and node names).
    /// The error's `hint` is empty for an unknown word, or says which
    /// connector or node name was not found.
    pub fn parse(path: &str, layout: &Layout) -> Result<Param, String> {
        let simple = match path {
            "pallets" => Some(Param::Pallets),
            "horizon_s" => Some(Param::HorizonS),
            "demand_scale" => Some(Param::DemandScale),
            "arrival_scale" => Some(Param::ArrivalScale),
            "orders.per_hour" => Some(Param::OrdersPerHour),
            "conveyor.speed" => Some(Param::ConveyorSpeed),
            "conveyor.pitch" => Some(Param::ConveyorPitch),
            "incoming.buffer" => Some(Param::IncomingBuffer),
            "incoming.process_s" => Some(Param::IncomingProcessS),
            "incoming.arrivals_per_hour" => Some(Param::IncomingArrivals),
            "storage.buffer" => Some(Param::StorageBuffer),
            "storage.process_s" => Some(Param::StorageProcessS),
            "storage.initial_stock" => Some(Param::StorageInitialStock),
            "outgoing.buffer" => Some(Param::OutgoingBuffer),
            "outgoing.process_s" => Some(Param::OutgoingProcessS),
            "junction.process_s" => Some(Param::JunctionProcessS),
            "connector.cap" => Some(Param::Connector(None, ConnField::Cap)),
            "connector.speed" => Some(Param::Connector(None, ConnField::Speed)),
            "connector.length" => Some(Param::Connector(None, ConnField::Length)),
            _ => None,
        };
        if let Some(p) = simple {
            return Ok(p);
        }
        let (head, field) = match path.rsplit_once("].") {
            Some((h, f)) => (h, f),
            None => return Err(String::new()),
        };
        if let Some(name) = head.strip_prefix("connector[") {
            let f = match field {
                "cap" => ConnField::Cap,
                "speed" => ConnField::Speed,
                "length" => ConnField::Length,
                _ => {
                    return Err(format!(
                        " (a connector has cap, speed and length, not \"{field}\")"
                    ))
                }
            };
            let idx = layout
                .connectors
                .iter()
                .position(|c| c.from == name)
                .or_else(|| {
                    name.parse::<usize>()
                        .ok()
                        .filter(|&i| i < layout.connectors.len())
                });
            return match idx {
                Some(i) => Ok(Param::Connector(Some(i), f)),
                None => Err(format!(
                    " (no connector \"{name}\"; connectors leave from: {})",
                    layout
                        .connectors
                        .iter()
                        .map(|c| c.from.as_str())
                        .collect::<Vec<_>>()
                        .join(", ")
                )),
            };
        }
        if let Some(name) = head.strip_prefix("node[") {
            let f = match field {
                "buffer" => NodeField::Buffer,
                "process_s" => NodeField::ProcessS,
                "stock" => NodeField::Stock,
                "arrivals_per_hour" => NodeField::ArrivalsPerHour,
                "demand_weight" => NodeField::DemandWeight,
                _ => {
                    return Err(format!(
                        " (a node has buffer, process_s, stock, arrivals_per_hour and demand_weight, not \"{field}\")"
                    ))
                }
            };
            for (li, lp) in layout.loops.iter().enumerate() {
                if let Some(ni) = lp.nodes.iter().position(|n| n.name == name) {
                    return Ok(Param::Node(li, ni, f));
                }
            }
            return Err(format!(" (no node \"{name}\" in layout {})", layout.name));
        }
        Err(String::new())
    }

    /// Whether the parameter takes whole numbers only.
    pub fn integral(&self) -> bool {
        matches!(
            self,
            Param::Pallets
                | Param::IncomingBuffer
                | Param::StorageBuffer
                | Param::StorageInitialStock
                | Param::OutgoingBuffer
                | Param::Connector(_, ConnField::Cap)
                | Param::Node(_, _, NodeField::Buffer | NodeField::Stock)
        )
    }

    /// Whether the parameter multiplies a layout value instead of setting it.
    pub fn is_scale(&self) -> bool {
        matches!(self, Param::DemandScale | Param::ArrivalScale)
    }

    /// The value `layout` has for this parameter (1 for scales): the
    /// plant-wide default for plant-wide paths, the first connector's for
    /// `connector.*`. None if the layout has no such item.
    pub fn get(&self, layout: &Layout) -> Option<f64> {
        let conn = |i: usize, f: ConnField| {
            layout.connectors.get(i).map(|c| match f {
                ConnField::Cap => c
                    .cap
                    .map(f64::from)
                    .unwrap_or_else(|| f64::from(capacity(c.length, layout.conveyor.pitch))),
                ConnField::Speed => c.speed.unwrap_or(layout.conveyor.speed),
                ConnField::Length => c.length,
            })
        };
        Some(match *self {
            Param::Pallets => f64::from(layout.pallets),
            Param::HorizonS => layout.horizon_s,
            Param::DemandScale | Param::ArrivalScale => 1.0,
            Param::OrdersPerHour => layout.orders.per_hour,
            Param::ConveyorSpeed => layout.conveyor.speed,
            Param::ConveyorPitch => layout.conveyor.pitch,
            Param::IncomingBuffer => f64::from(layout.incoming.buffer),
            Param::IncomingProcessS => layout.incoming.process_s,
            Param::IncomingArrivals => layout.incoming.arrivals_per_hour,
            Param::StorageBuffer => f64::from(layout.storage.buffer),
            Param::StorageProcessS => layout.storage.process_s,
            Param::StorageInitialStock => f64::from(layout.storage.initial_stock),
            Param::OutgoingBuffer => f64::from(layout.outgoing.buffer),
            Param::OutgoingProcessS => layout.outgoing.process_s,
            Param::JunctionProcessS => layout.junction.process_s,
            Param::Connector(which, f) => conn(which.unwrap_or(0), f)?,
            Param::Node(li, ni, f) => {
                let n = layout.loops.get(li)?.nodes.get(ni)?;
                match f {
                    NodeField::Buffer => f64::from(n.buffer.unwrap_or(match n.kind {
                        NodeKind::Incoming => layout.incoming.buffer,
                        NodeKind::Storage => layout.storage.buffer,
                        _ => layout.outgoing.buffer,
                    })),
                    NodeField::ProcessS => n.process_s.unwrap_or(match n.kind {
                        NodeKind::Incoming => layout.incoming.process_s,
                        NodeKind::Storage => layout.storage.process_s,
                        NodeKind::Outgoing => layout.outgoing.process_s,
                        _ => layout.junction.process_s,
                    }),
                    NodeField::Stock => f64::from(n.stock.unwrap_or(layout.storage.initial_stock)),
                    NodeField::ArrivalsPerHour => n
                        .arrivals_per_hour
                        .unwrap_or(layout.incoming.arrivals_per_hour),
                    NodeField::DemandWeight => n.demand_weight.unwrap_or(0.0),
                }
            }
        })
    }

    /// Writes value `v` into `layout`.
    pub fn apply(&self, layout: &mut Layout, v: f64) {
        // Integral values were checked to be whole and within u32 at parse time.
        let u = v as u32;
        let every =
            |layout: &mut Layout, kind: NodeKind, f: &dyn Fn(&mut crate::model::layout::Node)| {
                for lp in &mut layout.loops {
                    for n in lp.nodes.iter_mut().filter(|n| n.kind == kind) {
                        f(n);
                    }
                }
            };
        // A per-node override would silently shadow the plant-wide value, so
        // plant-wide paths rewrite existing overrides too.
        let set_buffer = |n: &mut crate::model::layout::Node| {
            if n.buffer.is_some() {
                n.buffer = Some(u);
            }
        };
        let set_process = |n: &mut crate::model::layout::Node| {
            if n.process_s.is_some() {
                n.process_s = Some(v);
            }
        };
        match *self {
            Param::Pallets => layout.pallets = u,
            Param::HorizonS => layout.horizon_s = v,
            Param::DemandScale => layout.orders.per_hour *= v,
            Param::ArrivalScale => {
                layout.incoming.arrivals_per_hour *= v;
                every(layout, NodeKind::Incoming, &|n| {
                    if let Some(r) = n.arrivals_per_hour.as_mut() {
                        *r *= v;
                    }
                });
            }
            Param::OrdersPerHour => layout.orders.per_hour = v,
            Param::ConveyorSpeed => {
                layout.conveyor.speed = v;
                for lp in &mut layout.loops {
                    if lp.speed.is_some() {
                        lp.speed = Some(v);
                    }
                }
            }
            Param::ConveyorPitch => layout.conveyor.pitch = v,
            Param::IncomingBuffer => {
                layout.incoming.buffer = u;
                every(layout, NodeKind::Incoming, &set_buffer);
            }
            Param::IncomingProcessS => {
                layout.incoming.process_s = v;
                every(layout, NodeKind::Incoming, &set_process);
            }
            Param::IncomingArrivals => {
                layout.incoming.arrivals_per_hour = v;
                every(layout, NodeKind::Incoming, &|n| {
                    if n.arrivals_per_hour.is_some() {
                        n.arrivals_per_hour = Some(v);
                    }
                });
            }
            Param::StorageBuffer => {
                layout.storage.buffer = u;
                every(layout, NodeKind::Storage, &set_buffer);
            }
            Param::StorageProcessS => {
                layout.storage.process_s = v;
                every(layout, NodeKind::Storage, &set_process);
            }
            Param::StorageInitialStock => {
                layout.storage.initial_stock = u;
                every(layout, NodeKind::Storage, &|n| {
                    if n.stock.is_some() {
                        n.stock = Some(u);
                    }
                });
            }
            Param::OutgoingBuffer => {
                layout.outgoing.buffer = u;
                every(layout, NodeKind::Outgoing, &set_buffer);
            }
            Param::OutgoingProcessS => {
                layout.outgoing.process_s = v;
                every(layout, NodeKind::Outgoing, &set_process);
            }
            Param::JunctionProcessS => {
                layout.junction.process_s = v;
                every(layout, NodeKind::Junction, &set_process);
            }
            Param::Connector(which, f) => {
                for (i, c) in layout.connectors.iter_mut().enumerate() {
                    if which.is_some_and(|w| w != i) {
                        continue;
                    }
                    match f {
                        ConnField::Cap => c.cap = Some(u),
                        ConnField::Speed => c.speed = Some(v),
                        ConnField::Length => c.length = v,
                    }
                }
            }
            Param::Node(li, ni, f) => {
                if let Some(n) = layout.loops.get_mut(li).and_then(|l| l.nodes.get_mut(ni)) {
                    match f {
                        NodeField::Buffer => n.buffer = Some(u),
                        NodeField::ProcessS => n.process_s = Some(v),
                        NodeField::Stock => n.stock = Some(u),
                        NodeField::ArrivalsPerHour => n.arrivals_per_hour = Some(v),
                        NodeField::DemandWeight => n.demand_weight = Some(v),
                    }
                }
            }
        }
    }
}

/// The list of valid paths, one per line, for error messages and `--list`.
pub fn paths_help() -> String {
    let w = PATHS
        .iter()
        .map(|(p, _)| p.len())
        .filter(|&l| l < 40)
        .max()
        .unwrap_or(20);
    let mut s = String::new();
    for (p, what) in PATHS {
        if p.len() < 40 {
            let _ = writeln!(s, "  {p:<w$}  {what}");
        } else {
            let _ = writeln!(s, "  {p}\n  {:<w$}  {what}", "");
        }
    }
    s
}

/// Parses a value list: comma-separated numbers and inclusive ranges
/// `a..b` (step 1) or `a..b:step`. Values keep the order given; duplicates
/// are an error.
pub fn parse_values(text: &str) -> Result<Vec<f64>, String> {
    let text = text.trim();
    if text.is_empty() {
        return Err("no values after '='".into());
    }
    let mut out: Vec<f64> = Vec::new();
    for item in text.split(',') {
        let item = item.trim();
        if item.is_empty() {
            return Err(format!("empty item in \"{text}\" (two commas in a row?)"));
        }
        if let Some((a, rest)) = item.split_once("..") {
            let (b, step) = match rest.split_once(':') {
                Some((b, s)) => (b, Some(s)),
                None => (rest, None),
            };
            let a = number(a, item)?;
            let b = number(b, item)?;
            let step = match step {
                Some(s) => number(s, item)?,
                None => 1.0,
            };
            if step <= 0.0 {
                return Err(format!("range \"{item}\": the step must be > 0"));
            }
            if a > b {
                return Err(format!(
                    "range \"{item}\": start {} is after end {} (ranges go upwards)",
                    num(a, 9),
                    num(b, 9)
                ));
            }
            // A little slack so that 0.8..1.2:0.1 includes 1.2 despite
            // binary fractions.
            let n = ((b - a) / step + 1e-9).floor() + 1.0;
            if n > MAX_VALUES as f64 {
                return Err(format!(
                    "range \"{item}\" has {n} values; at most {MAX_VALUES} are allowed"
                ));
            }
            for i in 0..n as usize {
                out.push(round9(a + i as f64 * step));
            }
        } else {
            out.push(number(item, item)?);
        }
        if out.len() > MAX_VALUES {
            return Err(format!("more than {MAX_VALUES} values"));
        }
    }
    for (i, x) in out.iter().enumerate() {
        if out[..i].contains(x) {
            return Err(format!("value {} appears twice", num(*x, 9)));
        }
    }
    Ok(out)
}

fn round9(x: f64) -> f64 {
    let r = (x * 1e9).round() / 1e9;
    if r == 0.0 {
        0.0
    } else {
        r
    }
}

fn number(s: &str, item: &str) -> Result<f64, String> {
    let s = s.trim();
    match s.parse::<f64>() {
        Ok(x) if x.is_finite() => Ok(x),
        _ => Err(format!(
            "\"{s}\" in \"{item}\" is not a number (values look like 500, 0.8, 4..10 or 300..700:50)"
        )),
    }
}

/// One swept parameter.
#[derive(Debug, Clone, PartialEq)]
pub struct Axis {
    /// The path as given.
    pub path: String,
    /// What it changes.
    pub param: Param,
    /// Its values, in the order given.
    pub values: Vec<f64>,
}

impl Axis {
    /// Parses one `PATH=VALUES` option against the base layout.
    pub fn parse(spec: &str, base: &Layout) -> Result<Axis, SweepError> {
        let (path, values) = spec.split_once('=').ok_or_else(|| SweepError::NoEquals {
            spec: spec.to_string(),
        })?;
        let path = path.trim();
        let param = Param::parse(path, base).map_err(|hint| SweepError::UnknownPath {
            spec: spec.to_string(),
            path: path.to_string(),
            hint,
            valid: paths_help(),
        })?;
        let bad = |reason: String| SweepError::BadValues {
            spec: spec.to_string(),
            reason,
        };
        let values = parse_values(values).map_err(bad)?;
        if param.integral() {
            if let Some(x) = values
                .iter()
                .find(|x| x.fract() != 0.0 || **x < 0.0 || **x > u32::MAX as f64)
            {
                return Err(bad(format!(
                    "{path} takes whole numbers >= 0, got {}",
                    num(*x, 9)
                )));
            }
        } else if let Some(x) = values.iter().find(|x| **x < 0.0) {
            return Err(bad(format!(
                "{path} cannot be negative, got {}",
                num(*x, 9)
            )));
        }
        Ok(Axis {
            path: path.to_string(),
            param,
            values,
        })
    }
}

/// The full grid of several axes (first axis varies slowest).
#[derive(Debug, Clone, PartialEq)]
pub struct Grid {
    /// The axes, in `--set` order.
    pub axes: Vec<Axis>,
}

impl Grid {
    /// Parses every `--set` option against the base layout.
    pub fn parse<S: AsRef<str>>(specs: &[S], base: &Layout) -> Result<Grid, SweepError> {
        if specs.is_empty() {
            return Err(SweepError::Empty);
        }
        let mut axes: Vec<Axis> = Vec::new();
        for s in specs {
            let a = Axis::parse(s.as_ref(), base)?;
            if axes.iter().any(|b| b.param == a.param) {
                return Err(SweepError::Duplicate(a.path));
            }
            axes.push(a);
        }
        let points: u128 = axes.iter().map(|a| a.values.len() as u128).product();
        if points > MAX_POINTS as u128 {
            return Err(SweepError::TooLarge { points });
        }
        Ok(Grid { axes })
    }

    /// Number of grid points.
    pub fn len(&self) -> usize {
        self.axes.iter().map(|a| a.values.len()).product()
    }

    /// Whether the grid has no points.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The axis values of point `i` (mixed radix, last axis fastest).
    pub fn point(&self, mut i: usize) -> Vec<f64> {
        let mut v = vec![0.0; self.axes.len()];
        for (k, a) in self.axes.iter().enumerate().rev() {
            let n = a.values.len();
            v[k] = a.values[i % n];
            i /= n;
        }
        v
    }

    /// The base layout with `values` (one per axis) applied: plain settings
    /// in axis order, then scales.
    pub fn layout_at(&self, base: &Layout, values: &[f64]) -> Layout {
        let mut l = base.clone();
        for scales in [false, true] {
            for (a, &v) in self.axes.iter().zip(values) {
                if a.param.is_scale() == scales {
                    a.param.apply(&mut l, v);
                }
            }
        }
        l
    }

    /// `path=value` pairs of a point, for labels.
    pub fn label(&self, values: &[f64]) -> String {
        self.axes
            .iter()
            .zip(values)
            .map(|(a, v)| format!("{}={}", a.path, num(*v, 9)))
            .collect::<Vec<_>>()
            .join(" ")
    }

    /// Index of the grid point with exactly these values.
    pub fn find(&self, values: &[f64]) -> Option<usize> {
        (0..self.len()).find(|&i| self.point(i) == values)
    }

    /// Index of the grid point that is the base layout itself (every axis at
    /// the base's value, scales at 1), if the grid has it.
    pub fn base_point(&self, base: &Layout) -> Option<usize> {
        let v: Option<Vec<f64>> = self.axes.iter().map(|a| a.param.get(base)).collect();
        self.find(&v?)
    }

    /// Parses a reference point given as `path=value,path=value` (every
    /// swept path once).
    pub fn parse_point(&self, text: &str) -> Result<usize, SweepError> {
        let bad = |reason: String| SweepError::BadReference {
            text: text.to_string(),
            reason,
        };
        let mut values: Vec<Option<f64>> = vec![None; self.axes.len()];
        for item in text.split(',') {
            let (p, v) = item
                .split_once('=')
                .ok_or_else(|| bad(format!("\"{item}\" is not PATH=VALUE")))?;
            let k = self
                .axes
                .iter()
                .position(|a| a.path == p.trim())
                .ok_or_else(|| bad(format!("\"{}\" is not a swept parameter", p.trim())))?;
            let x = v
                .trim()
                .parse::<f64>()
                .map_err(|_| bad(format!("\"{}\" is not a number", v.trim())))?;
            values[k] = Some(x);
        }
        let values: Vec<f64> = values
            .iter()
            .zip(&self.axes)
            .map(|(v, a)| v.ok_or_else(|| bad(format!("no value for {}", a.path))))
            .collect::<Result<_, _>>()?;
        self.find(&values)
            .ok_or_else(|| bad("no grid point has these values".into()))
    }

    /// Index of the axis named `path`.
    pub fn axis_index(&self, path: &str) -> Result<usize, SweepError> {
        self.axes
            .iter()
            .position(|a| a.path == path)
            .ok_or_else(|| SweepError::BadX {
                x: path.to_string(),
                axes: self
                    .axes
                    .iter()
                    .map(|a| a.path.as_str())
                    .collect::<Vec<_>>()
                    .join(", "),
            })
    }
}

/// One policy's results at one grid point.
#[derive(Debug, Clone, Serialize)]
pub struct PolicyResult {
    /// Five-number summary, mean and 95 % interval, paired comparison with
    /// the baseline policy at the same point, gridlocks, mean overrides and
    /// recirculations.
    #[serde(flatten)]
    pub summary: Summary,
    /// Paired comparison with the same policy at the reference point (None
    /// there): per-seed % change from the reference, so the effect of the
    /// parameter alone.
    pub vs_reference: Option<Paired>,
    /// Throughput per seed, in seed order.
    pub throughputs: Vec<u64>,
}

/// One evaluated grid point.
#[derive(Debug, Clone, Serialize)]
pub struct SweepPoint {
    /// Index in the full grid.
    pub index: usize,
    /// One value per axis.
    pub values: Vec<f64>,
    /// One result per policy, in policy order.
    pub results: Vec<PolicyResult>,
}

/// A grid point that was not run.
#[derive(Debug, Clone, Serialize)]
pub struct SkippedPoint {
    /// Index in the full grid.
    pub index: usize,
    /// One value per axis.
    pub values: Vec<f64>,
    /// The layout problems.
    pub reason: String,
}

/// A finished sweep.
#[derive(Debug, Clone, Serialize)]
pub struct Sweep {
    /// Base layout name.
    pub layout: String,
    /// Swept paths, in axis order.
    pub params: Vec<String>,
    /// Policy labels.
    pub policies: Vec<String>,
    /// The baseline policy for paired comparisons at each point.
    pub baseline: String,
    /// Grid index of the reference point for comparisons between points.
    pub reference: usize,
    /// The reference point as `path=value` pairs.
    pub reference_label: String,
    /// Seeds used at every point.
    pub seeds: Vec<u64>,
    /// Grid points that ran, in grid order.
    pub points: Vec<SweepPoint>,
    /// Grid points whose layout is invalid.
    pub skipped: Vec<SkippedPoint>,
}

fn layout_reason(e: &LayoutError) -> String {
    let p = e.problems();
    if p.is_empty() {
        e.to_string()
    } else {
        p.iter()
            .map(|x| x.to_string())
            .collect::<Vec<_>>()
            .join("; ")
    }
}

/// A grid point whose layout compiled.
#[derive(Debug, Clone)]
pub struct CompiledPoint {
    /// Index in the full grid.
    pub index: usize,
    /// One value per axis.
    pub values: Vec<f64>,
    /// The plant.
    pub plant: Arc<Plant>,
}

/// Compiles every grid point: the plants that are valid, and the reasons
/// for those that are not.
pub fn compile_grid(
    base: &Layout,
    file: &str,
    grid: &Grid,
) -> (Vec<CompiledPoint>, Vec<SkippedPoint>) {
    let mut ok = Vec::new();
    let mut skipped = Vec::new();
    for i in 0..grid.len() {
        let values = grid.point(i);
        let layout = grid.layout_at(base, &values);
        match Plant::compile(layout, file) {
            Ok(p) => ok.push(CompiledPoint {
                index: i,
                values,
                plant: Arc::new(p),
            }),
            Err(e) => skipped.push(SkippedPoint {
                index: i,
                values,
                reason: layout_reason(&e),
            }),
        }
    }
    (ok, skipped)
}

/// What to run at every grid point.
#[derive(Debug, Clone, Copy)]
pub struct Plan<'a> {
    /// The policies.
    pub contenders: &'a [Contender],
    /// The seeds (the same at every point).
    pub seeds: &'a [u64],
    /// Index of the contender others are compared with at each point.
    pub baseline: usize,
    /// Grid index of the point others are compared with; None: the base
    /// layout's own point if the grid has it, else the first valid point.
    pub reference: Option<usize>,
}

/// Runs the sweep: every valid grid point x every contender x every seed,
/// in parallel on rayon's pool. `pb` should count
/// `valid points x contenders x seeds` episodes (see [`compile_grid`]).
/// Results do not depend on the thread count.
pub fn run_sweep(
    base: &Layout,
    file: &str,
    grid: &Grid,
    plan: Plan<'_>,
    pb: &ProgressBar,
) -> Result<Sweep, SweepError> {
    let (ok, skipped) = compile_grid(base, file, grid);
    run_compiled(base, grid, ok, skipped, plan, pb)
}

/// [`run_sweep`] on an already compiled grid (so that callers can size a
/// progress bar or report skipped points first).
pub fn run_compiled(
    base: &Layout,
    grid: &Grid,
    ok: Vec<CompiledPoint>,
    skipped: Vec<SkippedPoint>,
    plan: Plan<'_>,
    pb: &ProgressBar,
) -> Result<Sweep, SweepError> {
    let Plan {
        contenders,
        seeds,
        baseline,
        reference,
    } = plan;
    if ok.is_empty() {
        let first = skipped.first();
        return Err(SweepError::AllInvalid {
            point: first.map(|s| grid.label(&s.values)).unwrap_or_default(),
            reason: first.map(|s| s.reason.clone()).unwrap_or_default(),
        });
    }
    let reference = match reference {
        Some(r) => {
            if !ok.iter().any(|p| p.index == r) {
                return Err(SweepError::BadReference {
                    text: grid.label(&grid.point(r.min(grid.len().saturating_sub(1)))),
                    reason: "that grid point is an invalid layout".into(),
                });
            }
            r
        }
        None => grid
            .base_point(base)
            .filter(|b| ok.iter().any(|p| p.index == *b))
            .unwrap_or(ok[0].index),
    };
    // Every checkpoint must fit every grid point it will run on.
    for p in &ok {
        for c in contenders {
            let built = c
                .incoming
                .build(&p.plant, crate::decision::AgentClass::Incoming)
                .and_then(|_| {
                    c.junction
                        .build(&p.plant, crate::decision::AgentClass::Junction)
                });
            if let Err(e) = built {
                return Err(SweepError::PointPolicy {
                    point: grid.label(&p.values),
                    reason: Box::new(e),
                });
            }
        }
    }
    // Points run side by side and each point's episodes in parallel again;
    // rayon's work stealing keeps every core busy to the end either way.
    let runs: Vec<Vec<Vec<crate::sim::kpi::Kpis>>> = ok
        .par_iter()
        .map(|p| run_matrix(&p.plant, contenders, seeds, pb))
        .collect::<Result<_, _>>()?;
    let tp_of = |eps: &Vec<Vec<crate::sim::kpi::Kpis>>| -> Vec<Vec<f64>> {
        eps.iter()
            .map(|e| e.iter().map(|k| k.throughput as f64).collect())
            .collect()
    };
    let ref_tp = ok
        .iter()
        .zip(&runs)
        .find(|(p, _)| p.index == reference)
        .map(|(_, e)| tp_of(e))
        .unwrap_or_default();
    let mut points: Vec<SweepPoint> = Vec::with_capacity(ok.len());
    for (CompiledPoint { index, values, .. }, eps) in ok.into_iter().zip(runs) {
        let tps = tp_of(&eps);
        let ev = summarize(&base.name, contenders, seeds, eps, baseline);
        let results = ev
            .summaries
            .into_iter()
            .enumerate()
            .map(|(c, summary)| PolicyResult {
                summary,
                vs_reference: (index != reference).then(|| paired(&tps[c], &ref_tp[c])),
                throughputs: tps[c].iter().map(|&x| x as u64).collect(),
            })
            .collect();
        points.push(SweepPoint {
            index,
            values,
            results,
        });
    }
    Ok(Sweep {
        layout: base.name.clone(),
        params: grid.axes.iter().map(|a| a.path.clone()).collect(),
        policies: contenders.iter().map(|c| c.label.clone()).collect(),
        baseline: contenders[baseline].label.clone(),
        reference,
        reference_label: grid.label(&grid.point(reference)),
        seeds: seeds.to_vec(),
        points,
        skipped,
    })
}

/// Contenders from policy words, all with the same junction policy.
pub fn contenders(policies: &[String], junction: &str) -> Result<Vec<Contender>, RegistryError> {
    let j = PolicySpec::parse(junction)?;
    policies
        .iter()
        .map(|p| {
            Ok(Contender {
                label: p.clone(),
                incoming: PolicySpec::parse(p)?,
                junction: j.clone(),
            })
        })
        .collect()
}

/// A readable table: one row per grid point and policy.
pub fn sweep_table(sw: &Sweep) -> String {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "{}: {} grid points ({} skipped) x {} seeds ({}..={}) x {} policies; throughput per episode",
        sw.layout,
        sw.points.len() + sw.skipped.len(),
        sw.skipped.len(),
        sw.seeds.len(),
        sw.seeds.first().copied().unwrap_or(0),
        sw.seeds.last().copied().unwrap_or(0),
        sw.policies.len()
    );
    let _ = writeln!(
        s,
        "\"vs reference\": paired per-seed % change from the same policy at {} (mean, 95 % CI)",
        sw.reference_label
    );
    let pw: Vec<usize> = sw.params.iter().map(|p| p.len().max(6)).collect();
    let lw = sw
        .policies
        .iter()
        .map(|p| p.len())
        .max()
        .unwrap_or(6)
        .max(6);
    let mut head = String::new();
    for (p, w) in sw.params.iter().zip(&pw) {
        let _ = write!(head, "{p:>w$} ");
    }
    let _ = writeln!(
        s,
        "{head}{:<lw$} {:>7} {:>7} {:>7}  {:>22}  {:>17}",
        "policy", "Q1", "median", "Q3", "mean [95% CI]", "vs reference %"
    );
    for pt in &sw.points {
        for r in &pt.results {
            let mut row = String::new();
            for (v, w) in pt.values.iter().zip(&pw) {
                let _ = write!(row, "{:>w$} ", num(*v, 6));
            }
            let t = &r.summary.throughput;
            let m = &r.summary.mean;
            let vf = match &r.vs_reference {
                Some(p) => format!("{:+.2} [{:+.2},{:+.2}]", p.pct.mean, p.pct.lo, p.pct.hi),
                None => "ref".into(),
            };
            let _ = writeln!(
                s,
                "{row}{:<lw$} {:>7.1} {:>7.1} {:>7.1}  {:>7.1} [{:>6.1},{:>6.1}]  {:>17}{}",
                r.summary.label,
                t.q1,
                t.median,
                t.q3,
                m.mean,
                m.lo,
                m.hi,
                vf,
                if r.summary.gridlocks > 0 {
                    format!("  ({} gridlocked)", r.summary.gridlocks)
                } else {
                    String::new()
                }
            );
        }
    }
    for sk in &sw.skipped {
        let mut row = String::new();
        for (v, w) in sk.values.iter().zip(&pw) {
            let _ = write!(row, "{:>w$} ", num(*v, 6));
        }
        let _ = writeln!(s, "{row}skipped: {}", sk.reason);
    }
    s
}

/// One CSV row per (grid point, policy); skipped points get one row with
/// `status = invalid` and the reason.
pub fn write_sweep_csv(sw: &Sweep, path: &Path) -> std::io::Result<()> {
    let mut w = csv::Writer::from_path(path)?;
    let mut head: Vec<String> = vec!["point".into()];
    head.extend(sw.params.iter().cloned());
    for h in [
        "policy",
        "status",
        "seeds",
        "gridlocks",
        "min",
        "q1",
        "median",
        "q3",
        "max",
        "mean",
        "sd",
        "ci95_lo",
        "ci95_hi",
        "vs_baseline_pct",
        "vs_baseline_ci95_lo",
        "vs_baseline_ci95_hi",
        "vs_reference_pct",
        "vs_reference_ci95_lo",
        "vs_reference_ci95_hi",
        "mean_recirculations",
        "mean_overrides",
        "note",
    ] {
        head.push(h.into());
    }
    w.write_record(&head)?;
    let f = |x: f64| format!("{x:.3}");
    for pt in &sw.points {
        for r in &pt.results {
            let s = &r.summary;
            let mut row: Vec<String> = vec![pt.index.to_string()];
            row.extend(pt.values.iter().map(|v| num(*v, 9)));
            let pair = |p: &Option<Paired>| match p {
                Some(p) => [f(p.pct.mean), f(p.pct.lo), f(p.pct.hi)],
                None => [String::new(), String::new(), String::new()],
            };
            row.extend([
                s.label.clone(),
                "ok".into(),
                s.mean.n.to_string(),
                s.gridlocks.to_string(),
                f(s.throughput.min),
                f(s.throughput.q1),
                f(s.throughput.median),
                f(s.throughput.q3),
                f(s.throughput.max),
                f(s.mean.mean),
                f(s.mean.sd),
                f(s.mean.lo),
                f(s.mean.hi),
            ]);
            row.extend(pair(&s.vs_baseline));
            row.extend(pair(&r.vs_reference));
            row.extend([f(s.mean_recirculations), f(s.mean_overrides), String::new()]);
            w.write_record(&row)?;
        }
    }
    for sk in &sw.skipped {
        let mut row: Vec<String> = vec![sk.index.to_string()];
        row.extend(sk.values.iter().map(|v| num(*v, 9)));
        row.push(String::new());
        row.push("invalid".into());
        row.extend(vec![String::new(); 19]);
        row.push(sk.reason.clone());
        w.write_record(&row)?;
    }
    w.flush()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn values_round_trip() {
        assert_eq!(
            parse_values("0.8..1.2:0.1").unwrap(),
            vec![0.8, 0.9, 1.0, 1.1, 1.2]
        );
        assert_eq!(parse_values("4..6").unwrap(), vec![4.0, 5.0, 6.0]);
    }
}
