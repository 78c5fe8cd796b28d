//! The search recipe over a family of plants (`train --family SPEC`): one
//! set of plant-agnostic actors for every plant, a *generalist*.
//!
//! The actors are the search recipe's rule-shaped ones with nothing
//! plant-sized in them: the weights of a plant with one storage and one
//! junction ([`ScorerShape::general`]), plus weights on each storage's and
//! each junction's static facts ([`crate::env::features::STORAGE_FACTS`],
//! [`crate::env::features::JUNCTION_FACTS`]: how far a storage is from the
//! outgoing and incoming points and how long its loop is, against the
//! plant's mean; how many more pallets a junction's own loop would hold
//! than the other's). [`ScorerWeights::broadcast`] fits them to any plant:
//! the facts' weighted sums become the storage biases and junction
//! thresholds a per-plant search would learn one by one. What the actors
//! read at a decision is plant-agnostic already (In, Out, travel, the
//! loop's In, another loop, pallets per loop; the junction's two loops),
//! so one checkpoint dispatches any plant.
//!
//! A candidate's score is its mean paired gain, in %, over each plant's
//! best tuned heuristic (the better of tuned High and tuned Medium on the
//! training seeds), averaged over the plants: every plant counts the same
//! whatever its throughput, and "better than the heuristics" means better
//! than the best one, which differs by plant. The stages, the selection and
//! the progress log are the search recipe's ([`super::learn_with`]).

use super::config::SearchRecipe;
use super::model::{Comparison, ScorerModel, ScorerRecord};
use super::{
    check, compare, kept_of, mean, record_of, warm_box, Baselines, Journal, Learned, SearchError,
    Searched, Step,
};
use crate::learn::episodes::{Dispatcher, Episodes, Grid};
use crate::model::plant::Plant;
use crate::policy::scorer::{ScorerShape, ScorerWeights};
use crate::policy::Heuristic;
use crate::sim::episode::seeds;
use std::sync::Arc;

/// One plant of the family and its tuned heuristics.
#[derive(Debug, Clone)]
pub struct Member {
    /// The plant.
    pub plant: Arc<Plant>,
    /// Its tuned High and Medium.
    pub base: Baselines,
}

impl Member {
    /// `plant` with its tuned heuristics (as `--policy high` finds them).
    pub fn new(plant: Arc<Plant>) -> Result<Member, SearchError> {
        let base = Baselines::for_plant(&plant)?;
        Ok(Member { plant, base })
    }
}

/// A family as a progress log's subject: `family(a, b, ...)` and a hash
/// of its plants' layout hashes (another plant, or another order, is
/// another family).
pub fn subject(members: &[Member]) -> (String, u64) {
    let names: Vec<&str> = members.iter().map(|m| m.plant.name.as_str()).collect();
    let mut h: u64 = 0xcbf29ce484222325;
    for m in members {
        for b in m.plant.layout_hash.to_le_bytes() {
            h ^= u64::from(b);
            h = h.wrapping_mul(0x100000001b3);
        }
    }
    (format!("family({})", names.join(", ")), h)
}

/// Episodes [`learn_family`] simulates for `plants` plants.
pub fn family_episodes(cfg: &SearchRecipe, plants: usize) -> u64 {
    // Search; High and Medium on the training seeds; both and the three
    // candidates on the selection seeds; the kept and the best heuristic
    // on the held-out seeds.
    let per_plant = (cfg.warm_iters + cfg.fine_iters) * cfg.population * cfg.train_seeds
        + 2 * cfg.train_seeds
        + 5 * cfg.select_seeds
        + 2 * cfg.test_seeds;
    (per_plant * plants) as u64
}

