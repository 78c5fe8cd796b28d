//! Charts for people: the sweep's throughput lines and the evaluation's box
//! plots, as self-contained SVG (see [`crate::render::svg`]).

use crate::render::report::seed_set;
use crate::render::svg::{
    data_range, extent, num, padded_range, series_colour, Anchor, Frame, Svg,
};
use crate::stats::FiveNumber;
use crate::study::eval::Evaluation;
use crate::study::sweep::{Grid, Sweep};

/// Throughput against one swept parameter: one line per policy through the
/// medians, with the interquartile range shaded. Every other swept parameter
/// gets its own panel (small multiples sharing the y axis). `x` indexes the
/// axis on the horizontal; grid points that were skipped leave a gap.
pub fn sweep_svg(sw: &Sweep, grid: &Grid, x: usize) -> String {
    let others: Vec<usize> = (0..grid.axes.len()).filter(|&k| k != x).collect();
    let panels = sweep_panels(grid, &others);
    let n = panels.len().max(1);
    let cols = match n {
        1 => 1,
        2 | 4 => 2,
        _ => 3.min(n),
    };
    let rows = n.div_ceil(cols);
    let (pw, ph) = (
        if n == 1 { 720.0 } else { 430.0 },
        if n == 1 { 420.0 } else { 290.0 },
    );
    let header = 78.0;
    let mut s = Svg::new(cols as f64 * pw + 20.0, header + rows as f64 * ph + 10.0);

    let xs = &grid.axes[x].values;
    let (xmin, xmax) = extent(xs.iter().copied());
    let yr = sweep_y_range(sw);
    let xpad = if xmax > xmin {
        (xmax - xmin) * 0.04
    } else {
        1.0
    };
    let xr = (xmin - xpad, xmax + xpad);
    let mut sorted = xs.clone();
    sorted.sort_by(f64::total_cmp);
    let xticks: Vec<(f64, String)> = if sorted.len() <= 12 {
        sorted.iter().map(|&v| (v, num(v, 4))).collect()
    } else {
        crate::render::svg::nice_ticks(xmin, xmax, 8)
            .into_iter()
            .map(|v| (v, num(v, 4)))
            .collect()
    };
    sweep_header(&mut s, sw, grid, x);
    let plot = SweepPlot {
        sw,
        grid,
        x,
        others: &others,
        sorted: &sorted,
    };
    for (pi, key) in panels.iter().enumerate() {
        let (col, row) = (pi % cols, pi / cols);
        let ox = 10.0 + col as f64 * pw;
        let oy = header + row as f64 * ph;
        let f = Frame::new(ox + 62.0, oy + 26.0, pw - 82.0, ph - 72.0, xr, yr);
        f.draw_axes(&mut s, &xticks, 0);
        plot.panel(&mut s, &f, key, (ox, oy));
    }
    s.finish()
}

/// The panels: the distinct combinations of the other axes, in grid order.
fn sweep_panels(grid: &Grid, others: &[usize]) -> Vec<Vec<f64>> {
    let mut panels: Vec<Vec<f64>> = Vec::new();
    for i in 0..grid.len() {
        let v = grid.point(i);
        let key: Vec<f64> = others.iter().map(|&k| v[k]).collect();
        if !panels.contains(&key) {
            panels.push(key);
        }
    }
    panels
}

/// The shared y range: every panel's bands fit, so panels compare at a glance.
fn sweep_y_range(sw: &Sweep) -> (f64, f64) {
    let (mut ylo, mut yhi) = (f64::INFINITY, f64::NEG_INFINITY);
    for pt in &sw.points {
        for r in &pt.results {
            ylo = ylo
                .min(r.summary.throughput.q1)
                .min(r.summary.throughput.median);
            yhi = yhi
                .max(r.summary.throughput.q3)
                .max(r.summary.throughput.median);
        }
    }
    if !ylo.is_finite() {
        (ylo, yhi) = (0.0, 1.0);
    }
    padded_range(ylo, yhi)
}

