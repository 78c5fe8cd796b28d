//! A sweep's results as a text table and a CSV (its chart is in
//! [`super::plots`]).

use crate::render::report::{gridlocked, seed_set};
use crate::render::svg::num;
use crate::render::table::{Align, Table};
use crate::stats::Paired;
use crate::study::sweep::*;
use std::fmt::Write as _;
use std::path::Path;

/// A readable table: one row per grid point and policy.
pub fn sweep_table(sw: &Sweep) -> String {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "{}: {} grid points ({} skipped) x {} x {} policies; throughput per episode",
        sw.layout,
        sw.points.len() + sw.skipped.len(),
        sw.skipped.len(),
        seed_set(&sw.seeds, "seeds"),
        sw.policies.len()
    );
    let _ = writeln!(
        s,
        "\"vs reference\": paired per-seed % change from the same policy at {} (mean, 95 % CI)",
        sw.reference_label
    );
    let lw = sw
        .policies
        .iter()
        .map(|p| p.len())
        .max()
        .unwrap_or(6)
        .max(6);
    let mut table = Table::default();
    for (i, p) in sw.params.iter().enumerate() {
        let before = if i == 0 { "" } else { " " };
        table = table.col(before, p, Align::Right, p.len().max(6));
    }
    let before = if sw.params.is_empty() { "" } else { " " };
    let mut table = table.then(&format!(
        "{before}{{policy:<{lw}}} {{Q1:>7}} {{median:>7}} {{Q3:>7}}  {{mean [95% CI]:>22}}  {{vs reference %:>17}}"
    ));
    let values = |v: &[f64]| v.iter().map(|x| num(*x, 6)).collect::<Vec<_>>();
    for pt in &sw.points {
        for r in &pt.results {
            let t = &r.summary.throughput;
            let m = &r.summary.mean;
            let vf = match &r.vs_reference {
                Some(p) => format!("{:+.2} [{:+.2},{:+.2}]", p.pct.mean, p.pct.lo, p.pct.hi),
                None => "ref".into(),
            };
            let mut cells = values(&pt.values);
            cells.extend([
                r.summary.label.clone(),
                format!("{:.1}", t.q1),
                format!("{:.1}", t.median),
                format!("{:.1}", t.q3),
                format!("{:>7.1} [{:>6.1},{:>6.1}]", m.mean, m.lo, m.hi),
                vf,
            ]);
            table.row_then(cells, gridlocked(r.summary.gridlocks));
        }
    }
    for sk in &sw.skipped {
        table.row_then(values(&sk.values), format!("skipped: {}", sk.reason));
    }
    table.write(&mut s);
    s
}

/// One CSV row per (grid point, policy); skipped points get one row with
/// `status = invalid` and the reason.
pub fn write_sweep_csv(sw: &Sweep, path: &Path) -> std::io::Result<()> {
    let mut w = crate::atomic::csv_writer(path)?;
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
    crate::atomic::finish_csv(w)
}
