//! Bottleneck analysis: where a plant spends its time, and what limits it.
//!
//! [`analyze`] runs one policy on several seeds with per-segment occupancy
//! samples and the event log switched on, and reports, averaged over seeds:
//! every point's busy / blocked / starved fractions and its rate against its
//! capacity; every junction's service load and its connector's flow, fill and
//! overrides; every segment's occupancy over time and its flow against the
//! conveyor's pallet rate; recirculations per point; and the plant's
//! capacity bound ([`CapacityBound`]) with the achieved throughput as a
//! fraction of it ([`Measures`]). It then names the most loaded resources
//! and notes starvation and recirculation ([`Findings`]), as data:
//! [`crate::render::analysis`] writes them in words.

use crate::decision::AgentClass;
use crate::model::plant::{Plant, PointId, PointKind, NONE, TICKS_PER_HOUR, TICKS_PER_SECOND};
use crate::progress::Meter;
use crate::registry::RegistryError;
use crate::resume::Cells;
use crate::rng::Streams;
use crate::sim::engine::{LogKind, Sim};
use crate::sim::kpi::Kpis;
use crate::stats::{five_number, mean_ci, FiveNumber, MeanCi};
use crate::study::eval::Contender;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::sync::Arc;

/// What one analysed episode leaves behind.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
pub struct InstrumentedEpisode {
    /// The usual KPIs.
    pub kpis: Kpis,
    /// `[segment][sample]` pallets on each segment.
    pub segment_samples: Vec<Vec<u32>>,
    /// Pallets admitted to each segment.
    pub segment_admits: Vec<u64>,
    /// Recirculations per point (loaded pallets passing their destination).
    pub recirculations: Vec<u64>,
}

/// Runs one episode exactly as [`crate::sim::episode::run_episode`] does, with
/// occupancy samples and the event log on (neither changes the episode).
pub fn run_instrumented(
    plant: &Arc<Plant>,
    contender: &Contender,
    seed: u64,
) -> Result<InstrumentedEpisode, RegistryError> {
    let mut inc = contender.incoming.build(plant, AgentClass::Incoming)?;
    let mut jun = contender.junction.build(plant, AgentClass::Junction)?;
    let mut sim = Sim::new(plant.clone(), seed);
    sim.enable_segment_samples();
    sim.enable_log();
    let mut rng = Streams::new(seed).policy();
    sim.run(inc.as_mut(), jun.as_mut(), &mut rng);
    let kpis = sim.kpis();
    let segment_samples = sim.segment_samples().cloned().unwrap_or_default();
    let log = sim.take_log();
    let mut segment_admits = vec![0u64; plant.segments.len()];
    let mut recirculations = vec![0u64; plant.points.len()];
    // The segment a point releases onto, indexed by segment.
    let mut feeder = vec![NONE; plant.segments.len()];
    for (i, p) in plant.points.iter().enumerate() {
        feeder[p.seg_out.index()] = i as u32;
    }
    for r in log.iter().filter(|r| r.kind == LogKind::Admit) {
        let s = r.entity as usize;
        segment_admits[s] += 1;
        // A pallet still addressed to the point it is leaving passed it: the
        // engine's definition of a recirculation.
        let p = feeder[s];
        if p != NONE && r.info == p {
            recirculations[p as usize] += 1;
        }
    }
    Ok(InstrumentedEpisode {
        kpis,
        segment_samples,
        segment_admits,
        recirculations,
    })
}