/// Title, subtitle and the policies' legend above the panels.
fn sweep_header(s: &mut Svg, sw: &Sweep, grid: &Grid, x: usize) {
    s.text_attrs(
        14.0,
        22.0,
        16.0,
        Anchor::Start,
        &format!("Throughput vs {} — {}", grid.axes[x].path, sw.layout),
        "font-weight=\"bold\"",
    );
    s.text(
        14.0,
        40.0,
        12.0,
        Anchor::Start,
        &format!(
            "{} seeds per point (the same seeds at every point); line: median, band: Q1–Q3{}",
            sw.seeds.len(),
            if sw.skipped.is_empty() {
                String::new()
            } else {
                format!("; {} invalid grid points skipped", sw.skipped.len())
            }
        ),
    );
    let mut lx = 14.0;
    for (c, name) in sw.policies.iter().enumerate() {
        let col = series_colour(c);
        s.rect(
            lx,
            54.0,
            22.0,
            10.0,
            &format!("fill=\"{col}\" fill-opacity=\"0.2\""),
        );
        s.line(
            lx,
            59.0,
            lx + 22.0,
            59.0,
            &format!("stroke=\"{col}\" stroke-width=\"2.5\""),
        );
        s.text(lx + 28.0, 63.0, 12.0, Anchor::Start, name);
        lx += 40.0 + 7.5 * name.len() as f64;
    }
}

/// What every panel of a sweep plot shares.
struct SweepPlot<'a> {
    sw: &'a Sweep,
    grid: &'a Grid,
    /// The axis on the horizontal.
    x: usize,
    /// The axes that tell panels apart.
    others: &'a [usize],
    /// The horizontal axis's values, ascending.
    sorted: &'a [f64],
}

