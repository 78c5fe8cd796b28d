//! A very small SVG writer: shapes, text, linear scales, tick placement and
//! colour scales, written by hand so that reports need no plotting crate and
//! open in any browser.
//!
//! Everything is plain SVG 1.1 with presentation attributes (no CSS, no
//! scripts), so the files also render in image viewers and on GitHub.

use std::fmt::Write as _;

/// Colour-blind-safe categorical palette (Okabe and Ito), one per series.
pub const PALETTE: [&str; 8] = [
    "#0072B2", "#D55E00", "#009E73", "#CC79A7", "#E69F00", "#56B4E9", "#F0E442", "#000000",
];

/// Colour of series `i` (cycles through [`PALETTE`]).
pub fn series_colour(i: usize) -> &'static str {
    PALETTE[i % PALETTE.len()]
}

/// Escapes text for use inside SVG elements and attribute values.
pub fn esc(s: &str) -> String {
    let mut o = String::with_capacity(s.len());
    for c in s.chars() {
        match c {
            '&' => o.push_str("&amp;"),
            '<' => o.push_str("&lt;"),
            '>' => o.push_str("&gt;"),
            '"' => o.push_str("&quot;"),
            '\'' => o.push_str("&#39;"),
            _ => o.push(c),
        }
    }
    o
}

pub use crate::model::params::num;

/// Coordinates are written with one decimal: finer than any screen needs and
/// keeps files small.
fn c(x: f64) -> String {
    num(x, 1)
}

/// Text anchoring.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Anchor {
    /// Left-aligned at x.
    Start,
    /// Centred on x.
    Middle,
    /// Right-aligned at x.
    End,
}

impl Anchor {
    fn word(self) -> &'static str {
        match self {
            Anchor::Start => "start",
            Anchor::Middle => "middle",
            Anchor::End => "end",
        }
    }
}

/// An SVG document being written.
#[derive(Debug, Clone)]
pub struct Svg {
    width: f64,
    height: f64,
    body: String,
    /// Estimated right end of the widest text: [`Svg::finish`] widens the
    /// canvas to it, so a title longer than a small plot is never cut.
    text_right: f64,
}

/// Rough width of `s` at `size` px in Helvetica (text is not measured; this
/// errs wide, as a cut title is worse than a margin).
fn text_width(s: &str, size: f64) -> f64 {
    s.chars().count() as f64 * size * 0.6
}

impl Svg {
    /// A blank white canvas of `width` x `height` pixels.
    pub fn new(width: f64, height: f64) -> Svg {
        // The white background is written by `finish`, at the final width.
        Svg {
            width,
            height,
            body: String::new(),
            text_right: 0.0,
        }
    }

    /// Canvas width.
    pub fn width(&self) -> f64 {
        self.width
    }

    /// Canvas height.
    pub fn height(&self) -> f64 {
        self.height
    }

    /// Appends raw SVG (for elements this writer has no helper for).
    pub fn raw(&mut self, text: &str) {
        self.body.push_str(text);
        self.body.push('\n');
    }

    /// A rectangle; `attrs` are extra attributes such as `fill="#eee"`.
    pub fn rect(&mut self, x: f64, y: f64, w: f64, h: f64, attrs: &str) {
        let _ = writeln!(
            self.body,
            "<rect x=\"{}\" y=\"{}\" width=\"{}\" height=\"{}\" {attrs}/>",
            c(x),
            c(y),
            c(w.max(0.0)),
            c(h.max(0.0))
        );
    }

    /// A straight line.
    pub fn line(&mut self, x1: f64, y1: f64, x2: f64, y2: f64, attrs: &str) {
        let _ = writeln!(
            self.body,
            "<line x1=\"{}\" y1=\"{}\" x2=\"{}\" y2=\"{}\" {attrs}/>",
            c(x1),
            c(y1),
            c(x2),
            c(y2)
        );
    }

    /// An open polyline through `pts`.
    pub fn polyline(&mut self, pts: &[(f64, f64)], attrs: &str) {
        if pts.is_empty() {
            return;
        }
        let _ = writeln!(
            self.body,
            "<polyline points=\"{}\" fill=\"none\" {attrs}/>",
            points(pts)
        );
    }

