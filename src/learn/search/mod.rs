//! The default recipe of `mhs-des train` (`--recipe search`): rule-shaped
//! actors ([`crate::policy::scorer`]) learned by a cross-entropy search over
//! their weights with common random numbers, selected by paired evaluation
//! against the plant's tuned heuristics, and reported on held-out seeds.
//!
//! Why a search and not PPO: on plants with room the paper's PPO recipes
//! end at or below tuned High while a 20 x 32 search over a linear rule
//! beats it (`docs/results.md` says why, measured). The recipe keeps what
//! worked and makes it the learner:
//!
//! 1. **warm**: the linear part only (the residual pinned at zero), from
//!    High's spirit: the searched-rule warm start, the paper's idea that
//!    heuristics guide exploration;
//! 2. **fine**: the linear part in a box a quarter as wide around the warm
//!    result, and the residual networks from zero;
//! 3. **select**: the start, the warm and the fine best are compared on
//!    selection seeds (never seen by the search); the best mean is kept, so
//!    the recipe never ends below where it started on those seeds;
//! 4. **report**: the kept actors against tuned High and tuned Medium on
//!    held-out seeds, paired (what `train` prints and the checkpoint keeps).
//!
//! Every candidate of an iteration is scored on the same training seeds
//! (the variance between candidates is then the policies', not the
//! futures'). Results are the same bits for any thread count.

pub mod config;
pub mod family;
pub mod model;

use crate::learn::cem::{Cem, CemConfig, CemState};
use crate::learn::episodes::{Dispatcher, Episodes, Grid, RunnerError};
use crate::model::plant::Plant;
use crate::policy::scorer::{ScorerShape, ScorerWeights, ShapeError};
use crate::policy::{Heuristic, PolicyError};
use crate::sim::episode::seeds;
use crate::stats::{paired, quantile};
use config::SearchRecipe;
use model::{Comparison, ScorerModel, ScorerRecord};
use serde::{Deserialize, Serialize};
use std::collections::VecDeque;
use std::sync::Arc;

/// Why the recipe could not run.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum SearchError {
    /// A setting out of range.
    #[error("invalid recipe setting: {0}")]
    Config(String),
    /// A tuned heuristic could not be resolved.
    #[error(transparent)]
    Policy(#[from] PolicyError),
    /// Weights that do not fit the plant (a bug: the recipe makes them).
    #[error(transparent)]
    Shape(#[from] ShapeError),
    /// The progress log could not be written, or does not fit this run.
    #[error("progress log: {0}")]
    Log(String),
    /// The episodes could not be run (a remote runner's workers stopped).
    #[error(transparent)]
    Runner(#[from] RunnerError),
    /// The `--init` checkpoint could not be read or does not fit.
    #[error("--init {0}")]
    Init(String),
    /// A stop was requested ([`crate::resume::request_stop`], Ctrl-C)
    /// after this many iterations were logged.
    #[error("interrupted after {0} iterations")]
    Stopped(usize),
}

/// One iteration of a stage, in mean throughput on the training seeds.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Step {
    /// `warm` or `fine`.
    pub stage: String,
    /// Iteration within the stage (0-based).
    pub iteration: usize,
    /// Iterations of the stage.
    pub iters: usize,
    /// The search distribution's mean (candidate 0).
    pub mean_candidate: f64,
    /// Best candidate of the iteration.
    pub best: f64,
    /// Mean over the elite.
    pub elite_mean: f64,
    /// Best candidate so far (all stages).
    pub best_so_far: f64,
    /// Tuned High on the same seeds.
    pub high: f64,
    /// Mean standard deviation of the search distribution after the refit.
    pub mean_sd: f64,
}

/// One finished iteration as a progress log keeps it: enough to continue the
/// search exactly where it stopped (the search distribution after the
/// refit, the best candidates so far and the iteration's row).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct IterRecord {
    /// The iteration's row of the learning curve.
    pub step: Step,
    /// The search distribution after this iteration's refit.
    pub cem: CemState,
    /// Best candidate of all stages so far: mean training throughput, weights.
    pub best: (f64, Vec<f64>),
    /// Best candidate of this stage so far.
    pub stage_best: (f64, Vec<f64>),
}

