//! A validated [`Layout`] compiled into flat, read-only arrays.
//!
//! The conveyor becomes a `petgraph` network once, at compile time: nodes are
//! points, junctions and merges, edges are segments and connectors weighted by
//! their travel ticks. Shortest paths are computed here, so that at run time a
//! routing decision is a table lookup and an order assignment a scan of a
//! pre-sorted list. Everything is indexed by a typed `u32` id
//! ([`crate::model::ids`]); a [`Plant`] is built once and shared
//! (`Arc<Plant>`) by every episode and thread.

pub use crate::model::ids::{JunctionId, LoopId, MergeId, NodeId, PalletId, PointId, SegmentId};
use crate::model::layout::{capacity, ticks, Layout, LayoutError, Loop, Node, NodeKind, Problem};
use petgraph::algo::dijkstra;
use petgraph::graph::{DiGraph, NodeIndex};
use std::path::{Path, PathBuf};

/// Simulation time in ticks of 0.1 s.
pub type Tick = i64;

pub use crate::model::layout::{TICKS_PER_HOUR, TICKS_PER_SECOND};

/// Sentinel for "no index" where an id is a bare `u32` (the event log, the
/// Python API); typed ids have their own `NONE` of the same value.
pub const NONE: u32 = u32::MAX;

/// The layout of an agent's observation (docs/semantics.md): the agent id,
/// then In(s) per storage, the connector load per junction and Out(s) - In(s)
/// per storage, each scaled into [0, 1]. Every reader and writer of
/// observations indexes them through this, so the order is written once.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ObsLayout {
    /// Storages of the plant.
    pub storages: usize,
    /// Junctions of the plant.
    pub junctions: usize,
}

impl ObsLayout {
    /// Index of the agent id.
    pub const AGENT: usize = 0;

    /// Numbers in an observation.
    #[inline]
    pub fn len(&self) -> usize {
        1 + 2 * self.storages + self.junctions
    }

    /// Never empty (the agent id is always there).
    pub fn is_empty(&self) -> bool {
        false
    }

    /// Index of In(s) of storage `k`.
    #[inline]
    pub fn in_s(&self, k: usize) -> usize {
        1 + k
    }

    /// Indices of In(s), storage by storage.
    #[inline]
    pub fn in_range(&self) -> std::ops::Range<usize> {
        1..1 + self.storages
    }

    /// Index of the load of junction `j`'s connector.
    #[inline]
    pub fn connector(&self, j: usize) -> usize {
        1 + self.storages + j
    }

    /// Indices of the connector loads, junction by junction.
    #[inline]
    pub fn connectors(&self) -> std::ops::Range<usize> {
        1 + self.storages..1 + self.storages + self.junctions
    }

    /// Index of Out(s) - In(s) of storage `k`.
    #[inline]
    pub fn out_in(&self, k: usize) -> usize {
        1 + self.storages + self.junctions + k
    }

    /// Indices of Out(s) - In(s), storage by storage.
    #[inline]
    pub fn out_in_range(&self) -> std::ops::Range<usize> {
        self.out_in(0)..self.len()
    }

    /// The global state's part of an observation: everything but the agent id.
    #[inline]
    pub fn state_range(&self) -> std::ops::Range<usize> {
        1..self.len()
    }
}

/// Kind of a point (a node that holds pallets in a buffer). Serialised and
/// displayed as its lower-case word (`incoming`, `storage`, `outgoing`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum PointKind {
    /// Goods are loaded onto empties here.
    Incoming,
    /// Stock is kept here.
    Storage,
    /// Orders are shipped here.
    Outgoing,
}

impl PointKind {
    /// Every kind, in layout order.
    pub const ALL: [PointKind; 3] = [PointKind::Incoming, PointKind::Storage, PointKind::Outgoing];

    /// The lower-case word.
    pub fn word(self) -> &'static str {
        match self {
            PointKind::Incoming => "incoming",
            PointKind::Storage => "storage",
            PointKind::Outgoing => "outgoing",
        }
    }
}

impl std::fmt::Display for PointKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.pad(self.word())
    }
}

/// What sits at a node.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum NodeRole {
    /// Index into [`Plant::points`].
    Point(PointId),
    /// Index into [`Plant::junctions`].
    Junction(JunctionId),
    /// Index into [`Plant::merges`].
    Merge(MergeId),
}

