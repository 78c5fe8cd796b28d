//! Parameter paths: one syntax, shared by `sweep --set`, `calibrate --free`
//! and the Python package's overrides, for naming one number of a layout
//! (`pallets`, `connector[J12].cap`, `node[S3].at`, `loop[L1].length`).
//!
//! A path is resolved against a layout once ([`Param::parse`]: names become
//! indices), then read ([`Param::get`]) and written ([`Param::apply`]) on
//! copies of it. Plant-wide paths also rewrite per-node overrides, so an
//! override never silently shadows a swept value.

use super::layout::{capacity, Layout, Node, NodeKind};
use std::fmt::Write as _;

/// A path that names no parameter of a layout.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("unknown parameter \"{path}\"{hint}")]
pub struct PathError {
    /// The path as given.
    pub path: String,
    /// Extra detail (an unknown connector, loop or node name); may be empty.
    pub hint: String,
}

/// A number written compactly: at most `digits` decimals, trailing zeros
/// dropped, `-0` shown as `0`.
pub fn num(x: f64, digits: usize) -> String {
    if !x.is_finite() {
        return "nan".into();
    }
    let mut s = format!("{x:.digits$}");
    if s.contains('.') {
        while s.ends_with('0') {
            s.pop();
        }
        if s.ends_with('.') {
            s.pop();
        }
    }
    if s == "-0" {
        s = "0".into();
    }
    s
}

/// Every parameter path, with what it changes. Paths with `[NAME]` take a
/// connector's junction name (or its 0-based index) or a node name.
pub(crate) const PATHS: &[(&str, &str)] = &[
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
        "loop[L].length",
        "one loop's length, m, named (e.g. loop[L1].length) or by index; its nodes' positions scale with it",
    ),
    ("loop[L].speed", "one loop's belt speed, m/s"),
    (
        "node[N].at, node[N].buffer, node[N].process_s, node[N].stock, node[N].arrivals_per_hour, node[N].demand_weight",
        "one node's position along its loop (m) or override (e.g. node[S3].buffer)",
    ),
];

/// Fields of a node that can be swept.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum NodeField {
    /// Position along its loop, m.
    At,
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

/// Fields of a loop that can be set.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LoopField {
    /// Length; the loop's node positions scale with it.
    Length,
    /// Belt speed override.
    Speed,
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
    /// `loop[L].*`: loop index, field.
    Loop(usize, LoopField),
}

impl Param {
    /// Resolves `path` against `layout` (for connector and node names).
    /// The error's `hint` is empty for an unknown word, or says which
    /// connector or node name was not found.
    pub fn parse(path: &str, layout: &Layout) -> Result<Param, PathError> {
        Param::resolve(path.trim(), layout).map_err(|hint| PathError {
            path: path.trim().to_string(),
            hint,
        })
    }

    fn resolve(path: &str, layout: &Layout) -> Result<Param, String> {
        if let Some(p) = simple_param(path) {
            return Ok(p);
        }
        let (head, field) = match path.rsplit_once("].") {
            Some((h, f)) => (h, f),
            None => return Err(String::new()),
        };
        if let Some(name) = head.strip_prefix("connector[") {
            return connector_param(name, field, layout);
        }
        if let Some(name) = head.strip_prefix("loop[") {
            return loop_param(name, field, layout);
        }
        if let Some(name) = head.strip_prefix("node[") {
            return node_param(name, field, layout);
        }
        Err(String::new())
    }