    /// A closed polygon through `pts`.
    pub fn polygon(&mut self, pts: &[(f64, f64)], attrs: &str) {
        if pts.is_empty() {
            return;
        }
        let _ = writeln!(self.body, "<polygon points=\"{}\" {attrs}/>", points(pts));
    }

    /// A path with SVG path data `d`.
    pub fn path(&mut self, d: &str, attrs: &str) {
        let _ = writeln!(self.body, "<path d=\"{d}\" {attrs}/>");
    }

    /// A circle.
    pub fn circle(&mut self, cx: f64, cy: f64, r: f64, attrs: &str) {
        let _ = writeln!(
            self.body,
            "<circle cx=\"{}\" cy=\"{}\" r=\"{}\" {attrs}/>",
            c(cx),
            c(cy),
            c(r)
        );
    }

    /// Text at (x, y) (baseline), `size` px, escaped.
    pub fn text(&mut self, x: f64, y: f64, size: f64, anchor: Anchor, s: &str) {
        self.text_attrs(x, y, size, anchor, s, "");
    }

    /// Text with extra attributes (e.g. `font-weight="bold"`, `fill=...`).
    pub fn text_attrs(&mut self, x: f64, y: f64, size: f64, anchor: Anchor, s: &str, attrs: &str) {
        let w = text_width(s, size);
        let right = match anchor {
            Anchor::Start => x + w,
            Anchor::Middle => x + w / 2.0,
            Anchor::End => x,
        };
        self.text_right = self.text_right.max(right);
        let _ = writeln!(
            self.body,
            "<text x=\"{}\" y=\"{}\" font-size=\"{}\" text-anchor=\"{}\" {attrs}>{}</text>",
            c(x),
            c(y),
            num(size, 1),
            anchor.word(),
            esc(s)
        );
    }

    /// Text rotated by -90 degrees about (x, y), for vertical axis titles.
    pub fn vtext(&mut self, x: f64, y: f64, size: f64, s: &str) {
        let _ = writeln!(
            self.body,
            "<text x=\"{}\" y=\"{}\" font-size=\"{}\" text-anchor=\"middle\" transform=\"rotate(-90 {} {})\">{}</text>",
            c(x),
            c(y),
            num(size, 1),
            c(x),
            c(y),
            esc(s)
        );
    }

    /// Opens a group with a tooltip title (browsers show it on hover).
    pub fn open_group(&mut self, title: &str) {
        let _ = writeln!(self.body, "<g><title>{}</title>", esc(title));
    }

    /// Closes the group opened last.
    pub fn close_group(&mut self) {
        self.body.push_str("</g>\n");
    }

    /// A chart's bold title at the top left.
    pub fn title(&mut self, size: f64, text: &str) {
        self.text_attrs(
            14.0,
            24.0,
            size,
            Anchor::Start,
            text,
            "font-weight=\"bold\"",
        );
    }

    /// The finished document.
    pub fn finish(self) -> String {
        let width = self.width.max((self.text_right + 10.0).ceil());
        format!(
            "<?xml version=\"1.0\" encoding=\"UTF-8\"?>\n<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"{w}\" height=\"{h}\" viewBox=\"0 0 {w} {h}\" font-family=\"Helvetica, Arial, sans-serif\">\n<rect x=\"0\" y=\"0\" width=\"{w}\" height=\"{h}\" fill=\"#ffffff\"/>\n{}</svg>\n",
            self.body,
            w = c(width),
            h = c(self.height)
        )
    }
}

/// A linear map from data to pixels.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Scale {
    /// Data value mapped to `r0`.
    pub d0: f64,
    /// Data value mapped to `r1`.
    pub d1: f64,
    /// Pixel of `d0`.
    pub r0: f64,
    /// Pixel of `d1`.
    pub r1: f64,
}

impl Scale {
    /// Maps `[d0, d1]` onto `[r0, r1]`; a degenerate domain is widened so
    /// that a single value sits in the middle.
    pub fn new(d0: f64, d1: f64, r0: f64, r1: f64) -> Scale {
        let (d0, d1) = if (d1 - d0).abs() < 1e-12 {
            let pad = if d0.abs() > 1e-12 {
                d0.abs() * 0.05
            } else {
                1.0
            };
            (d0 - pad, d1 + pad)
        } else {
            (d0, d1)
        };
        Scale { d0, d1, r0, r1 }
    }