/// A node of the network.
#[derive(Debug, Clone)]
pub struct NodeInfo {
    /// Name from the layout.
    pub name: String,
    /// Loop index.
    pub loop_id: LoopId,
    /// What it is.
    pub role: NodeRole,
    /// Segment ending at this node on its loop.
    pub seg_in: SegmentId,
    /// Segment leaving this node on its loop.
    pub seg_out: SegmentId,
}

/// An accumulating conveyor piece: a loop segment or a connector.
#[derive(Debug, Clone)]
pub struct Segment {
    /// Node at the start.
    pub from: NodeId,
    /// Node at the end.
    pub to: NodeId,
    /// Most pallets on it at once.
    pub cap: u32,
    /// Ticks from entry to the end when unobstructed.
    pub travel: Tick,
    /// Minimum ticks between two entries (and between two departures).
    pub headway: Tick,
    /// Length in metres.
    pub length: f64,
    /// Loop it belongs to, or [`LoopId::NONE`] for a connector.
    pub loop_id: LoopId,
    /// Junction index for a connector, [`JunctionId::NONE`] otherwise.
    pub connector_of: JunctionId,
}

impl Segment {
    /// Whether this is a connector between loops.
    pub fn is_connector(&self) -> bool {
        !self.connector_of.is_none()
    }
}

/// A point: incoming, storage or outgoing.
#[derive(Debug, Clone)]
pub struct Point {
    /// Node index.
    pub node: NodeId,
    /// Kind.
    pub kind: PointKind,
    /// Processing ticks per pallet.
    pub process: Tick,
    /// Buffer capacity (the pallet in process included).
    pub buffer: u32,
    /// Segment whose end is this point.
    pub seg_in: SegmentId,
    /// Segment this point releases onto.
    pub seg_out: SegmentId,
    /// Loop index.
    pub loop_id: LoopId,
    /// Index within its kind (incoming agent id, storage action, outgoing id).
    pub local: u32,
    /// Goods per tick (incoming).
    pub arrival_rate_per_tick: f64,
    /// Initial stock (storage).
    pub initial_stock: u32,
    /// Normalised share of orders (outgoing).
    pub demand_weight: f64,
}

/// A divert with two outputs.
#[derive(Debug, Clone)]
pub struct Junction {
    /// Node index.
    pub node: NodeId,
    /// Service ticks.
    pub process: Tick,
    /// Loop segment feeding it.
    pub seg_in: SegmentId,
    /// Output 0: stay on the loop.
    pub seg_stay: SegmentId,
    /// Output 1: the connector.
    pub seg_cross: SegmentId,
    /// Its loop.
    pub loop_id: LoopId,
    /// The loop its connector leads to.
    pub other_loop: LoopId,
}

/// Where a connector joins a loop.
#[derive(Debug, Clone)]
pub struct Merge {
    /// Node index.
    pub node: NodeId,
    /// Loop segment feeding it (priority traffic).
    pub seg_loop: SegmentId,
    /// Connector feeding it.
    pub seg_conn: SegmentId,
    /// Segment leaving it.
    pub seg_out: SegmentId,
}

/// A loop.
#[derive(Debug, Clone)]
pub struct LoopInfo {
    /// Name from the layout.
    pub name: String,
    /// Circumference in metres.
    pub length: f64,
    /// Its segments, in travel order.
    pub segments: Vec<SegmentId>,
    /// Storage indices (actions) on it.
    pub storages: Vec<u32>,
}