impl SweepPlot<'_> {
    /// One panel (its frame's axes drawn): title, labels, every policy's
    /// series and the marks of skipped points.
    fn panel(&self, s: &mut Svg, f: &Frame, key: &[f64], (ox, oy): (f64, f64)) {
        let (sw, grid, x, others) = (self.sw, self.grid, self.x, self.others);
        let title = others
            .iter()
            .zip(key)
            .map(|(&k, v)| format!("{} = {}", grid.axes[k].path, num(*v, 6)))
            .collect::<Vec<_>>()
            .join(", ");
        if !title.is_empty() {
            s.text_attrs(
                f.left + f.width / 2.0,
                oy + 16.0,
                12.0,
                Anchor::Middle,
                &title,
                "font-weight=\"bold\"",
            );
        }
        s.text(
            f.left + f.width / 2.0,
            f.bottom() + 34.0,
            12.0,
            Anchor::Middle,
            &grid.axes[x].path,
        );
        s.vtext(
            ox + 16.0,
            f.top + f.height / 2.0,
            12.0,
            "throughput per episode",
        );

        // The points of this panel, by x; None where the point was skipped.
        let mut line: Vec<(f64, Option<usize>)> = self
            .sorted
            .iter()
            .map(|&xv| {
                let at = sw.points.iter().position(|p| {
                    p.values[x] == xv && others.iter().zip(key).all(|(&k, v)| p.values[k] == *v)
                });
                (xv, at)
            })
            .collect();
        line.sort_by(|a, b| a.0.total_cmp(&b.0));
        for c in 0..sw.policies.len() {
            // Contiguous runs of evaluated points.
            let mut runs: Vec<Vec<(f64, usize)>> = vec![Vec::new()];
            for &(xv, at) in &line {
                match (at, runs.last_mut()) {
                    (Some(i), Some(r)) => r.push((xv, i)),
                    _ => runs.push(Vec::new()),
                }
            }
            for run in runs.iter().filter(|r| !r.is_empty()) {
                self.run(s, f, c, run);
            }
        }
        mark_skipped(s, f, &line);
    }

    /// One contiguous run of policy `c`'s points: the Q1–Q3 band, the median
    /// line and a dot per point whose tooltip gives its numbers.
    fn run(&self, s: &mut Svg, f: &Frame, c: usize, run: &[(f64, usize)]) {
        let sw = self.sw;
        let colr = series_colour(c);
        let q = |i: usize| &sw.points[i].results[c].summary.throughput;
        let mut band: Vec<(f64, f64)> = run
            .iter()
            .map(|&(xv, i)| (f.x.at(xv), f.y.at(q(i).q3)))
            .collect();
        band.extend(
            run.iter()
                .rev()
                .map(|&(xv, i)| (f.x.at(xv), f.y.at(q(i).q1))),
        );
        if run.len() == 1 {
            let (xv, i) = run[0];
            s.rect(
                f.x.at(xv) - 4.0,
                f.y.at(q(i).q3),
                8.0,
                f.y.at(q(i).q1) - f.y.at(q(i).q3),
                &format!("fill=\"{colr}\" fill-opacity=\"0.2\""),
            );
        } else {
            s.polygon(
                &band,
                &format!("fill=\"{colr}\" fill-opacity=\"0.18\" stroke=\"none\""),
            );
        }
        let med: Vec<(f64, f64)> = run
            .iter()
            .map(|&(xv, i)| (f.x.at(xv), f.y.at(q(i).median)))
            .collect();
        s.polyline(
            &med,
            &format!("stroke=\"{colr}\" stroke-width=\"2.2\" stroke-linejoin=\"round\""),
        );
        for (&(xv, i), &(px, py)) in run.iter().zip(&med) {
            let r = &sw.points[i].results[c].summary;
            s.open_group(&format!(
                "{} at {} = {}: median {:.1}, Q1 {:.1}, Q3 {:.1}, mean {:.1} [{:.1}, {:.1}]",
                r.label,
                self.grid.axes[self.x].path,
                num(xv, 6),
                r.throughput.median,
                r.throughput.q1,
                r.throughput.q3,
                r.mean.mean,
                r.mean.lo,
                r.mean.hi
            ));
            s.circle(
                px,
                py,
                3.2,
                &format!("fill=\"{colr}\" stroke=\"#fff\" stroke-width=\"0.8\""),
            );
            s.close_group();
        }
    }
}

/// Marks skipped x values so a gap is not mistaken for missing data.
fn mark_skipped(s: &mut Svg, f: &Frame, line: &[(f64, Option<usize>)]) {
    for &(xv, at) in line {
        if at.is_none() {
            let px = f.x.at(xv);
            s.line(
                px,
                f.top,
                px,
                f.bottom(),
                "stroke=\"#b00\" stroke-width=\"1\" stroke-dasharray=\"4 3\"",
            );
            s.raw(&format!(
                "<text x=\"{0:.1}\" y=\"{1:.1}\" font-size=\"10\" text-anchor=\"end\" fill=\"#b00\" transform=\"rotate(-90 {0:.1} {1:.1})\">invalid layout</text>",
                px - 3.0,
                f.top + 4.0
            ));
        }
    }
}

