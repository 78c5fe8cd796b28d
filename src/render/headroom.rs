//! The `headroom` table: the base, the clairvoyant bound and the best linear
//! rule on the held-out seeds.

use crate::study::headroom::{Comparison, Headroom, TeacherRow};
use std::fmt::Write as _;
use std::path::Path;

/// One row per contender: median, the medians' %, the mean paired % with
/// its 95 % interval, and wins / losses against the base.
pub fn headroom_table(h: &Headroom) -> String {
    let mut rows: Vec<(String, &Comparison)> = Vec::new();
    if let Some(b) = &h.bound {
        let c = &b.config;
        let mut label = format!("bound (look {} s, k {}", c.look_s, c.k);
        if c.junctions {
            label.push_str(", junctions");
        }
        if c.futures > 0 {
            let _ = write!(label, ", {} fresh futures", c.futures);
        }
        label.push(')');
        rows.push((label, &b.result));
    }
    if let Some(l) = &h.linear {
        rows.push((
            format!(
                "linear ({} x {}, {} train seeds{})",
                l.config.iters,
                l.config.population,
                l.config.train_seeds,
                if l.config.incoming_only {
                    ", incoming only"
                } else {
                    ""
                }
            ),
            &l.result,
        ));
    }
    let base_label = format!("base ({})", h.base_name);
    let w = rows
        .iter()
        .map(|r| r.0.len())
        .chain([base_label.len()])
        .max()
        .unwrap_or(6);
    let mut s = String::new();
    let _ = writeln!(
        s,
        "{} on {} held-out seeds ({}..={}), base {}",
        h.layout,
        h.seeds.len(),
        h.seeds.first().copied().unwrap_or(0),
        h.seeds.last().copied().unwrap_or(0),
        h.base_name
    );
    let _ = writeln!(
        s,
        "{:<w$} {:>8} {:>8} {:>24} {:>7}",
        "", "median", "median%", "paired % (95% CI)", "W/L"
    );
    let _ = writeln!(
        s,
        "{:<w$} {:>8.1} {:>8} {:>24} {:>7}{}",
        base_label,
        h.base_median,
        "",
        "",
        "",
        gridlocked(h.base_gridlocks)
    );
    for (label, c) in rows {
        let p = &c.vs_base;
        let _ = writeln!(
            s,
            "{:<w$} {:>8.1} {:>+8.2} {:>24} {:>7}{}",
            label,
            c.median,
            p.median_pct,
            format!("{:+.2} [{:+.2}, {:+.2}]", p.pct.mean, p.pct.lo, p.pct.hi),
            format!("{}/{}", p.wins, p.losses),
            gridlocked(c.gridlocks)
        );
    }
    if let Some(l) = &h.linear {
        let _ = writeln!(
            s,
            "linear search: base {:.1}, best {:.1} mean throughput on training seeds {}..={}",
            l.search.base_train_mean,
            l.search.best_train_mean,
            l.search.train_seeds.first().copied().unwrap_or(0),
            l.search.train_seeds.last().copied().unwrap_or(0),
        );
    }
    s
}

fn gridlocked(n: usize) -> String {
    if n > 0 {
        format!("  ({n} gridlocked)")
    } else {
        String::new()
    }
}

/// `--teacher-out`: one row per judged decision, `seed, tick, class, agent,
/// base_action, action, base_value, value, runner_up`, then the observation as
/// `obs_0 ..` (as many columns as the plant's observation has entries).
pub fn write_teacher_csv(rows: &[TeacherRow], obs_len: usize, path: &Path) -> std::io::Result<()> {
    let mut w = crate::atomic::csv_writer(path)?;
    let mut head: Vec<String> = [
        "seed",
        "tick",
        "class",
        "agent",
        "base_action",
        "action",
        "base_value",
        "value",
        "runner_up",
    ]
    .map(String::from)
    .to_vec();
    head.extend((0..obs_len).map(|i| format!("obs_{i}")));
    w.write_record(&head)?;
    let mut rec: Vec<String> = Vec::with_capacity(head.len());
    for r in rows {
        rec.clear();
        rec.push(r.seed.to_string());
        rec.push(r.tick.to_string());
        rec.push(r.class.word().into());
        rec.push(r.agent.to_string());
        rec.push(r.base_action.to_string());
        rec.push(r.action.to_string());
        rec.push(r.base_value.to_string());
        rec.push(r.value.to_string());
        rec.push(r.runner_up.to_string());
        rec.extend(r.obs.iter().map(|x| x.to_string()));
        w.write_record(&rec)?;
    }
    crate::atomic::finish_csv(w)
}