    /// Whether the parameter takes whole numbers only.
    pub(crate) fn integral(&self) -> bool {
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
            Param::Connector(which, f) => conn(which.unwrap_or(0), f)?,
            Param::Node(li, ni, f) => {
                let n = layout.loops.get(li)?.nodes.get(ni)?;
                node_value(n, f).unwrap_or_else(|| kind_default(layout, n.kind, f))
            }
            Param::Loop(li, f) => {
                let l = layout.loops.get(li)?;
                match f {
                    LoopField::Length => l.length,
                    LoopField::Speed => l.speed.unwrap_or(layout.conveyor.speed),
                }
            }
            _ => {
                let (kind, f) = self.kind_field()?;
                kind_default(layout, kind, f)
            }
        })
    }

    /// The node kind and field whose plant-wide default this path names
    /// (`storage.buffer`: every storage point's buffer); None for the
    /// other paths.
    fn kind_field(&self) -> Option<(NodeKind, NodeField)> {
        use {NodeField as F, NodeKind as K};
        Some(match *self {
            Param::IncomingBuffer => (K::Incoming, F::Buffer),
            Param::IncomingProcessS => (K::Incoming, F::ProcessS),
            Param::IncomingArrivals => (K::Incoming, F::ArrivalsPerHour),
            Param::StorageBuffer => (K::Storage, F::Buffer),
            Param::StorageProcessS => (K::Storage, F::ProcessS),
            Param::StorageInitialStock => (K::Storage, F::Stock),
            Param::OutgoingBuffer => (K::Outgoing, F::Buffer),
            Param::OutgoingProcessS => (K::Outgoing, F::ProcessS),
            Param::JunctionProcessS => (K::Junction, F::ProcessS),
            _ => return None,
        })
    }

    /// Writes value `v` into `layout`.
    pub fn apply(&self, layout: &mut Layout, v: f64) {
        // Integral values were checked to be whole and within u32 at parse time.
        let u = v as u32;
        match *self {
            Param::Connector(which, f) => apply_connector(layout, which, f, (v, u)),
            Param::Node(li, ni, f) => apply_node(layout, (li, ni), f, (v, u)),
            Param::Loop(li, f) => apply_loop(layout, li, f, v),
            Param::Pallets
            | Param::HorizonS
            | Param::DemandScale
            | Param::ArrivalScale
            | Param::OrdersPerHour
            | Param::ConveyorSpeed
            | Param::ConveyorPitch => self.apply_plant(layout, v, u),
            _ => self.apply_default(layout, v, u),
        }
    }

    /// Writes a plant-wide number (pallets, horizon, rates, conveyor).
    fn apply_plant(&self, layout: &mut Layout, v: f64, u: u32) {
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
            // The kinds' defaults and single items have their own writers.
            _ => {}
        }
    }

    /// Writes a kind's default (buffer, process time, rate, stock).
    fn apply_default(&self, layout: &mut Layout, v: f64, u: u32) {
        use {NodeField as F, NodeKind as K};
        let Some((kind, f)) = self.kind_field() else {
            // Plant-wide numbers and single items have their own writers.
            return;
        };
        match (kind, f) {
            (K::Incoming, F::Buffer) => layout.incoming.buffer = u,
            (K::Incoming, F::ProcessS) => layout.incoming.process_s = v,
            (K::Incoming, F::ArrivalsPerHour) => layout.incoming.arrivals_per_hour = v,
            (K::Storage, F::Buffer) => layout.storage.buffer = u,
            (K::Storage, F::ProcessS) => layout.storage.process_s = v,
            (K::Storage, F::Stock) => layout.storage.initial_stock = u,
            (K::Outgoing, F::Buffer) => layout.outgoing.buffer = u,
            (K::Outgoing, F::ProcessS) => layout.outgoing.process_s = v,
            (K::Junction, F::ProcessS) => layout.junction.process_s = v,
            _ => {}
        }
        // A per-node override would silently shadow the plant-wide value, so
        // plant-wide paths rewrite existing overrides too.
        every(layout, kind, &|n| {
            if node_value(n, f).is_some() {
                set_node_field(n, f, (v, u));
            }
        });
    }
}

/// The plant-wide paths, which need no layout to resolve.
fn simple_param(path: &str) -> Option<Param> {
    match path {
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
    }
}

/// `connector[J].field`: by the junction it leaves from, or by index.
fn connector_param(name: &str, field: &str, layout: &Layout) -> Result<Param, String> {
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
    let i = by_name_or_index(name, layout.connectors.iter().map(|c| c.from.as_str()))
        .map_err(|all| format!(" (no connector \"{name}\"; connectors leave from: {all})"))?;
    Ok(Param::Connector(Some(i), f))
}

/// `loop[L].field`: by name or by index.
fn loop_param(name: &str, field: &str, layout: &Layout) -> Result<Param, String> {
    let f = match field {
        "length" => LoopField::Length,
        "speed" => LoopField::Speed,
        _ => return Err(format!(" (a loop has length and speed, not \"{field}\")")),
    };
    let i = by_name_or_index(name, layout.loops.iter().map(|l| l.name.as_str()))
        .map_err(|all| format!(" (no loop \"{name}\"; loops: {all})"))?;
    Ok(Param::Loop(i, f))
}

/// The position of `name` among `names`, or `name` read as an index into
/// them; otherwise every name, joined, for the message.
fn by_name_or_index<'a>(name: &str, names: impl Iterator<Item = &'a str>) -> Result<usize, String> {
    let names: Vec<&str> = names.collect();
    names
        .iter()
        .position(|&n| n == name)
        .or_else(|| name.parse::<usize>().ok().filter(|&i| i < names.len()))
        .ok_or_else(|| names.join(", "))
}