/// The compiled plant. Read-only once built.
#[derive(Debug, Clone)]
pub struct Plant {
    /// Layout name.
    pub name: String,
    /// FNV-1a hash of the layout's canonical RON, for checkpoint metadata.
    pub layout_hash: u64,
    /// The layout it came from.
    pub layout: Layout,
    /// Episode length in ticks.
    pub horizon: Tick,
    /// Pallet count.
    pub pallets: u32,
    /// Orders per tick.
    pub order_rate_per_tick: f64,
    /// Nodes.
    pub nodes: Vec<NodeInfo>,
    /// Segments: loop segments loop by loop, then connectors.
    pub segments: Vec<Segment>,
    /// Points in layout order.
    pub points: Vec<Point>,
    /// Junctions in connector order (= junction agent order).
    pub junctions: Vec<Junction>,
    /// Merges in connector order.
    pub merges: Vec<Merge>,
    /// Loops.
    pub loops: Vec<LoopInfo>,
    /// Point index of each incoming agent.
    pub incoming: Vec<PointId>,
    /// Point index of each storage action.
    pub storages: Vec<PointId>,
    /// Loop of each storage action (what heuristics ask per decision, kept
    /// flat so that they need not go through `points`).
    pub storage_loop: Vec<LoopId>,
    /// Point index of each outgoing point.
    pub outgoing: Vec<PointId>,
    /// `dist[a * n + b]`: static travel ticks from node a to node b (segments'
    /// travel plus each junction's service on the way), `Tick::MAX` if none.
    pub dist: Vec<Tick>,
    /// `route[j * points + p]`: 1 if a loaded pallet at junction j for point p
    /// crosses, 0 if it stays (ties stay).
    pub route: Vec<u8>,
    /// For each outgoing point: storage indices sorted by travel time from the
    /// storage to it (then by index); `order_dist` holds the matching times.
    pub order_pref: Vec<Vec<u32>>,
    /// Travel ticks matching `order_pref`.
    pub order_dist: Vec<Vec<Tick>>,
    /// `loop_hops[a * loops + b]`: connectors to cross from loop a to loop b.
    pub loop_hops: Vec<u32>,
    /// Initial pallets per segment.
    pub initial: Vec<u32>,
    /// The network itself (node weights = node indices, edge weights = segment indices).
    pub graph: DiGraph<NodeId, SegmentId>,
    /// The layout file it was read from, if any: where its tuned constants
    /// are looked for (see [`crate::policy::tuned`]). Not part of the
    /// layout or its hash.
    pub layout_file: Option<PathBuf>,
}

crate::model::ids::indexed_by! {
    NodeId => NodeInfo;
    SegmentId => Segment;
    PointId => Point;
    JunctionId => Junction;
    MergeId => Merge;
    LoopId => LoopInfo;
}

/// `loops[l].nodes[n]` -> (l, n).
fn node_of_path(path: &str) -> Option<(usize, usize)> {
    let rest = path.strip_prefix("loops[")?;
    let (l, rest) = rest.split_once(']')?;
    let rest = rest.strip_prefix(".nodes[")?;
    let (n, _) = rest.split_once(']')?;
    Some((l.parse().ok()?, n.parse().ok()?))
}

fn fnv1a(s: &str) -> u64 {
    let mut h: u64 = 0xcbf29ce484222325;
    for b in s.bytes() {
        h ^= b as u64;
        h = h.wrapping_mul(0x100000001b3);
    }
    h
}

impl Plant {
    /// Loads, validates and compiles a layout file.
    pub fn load(path: &Path) -> Result<Plant, LayoutError> {
        Plant::load_with(path, Ok)
    }

    /// Loads a layout file, applies `change` to it (a horizon, overrides),
    /// validates and compiles it: the one loader of every command and of
    /// Python, so a problem in the file names its line wherever it is
    /// loaded. The plant keeps `path` as its layout file (where its tuned
    /// constants are looked for).
    pub fn load_with<E: From<LayoutError>>(
        path: &Path,
        change: impl FnOnce(Layout) -> Result<Layout, E>,
    ) -> Result<Plant, E> {
        let file = path.display().to_string();
        let text = crate::model::ronfile::read(path).map_err(LayoutError::from)?;
        let layout = change(Layout::from_str_checked(&text, &file)?)?;
        let names: Vec<Vec<String>> = layout
            .loops
            .iter()
            .map(|l| l.nodes.iter().map(|n| format!("\"{}\"", n.name)).collect())
            .collect();
        let plant = Plant::compile(layout, &file).map_err(|e| match e {
            LayoutError::Invalid { file, mut problems } => {
                // Graph problems name a node: point at the line that defines it.
                for p in problems.iter_mut().filter(|p| p.line.is_none()) {
                    let needle = node_of_path(&p.path).and_then(|(l, n)| names.get(l)?.get(n));
                    if let Some(needle) = needle {
                        p.line = text
                            .lines()
                            .position(|x| x.contains(needle.as_str()))
                            .map(|i| i + 1);
                    }
                }
                LayoutError::Invalid { file, problems }
            }
            other => other,
        });
        Ok(plant?.with_layout_file(Some(path)))
    }

    /// The embedded three-loop reference plant.
    pub fn three_loop() -> Plant {
        Plant::compile(Layout::three_loop(), "three_loop").expect("embedded layout compiles")
    }

    /// The embedded tiny plant.
    pub fn tiny() -> Plant {
        Plant::compile(Layout::tiny(), "tiny").expect("embedded layout compiles")
    }

    /// Number of agents: incoming points then junctions.
    pub fn n_agents(&self) -> usize {
        self.incoming.len() + self.junctions.len()
    }

