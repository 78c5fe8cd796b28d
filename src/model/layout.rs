//! The plant description format: RON files under `layouts/`.
//!
//! These serde structs *are* the format's reference: every field is documented
//! here, in the user's words (metres, seconds, pallets, per hour). Nothing in
//! this module knows about simulation; [`Layout::validate`] checks everything
//! that can be checked on the description alone and collects every problem
//! with its path (`loops[1].nodes[3].buffer`) and, where it can be found, the
//! line in the source file. Graph-level checks (reachability) happen when the
//! layout is compiled into a [`crate::model::plant::Plant`].

use serde::{Deserialize, Serialize};
use std::collections::HashMap;
use std::fmt;
use std::path::Path;

/// One problem found in a layout: where it is and what is wrong.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Problem {
    /// Field path inside the layout, e.g. `loops[0].nodes[2].buffer`.
    pub path: String,
    /// 1-based line in the source file, when the offending item could be located.
    pub line: Option<usize>,
    /// What is wrong, in plain words.
    pub message: String,
}

impl fmt::Display for Problem {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self.line {
            Some(l) => write!(f, "line {l}: {}: {}", self.path, self.message),
            None => write!(f, "{}: {}", self.path, self.message),
        }
    }
}

/// Why a layout could not be loaded.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum LayoutError {
    /// The file could not be read, or is not valid RON for a layout.
    #[error(transparent)]
    File(#[from] crate::model::ronfile::RonFileError),
    /// The layout parsed but describes an impossible plant.
    #[error("{file}: {} problem(s) in the layout:\n{}", problems.len(), list(problems))]
    Invalid {
        /// The file being checked.
        file: String,
        /// Every problem found.
        problems: Vec<Problem>,
    },
}

fn list(problems: &[Problem]) -> String {
    problems
        .iter()
        .map(|p| format!("  - {p}"))
        .collect::<Vec<_>>()
        .join("\n")
}

impl LayoutError {
    /// The problems of an `Invalid` error (empty for other kinds).
    pub fn problems(&self) -> &[Problem] {
        match self {
            LayoutError::Invalid { problems, .. } => problems,
            _ => &[],
        }
    }
}

/// A whole plant.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Layout {
    /// Short name, used in reports and checkpoint metadata.
    pub name: String,
    /// Episode length in seconds (the paper: 3600).
    pub horizon_s: f64,
    /// Pallets circulating in the plant. At t = 0 all are empty and spread
    /// over the loop segments in proportion to their capacity.
    pub pallets: u32,
    /// Conveyor speed and pallet pitch (shared by every loop unless a loop or
    /// connector overrides the speed).
    pub conveyor: Conveyor,
    /// Defaults for every incoming point.
    pub incoming: IncomingDefaults,
    /// Defaults for every storage point.
    pub storage: StorageDefaults,
    /// Defaults for every outgoing point.
    pub outgoing: OutgoingDefaults,
    /// Defaults for every junction (divert).
    pub junction: JunctionDefaults,
    /// Shipping orders.
    pub orders: Orders,
    /// The loops, in order; each is a closed one-way cycle.
    pub loops: Vec<Loop>,
    /// One-way connectors from a junction on one loop to a merge on another.
    /// Junction agents are numbered in this order.
    #[serde(default)]
    pub connectors: Vec<Connector>,
}

/// Conveyor geometry shared by all segments.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Conveyor {
    /// Belt speed in m/s.
    pub speed: f64,
    /// Pallet pitch in m: a segment of length L holds floor(L / pitch) pallets,
    /// and admits one pallet per pitch / speed seconds (the headway).
    pub pitch: f64,
}

/// Incoming point defaults.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct IncomingDefaults {
    /// Loading time in seconds.
    pub process_s: f64,
    /// Pallets the point holds, the one being loaded included.
    pub buffer: u32,
    /// Poisson rate of goods arriving at the dock, per hour.
    pub arrivals_per_hour: f64,
}

/// Storage point defaults.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct StorageDefaults {
    /// Put-away and retrieval time in seconds.
    pub process_s: f64,
    /// Pallets the point holds, the one in process included.
    pub buffer: u32,
    /// Stock units at t = 0.
    pub initial_stock: u32,
}