/// A point's load, averaged over seeds.
#[derive(Debug, Clone, Serialize)]
pub struct PointUse {
    /// Name.
    pub name: String,
    /// Its kind (serialised as its word).
    pub kind: PointKind,
    /// Its loop.
    pub loop_name: String,
    /// Fraction of time processing.
    pub busy: f64,
    /// Fraction of time holding a finished pallet its exit cannot take.
    pub blocked: f64,
    /// Fraction of time idle while work waits for an empty pallet.
    pub starved: f64,
    /// Jobs per hour (loadings, put-aways + retrievals, shipments).
    pub jobs_per_hour: f64,
    /// Jobs per hour it could do if never idle nor blocked.
    pub rate_per_hour: f64,
    /// Work offered per hour: goods arriving (incoming), orders for it
    /// (outgoing); None for storages (their work depends on dispatching).
    pub offered_per_hour: Option<f64>,
    /// Mean pallets in its buffer.
    pub mean_buffer: f64,
    /// Buffer capacity.
    pub buffer_cap: u32,
    /// Most pallets in the buffer at once, over all seeds.
    pub max_buffer: u32,
    /// Loaded pallets per hour that passed it because its buffer was full.
    pub recirculations_per_hour: f64,
}

/// A junction and its connector, averaged over seeds.
#[derive(Debug, Clone, Serialize)]
pub struct JunctionUse {
    /// Junction name.
    pub name: String,
    /// `J -> M`.
    pub connector: String,
    /// Pallets served per hour.
    pub served_per_hour: f64,
    /// Service rate per hour (1 / service time).
    pub service_rate_per_hour: f64,
    /// Fraction of time serving.
    pub busy: f64,
    /// Fraction of time holding a served pallet no output could take.
    pub blocked: f64,
    /// Pallets sent across per hour.
    pub crossed_per_hour: f64,
    /// Connector rate per hour (1 / headway).
    pub connector_rate_per_hour: f64,
    /// Empty-pallet decisions overridden per hour.
    pub overrides_per_hour: f64,
    /// Loaded pallets sent off their shortest path per hour.
    pub detours_per_hour: f64,
    /// Connector cap.
    pub connector_cap: u32,
    /// Mean pallets on the connector.
    pub connector_mean: f64,
    /// Fraction of samples with the connector at its cap.
    pub connector_full: f64,
}

/// A conveyor segment or connector, averaged over seeds.
#[derive(Debug, Clone, Serialize)]
pub struct SegmentUse {
    /// `from -> to`.
    pub name: String,
    /// Loop name, or `connector`.
    pub loop_name: String,
    /// Capacity.
    pub cap: u32,
    /// Mean pallets on it (over samples).
    pub mean: f64,
    /// Most pallets seen in a sample.
    pub max: u32,
    /// Fraction of samples at capacity.
    pub full: f64,
    /// Pallets admitted per hour.
    pub flow_per_hour: f64,
    /// Most pallets it can admit per hour (1 / headway).
    pub rate_per_hour: f64,
    /// Mean pallets at each sample (averaged over seeds).
    pub occupancy: Vec<f64>,
}

/// One term of the capacity bound.
#[derive(Debug, Clone, Serialize)]
pub struct BoundTerm {
    /// What it is.
    pub name: String,
    /// Its value, per hour.
    pub per_hour: f64,
}

/// An upper bound on throughput per hour, from stations' and connectors'
/// rates.
///
/// * **Station bound** (policy-free): with `a = sum over incoming points of
///   min(goods rate, loading rate)`, `b = sum over outgoing points of
///   min(order rate for it, unloading rate)`, `c = sum of storage rates`
///   (each put-away and each retrieval occupies a storage for one process
///   time) and `s0 = initial stock per hour of horizon`:
///   put-aways `P <= a`, shipments `S <= b` and `S <= P + s0`, and
///   `P + S <= c`; the bound is the largest `P + S`, `min(a + min(b, a + s0), c)`.
/// * **Connector and conveyor bounds** (at the analysed traffic mix): a
///   resource with rate `mu` that handled `x` pallets per hour while the
///   plant achieved throughput `X` bounds throughput by `X mu / x` (the
///   operational bottleneck law: if the mix stayed the same, throughput could
///   grow until that resource saturated). Applied to every junction's server,
///   every connector and every loop segment.
///
/// The bound is the least of all terms.
#[derive(Debug, Clone, Serialize)]
pub struct CapacityBound {
    /// The bound, per hour.
    pub per_hour: f64,
    /// The resource that sets it.
    pub limiting: String,
    /// Station bound, per hour.
    pub stations_per_hour: f64,
    /// Least connector or junction bound, per hour (None without connectors).
    pub connectors_per_hour: Option<f64>,
    /// Least loop-conveyor bound, per hour.
    pub conveyors_per_hour: Option<f64>,
    /// The terms behind the station bound and each resource's bound.
    pub terms: Vec<BoundTerm>,
    /// The definition, in words (for JSON readers).
    pub definition: String,
}

