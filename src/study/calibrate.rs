//! Calibration: fit the uncertain numbers of a layout to what was observed
//! on the real plant (a digital twin's "calibration experiment").
//!
//! A [`Target`] (RON) lists, per policy, observed statistics of an hour's
//! throughput or other KPIs (min, Q1, median, Q3, max, mean) with weights,
//! the seeds to evaluate candidates on, and which heuristics are tuned inside
//! the fit (a plant's heuristics are tuned for that plant; comparing untuned
//! constants would fit the wrong thing). [`calibrate`] searches the free
//! parameters ([`Free`], parameter paths of [`crate::model::params`] with a
//! range) with the cross-entropy method ([`crate::learn::cem`]):
//!
//! - every candidate is run on the same seeds (common random numbers), so
//!   two candidates differ by their parameters, not by their luck;
//! - a candidate whose layout fails validation, or that gridlocks, is
//!   rejected with its reason counted, never a panic;
//! - the loss is the weighted sum of squared relative residuals, in %²;
//! - the search is deterministic for its seed, and each iteration is logged
//!   (JSON lines) so an interrupted fit resumes exactly where it stopped.

use super::eval::{run_matrix, Contender, Outcome};
use super::tune;
use crate::learn::cem::{Cem, CemConfig, CemState};
use crate::model::layout::{Layout, LayoutError};
use crate::model::params::{num, Param};
use crate::model::plant::Plant;
use crate::policy::{Heuristic, Tunable};
use crate::progress::Meter;
use crate::registry::{PolicySpec, RegistryError};
use crate::resume::Cells;
use crate::sim::episode::seeds;
use crate::stats::five_number;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::io::{BufRead, Write as _};
use std::path::Path;
use std::sync::Arc;

/// A statistic of one KPI over the evaluation seeds.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum Stat {
    /// Smallest value.
    Min,
    /// First quartile.
    Q1,
    /// Median.
    Median,
    /// Third quartile.
    Q3,
    /// Largest value.
    Max,
    /// Mean.
    Mean,
}

/// The per-episode KPIs a target may name.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
pub enum Kpi {
    /// Completions (put-aways + shipments), the paper's throughput.
    #[default]
    Throughput,
    /// Put-aways.
    Putaways,
    /// Shipments.
    Shipped,
    /// Loaded pallets that passed their destination and went round again.
    Recirculations,
    /// Junction decisions overridden because the chosen output was full.
    Overrides,
}

impl Kpi {
    fn of(self, k: &Outcome) -> f64 {
        (match self {
            Kpi::Throughput => k.throughput,
            Kpi::Putaways => k.putaways,
            Kpi::Shipped => k.shipped,
            Kpi::Recirculations => k.recirculations,
            Kpi::Overrides => k.overrides,
        }) as f64
    }
}

/// One observed statistic.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Observed {
    /// Which statistic.
    pub stat: Stat,
    /// Of which KPI (default throughput).
    #[serde(default)]
    pub kpi: Kpi,
    /// The observed value (per episode, i.e. per horizon).
    pub value: f64,
    /// Its weight in the loss (default 1).
    #[serde(default = "one")]
    pub weight: f64,
}

fn one() -> f64 {
    1.0
}

/// What was observed under one policy.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PolicyTarget {
    /// The incoming policy, as `--policy` takes it (`random`, `high`, ...).
    pub policy: String,
    /// The statistics observed under it.
    pub stats: Vec<Observed>,
}

/// Seeds `base .. base + count`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SeedRange {
    /// First seed.
    pub base: u64,
    /// How many.
    pub count: usize,
}

impl SeedRange {
    /// The seeds.
    pub fn seeds(&self) -> Vec<u64> {
        seeds(self.base, self.count)
    }
}

/// Which grid a heuristic is tuned on inside the fit.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
pub enum Grid {
    /// A small grid (36 High, 9 Medium points): cheap enough for every
    /// candidate.
    #[default]
    Coarse,
    /// `mhs-des tune`'s grid (280 High, 48 Medium points).
    Full,
}