/// Outgoing point defaults.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct OutgoingDefaults {
    /// Unloading time in seconds.
    pub process_s: f64,
    /// Pallets the point holds, the one being unloaded included.
    pub buffer: u32,
}

/// Junction defaults.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct JunctionDefaults {
    /// Service time per pallet in seconds (the paper: 0.5).
    pub process_s: f64,
}

/// Shipping orders.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Orders {
    /// Poisson rate of orders for the whole plant, per hour; each order picks
    /// an outgoing point with probability proportional to its `demand_weight`.
    pub per_hour: f64,
    /// How an order picks the storage it is served from.
    #[serde(default)]
    pub assignment: Assignment,
}

/// Order-to-storage assignment rule.
#[derive(Debug, Clone, Copy, Default, Serialize, Deserialize, PartialEq, Eq)]
pub enum Assignment {
    /// The storage with free stock nearest (static travel time) to the order's
    /// outgoing point; ties to the larger free stock, then the lower index.
    #[default]
    NearestFreeStock,
}

/// A closed one-way loop.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Loop {
    /// Unique name.
    pub name: String,
    /// Circumference in metres.
    pub length: f64,
    /// Overrides the conveyor speed on this loop (m/s).
    #[serde(default)]
    pub speed: Option<f64>,
    /// Nodes in travel order, by position from the loop's origin. Consecutive
    /// nodes are joined by a segment; the last joins back to the first.
    pub nodes: Vec<Node>,
}

/// What a node on a loop is.
#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq, Eq, Hash)]
pub enum NodeKind {
    /// Goods are loaded onto empty pallets here; an incoming agent decides.
    Incoming,
    /// Holds stock: put-aways in, retrievals out.
    Storage,
    /// Orders are shipped here.
    Outgoing,
    /// A divert: stay on the loop or cross through this junction's connector.
    Junction,
    /// Where a connector joins this loop.
    Merge,
}

/// A node on a loop. The optional fields override the kind's defaults.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Node {
    /// Unique name across the plant.
    pub name: String,
    /// Position in metres from the loop's origin.
    pub at: f64,
    /// What the node is.
    pub kind: NodeKind,
    /// Processing time override in seconds (points and junctions).
    #[serde(default)]
    pub process_s: Option<f64>,
    /// Buffer override (points).
    #[serde(default)]
    pub buffer: Option<u32>,
    /// Initial stock override (storage).
    #[serde(default)]
    pub stock: Option<u32>,
    /// Arrival rate override per hour (incoming).
    #[serde(default)]
    pub arrivals_per_hour: Option<f64>,
    /// Share of orders shipped here (outgoing; required there).
    #[serde(default)]
    pub demand_weight: Option<f64>,
}

/// A one-way connector between two loops.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Connector {
    /// The junction node it leaves from.
    pub from: String,
    /// The merge node it joins.
    pub to: String,
    /// Length in metres.
    pub length: f64,
    /// Most pallets allowed on it; defaults to floor(length / pitch).
    #[serde(default)]
    pub cap: Option<u32>,
    /// Overrides the conveyor speed on this connector (m/s).
    #[serde(default)]
    pub speed: Option<f64>,
}

/// Ticks per simulated second (a tick is 0.1 s).
pub const TICKS_PER_SECOND: f64 = 10.0;

/// Ticks per simulated hour.
pub const TICKS_PER_HOUR: f64 = 3600.0 * TICKS_PER_SECOND;

/// Seconds to integer ticks of 0.1 s.
pub fn ticks(seconds: f64) -> i64 {
    (seconds * TICKS_PER_SECOND).round() as i64
}

/// Pallets a conveyor piece of `length` holds at `pitch`.
pub fn capacity(length: f64, pitch: f64) -> u32 {
    // The epsilon keeps 20 m / 1.25 m at 16 despite binary fractions.
    ((length / pitch) + 1e-9).floor().max(0.0) as u32
}