/// Resuming and recording: iterations already done (replayed, not run) and
/// a sink for every iteration that is run. The default journal starts from
/// the first iteration and keeps nothing (a run without a progress log).
#[derive(Default)]
pub struct Journal<'a> {
    done: VecDeque<IterRecord>,
    record: Option<&'a mut Sink<'a>>,
}

/// Where a [`Journal`] hands every iteration that is run.
type Sink<'a> = dyn FnMut(&IterRecord) -> Result<(), SearchError> + 'a;

impl<'a> Journal<'a> {
    /// A journal that continues after `done` (in order, from a log of the
    /// same recipe) and hands every new iteration to `record`.
    pub fn new(done: Vec<IterRecord>, record: &'a mut Sink<'a>) -> Journal<'a> {
        Journal {
            done: done.into(),
            record: Some(record),
        }
    }
}

/// What the recipe made.
#[derive(Debug, Clone)]
pub struct Learned {
    /// The kept actors and their record (no origin yet: not saved).
    pub model: ScorerModel,
    /// One row per iteration of both stages.
    pub history: Vec<Step>,
    /// Episodes simulated.
    pub episodes: u64,
}

/// The tuned heuristics the recipe is measured against.
#[derive(Debug, Clone, Copy)]
pub struct Baselines {
    /// Tuned High.
    pub high: Heuristic,
    /// Tuned Medium.
    pub medium: Heuristic,
}

impl Baselines {
    /// The plant's tuned High and Medium (as `--policy high` finds them).
    pub fn for_plant(plant: &Plant) -> Result<Baselines, SearchError> {
        Ok(Baselines {
            high: Heuristic::parse("high", plant)?,
            medium: Heuristic::parse("medium", plant)?,
        })
    }
}

/// Episodes [`learn_with`] simulates with `cfg` (for a progress bar).
pub fn total_episodes(cfg: &SearchRecipe) -> u64 {
    let search = (cfg.warm_iters + cfg.fine_iters) * cfg.population * cfg.train_seeds;
    (search + cfg.train_seeds + 5 * cfg.select_seeds + 3 * cfg.test_seeds) as u64
}

pub(crate) fn check(cfg: &SearchRecipe) -> Result<(), SearchError> {
    let bad = |s: String| Err(SearchError::Config(s));
    if cfg.population < 2 {
        return bad(format!(
            "--population must be at least 2, not {}",
            cfg.population
        ));
    }
    if cfg.elite == 0 || cfg.elite >= cfg.population {
        return bad(format!(
            "--elite must be 1..{} (below --population), not {}",
            cfg.population - 1,
            cfg.elite
        ));
    }
    if !(cfg.fine_width > 0.0 && cfg.fine_width <= 0.5) {
        return bad(format!(
            "--fine-width must be in (0, 0.5], not {}",
            cfg.fine_width
        ));
    }
    if !(0.0..=10.0).contains(&cfg.residual_width) {
        return bad(format!(
            "--residual-width must be in [0, 10], not {}",
            cfg.residual_width
        ));
    }
    if cfg.warm_iters + cfg.fine_iters == 0 {
        return bad("--warm-iters and --fine-iters are both 0: nothing to learn".into());
    }
    for (what, n) in [
        ("--train-seeds", cfg.train_seeds),
        ("--eval-seeds", cfg.select_seeds),
        ("--test-seeds", cfg.test_seeds),
    ] {
        if n == 0 {
            return bad(format!("{what} must be at least 1"));
        }
    }
    Ok(())
}

pub(crate) fn mean(xs: &[u64]) -> f64 {
    xs.iter().sum::<u64>() as f64 / xs.len().max(1) as f64
}