/// How heuristics are tuned for each candidate.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Tuning {
    /// Heuristics to tune (`medium`, `high`).
    pub heuristics: Vec<String>,
    /// Seeds they are tuned on (keep them apart from `Target::seeds`).
    pub seeds: SeedRange,
    /// The grid.
    #[serde(default)]
    pub grid: Grid,
}

/// A calibration target: observations, and how to compare candidates.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Target {
    /// Seeds candidates are evaluated on.
    pub seeds: SeedRange,
    /// Episode length in hours (default: the layout's).
    #[serde(default)]
    pub hours: Option<f64>,
    /// The junction policy for every row (default `rule`).
    #[serde(default = "rule")]
    pub junction: String,
    /// Heuristics tuned inside the fit.
    #[serde(default)]
    pub tune: Option<Tuning>,
    /// The observations, one entry per policy.
    pub policies: Vec<PolicyTarget>,
}

fn rule() -> String {
    "rule".into()
}

/// Why a calibration could not be set up.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum CalibrateError {
    /// The target file could not be read or parsed.
    #[error(transparent)]
    File(#[from] crate::model::ronfile::RonFileError),
    /// The target parsed but makes no sense.
    #[error("{file}: {why}")]
    BadTarget {
        /// The file.
        file: String,
        /// What is wrong.
        why: String,
    },
    /// A `--free PATH=lo..hi` that does not parse or fit the layout.
    #[error("--free \"{spec}\": {why}")]
    BadFree {
        /// The option as given.
        spec: String,
        /// What is wrong.
        why: String,
    },
    /// The base layout itself is invalid.
    #[error(transparent)]
    Layout(#[from] LayoutError),
    /// A policy of the target could not be resolved.
    #[error(transparent)]
    Policy(#[from] RegistryError),
    /// The search log could not be written or read back.
    #[error("{path}: {why}")]
    Log {
        /// The log file.
        path: String,
        /// What went wrong.
        why: String,
    },
    /// Every candidate so far was rejected.
    #[error("no candidate could be evaluated: {0}")]
    NoValidCandidate(String),
}

impl Target {
    /// Reads and checks a target file.
    pub fn load(path: &Path) -> Result<Target, CalibrateError> {
        let text = crate::model::ronfile::read(path)?;
        let file = path.display().to_string();
        let t: Target = crate::model::ronfile::parse(&text, &file)?;
        t.check(&file)?;
        Ok(t)
    }

    /// Checks what serde cannot: non-empty, known policies, values and
    /// weights in range.
    pub fn check(&self, file: &str) -> Result<(), CalibrateError> {
        let bad = |why: String| CalibrateError::BadTarget {
            file: file.to_string(),
            why,
        };
        if self.policies.is_empty() {
            return Err(bad(
                "no policies: give at least one (policy: \"high\", stats: [...])".into(),
            ));
        }
        if self.seeds.count == 0 {
            return Err(bad("seeds.count must be at least 1".into()));
        }
        if let Some(h) = self.hours {
            if !(h.is_finite() && h > 0.0 && h <= 24.0 * 365.0) {
                return Err(bad(format!("hours must be in (0, 8760], got {h}")));
            }
        }
        let probe = Plant::tiny();
        for p in &self.policies {
            PolicySpec::parse(&p.policy, &probe)
                .map_err(|e| bad(format!("policy \"{}\": {e}", p.policy)))?;
            if p.stats.is_empty() {
                return Err(bad(format!("policy \"{}\" has no statistics", p.policy)));
            }
            for s in &p.stats {
                if !(s.value.is_finite() && s.value >= 0.0) {
                    return Err(bad(format!(
                        "policy \"{}\": {:?} value {} is out of range (a count per episode, >= 0)",
                        p.policy, s.stat, s.value
                    )));
                }
                if !(s.weight.is_finite() && s.weight >= 0.0) {
                    return Err(bad(format!(
                        "policy \"{}\": {:?} weight {} must be >= 0",
                        p.policy, s.stat, s.weight
                    )));
                }
            }
            let dup = self
                .policies
                .iter()
                .filter(|q| q.policy == p.policy)
                .count();
            if dup > 1 {
                return Err(bad(format!("policy \"{}\" appears {dup} times", p.policy)));
            }
        }
        if let Some(t) = &self.tune {
            for h in &t.heuristics {
                if Tunable::from_word(h).is_none() {
                    return Err(bad(format!(
                        "tune: \"{h}\" has no constants to tune (use medium or high)"
                    )));
                }
            }
            if t.seeds.count == 0 {
                return Err(bad("tune.seeds.count must be at least 1".into()));
            }
        }
        Ok(())
    }
}

/// One free parameter and its range.
#[derive(Debug, Clone, PartialEq)]
pub struct Free {
    /// The path as given.
    pub path: String,
    /// What it changes.
    pub param: Param,
    /// Lowest value.
    pub lo: f64,
    /// Highest value.
    pub hi: f64,
}

impl Free {
    /// Parses `PATH=lo..hi` against the base layout.
    pub fn parse(spec: &str, base: &Layout) -> Result<Free, CalibrateError> {
        let bad = |why: String| CalibrateError::BadFree {
            spec: spec.to_string(),
            why,
        };
        let (path, range) = spec
            .split_once('=')
            .ok_or_else(|| bad("expected PATH=lo..hi, e.g. conveyor.speed=1..2".into()))?;
        let param = Param::parse(path, base).map_err(|e| bad(e.to_string()))?;
        let (a, b) = range
            .split_once("..")
            .ok_or_else(|| bad(format!("\"{range}\" is not a range lo..hi")))?;
        let num_of = |s: &str| {
            s.trim()
                .parse::<f64>()
                .ok()
                .filter(|x| x.is_finite())
                .ok_or_else(|| bad(format!("\"{}\" is not a number", s.trim())))
        };
        let (lo, hi) = (num_of(a)?, num_of(b)?);
        if lo > hi {
            return Err(bad(format!(
                "the range goes downwards ({} > {})",
                num(lo, 9),
                num(hi, 9)
            )));
        }
        for v in [lo, hi] {
            param
                .check_value(v.round())
                .map_err(|w| bad(format!("{} {w}", path.trim())))?;
            if !param.integral() {
                param
                    .check_value(v)
                    .map_err(|w| bad(format!("{} {w}", path.trim())))?;
            }
        }
        if param.is_scale() {
            return Err(bad(
                "scales (demand_scale, arrival_scale) cannot be fitted; free orders.per_hour or incoming.arrivals_per_hour instead".into(),
            ));
        }
        Ok(Free {
            path: path.trim().to_string(),
            param,
            lo,
            hi,
        })
    }
}

/// Candidate `x` as it is applied: counts rounded to whole numbers.
pub(crate) fn as_applied(free: &[Free], x: &[f64]) -> Vec<f64> {
    x.iter()
        .zip(free)
        .map(|(&v, f)| if f.param.integral() { v.round() } else { v })
        .collect()
}

/// The base layout with candidate `x` applied (counts rounded).
pub fn layout_at(base: &Layout, free: &[Free], x: &[f64]) -> Layout {
    let mut l = base.clone();
    for (f, v) in free.iter().zip(as_applied(free, x)) {
        f.param.apply(&mut l, v);
    }
    l
}

/// Why a candidate was not scored.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub enum Reject {
    /// Its layout fails validation (the first problem).
    Invalid(String),
    /// Some episode gridlocked.
    Gridlock,
}

impl Reject {
    /// A short word for counts.
    pub fn word(&self) -> &'static str {
        match self {
            Reject::Invalid(_) => "invalid layout",
            Reject::Gridlock => "gridlock",
        }
    }
}

