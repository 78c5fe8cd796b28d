//! Parameter sweeps: a grid of layout variants, each evaluated under one or
//! more policies on the same seeds.
//!
//! A sweep is given as `--set PATH=VALUES` options. `PATH` names a layout
//! parameter (see [`crate::model::params`]; `docs/what-if.md` explains each), `VALUES`
//! is a comma-separated list whose items are numbers or inclusive ranges
//! `a..b` (step 1) and `a..b:step`. Several `--set` make the full grid (the
//! first one varies slowest). Settings are applied to a copy of the base
//! layout in the order given, multiplying scales (`demand_scale`,
//! `arrival_scale`) last, so they scale whatever the other settings left.
//!
//! Every grid point runs on the same seeds (common random numbers): the
//! difference between two points on one seed comes from the parameter, not
//! from different arrivals, so paired comparisons between points are sharp.
//! A grid point whose layout fails validation (say, more pallets than the
//! loops hold) is reported and skipped; the sweep fails only if every point
//! is invalid.

use crate::model::layout::{Layout, LayoutError};
use crate::model::params::{num, paths_help, Param};
use crate::model::plant::Plant;
use crate::progress::Meter;
use crate::registry::RegistryError;
use crate::resume::Cells;
use crate::stats::{paired, Paired};
use crate::study::eval::{run_matrix, summarize, Contender, Outcome, Summary};
use rayon::prelude::*;
use serde::Serialize;
use std::sync::Arc;

/// Most values one `--set` may produce.
pub const MAX_VALUES: usize = 10_000;
/// Most grid points a sweep may have.
pub const MAX_POINTS: usize = 100_000;

/// Why a sweep could not be set up or run.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum SweepError {
    /// A `--set` without `=`.
    #[error("--set \"{spec}\": expected PATH=VALUES, e.g. pallets=300..700:50 or demand_scale=0.8,1.0,1.2")]
    NoEquals {
        /// The option as given.
        spec: String,
    },
    /// A path that names no parameter.
    #[error("--set \"{spec}\": unknown parameter \"{path}\"{hint}; valid parameters:\n{valid}")]
    UnknownPath {
        /// The option as given.
        spec: String,
        /// The path part.
        path: String,
        /// Extra detail (unknown connector or node name).
        hint: String,
        /// The list of valid paths, one per line.
        valid: String,
    },
    /// Values that do not parse or do not fit the parameter.
    #[error("--set \"{spec}\": {reason}")]
    BadValues {
        /// The option as given.
        spec: String,
        /// What is wrong.
        reason: String,
    },
    /// The same path in two `--set`.
    #[error("parameter \"{0}\" is set twice; give all its values in one --set")]
    Duplicate(String),
    /// No `--set` at all.
    #[error("nothing to sweep: give at least one --set PATH=VALUES (see `mhs-des sweep --list`)")]
    Empty,
    /// The grid is too large to be meant.
    #[error("the grid has {points} points; at most {MAX_POINTS} are allowed")]
    TooLarge {
        /// Points the grid would have.
        points: u128,
    },
    /// `--x` names no swept parameter.
    #[error("--x \"{x}\" is not one of the swept parameters ({axes})")]
    BadX {
        /// The option.
        x: String,
        /// The swept paths.
        axes: String,
    },
    /// `--reference` names no (valid) grid point.
    #[error("--reference \"{text}\": {reason}")]
    BadReference {
        /// The option.
        text: String,
        /// What is wrong.
        reason: String,
    },
    /// Every grid point's layout is invalid.
    #[error("every grid point is an invalid layout; the first ({point}): {reason}")]
    AllInvalid {
        /// The first point, as `path=value` pairs.
        point: String,
        /// Its layout problems.
        reason: String,
    },
    /// A policy could not be built.
    #[error(transparent)]
    Policy(#[from] RegistryError),
    /// A policy does not fit one grid point's plant.
    #[error("grid point {point}: {reason}; a checkpoint serves every what-if variant of its plant, but not a plant with other points or junctions: leave it out of --policies here, or train one for this plant")]
    PointPolicy {
        /// The point, as `path=value` pairs.
        point: String,
        /// Why the policy does not fit (in the message, so not a `source`).
        reason: Box<RegistryError>,
    },
}