/// The warm stage's box (flat order): the linear part as `headroom`'s
/// search box (shared incoming weights in [-3, 3], per-storage biases in
/// [-1, 1], thresholds in [-20, 20] pallets, junction weights in [-2, 2]);
/// a generalist's facts weights in [-2, 2] (storages: a bias of up to
/// about one pallet of In per half of the mean) and [-20, 20] (junctions:
/// pallets per ten of the facts); the residual pinned at zero.
pub(crate) fn warm_box(shape: ScorerShape) -> (Vec<f64>, Vec<f64>) {
    let mut half = Vec::new();
    for (name, s) in shape.tensors() {
        let h = match name {
            "incoming.linear" => 3.0,
            "incoming.bias" => 1.0,
            "junction.linear" => 2.0,
            "junction.theta" => 20.0,
            "incoming.facts" => 2.0,
            "junction.facts" => 20.0,
            _ => 0.0,
        };
        half.extend(std::iter::repeat_n(h, s.iter().product()));
    }
    (half.iter().map(|h| -h).collect(), half)
}

/// The fine stage's box around `warm`: the linear part `fine_width` of the
/// warm box's width on either side (inside the warm box, or the warm box
/// widened to `warm` where it lies outside), the residual's
/// output weights in `[-residual_width, residual_width]` and its first layer
/// twice as wide.
pub(crate) fn fine_box(
    shape: ScorerShape,
    warm: &[f64],
    fine_width: f64,
    residual_width: f64,
) -> (Vec<f64>, Vec<f64>) {
    let (wlo, whi) = warm_box(shape);
    let mut lo = Vec::with_capacity(warm.len());
    let mut hi = Vec::with_capacity(warm.len());
    let mut d = 0;
    for (name, s) in shape.tensors() {
        for _ in 0..s.iter().product::<usize>() {
            let (l, h) = if ScorerShape::is_residual(name) {
                let r = if name.ends_with("l1.weight") {
                    residual_width
                } else {
                    2.0 * residual_width
                };
                (-r, r)
            } else {
                // Inside the warm box, widened to hold the start: a
                // checkpoint (a generalist's threshold moved by its facts)
                // may start outside it.
                let q = (whi[d] - wlo[d]) * fine_width;
                let (l, h) = (wlo[d].min(warm[d]), whi[d].max(warm[d]));
                ((warm[d] - q).max(l), (warm[d] + q).min(h))
            };
            lo.push(l);
            hi.push(h);
            d += 1;
        }
    }
    (lo, hi)
}

/// The search's state across stages, and where it reports.
struct Run<'a, 'j> {
    best: (f64, Vec<f64>),
    history: Vec<Step>,
    on_step: &'a mut dyn FnMut(&Step),
    journal: Journal<'j>,
}

/// Scores one iteration's candidates (flat vectors), higher is better:
/// `(candidates, stage number (0 warm, 1 fine), iteration)`. Every
/// candidate of an iteration is scored on the same seeds.
pub(crate) type Evaluate<'e> =
    dyn Fn(&[Vec<f64>], u64, usize) -> Result<Vec<f64>, SearchError> + 'e;

