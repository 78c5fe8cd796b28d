//! Runs of the MAPPO recipe that differ only in their entropy bonus
//! ([`MappoConfig::entropy_arms`]), side by side on the same seeds; the
//! kept actors are the best candidate of them all on the selection seeds.
//!
//! Why: the bonus that suits a plant depends on the plant (one that holds
//! the junction actor near its coin is worth 8 points on holdout_ring4a
//! and costs 3.6 on family_ring5a, `docs/results.md`), and the selection
//! seeds that judge every candidate of a run can judge the runs too. The
//! arms share nothing but the plant: each is a run of its own, with its
//! own state file and its own bits, so arm 0 is the single run at the
//! configuration's `entropy`, bit for bit, and the arms' bits do not
//! depend on how many threads run them.

use super::train::{train, Arms, Outcome, State, Watch};
use super::{MappoConfig, MappoError};
use crate::model::plant::Plant;
use rayon::prelude::*;
use std::sync::Arc;

/// Each arm's configuration: `cfg` at its `entropy`, then at each of its
/// `entropy_arms`, none with arms of its own.
pub fn arm_configs(cfg: &MappoConfig) -> Vec<MappoConfig> {
    std::iter::once(cfg.entropy)
        .chain(cfg.entropy_arms.iter().copied())
        .map(|entropy| MappoConfig {
            entropy,
            entropy_arms: Vec::new(),
            ..cfg.clone()
        })
        .collect()
}

/// Trains every arm of `cfg` ([`arm_configs`]) on `plant` in parallel,
/// each from its `resume` state if any and reporting to its watch (one of
/// each per arm), and returns the arm whose kept candidate is best on the
/// selection seeds (the first of the best), with every arm's best
/// recorded and the episodes of all of them counted. A stop stops every
/// arm; the error names the fewest updates done. With no arms this is
/// [`train`].
pub fn train_arms<W: Watch + Send>(
    plant: &Arc<Plant>,
    cfg: &MappoConfig,
    resume: Vec<Option<State>>,
    on_episode: &(dyn Fn() + Sync),
    watches: &mut [W],
) -> Result<Outcome, MappoError> {
    let cfgs = arm_configs(cfg);
    if resume.len() != cfgs.len() || watches.len() != cfgs.len() {
        return Err(MappoError::Config(format!(
            "{} arms, but {} states and {} watches",
            cfgs.len(),
            resume.len(),
            watches.len()
        )));
    }
    let results: Vec<Result<Outcome, MappoError>> = cfgs
        .par_iter()
        .zip(resume.into_par_iter())
        .zip(watches.par_iter_mut())
        .map(|((c, r), w)| train(plant, c, r, on_episode, w))
        .collect();
    let mut outcomes = Vec::with_capacity(cfgs.len());
    let mut stopped: Option<usize> = None;
    for r in results {
        match r {
            Ok(o) => outcomes.push(o),
            Err(MappoError::Stopped(n)) => stopped = Some(stopped.map_or(n, |m| m.min(n))),
            Err(e) => return Err(e),
        }
    }
    if let Some(n) = stopped {
        return Err(MappoError::Stopped(n));
    }
    if outcomes.len() == 1 {
        return Ok(outcomes.remove(0));
    }
    let mut kept = 0;
    for (i, o) in outcomes.iter().enumerate() {
        if o.state.kept.mean > outcomes[kept].state.kept.mean {
            kept = i;
        }
    }
    let runs = cfgs
        .iter()
        .zip(&outcomes)
        .map(|(c, o)| (c.entropy, o.state.kept.clone()))
        .collect();
    let episodes = outcomes.iter().map(|o| o.state.episodes).sum();
    let mut o = outcomes.swap_remove(kept);
    o.state.episodes = episodes;
    o.arms = Some(Arms { runs, kept });
    Ok(o)
}