    /// Length of an observation: id, In per storage, connector load per
    /// junction, Out - In per storage (see [`ObsLayout`]).
    pub fn obs_len(&self) -> usize {
        self.obs_layout().len()
    }

    /// Where each part of this plant's observations lies.
    pub fn obs_layout(&self) -> ObsLayout {
        ObsLayout {
            storages: self.storages.len(),
            junctions: self.junctions.len(),
        }
    }

    /// Static travel ticks from node a to node b.
    pub fn distance(&self, a: NodeId, b: NodeId) -> Tick {
        self.dist[a.index() * self.nodes.len() + b.index()]
    }

    /// Name of point p.
    pub fn point_name(&self, p: PointId) -> &str {
        &self.nodes[self.points[p].node].name
    }

    /// Name of the agent with global id `a`.
    pub fn agent_name(&self, a: usize) -> &str {
        if a < self.incoming.len() {
            self.point_name(self.incoming[a])
        } else {
            let j = &self.junctions[a - self.incoming.len()];
            &self.nodes[j.node].name
        }
    }

    /// Validates (again) and compiles a layout. `file` is used in messages.
    pub fn compile(layout: Layout, file: &str) -> Result<Plant, LayoutError> {
        let problems = layout.validate(None);
        if !problems.is_empty() {
            return Err(LayoutError::Invalid {
                file: file.to_string(),
                problems,
            });
        }
        let mut parts = Parts::from_loops(&layout);
        let (junctions, merges) = parts.add_connectors(&layout);
        debug_assert!(parts.junction_nodes == junctions.len() && parts.merge_nodes == merges.len());
        let (graph, dist) = parts.travel_times(&junctions);
        let problems = parts.reachability_problems(&dist);
        if !problems.is_empty() {
            return Err(LayoutError::Invalid {
                file: file.to_string(),
                problems,
            });
        }
        let route = parts.routes(&junctions, &dist);
        let (order_pref, order_dist) = parts.order_preferences(&dist);
        let loop_hops = loop_hops(parts.loops.len(), &junctions);
        let initial = spread_pallets(layout.pallets, &parts.segments);
        let canonical = ron::to_string(&layout).unwrap_or_default();
        let storage_loop = parts
            .storages
            .iter()
            .map(|&p| parts.points[p].loop_id)
            .collect();
        let Parts {
            nodes,
            segments,
            points,
            loops,
            incoming,
            storages,
            outgoing,
            ..
        } = parts;
        Ok(Plant {
            name: layout.name.clone(),
            layout_hash: fnv1a(&canonical),
            horizon: ticks(layout.horizon_s),
            pallets: layout.pallets,
            order_rate_per_tick: layout.orders.per_hour / TICKS_PER_HOUR,
            layout,
            nodes,
            segments,
            points,
            junctions,
            merges,
            loops,
            incoming,
            storages,
            storage_loop,
            outgoing,
            dist,
            route,
            order_pref,
            order_dist,
            loop_hops,
            initial,
            graph,
            layout_file: None,
        })
    }

    /// This plant as read from `file` (None: from no file), which decides
    /// where its tuned constants are looked for.
    pub fn with_layout_file(mut self, file: Option<&Path>) -> Plant {
        self.layout_file = file.map(Path::to_path_buf);
        self
    }

    /// Total pallets the loop segments hold (summed in `u64`; validation
    /// keeps it far below `u32::MAX`).
    pub fn loop_capacity(&self) -> u32 {
        let total: u64 = self
            .segments
            .iter()
            .filter(|s| !s.is_connector())
            .map(|s| u64::from(s.cap))
            .sum();
        u32::try_from(total).unwrap_or(u32::MAX)
    }