/// Runs one stage of the search and returns its best candidate and score.
/// `evaluate` scores each iteration's candidates; `high` is tuned High's
/// score in the same units (the learning curve's reference line).
fn stage(
    cem: &mut Cem,
    (name, stage_no): (&'static str, u64),
    iters: usize,
    evaluate: &Evaluate<'_>,
    high: f64,
    run: &mut Run<'_, '_>,
) -> Result<(f64, Vec<f64>), SearchError> {
    let mut stage_best: Option<(f64, Vec<f64>)> = None;
    for it in 0..iters {
        if let Some(r) = run.journal.done.pop_front() {
            if r.step.stage != name || r.step.iteration != it {
                return Err(SearchError::Log(format!(
                    "it holds {} iteration {} where this run is at {name} iteration {it}",
                    r.step.stage, r.step.iteration
                )));
            }
            cem.restore(r.cem);
            run.best = r.best;
            stage_best = Some(r.stage_best);
            (run.on_step)(&r.step);
            run.history.push(r.step);
            continue;
        }
        if crate::resume::stop_requested() {
            return Err(SearchError::Stopped(run.history.len()));
        }
        let cands = cem.ask();
        let score = evaluate(&cands, stage_no, it)?;
        let best = &mut run.best;
        let mut ranked: Vec<usize> = (0..score.len()).collect();
        ranked.sort_by(|&a, &b| score[b].total_cmp(&score[a]).then(a.cmp(&b)));
        let top = ranked[0];
        if stage_best.as_ref().is_none_or(|(b, _)| score[top] > *b) {
            stage_best = Some((score[top], cands[top].clone()));
        }
        if score[top] > best.0 {
            *best = (score[top], cands[top].clone());
        }
        let loss: Vec<f64> = score.iter().map(|s| -s).collect();
        cem.tell(&cands, &loss);
        let sd = &cem.state().sd;
        let elite = cem.config().elite.min(ranked.len());
        let step = Step {
            stage: name.to_string(),
            iteration: it,
            iters,
            mean_candidate: score[0],
            best: score[top],
            elite_mean: ranked[..elite].iter().map(|&i| score[i]).sum::<f64>() / elite as f64,
            best_so_far: best.0,
            high,
            mean_sd: sd.iter().sum::<f64>() / sd.len().max(1) as f64,
        };
        (run.on_step)(&step);
        let rec = IterRecord {
            step,
            cem: cem.state().clone(),
            best: run.best.clone(),
            stage_best: stage_best.clone().unwrap_or_else(|| run.best.clone()),
        };
        if let Some(record) = run.journal.record.as_mut() {
            record(&rec)?;
        }
        run.history.push(rec.step);
    }
    Ok(stage_best.unwrap_or_else(|| (f64::NAN, cem.state().mean.clone())))
}

/// What the two stages found: the start, the warm and the fine result (the
/// selection's candidates) and one row per iteration.
pub(crate) struct Searched {
    pub(crate) results: [Vec<f64>; 3],
    pub(crate) history: Vec<Step>,
}

impl Searched {
    /// Both stages from `start`: warm in `warm_box`, then fine in the fine
    /// box around the warm result, each a cross-entropy search scored by
    /// `evaluate`; the journal replays and records the iterations. A stage
    /// of no iterations keeps where it started.
    pub(crate) fn run(
        cfg: &SearchRecipe,
        shape: ScorerShape,
        (start, warm_box): (Vec<f64>, (Vec<f64>, Vec<f64>)),
        evaluate: &Evaluate<'_>,
        high: f64,
        on_step: &mut dyn FnMut(&Step),
        journal: Journal<'_>,
    ) -> Result<Searched, SearchError> {
        let mut run = Run {
            best: (f64::NEG_INFINITY, start.clone()),
            history: Vec::new(),
            on_step,
            journal,
        };
        let mut staged = |name, (lo, hi), from: &Vec<f64>, seed, iters| {
            let cem_cfg = CemConfig {
                population: cfg.population,
                elite: cfg.elite,
                seed,
                ..CemConfig::default()
            };
            let mut cem = Cem::new(lo, hi, from.clone(), cem_cfg);
            let (_, best) = stage(&mut cem, name, iters, evaluate, high, &mut run)?;
            Ok::<_, SearchError>(if iters == 0 { from.clone() } else { best })
        };
        let warm = staged(("warm", 0), warm_box, &start, cfg.seed, cfg.warm_iters)?;
        let fine_box = fine_box(shape, &warm, cfg.fine_width, cfg.residual_width);
        let fine_seed = cfg.seed ^ 0x5eed_f1ae;
        let fine = staged(("fine", 1), fine_box, &warm, fine_seed, cfg.fine_iters)?;
        Ok(Searched {
            results: [start, warm, fine],
            history: run.history,
        })
    }
}

/// The per-plant evaluator: each candidate's mean throughput on the
/// training seeds of `plant`. `unpaired` (the ablation) gives each stage
/// seeds of its own.
fn plant_evaluator<'e>(
    plant: &'e Arc<Plant>,
    shape: ScorerShape,
    train: &'e [u64],
    unpaired: bool,
    ep: Episodes<'e>,
) -> impl Fn(&[Vec<f64>], u64, usize) -> Result<Vec<f64>, SearchError> + 'e {
    move |cands, stage_no, it| {
        let rows = cands
            .iter()
            .map(|c| ScorerWeights::from_flat(shape, c).map(Dispatcher::Scorer))
            .collect::<Result<Vec<_>, _>>()?;
        let tp = if unpaired {
            // The ablation: fresh seeds past the common ones for every
            // candidate of every iteration of both stages.
            let pop = rows.len() as u64;
            let n = train.len() as u64;
            let grids: Vec<Grid<'_>> = rows
                .into_iter()
                .enumerate()
                .map(|(c, row)| {
                    let slot = (stage_no * 1_000_000 + it as u64 * pop + c as u64 + 1) * n;
                    Grid {
                        plant,
                        rows: vec![row],
                        seeds: (0..n).map(|k| train[0] + slot + k).collect(),
                    }
                })
                .collect();
            ep.grids(&grids)?.into_iter().flatten().collect()
        } else {
            ep.grid(plant, rows, train)?
        };
        Ok(tp.iter().map(|t| mean(t)).collect())
    }
}

