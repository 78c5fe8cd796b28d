//! Tables and files for people: one episode's KPIs, the evaluation table in
//! the paper's shape, per-episode CSV, JSON summaries, and the event log as
//! CSV.

use crate::model::plant::{NONE, TICKS_PER_HOUR, TICKS_PER_SECOND};
use crate::render::table::{percent, Table};
use crate::sim::engine::LogRecord;
use crate::sim::kpi::{JunctionKpi, Kpis, PointKpi};
use crate::study::eval::Evaluation;
use std::fmt::Write as _;
use std::io::Write;
use std::path::Path;

/// One episode's KPIs, as `mhs-des run` prints them: counts, then a row per
/// point and per junction, each loop's pallets and the decisions per agent.
pub fn kpi_summary(k: &Kpis) -> String {
    let mut s = String::new();
    let hours = k.ticks as f64 / TICKS_PER_HOUR;
    let _ = writeln!(
        s,
        "{} seed {}: {:.2} h simulated, {} events",
        k.layout, k.seed, hours, k.events
    );
    if let Some(t) = k.gridlock {
        let _ = writeln!(s, "  GRIDLOCK at t = {:.1} s", t as f64 / TICKS_PER_SECOND);
    }
    let _ = writeln!(
        s,
        "  throughput {} (put-aways {}, shipped {})",
        k.throughput, k.putaways, k.shipped
    );
    let _ = writeln!(
        s,
        "  goods arrived {}, still at docks {}; orders arrived {}, shipped {}, backlog {} ({} unassigned)",
        k.goods_arrived,
        k.goods_waiting,
        k.orders_arrived,
        k.orders_completed,
        k.order_backlog,
        k.orders_unassigned
    );
    let _ = writeln!(
        s,
        "  mean order lead time {:.1} s; recirculations {}; overrides {}; detours {}",
        k.mean_lead_time_s, k.recirculations, k.overrides, k.detours
    );
    Table::new(KPI_POINT_COLS)
        .rows(&k.points, kpi_point_row)
        .write(&mut s);
    Table::new(KPI_JUNCTION_COLS)
        .rows(&k.junctions, kpi_junction_row)
        .write(&mut s);
    for l in &k.loops {
        let (mn, mx) = l
            .samples
            .iter()
            .fold((u32::MAX, 0), |(a, b), &x| (a.min(x), b.max(x)));
        let last = l.samples.last().copied().unwrap_or(0);
        let _ = writeln!(
            s,
            "  loop {}: pallets min {} max {} at end {}",
            l.name,
            if mn == u32::MAX { 0 } else { mn },
            mx,
            last
        );
    }
    let _ = writeln!(s, "  decisions per agent {:?}", k.decisions);
    s
}

/// The columns of [`kpi_summary`]'s tables (see [`Table::new`]): a row
/// per point and per junction.
const KPI_POINT_COLS: &str =
    "  {point:<6} {kind:<9} {done:>6} {buf avg:>7} {max:>6} {busy:>6} {blocked:>7} {starved:>7}";
const KPI_JUNCTION_COLS: &str = "  {junct:<6} {served:>7} {decisions:>9} {crossed:>7} {overrides:>9} {detours:>7} {blocked s:>9} {conn avg:>8}";

/// A point's row of [`kpi_summary`].
fn kpi_point_row(p: &PointKpi) -> Vec<String> {
    vec![
        p.name.clone(),
        p.kind.to_string(),
        p.completions.to_string(),
        format!("{:.2}", p.mean_buffer),
        format!("{:>3}/{:<2}", p.max_buffer, p.buffer_cap),
        percent(p.busy),
        percent(p.blocked),
        percent(p.starved),
    ]
}

/// A junction's row of [`kpi_summary`].
fn kpi_junction_row(j: &JunctionKpi) -> Vec<String> {
    let counts = [j.served, j.decisions, j.crossed, j.overrides, j.detours];
    let mut cells = vec![j.name.clone()];
    cells.extend(counts.map(|n| n.to_string()));
    cells.push(format!("{:.1}", j.blocked_ticks as f64 / TICKS_PER_SECOND));
    cells.push(format!("{:.2}", j.mean_connector));
    cells
}

/// The evaluation table: min / Q1 / median / Q3 / max, mean with its 95 %
/// interval, and the paired improvement over the baseline.
pub fn eval_table(ev: &Evaluation) -> String {
    let mut s = String::new();
    let seeds = seed_set(&ev.seeds, "seeds");
    let _ = writeln!(s, "{} on {seeds}, baseline {}", ev.layout, ev.baseline);
    let mut table = Table::new(EVAL_COLS);
    for x in &ev.summaries {
        let t = &x.throughput;
        let m = &x.mean;
        let (med, pair, wl) = match &x.vs_baseline {
            Some(p) => (
                format!("{:+.2}", p.median_pct),
                format!("{:+.2} [{:+.2},{:+.2}]", p.pct.mean, p.pct.lo, p.pct.hi),
                format!("{}/{}", p.wins, p.losses),
            ),
            None => ("base".into(), "".into(), "".into()),
        };
        table.row_then(
            vec![
                x.label.clone(),
                format!("{:.0}", t.min),
                format!("{:.1}", t.q1),
                format!("{:.1}", t.median),
                format!("{:.1}", t.q3),
                format!("{:.0}", t.max),
                format!("{:>7.1} [{:>6.1},{:>6.1}]", m.mean, m.lo, m.hi),
                med,
                pair,
                wl,
                format!("{:.1}", x.mean_overrides),
            ],
            gridlocked(x.gridlocks),
        );
    }
    table.write(&mut s);
    s
}