/// Parses a value list: comma-separated numbers and inclusive ranges
/// `a..b` (step 1) or `a..b:step`. Values keep the order given; duplicates
/// are an error.
pub fn parse_values(text: &str) -> Result<Vec<f64>, String> {
    let text = text.trim();
    if text.is_empty() {
        return Err("no values after '='".into());
    }
    let mut out: Vec<f64> = Vec::new();
    for item in text.split(',') {
        let item = item.trim();
        if item.is_empty() {
            return Err(format!("empty item in \"{text}\" (two commas in a row?)"));
        }
        if let Some((a, rest)) = item.split_once("..") {
            let (b, step) = match rest.split_once(':') {
                Some((b, s)) => (b, Some(s)),
                None => (rest, None),
            };
            let a = number(a, item)?;
            let b = number(b, item)?;
            let step = match step {
                Some(s) => number(s, item)?,
                None => 1.0,
            };
            if step <= 0.0 {
                return Err(format!("range \"{item}\": the step must be > 0"));
            }
            if a > b {
                return Err(format!(
                    "range \"{item}\": start {} is after end {} (ranges go upwards)",
                    num(a, 9),
                    num(b, 9)
                ));
            }
            // A little slack so that 0.8..1.2:0.1 includes 1.2 despite
            // binary fractions.
            let n = ((b - a) / step + 1e-9).floor() + 1.0;
            if n > MAX_VALUES as f64 {
                return Err(format!(
                    "range \"{item}\" has {n} values; at most {MAX_VALUES} are allowed"
                ));
            }
            for i in 0..n as usize {
                out.push(round9(a + i as f64 * step));
            }
        } else {
            out.push(number(item, item)?);
        }
        if out.len() > MAX_VALUES {
            return Err(format!("more than {MAX_VALUES} values"));
        }
    }
    for (i, x) in out.iter().enumerate() {
        if out[..i].contains(x) {
            return Err(format!("value {} appears twice", num(*x, 9)));
        }
    }
    Ok(out)
}

fn round9(x: f64) -> f64 {
    let r = (x * 1e9).round() / 1e9;
    if r == 0.0 {
        0.0
    } else {
        r
    }
}

fn number(s: &str, item: &str) -> Result<f64, String> {
    let s = s.trim();
    match s.parse::<f64>() {
        Ok(x) if x.is_finite() => Ok(x),
        _ => Err(format!(
            "\"{s}\" in \"{item}\" is not a number (values look like 500, 0.8, 4..10 or 300..700:50)"
        )),
    }
}

/// One swept parameter.
#[derive(Debug, Clone, PartialEq)]
pub struct Axis {
    /// The path as given.
    pub path: String,
    /// What it changes.
    pub param: Param,
    /// Its values, in the order given.
    pub values: Vec<f64>,
}

impl Axis {
    /// Parses one `PATH=VALUES` option against the base layout.
    pub fn parse(spec: &str, base: &Layout) -> Result<Axis, SweepError> {
        let (path, values) = spec.split_once('=').ok_or_else(|| SweepError::NoEquals {
            spec: spec.to_string(),
        })?;
        let path = path.trim();
        let param = Param::parse(path, base).map_err(|e| SweepError::UnknownPath {
            spec: spec.to_string(),
            path: e.path,
            hint: e.hint,
            valid: paths_help(),
        })?;
        let bad = |reason: String| SweepError::BadValues {
            spec: spec.to_string(),
            reason,
        };
        let values = parse_values(values).map_err(bad)?;
        for &x in &values {
            param
                .check_value(x)
                .map_err(|why| bad(format!("{path} {why}")))?;
        }
        Ok(Axis {
            path: path.to_string(),
            param,
            values,
        })
    }
}

/// The full grid of several axes (first axis varies slowest).
#[derive(Debug, Clone, PartialEq)]
pub struct Grid {
    /// The axes, in `--set` order.
    pub axes: Vec<Axis>,
}

impl Grid {
    /// Parses every `--set` option against the base layout.
    pub fn parse<S: AsRef<str>>(specs: &[S], base: &Layout) -> Result<Grid, SweepError> {
        if specs.is_empty() {
            return Err(SweepError::Empty);
        }
        let mut axes: Vec<Axis> = Vec::new();
        for s in specs {
            let a = Axis::parse(s.as_ref(), base)?;
            if axes.iter().any(|b| b.param == a.param) {
                return Err(SweepError::Duplicate(a.path));
            }
            axes.push(a);
        }
        let points: u128 = axes.iter().map(|a| a.values.len() as u128).product();
        if points > MAX_POINTS as u128 {
            return Err(SweepError::TooLarge { points });
        }
        Ok(Grid { axes })
    }