/// One statistic of a scored candidate.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Fitted {
    /// Policy.
    pub policy: String,
    /// Statistic.
    pub stat: Stat,
    /// KPI.
    pub kpi: Kpi,
    /// Observed.
    pub target: f64,
    /// Simulated.
    pub value: f64,
    /// `100 (value - target) / target`.
    pub residual_pct: f64,
    /// Weight.
    pub weight: f64,
}

/// A candidate's outcome.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Scored {
    /// Parameter values (as applied: counts rounded).
    pub x: Vec<f64>,
    /// Weighted sum of squared % residuals (infinite if rejected; `null` in
    /// the log, since JSON has no infinity).
    #[serde(with = "inf_as_null")]
    pub loss: f64,
    /// Why it was rejected, if it was.
    pub reject: Option<Reject>,
    /// Each statistic (empty if rejected).
    pub stats: Vec<Fitted>,
    /// The constants tuned for it.
    pub tuned: Vec<Heuristic>,
}

/// Statistic `s` of `xs`.
pub(crate) fn stat_of(xs: &[f64], s: Stat) -> f64 {
    let f = five_number(xs);
    match s {
        Stat::Min => f.min,
        Stat::Q1 => f.q1,
        Stat::Median => f.median,
        Stat::Q3 => f.q3,
        Stat::Max => f.max,
        Stat::Mean => xs.iter().sum::<f64>() / xs.len().max(1) as f64,
    }
}

