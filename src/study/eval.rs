//! Many seeds x many policies, in parallel, with common random numbers.
//!
//! Every policy runs on the same seeds, so on each seed all policies face the
//! same goods and orders and comparisons are paired. Episodes run on rayon's
//! pool (one single-threaded episode per task); results come back in
//! (policy, seed) order whatever the thread count, so summaries are
//! bit-identical across machines and `--threads` settings.

use crate::decision::AgentClass;
use crate::model::plant::Plant;
use crate::model::plant::Tick;
use crate::progress::Meter;
use crate::registry::{resolve, Options, PolicySpec, RegistryError};
use crate::resume::Cells;
use crate::sim::episode::{run_episode, run_grid};
use crate::sim::kpi::Kpis;
use crate::stats::{five_number, mean_ci, paired, FiveNumber, MeanCi, Paired};
use serde::{Deserialize, Serialize};
use std::sync::Arc;

/// One policy pair to evaluate.
#[derive(Debug, Clone)]
pub struct Contender {
    /// Label in tables.
    pub label: String,
    /// Policy of the incoming agents.
    pub incoming: PolicySpec,
    /// Policy of the junction agents.
    pub junction: PolicySpec,
}

impl Contender {
    /// An incoming policy for `plant` with the junction rule, labelled by
    /// its name.
    pub fn with_rule(word: &str, plant: &Plant) -> Result<Contender, RegistryError> {
        Ok(Contender {
            label: word.to_string(),
            incoming: PolicySpec::parse(word, plant)?,
            junction: PolicySpec::junction_rule(),
        })
    }
}

/// One contender per policy word, labelled by the word, each paired with
/// `junction` by [`crate::registry::resolve`], and the notes the pairing
/// left (each said once).
pub fn contenders(
    words: &[String],
    junction: &str,
    plant: &Plant,
    opts: Options,
) -> Result<(Vec<Contender>, Vec<String>), RegistryError> {
    let mut notes: Vec<String> = Vec::new();
    let mut v = Vec::with_capacity(words.len());
    for w in words {
        let pair = resolve(w, junction, plant, opts)?;
        for n in pair.notes {
            if !notes.contains(&n) {
                notes.push(n);
            }
        }
        v.push(Contender {
            label: w.clone(),
            incoming: pair.incoming,
            junction: pair.junction,
        });
    }
    Ok((v, notes))
}

/// Summary of one contender over all seeds.
#[derive(Debug, Clone, Serialize)]
pub struct Summary {
    /// Label.
    pub label: String,
    /// Throughput five-number summary.
    pub throughput: FiveNumber,
    /// Throughput mean and interval.
    pub mean: MeanCi,
    /// Paired comparison with the baseline (None for the baseline itself).
    pub vs_baseline: Option<Paired>,
    /// Episodes that gridlocked.
    pub gridlocks: usize,
    /// Mean junction overrides per episode.
    pub mean_overrides: f64,
    /// Mean recirculations per episode.
    pub mean_recirculations: f64,
}

/// All results of an evaluation.
#[derive(Debug, Clone, Serialize)]
pub struct Evaluation {
    /// Layout name.
    pub layout: String,
    /// Seeds used.
    pub seeds: Vec<u64>,
    /// Baseline label.
    pub baseline: String,
    /// One summary per contender, in input order.
    pub summaries: Vec<Summary>,
    /// `episodes[c][i]`: contender c on `seeds[i]`.
    #[serde(skip)]
    pub episodes: Vec<Vec<Outcome>>,
}

/// What the studies keep of an episode: the figures their tables, CSVs and
/// charts show. Small, so that a progress log holds one per line (as a JSON
/// array in field order, see [`OUTCOME_COLUMNS`]) and a resumed study
/// rebuilds its outputs from the log alone.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(from = "OutcomeRow", into = "OutcomeRow")]
pub struct Outcome {
    /// Seed of the episode.
    pub seed: u64,
    /// Put-aways + shipments.
    pub throughput: u64,
    /// Put-aways.
    pub putaways: u64,
    /// Shipments.
    pub shipped: u64,
    /// Loaded pallets that passed a full destination.
    pub recirculations: u64,
    /// Junction overrides.
    pub overrides: u64,
    /// Junction detours.
    pub detours: u64,
    /// Orders arrived but not shipped at the end.
    pub order_backlog: u64,
    /// Mean arrival-to-shipment time of shipped orders, seconds.
    pub mean_lead_time_s: f64,
    /// Tick at which the plant gridlocked, if it did.
    pub gridlock: Option<Tick>,
}

