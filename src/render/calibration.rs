//! A calibration for people: the target against the fit statistic by
//! statistic (Markdown), the path of the search (CSV and SVG), and box plots
//! of the observed and the simulated five numbers side by side.

use crate::model::layout::Layout;
use crate::render::plots::box_glyph;
use crate::render::svg::{data_range, extent, nice_ticks, num, series_colour, Anchor, Frame, Svg};
use crate::stats::five_number;
use crate::stats::FiveNumber;
use crate::study::calibrate::{stat_of, FinalTuned, Fit, Fitted, Free, Kpi, Stat, Target};
use crate::study::tune::TRAIN_SEED_BASE;
use std::fmt::Write as _;
use std::path::Path;

/// One row of the comparison: the statistic on the search seeds and, if
/// evaluated, on held-out seeds with the final constants.
pub struct Row<'a> {
    /// On the search seeds.
    pub fit: &'a Fitted,
    /// On held-out seeds.
    pub held_out: Option<f64>,
}

/// The comparison table in Markdown.
pub fn report_markdown(title: &str, free: &[Free], fit: &Fit, rows: &[Row<'_>]) -> String {
    let mut s = String::new();
    let _ = writeln!(s, "# {title}\n");
    let _ = writeln!(
        s,
        "Best loss {:.3} (weighted sum of squared % residuals) after {} iterations of {} candidates.",
        fit.best.loss,
        fit.iterations.len(),
        fit.iterations.first().map_or(0, |i| i.candidates.len())
    );
    if !fit.rejected.is_empty() {
        let r: Vec<String> = fit
            .rejected
            .iter()
            .map(|(w, n)| format!("{n} {w}"))
            .collect();
        let _ = writeln!(s, "Rejected candidates: {}.", r.join(", "));
    }
    let _ = writeln!(s, "\n| parameter | range | fitted |\n|---|---|---|");
    for (f, x) in free.iter().zip(&fit.best.x) {
        let _ = writeln!(
            s,
            "| `{}` | {} .. {} | {} |",
            f.path,
            num(f.lo, 4),
            num(f.hi, 4),
            num(*x, 4)
        );
    }
    let held = rows.iter().any(|r| r.held_out.is_some());
    let _ = write!(s, "\n| policy | statistic | target | fit | residual % |");
    if held {
        let _ = write!(s, " held out | residual % |");
    }
    let _ = writeln!(s);
    let _ = write!(s, "|---|---|---|---|---|");
    if held {
        let _ = write!(s, "---|---|");
    }
    let _ = writeln!(s);
    for r in rows {
        let f = r.fit;
        let _ = write!(
            s,
            "| {} | {:?}{} | {} | {} | {:+.2} |",
            f.policy,
            f.stat,
            if format!("{:?}", f.kpi) == "Throughput" {
                String::new()
            } else {
                format!(" of {:?}", f.kpi)
            },
            num(f.target, 1),
            num(f.value, 1),
            f.residual_pct
        );
        if held {
            match r.held_out {
                Some(h) => {
                    let _ = write!(
                        s,
                        " {} | {:+.2} |",
                        num(h, 1),
                        100.0 * (h - f.target) / f.target.max(1e-12)
                    );
                }
                None => {
                    let _ = write!(s, " | |");
                }
            }
        }
        let _ = writeln!(s);
    }
    s
}

/// Every candidate of the search: iteration, candidate, parameters, loss,
/// why rejected.
pub fn write_search_csv(free: &[Free], fit: &Fit, path: &Path) -> std::io::Result<()> {
    let mut w = crate::atomic::csv_writer(path)?;
    let mut head = vec!["iteration".to_string(), "candidate".into()];
    head.extend(free.iter().map(|f| f.path.clone()));
    head.extend(["loss".into(), "rejected".into()]);
    w.write_record(&head)?;
    for (i, it) in fit.iterations.iter().enumerate() {
        for (c, cand) in it.candidates.iter().enumerate() {
            let mut row = vec![i.to_string(), c.to_string()];
            row.extend(cand.x.iter().map(|x| num(*x, 6)));
            row.push(if cand.loss.is_finite() {
                num(cand.loss, 4)
            } else {
                String::new()
            });
            row.push(
                cand.reject
                    .as_ref()
                    .map_or(String::new(), |r| r.word().to_string()),
            );
            w.write_record(&row)?;
        }
    }
    crate::atomic::finish_csv(w)
}

/// The search's progress: each iteration's best and elite-mean loss (log
/// scale), and the best so far.
pub fn search_svg(title: &str, fit: &Fit, elite: usize) -> String {
    let per_it: Vec<(f64, f64)> = fit
        .iterations
        .iter()
        .map(|it| {
            let mut l: Vec<f64> = it
                .candidates
                .iter()
                .map(|c| c.loss)
                .filter(|x| x.is_finite())
                .collect();
            l.sort_by(f64::total_cmp);
            let best = l.first().copied().unwrap_or(f64::NAN);
            let k = elite.clamp(1, l.len().max(1));
            let mean = l.iter().take(k).sum::<f64>() / k as f64;
            (best, mean)
        })
        .collect();
    let lg = |x: f64| x.max(1e-6).log10();
    let vals: Vec<f64> = per_it
        .iter()
        .flat_map(|(a, b)| [*a, *b])
        .filter(|x| x.is_finite())
        .map(lg)
        .collect();
    let (lo, hi) = extent(vals.iter().copied());
    let yr = data_range(lo, hi);
    let n = per_it.len().max(2) as f64;
    let (left, top, w, h) = (70.0, 60.0, 640.0, 320.0);
    let mut s = Svg::new(left + w + 160.0, top + h + 60.0);
    let f = Frame::new(left, top, w, h, (0.0, n - 1.0), yr);
    let xt: Vec<(f64, String)> = nice_ticks(0.0, n - 1.0, 8)
        .into_iter()
        .map(|t| (t, num(t, 0)))
        .collect();
    f.draw_axes(&mut s, &xt, 1);
    s.title(15.0, title);
    s.text(
        14.0,
        42.0,
        11.0,
        Anchor::Start,
        "loss per iteration (log10 of the weighted sum of squared % residuals)",
    );
    s.text(
        left + w / 2.0,
        top + h + 40.0,
        12.0,
        Anchor::Middle,
        "iteration",
    );
    let mut so_far = f64::INFINITY;
    let series: [(&str, Vec<f64>); 3] = [
        ("best of iteration", per_it.iter().map(|p| p.0).collect()),
        ("elite mean", per_it.iter().map(|p| p.1).collect()),
        (
            "best so far",
            per_it
                .iter()
                .map(|p| {
                    if p.0.is_finite() {
                        so_far = so_far.min(p.0);
                    }
                    so_far
                })
                .collect(),
        ),
    ];
    for (k, (label, ys)) in series.iter().enumerate() {
        let pts: Vec<(f64, f64)> = ys
            .iter()
            .enumerate()
            .filter(|(_, y)| y.is_finite())
            .map(|(i, y)| (f.x.at(i as f64), f.y.at(lg(*y))))
            .collect();
        let col = series_colour(k);
        s.polyline(&pts, &format!("stroke=\"{col}\" stroke-width=\"2\""));
        let ly = top + 14.0 + 18.0 * k as f64;
        s.line(
            left + w + 12.0,
            ly - 4.0,
            left + w + 32.0,
            ly - 4.0,
            &format!("stroke=\"{col}\" stroke-width=\"2\""),
        );
        s.text(left + w + 38.0, ly, 11.0, Anchor::Start, label);
    }
    s.finish()
}

/// Observed and simulated five numbers side by side, one pair of boxes per
/// policy. `rows`: (policy, observed, simulated); either may be missing.
pub fn compare_box_svg(
    title: &str,
    names: (&str, &str),
    rows: &[(String, Option<FiveNumber>, Option<FiveNumber>)],
) -> String {
    let n = rows.len().max(1);
    let slot = 150.0;
    let (left, top, ph) = (78.0, 70.0, 360.0);
    let w = left + n as f64 * slot + 40.0;
    let mut s = Svg::new(w.max(520.0), top + ph + 60.0);
    let (lo, hi) = extent(
        rows.iter()
            .flat_map(|(_, a, b)| [a, b])
            .flatten()
            .flat_map(|x| [x.min, x.max]),
    );
    let yr = data_range(lo, hi);
    let f = Frame::new(left, top, n as f64 * slot, ph, (0.0, n as f64), yr);
    f.draw_axes(&mut s, &[], 0);
    s.title(15.0, title);
    s.text(
        14.0,
        44.0,
        11.0,
        Anchor::Start,
        &format!(
            "left box: {} · right box: {} · whiskers min–max, box Q1–Q3, thick line median",
            names.0, names.1
        ),
    );
    s.vtext(18.0, top + ph / 2.0, 12.0, "throughput per episode");
    for (i, (label, a, b)) in rows.iter().enumerate() {
        let cx = left + i as f64 * slot + slot / 2.0;
        for (k, five) in [a, b].iter().enumerate() {
            if let Some(t) = five {
                let x = cx + if k == 0 { -26.0 } else { 26.0 };
                box_glyph(
                    &mut s,
                    &f,
                    x,
                    38.0,
                    t,
                    series_colour(k),
                    &format!("{label} ({})", if k == 0 { names.0 } else { names.1 }),
                );
            }
        }
        s.text_attrs(
            cx,
            f.bottom() + 18.0,
            13.0,
            Anchor::Middle,
            label,
            "font-weight=\"bold\"",
        );
    }
    s.finish()
}

/// The five numbers a target gives for a policy, if it gives all five.
pub fn five_of(stats: &[(Stat, f64)]) -> Option<FiveNumber> {
    let get = |w: Stat| stats.iter().find(|(s, _)| *s == w).map(|x| x.1);
    Some(FiveNumber {
        min: get(Stat::Min)?,
        q1: get(Stat::Q1)?,
        median: get(Stat::Median)?,
        q3: get(Stat::Q3)?,
        max: get(Stat::Max)?,
    })
}

/// The comparison's rows: every fitted statistic with, for throughput and
/// where it was evaluated, the same statistic on held-out seeds (`held`: a
/// row of throughputs per target policy, or empty).
pub fn report_rows<'a>(fit: &'a Fit, target: &Target, held: &[Vec<f64>]) -> Vec<Row<'a>> {
    let mut rows = Vec::new();
    for f in &fit.best.stats {
        let pi = target.policies.iter().position(|p| p.policy == f.policy);
        let held_out = pi
            .and_then(|i| held.get(i))
            .and_then(|xs| (f.kpi == Kpi::Throughput).then(|| stat_of(xs, f.stat)));
        rows.push(Row { fit: f, held_out });
    }
    rows
}