    /// A one-screen summary: counts, loop lengths, capacities, travel times.
    pub fn summary(&self) -> String {
        use std::fmt::Write;
        let mut s = String::new();
        let _ = writeln!(s, "layout {} (hash {:016x})", self.name, self.layout_hash);
        let _ = writeln!(
            s,
            "  {} loops, {} incoming, {} storage, {} outgoing, {} junctions, {} segments + {} connectors",
            self.loops.len(),
            self.incoming.len(),
            self.storages.len(),
            self.outgoing.len(),
            self.junctions.len(),
            self.segments.len() - self.junctions.len(),
            self.junctions.len()
        );
        let _ = writeln!(
            s,
            "  {} pallets; loop segments hold {}, connectors {}, point buffers {}",
            self.pallets,
            self.loop_capacity(),
            self.segments
                .iter()
                .filter(|x| x.is_connector())
                .map(|x| u64::from(x.cap))
                .sum::<u64>(),
            self.points.iter().map(|p| u64::from(p.buffer)).sum::<u64>()
        );
        for l in &self.loops {
            let cap: u64 = l
                .segments
                .iter()
                .map(|&x| u64::from(self.segments[x].cap))
                .sum();
            let lap: Tick = l.segments.iter().map(|&x| self.segments[x].travel).sum();
            let _ = writeln!(
                s,
                "  loop {}: {} m, {} segments, holds {cap}, lap {:.1} s, {} storages",
                l.name,
                l.length,
                l.segments.len(),
                lap as f64 / TICKS_PER_SECOND,
                l.storages.len()
            );
        }
        for j in &self.junctions {
            let c = &self.segments[j.seg_cross];
            let _ = writeln!(
                s,
                "  connector {} -> {}: {} m, cap {}, {:.1} s",
                self.nodes[c.from].name,
                self.nodes[c.to].name,
                c.length,
                c.cap,
                c.travel as f64 / TICKS_PER_SECOND
            );
        }
        let mut min_in_st = Tick::MAX;
        let mut max_in_st = 0;
        for &i in &self.incoming {
            for &st in &self.storages {
                let d = self.distance(self.points[i].node, self.points[st].node);
                min_in_st = min_in_st.min(d);
                max_in_st = max_in_st.max(d);
            }
        }
        let _ = writeln!(
            s,
            "  travel incoming -> storage: min {:.1} s, max {:.1} s",
            min_in_st as f64 / TICKS_PER_SECOND,
            max_in_st as f64 / TICKS_PER_SECOND
        );
        for (k, &o) in self.outgoing.iter().enumerate() {
            let _ = writeln!(
                s,
                "  {}: {:.0}% of orders, nearest storage {} at {:.1} s",
                self.point_name(o),
                self.points[o].demand_weight * 100.0,
                self.point_name(self.storages[self.order_pref[k][0] as usize]),
                self.order_dist[k][0] as f64 / TICKS_PER_SECOND
            );
        }
        s
    }
}

/// What [`Plant::compile`] builds from the loops and connectors before the
/// travel-time tables: the fields of [`Plant`] of the same names.
struct Parts {
    nodes: Vec<NodeInfo>,
    segments: Vec<Segment>,
    points: Vec<Point>,
    loops: Vec<LoopInfo>,
    incoming: Vec<PointId>,
    storages: Vec<PointId>,
    outgoing: Vec<PointId>,
    /// Junction and merge nodes met on the loops, to check that every one
    /// got its connector.
    junction_nodes: usize,
    merge_nodes: usize,
}

impl Parts {
    /// Nodes, loop segments, points and loops, loop by loop, with each
    /// node's and point's incoming segment filled in.
    fn from_loops(layout: &Layout) -> Parts {
        let mut parts = Parts {
            nodes: Vec::new(),
            segments: Vec::new(),
            points: Vec::new(),
            loops: Vec::new(),
            incoming: Vec::new(),
            storages: Vec::new(),
            outgoing: Vec::new(),
            junction_nodes: 0,
            merge_nodes: 0,
        };
        let demand_total: f64 = layout
            .loops
            .iter()
            .flat_map(|l| l.nodes.iter())
            .filter_map(|n| n.demand_weight)
            .sum();
        for (li, lp) in layout.loops.iter().enumerate() {
            parts.add_loop(layout, li, lp, demand_total);
        }
        // A node's incoming segment is only known once its predecessor's
        // segment exists (the first node's: once the loop closes).
        for (s, seg) in parts.segments.iter().enumerate() {
            parts.nodes[seg.to].seg_in = SegmentId::at(s);
        }
        for p in parts.points.iter_mut() {
            p.seg_in = parts.nodes[p.node].seg_in;
        }
        parts
    }