/// Box plots of throughput per policy (whiskers at min and max, box from Q1
/// to Q3, a thick median line: the paper's five numbers), with the paired
/// improvement over the baseline written beside each box.
pub fn eval_box_svg(ev: &Evaluation) -> String {
    let n = ev.summaries.len().max(1);
    let slot = 200.0;
    let left = 78.0;
    let top = 70.0;
    let ph = 380.0;
    let w = left + n as f64 * slot + 20.0;
    let mut s = Svg::new(w, top + ph + 70.0);
    let (lo, hi) = extent(
        ev.summaries
            .iter()
            .flat_map(|x| [x.throughput.min, x.throughput.max]),
    );
    let yr = data_range(lo, hi);
    let f = Frame::new(left, top, n as f64 * slot, ph, (0.0, n as f64), yr);
    f.draw_axes(&mut s, &[], 0);
    s.title(
        16.0,
        &format!(
            "Throughput per policy — {}, {}",
            ev.layout,
            seed_set(&ev.seeds, "seeds")
        ),
    );
    s.text(
        14.0,
        44.0,
        12.0,
        Anchor::Start,
        &format!(
            "whiskers: min and max; box: Q1–Q3; line: median. Beside each box: paired % improvement over {} (mean, 95 % CI) and wins/losses on the same seeds",
            ev.baseline
        ),
    );
    s.vtext(18.0, top + ph / 2.0, 12.0, "throughput per episode");
    for (i, x) in ev.summaries.iter().enumerate() {
        let col = series_colour(i);
        let cx = left + i as f64 * slot + 52.0;
        let bw = 46.0;
        let t = &x.throughput;
        box_glyph(&mut s, &f, cx, bw, t, col, &x.label);
        let ymed = f.y.at(t.median);
        s.text_attrs(
            cx,
            f.bottom() + 18.0,
            13.0,
            Anchor::Middle,
            &x.label,
            "font-weight=\"bold\"",
        );
        let tx = cx + bw / 2.0 + 10.0;
        let mut lines = vec![format!("median {:.1}", t.median)];
        match &x.vs_baseline {
            Some(p) => {
                lines.push(format!("{:+.2} % paired", p.pct.mean));
                lines.push(format!("[{:+.2}, {:+.2}]", p.pct.lo, p.pct.hi));
                lines.push(format!("median {:+.2} %", p.median_pct));
                lines.push(format!("W/L {}/{}", p.wins, p.losses));
            }
            None => lines.push("baseline".into()),
        }
        if x.gridlocks > 0 {
            lines.push(format!("{} gridlocked", x.gridlocks));
        }
        let y0 = (ymed - 6.0 * (lines.len() as f64 - 1.0)).max(f.top + 12.0);
        for (k, l) in lines.iter().enumerate() {
            s.text_attrs(
                tx,
                y0 + 14.0 * k as f64,
                11.0,
                Anchor::Start,
                l,
                if k == 1 && x.vs_baseline.is_some() {
                    "font-weight=\"bold\""
                } else {
                    ""
                },
            );
        }
    }
    s.finish()
}

/// One box-and-whiskers glyph centred at `cx`, `bw` wide.
pub fn box_glyph(s: &mut Svg, f: &Frame, cx: f64, bw: f64, t: &FiveNumber, col: &str, label: &str) {
    let (ymin, yq1, ymed, yq3, ymax) = (
        f.y.at(t.min),
        f.y.at(t.q1),
        f.y.at(t.median),
        f.y.at(t.q3),
        f.y.at(t.max),
    );
    s.open_group(&format!(
        "{label}: min {:.0}, Q1 {:.1}, median {:.1}, Q3 {:.1}, max {:.0}",
        t.min, t.q1, t.median, t.q3, t.max
    ));
    let stroke = format!("stroke=\"{col}\" stroke-width=\"1.5\"");
    s.line(cx, ymax, cx, yq3, &stroke);
    s.line(cx, yq1, cx, ymin, &stroke);
    s.line(cx - bw / 4.0, ymax, cx + bw / 4.0, ymax, &stroke);
    s.line(cx - bw / 4.0, ymin, cx + bw / 4.0, ymin, &stroke);
    s.rect(
        cx - bw / 2.0,
        yq3,
        bw,
        yq1 - yq3,
        &format!("fill=\"{col}\" fill-opacity=\"0.22\" {stroke}"),
    );
    s.line(
        cx - bw / 2.0,
        ymed,
        cx + bw / 2.0,
        ymed,
        &format!("stroke=\"{col}\" stroke-width=\"3\""),
    );
    s.close_group();
}