/// A loaded resource: which, what kind, and how close to its limit it runs.
/// [`crate::render::analysis`] writes its sentence from the numbers of the
/// point, junction or segment it names.
#[derive(Debug, Clone, Serialize)]
pub struct Binding {
    /// Point, junction, connector or segment name (as in
    /// [`CapacityBound::limiting`]).
    pub resource: String,
    /// What it is (serialised as `kind` and its fields).
    #[serde(flatten)]
    pub load: Load,
    /// How close to its limit it runs, 0..1 (occupied fraction, rate
    /// utilisation or time full, whichever is largest).
    pub score: f64,
}

/// The kind of a loaded resource, with the index of the measure it speaks
/// of (into [`Measures::points`], [`Measures::junctions`] or
/// [`Measures::segments`]) and what its score was made of.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
#[serde(tag = "kind", rename_all = "lowercase")]
pub enum Load {
    /// A point, occupied (busy + blocked) `score` of the time.
    Point {
        /// Index into [`Measures::points`].
        point: usize,
    },
    /// A junction's server, occupied (busy + blocked) `score` of the time.
    Junction {
        /// Index into [`Measures::junctions`].
        junction: usize,
    },
    /// A junction's connector; the score is the larger of `utilisation` and
    /// the share of samples it was full.
    Connector {
        /// Index into [`Measures::junctions`].
        junction: usize,
        /// Pallets crossed / the connector's rate.
        utilisation: f64,
    },
    /// A loop's busiest conveyor segment; the score is the larger of
    /// `utilisation` and the share of samples it was full.
    Conveyor {
        /// Index into [`Measures::segments`].
        segment: usize,
        /// Pallets admitted / the segment's rate.
        utilisation: f64,
    },
}

/// What the most loaded resources do not say.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(tag = "kind", rename_all = "lowercase")]
pub enum Note {
    /// Points that waited for empty pallets 10 % of the time or more, most
    /// starved first (six at most).
    Starved {
        /// Indices into [`Measures::points`].
        points: Vec<usize>,
    },
    /// Loaded pallets that found their destination's buffer full and went
    /// round again.
    Recirculation {
        /// All points together, per hour.
        per_hour: f64,
        /// The points where most did, most first (five at most): indices
        /// into [`Measures::points`].
        points: Vec<usize>,
    },
}

/// What [`analyze`] measures, averaged over seeds.
#[derive(Debug, Clone, Serialize)]
pub struct Measures {
    /// Layout name.
    pub layout: String,
    /// Incoming policy.
    pub policy: String,
    /// Seeds.
    pub seeds: Vec<u64>,
    /// Horizon, hours.
    pub hours: f64,
    /// Throughput per episode.
    pub throughput: FiveNumber,
    /// Mean throughput and its 95 % interval.
    pub throughput_mean: MeanCi,
    /// Median throughput per hour.
    pub throughput_per_hour: f64,
    /// Episodes that gridlocked.
    pub gridlocks: usize,
    /// The capacity bound.
    pub bound: CapacityBound,
    /// Median throughput per hour / bound.
    pub fraction_of_bound: f64,
    /// Per point.
    pub points: Vec<PointUse>,
    /// Per junction and connector.
    pub junctions: Vec<JunctionUse>,
    /// Per segment (loop segments, then connectors).
    pub segments: Vec<SegmentUse>,
    /// Seconds between occupancy samples.
    pub sample_every_s: f64,
    /// Mean pallets per loop at each sample.
    pub loop_pallets: Vec<(String, Vec<f64>)>,
}

/// What the measures say, as data (the words are
/// [`crate::render::analysis`]'s).
#[derive(Debug, Clone, Serialize)]
pub struct Findings {
    /// The most loaded resources, most loaded first (six at most).
    pub binding: Vec<Binding>,
    /// Other findings (starvation, recirculation).
    pub notes: Vec<Note>,
}