/// The actors' throughput `xs` against a heuristic's `base` on `seeds`.
pub(crate) fn compare(against: &str, seeds: &[u64], xs: &[u64], base: &[u64]) -> Comparison {
    let x: Vec<f64> = xs.iter().map(|&v| v as f64).collect();
    let b: Vec<f64> = base.iter().map(|&v| v as f64).collect();
    let p = paired(&x, &b);
    let mb = quantile(&b, 0.5);
    Comparison {
        against: against.to_string(),
        seeds: seeds.len(),
        seed_base: seeds.first().copied().unwrap_or(0),
        mean: mean(xs),
        base_mean: mean(base),
        median_ratio: if mb > 0.0 {
            quantile(&x, 0.5) / mb
        } else {
            f64::NAN
        },
        paired_pct: p.pct.mean,
        ci: [p.pct.lo, p.pct.hi],
        wins: p.wins,
        losses: p.losses,
    }
}

/// Throughput of each of `ws` on every seed.
fn scorer_rows(
    plant: &Arc<Plant>,
    ws: &[ScorerWeights],
    s: &[u64],
    ep: Episodes<'_>,
) -> Result<Vec<Vec<u64>>, SearchError> {
    let rows = ws.iter().cloned().map(Dispatcher::Scorer).collect();
    Ok(ep.grid(plant, rows, s)?)
}

/// Runs the recipe on `plant` against `base` (normally
/// [`Baselines::for_plant`]), its episodes on `ep` (this machine's threads,
/// or a remote runner's workers: the same bits), `on_step` called after
/// every iteration. The run
/// continues after the iterations `journal` holds (read back from a progress
/// log of the same recipe and plant; [`Journal::default`]: from the start)
/// and hands it every iteration it runs: the result is the same bits as an
/// uninterrupted run.
pub fn learn_with(
    plant: &Arc<Plant>,
    cfg: &SearchRecipe,
    base: Baselines,
    ep: Episodes<'_>,
    on_step: &mut dyn FnMut(&Step),
    journal: Journal<'_>,
) -> Result<Learned, SearchError> {
    check(cfg)?;
    let shape = ScorerShape::for_plant(plant, cfg.hidden);
    let train = seeds(cfg.train_seed_base, cfg.train_seeds);
    let high_train = mean(&ep.heuristic(plant, base.high, &train)?);
    let init = init_weights(cfg, plant)?;
    let start = init
        .as_ref()
        .map_or_else(|| ScorerWeights::high_spirit(shape), Clone::clone)
        .to_flat();
    // From a checkpoint, the warm stage searches the fine box around it
    // (its residual kept and searched): it starts where the checkpoint is.
    let warm_box = match init {
        Some(_) => fine_box(shape, &start, cfg.fine_width, cfg.residual_width),
        None => warm_box(shape),
    };
    let evaluate = plant_evaluator(plant, shape, &train, cfg.unpaired, ep);
    let searched = Searched::run(
        cfg,
        shape,
        (start, warm_box),
        &evaluate,
        high_train,
        on_step,
        journal,
    )?;
    let (kept_w, record) = select_and_report(plant, cfg, base, searched.results, ep)?;
    Ok(Learned {
        model: ScorerModel::new(plant, kept_w, cfg.clone(), record),
        history: searched.history,
        episodes: total_episodes(cfg),
    })
}