    /// Number of grid points.
    pub fn len(&self) -> usize {
        self.axes.iter().map(|a| a.values.len()).product()
    }

    /// Whether the grid has no points.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The axis values of point `i` (mixed radix, last axis fastest).
    pub fn point(&self, mut i: usize) -> Vec<f64> {
        let mut v = vec![0.0; self.axes.len()];
        for (k, a) in self.axes.iter().enumerate().rev() {
            let n = a.values.len();
            v[k] = a.values[i % n];
            i /= n;
        }
        v
    }

    /// The base layout with `values` (one per axis) applied: plain settings
    /// in axis order, then scales.
    pub fn layout_at(&self, base: &Layout, values: &[f64]) -> Layout {
        let mut l = base.clone();
        for scales in [false, true] {
            for (a, &v) in self.axes.iter().zip(values) {
                if a.param.is_scale() == scales {
                    a.param.apply(&mut l, v);
                }
            }
        }
        l
    }

    /// `path=value` pairs of a point, for labels.
    pub fn label(&self, values: &[f64]) -> String {
        self.axes
            .iter()
            .zip(values)
            .map(|(a, v)| format!("{}={}", a.path, num(*v, 9)))
            .collect::<Vec<_>>()
            .join(" ")
    }

    /// Index of the grid point with exactly these values.
    pub fn find(&self, values: &[f64]) -> Option<usize> {
        (0..self.len()).find(|&i| self.point(i) == values)
    }

    /// Index of the grid point that is the base layout itself (every axis at
    /// the base's value, scales at 1), if the grid has it.
    pub fn base_point(&self, base: &Layout) -> Option<usize> {
        let v: Option<Vec<f64>> = self.axes.iter().map(|a| a.param.get(base)).collect();
        self.find(&v?)
    }

    /// Parses a reference point given as `path=value,path=value` (every
    /// swept path once).
    pub fn parse_point(&self, text: &str) -> Result<usize, SweepError> {
        let bad = |reason: String| SweepError::BadReference {
            text: text.to_string(),
            reason,
        };
        let mut values: Vec<Option<f64>> = vec![None; self.axes.len()];
        for item in text.split(',') {
            let (p, v) = item
                .split_once('=')
                .ok_or_else(|| bad(format!("\"{item}\" is not PATH=VALUE")))?;
            let k = self
                .axes
                .iter()
                .position(|a| a.path == p.trim())
                .ok_or_else(|| bad(format!("\"{}\" is not a swept parameter", p.trim())))?;
            let x = v
                .trim()
                .parse::<f64>()
                .map_err(|_| bad(format!("\"{}\" is not a number", v.trim())))?;
            values[k] = Some(x);
        }
        let values: Vec<f64> = values
            .iter()
            .zip(&self.axes)
            .map(|(v, a)| v.ok_or_else(|| bad(format!("no value for {}", a.path))))
            .collect::<Result<_, _>>()?;
        self.find(&values)
            .ok_or_else(|| bad("no grid point has these values".into()))
    }

    /// Index of the axis named `path`.
    pub fn axis_index(&self, path: &str) -> Result<usize, SweepError> {
        self.axes
            .iter()
            .position(|a| a.path == path)
            .ok_or_else(|| SweepError::BadX {
                x: path.to_string(),
                axes: self
                    .axes
                    .iter()
                    .map(|a| a.path.as_str())
                    .collect::<Vec<_>>()
                    .join(", "),
            })
    }
}

/// One policy's results at one grid point.
#[derive(Debug, Clone, Serialize)]
pub struct PolicyResult {
    /// Five-number summary, mean and 95 % interval, paired comparison with
    /// the baseline policy at the same point, gridlocks, mean overrides and
    /// recirculations.
    #[serde(flatten)]
    pub summary: Summary,
    /// Paired comparison with the same policy at the reference point (None
    /// there): per-seed % change from the reference, so the effect of the
    /// parameter alone.
    pub vs_reference: Option<Paired>,
    /// Throughput per seed, in seed order.
    pub throughputs: Vec<u64>,
}