/// The columns of [`eval_table`] (see [`Table::new`]).
const EVAL_COLS: &str = "{policy:<6+} {min:>6} {Q1:>7} {median:>7} {Q3:>7} {max:>6}  {mean (95% CI):>17}  {median%:>8} {paired % (95% CI):>18} {W/L:>7} {ovr/ep:>6}";

/// How many seeds a study ran and which: `24 seeds (0..=23)` for the noun
/// `seeds`.
pub fn seed_set(seeds: &[u64], noun: &str) -> String {
    format!("{} {noun} ({})", seeds.len(), seed_span(seeds))
}

/// The first and last of a study's seeds, as `a..=b` (`0..=0` for none).
pub fn seed_span(seeds: &[u64]) -> String {
    format!(
        "{}..={}",
        seeds.first().copied().unwrap_or(0),
        seeds.last().copied().unwrap_or(0)
    )
}

/// `  (n gridlocked)` after a row, or nothing.
pub fn gridlocked(n: usize) -> String {
    if n > 0 {
        format!("  ({n} gridlocked)")
    } else {
        String::new()
    }
}

/// One row per (policy, seed) episode.
pub fn write_episodes_csv(ev: &Evaluation, path: &Path) -> std::io::Result<()> {
    let mut w = crate::atomic::csv_writer(path)?;
    w.write_record(std::iter::once("policy").chain(crate::study::eval::OUTCOME_COLUMNS))?;
    for (s, eps) in ev.summaries.iter().zip(&ev.episodes) {
        for k in eps {
            w.write_record([
                s.label.clone(),
                k.seed.to_string(),
                k.throughput.to_string(),
                k.putaways.to_string(),
                k.shipped.to_string(),
                k.recirculations.to_string(),
                k.overrides.to_string(),
                k.detours.to_string(),
                k.order_backlog.to_string(),
                format!("{:.3}", k.mean_lead_time_s),
                k.gridlock.map(|t| t.to_string()).unwrap_or_default(),
            ])?;
        }
    }
    crate::atomic::finish_csv(w)
}

/// The summaries as pretty JSON.
pub fn write_json<T: serde::Serialize>(value: &T, path: &Path) -> std::io::Result<()> {
    let mut f = crate::atomic::AtomicFile::create(path)?;
    serde_json::to_writer_pretty(&mut f, value)?;
    writeln!(f)?;
    f.commit()
}

/// The engine's event log as CSV (`tick,kind,entity,pallet,info`).
///
/// Columns `tick,kind,entity,pallet,info`; `pallet` and `info` are empty
/// where they do not apply (the engine's [`NONE`] sentinel, 4294967295, is
/// never written). See [`LOG_CSV_HELP`].
pub fn write_log_csv(log: &[LogRecord], path: &Path) -> std::io::Result<()> {
    let mut w = crate::atomic::csv_writer(path)?;
    w.write_record(["tick", "kind", "entity", "pallet", "info"])?;
    let opt = |x: u32| {
        if x == NONE {
            String::new()
        } else {
            x.to_string()
        }
    };
    for r in log {
        w.write_record([
            r.tick.to_string(),
            format!("{:?}", r.kind),
            r.entity.to_string(),
            opt(r.pallet),
            opt(r.info),
        ])?;
    }
    crate::atomic::finish_csv(w)
}

/// The event-log CSV's format, as `run --help` states it.
pub const LOG_CSV_HELP: &str = "CSV columns tick,kind,entity,pallet,info; tick in 0.1 s. kind: Admit (pallet entered segment <entity>; info: its destination point, empty for an empty pallet), Enter (pallet entered point <entity>'s buffer), Done (point <entity> finished its pallet), Serve (junction <entity> started serving the pallet), Decide (agent <entity> chose action <info> for the pallet), Assign (an order for outgoing point <info> went to storage <entity>), Start (point <entity> started on the pallet; info: 0 load, 1 put-away, 2 retrieval, 3 unload), Point (point <entity>'s state or buffer changed; info: state + 4 x pallets in its buffer, state 0 busy, 1 blocked, 2 starved, 3 idle), Order (an order for outgoing point <entity> arrived), Goods (goods arrived at incoming point <entity>'s dock). Indices are the plant's (segments, points, junctions, agents, storages in layout order, as in docs/semantics.md); pallet and info are empty where they do not apply. The row count is not the summary's \"events\": that counts the engine's scheduled events (segment-end arrivals, completions, arrivals of goods and orders, retries), not these records.";

/// One comparison as a line: `vs high: +3.52 % [+3.1, +3.9], 148/2 W/L,
/// median ratio 1.0351 (150 seeds)`.
#[cfg(feature = "marl")]
pub fn comparison_line(c: &crate::learn::search::model::Comparison) -> String {
    format!(
        "vs tuned {}: {:+.2} % [{:+.2}, {:+.2}] paired, {}/{} W/L, median ratio {:.4} ({} seeds from {})",
        c.against, c.paired_pct, c.ci[0], c.ci[1], c.wins, c.losses, c.median_ratio, c.seeds, c.seed_base
    )
}