    /// One loop: a node and the segment leaving it per layout node.
    fn add_loop(&mut self, layout: &Layout, li: usize, lp: &Loop, demand_total: f64) {
        let pitch = layout.conveyor.pitch;
        let speed = lp.speed.unwrap_or(layout.conveyor.speed);
        let first = self.nodes.len();
        let k = lp.nodes.len();
        let loop_id = LoopId::at(li);
        let mut info = LoopInfo {
            name: lp.name.clone(),
            length: lp.length,
            segments: Vec::new(),
            storages: Vec::new(),
        };
        for (ni, n) in lp.nodes.iter().enumerate() {
            let id = NodeId::at(first + ni);
            let next = NodeId::at(first + (ni + 1) % k);
            let len = if ni + 1 < k {
                lp.nodes[ni + 1].at - n.at
            } else {
                lp.length - n.at + lp.nodes[0].at
            };
            let seg = SegmentId::at(self.segments.len());
            self.segments.push(Segment {
                from: id,
                to: next,
                cap: capacity(len, pitch),
                travel: ticks(len / speed).max(1),
                headway: ticks(pitch / speed).max(1),
                length: len,
                loop_id,
                connector_of: JunctionId::NONE,
            });
            info.segments.push(seg);
            // Junctions and merges get their indices from their connectors.
            let role = match n.kind {
                NodeKind::Incoming | NodeKind::Storage | NodeKind::Outgoing => {
                    let p = self.add_point(layout, n, loop_id, id, seg, demand_total);
                    if n.kind == NodeKind::Storage {
                        info.storages.push(self.storages.len() as u32 - 1);
                    }
                    NodeRole::Point(p)
                }
                NodeKind::Junction => {
                    self.junction_nodes += 1;
                    NodeRole::Junction(JunctionId::NONE)
                }
                NodeKind::Merge => {
                    self.merge_nodes += 1;
                    NodeRole::Merge(MergeId::NONE)
                }
            };
            self.nodes.push(NodeInfo {
                name: n.name.clone(),
                loop_id,
                role,
                seg_in: SegmentId::NONE,
                seg_out: seg,
            });
        }
        self.loops.push(info);
    }

    /// The point at node `id` (releasing onto segment `seg`), its defaults
    /// filled in from the layout; returns its index.
    fn add_point(
        &mut self,
        layout: &Layout,
        n: &Node,
        loop_id: LoopId,
        id: NodeId,
        seg: SegmentId,
        demand_total: f64,
    ) -> PointId {
        let p = PointId::at(self.points.len());
        let (kind, process, buffer, local) = match n.kind {
            NodeKind::Incoming => {
                self.incoming.push(p);
                (
                    PointKind::Incoming,
                    n.process_s.unwrap_or(layout.incoming.process_s),
                    n.buffer.unwrap_or(layout.incoming.buffer),
                    self.incoming.len() - 1,
                )
            }
            NodeKind::Storage => {
                self.storages.push(p);
                (
                    PointKind::Storage,
                    n.process_s.unwrap_or(layout.storage.process_s),
                    n.buffer.unwrap_or(layout.storage.buffer),
                    self.storages.len() - 1,
                )
            }
            _ => {
                self.outgoing.push(p);
                (
                    PointKind::Outgoing,
                    n.process_s.unwrap_or(layout.outgoing.process_s),
                    n.buffer.unwrap_or(layout.outgoing.buffer),
                    self.outgoing.len() - 1,
                )
            }
        };
        self.points.push(Point {
            node: id,
            kind,
            process: ticks(process),
            buffer,
            seg_in: SegmentId::NONE,
            seg_out: seg,
            loop_id,
            local: local as u32,
            arrival_rate_per_tick: n
                .arrivals_per_hour
                .unwrap_or(layout.incoming.arrivals_per_hour)
                / TICKS_PER_HOUR,
            initial_stock: n.stock.unwrap_or(layout.storage.initial_stock),
            demand_weight: if demand_total > 0.0 {
                n.demand_weight.unwrap_or(0.0) / demand_total
            } else {
                0.0
            },
        });
        p
    }

    /// Index of the node named `name`, [`NodeId::NONE`] if there is none.
    fn node_by_name(&self, name: &str) -> NodeId {
        self.nodes
            .iter()
            .position(|n| n.name == name)
            .map_or(NodeId::NONE, NodeId::at)
    }

