//! The training loop behind `mhs-des train`.
//!
//! Each iteration plays `batch` training episodes in parallel (one episode
//! per rayon task, actors evaluated single-threaded by [`super::fast`]), then
//! runs one PPO update on all their transitions ([`super::ppo`]). Every
//! `eval_every` episodes the actors are evaluated deterministically and
//! non-assisted on `eval_seeds` evaluation seeds, and the checkpoint with the
//! best mean evaluation throughput is written to `out` (the paper keeps the
//! best policy by evaluation reward); the run returns its learning curve,
//! which `mhs-des train` writes beside the checkpoint (`render::curve`).
//!
//! Seeds: training episode `i` of run seed `s` uses
//! `TRAIN_SEED_BASE + s * 2^20 + i`; in-training evaluation uses
//! `TRAIN_EVAL_SEED_BASE + j`. Both ranges are far from the held-out
//! evaluation seeds (`mhs-des eval` starts at 0) and from the heuristics'
//! tuning seeds (1000000..). Same configuration and seed give the same
//! checkpoint bytes whatever the thread count.

use super::checkpoint::{Checkpoint, Meta};
use super::features::StorageFeatures;
use super::net::{CriticDesign, NetSpec, Nets};
use super::ppo::{PpoConfig, Trainer, UpdateStats};
use super::rollout::{collect, evaluate, TrainingEpisode};
use super::serve::{MarlModel, MarlSpec};
use super::{MarlError, Result};
use crate::decision::AgentClass;
use crate::env::action_mask;
use crate::model::plant::Plant;
use crate::rng::Stream;
use indicatif::{ProgressBar, ProgressStyle};
use rand::SeedableRng;
use rayon::prelude::*;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

/// First training seed (run seed 0).
pub const TRAIN_SEED_BASE: u64 = 1 << 40;
/// First seed of the in-training evaluation.
pub const TRAIN_EVAL_SEED_BASE: u64 = 1 << 39;

/// Seed of training episode `i` of a run with seed `seed`.
pub fn train_seed(seed: u64, i: usize) -> u64 {
    TRAIN_SEED_BASE
        .wrapping_add(seed.wrapping_mul(1 << 20))
        .wrapping_add(i as u64)
}

/// Everything a training run needs besides the plant.
#[derive(Debug, Clone)]
pub struct TrainConfig {
    /// Training episodes.
    pub episodes: usize,
    /// The assistant's spec word (`none` for no interleave).
    pub assist: String,
    /// Junctions learn too.
    pub hybrid: bool,
    /// Only junctions learn; incoming agents follow the assistant.
    pub junctions_only: bool,
    /// Critic design.
    pub critic: CriticDesign,
    /// Shared actors per class.
    pub share: bool,
    /// Per-storage incoming actors.
    pub per_storage: bool,
    /// Run seed.
    pub seed: u64,
    /// Evaluate every this many episodes (0: at the end only).
    pub eval_every: usize,
    /// Evaluation seeds.
    pub eval_seeds: usize,
    /// Evaluate with sampled actions instead of argmax.
    pub eval_sample: bool,
    /// Episodes per update.
    pub batch: usize,
    /// PPO settings.
    pub ppo: PpoConfig,
    /// Best checkpoint goes here (None: keep it in memory only).
    pub out: Option<PathBuf>,
    /// Show a progress bar.
    pub progress: bool,
}

/// One row of the learning curve.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CurveRow {
    /// Training episodes done.
    pub episode: usize,
    /// Mean throughput of the update's training episodes (NaN at episode 0).
    pub train_throughput: f64,
    /// Mean evaluation throughput, if evaluated here.
    pub eval_throughput: Option<f64>,
    /// Best evaluation so far.
    pub best_eval: f64,
    /// The update's statistics.
    pub stats: UpdateStats,
    /// Seconds since the start.
    pub seconds: f64,
}