    /// Pixel of data value `x`.
    pub fn at(&self, x: f64) -> f64 {
        self.r0 + (x - self.d0) / (self.d1 - self.d0) * (self.r1 - self.r0)
    }
}

/// About `n` round tick values covering `[lo, hi]` (steps of 1, 2 or 5
/// times a power of ten).
pub fn nice_ticks(lo: f64, hi: f64, n: usize) -> Vec<f64> {
    if !(lo.is_finite() && hi.is_finite()) || n == 0 {
        return Vec::new();
    }
    let (lo, hi) = if hi - lo < 1e-12 {
        (lo - 1.0, hi + 1.0)
    } else {
        (lo, hi)
    };
    let raw = (hi - lo) / n as f64;
    let mag = 10f64.powf(raw.log10().floor());
    let step = [1.0, 2.0, 2.5, 5.0, 10.0]
        .iter()
        .map(|m| m * mag)
        .find(|s| *s >= raw)
        .unwrap_or(10.0 * mag);
    let first = (lo / step).ceil() * step;
    let mut v = Vec::new();
    let mut k = 0;
    loop {
        let t = first + k as f64 * step;
        if t > hi + step * 1e-9 {
            break;
        }
        // Snap away binary noise such as 0.30000000000000004.
        v.push((t / step).round() * step);
        k += 1;
        if k > 1000 {
            break;
        }
    }
    v
}

/// `[lo, hi]` widened outwards to round values with a little headroom, for
/// an axis that should not hug the data.
pub fn padded_range(lo: f64, hi: f64) -> (f64, f64) {
    let span = (hi - lo).abs().max(hi.abs() * 0.02).max(1e-9);
    let lo = lo - span * 0.08;
    let hi = hi + span * 0.08;
    let t = nice_ticks(lo, hi, 6);
    let step = if t.len() >= 2 { t[1] - t[0] } else { span };
    ((lo / step).floor() * step, (hi / step).ceil() * step)
}

/// The smallest and largest of `xs`, `(inf, -inf)` when empty (what
/// [`data_range`] reads as "no data"); NaNs are skipped.
pub fn extent(xs: impl IntoIterator<Item = f64>) -> (f64, f64) {
    xs.into_iter()
        .filter(|x| !x.is_nan())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), x| {
            (a.min(x), b.max(x))
        })
}

/// The y range of a chart whose data spans `lo..hi`: [`padded_range`], or
/// 0..1 when there is no data (both infinite).
pub fn data_range(lo: f64, hi: f64) -> (f64, f64) {
    if lo.is_finite() && hi.is_finite() {
        padded_range(lo, hi)
    } else {
        (0.0, 1.0)
    }
}

/// Sequential colour for `t` in [0, 1] (a viridis-like ramp: dark blue to
/// yellow), as `#rrggbb`.
pub fn ramp(t: f64) -> String {
    const STOPS: [(f64, [f64; 3]); 5] = [
        (0.0, [68.0, 1.0, 84.0]),
        (0.25, [59.0, 82.0, 139.0]),
        (0.5, [33.0, 145.0, 140.0]),
        (0.75, [94.0, 201.0, 98.0]),
        (1.0, [253.0, 231.0, 37.0]),
    ];
    let t = if t.is_finite() {
        t.clamp(0.0, 1.0)
    } else {
        0.0
    };
    let mut i = 0;
    while i + 2 < STOPS.len() && t > STOPS[i + 1].0 {
        i += 1;
    }
    let (a, ca) = STOPS[i];
    let (b, cb) = STOPS[i + 1];
    let f = if b > a { (t - a) / (b - a) } else { 0.0 };
    let ch = |k: usize| (ca[k] + f * (cb[k] - ca[k])).round().clamp(0.0, 255.0) as u8;
    format!("#{:02x}{:02x}{:02x}", ch(0), ch(1), ch(2))
}

/// Draws a horizontal legend bar for [`ramp`] at (x, y), `w` wide, with
/// `lo`/`hi` labels and a caption.
pub fn ramp_legend(s: &mut Svg, x: f64, y: f64, w: f64, lo: &str, hi: &str, caption: &str) {
    let n = 20;
    for i in 0..n {
        let t = i as f64 / (n - 1) as f64;
        s.rect(
            x + w * i as f64 / n as f64,
            y,
            w / n as f64 + 0.5,
            10.0,
            &format!("fill=\"{}\"", ramp(t)),
        );
    }
    s.rect(
        x,
        y,
        w,
        10.0,
        "fill=\"none\" stroke=\"#555\" stroke-width=\"0.5\"",
    );
    s.text(x, y + 22.0, 10.0, Anchor::Start, lo);
    s.text(x + w, y + 22.0, 10.0, Anchor::End, hi);
    s.text(x + w / 2.0, y - 4.0, 10.0, Anchor::Middle, caption);
}

