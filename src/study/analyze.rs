//! Bottleneck analysis: where a plant spends its time, and what limits it.
//!
//! [`analyze`] runs one policy on several seeds with per-segment occupancy
//! samples and the event log switched on, and reports, averaged over seeds:
//! every point's busy / blocked / starved fractions and its rate against its
//! capacity; every junction's service load and its connector's flow, fill and
//! overrides; every segment's occupancy over time and its flow against the
//! conveyor's pallet rate; recirculations per point; and the plant's
//! capacity bound ([`CapacityBound`]) with the achieved throughput as a
//! fraction of it. It then names the most loaded resources in plain words.

use crate::decision::AgentClass;
use crate::model::plant::{Plant, PointKind, NONE};
use crate::registry::RegistryError;
use crate::render::svg::{num, ramp, ramp_legend, Anchor, Svg};
use crate::rng::Streams;
use crate::sim::engine::{LogKind, Sim};
use crate::sim::kpi::Kpis;
use crate::study::eval::Contender;
use crate::study::stats::{five_number, mean_ci, FiveNumber, MeanCi};
use indicatif::ProgressBar;
use rayon::prelude::*;
use serde::Serialize;
use std::fmt::Write as _;
use std::path::Path;
use std::sync::Arc;

/// What one analysed episode leaves behind.
#[derive(Debug, Clone)]
pub struct Episode {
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
) -> Result<Episode, RegistryError> {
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
        feeder[p.seg_out as usize] = i as u32;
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
    Ok(Episode {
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
    /// incoming, storage or outgoing.
    pub kind: String,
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

/// A loaded resource, in plain words.
#[derive(Debug, Clone, Serialize)]
pub struct Binding {
    /// Point, junction, connector or segment name.
    pub resource: String,
    /// point, junction, connector or conveyor.
    pub kind: String,
    /// How close to its limit it runs, 0..1 (occupied fraction, rate
    /// utilisation or time full, whichever is largest).
    pub score: f64,
    /// One sentence.
    pub text: String,
}

/// Everything [`analyze`] finds.
#[derive(Debug, Clone, Serialize)]
pub struct Analysis {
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
    /// The most loaded resources, most loaded first.
    pub binding: Vec<Binding>,
    /// Other findings (starvation, recirculation).
    pub notes: Vec<String>,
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
    format!(
        "{} -> {}",
        plant.nodes[g.from as usize].name, plant.nodes[g.to as usize].name
    )
}

/// Runs `contender` on `seeds` (in parallel) and analyses the episodes.
pub fn analyze(
    plant: &Arc<Plant>,
    contender: &Contender,
    seeds: &[u64],
    pb: &ProgressBar,
) -> Result<Analysis, RegistryError> {
    contender.incoming.build(plant, AgentClass::Incoming)?;
    contender.junction.build(plant, AgentClass::Junction)?;
    let eps: Vec<Episode> = seeds
        .par_iter()
        .map(|&s| {
            let e = run_instrumented(plant, contender, s);
            pb.inc(1);
            e
        })
        .collect::<Result<_, _>>()?;
    Ok(summarize_episodes(plant, &contender.label, seeds, &eps))
}

/// The analysis of already-run episodes (one per seed).
pub fn summarize_episodes(plant: &Plant, policy: &str, seeds: &[u64], eps: &[Episode]) -> Analysis {
    let hours_of = |e: &Episode| (e.kpis.ticks.max(1) as f64) / 36000.0;
    let per_h = |f: &dyn Fn(&Episode) -> f64| mean(eps.iter().map(|e| f(e) / hours_of(e)));
    let tp: Vec<f64> = eps.iter().map(|e| e.kpis.throughput as f64).collect();
    let tp_h: Vec<f64> = eps
        .iter()
        .map(|e| e.kpis.throughput as f64 / hours_of(e))
        .collect();
    let tp_per_hour = five_number(&tp_h).median;
    let horizon_h = plant.horizon as f64 / 36000.0;

    let points: Vec<PointUse> = plant
        .points
        .iter()
        .enumerate()
        .map(|(i, p)| {
            let k = |e: &Episode| e.kpis.points[i].clone();
            let jobs = per_h(&|e| {
                let q = &e.kpis.points[i];
                (q.completions
                    + if p.kind == PointKind::Storage {
                        q.retrievals
                    } else {
                        0
                    }) as f64
            });
            let offered = match p.kind {
                PointKind::Incoming => Some(p.arrival_rate_per_tick * 36000.0),
                PointKind::Outgoing => Some(plant.order_rate_per_tick * 36000.0 * p.demand_weight),
                PointKind::Storage => None,
            };
            PointUse {
                name: plant.point_name(i as u32).to_string(),
                kind: crate::sim::kpi::kind_word(p.kind),
                loop_name: plant.loops[p.loop_id as usize].name.clone(),
                busy: mean(eps.iter().map(|e| k(e).busy)),
                blocked: mean(eps.iter().map(|e| k(e).blocked)),
                starved: mean(eps.iter().map(|e| k(e).starved)),
                jobs_per_hour: jobs,
                rate_per_hour: 36000.0 / p.process.max(1) as f64,
                offered_per_hour: offered,
                mean_buffer: mean(eps.iter().map(|e| k(e).mean_buffer)),
                buffer_cap: p.buffer,
                max_buffer: eps.iter().map(|e| k(e).max_buffer).max().unwrap_or(0),
                recirculations_per_hour: per_h(&|e| e.recirculations[i] as f64),
            }
        })
        .collect();

    let full_frac = |s: usize| {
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
    };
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
                    plant.loops[g.loop_id as usize].name.clone()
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
                full: full_frac(s),
                flow_per_hour: per_h(&|e| e.segment_admits[s] as f64),
                rate_per_hour: 36000.0 / g.headway.max(1) as f64,
                occupancy,
            }
        })
        .collect();

    let junctions: Vec<JunctionUse> = plant
        .junctions
        .iter()
        .enumerate()
        .map(|(j, jn)| {
            let k = |e: &Episode| e.kpis.junctions[j].clone();
            let conn = &plant.segments[jn.seg_cross as usize];
            JunctionUse {
                name: plant.nodes[jn.node as usize].name.clone(),
                connector: seg_name(plant, jn.seg_cross as usize),
                served_per_hour: per_h(&|e| k(e).served as f64),
                service_rate_per_hour: 36000.0 / jn.process.max(1) as f64,
                busy: mean(eps.iter().map(|e| {
                    (k(e).served as f64 * jn.process as f64 / e.kpis.ticks.max(1) as f64).min(1.0)
                })),
                blocked: mean(
                    eps.iter()
                        .map(|e| k(e).blocked_ticks as f64 / e.kpis.ticks.max(1) as f64),
                ),
                crossed_per_hour: per_h(&|e| k(e).crossed as f64),
                connector_rate_per_hour: 36000.0 / conn.headway.max(1) as f64,
                overrides_per_hour: per_h(&|e| k(e).overrides as f64),
                detours_per_hour: per_h(&|e| k(e).detours as f64),
                connector_cap: conn.cap,
                connector_mean: mean(eps.iter().map(|e| k(e).mean_connector)),
                connector_full: full_frac(jn.seg_cross as usize),
            }
        })
        .collect();

    let bound = capacity_bound(plant, tp_per_hour, &junctions, &segments, horizon_h);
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
    let (binding, notes) = findings(plant, &points, &junctions, &segments);
    Analysis {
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
            .map_or(60.0, |e| e.kpis.sample_every as f64 / 10.0),
        loop_pallets,
        binding,
        notes,
    }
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
    let rate = |p: &crate::model::plant::Point| 36000.0 / p.process.max(1) as f64;
    let (mut goods, mut load_cap, mut a) = (0.0, 0.0, 0.0);
    let (mut orders, mut unload_cap, mut b) = (0.0, 0.0, 0.0);
    let (mut c, mut stock) = (0.0, 0.0);
    for p in &plant.points {
        match p.kind {
            PointKind::Incoming => {
                let l = p.arrival_rate_per_tick * 36000.0;
                goods += l;
                load_cap += rate(p);
                a += l.min(rate(p));
            }
            PointKind::Outgoing => {
                let d = plant.order_rate_per_tick * 36000.0 * p.demand_weight;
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

    let mut best = (
        stations,
        station_limit(a, b, c, s0, goods, load_cap, orders, unload_cap),
    );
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
                    best = (v, what);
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
            .filter_map(|&s| segments.get(s as usize))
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
                best = (v, what);
            }
        }
    }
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

/// The achieved share of the capacity bound, or why there is none (a bound
/// of 0 /h: nothing arrives), instead of "NaN %".
fn share_of_bound(a: &Analysis) -> String {
    if a.fraction_of_bound.is_finite() {
        format!("{:.1} %", a.fraction_of_bound * 100.0)
    } else {
        "n/a (the bound is 0: nothing can arrive)".into()
    }
}

fn pct(x: f64) -> String {
    if x.is_finite() {
        format!("{:.0} %", x * 100.0)
    } else {
        "n/a".into()
    }
}

fn findings(
    plant: &Plant,
    points: &[PointUse],
    junctions: &[JunctionUse],
    segments: &[SegmentUse],
) -> (Vec<Binding>, Vec<String>) {
    let mut b: Vec<Binding> = Vec::new();
    for p in points {
        let occ = p.busy + p.blocked;
        let offered = match (p.kind.as_str(), p.offered_per_hour) {
            ("incoming", Some(o)) => format!(", {o:.0} /h of goods arrive"),
            ("outgoing", Some(o)) => format!(", {o:.0} /h of orders are for it"),
            _ => String::new(),
        };
        let what = match p.kind.as_str() {
            "incoming" => "loads",
            "storage" => "does (put-aways + retrievals)",
            _ => "ships",
        };
        b.push(Binding {
            resource: p.name.clone(),
            kind: "point".into(),
            score: occ,
            text: format!(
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
            ),
        });
    }
    for j in junctions {
        let occ = j.busy + j.blocked;
        b.push(Binding {
            resource: format!("junction {}", j.name),
            kind: "junction".into(),
            score: occ,
            text: format!(
                "Junction {} serves {:.0} pallets/h of its {:.0} /h (busy {}, blocked {}).",
                j.name,
                j.served_per_hour,
                j.service_rate_per_hour,
                pct(j.busy),
                pct(j.blocked)
            ),
        });
        let use_ = j.crossed_per_hour / j.connector_rate_per_hour;
        b.push(Binding {
            resource: format!("connector {}", j.connector),
            kind: "connector".into(),
            score: use_.max(j.connector_full),
            text: format!(
                "Connector {} (cap {}) is full in {} of samples, holds {:.1} pallets on average and carries {:.0} /h of its {:.0} /h; {:.0} empty-pallet decisions per hour are overridden and {:.0} loaded pallets detoured because an output was full.",
                j.connector,
                j.connector_cap,
                pct(j.connector_full),
                j.connector_mean,
                j.crossed_per_hour,
                j.connector_rate_per_hour,
                j.overrides_per_hour,
                j.detours_per_hour
            ),
        });
    }
    for lp in &plant.loops {
        let top = lp
            .segments
            .iter()
            .filter_map(|&s| segments.get(s as usize))
            .max_by(|x, y| {
                let sx = (x.flow_per_hour / x.rate_per_hour).max(x.full);
                let sy = (y.flow_per_hour / y.rate_per_hour).max(y.full);
                sx.total_cmp(&sy)
            });
        if let Some(s) = top {
            let u = s.flow_per_hour / s.rate_per_hour;
            b.push(Binding {
                resource: format!("loop {} conveyor {}", lp.name, s.name),
                kind: "conveyor".into(),
                score: u.max(s.full),
                text: format!(
                    "Loop {}'s busiest conveyor segment, {}, carries {:.0} pallets/h of the {:.0} /h its headway allows ({}) and is full in {} of samples ({:.1} of {} places used on average).",
                    lp.name,
                    s.name,
                    s.flow_per_hour,
                    s.rate_per_hour,
                    pct(u),
                    pct(s.full),
                    s.mean,
                    s.cap
                ),
            });
        }
    }
    b.sort_by(|x, y| {
        y.score
            .total_cmp(&x.score)
            .then(x.resource.cmp(&y.resource))
    });
    b.truncate(6);

    let mut notes = Vec::new();
    let starved: Vec<&PointUse> = {
        let mut v: Vec<&PointUse> = points.iter().filter(|p| p.starved >= 0.1).collect();
        v.sort_by(|x, y| y.starved.total_cmp(&x.starved));
        v
    };
    if !starved.is_empty() {
        notes.push(format!(
            "Waiting for empty pallets: {} — work was there but no empty pallet was; more pallets, or dispatching that returns empties sooner, would help these points.",
            starved
                .iter()
                .take(6)
                .map(|p| format!("{} {}", p.name, pct(p.starved)))
                .collect::<Vec<_>>()
                .join(", ")
        ));
    }
    let total_recirc: f64 = points.iter().map(|p| p.recirculations_per_hour).sum();
    if total_recirc > 0.0 {
        let mut v: Vec<&PointUse> = points
            .iter()
            .filter(|p| p.recirculations_per_hour > 0.0)
            .collect();
        v.sort_by(|x, y| {
            y.recirculations_per_hour
                .total_cmp(&x.recirculations_per_hour)
        });
        notes.push(format!(
            "Recirculation: {:.0} loaded pallets per hour found their destination's buffer full and went round again; most at {}.",
            total_recirc,
            v.iter()
                .take(5)
                .map(|p| format!("{} ({:.0} /h, buffer {:.1}/{} on average)", p.name, p.recirculations_per_hour, p.mean_buffer, p.buffer_cap))
                .collect::<Vec<_>>()
                .join(", ")
        ));
    }
    (b, notes)
}

/// The report as text.
pub fn analysis_text(a: &Analysis) -> String {
    let mut s = String::new();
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
    s
}

/// One CSV row per resource: `kind,name,loop,busy,blocked,starved,full,mean,cap,per_hour,rate_per_hour,recirculations_per_hour`.
pub fn write_analysis_csv(a: &Analysis, path: &Path) -> std::io::Result<()> {
    let mut w = csv::Writer::from_path(path)?;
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
            p.kind.clone(),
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
    w.flush()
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
    let height = top2 + n_seg as f64 * row_h + 70.0;
    let mut s = Svg::new(width, height);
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
    let cols = [
        ("busy", "#0072B2"),
        ("blocked", "#D55E00"),
        ("starved for empties", "#999999"),
    ];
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
            &format!("fill=\"{}\"", kind_colour(&p.kind)),
        );
    }
    s.rect(
        left,
        top1,
        np as f64 * bar_w,
        bars_h,
        "fill=\"none\" stroke=\"#555\"",
    );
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
    for (k, kind) in ["incoming", "storage", "outgoing"].iter().enumerate() {
        s.text_attrs(
            lx,
            top1 + 90.0 + 15.0 * k as f64,
            11.0,
            Anchor::Start,
            &format!("{kind} point"),
            &format!("fill=\"{}\"", kind_colour(kind)),
        );
    }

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
        &mut s,
        left + heat_w - 200.0,
        top2 - 50.0,
        200.0,
        "empty",
        "full",
        "fill",
    );
    s.finish()
}

/// Text colour for a point kind.
pub fn kind_colour(kind: &str) -> &'static str {
    match kind {
        "incoming" => "#1b7837",
        "storage" => "#2166ac",
        "outgoing" => "#b2182b",
        _ => "#333333",
    }
}