    /// The connector segments (after the loop segments), and the junction
    /// and merge at each connector's ends, in connector order.
    fn add_connectors(&mut self, layout: &Layout) -> (Vec<Junction>, Vec<Merge>) {
        let pitch = layout.conveyor.pitch;
        let mut junctions = Vec::new();
        let mut merges = Vec::new();
        for (ci, c) in layout.connectors.iter().enumerate() {
            let jn = self.node_by_name(&c.from);
            let mn = self.node_by_name(&c.to);
            let speed = c.speed.unwrap_or(layout.conveyor.speed);
            let seg = SegmentId::at(self.segments.len());
            let ji = JunctionId::at(ci);
            self.segments.push(Segment {
                from: jn,
                to: mn,
                cap: c.cap.unwrap_or_else(|| capacity(c.length, pitch)),
                travel: ticks(c.length / speed).max(1),
                headway: ticks(pitch / speed).max(1),
                length: c.length,
                loop_id: LoopId::NONE,
                connector_of: ji,
            });
            let (j_node, m_node) = (&self.nodes[jn], &self.nodes[mn]);
            let jdef = layout
                .loops
                .iter()
                .flat_map(|l| l.nodes.iter())
                .find(|n| n.name == c.from)
                .and_then(|n| n.process_s)
                .unwrap_or(layout.junction.process_s);
            junctions.push(Junction {
                node: jn,
                process: ticks(jdef),
                seg_in: j_node.seg_in,
                seg_stay: j_node.seg_out,
                seg_cross: seg,
                loop_id: j_node.loop_id,
                other_loop: m_node.loop_id,
            });
            merges.push(Merge {
                node: mn,
                seg_loop: m_node.seg_in,
                seg_conn: seg,
                seg_out: m_node.seg_out,
            });
            self.nodes[jn].role = NodeRole::Junction(ji);
            self.nodes[mn].role = NodeRole::Merge(MergeId::at(ci));
        }
        (junctions, merges)
    }

    /// The network, and all-pairs static travel times over it (see
    /// [`Plant::dist`]).
    fn travel_times(&self, junctions: &[Junction]) -> (DiGraph<NodeId, SegmentId>, Vec<Tick>) {
        let (nodes, segments) = (&self.nodes, &self.segments);
        let mut graph: DiGraph<NodeId, SegmentId> = DiGraph::new();
        let idx: Vec<NodeIndex> = NodeId::all(nodes.len())
            .map(|i| graph.add_node(i))
            .collect();
        for (s, seg) in segments.iter().enumerate() {
            graph.add_edge(idx[seg.from.index()], idx[seg.to.index()], SegmentId::at(s));
        }
        let n = nodes.len();
        let edge_cost = |s: SegmentId| -> Tick {
            let seg = &segments[s];
            let from = &nodes[seg.from];
            let service = match from.role {
                NodeRole::Junction(j) => junctions[j].process,
                _ => 0,
            };
            seg.travel + service
        };
        let mut dist = vec![Tick::MAX; n * n];
        for a in 0..n {
            let d = dijkstra(&graph, idx[a], None, |e| edge_cost(*e.weight()));
            for (node, cost) in d {
                dist[a * n + node.index()] = cost;
            }
        }
        (graph, dist)
    }

    /// One problem per point that cannot reach every other point, in point
    /// order.
    fn reachability_problems(&self, dist: &[Tick]) -> Vec<Problem> {
        let n = self.nodes.len();
        let mut problems = Vec::new();
        for a in &self.points {
            let missing: Vec<&NodeInfo> = self
                .points
                .iter()
                .filter(|b| dist[a.node.index() * n + b.node.index()] == Tick::MAX)
                .map(|b| &self.nodes[b.node])
                .collect();
            if !missing.is_empty() {
                problems.push(self.unreachable(a, &missing));
            }
        }
        problems
    }

    /// Why point `a` misses the nodes `missing`. On one loop every point
    /// reaches every other (validation bounds travel times, so no sum
    /// overflows), so a miss means no chain of connectors between loops.
    fn unreachable(&self, a: &Point, missing: &[&NodeInfo]) -> Problem {
        let (nodes, loops) = (&self.nodes, &self.loops);
        let first = nodes
            .iter()
            .position(|x| x.loop_id == a.loop_id)
            .unwrap_or(0);
        let own = &loops[a.loop_id].name;
        let names: Vec<&str> = missing.iter().map(|b| b.name.as_str()).collect();
        let mut other: Vec<&str> = missing
            .iter()
            .filter(|b| b.loop_id != a.loop_id)
            .map(|b| loops[b.loop_id].name.as_str())
            .collect();
        other.sort_unstable();
        other.dedup();
        let message = if other.is_empty() {
            format!(
                "{} cannot reach {} on its own loop {own}: travel times too long to represent",
                nodes[a.node].name,
                names.join(", ")
            )
        } else {
            format!(
                "{} cannot reach {}: no chain of connectors leads from loop {own} to loop {}; add a connector between their loops",
                nodes[a.node].name,
                names.join(", "),
                other.join(", ")
            )
        };
        Problem {
            path: format!("loops[{}].nodes[{}]", a.loop_id, a.node.index() - first),
            line: None,
            message,
        }
    }