/// One evaluated grid point.
#[derive(Debug, Clone, Serialize)]
pub struct SweepPoint {
    /// Index in the full grid.
    pub index: usize,
    /// One value per axis.
    pub values: Vec<f64>,
    /// One result per policy, in policy order.
    pub results: Vec<PolicyResult>,
}

/// A grid point that was not run.
#[derive(Debug, Clone, Serialize)]
pub struct SkippedPoint {
    /// Index in the full grid.
    pub index: usize,
    /// One value per axis.
    pub values: Vec<f64>,
    /// The layout problems.
    pub reason: String,
}

/// A finished sweep.
#[derive(Debug, Clone, Serialize)]
pub struct Sweep {
    /// Base layout name.
    pub layout: String,
    /// Swept paths, in axis order.
    pub params: Vec<String>,
    /// Policy labels.
    pub policies: Vec<String>,
    /// The baseline policy for paired comparisons at each point.
    pub baseline: String,
    /// Grid index of the reference point for comparisons between points.
    pub reference: usize,
    /// The reference point as `path=value` pairs.
    pub reference_label: String,
    /// Seeds used at every point.
    pub seeds: Vec<u64>,
    /// Grid points that ran, in grid order.
    pub points: Vec<SweepPoint>,
    /// Grid points whose layout is invalid.
    pub skipped: Vec<SkippedPoint>,
}

fn layout_reason(e: &LayoutError) -> String {
    let p = e.problems();
    if p.is_empty() {
        e.to_string()
    } else {
        p.iter()
            .map(|x| x.to_string())
            .collect::<Vec<_>>()
            .join("; ")
    }
}

/// A grid point whose layout compiled.
#[derive(Debug, Clone)]
pub struct CompiledPoint {
    /// Index in the full grid.
    pub index: usize,
    /// One value per axis.
    pub values: Vec<f64>,
    /// The plant.
    pub plant: Arc<Plant>,
}

/// Compiles every grid point: the plants that are valid, and the reasons
/// for those that are not.
pub fn compile_grid(
    base: &Layout,
    file: &str,
    grid: &Grid,
) -> (Vec<CompiledPoint>, Vec<SkippedPoint>) {
    let mut ok = Vec::new();
    let mut skipped = Vec::new();
    for i in 0..grid.len() {
        let values = grid.point(i);
        let layout = grid.layout_at(base, &values);
        match Plant::compile(layout, file) {
            Ok(p) => ok.push(CompiledPoint {
                index: i,
                values,
                plant: Arc::new(p),
            }),
            Err(e) => skipped.push(SkippedPoint {
                index: i,
                values,
                reason: layout_reason(&e),
            }),
        }
    }
    (ok, skipped)
}

/// What to run at every grid point.
#[derive(Debug, Clone, Copy)]
pub struct Plan<'a> {
    /// The policies.
    pub contenders: &'a [Contender],
    /// The seeds (the same at every point).
    pub seeds: &'a [u64],
    /// Index of the contender others are compared with at each point.
    pub baseline: usize,
    /// Grid index of the point others are compared with; None: the base
    /// layout's own point if the grid has it, else the first valid point.
    pub reference: Option<usize>,
    /// Where finished episodes are logged (keyed `p{point}/{contender}/{seed}`)
    /// and found again when resuming; call its `finish` before using the sweep.
    pub log: &'a Cells,
}

/// Runs the sweep: every valid grid point x every contender x every seed,
/// in parallel on rayon's pool. `pb` should count
/// `valid points x contenders x seeds` episodes (see [`compile_grid`]).
/// Results do not depend on the thread count.
pub fn run_sweep(
    base: &Layout,
    file: &str,
    grid: &Grid,
    plan: Plan<'_>,
    pb: &dyn Meter,
) -> Result<Sweep, SweepError> {
    let (ok, skipped) = compile_grid(base, file, grid);
    run_compiled(base, grid, ok, skipped, plan, pb)
}