/// What validation accepts. Each bound keeps a checked layout inside what
/// the engine can represent (ticks of 0.1 s in an `i64`, counts in `u32`,
/// sums in `i64` for the whole horizon) and what memory allows (every pallet
/// place is allocated up front, distances are a nodes x nodes table), with a
/// wide margin above any real plant. Messages quote these ranges.
pub mod limits {
    /// Longest episode: about 116 days (2777.8 h) of simulated time, so that
    /// `run --hours 1000` fits. Every event source may fire once per tick,
    /// so this also bounds the work of an episode.
    pub const MAX_HORIZON_S: f64 = 10_000_000.0;
    /// Longest processing time of a point or junction.
    pub const MAX_TIME_S: f64 = 1_000_000.0;
    /// Slowest and fastest conveyor, m/s.
    pub const SPEED_M_S: (f64, f64) = (0.01, 100.0);
    /// Smallest and largest pallet pitch, m.
    pub const PITCH_M: (f64, f64) = (0.01, 100.0);
    /// Longest loop or connector, m.
    pub const MAX_LENGTH_M: f64 = 1_000_000.0;
    /// Most pallet places in the plant: loop segments, connectors and point
    /// buffers together (each place is allocated when an episode starts).
    pub const MAX_PLACES: u64 = 1_000_000;
    /// Fastest Poisson rate of goods at one incoming point, or of orders for
    /// the plant: one per tick on average, the engine's time resolution.
    pub const MAX_RATE_PER_HOUR: f64 = crate::model::layout::TICKS_PER_HOUR;
    /// Largest demand weight of an outgoing point.
    pub const MAX_DEMAND_WEIGHT: f64 = 1_000_000.0;
    /// Most initial stock units at one storage point.
    pub const MAX_STOCK: u32 = 1_000_000_000;
    /// Most nodes in the plant (the distance table has nodes^2 entries).
    pub const MAX_NODES: usize = 2_000;
    /// Longest name, in characters.
    pub const MAX_NAME_CHARS: usize = 64;
}

/// Why a name cannot be used, if it cannot: names appear in reports, CSV
/// files and drawings, and a blank or invisible one cannot be told apart.
pub(crate) fn name_problem(name: &str) -> Option<String> {
    if name.is_empty() {
        Some("a name must not be empty".into())
    } else if name.chars().any(char::is_control) {
        Some(format!(
            "name {name:?} contains a control character; names must be printable"
        ))
    } else if name.trim() != name {
        Some(format!(
            "name {name:?} starts or ends with white space (or is blank)"
        ))
    } else if name.chars().count() > limits::MAX_NAME_CHARS {
        Some(format!(
            "name is longer than {} characters",
            limits::MAX_NAME_CHARS
        ))
    } else {
        None
    }
}

impl Layout {
    /// Parses RON text; `file` is only used in messages.
    pub fn parse(text: &str, file: &str) -> Result<Layout, LayoutError> {
        Ok(crate::model::ronfile::parse(text, file)?)
    }

    /// Parses and validates RON text.
    pub fn from_str_checked(text: &str, file: &str) -> Result<Layout, LayoutError> {
        let layout = Layout::parse(text, file)?;
        let problems = layout.validate(Some(text));
        if problems.is_empty() {
            Ok(layout)
        } else {
            Err(LayoutError::Invalid {
                file: file.to_string(),
                problems,
            })
        }
    }

    /// Reads, parses and validates a layout file.
    pub fn load(path: &Path) -> Result<Layout, LayoutError> {
        let text = crate::model::ronfile::read(path)?;
        Layout::from_str_checked(&text, &path.display().to_string())
    }

    /// The embedded reference plant (`layouts/three_loop.ron`).
    pub fn three_loop() -> Layout {
        Layout::parse(THREE_LOOP, "layouts/three_loop.ron").expect("embedded layout parses")
    }

    /// The embedded hand-checkable plant (`layouts/tiny.ron`).
    pub fn tiny() -> Layout {
        Layout::parse(TINY, "layouts/tiny.ron").expect("embedded layout parses")
    }

    /// Writes the layout back as pretty RON.
    pub fn to_ron(&self) -> String {
        let cfg = ron::ser::PrettyConfig::new()
            .depth_limit(4)
            .extensions(ron::extensions::Extensions::IMPLICIT_SOME);
        ron::ser::to_string_pretty(self, cfg).expect("layout serializes")
    }

    /// Every problem that can be found without building the network. `source`
    /// (the RON text) lets problems carry a line number.
    pub fn validate(&self, source: Option<&str>) -> Vec<Problem> {
        let mut v = Validator {
            out: Vec::new(),
            source,
            out_of_range: false,
        };
        self.check(&mut v);
        v.out
    }