/// The coarse grids tuned inside a fit.
fn grid_of(which: Tunable, g: Grid) -> Vec<Heuristic> {
    match (which, g) {
        (Tunable::High, Grid::Full) => tune::high_grid(),
        (Tunable::Medium, Grid::Full) => tune::medium_grid(),
        (Tunable::High, Grid::Coarse) => {
            let mut v = Vec::new();
            for c1 in [20.0, 40.0, 60.0, 100.0] {
                for c2 in [10.0, 30.0, 60.0] {
                    for c3 in [2.0, 3.0, 5.0] {
                        v.push(Heuristic::High { c1, c2, c3 });
                    }
                }
            }
            v
        }
        (Tunable::Medium, Grid::Coarse) => {
            let mut v = Vec::new();
            for c1 in [2.0, 4.0, 8.0] {
                for c_l in [0.0, 0.5, 2.0] {
                    v.push(Heuristic::Medium { c1, c_l });
                }
            }
            v
        }
    }
}

/// Tunes `which` on `plant` over `tuning` and returns the best constants.
pub(crate) fn tune_for(
    plant: &Arc<Plant>,
    which: Tunable,
    seeds: &[u64],
    grid: Grid,
) -> Result<Heuristic, RegistryError> {
    let g = grid_of(which, grid);
    let scored = tune::grid_search(
        plant,
        &g,
        &PolicySpec::junction_rule(),
        seeds,
        &crate::progress::Silent,
        (&Cells::none(), ""),
    )?;
    Ok(scored.first().map(|s| s.heuristic).unwrap_or(g[0]))
}

/// Scores one layout against the target: tunes the listed heuristics on it,
/// runs every target policy on the target's seeds and compares.
pub fn score_layout(
    layout: Layout,
    target: &Target,
) -> Result<(f64, Vec<Fitted>, Vec<Heuristic>), Reject> {
    let mut layout = layout;
    if let Some(h) = target.hours {
        layout.horizon_s = h * 3600.0;
    }
    let name = layout.name.clone();
    let plant =
        Arc::new(Plant::compile(layout, &name).map_err(|e| Reject::Invalid(first_problem(&e)))?);
    let mut tuned: Vec<(Tunable, Heuristic)> = Vec::new();
    if let Some(t) = &target.tune {
        let ts = t.seeds.seeds();
        for w in &t.heuristics {
            if let Some(which) = Tunable::from_word(w) {
                let h = tune_for(&plant, which, &ts, t.grid)
                    .map_err(|e| Reject::Invalid(e.to_string()))?;
                tuned.push((which, h));
            }
        }
    }
    let contenders =
        contenders_for(target, &plant, &tuned).map_err(|e| Reject::Invalid(e.to_string()))?;
    let eps = run_matrix(
        &plant,
        &contenders,
        &target.seeds.seeds(),
        &crate::progress::Silent,
        (&Cells::none(), ""),
    )
    .map_err(|e| Reject::Invalid(e.to_string()))?;
    if eps.iter().flatten().any(|k| k.gridlock.is_some()) {
        return Err(Reject::Gridlock);
    }
    let mut stats = Vec::new();
    let mut loss = 0.0;
    for (p, ks) in target.policies.iter().zip(&eps) {
        for o in &p.stats {
            let xs: Vec<f64> = ks.iter().map(|k| o.kpi.of(k)).collect();
            let value = stat_of(&xs, o.stat);
            let residual_pct = if o.target_nonzero() {
                100.0 * (value - o.value) / o.value
            } else {
                value
            };
            loss += o.weight * residual_pct * residual_pct;
            stats.push(Fitted {
                policy: p.policy.clone(),
                stat: o.stat,
                kpi: o.kpi,
                target: o.value,
                value,
                residual_pct,
                weight: o.weight,
            });
        }
    }
    Ok((loss, stats, tuned.into_iter().map(|t| t.1).collect()))
}