/// `node[N].field`: by name.
fn node_param(name: &str, field: &str, layout: &Layout) -> Result<Param, String> {
    let f = match field {
                "at" => NodeField::At,
                "buffer" => NodeField::Buffer,
                "process_s" => NodeField::ProcessS,
                "stock" => NodeField::Stock,
                "arrivals_per_hour" => NodeField::ArrivalsPerHour,
                "demand_weight" => NodeField::DemandWeight,
                _ => {
                    return Err(format!(
                        " (a node has at, buffer, process_s, stock, arrivals_per_hour and demand_weight, not \"{field}\")"
                    ))
                }
            };
    for (li, lp) in layout.loops.iter().enumerate() {
        if let Some(ni) = lp.nodes.iter().position(|n| n.name == name) {
            return Ok(Param::Node(li, ni, f));
        }
    }
    Err(format!(" (no node \"{name}\" in layout {})", layout.name))
}

/// Runs `f` on every node of `kind`.
fn every(layout: &mut Layout, kind: NodeKind, f: &dyn Fn(&mut Node)) {
    for lp in &mut layout.loops {
        for n in lp.nodes.iter_mut().filter(|n| n.kind == kind) {
            f(n);
        }
    }
}

/// Writes a field of one connector (`which`) or of every one (None).
fn apply_connector(layout: &mut Layout, which: Option<usize>, f: ConnField, (v, u): (f64, u32)) {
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

/// What node `n` itself sets for `f` (its position, or an override);
/// None where it leaves `f` to its kind's default.
fn node_value(n: &Node, f: NodeField) -> Option<f64> {
    match f {
        NodeField::At => Some(n.at),
        NodeField::Buffer => n.buffer.map(f64::from),
        NodeField::ProcessS => n.process_s,
        NodeField::Stock => n.stock.map(f64::from),
        NodeField::ArrivalsPerHour => n.arrivals_per_hour,
        NodeField::DemandWeight => n.demand_weight,
    }
}

/// The plant-wide default a node of `kind` has for `f` when it sets none.
/// Kinds without such a default read the nearest one, and a demand weight
/// left out is 0.
fn kind_default(layout: &Layout, kind: NodeKind, f: NodeField) -> f64 {
    match f {
        NodeField::Buffer => f64::from(match kind {
            NodeKind::Incoming => layout.incoming.buffer,
            NodeKind::Storage => layout.storage.buffer,
            _ => layout.outgoing.buffer,
        }),
        NodeField::ProcessS => match kind {
            NodeKind::Incoming => layout.incoming.process_s,
            NodeKind::Storage => layout.storage.process_s,
            NodeKind::Outgoing => layout.outgoing.process_s,
            _ => layout.junction.process_s,
        },
        NodeField::Stock => f64::from(layout.storage.initial_stock),
        NodeField::ArrivalsPerHour => layout.incoming.arrivals_per_hour,
        // A node always has a position, so `At` never falls back.
        NodeField::DemandWeight | NodeField::At => 0.0,
    }
}

/// Writes field `f` of node `n`.
fn set_node_field(n: &mut Node, f: NodeField, (v, u): (f64, u32)) {
    match f {
        NodeField::At => n.at = v,
        NodeField::Buffer => n.buffer = Some(u),
        NodeField::ProcessS => n.process_s = Some(v),
        NodeField::Stock => n.stock = Some(u),
        NodeField::ArrivalsPerHour => n.arrivals_per_hour = Some(v),
        NodeField::DemandWeight => n.demand_weight = Some(v),
    }
}

/// Writes a field of one node (loop index, node index); absent: nothing.
fn apply_node(layout: &mut Layout, (li, ni): (usize, usize), f: NodeField, (v, u): (f64, u32)) {
    if let Some(n) = layout.loops.get_mut(li).and_then(|l| l.nodes.get_mut(ni)) {
        set_node_field(n, f, (v, u));
    }
}

/// Writes a field of one loop; absent: nothing.
fn apply_loop(layout: &mut Layout, li: usize, f: LoopField, v: f64) {
    if let Some(l) = layout.loops.get_mut(li) {
        match f {
            LoopField::Length => {
                // Points keep their place relative to the loop, so a
                // longer loop means longer segments between them.
                if l.length > 0.0 && l.length.is_finite() {
                    let k = v / l.length;
                    for n in &mut l.nodes {
                        n.at *= k;
                    }
                }
                l.length = v;
            }
            LoopField::Speed => l.speed = Some(v),
        }
    }
}

impl Param {
    /// Checks that `v` suits this parameter: whole and within `u32` for
    /// counts, not negative for the rest. Layout validation judges the rest
    /// (ranges, capacities) once the value is applied.
    pub fn check_value(&self, v: f64) -> Result<(), String> {
        if !v.is_finite() {
            return Err(format!("{v} is not a finite number"));
        }
        if self.integral() {
            if v.fract() != 0.0 || v < 0.0 || v > f64::from(u32::MAX) {
                return Err(format!("takes whole numbers >= 0, got {}", num(v, 9)));
            }
        } else if v < 0.0 {
            return Err(format!("cannot be negative, got {}", num(v, 9)));
        }
        Ok(())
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
