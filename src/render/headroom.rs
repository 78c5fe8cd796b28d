//! The `headroom` table: the base, the clairvoyant bound and the best linear
//! rule on the held-out seeds.

use crate::render::report::{gridlocked, seed_set, seed_span};
use crate::render::table::Table;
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
    let mut s = String::new();
    let seeds = seed_set(&h.seeds, "held-out seeds");
    let _ = writeln!(s, "{} on {seeds}, base {}", h.layout, h.base_name);
    let mut table = Table::new(HEADROOM_COLS);
    table.row_then(
        vec![
            format!("base ({})", h.base_name),
            format!("{:.1}", h.base_median),
            String::new(),
            String::new(),
            String::new(),
        ],
        gridlocked(h.base_gridlocks),
    );
    for (label, c) in rows {
        let p = &c.vs_base;
        table.row_then(
            vec![
                label,
                format!("{:.1}", c.median),
                format!("{:+.2}", p.median_pct),
                format!("{:+.2} [{:+.2}, {:+.2}]", p.pct.mean, p.pct.lo, p.pct.hi),
                format!("{}/{}", p.wins, p.losses),
            ],
            gridlocked(c.gridlocks),
        );
    }
    table.write(&mut s);
    if let Some(l) = &h.linear {
        let _ = writeln!(
            s,
            "linear search: base {:.1}, best {:.1} mean throughput on training seeds {}",
            l.search.base_train_mean,
            l.search.best_train_mean,
            seed_span(&l.search.train_seeds),
        );
    }
    s
}

/// The columns of [`headroom_table`] (see [`Table::new`]): the row's name,
/// as wide as the longest.
const HEADROOM_COLS: &str = "{:<0+} {median:>8} {median%:>8} {paired % (95% CI):>24} {W/L:>7}";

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