    fn check(&self, v: &mut Validator<'_>) {
        use limits::*;
        self.check_fields(v);
        // Pitch out of range would make capacities meaningless (and huge):
        // its own problem is reported above, so skip those checks then.
        let pitch_ok = in_range(self.conveyor.pitch, PITCH_M);
        let LoopTally {
            buffers,
            names,
            loop_capacity,
            demand_sum,
            counts,
        } = self.check_loops(v, pitch_ok);
        for (kind, what) in [
            (NodeKind::Incoming, "an incoming point"),
            (NodeKind::Storage, "a storage point"),
            (NodeKind::Outgoing, "an outgoing point"),
        ] {
            if counts.get(&kind).copied().unwrap_or(0) == 0 {
                v.push(
                    "loops",
                    &format!("the plant needs at least {what}"),
                    "loops:",
                );
            }
        }
        if counts.get(&NodeKind::Outgoing).copied().unwrap_or(0) > 0 && demand_sum <= 0.0 {
            v.push(
                "loops",
                "the outgoing points' demand_weight must add up to more than 0",
                "demand_weight",
            );
        }
        if pitch_ok && loop_capacity > 0 && u64::from(self.pallets) > loop_capacity {
            v.push(
                "pallets",
                &format!(
                    "{} pallets do not fit: the loop segments hold at most {loop_capacity} (pallets start on the loops)",
                    self.pallets
                ),
                "pallets:",
            );
        }
        let connectors = self.check_connectors(v, &names, pitch_ok);
        let places = loop_capacity + connectors + buffers;
        // Only the sum is news: a single field out of range already says so.
        if pitch_ok && !v.out_of_range && places > MAX_PLACES {
            v.push(
                "loops",
                &format!(
                    "the plant has {places} pallet places (loop segments {loop_capacity}, connectors {connectors}, point buffers {buffers}); the engine allocates every place and takes at most {MAX_PLACES}"
                ),
                "loops:",
            );
        }
    }

    /// The plant-wide fields: name, horizon, conveyor, the kinds' defaults,
    /// pallets and the number of loops and nodes.
    fn check_fields(&self, v: &mut Validator<'_>) {
        use limits::*;
        if let Some(m) = name_problem(&self.name) {
            v.push("name", &m, "name:");
        }
        v.upto(
            "horizon_s",
            self.horizon_s,
            MAX_HORIZON_S,
            "s",
            "horizon_s:",
        );
        if self.horizon_s > 0.0 && ticks(self.horizon_s) < 1 {
            v.push(
                "horizon_s",
                "must be at least one tick (0.1 s)",
                "horizon_s:",
            );
        }
        v.within(
            "conveyor.speed",
            self.conveyor.speed,
            SPEED_M_S,
            "m/s",
            "speed:",
        );
        v.within(
            "conveyor.pitch",
            self.conveyor.pitch,
            PITCH_M,
            "m",
            "pitch:",
        );
        v.time("incoming.process_s", self.incoming.process_s, "incoming:");
        v.count("incoming.buffer", self.incoming.buffer, "incoming:");
        v.rate(
            "incoming.arrivals_per_hour",
            self.incoming.arrivals_per_hour,
            "incoming:",
        );
        v.time("storage.process_s", self.storage.process_s, "storage:");
        v.count("storage.buffer", self.storage.buffer, "storage:");
        v.stock(
            "storage.initial_stock",
            self.storage.initial_stock,
            "storage:",
        );
        v.time("outgoing.process_s", self.outgoing.process_s, "outgoing:");
        v.count("outgoing.buffer", self.outgoing.buffer, "outgoing:");
        v.time("junction.process_s", self.junction.process_s, "junction:");
        v.rate("orders.per_hour", self.orders.per_hour, "orders:");
        if self.pallets == 0 {
            v.push("pallets", "must be at least 1", "pallets:");
        }
        if self.loops.is_empty() {
            v.push("loops", "a plant needs at least one loop", "loops:");
        }
        let n_nodes: usize = self.loops.iter().map(|l| l.nodes.len()).sum();
        if n_nodes > MAX_NODES {
            v.push(
                "loops",
                &format!("{n_nodes} nodes; the engine takes at most {MAX_NODES}"),
                "loops:",
            );
        }
    }