/// [`run_sweep`] on an already compiled grid (so that callers can size a
/// progress bar or report skipped points first).
pub fn run_compiled(
    base: &Layout,
    grid: &Grid,
    ok: Vec<CompiledPoint>,
    skipped: Vec<SkippedPoint>,
    plan: Plan<'_>,
    pb: &dyn Meter,
) -> Result<Sweep, SweepError> {
    let Plan {
        contenders,
        seeds,
        baseline,
        reference,
        log,
    } = plan;
    if ok.is_empty() {
        let first = skipped.first();
        return Err(SweepError::AllInvalid {
            point: first.map(|s| grid.label(&s.values)).unwrap_or_default(),
            reason: first.map(|s| s.reason.clone()).unwrap_or_default(),
        });
    }
    let reference = reference_point(base, grid, &ok, reference)?;
    check_fits(grid, &ok, contenders)?;
    // Points run side by side and each point's episodes in parallel again;
    // rayon's work stealing keeps every core busy to the end either way.
    let runs: Vec<Vec<Vec<Outcome>>> = ok
        .par_iter()
        .map(|p| {
            let scope = format!("p{}/", p.index);
            run_matrix(&p.plant, contenders, seeds, pb, (log, &scope))
        })
        .collect::<Result<_, _>>()?;
    let ref_tp = ok
        .iter()
        .zip(&runs)
        .find(|(p, _)| p.index == reference)
        .map(|(_, e)| throughputs(e))
        .unwrap_or_default();
    let points = ok
        .into_iter()
        .zip(runs)
        .map(|(CompiledPoint { index, values, .. }, eps)| {
            let tps = throughputs(&eps);
            let ev = summarize(&base.name, contenders, seeds, eps, baseline);
            let results = ev
                .summaries
                .into_iter()
                .enumerate()
                .map(|(c, summary)| PolicyResult {
                    summary,
                    vs_reference: (index != reference).then(|| paired(&tps[c], &ref_tp[c])),
                    throughputs: tps[c].iter().map(|&x| x as u64).collect(),
                })
                .collect();
            SweepPoint {
                index,
                values,
                results,
            }
        })
        .collect();
    Ok(Sweep {
        layout: base.name.clone(),
        params: grid.axes.iter().map(|a| a.path.clone()).collect(),
        policies: contenders.iter().map(|c| c.label.clone()).collect(),
        baseline: contenders[baseline].label.clone(),
        reference,
        reference_label: grid.label(&grid.point(reference)),
        seeds: seeds.to_vec(),
        points,
        skipped,
    })
}

/// Per contender, its throughput on each seed.
fn throughputs(eps: &[Vec<Outcome>]) -> Vec<Vec<f64>> {
    eps.iter()
        .map(|e| e.iter().map(|k| k.throughput as f64).collect())
        .collect()
}

/// The grid index others are compared with: the one asked for (which must
/// be a valid point), else the base layout's own point if valid, else the
/// first valid point.
fn reference_point(
    base: &Layout,
    grid: &Grid,
    ok: &[CompiledPoint],
    asked: Option<usize>,
) -> Result<usize, SweepError> {
    match asked {
        Some(r) if ok.iter().any(|p| p.index == r) => Ok(r),
        Some(r) => Err(SweepError::BadReference {
            text: grid.label(&grid.point(r.min(grid.len().saturating_sub(1)))),
            reason: "that grid point is an invalid layout".into(),
        }),
        None => Ok(grid
            .base_point(base)
            .filter(|b| ok.iter().any(|p| p.index == *b))
            .unwrap_or(ok[0].index)),
    }
}

/// Every checkpoint must fit every grid point it will run on (its layout
/// and sizes); heuristics fit any.
fn check_fits(
    grid: &Grid,
    ok: &[CompiledPoint],
    contenders: &[Contender],
) -> Result<(), SweepError> {
    for p in ok {
        for c in contenders {
            let fits = c
                .incoming
                .check_plant(&p.plant)
                .and_then(|_| c.junction.check_plant(&p.plant));
            if let Err(e) = fits {
                return Err(SweepError::PointPolicy {
                    point: grid.label(&p.values),
                    reason: Box::new(e),
                });
            }
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn values_round_trip() {
        assert_eq!(
            parse_values("0.8..1.2:0.1").unwrap(),
            vec![0.8, 0.9, 1.0, 1.1, 1.2]
        );
        assert_eq!(parse_values("4..6").unwrap(), vec![4.0, 5.0, 6.0]);
    }
}
