//! Tables and files for people: the evaluation table in the paper's shape,
//! per-episode CSV, JSON summaries, and the event log as CSV.

use crate::model::plant::NONE;
use crate::sim::engine::LogRecord;
use crate::study::eval::Evaluation;
use std::fmt::Write as _;
use std::io::Write;
use std::path::Path;

/// The evaluation table: min / Q1 / median / Q3 / max, mean with its 95 %
/// interval, and the paired improvement over the baseline.
pub fn eval_table(ev: &Evaluation) -> String {
    let w = ev
        .summaries
        .iter()
        .map(|s| s.label.len())
        .max()
        .unwrap_or(6)
        .max(6);
    let mut s = String::new();
    let _ = writeln!(
        s,
        "{} on {} seeds ({}..={}), baseline {}",
        ev.layout,
        ev.seeds.len(),
        ev.seeds.first().copied().unwrap_or(0),
        ev.seeds.last().copied().unwrap_or(0),
        ev.baseline
    );
    let _ = writeln!(
        s,
        "{:<w$} {:>6} {:>7} {:>7} {:>7} {:>6}  {:>17}  {:>8} {:>18} {:>7} {:>6}",
        "policy",
        "min",
        "Q1",
        "median",
        "Q3",
        "max",
        "mean (95% CI)",
        "median%",
        "paired % (95% CI)",
        "W/L",
        "ovr/ep"
    );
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
        let _ = writeln!(
            s,
            "{:<w$} {:>6.0} {:>7.1} {:>7.1} {:>7.1} {:>6.0}  {:>7.1} [{:>6.1},{:>6.1}]  {:>8} {:>18} {:>7} {:>6.1}{}",
            x.label,
            t.min,
            t.q1,
            t.median,
            t.q3,
            t.max,
            m.mean,
            m.lo,
            m.hi,
            med,
            pair,
            wl,
            x.mean_overrides,
            if x.gridlocks > 0 {
                format!("  ({} gridlocked)", x.gridlocks)
            } else {
                String::new()
            }
        );
    }
    s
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
