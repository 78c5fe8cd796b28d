//! A sweep's results as a text table and a CSV (its chart is in
//! [`super::plots`]).

use crate::render::svg::num;
use crate::study::stats::Paired;
use crate::study::sweep::*;
use std::fmt::Write as _;
use std::path::Path;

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