/// Everything [`analyze`] finds; serialised as one object, the measures'
/// fields then the findings' (`analyze --json` writes
/// [`crate::render::analysis::analysis_json`], which adds each finding's
/// sentence).
#[derive(Debug, Clone, Serialize)]
pub struct Analysis {
    /// What was measured.
    #[serde(flatten)]
    pub measures: Measures,
    /// What it says.
    #[serde(flatten)]
    pub findings: Findings,
}

fn mean<T: Copy + Into<f64>>(it: impl Iterator<Item = T>) -> f64 {
    let (s, n) = it.fold((0.0, 0usize), |(s, n), x| (s + x.into(), n + 1));
    if n == 0 {
        0.0
    } else {
        s / n as f64
    }
}

fn seg_name(plant: &Plant, s: usize) -> String {
    let g = &plant.segments[s];
    format!("{} -> {}", plant.nodes[g.from].name, plant.nodes[g.to].name)
}

/// Runs `contender` on `seeds` (in parallel) and analyses the episodes,
/// each a unit `{seed}` of `cells` (call its `finish` before using the
/// analysis).
pub fn analyze(
    plant: &Arc<Plant>,
    contender: &Contender,
    seeds: &[u64],
    pb: &dyn Meter,
    cells: &Cells,
) -> Result<Analysis, RegistryError> {
    let eps: Vec<InstrumentedEpisode> = seeds
        .par_iter()
        .map(|&s| {
            let e = cells.try_cell(&s.to_string(), || run_instrumented(plant, contender, s));
            pb.inc(1);
            e
        })
        .collect::<Result<_, _>>()?;
    Ok(summarize_episodes(plant, &contender.label, seeds, &eps))
}

/// The analysis of already-run episodes (one per seed).
pub fn summarize_episodes(
    plant: &Plant,
    policy: &str,
    seeds: &[u64],
    eps: &[InstrumentedEpisode],
) -> Analysis {
    let tp: Vec<f64> = eps.iter().map(|e| e.kpis.throughput as f64).collect();
    let tp_h: Vec<f64> = eps
        .iter()
        .map(|e| e.kpis.throughput as f64 / hours_of(e))
        .collect();
    let tp_per_hour = five_number(&tp_h).median;
    let horizon_h = plant.horizon as f64 / TICKS_PER_HOUR;

    let points = point_uses(plant, eps);
    let segments = segment_uses(plant, eps);
    let junctions = junction_uses(plant, eps);
    let bound = capacity_bound(plant, tp_per_hour, &junctions, &segments, horizon_h);
    let loop_pallets = loop_pallet_series(plant, eps);
    let measures = Measures {
        layout: plant.name.clone(),
        policy: policy.to_string(),
        seeds: seeds.to_vec(),
        hours: horizon_h,
        throughput: five_number(&tp),
        throughput_mean: mean_ci(&tp),
        throughput_per_hour: tp_per_hour,
        gridlocks: eps.iter().filter(|e| e.kpis.gridlock.is_some()).count(),
        fraction_of_bound: if bound.per_hour > 0.0 {
            tp_per_hour / bound.per_hour
        } else {
            f64::NAN
        },
        bound,
        points,
        junctions,
        segments,
        sample_every_s: eps
            .first()
            .map_or(60.0, |e| e.kpis.sample_every as f64 / TICKS_PER_SECOND),
        loop_pallets,
    };
    Analysis {
        findings: findings(plant, &measures),
        measures,
    }
}

/// An episode's length in hours.
fn hours_of(e: &InstrumentedEpisode) -> f64 {
    (e.kpis.ticks.max(1) as f64) / TICKS_PER_HOUR
}

/// The mean over episodes of a count per hour.
fn per_h(eps: &[InstrumentedEpisode], f: &dyn Fn(&InstrumentedEpisode) -> f64) -> f64 {
    mean(eps.iter().map(|e| f(e) / hours_of(e)))
}

