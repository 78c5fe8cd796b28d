//! Fixed-width text tables: a header line and rows, each column with its
//! heading, width and alignment, laid out by a template that reads like the
//! header line it writes: `"  {point:<6} {busy:>6}  {mean:>7+}"` is a
//! column `point` 6 wide padded on the right after an indent of two spaces,
//! a column `busy` 6 wide padded on the left after one space, and a column
//! `mean` at least 7 wide (wider if a cell is) after two spaces.
//!
//! Cells come formatted (`format!("{x:.1}")`) and the table pads them, so
//! the row `format!("{:>7.1}", x)` becomes the cell `format!("{x:.1}")` in a
//! column of width 7. A cell wider than its column is written whole and
//! pushes the rest of its line right, as `format!` does.

use std::fmt::Write as _;

/// How a column lines up its cells.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Align {
    /// Padded on the right (`<`).
    Left,
    /// Padded on the left (`>`), for numbers.
    Right,
}

/// One column: the text before it, its heading and how it pads.
#[derive(Debug, Clone)]
struct Col {
    before: String,
    head: String,
    align: Align,
    width: usize,
    /// As wide as its widest cell or heading, if that is wider.
    fit: bool,
}

/// A text table: columns from [`Table::new`] (and [`Table::col`]), rows
/// from [`Table::row`], then [`Table::write`].
#[derive(Debug, Clone, Default)]
pub struct Table {
    cols: Vec<Col>,
    /// Cells (one per column, or fewer) and the text after them.
    rows: Vec<(Vec<String>, String)>,
}

impl Table {
    /// A table laid out by `template` (see the module's docs): literal text
    /// and fields `{HEADING:<WIDTH}` or `{HEADING:>WIDTH}`, `+` after the
    /// width for a column that widens to its widest cell. The text before a
    /// field is written before its column, on every line.
    ///
    /// # Panics
    /// On a template that is not of that form: templates are the code's own
    /// literals, never input.
    pub fn new(template: &str) -> Table {
        Table::default().then(template)
    }

    /// Appends the columns of `template` (as [`Table::new`] reads it).
    pub fn then(mut self, template: &str) -> Table {
        let mut rest = template;
        while let Some(open) = rest.find('{') {
            let close = (rest[open..].find('}').map(|c| open + c))
                .unwrap_or_else(|| bad(template, &rest[open..]));
            let field = &rest[open + 1..close];
            let (head, spec) = (field.rsplit_once(':')).unwrap_or_else(|| bad(template, field));
            let align = match spec.chars().next() {
                Some('<') => Align::Left,
                Some('>') => Align::Right,
                _ => bad(template, field),
            };
            let digits = &spec[1..];
            let (digits, fit) = match digits.strip_suffix('+') {
                Some(d) => (d, true),
                None => (digits, false),
            };
            let width = digits.parse().unwrap_or_else(|_| bad(template, field));
            self.cols.push(Col {
                before: rest[..open].to_string(),
                head: head.to_string(),
                align,
                width,
                fit,
            });
            rest = &rest[close + 1..];
        }
        assert!(
            rest.is_empty(),
            "table template {template:?}: text after the last field"
        );
        self
    }

    /// Appends one column `width` wide after the text `before`: for a
    /// heading the code does not know (a swept parameter's name).
    pub fn col(mut self, before: &str, head: &str, align: Align, width: usize) -> Table {
        self.cols.push(Col {
            before: before.to_string(),
            head: head.to_string(),
            align,
            width,
            fit: false,
        });
        self
    }

    /// A row per item, its cells made by `cells`.
    pub fn rows<T>(
        mut self,
        items: impl IntoIterator<Item = T>,
        cells: impl Fn(T) -> Vec<String>,
    ) -> Table {
        for it in items {
            self.row(cells(it));
        }
        self
    }

    /// A row: one cell per column.
    pub fn row(&mut self, cells: Vec<String>) {
        self.row_then(cells, String::new());
    }

    /// A row followed by `tail`, which starts where the column after the
    /// last cell would (right after the last cell when every column has
    /// one): a remark such as "  (2 gridlocked)", or the text of a row that
    /// fills only its first columns.
    pub fn row_then(&mut self, cells: Vec<String>, tail: String) {
        self.rows.push((cells, tail));
    }

    /// Appends the header line and the rows to `s`, one line each.
    pub fn write(&self, s: &mut String) {
        let widths: Vec<usize> = (self.cols.iter().enumerate())
            .map(|(i, c)| {
                let cells = self.rows.iter().filter_map(|r| r.0.get(i));
                match cells.map(String::len).chain([c.head.len()]).max() {
                    Some(n) if c.fit => c.width.max(n),
                    _ => c.width,
                }
            })
            .collect();
        let heads: Vec<&str> = self.cols.iter().map(|c| c.head.as_str()).collect();
        self.line(s, &widths, &heads, "");
        for (cells, tail) in &self.rows {
            let cells: Vec<&str> = cells.iter().map(String::as_str).collect();
            self.line(s, &widths, &cells, tail);
        }
    }

    fn line(&self, s: &mut String, widths: &[usize], cells: &[&str], tail: &str) {
        for ((cell, c), &w) in cells.iter().zip(&self.cols).zip(widths) {
            s.push_str(&c.before);
            let _ = match c.align {
                Align::Left => write!(s, "{cell:<w$}"),
                Align::Right => write!(s, "{cell:>w$}"),
            };
        }
        if !tail.is_empty() {
            if let Some(next) = self.cols.get(cells.len()) {
                s.push_str(&next.before);
            }
            s.push_str(tail);
        }
        s.push('\n');
    }
}

/// A template that [`Table::new`] cannot read.
fn bad(template: &str, field: &str) -> ! {
    panic!("table template {template:?}: {{{field}}} is not {{HEADING:<WIDTH}}")
}

/// A share as a whole percentage, `0.25` as `25%` (a cell).
pub fn percent(x: f64) -> String {
    format!("{:.0}%", x * 100.0)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pads_like_format_and_fits_names() {
        let mut t = Table::new("  {name:<2+} {x:>5}  {y:>3}");
        t.row(vec!["long".into(), format!("{:.1}", 2.25), "123456".into()]);
        t.row_then(vec!["a".into()], "only a name".into());
        t.row_then(vec!["b".into(), "1".into(), "2".into()], " (!)".into());
        let mut s = String::new();
        t.write(&mut s);
        let want = format!(
            "  {:<4} {:>5}  {:>3}\n  {:<4} {:>5.1}  {:>3}\n  {:<4} only a name\n  {:<4} {:>5}  {:>3} (!)\n",
            "name", "x", "y", "long", 2.25, "123456", "a", "b", 1, 2
        );
        assert_eq!(s, want);
    }

    #[test]
    fn columns_come_before_a_template() {
        let mut t = Table::default()
            .col("", "p", Align::Right, 3)
            .then(" {q:<2}");
        t.row_then(vec!["1".into()], "skipped".into());
        let mut s = String::new();
        t.write(&mut s);
        assert_eq!(s, "  p q \n  1 skipped\n");
    }

    #[test]
    #[should_panic(expected = "is not {HEADING:<WIDTH}")]
    fn a_field_without_a_width_is_refused() {
        let _ = Table::new("{name}");
    }
}