    /// Every loop and its nodes; what the plant-wide checks need from them.
    fn check_loops(&self, v: &mut Validator<'_>, pitch_ok: bool) -> LoopTally<'_> {
        use limits::*;
        let mut t = LoopTally::default();
        let mut loop_names: HashMap<&str, usize> = HashMap::new();
        let pitch = self.conveyor.pitch;
        for (li, lp) in self.loops.iter().enumerate() {
            let lpath = format!("loops[{li}]");
            let lneedle = quoted(&lp.name);
            if let Some(prev) = loop_names.insert(lp.name.as_str(), li) {
                v.push(
                    &format!("{lpath}.name"),
                    &format!("loop name \"{}\" is already used by loops[{prev}]", lp.name),
                    &lneedle,
                );
            }
            if let Some(m) = name_problem(&lp.name) {
                v.push(&format!("{lpath}.name"), &m, &lneedle);
            }
            v.upto(
                &format!("{lpath}.length"),
                lp.length,
                MAX_LENGTH_M,
                "m",
                &lneedle,
            );
            if let Some(s) = lp.speed {
                v.within(&format!("{lpath}.speed"), s, SPEED_M_S, "m/s", &lneedle);
            }
            if lp.nodes.is_empty() {
                v.push(
                    &format!("{lpath}.nodes"),
                    "a loop needs at least one node",
                    &lneedle,
                );
                continue;
            }
            self.check_nodes(v, (li, lp), &lpath, &mut t);
            t.loop_capacity += Self::segment_capacities(v, lp, &lpath, pitch, pitch_ok);
        }
        t
    }

    /// A loop's nodes: names, positions in travel order, overrides.
    fn check_nodes<'a>(
        &self,
        v: &mut Validator<'_>,
        (li, lp): (usize, &'a Loop),
        lpath: &str,
        t: &mut LoopTally<'a>,
    ) {
        for (ni, n) in lp.nodes.iter().enumerate() {
            let npath = format!("{lpath}.nodes[{ni}]");
            let nneedle = quoted(&n.name);
            *t.counts.entry(n.kind).or_default() += 1;
            if let Some(m) = name_problem(&n.name) {
                v.push(&format!("{npath}.name"), &m, &nneedle);
            }
            if let Some((pl, pn, _)) = t.names.insert(n.name.as_str(), (li, ni, n.kind)) {
                v.push(
                    &format!("{npath}.name"),
                    &format!(
                        "node name \"{}\" is already used by loops[{pl}].nodes[{pn}]",
                        n.name
                    ),
                    &nneedle,
                );
            }
            if !(n.at >= 0.0 && n.at < lp.length) {
                v.push(
                        &format!("{npath}.at"),
                        &format!(
                            "position {} m is outside the loop [0, {}) m: the loop is not a closed cycle",
                            n.at, lp.length
                        ),
                        &nneedle,
                    );
            }
            if ni > 0 {
                let prev = &lp.nodes[ni - 1];
                if n.at <= prev.at {
                    v.push(
                            &format!("{npath}.at"),
                            &format!(
                                "position {} m is not after {} at {} m: nodes must be listed in travel order, or the loop is not a cycle",
                                n.at, prev.name, prev.at
                            ),
                            &nneedle,
                        );
                }
            }
            self.check_node(v, &npath, &nneedle, n, &mut t.demand_sum);
            t.buffers += u64::from(self.buffer_of(n));
        }
    }

    /// Segment capacities of one loop, once positions are sane; returns the
    /// pallet places its segments hold.
    fn segment_capacities(
        v: &mut Validator<'_>,
        lp: &Loop,
        lpath: &str,
        pitch: f64,
        pitch_ok: bool,
    ) -> u64 {
        let mut loop_capacity: u64 = 0;
        let k = lp.nodes.len();
        for ni in 0..k {
            let a = &lp.nodes[ni];
            let b = &lp.nodes[(ni + 1) % k];
            let len = if ni + 1 < k {
                b.at - a.at
            } else {
                lp.length - a.at + b.at
            };
            if len > 0.0 && pitch_ok {
                let cap = capacity(len, pitch);
                if cap == 0 {
                    v.push(
                            &format!("{lpath}.nodes[{ni}].at"),
                            &format!(
                                "segment {} -> {} is {len} m, shorter than one pallet pitch ({pitch} m): its capacity would be 0",
                                a.name, b.name
                            ),
                            &quoted(&a.name),
                        );
                }
                loop_capacity += cap as u64;
            }
        }
        loop_capacity
    }

    /// The buffer a point node has (0 for junctions and merges).
    fn buffer_of(&self, n: &Node) -> u32 {
        match n.kind {
            NodeKind::Incoming => n.buffer.unwrap_or(self.incoming.buffer),
            NodeKind::Storage => n.buffer.unwrap_or(self.storage.buffer),
            NodeKind::Outgoing => n.buffer.unwrap_or(self.outgoing.buffer),
            NodeKind::Junction | NodeKind::Merge => 0,
        }
    }

    fn check_node(
        &self,
        v: &mut Validator<'_>,
        npath: &str,
        needle: &str,
        n: &Node,
        demand_sum: &mut f64,
    ) {
        let is_point = matches!(
            n.kind,
            NodeKind::Incoming | NodeKind::Storage | NodeKind::Outgoing
        );
        if let Some(p) = n.process_s {
            if n.kind == NodeKind::Merge {
                v.push(
                    &format!("{npath}.process_s"),
                    "a merge has no processing time",
                    needle,
                );
            } else {
                v.time(&format!("{npath}.process_s"), p, needle);
            }
        }
        if let Some(b) = n.buffer {
            if !is_point {
                v.push(
                    &format!("{npath}.buffer"),
                    "only incoming, storage and outgoing points have a buffer",
                    needle,
                );
            } else {
                v.count(&format!("{npath}.buffer"), b, needle);
            }
        }
        match n.stock {
            Some(_) if n.kind != NodeKind::Storage => v.push(
                &format!("{npath}.stock"),
                "only storage points hold stock",
                needle,
            ),
            Some(s) => v.stock(&format!("{npath}.stock"), s, needle),
            None => {}
        }
        if let Some(r) = n.arrivals_per_hour {
            if n.kind != NodeKind::Incoming {
                v.push(
                    &format!("{npath}.arrivals_per_hour"),
                    "only incoming points have goods arrivals",
                    needle,
                );
            } else {
                v.rate(&format!("{npath}.arrivals_per_hour"), r, needle);
            }
        }
        match (n.kind, n.demand_weight) {
            (NodeKind::Outgoing, Some(w)) => {
                v.within(
                    &format!("{npath}.demand_weight"),
                    w,
                    (0.0, limits::MAX_DEMAND_WEIGHT),
                    "",
                    needle,
                );
                if w.is_finite() && w > 0.0 && w <= limits::MAX_DEMAND_WEIGHT {
                    *demand_sum += w;
                }
            }
            (NodeKind::Outgoing, None) => v.push(
                &format!("{npath}.demand_weight"),
                "an outgoing point needs a demand_weight (its share of orders)",
                needle,
            ),
            (_, Some(_)) => v.push(
                &format!("{npath}.demand_weight"),
                "only outgoing points have a demand_weight",
                needle,
            ),
            (_, None) => {}
        }
    }

    /// Checks the connectors; returns the pallet places they add.
    fn check_connectors(
        &self,
        v: &mut Validator<'_>,
        names: &HashMap<&str, (usize, usize, NodeKind)>,
        pitch_ok: bool,
    ) -> u64 {
        let mut places: u64 = 0;
        let mut from_used: HashMap<&str, usize> = HashMap::new();
        let mut to_used: HashMap<&str, usize> = HashMap::new();
        for (ci, c) in self.connectors.iter().enumerate() {
            let cpath = format!("connectors[{ci}]");
            let needle = format!("from: {}", quoted(&c.from));
            places += self.connector_fields(v, (&cpath, &needle), c, pitch_ok);
            let used = (&mut from_used, &mut to_used);
            connector_ends(v, (&cpath, &needle), (ci, c), names, used);
        }
        dangling_nodes(v, names, (&from_used, &to_used));
        places
    }

    /// A connector's length, speed and capacity; returns the pallet places
    /// it adds (0 when its numbers are wrong).
    fn connector_fields(
        &self,
        v: &mut Validator<'_>,
        (cpath, needle): (&str, &str),
        c: &Connector,
        pitch_ok: bool,
    ) -> u64 {
        let mut places: u64 = 0;
        v.upto(
            &format!("{cpath}.length"),
            c.length,
            limits::MAX_LENGTH_M,
            "m",
            needle,
        );
        if let Some(s) = c.speed {
            v.within(
                &format!("{cpath}.speed"),
                s,
                limits::SPEED_M_S,
                "m/s",
                needle,
            );
        }
        let fits = (pitch_ok && c.length > 0.0 && c.length <= limits::MAX_LENGTH_M)
            .then(|| capacity(c.length, self.conveyor.pitch));
        match (c.cap, fits) {
            (Some(0), _) => v.push(&format!("{cpath}.cap"), "must be at least 1", needle),
            (_, Some(0)) => v.push(
                &format!("{cpath}.length"),
                &format!(
                    "{} m is shorter than one pallet pitch ({} m): the connector holds no pallet",
                    c.length, self.conveyor.pitch
                ),
                needle,
            ),
            (Some(cap), Some(fit)) if cap > fit => v.push(
                &format!("{cpath}.cap"),
                &format!(
                    "{cap} pallets do not fit on {} m at pitch {} m: at most {fit}",
                    c.length, self.conveyor.pitch
                ),
                needle,
            ),
            (cap, Some(fit)) => places += u64::from(cap.unwrap_or(fit)),
            _ => {}
        }
        places
    }
}

/// Which junction / merge a connector uses for each end.
type EndsUsed<'a> = HashMap<&'a str, usize>;

/// A connector's ends: known nodes of the right kinds, on two loops, each
/// used by one connector only.
fn connector_ends<'a>(
    v: &mut Validator<'_>,
    (cpath, needle): (&str, &str),
    (ci, c): (usize, &'a Connector),
    names: &HashMap<&str, (usize, usize, NodeKind)>,
    (from_used, to_used): (&mut EndsUsed<'a>, &mut EndsUsed<'a>),
) {
    let from = names.get(c.from.as_str());
    let to = names.get(c.to.as_str());
    match from {
        None => v.push(
            &format!("{cpath}.from"),
            &format!("unknown node \"{}\"", c.from),
            needle,
        ),
        Some((_, _, k)) if *k != NodeKind::Junction => v.push(
            &format!("{cpath}.from"),
            &format!(
                "\"{}\" is a {k:?}, but a connector leaves from a Junction",
                c.from
            ),
            needle,
        ),
        _ => {}
    }
    match to {
        None => v.push(
            &format!("{cpath}.to"),
            &format!("unknown node \"{}\"", c.to),
            needle,
        ),
        Some((_, _, k)) if *k != NodeKind::Merge => v.push(
            &format!("{cpath}.to"),
            &format!("\"{}\" is a {k:?}, but a connector joins a Merge", c.to),
            needle,
        ),
        _ => {}
    }
    if let (Some((fl, _, _)), Some((tl, _, _))) = (from, to) {
        if fl == tl {
            v.push(
                cpath,
                &format!(
                    "connects {} and {} on the same loop; a connector joins two loops",
                    c.from, c.to
                ),
                needle,
            );
        }
    }
    if let Some(prev) = from_used.insert(c.from.as_str(), ci) {
        v.push(
            &format!("{cpath}.from"),
            &format!("junction \"{}\" already feeds connectors[{prev}]", c.from),
            needle,
        );
    }
    if let Some(prev) = to_used.insert(c.to.as_str(), ci) {
        v.push(
            &format!("{cpath}.to"),
            &format!("merge \"{}\" is already fed by connectors[{prev}]", c.to),
            needle,
        );
    }
}

/// Junctions and merges no connector uses: a plant must not leave them dangling.
fn dangling_nodes(
    v: &mut Validator<'_>,
    names: &HashMap<&str, (usize, usize, NodeKind)>,
    (from_used, to_used): (&EndsUsed<'_>, &EndsUsed<'_>),
) {
    let mut dangling: Vec<(&str, &(usize, usize, NodeKind))> = names
        .iter()
        .filter(|(name, (_, _, k))| match k {
            NodeKind::Junction => !from_used.contains_key(*name),
            NodeKind::Merge => !to_used.contains_key(*name),
            _ => false,
        })
        .map(|(n, i)| (*n, i))
        .collect();
    dangling.sort_by_key(|(_, (l, n, _))| (*l, *n));
    for (name, (li, ni, k)) in dangling {
        v.push(
            &format!("loops[{li}].nodes[{ni}]"),
            &format!("{k:?} \"{name}\" has no connector"),
            &quoted(name),
        );
    }
}

/// What the walk over the loops gathers for the plant-wide checks.
#[derive(Default)]
struct LoopTally<'a> {
    /// Pallet places in point buffers.
    buffers: u64,
    /// Every node by name: loop, index, kind.
    names: HashMap<&'a str, (usize, usize, NodeKind)>,
    /// Pallet places on loop segments.
    loop_capacity: u64,
    /// The outgoing points' valid demand weights, summed.
    demand_sum: f64,
    /// Nodes per kind.
    counts: HashMap<NodeKind, usize>,
}