/// Every point's time shares, rates and buffer, averaged over episodes.
fn point_uses(plant: &Plant, eps: &[InstrumentedEpisode]) -> Vec<PointUse> {
    let points: Vec<PointUse> = plant
        .points
        .iter()
        .enumerate()
        .map(|(i, p)| {
            let k = |e: &InstrumentedEpisode| e.kpis.points[i].clone();
            let jobs = per_h(eps, &|e| {
                let q = &e.kpis.points[i];
                (q.completions
                    + if p.kind == PointKind::Storage {
                        q.retrievals
                    } else {
                        0
                    }) as f64
            });
            let offered = match p.kind {
                PointKind::Incoming => Some(p.arrival_rate_per_tick * TICKS_PER_HOUR),
                PointKind::Outgoing => {
                    Some(plant.order_rate_per_tick * TICKS_PER_HOUR * p.demand_weight)
                }
                PointKind::Storage => None,
            };
            PointUse {
                name: plant.point_name(PointId::at(i)).to_string(),
                kind: p.kind,
                loop_name: plant.loops[p.loop_id].name.clone(),
                busy: mean(eps.iter().map(|e| k(e).busy)),
                blocked: mean(eps.iter().map(|e| k(e).blocked)),
                starved: mean(eps.iter().map(|e| k(e).starved)),
                jobs_per_hour: jobs,
                rate_per_hour: TICKS_PER_HOUR / p.process.max(1) as f64,
                offered_per_hour: offered,
                mean_buffer: mean(eps.iter().map(|e| k(e).mean_buffer)),
                buffer_cap: p.buffer,
                max_buffer: eps.iter().map(|e| k(e).max_buffer).max().unwrap_or(0),
                recirculations_per_hour: per_h(eps, &|e| e.recirculations[i] as f64),
            }
        })
        .collect();
    points
}
/// The share of samples in which segment `s` was full, averaged over episodes.
fn full_frac(plant: &Plant, eps: &[InstrumentedEpisode], s: usize) -> f64 {
    let cap = plant.segments[s].cap;
    mean(eps.iter().map(|e| {
        let v = e
            .segment_samples
            .get(s)
            .map(|v| v.as_slice())
            .unwrap_or(&[]);
        if v.is_empty() {
            0.0
        } else {
            v.iter().filter(|&&x| x >= cap).count() as f64 / v.len() as f64
        }
    }))
}
/// Every segment's fill (over time and on average) and flow.
fn segment_uses(plant: &Plant, eps: &[InstrumentedEpisode]) -> Vec<SegmentUse> {
    let n_samples = eps
        .iter()
        .map(|e| e.segment_samples.first().map_or(0, |v| v.len()))
        .max()
        .unwrap_or(0);
    let segments: Vec<SegmentUse> = (0..plant.segments.len())
        .map(|s| {
            let g = &plant.segments[s];
            let occupancy: Vec<f64> =
                (0..n_samples)
                    .map(|t| {
                        mean(eps.iter().filter_map(|e| {
                            e.segment_samples.get(s).and_then(|v| v.get(t)).copied()
                        }))
                    })
                    .collect();
            SegmentUse {
                name: seg_name(plant, s),
                loop_name: if g.is_connector() {
                    "connector".into()
                } else {
                    plant.loops[g.loop_id].name.clone()
                },
                cap: g.cap,
                mean: mean(occupancy.iter().copied()),
                max: eps
                    .iter()
                    .filter_map(|e| {
                        e.segment_samples
                            .get(s)
                            .and_then(|v| v.iter().max())
                            .copied()
                    })
                    .max()
                    .unwrap_or(0),
                full: full_frac(plant, eps, s),
                flow_per_hour: per_h(eps, &|e| e.segment_admits[s] as f64),
                rate_per_hour: TICKS_PER_HOUR / g.headway.max(1) as f64,
                occupancy,
            }
        })
        .collect();
    segments
}
/// Every junction's server and connector use.
fn junction_uses(plant: &Plant, eps: &[InstrumentedEpisode]) -> Vec<JunctionUse> {
    let junctions: Vec<JunctionUse> = plant
        .junctions
        .iter()
        .enumerate()
        .map(|(j, jn)| {
            let k = |e: &InstrumentedEpisode| e.kpis.junctions[j].clone();
            let conn = &plant.segments[jn.seg_cross];
            JunctionUse {
                name: plant.nodes[jn.node].name.clone(),
                connector: seg_name(plant, jn.seg_cross.index()),
                served_per_hour: per_h(eps, &|e| k(e).served as f64),
                service_rate_per_hour: TICKS_PER_HOUR / jn.process.max(1) as f64,
                busy: mean(eps.iter().map(|e| {
                    (k(e).served as f64 * jn.process as f64 / e.kpis.ticks.max(1) as f64).min(1.0)
                })),
                blocked: mean(
                    eps.iter()
                        .map(|e| k(e).blocked_ticks as f64 / e.kpis.ticks.max(1) as f64),
                ),
                crossed_per_hour: per_h(eps, &|e| k(e).crossed as f64),
                connector_rate_per_hour: TICKS_PER_HOUR / conn.headway.max(1) as f64,
                overrides_per_hour: per_h(eps, &|e| k(e).overrides as f64),
                detours_per_hour: per_h(eps, &|e| k(e).detours as f64),
                connector_cap: conn.cap,
                connector_mean: mean(eps.iter().map(|e| k(e).mean_connector)),
                connector_full: full_frac(plant, eps, jn.seg_cross.index()),
            }
        })
        .collect();
    junctions
}
/// Pallets on every loop over time, averaged over episodes.
fn loop_pallet_series(plant: &Plant, eps: &[InstrumentedEpisode]) -> Vec<(String, Vec<f64>)> {
    let loop_pallets = plant
        .loops
        .iter()
        .enumerate()
        .map(|(l, lp)| {
            let n = eps
                .iter()
                .map(|e| e.kpis.loops[l].samples.len())
                .max()
                .unwrap_or(0);
            let v = (0..n)
                .map(|t| {
                    mean(
                        eps.iter()
                            .filter_map(|e| e.kpis.loops[l].samples.get(t).copied()),
                    )
                })
                .collect();
            (lp.name.clone(), v)
        })
        .collect();
    loop_pallets
}