impl Observed {
    fn target_nonzero(&self) -> bool {
        self.value != 0.0
    }
}

fn first_problem(e: &LayoutError) -> String {
    match e {
        LayoutError::Invalid { problems, .. } => problems
            .first()
            .map(|p| format!("{}: {}", p.path, p.message))
            .unwrap_or_else(|| e.to_string()),
        e => e.to_string(),
    }
}

/// How to search.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SearchConfig {
    /// CEM iterations.
    pub iterations: usize,
    /// CEM settings.
    pub cem: CemConfig,
}

/// The log's first line: what the search is, so a resume can check it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
struct Header {
    free: Vec<(String, f64, f64)>,
    population: usize,
    elite: usize,
    seed: u64,
    target: Target,
}

/// One logged iteration.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Iteration {
    /// The distribution after it.
    pub state: CemState,
    /// Its candidates, in draw order.
    pub candidates: Vec<Scored>,
}

/// The result of a search.
#[derive(Debug, Clone, PartialEq)]
pub struct Fit {
    /// Every iteration, in order.
    pub iterations: Vec<Iteration>,
    /// The best candidate of all.
    pub best: Scored,
    /// Rejected candidates by reason.
    pub rejected: Vec<(String, usize)>,
}

/// Runs (or resumes, if `log` holds iterations of the same search) the
/// search. Every finished iteration is appended to `log` before the next
/// starts.
pub fn calibrate(
    base: &Layout,
    free: &[Free],
    target: &Target,
    cfg: SearchConfig,
    log: Option<&Path>,
    pb: &dyn Meter,
) -> Result<Fit, CalibrateError> {
    let lo: Vec<f64> = free.iter().map(|f| f.lo).collect();
    let hi: Vec<f64> = free.iter().map(|f| f.hi).collect();
    let start: Vec<f64> = free
        .iter()
        .map(|f| f.param.get(base).unwrap_or((f.lo + f.hi) / 2.0))
        .collect();
    let header = Header {
        free: free.iter().map(|f| (f.path.clone(), f.lo, f.hi)).collect(),
        population: cfg.cem.population,
        elite: cfg.cem.elite,
        seed: cfg.cem.seed,
        target: target.clone(),
    };
    let mut done = open_log(log, &header)?;
    let mut cem = match done.last() {
        Some(it) => Cem::resume(lo.clone(), hi.clone(), it.state.clone(), cfg.cem),
        None => Cem::new(lo.clone(), hi.clone(), start, cfg.cem),
    };
    pb.set_length((cfg.iterations * cfg.cem.population) as u64);
    pb.set_position((done.len().min(cfg.iterations) * cfg.cem.population) as u64);
    while done.len() < cfg.iterations {
        let xs = cem.ask();
        let candidates: Vec<Scored> = xs
            .par_iter()
            .map(|x| {
                let s = score_candidate(base, free, target, x);
                pb.inc(1);
                s
            })
            .collect();
        let loss: Vec<f64> = candidates.iter().map(|c| c.loss).collect();
        cem.tell(&xs, &loss);
        let it = Iteration {
            state: cem.state().clone(),
            candidates,
        };
        if let Some(p) = log {
            write_line(p, &it, true)?;
        }
        done.push(it);
    }
    let rejected = rejected_counts(&done);
    let best = best_of(&done, &rejected)?;
    Ok(Fit {
        iterations: done,
        best,
        rejected,
    })
}