    /// The static routing table (see [`Plant::route`]).
    fn routes(&self, junctions: &[Junction], dist: &[Tick]) -> Vec<u8> {
        let (points, segments) = (&self.points, &self.segments);
        let n = self.nodes.len();
        let np = points.len();
        let mut route = vec![0u8; junctions.len() * np];
        for (j, jn) in junctions.iter().enumerate() {
            for (p, pt) in points.iter().enumerate() {
                let (stay, cross) = (&segments[jn.seg_stay], &segments[jn.seg_cross]);
                let tgt = pt.node.index();
                let via = |first: Tick, from: usize| {
                    let rest = dist[from * n + tgt];
                    if rest == Tick::MAX {
                        Tick::MAX
                    } else {
                        first + rest
                    }
                };
                let d_stay = via(stay.travel, stay.to.index());
                let d_cross = via(cross.travel, cross.to.index());
                route[j * np + p] = u8::from(d_cross < d_stay);
            }
        }
        route
    }

    /// Per outgoing point, the storages nearest first and their travel
    /// times (see [`Plant::order_pref`]).
    fn order_preferences(&self, dist: &[Tick]) -> (Vec<Vec<u32>>, Vec<Vec<Tick>>) {
        let n = self.nodes.len();
        let points = &self.points;
        let mut order_pref = Vec::new();
        let mut order_dist = Vec::new();
        for &o in &self.outgoing {
            let on = points[o].node.index();
            let mut v: Vec<(Tick, u32)> = self
                .storages
                .iter()
                .enumerate()
                .map(|(k, &s)| (dist[points[s].node.index() * n + on], k as u32))
                .collect();
            v.sort();
            order_dist.push(v.iter().map(|x| x.0).collect());
            order_pref.push(v.iter().map(|x| x.1).collect());
        }
        (order_pref, order_dist)
    }
}

/// Connectors to cross between each pair of loops (see [`Plant::loop_hops`]),
/// breadth first from each loop.
fn loop_hops(nl: usize, junctions: &[Junction]) -> Vec<u32> {
    let mut loop_hops = vec![u32::MAX; nl * nl];
    for a in 0..nl {
        loop_hops[a * nl + a] = 0;
        let mut frontier = vec![a];
        let mut hops = 0;
        while !frontier.is_empty() {
            hops += 1;
            let mut next = Vec::new();
            for &l in &frontier {
                for j in junctions.iter().filter(|j| j.loop_id.index() == l) {
                    let b = j.other_loop.index();
                    if loop_hops[a * nl + b] == u32::MAX {
                        loop_hops[a * nl + b] = hops;
                        next.push(b);
                    }
                }
            }
            frontier = next;
        }
    }
    loop_hops
}

/// Pallets per segment in proportion to capacity, largest remainder first
/// (ties to the lower segment index). Connectors get none.
fn spread_pallets(pallets: u32, segments: &[Segment]) -> Vec<u32> {
    let total: u64 = segments
        .iter()
        .filter(|s| !s.is_connector())
        .map(|s| s.cap as u64)
        .sum();
    let mut out = vec![0u32; segments.len()];
    if total == 0 {
        return out;
    }
    let mut rema: Vec<(u64, usize)> = Vec::new();
    let mut given: u64 = 0;
    for (i, s) in segments.iter().enumerate() {
        if s.is_connector() {
            continue;
        }
        let num = pallets as u64 * s.cap as u64;
        out[i] = (num / total) as u32;
        given += out[i] as u64;
        rema.push((num % total, i));
    }
    rema.sort_by(|a, b| b.0.cmp(&a.0).then(a.1.cmp(&b.1)));
    for &(_, i) in rema.iter().take((pallets as u64 - given) as usize) {
        out[i] += 1;
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_observation_parts_tile_the_observation_in_order() {
        let p = Plant::three_loop();
        let l = p.obs_layout();
        let mut seen = vec![0u8; l.len()];
        seen[ObsLayout::AGENT] += 1;
        for i in l.in_range().chain(l.connectors()).chain(l.out_in_range()) {
            seen[i] += 1;
        }
        assert!(seen.iter().all(|&n| n == 1));
        assert_eq!(l.in_range().start, l.in_s(0));
        assert_eq!(l.connectors().start, l.in_range().end);
        assert_eq!(l.out_in_range().start, l.connectors().end);
        assert_eq!(l.state_range(), 1..p.obs_len());
        assert_eq!(l.len(), 1 + 2 * p.storages.len() + p.junctions.len());
    }
}