/// The capacity bound of [`CapacityBound`]; `achieved` is the analysed
/// throughput per hour, used to scale the connector and conveyor terms.
pub fn capacity_bound(
    plant: &Plant,
    achieved: f64,
    junctions: &[JunctionUse],
    segments: &[SegmentUse],
    horizon_h: f64,
) -> CapacityBound {
    let mut terms = Vec::new();
    let mut best = station_bound(plant, horizon_h, &mut terms);
    let stations = best.0;
    let (conn_min, conv_min) = traffic_bounds(
        plant,
        achieved,
        (junctions, segments),
        &mut terms,
        &mut best,
    );
    CapacityBound {
        per_hour: best.0,
        limiting: best.1,
        stations_per_hour: stations,
        connectors_per_hour: conn_min,
        conveyors_per_hour: conv_min,
        terms,
        definition: "least of: the station bound min(a + min(b, a + s0), c) with a = sum over incoming points of min(goods rate, loading rate), b = sum over outgoing points of min(order rate, unloading rate), c = sum of storage rates, s0 = initial stock per hour; and, for every junction server, connector and loop's busiest segment, achieved throughput x rate / pallets handled per hour (the throughput at which it would saturate at the analysed traffic mix)".into(),
    }
}

/// The station bound and its terms; the bound with the stations that set it.
fn station_bound(plant: &Plant, horizon_h: f64, terms: &mut Vec<BoundTerm>) -> (f64, String) {
    let rate = |p: &crate::model::plant::Point| TICKS_PER_HOUR / p.process.max(1) as f64;
    let (mut goods, mut load_cap, mut a) = (0.0, 0.0, 0.0);
    let (mut orders, mut unload_cap, mut b) = (0.0, 0.0, 0.0);
    let (mut c, mut stock) = (0.0, 0.0);
    for p in &plant.points {
        match p.kind {
            PointKind::Incoming => {
                let l = p.arrival_rate_per_tick * TICKS_PER_HOUR;
                goods += l;
                load_cap += rate(p);
                a += l.min(rate(p));
            }
            PointKind::Outgoing => {
                let d = plant.order_rate_per_tick * TICKS_PER_HOUR * p.demand_weight;
                orders += d;
                unload_cap += rate(p);
                b += d.min(rate(p));
            }
            PointKind::Storage => {
                c += rate(p);
                stock += p.initial_stock as f64;
            }
        }
    }
    let s0 = stock / horizon_h.max(1e-9);
    let stations = (a + b.min(a + s0)).min(c);
    let mut push = |n: String, v: f64| {
        terms.push(BoundTerm {
            name: n,
            per_hour: v,
        })
    };
    push("goods offered (all incoming points)".into(), goods);
    push("loading rate (all incoming points)".into(), load_cap);
    push(
        "put-aways possible: sum of min(goods, loading rate)".into(),
        a,
    );
    push("orders offered".into(), orders);
    push("unloading rate (all outgoing points)".into(), unload_cap);
    push(
        "shipments possible: sum of min(orders, unloading rate)".into(),
        b,
    );
    push(
        "storage rate (put-aways + retrievals, all storages)".into(),
        c,
    );
    push("initial stock per hour of horizon".into(), s0);
    push("station bound".into(), stations);

    (
        stations,
        station_limit(a, b, c, s0, goods, load_cap, orders, unload_cap),
    )
}
/// The junction, connector and conveyor terms at the analysed traffic mix;
/// `best` becomes the least bound so far. Returns the least connector and
/// conveyor terms.
fn traffic_bounds(
    plant: &Plant,
    achieved: f64,
    (junctions, segments): (&[JunctionUse], &[SegmentUse]),
    terms: &mut Vec<BoundTerm>,
    best: &mut (f64, String),
) -> (Option<f64>, Option<f64>) {
    let mut push = |n: String, v: f64| {
        terms.push(BoundTerm {
            name: n,
            per_hour: v,
        })
    };
    let mut conn_min: Option<f64> = None;
    for j in junctions {
        for (what, x, mu) in [
            (
                format!("junction {} service", j.name),
                j.served_per_hour,
                j.service_rate_per_hour,
            ),
            (
                format!("connector {}", j.connector),
                j.crossed_per_hour,
                j.connector_rate_per_hour,
            ),
        ] {
            if x > 0.0 {
                let v = achieved * mu / x;
                push(format!("{what} (at this traffic mix)"), v);
                conn_min = Some(conn_min.map_or(v, |m: f64| m.min(v)));
                if v < best.0 {
                    *best = (v, what);
                }
            }
        }
    }
    let mut conv_min: Option<f64> = None;
    for (li, lp) in plant.loops.iter().enumerate() {
        // The loop's busiest segment is the one that would saturate first.
        let top = lp
            .segments
            .iter()
            .filter_map(|&s| segments.get(s.index()))
            .filter(|s| s.flow_per_hour > 0.0)
            .max_by(|x, y| {
                (x.flow_per_hour / x.rate_per_hour).total_cmp(&(y.flow_per_hour / y.rate_per_hour))
            });
        if let Some(s) = top {
            let v = achieved * s.rate_per_hour / s.flow_per_hour;
            let what = format!("loop {} conveyor {}", plant.loops[li].name, s.name);
            push(format!("{what} (at this traffic mix)"), v);
            conv_min = Some(conv_min.map_or(v, |m: f64| m.min(v)));
            if v < best.0 {
                *best = (v, what);
            }
        }
    }
    (conn_min, conv_min)
}

