//! Many seeds x many policies, in parallel, with common random numbers.
//!
//! Every policy runs on the same seeds, so on each seed all policies face the
//! same goods and orders and comparisons are paired. Episodes run on rayon's
//! pool (one single-threaded episode per task); results come back in
//! (policy, seed) order whatever the thread count, so summaries are
//! bit-identical across machines and `--threads` settings.

use crate::decision::AgentClass;
use crate::model::plant::Plant;
use crate::registry::PolicySpec;
use crate::registry::RegistryError;
use crate::sim::episode::run_episode;
use crate::sim::kpi::Kpis;
use crate::study::stats::{five_number, mean_ci, paired, FiveNumber, MeanCi, Paired};
use indicatif::{ProgressBar, ProgressStyle};
use rayon::prelude::*;
use serde::Serialize;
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
    /// `episodes[c][i]`: KPIs of contender c on `seeds[i]`.
    #[serde(skip)]
    pub episodes: Vec<Vec<Kpis>>,
}

/// A progress bar on stderr (hidden when `show` is false or stderr is not a terminal).
pub fn progress_bar(len: u64, show: bool, what: &str) -> ProgressBar {
    let pb = if show {
        ProgressBar::new(len)
    } else {
        ProgressBar::hidden()
    };
    pb.set_style(
        ProgressStyle::with_template(
            "{msg:>10} [{elapsed_precise}] {wide_bar} {pos}/{len} ({per_sec}, eta {eta})",
        )
        .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    pb.set_message(what.to_string());
    pb
}

/// Runs every contender on every seed.
pub fn run_matrix(
    plant: &Arc<Plant>,
    contenders: &[Contender],
    seeds: &[u64],
    pb: &ProgressBar,
) -> Result<Vec<Vec<Kpis>>, RegistryError> {
    // Fail on unbuildable policies (a checkpoint that does not fit this
    // plant) before spending any time.
    for c in contenders {
        c.incoming.build(plant, AgentClass::Incoming)?;
        c.junction.build(plant, AgentClass::Junction)?;
    }
    run_grid(contenders, seeds, |c, seed| {
        let mut inc = c.incoming.build(plant, AgentClass::Incoming)?;
        let mut jun = c.junction.build(plant, AgentClass::Junction)?;
        let k = run_episode(plant, seed, inc.as_mut(), jun.as_mut());
        pb.inc(1);
        Ok(k)
    })
}

/// `f(row, seed)` for every row and every seed: per row, the seeds'
/// results in seed order. The seeds x rows parallel loop of the studies:
/// one flat loop over (row, seed) pairs, so a slow row does not leave cores
/// idle, gathered in order, so the results do not depend on the thread
/// count. The first error (in that order) is returned.
pub fn run_grid<R, T, E, F>(rows: &[R], seeds: &[u64], f: F) -> Result<Vec<Vec<T>>, E>
where
    R: Sync,
    T: Send,
    E: Send,
    F: Fn(&R, u64) -> Result<T, E> + Sync,
{
    let n = seeds.len();
    let flat: Vec<T> = (0..rows.len() * n)
        .into_par_iter()
        .map(|i| f(&rows[i / n], seeds[i % n]))
        .collect::<Result<_, E>>()?;
    let mut it = flat.into_iter();
    Ok((0..rows.len())
        .map(|_| it.by_ref().take(n).collect())
        .collect())
}

/// Summarises episodes; `baseline` indexes the contender others are compared to.
pub fn summarize(
    layout: &str,
    contenders: &[Contender],
    seeds: &[u64],
    episodes: Vec<Vec<Kpis>>,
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

/// `count` consecutive seeds from `base`.
pub fn seeds(base: u64, count: usize) -> Vec<u64> {
    (0..count as u64).map(|i| base + i).collect()
}