/// The iterations `log` already holds of this search (none without a log),
/// the log rewritten with them.
fn open_log(log: Option<&Path>, header: &Header) -> Result<Vec<Iteration>, CalibrateError> {
    let done = match log {
        Some(p) if p.exists() => read_log(p, header)?,
        _ => Vec::new(),
    };
    if let Some(p) = log {
        // Rewritten whole, so a line cut by an interruption is dropped.
        write_line(p, header, false)?;
        for it in &done {
            write_line(p, it, true)?;
        }
    }
    Ok(done)
}

/// Candidate `x` scored, or rejected with its reason.
fn score_candidate(base: &Layout, free: &[Free], target: &Target, x: &[f64]) -> Scored {
    let x = as_applied(free, x);
    match score_layout(layout_at(base, free, &x), target) {
        Ok((loss, stats, tuned)) => Scored {
            x,
            loss,
            reject: None,
            stats,
            tuned,
        },
        Err(r) => Scored {
            x,
            loss: f64::INFINITY,
            reject: Some(r),
            stats: Vec::new(),
            tuned: Vec::new(),
        },
    }
}

/// Rejected candidates counted by reason, in the order reasons first occur.
fn rejected_counts(done: &[Iteration]) -> Vec<(String, usize)> {
    let mut rejected: Vec<(String, usize)> = Vec::new();
    for c in done.iter().flat_map(|i| &i.candidates) {
        if let Some(r) = &c.reject {
            match rejected.iter_mut().find(|(w, _)| w == r.word()) {
                Some(e) => e.1 += 1,
                None => rejected.push((r.word().to_string(), 1)),
            }
        }
    }
    rejected
}

/// The best scored candidate of all iterations.
fn best_of(done: &[Iteration], rejected: &[(String, usize)]) -> Result<Scored, CalibrateError> {
    done.iter()
        .flat_map(|i| &i.candidates)
        .filter(|c| c.loss.is_finite())
        .min_by(|a, b| a.loss.total_cmp(&b.loss))
        .cloned()
        .ok_or_else(|| {
            CalibrateError::NoValidCandidate(
                rejected
                    .iter()
                    .map(|(w, n)| format!("{n} x {w}"))
                    .collect::<Vec<_>>()
                    .join(", "),
            )
        })
}

/// `f64` with infinity written as `null` (JSON has no infinity).
mod inf_as_null {
    use serde::{Deserialize, Deserializer, Serializer};

    pub(crate) fn serialize<S: Serializer>(x: &f64, s: S) -> Result<S::Ok, S::Error> {
        if x.is_finite() {
            s.serialize_f64(*x)
        } else {
            s.serialize_none()
        }
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
        Ok(Option::<f64>::deserialize(d)?.unwrap_or(f64::INFINITY))
    }
}

fn log_err(p: &Path, why: impl std::fmt::Display) -> CalibrateError {
    CalibrateError::Log {
        path: p.display().to_string(),
        why: why.to_string(),
    }
}

fn write_line<T: Serialize>(p: &Path, v: &T, append: bool) -> Result<(), CalibrateError> {
    let line = serde_json::to_string(v).map_err(|e| log_err(p, e))?;
    let mut f = std::fs::OpenOptions::new()
        .create(true)
        .append(append)
        .write(true)
        .truncate(!append)
        .open(p)
        .map_err(|e| log_err(p, e))?;
    writeln!(f, "{line}").map_err(|e| log_err(p, e))
}