/// What a training run produced.
pub struct TrainReport {
    /// The best checkpoint.
    pub best: Checkpoint,
    /// The learning curve.
    pub curve: Vec<CurveRow>,
    /// Wall time, seconds.
    pub seconds: f64,
    /// Seconds spent collecting episodes, updating, evaluating.
    pub split: [f64; 3],
}

fn model_of(nets: &Nets, meta: &Meta) -> Result<Arc<MarlModel>> {
    Ok(Arc::new(MarlModel {
        origin: "training".into(),
        meta: meta.clone(),
        actors: super::fast::FastActors::from_nets(nets)?,
    }))
}

fn snapshot(nets: &Nets) -> Result<Nets> {
    let tensors = nets
        .named()
        .iter()
        .map(|(k, v)| Ok((k.clone(), v.as_tensor().copy()?)))
        .collect::<Result<std::collections::BTreeMap<_, _>>>()?;
    Nets::from_tensors(nets.spec.clone(), tensors)
}

/// Trains on `plant` as `cfg` says.
pub fn train(plant: &Arc<Plant>, cfg: &TrainConfig) -> Result<TrainReport> {
    if cfg.episodes == 0 || cfg.batch == 0 {
        return Err(MarlError::Config("episodes and batch must be at least 1"));
    }
    if plant.incoming.is_empty() {
        return Err(MarlError::Config("the plant has no incoming agents"));
    }
    let t0 = Instant::now();
    let assist = if cfg.assist.eq_ignore_ascii_case("none") {
        None
    } else {
        // Resolve it once up front, so a bad word fails before any episode.
        super::serve::assistant_for(&cfg.assist, plant, AgentClass::Incoming)?;
        Some(cfg.assist.as_str())
    };
    let mut spec = NetSpec::for_plant(plant, cfg.hybrid, cfg.share, cfg.critic);
    if cfg.per_storage && !cfg.junctions_only {
        spec = spec.with_per_storage(plant);
    }
    if cfg.junctions_only {
        if !spec.hybrid || assist.is_none() {
            return Err(MarlError::Config(
                "junction-only training needs junctions and an assistant for the incoming agents",
            ));
        }
        spec.fixed_incoming = true;
    }
    let mut meta = Meta::new(plant, &spec);
    meta.assist = cfg.assist.clone();
    meta.seed = cfg.seed;
    meta.eval_seeds = cfg.eval_seeds;
    let nets = Nets::new(spec, cfg.seed)?;
    let masks = (0..plant.n_agents())
        .map(|a| action_mask(plant, a))
        .collect();
    let mut trainer = Trainer::new(nets, cfg.ppo.clone(), masks)?;
    trainer.set_features(StorageFeatures::new(plant));
    let mut rng = Stream::seed_from_u64(cfg.seed ^ 0x7070_6f5f_7368_7566);
    let eval_seeds: Vec<u64> = (0..cfg.eval_seeds as u64)
        .map(|j| TRAIN_EVAL_SEED_BASE + j)
        .collect();
    let pb = if cfg.progress {
        let pb = ProgressBar::new(cfg.episodes as u64);
        pb.set_style(
            ProgressStyle::with_template(
                "{spinner} train [{bar:30}] {pos}/{len} ep {elapsed_precise} {msg}",
            )
            .unwrap_or_else(|_| ProgressStyle::default_bar())
            .progress_chars("=> "),
        );
        pb
    } else {
        ProgressBar::hidden()
    };
    let mut split = [0.0f64; 3];
    let mut curve = Vec::new();
    let mut best: Option<(f64, Nets, usize)> = None;
    let eval_now = |nets: &Nets, split: &mut [f64; 3]| -> Result<Option<f64>> {
        if eval_seeds.is_empty() {
            return Ok(None);
        }
        let t = Instant::now();
        let model = model_of(nets, &meta)?;
        let spec = MarlSpec {
            sample: cfg.eval_sample,
            ..MarlSpec::new(model)
        };
        let tps = evaluate(plant, &spec, &eval_seeds)?;
        split[2] += t.elapsed().as_secs_f64();
        Ok(Some(tps.iter().sum::<u64>() as f64 / tps.len() as f64))
    };
    // Episode 0: the untrained actors.
    if cfg.eval_every > 0 {
        let e = eval_now(&trainer.nets, &mut split)?;
        if let Some(score) = e {
            best = Some((score, snapshot(&trainer.nets)?, 0));
        }
        curve.push(CurveRow {
            episode: 0,
            train_throughput: f64::NAN,
            eval_throughput: e,
            best_eval: e.unwrap_or(f64::NAN),
            stats: UpdateStats::default(),
            seconds: t0.elapsed().as_secs_f64(),
        });
    }
    let mut done = 0;
    while done < cfg.episodes {
        let b = cfg.batch.min(cfg.episodes - done);
        let t = Instant::now();
        let model = model_of(&trainer.nets, &meta)?;
        let eps: Vec<TrainingEpisode> = (done..done + b)
            .into_par_iter()
            .map(|i| collect(plant, &model, assist, train_seed(cfg.seed, i)))
            .collect::<Result<_>>()?;
        split[0] += t.elapsed().as_secs_f64();
        let t = Instant::now();
        let stats = trainer.update(&eps, &mut rng)?;
        split[1] += t.elapsed().as_secs_f64();
        let before = done;
        done += b;
        let train_tp = eps.iter().map(|e| e.throughput as f64).sum::<f64>() / b as f64;
        let due = match (
            done.checked_div(cfg.eval_every),
            before.checked_div(cfg.eval_every),
        ) {
            (Some(now), Some(then)) => now > then || done == cfg.episodes,
            _ => done == cfg.episodes,
        };
        let mut e = None;
        if due {
            e = eval_now(&trainer.nets, &mut split)?;
            let score = e.unwrap_or(train_tp);
            let better = match &best {
                None => true,
                Some((s, _, _)) => score > *s,
            };
            if better {
                best = Some((score, snapshot(&trainer.nets)?, done));
                if let Some(out) = &cfg.out {
                    save_best(best.as_ref(), &meta, out)?;
                }
            }
        }
        let best_eval = best.as_ref().map(|b| b.0).unwrap_or(f64::NAN);
        curve.push(CurveRow {
            episode: done,
            train_throughput: train_tp,
            eval_throughput: e,
            best_eval,
            stats,
            seconds: t0.elapsed().as_secs_f64(),
        });
        pb.set_position(done as u64);
        let cur = match e {
            Some(x) => format!("{x:.1}"),
            None => curve
                .iter()
                .rev()
                .find_map(|r| r.eval_throughput)
                .map(|x| format!("{x:.1}"))
                .unwrap_or_else(|| "-".into()),
        };
        pb.set_message(format!(
            "train {train_tp:.0} | eval {cur} | best {best_eval:.1}"
        ));
    }
    pb.finish_and_clear();
    let (score, nets, at) = match best {
        Some(b) => b,
        None => return Err(MarlError::NoCheckpoint),
    };
    meta.episodes = at;
    meta.eval_score = score;
    let best = Checkpoint { meta, nets };
    if let Some(out) = &cfg.out {
        best.save(out)?;
    }
    Ok(TrainReport {
        best,
        curve,
        seconds: t0.elapsed().as_secs_f64(),
        split,
    })
}

fn save_best(best: Option<&(f64, Nets, usize)>, meta: &Meta, out: &Path) -> Result<()> {
    let Some((score, nets, at)) = best else {
        return Ok(());
    };
    let mut meta = meta.clone();
    meta.episodes = *at;
    meta.eval_score = *score;
    Checkpoint {
        meta,
        nets: snapshot(nets)?,
    }
    .save(out)
}