/// A plot frame: axes box, grid lines, tick labels and titles.
#[derive(Debug, Clone)]
pub struct Frame {
    /// Left edge of the plotting area.
    pub left: f64,
    /// Top edge.
    pub top: f64,
    /// Width of the plotting area.
    pub width: f64,
    /// Height of the plotting area.
    pub height: f64,
    /// Data-to-pixel map along x.
    pub x: Scale,
    /// Data-to-pixel map along y.
    pub y: Scale,
}

impl Frame {
    /// A frame whose plotting area is `(left, top, width, height)`, showing
    /// data `xr` by `yr`.
    pub fn new(
        left: f64,
        top: f64,
        width: f64,
        height: f64,
        xr: (f64, f64),
        yr: (f64, f64),
    ) -> Frame {
        Frame {
            left,
            top,
            width,
            height,
            x: Scale::new(xr.0, xr.1, left, left + width),
            y: Scale::new(yr.0, yr.1, top + height, top),
        }
    }

    /// Bottom edge.
    pub fn bottom(&self) -> f64 {
        self.top + self.height
    }

    /// Right edge.
    pub fn right(&self) -> f64 {
        self.left + self.width
    }

    /// Draws the y grid with labels (and x ticks unless `xticks` is empty).
    pub fn draw_axes(&self, s: &mut Svg, xticks: &[(f64, String)], ylabel_digits: usize) {
        s.rect(
            self.left,
            self.top,
            self.width,
            self.height,
            "fill=\"#fbfbfb\" stroke=\"none\"",
        );
        for t in nice_ticks(self.y.d0.min(self.y.d1), self.y.d0.max(self.y.d1), 6) {
            let py = self.y.at(t);
            if py < self.top - 0.5 || py > self.bottom() + 0.5 {
                continue;
            }
            s.line(
                self.left,
                py,
                self.right(),
                py,
                "stroke=\"#e0e0e0\" stroke-width=\"1\"",
            );
            s.text(
                self.left - 6.0,
                py + 4.0,
                11.0,
                Anchor::End,
                &num(t, ylabel_digits),
            );
        }
        for (t, label) in xticks {
            let px = self.x.at(*t);
            if px < self.left - 0.5 || px > self.right() + 0.5 {
                continue;
            }
            s.line(
                px,
                self.bottom(),
                px,
                self.bottom() + 4.0,
                "stroke=\"#555\" stroke-width=\"1\"",
            );
            s.text(px, self.bottom() + 16.0, 11.0, Anchor::Middle, label);
        }
        s.rect(
            self.left,
            self.top,
            self.width,
            self.height,
            "fill=\"none\" stroke=\"#555\" stroke-width=\"1\"",
        );
    }
}

/// An SVG `points` attribute value: `x,y x,y ...`.
fn points(pts: &[(f64, f64)]) -> String {
    pts.iter()
        .map(|(x, y)| format!("{},{}", c(*x), c(*y)))
        .collect::<Vec<_>>()
        .join(" ")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ticks_are_round() {
        assert_eq!(
            nice_ticks(0.0, 10.0, 5),
            vec![0.0, 2.0, 4.0, 6.0, 8.0, 10.0]
        );
        let t = nice_ticks(4013.0, 4611.0, 6);
        assert!(t.iter().all(|x| x % 100.0 == 0.0), "{t:?}");
    }

    #[test]
    fn escapes_markup() {
        assert_eq!(esc("a<b & \"c\""), "a&lt;b &amp; &quot;c&quot;");
    }

    #[test]
    fn numbers_are_compact() {
        assert_eq!(num(2.50, 2), "2.5");
        assert_eq!(num(-0.0001, 2), "0");
        assert_eq!(num(300.0, 1), "300");
    }

    #[test]
    fn ramp_ends() {
        assert_eq!(ramp(0.0), "#440154");
        assert_eq!(ramp(1.0), "#fde725");
    }
}