/// The weights `cfg.init` names for `plant`: the shipped generalist
/// (`general`) or a scorer checkpoint's file, generalists broadcast to the
/// plant; `None` without `--init`.
fn init_weights(cfg: &SearchRecipe, plant: &Plant) -> Result<Option<ScorerWeights>, SearchError> {
    let Some(word) = &cfg.init else {
        return Ok(None);
    };
    let bad = |e: String| SearchError::Init(format!("{word}: {e}"));
    let m = if word.eq_ignore_ascii_case("general") {
        model::shipped_general()
    } else {
        ScorerModel::load(std::path::Path::new(word))
    }
    .map_err(|e| bad(e.to_string()))?;
    if m.meta.shape.hidden != cfg.hidden {
        return Err(bad(format!(
            "its residual networks are {} wide, this run's {} (--scorer-hidden {})",
            m.meta.shape.hidden, cfg.hidden, m.meta.shape.hidden
        )));
    }
    m.check_plant(plant).map_err(|e| bad(e.to_string()))?;
    let w = if m.is_general() {
        m.weights.broadcast(plant)?
    } else {
        m.weights
    };
    Ok(Some(w))
}

/// Steps 3 and 4: keeps the best of the start, the warm and the fine result
/// on the selection seeds, and compares it with tuned High and Medium there
/// and on the held-out seeds.
fn select_and_report(
    plant: &Arc<Plant>,
    cfg: &SearchRecipe,
    base: Baselines,
    results: [Vec<f64>; 3],
    ep: Episodes<'_>,
) -> Result<(ScorerWeights, ScorerRecord), SearchError> {
    let shape = ScorerShape::for_plant(plant, cfg.hidden);
    // Selection on seeds the search never saw.
    let cands = results
        .iter()
        .map(|c| ScorerWeights::from_flat(shape, c))
        .collect::<Result<Vec<_>, _>>()?;
    let select = seeds(cfg.select_seed_base, cfg.select_seeds);
    let sel = scorer_rows(plant, &cands, &select, ep)?;
    let means: Vec<f64> = sel.iter().map(|r| mean(r)).collect();
    let kept = kept_of(&means);
    let against = |s: &[u64], xs: &[u64]| -> Result<Vec<Comparison>, SearchError> {
        [("high", base.high), ("medium", base.medium)]
            .into_iter()
            .map(|(name, h)| Ok(compare(name, s, xs, &ep.heuristic(plant, h, s)?)))
            .collect()
    };
    let selection = against(&select, &sel[kept])?;
    // The closing report on held-out seeds.
    let test = seeds(cfg.test_seed_base, cfg.test_seeds);
    let kept_w = cands[kept].clone();
    let tp = scorer_rows(plant, std::slice::from_ref(&kept_w), &test, ep)?.remove(0);
    let held_out = against(&test, &tp)?;
    Ok((kept_w, record_of(kept, means, selection, held_out)))
}

/// The candidates the selection compares, in order.
const STAGES: [&str; 3] = ["start", "warm", "fine"];

/// The selection's winner among [`STAGES`]: the first of the highest
/// `means`, so a tie keeps the earlier (the start before what was searched).
pub(crate) fn kept_of(means: &[f64]) -> usize {
    let mut kept = 0;
    for (i, &m) in means.iter().enumerate() {
        if m > means[kept] {
            kept = i;
        }
    }
    kept
}

/// The record of a selection that kept stage `kept`.
pub(crate) fn record_of(
    kept: usize,
    means: Vec<f64>,
    selection: Vec<Comparison>,
    held_out: Vec<Comparison>,
) -> ScorerRecord {
    ScorerRecord {
        selected: STAGES[kept].to_string(),
        selection_means: STAGES.iter().map(|n| n.to_string()).zip(means).collect(),
        selection,
        held_out,
    }
}