/// A member's best tuned heuristic on `s`: its name, the heuristic and its
/// throughput per seed (High on a tie); and High's throughput per seed.
type Best = ((&'static str, Heuristic, Vec<u64>), Vec<u64>);

fn best_heuristic(m: &Member, s: &[u64], ep: Episodes<'_>) -> Result<Best, SearchError> {
    let rows = vec![
        Dispatcher::Heuristic(m.base.high),
        Dispatcher::Heuristic(m.base.medium),
    ];
    let mut tp = ep.grid(&m.plant, rows, s)?;
    let (medium, high) = (tp.remove(1), tp.remove(0));
    Ok(if mean(&medium) > mean(&high) {
        (("medium", m.base.medium, medium), high)
    } else {
        (("high", m.base.high, high.clone()), high)
    })
}

/// Each candidate's throughput on every (member, seed), as
/// `[candidate][member][seed]`.
fn family_rows(
    members: &[Member],
    cands: &[ScorerWeights],
    s: &[u64],
    ep: Episodes<'_>,
) -> Result<Vec<Vec<Vec<u64>>>, SearchError> {
    let grids = members
        .iter()
        .map(|m| {
            let rows = cands
                .iter()
                .map(|c| c.broadcast(&m.plant).map(Dispatcher::Scorer))
                .collect::<Result<_, _>>()?;
            Ok(Grid {
                plant: &m.plant,
                rows,
                seeds: s.to_vec(),
            })
        })
        .collect::<Result<Vec<_>, SearchError>>()?;
    let tp = ep.grids(&grids)?;
    Ok((0..cands.len())
        .map(|c| tp.iter().map(|member| member[c].clone()).collect())
        .collect())
}

/// The family score of one candidate's rows: the mean over members of its
/// % gain over the member's best heuristic mean `best[p]`.
fn family_score(rows: &[Vec<u64>], best: &[f64]) -> f64 {
    let gains: Vec<f64> = rows
        .iter()
        .zip(best)
        .map(|(r, &b)| 100.0 * (mean(r) / b.max(1.0) - 1.0))
        .collect();
    gains.iter().sum::<f64>() / gains.len().max(1) as f64
}

/// Runs the search recipe over `members` with plant-agnostic actors: the
/// same stages, journal and selection as [`super::learn_with`], the score a
/// candidate's mean % over each plant's best tuned heuristic.
pub fn learn_family(
    members: &[Member],
    cfg: &SearchRecipe,
    ep: Episodes<'_>,
    on_step: &mut dyn FnMut(&Step),
    journal: Journal<'_>,
) -> Result<Learned, SearchError> {
    check(cfg)?;
    if cfg.init.is_some() {
        return Err(SearchError::Config(
            "--init with --family: a family search starts from High's spirit".into(),
        ));
    }
    if members.is_empty() {
        return Err(SearchError::Config("the family has no plants".into()));
    }
    let shape = ScorerShape::general(cfg.hidden);
    let train = seeds(cfg.train_seed_base, cfg.train_seeds);
    let (high_score, best_train) = reference_scores(members, &train, ep)?;
    let evaluate = |cands: &[Vec<f64>], _stage: u64, _it: usize| {
        let ws = cands
            .iter()
            .map(|c| ScorerWeights::from_flat(shape, c))
            .collect::<Result<Vec<_>, _>>()?;
        let rows = family_rows(members, &ws, &train, ep)?;
        Ok(rows.iter().map(|r| family_score(r, &best_train)).collect())
    };
    let start = ScorerWeights::high_spirit(shape).to_flat();
    let boxed = (start, warm_box(shape));
    let searched = Searched::run(cfg, shape, boxed, &evaluate, high_score, on_step, journal)?;
    let (kept, record) = select_and_report(members, cfg, searched.results, ep)?;
    let names = members.iter().map(|m| m.plant.name.clone()).collect();
    Ok(Learned {
        model: ScorerModel::general(kept, names, cfg.clone(), record),
        history: searched.history,
        episodes: family_episodes(cfg, members.len()),
    })
}

/// Tuned High's family score on `train` (the curve's reference line) and
/// each member's best tuned heuristic mean there.
fn reference_scores(
    members: &[Member],
    train: &[u64],
    ep: Episodes<'_>,
) -> Result<(f64, Vec<f64>), SearchError> {
    let mut highs = Vec::new();
    let mut best = Vec::new();
    for m in members {
        let ((_, _, row), high) = best_heuristic(m, train, ep)?;
        best.push(mean(&row));
        highs.push(high);
    }
    Ok((family_score(&highs, &best), best))
}

/// Keeps the best of the start, the warm and the fine result on the
/// selection seeds (by the family score), and compares it with each
/// plant's best tuned heuristic there and on the held-out seeds.
fn select_and_report(
    members: &[Member],
    cfg: &SearchRecipe,
    results: [Vec<f64>; 3],
    ep: Episodes<'_>,
) -> Result<(ScorerWeights, ScorerRecord), SearchError> {
    let shape = ScorerShape::general(cfg.hidden);
    let cands = results
        .iter()
        .map(|c| ScorerWeights::from_flat(shape, c))
        .collect::<Result<Vec<_>, _>>()?;
    let select = seeds(cfg.select_seed_base, cfg.select_seeds);
    let bests = members
        .iter()
        .map(|m| Ok(best_heuristic(m, &select, ep)?.0))
        .collect::<Result<Vec<_>, SearchError>>()?;
    let best_means: Vec<f64> = bests.iter().map(|(_, _, r)| mean(r)).collect();
    let rows = family_rows(members, &cands, &select, ep)?;
    let means: Vec<f64> = rows.iter().map(|r| family_score(r, &best_means)).collect();
    let kept = kept_of(&means);
    let against = |s: &[u64], xs: &[Vec<u64>], base: &[Vec<u64>]| -> Vec<Comparison> {
        members
            .iter()
            .zip(xs.iter().zip(base))
            .zip(&bests)
            .map(|((m, (x, b)), (word, _, _))| {
                compare(&format!("{word} on {}", m.plant.name), s, x, b)
            })
            .collect()
    };
    let sel_base: Vec<Vec<u64>> = bests.iter().map(|(_, _, r)| r.clone()).collect();
    let selection = against(&select, &rows[kept], &sel_base);
    let test = seeds(cfg.test_seed_base, cfg.test_seeds);
    let kept_w = cands[kept].clone();
    let tp = family_rows(members, std::slice::from_ref(&kept_w), &test, ep)?.remove(0);
    let test_base = members
        .iter()
        .zip(&bests)
        .map(|(m, (_, h, _))| Ok(ep.heuristic(&m.plant, *h, &test)?))
        .collect::<Result<Vec<_>, SearchError>>()?;
    let held_out = against(&test, &tp, &test_base);
    Ok((kept_w, record_of(kept, means, selection, held_out)))
}
