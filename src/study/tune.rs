//! Grid search of the heuristics' constants on training seeds.
//!
//! Training seeds default to 1 000 000.. and evaluation seeds to 0..: tuning
//! never sees the episodes it is judged on.

use crate::model::plant::Plant;
use crate::policy::Heuristic;
use crate::progress::Meter;
use crate::registry::PolicySpec;
use crate::registry::RegistryError;
use crate::resume::Cells;
use crate::study::eval::{run_matrix, Contender};
use std::sync::Arc;

/// Default first training seed.
pub const TRAIN_SEED_BASE: u64 = 1_000_000;

/// One grid point and its score.
#[derive(Debug, Clone)]
pub struct Scored {
    /// The constants.
    pub heuristic: Heuristic,
    /// Median throughput over the training seeds.
    pub median: f64,
    /// Mean throughput over the training seeds.
    pub mean: f64,
}

/// The default grid for High.
pub fn high_grid() -> Vec<Heuristic> {
    let mut v = Vec::new();
    for c1 in [10.0, 20.0, 30.0, 40.0, 50.0, 60.0, 80.0, 120.0] {
        for c2 in [5.0, 10.0, 20.0, 30.0, 40.0, 60.0, 80.0] {
            for c3 in [1.0, 2.0, 3.0, 4.0, 6.0] {
                v.push(Heuristic::High { c1, c2, c3 });
            }
        }
    }
    v
}

/// The default grid for Medium.
pub fn medium_grid() -> Vec<Heuristic> {
    let mut v = Vec::new();
    for c1 in [1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 8.0, 10.0] {
        for c_l in [0.0, 0.1, 0.25, 0.5, 1.0, 2.0] {
            v.push(Heuristic::Medium { c1, c_l });
        }
    }
    v
}

/// Scores every grid point on `seeds` with `junction` at the junctions
/// (the rule, the coin or a checkpoint's junction actors: constants tuned
/// for one junction policy need not suit another), best first: by median,
/// then mean, then grid order. Episodes are units of `cells` (call its
/// `finish` before using the result).
pub fn grid_search(
    plant: &Arc<Plant>,
    grid: &[Heuristic],
    junction: &PolicySpec,
    seeds: &[u64],
    pb: &dyn Meter,
    cells: (&Cells, &str),
) -> Result<Vec<Scored>, RegistryError> {
    let contenders: Vec<Contender> = grid
        .iter()
        .map(|h| Contender {
            label: format!("{h:?}"),
            incoming: PolicySpec::Heuristic(*h),
            junction: junction.clone(),
        })
        .collect();
    let eps = run_matrix(plant, &contenders, seeds, pb, cells)?;
    let mut scored: Vec<(usize, Scored)> = grid
        .iter()
        .zip(eps)
        .enumerate()
        .map(|(i, (h, ks))| {
            let x: Vec<f64> = ks.iter().map(|k| k.throughput as f64).collect();
            (
                i,
                Scored {
                    heuristic: *h,
                    median: crate::stats::quantile(&x, 0.5),
                    mean: x.iter().sum::<f64>() / x.len().max(1) as f64,
                },
            )
        })
        .collect();
    scored.sort_by(|a, b| {
        b.1.median
            .total_cmp(&a.1.median)
            .then(b.1.mean.total_cmp(&a.1.mean))
            .then(a.0.cmp(&b.0))
    });
    Ok(scored.into_iter().map(|x| x.1).collect())
}