/// The `format` of a progress log's header line.
pub const LOG_FORMAT: &str = "mhs-des-search-log/1";

/// A progress log: an append-only JSON-lines file whose first line names the
/// plant and the recipe and whose other lines are [`IterRecord`]s, one per
/// finished iteration (flushed to disk before the next starts). A run
/// killed at any moment loses at most the iteration it was in.
#[derive(Debug)]
pub struct ProgressLog {
    path: std::path::PathBuf,
    file: std::fs::File,
}

/// What a progress log was written for: a plant's name and layout hash,
/// or a family's ([`family::subject`]).
pub type Subject<'a> = (&'a str, u64);

fn header((name, hash): Subject<'_>, cfg: &SearchRecipe) -> serde_json::Value {
    serde_json::json!({
        "format": LOG_FORMAT,
        "layout": name,
        "layout_hash": format!("{hash:016x}"),
        "config": cfg,
    })
}

impl ProgressLog {
    /// Starts a fresh log at `path` (replacing any).
    pub fn create(
        path: &std::path::Path,
        subject: Subject<'_>,
        cfg: &SearchRecipe,
    ) -> Result<ProgressLog, SearchError> {
        let file = crate::resume::create(path, &header(subject, cfg)).map_err(log_err)?;
        Ok(ProgressLog {
            path: path.to_path_buf(),
            file,
        })
    }

    /// Reads the log at `path` for a resumed run of `cfg` on `subject`: the
    /// iterations done, after checking that the log was written by the same
    /// recipe on the same plant or family (else an error naming what differs). A torn
    /// last line (the run was killed while writing it) is dropped.
    pub fn resume(
        path: &std::path::Path,
        subject: Subject<'_>,
        cfg: &SearchRecipe,
    ) -> Result<(ProgressLog, Vec<IterRecord>), SearchError> {
        let records =
            crate::resume::read_for_resume(path, &header(subject, cfg)).map_err(log_err)?;
        let done = records
            .into_iter()
            .map_while(|r| serde_json::from_value(r).ok())
            .collect();
        let file = crate::resume::append_to(path).map_err(log_err)?;
        let log = ProgressLog {
            path: path.to_path_buf(),
            file,
        };
        Ok((log, done))
    }

    /// Appends one iteration and flushes it to disk.
    pub fn append(&mut self, r: &IterRecord) -> Result<(), SearchError> {
        use std::io::Write;
        let line = serde_json::to_string(r).map_err(|e| SearchError::Log(e.to_string()))?;
        writeln!(self.file, "{line}")
            .and_then(|_| self.file.sync_data())
            .map_err(|e| log_io(&self.path, e))
    }
}

fn log_io(path: &std::path::Path, e: std::io::Error) -> SearchError {
    SearchError::Log(format!("{}: {e}", path.display()))
}

fn log_err(e: crate::resume::ResumeError) -> SearchError {
    SearchError::Log(e.to_string())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_fine_box_stays_inside_the_warm_box() {
        let plant = Plant::three_loop();
        let shape = ScorerShape::for_plant(&plant, 2);
        let (wlo, whi) = warm_box(shape);
        let warm: Vec<f64> = wlo.clone();
        let (lo, hi) = fine_box(shape, &warm, 0.125, 0.5);
        for d in 0..warm.len() {
            assert!(lo[d] <= hi[d]);
            if whi[d] > wlo[d] {
                assert!(lo[d] >= wlo[d] && hi[d] <= whi[d], "{d}");
            }
        }
        // A start outside the warm box (a threshold moved by a
        // generalist's facts) is inside its fine box.
        let mut out = whi.clone();
        out[0] += 7.0;
        let (lo, hi) = fine_box(shape, &out, 0.125, 0.5);
        assert!(lo[0] <= out[0] && out[0] <= hi[0] && lo[0] < hi[0]);
        // The residual is pinned in the warm box and free in the fine one.
        assert!(whi.iter().zip(&wlo).filter(|(h, l)| h > l).count() < warm.len());
        assert!(hi.iter().zip(&lo).all(|(h, l)| h >= l));
    }
}