#[allow(clippy::too_many_arguments)]
fn station_limit(
    a: f64,
    b: f64,
    c: f64,
    s0: f64,
    goods: f64,
    load: f64,
    orders: f64,
    unload: f64,
) -> String {
    if c <= a + b.min(a + s0) {
        return "storage points' rate".into();
    }
    let put = if load < goods {
        "incoming loading rate"
    } else {
        "goods arrivals"
    };
    let ship = if b + 1e-9 < orders {
        if unload < orders {
            "outgoing unloading rate"
        } else {
            "some outgoing points' unloading rate"
        }
    } else {
        "order arrivals"
    };
    if a + s0 < b {
        format!("{put} and stock")
    } else {
        format!("{put} + {ship}")
    }
}

/// The most loaded resources and the notes on `m`.
fn findings(plant: &Plant, m: &Measures) -> Findings {
    let mut b: Vec<Binding> = Vec::new();
    point_bindings(&m.points, &mut b);
    junction_bindings(&m.junctions, &mut b);
    conveyor_bindings(plant, &m.segments, &mut b);
    b.sort_by(|x, y| {
        y.score
            .total_cmp(&x.score)
            .then(x.resource.cmp(&y.resource))
    });
    b.truncate(6);
    Findings {
        binding: b,
        notes: findings_notes(&m.points),
    }
}
/// How occupied every point is.
fn point_bindings(points: &[PointUse], b: &mut Vec<Binding>) {
    for (i, p) in points.iter().enumerate() {
        b.push(Binding {
            resource: p.name.clone(),
            load: Load::Point { point: i },
            score: p.busy + p.blocked,
        });
    }
}
/// Every junction's server and its connector.
fn junction_bindings(junctions: &[JunctionUse], b: &mut Vec<Binding>) {
    for (i, j) in junctions.iter().enumerate() {
        b.push(Binding {
            resource: format!("junction {}", j.name),
            load: Load::Junction { junction: i },
            score: j.busy + j.blocked,
        });
        let use_ = j.crossed_per_hour / j.connector_rate_per_hour;
        b.push(Binding {
            resource: format!("connector {}", j.connector),
            load: Load::Connector {
                junction: i,
                utilisation: use_,
            },
            score: use_.max(j.connector_full),
        });
    }
}
/// Every loop's busiest conveyor segment: the one that would saturate first.
fn conveyor_bindings(plant: &Plant, segments: &[SegmentUse], b: &mut Vec<Binding>) {
    for lp in &plant.loops {
        let top = lp
            .segments
            .iter()
            .filter(|&&s| s.index() < segments.len())
            .max_by(|&&x, &&y| {
                let (x, y) = (&segments[x.index()], &segments[y.index()]);
                let sx = (x.flow_per_hour / x.rate_per_hour).max(x.full);
                let sy = (y.flow_per_hour / y.rate_per_hour).max(y.full);
                sx.total_cmp(&sy)
            });
        if let Some(&i) = top {
            let s = &segments[i.index()];
            let u = s.flow_per_hour / s.rate_per_hour;
            b.push(Binding {
                resource: format!("loop {} conveyor {}", lp.name, s.name),
                load: Load::Conveyor {
                    segment: i.index(),
                    utilisation: u,
                },
                score: u.max(s.full),
            });
        }
    }
}
/// What the bindings do not say: points starved for empty pallets, and
/// recirculation.
fn findings_notes(points: &[PointUse]) -> Vec<Note> {
    let mut notes = Vec::new();
    let mut starved: Vec<usize> = (0..points.len())
        .filter(|&i| points[i].starved >= 0.1)
        .collect();
    starved.sort_by(|&x, &y| points[y].starved.total_cmp(&points[x].starved));
    if !starved.is_empty() {
        starved.truncate(6);
        notes.push(Note::Starved { points: starved });
    }
    let total_recirc: f64 = points.iter().map(|p| p.recirculations_per_hour).sum();
    if total_recirc > 0.0 {
        let mut v: Vec<usize> = (0..points.len())
            .filter(|&i| points[i].recirculations_per_hour > 0.0)
            .collect();
        v.sort_by(|&x, &y| {
            points[y]
                .recirculations_per_hour
                .total_cmp(&points[x].recirculations_per_hour)
        });
        v.truncate(5);
        notes.push(Note::Recirculation {
            per_hour: total_recirc,
            points: v,
        });
    }
    notes
}