/// Reads a log back; its header must describe the same search.
fn read_log(p: &Path, header: &Header) -> Result<Vec<Iteration>, CalibrateError> {
    let f = std::fs::File::open(p).map_err(|e| log_err(p, e))?;
    let mut lines = std::io::BufReader::new(f).lines();
    let first = match lines.next() {
        Some(l) => l.map_err(|e| log_err(p, e))?,
        None => return Ok(Vec::new()),
    };
    let h: Header = serde_json::from_str(&first)
        .map_err(|e| log_err(p, format!("not a calibration log: {e}")))?;
    if &h != header {
        return Err(log_err(
            p,
            "it logs another search (free parameters, CEM settings or target differ); remove it or give another --log",
        ));
    }
    let rest: Vec<String> = lines.collect::<Result<_, _>>().map_err(|e| log_err(p, e))?;
    let rest: Vec<&String> = rest.iter().filter(|l| !l.trim().is_empty()).collect();
    let mut out = Vec::new();
    for (i, l) in rest.iter().enumerate() {
        match serde_json::from_str::<Iteration>(l) {
            Ok(it) => out.push(it),
            // The last line cut by an interruption is the iteration to redo.
            Err(_) if i + 1 == rest.len() => break,
            Err(e) => return Err(log_err(p, format!("line {}: {e}", i + 2))),
        }
    }
    Ok(out)
}

/// Every target policy as a contender on `plant`: the tuned constants where
/// the policy is a tuned heuristic, the word itself otherwise.
fn contenders_for(
    target: &Target,
    plant: &Plant,
    tuned: &[(Tunable, Heuristic)],
) -> Result<Vec<Contender>, RegistryError> {
    let junction = PolicySpec::parse(&target.junction, plant)?;
    target
        .policies
        .iter()
        .map(|p| {
            let incoming = match tuned
                .iter()
                .find(|(w, _)| Some(*w) == Tunable::from_word(&p.policy))
            {
                Some((_, h)) => PolicySpec::Heuristic(*h),
                None => PolicySpec::parse(&p.policy, plant)?,
            };
            Ok(Contender {
                label: p.policy.clone(),
                incoming,
                junction: junction.clone(),
            })
        })
        .collect()
}

/// Constants tuned for the fitted plant after the search.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FinalTuned {
    /// Which heuristic.
    pub which: Tunable,
    /// Its best constants.
    pub heuristic: Heuristic,
    /// Grid points searched.
    pub grid_points: usize,
    /// The best point's median throughput on the training seeds.
    pub median: f64,
}

/// Tunes the target's heuristics for the fitted `plant` on `mhs-des tune`'s
/// full grids over the training seeds `train`, as `tune` does (the coarse
/// grids inside the search only rank candidates). `progress(length, label)`
/// makes each grid's bar.
pub fn tune_final(
    plant: &Arc<Plant>,
    target: &Target,
    train: &[u64],
    progress: &(dyn Fn(u64, &str) -> Box<dyn Meter> + Sync),
) -> Result<Vec<FinalTuned>, CalibrateError> {
    let mut finals = Vec::new();
    let Some(t) = &target.tune else {
        return Ok(finals);
    };
    for w in &t.heuristics {
        let Some(which) = Tunable::from_word(w) else {
            continue;
        };
        let grid = grid_of(which, Grid::Full);
        let pb = progress((grid.len() * train.len()) as u64, which.word());
        let scored = tune::grid_search(
            plant,
            &grid,
            &PolicySpec::junction_rule(),
            train,
            &pb,
            (&Cells::none(), ""),
        )?;
        pb.finish_and_clear();
        // The full grids are never empty; a word for the impossible case.
        let best = scored
            .first()
            .ok_or_else(|| CalibrateError::NoValidCandidate("empty tuning grid".into()))?;
        finals.push(FinalTuned {
            which,
            heuristic: best.heuristic,
            grid_points: grid.len(),
            median: best.median,
        });
    }
    Ok(finals)
}

/// Every target policy's throughput on the held-out `seeds` with the final
/// constants: a row per policy (in the target's order), a value per seed.
pub fn holdout_throughputs(
    plant: &Arc<Plant>,
    target: &Target,
    finals: &[FinalTuned],
    seeds: &[u64],
    pb: &dyn Meter,
) -> Result<Vec<Vec<f64>>, CalibrateError> {
    let tuned: Vec<(Tunable, Heuristic)> = finals.iter().map(|f| (f.which, f.heuristic)).collect();
    let contenders = contenders_for(target, plant, &tuned)?;
    let eps = run_matrix(plant, &contenders, seeds, pb, (&Cells::none(), ""))?;
    Ok(eps
        .iter()
        .map(|ks| ks.iter().map(|k| k.throughput as f64).collect())
        .collect())
}