/// The box plot's rows: per target policy, the observed throughput's five
/// numbers (if the target gives all five) and the held-out ones.
pub fn observed_boxes(
    target: &Target,
    held: &[Vec<f64>],
) -> Vec<(String, Option<FiveNumber>, Option<FiveNumber>)> {
    target
        .policies
        .iter()
        .enumerate()
        .map(|(i, p)| {
            let obs: Vec<(Stat, f64)> = p
                .stats
                .iter()
                .filter(|o| o.kpi == Kpi::Throughput)
                .map(|o| (o.stat, o.value))
                .collect();
            (
                p.policy.clone(),
                five_of(&obs),
                held.get(i).map(|xs| five_number(xs)),
            )
        })
        .collect()
}

/// The comment heading a tuned-constants file written by `calibrate`.
pub fn tuned_comment(name: &str, f: &FinalTuned, train_seeds: usize) -> String {
    format!(
        "{} constants for {name}, tuned by `mhs-des calibrate` ({} grid points, {} training seeds from {}: median {:.1})",
        f.which.word(),
        f.grid_points,
        train_seeds,
        TRAIN_SEED_BASE,
        f.median
    )
}

/// Where a fit came from, for the fitted layout's head comment.
pub struct FitSource<'a> {
    /// The base layout file.
    pub layout: &'a Path,
    /// The target file.
    pub target: &'a Path,
    /// Candidates per iteration.
    pub population: usize,
    /// Seed of the search.
    pub seed: u64,
    /// Held-out seeds evaluated.
    pub holdout: usize,
}