/// The names of an [`Outcome`]'s fields, in the order a progress log holds
/// them and `eval --csv` writes them (after the policy).
pub const OUTCOME_COLUMNS: [&str; 10] = [
    "seed",
    "throughput",
    "putaways",
    "shipped",
    "recirculations",
    "overrides",
    "detours",
    "order_backlog",
    "mean_lead_time_s",
    "gridlock_tick",
];

type OutcomeRow = (u64, u64, u64, u64, u64, u64, u64, u64, f64, Option<Tick>);

impl From<OutcomeRow> for Outcome {
    fn from(r: OutcomeRow) -> Outcome {
        let (seed, throughput, putaways, shipped, recirculations, overrides, detours) =
            (r.0, r.1, r.2, r.3, r.4, r.5, r.6);
        Outcome {
            seed,
            throughput,
            putaways,
            shipped,
            recirculations,
            overrides,
            detours,
            order_backlog: r.7,
            mean_lead_time_s: r.8,
            gridlock: r.9,
        }
    }
}

impl From<Outcome> for OutcomeRow {
    fn from(o: Outcome) -> OutcomeRow {
        (
            o.seed,
            o.throughput,
            o.putaways,
            o.shipped,
            o.recirculations,
            o.overrides,
            o.detours,
            o.order_backlog,
            o.mean_lead_time_s,
            o.gridlock,
        )
    }
}

impl From<&Kpis> for Outcome {
    fn from(k: &Kpis) -> Outcome {
        Outcome {
            seed: k.seed,
            throughput: k.throughput,
            putaways: k.putaways,
            shipped: k.shipped,
            recirculations: k.recirculations,
            overrides: k.overrides,
            detours: k.detours,
            order_backlog: k.order_backlog,
            mean_lead_time_s: k.mean_lead_time_s,
            gridlock: k.gridlock,
        }
    }
}

/// Runs every contender on every seed. Each episode is a unit of `cells`
/// keyed `{scope}{contender}/{seed}`: one already in its log is not run
/// again. Call `cells.finish()` before using the results.
pub fn run_matrix(
    plant: &Arc<Plant>,
    contenders: &[Contender],
    seeds: &[u64],
    pb: &dyn Meter,
    (cells, scope): (&Cells, &str),
) -> Result<Vec<Vec<Outcome>>, RegistryError> {
    let rows: Vec<usize> = (0..contenders.len()).collect();
    run_grid(&rows, seeds, |&c, seed| {
        let r = cells.try_cell(&format!("{scope}{c}/{seed}"), || {
            let c = &contenders[c];
            let mut inc = c.incoming.build(plant, AgentClass::Incoming)?;
            let mut jun = c.junction.build(plant, AgentClass::Junction)?;
            Ok(Outcome::from(&run_episode(
                plant,
                seed,
                inc.as_mut(),
                jun.as_mut(),
            )))
        });
        pb.inc(1);
        r
    })
}

/// Summarises episodes; `baseline` indexes the contender others are compared to.
pub fn summarize(
    layout: &str,
    contenders: &[Contender],
    seeds: &[u64],
    episodes: Vec<Vec<Outcome>>,
    baseline: usize,
) -> Evaluation {
    let tp = |c: usize| -> Vec<f64> { episodes[c].iter().map(|k| k.throughput as f64).collect() };
    let base = tp(baseline);
    let summaries = contenders
        .iter()
        .enumerate()
        .map(|(c, con)| {
            let x = tp(c);
            let ks = &episodes[c];
            let n = ks.len().max(1) as f64;
            Summary {
                label: con.label.clone(),
                throughput: five_number(&x),
                mean: mean_ci(&x),
                vs_baseline: (c != baseline).then(|| paired(&x, &base)),
                gridlocks: ks.iter().filter(|k| k.gridlock.is_some()).count(),
                mean_overrides: ks.iter().map(|k| k.overrides as f64).sum::<f64>() / n,
                mean_recirculations: ks.iter().map(|k| k.recirculations as f64).sum::<f64>() / n,
            }
        })
        .collect();
    Evaluation {
        layout: layout.to_string(),
        seeds: seeds.to_vec(),
        baseline: contenders[baseline].label.clone(),
        summaries,
        episodes,
    }
}