fn quoted(s: &str) -> String {
    format!("\"{s}\"")
}

struct Validator<'a> {
    out: Vec<Problem>,
    source: Option<&'a str>,
    /// A length or count was out of its range (so sums are not news).
    out_of_range: bool,
}

impl Validator<'_> {
    fn push(&mut self, path: &str, message: &str, needle: &str) {
        let line = self.source.and_then(|s| {
            s.lines()
                .position(|l| l.contains(needle) && !l.trim_start().starts_with("//"))
                .map(|i| i + 1)
        });
        self.out.push(Problem {
            path: path.to_string(),
            line,
            message: message.to_string(),
        });
    }
    /// `0 < x <= hi`.
    fn upto(&mut self, path: &str, x: f64, hi: f64, unit: &str, needle: &str) {
        if !(x.is_finite() && x > 0.0 && x <= hi) {
            self.out_of_range = true;
            self.push(
                path,
                &format!("must be > 0 and at most {hi}{} (got {x:?})", spaced(unit)),
                needle,
            );
        }
    }
    /// `lo <= x <= hi`.
    fn within(&mut self, path: &str, x: f64, (lo, hi): (f64, f64), unit: &str, needle: &str) {
        if !in_range(x, (lo, hi)) {
            self.push(
                path,
                &format!("must be in [{lo}, {hi}]{} (got {x:?})", spaced(unit)),
                needle,
            );
        }
    }
    /// A Poisson rate per hour.
    fn rate(&mut self, path: &str, x: f64, needle: &str) {
        let hi = limits::MAX_RATE_PER_HOUR;
        if !in_range(x, (0.0, hi)) {
            self.push(
                path,
                &format!("must be in [0, {hi}] per hour, at most one per 0.1 s tick on average (got {x:?})"),
                needle,
            );
        }
    }
    fn time(&mut self, path: &str, x: f64, needle: &str) {
        let hi = limits::MAX_TIME_S;
        if !(x.is_finite() && x > 0.0) {
            self.push(path, &format!("must be > 0 s (got {x:?})"), needle);
        } else if x > hi {
            self.push(path, &format!("must be at most {hi} s (got {x:?})"), needle);
        } else if ticks(x) < 1 {
            self.push(
                path,
                &format!("{x} s rounds to 0 ticks; the resolution is 0.1 s"),
                needle,
            );
        }
    }
    /// A buffer: 1 ..= MAX_PLACES pallets.
    fn count(&mut self, path: &str, x: u32, needle: &str) {
        let hi = limits::MAX_PLACES;
        if x == 0 {
            self.push(path, "must be at least 1", needle);
        } else if u64::from(x) > hi {
            self.out_of_range = true;
            self.push(
                path,
                &format!("must be in [1, {hi}] pallets (got {x:?})"),
                needle,
            );
        }
    }
    fn stock(&mut self, path: &str, x: u32, needle: &str) {
        let hi = limits::MAX_STOCK;
        if x > hi {
            self.push(path, &format!("must be in [0, {hi}] (got {x:?})"), needle);
        }
    }
}

fn in_range(x: f64, (lo, hi): (f64, f64)) -> bool {
    x.is_finite() && x >= lo && x <= hi
}

fn spaced(unit: &str) -> String {
    if unit.is_empty() {
        String::new()
    } else {
        format!(" {unit}")
    }
}

/// The text of `layouts/three_loop.ron`, embedded so the binary runs anywhere.
pub const THREE_LOOP: &str = include_str!("../../layouts/three_loop.ron");
/// The text of `layouts/tiny.ron`.
pub const TINY: &str = include_str!("../../layouts/tiny.ron");