/// The fitted layout as RON, headed by a comment on the fit: search, loss,
/// fitted values and (if evaluated) the held-out medians.
pub fn fitted_layout_ron(
    fitted: &Layout,
    src: &FitSource<'_>,
    (free, fit): (&[Free], &Fit),
    target: &Target,
    held: &[Vec<f64>],
) -> String {
    let name = &fitted.name;
    let mut head = format!(
        "// {name}: fitted by `mhs-des calibrate` from {} to {}\n// (CEM, {} iterations x {} candidates, seed {}; loss {:.3}, weighted squared % residuals).\n// Fitted parameters:\n",
        src.layout.display(),
        src.target.display(),
        fit.iterations.len(),
        src.population,
        src.seed,
        fit.best.loss
    );
    for (f, x) in free.iter().zip(&fit.best.x) {
        head.push_str(&format!(
            "//   {} = {}  (range {} .. {})\n",
            f.path, x, f.lo, f.hi
        ));
    }
    if !held.is_empty() {
        head.push_str(&format!("// Held-out medians ({} seeds):", src.holdout));
        for (p, xs) in target.policies.iter().zip(held) {
            head.push_str(&format!(" {} {:.1};", p.policy, five_number(xs).median));
        }
        head.push('\n');
    }
    head + &fitted.to_ron() + "\n"
}
