//! The paper recipe (`mhs-des train --recipe paper`): the paper's
//! event-based multi-agent PPO, its configuration ([`config`]) and the
//! training loop, top to bottom in [`train`].
//!
//! Each iteration plays `batch` training episodes in parallel (one episode
//! per rayon task, actors evaluated single-threaded by
//! [`crate::learn::fast`]), then runs one PPO update on all their
//! transitions ([`crate::learn::ppo`]). Every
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

pub mod config;

use crate::decision::AgentClass;
use crate::env::action_mask;
use crate::learn::checkpoint::{Checkpoint, Meta};
use crate::learn::fast::FastActors;
use crate::learn::features::StorageFeatures;
use crate::learn::net::{NetSpec, Nets};
use crate::learn::ppo::{Trainer, UpdateStats};
use crate::learn::rollout::{collect, evaluate, TrainingEpisode};
use crate::learn::serve::{assistant_for, MarlModel, MarlSpec};
use crate::learn::{MarlError, Result};
use crate::model::plant::Plant;
use crate::progress::Meter;
use crate::rng::Stream;
use config::TrainConfig;
use rand::SeedableRng;
use rayon::prelude::*;
use std::path::Path;
use std::sync::Arc;
use std::time::Instant;

/// First training seed (run seed 0).
pub(crate) const TRAIN_SEED_BASE: u64 = 1 << 40;
/// First seed of the in-training evaluation.
pub(crate) const TRAIN_EVAL_SEED_BASE: u64 = 1 << 39;

/// Seed of training episode `i` of a run with seed `seed`.
pub(crate) fn train_seed(seed: u64, i: usize) -> u64 {
    TRAIN_SEED_BASE
        .wrapping_add(seed.wrapping_mul(1 << 20))
        .wrapping_add(i as u64)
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
    /// Transitions collected per second of collection wall time (all
    /// learning agents' decisions; NaN at episode 0).
    pub decisions_per_s: f64,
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
        actors: FastActors::from_nets(nets)?,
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

/// Trains on `plant` as `cfg` says, writing the best checkpoint to `out`
/// (if given) each time it improves; `meter` counts the episodes and gets
/// the per-update diagnostics as its message. The loop, top to bottom: collect `batch`
/// episodes with the current actors, compute returns and advantages, run
/// the PPO update, record the diagnostics, evaluate when due, keep and save
/// the best.
pub fn train(
    plant: &Arc<Plant>,
    cfg: &TrainConfig,
    out: Option<&Path>,
    meter: &dyn Meter,
) -> Result<TrainReport> {
    check_config(plant, cfg)?;
    let t0 = Instant::now();

    // --- Setup: assistant, networks, learner, seeds.
    let assist = assist_word(plant, cfg)?;
    let (meta, mut trainer) = learner(plant, cfg, assist.is_some())?;
    let mut rng = Stream::seed_from_u64(cfg.seed ^ 0x7070_6f5f_7368_7566);
    let run = Run {
        plant,
        cfg,
        assist,
        eval_seeds: (0..cfg.eval_seeds as u64)
            .map(|j| TRAIN_EVAL_SEED_BASE + j)
            .collect(),
    };
    let pb = meter;
    pb.set_length(cfg.episodes as u64);
    let mut split = [0.0f64; 3];
    let mut curve = Vec::new();
    let mut best: Option<(f64, Nets, usize)> = None;
    // Episode 0: the untrained (or initial) actors.
    if cfg.eval_every > 0 {
        let e = run.evaluate(&trainer.nets, &meta, &mut split)?;
        if let Some(score) = e {
            best = Some((score, snapshot(&trainer.nets)?, 0));
        }
        curve.push(CurveRow {
            episode: 0,
            train_throughput: f64::NAN,
            eval_throughput: e,
            best_eval: e.unwrap_or(f64::NAN),
            stats: UpdateStats::default(),
            decisions_per_s: f64::NAN,
            seconds: t0.elapsed().as_secs_f64(),
        });
    }

    let mut done = 0;
    while done < cfg.episodes {
        let b = cfg.batch.min(cfg.episodes - done);
        let (train_tp, stats, decisions_per_s) =
            run.learn_batch(&mut trainer, &meta, (done, b), &mut rng, &mut split)?;
        let before = done;
        done += b;

        // --- Evaluate when due; keep and save the best.
        let due = eval_due(cfg, done, before);
        let mut e = None;
        if due {
            e = run.evaluate(&trainer.nets, &meta, &mut split)?;
            let score = e.unwrap_or(train_tp);
            if best.as_ref().is_none_or(|(s, _, _)| score > *s) {
                best = Some((score, snapshot(&trainer.nets)?, done));
                if let Some(out) = out {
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
            decisions_per_s,
            seconds: t0.elapsed().as_secs_f64(),
        });
        pb.set_position(done as u64);
        pb.set_message(progress_line(&curve));
    }
    pb.finish_and_clear();

    let best = best_checkpoint(best, meta, out)?;
    Ok(TrainReport {
        best,
        curve,
        seconds: t0.elapsed().as_secs_f64(),
        split,
    })
}

/// Refuses settings that could not train.
fn check_config(plant: &Plant, cfg: &TrainConfig) -> Result<()> {
    if cfg.episodes == 0 || cfg.batch == 0 {
        return Err(MarlError::Config("episodes and batch must be at least 1"));
    }
    if cfg.hidden == 0 || cfg.per_storage_hidden == 0 {
        return Err(MarlError::Config("network widths must be at least 1"));
    }
    if plant.incoming.is_empty() {
        return Err(MarlError::Config("the plant has no incoming agents"));
    }
    Ok(())
}

/// The assistant's word (None for `none`), checked against the plant.
fn assist_word<'a>(plant: &Plant, cfg: &'a TrainConfig) -> Result<Option<&'a str>> {
    Ok(if cfg.assist.eq_ignore_ascii_case("none") {
        None
    } else {
        // Resolve it once up front, so a bad word fails before any episode.
        assistant_for(&cfg.assist, plant, AgentClass::Incoming)?;
        Some(cfg.assist.as_str())
    })
}

/// The checkpoint's metadata and the learner with fresh (or initial)
/// networks, action masks and the plant's storage features.
fn learner(plant: &Plant, cfg: &TrainConfig, assisted: bool) -> Result<(Meta, Trainer)> {
    let spec = net_spec(plant, cfg, assisted)?;
    let mut meta = Meta::new(plant, &spec);
    meta.assist = cfg.assist.clone();
    meta.seed = cfg.seed;
    meta.eval_seeds = cfg.eval_seeds;
    meta.config = Some(cfg.clone());
    meta.version = Some(env!("CARGO_PKG_VERSION").to_string());
    let nets = match &cfg.init {
        None => Nets::new(spec, cfg.seed)?,
        Some(path) => init_nets(spec, cfg.seed, Path::new(path), plant)?,
    };
    let masks = (0..plant.n_agents())
        .map(|a| action_mask(plant, a))
        .collect();
    let mut trainer = Trainer::new(nets, cfg.ppo.clone(), masks)?;
    trainer.set_features(StorageFeatures::new(plant));
    Ok((meta, trainer))
}

/// Whether an evaluation is due after episodes `before..done`: at every
/// multiple of `eval_every` passed, and at the end.
fn eval_due(cfg: &TrainConfig, done: usize, before: usize) -> bool {
    match (
        done.checked_div(cfg.eval_every),
        before.checked_div(cfg.eval_every),
    ) {
        (Some(now), Some(then)) => now > then || done == cfg.episodes,
        _ => done == cfg.episodes,
    }
}

/// The best networks as a checkpoint, saved to `out` if given.
fn best_checkpoint(
    best: Option<(f64, Nets, usize)>,
    mut meta: Meta,
    out: Option<&Path>,
) -> Result<Checkpoint> {
    let (score, nets, at) = best.ok_or(MarlError::NoCheckpoint)?;
    meta.episodes = at;
    meta.eval_score = score;
    let best = Checkpoint { meta, nets };
    if let Some(out) = out {
        best.save(out)?;
    }
    Ok(best)
}

/// What every step of a training run reads.
struct Run<'a> {
    plant: &'a Arc<Plant>,
    cfg: &'a TrainConfig,
    assist: Option<&'a str>,
    eval_seeds: Vec<u64>,
}

impl Run<'_> {
    /// Mean evaluation throughput of `nets` (None without evaluation seeds);
    /// its time goes to `split[2]`.
    fn evaluate(&self, nets: &Nets, meta: &Meta, split: &mut [f64; 3]) -> Result<Option<f64>> {
        let (plant, cfg, eval_seeds) = (self.plant, self.cfg, &self.eval_seeds);
        if eval_seeds.is_empty() {
            return Ok(None);
        }
        let t = Instant::now();
        let model = model_of(nets, meta)?;
        let spec = MarlSpec {
            sample: cfg.eval_sample,
            ..MarlSpec::new(model)
        };
        let tps = evaluate(plant, &spec, eval_seeds)?;
        split[2] += t.elapsed().as_secs_f64();
        Ok(Some(tps.iter().sum::<u64>() as f64 / tps.len() as f64))
    }

    /// Collects episodes `done..done + b` in parallel with the current actors
    /// and runs the PPO update on them; returns the mean training throughput,
    /// the update's statistics and decisions collected per second.
    fn learn_batch(
        &self,
        trainer: &mut Trainer,
        meta: &Meta,
        (done, b): (usize, usize),
        rng: &mut Stream,
        split: &mut [f64; 3],
    ) -> Result<(f64, UpdateStats, f64)> {
        let (plant, cfg, assist) = (self.plant, self.cfg, self.assist);
        // --- Collect: `b` episodes in parallel with the current actors.
        let t = Instant::now();
        let model = model_of(&trainer.nets, meta)?;
        let eps: Vec<TrainingEpisode> = (done..done + b)
            .into_par_iter()
            .map(|i| collect(plant, &model, assist, train_seed(cfg.seed, i)))
            .collect::<Result<_>>()?;
        let collect_s = t.elapsed().as_secs_f64();
        split[0] += collect_s;

        // --- Returns and advantages, then the clipped PPO update.
        let t = Instant::now();
        let batch = trainer.prepare(&eps)?;
        let stats = trainer.update(&batch, rng)?;
        split[1] += t.elapsed().as_secs_f64();
        let train_tp = eps.iter().map(|e| e.throughput as f64).sum::<f64>() / b as f64;
        let decisions_per_s = stats.transitions as f64 / collect_s.max(1e-9);
        Ok((train_tp, stats, decisions_per_s))
    }
}

/// The networks `cfg` asks for on `plant`.
fn net_spec(plant: &Plant, cfg: &TrainConfig, assisted: bool) -> Result<NetSpec> {
    let mut spec = NetSpec::for_plant(
        plant,
        cfg.hybrid || cfg.junctions_only,
        cfg.share,
        cfg.critic,
    );
    spec.shape.hidden = cfg.hidden;
    if cfg.per_storage && !cfg.junctions_only {
        spec = spec.with_per_storage(plant);
        if let Some(p) = spec.per_storage.as_mut() {
            p.hidden = cfg.per_storage_hidden;
        }
    }
    if cfg.junctions_only {
        if !spec.hybrid || !assisted {
            return Err(MarlError::Config(
                "junction-only training needs junctions and an assistant for the incoming agents",
            ));
        }
        spec.fixed_incoming = true;
    }
    Ok(spec)
}

/// Networks of `spec` starting from the checkpoint at `path` (every
/// variable it has with the same name and shape; the rest fresh). A
/// checkpoint of another plant is accepted only when its actors can move
/// ([`Meta::check_serves`] with `other_layout`): the command line asks for
/// that with `--other-layout`, a library caller by giving `init`.
fn init_nets(spec: NetSpec, seed: u64, path: &Path, plant: &Plant) -> Result<Nets> {
    let from = Checkpoint::load(path)?;
    let origin = path.display().to_string();
    from.meta.check_serves(plant, &origin, true)?;
    let (nets, taken) = Nets::new_from(spec, seed, &from.nets)?;
    if taken.is_empty() {
        return Err(MarlError::Mismatch {
            path: origin,
            want: "networks with variables of the same names and shapes as this run's".into(),
            got: "none in common".into(),
        });
    }
    Ok(nets)
}

/// The progress bar's message: the last update's throughput and learner
/// diagnostics, and the latest and best evaluations.
fn progress_line(curve: &[CurveRow]) -> String {
    let Some(r) = curve.last() else {
        return String::new();
    };
    let eval = curve
        .iter()
        .rev()
        .find_map(|r| r.eval_throughput)
        .map(|x| format!("{x:.1}"))
        .unwrap_or_else(|| "-".into());
    let s = &r.stats;
    format!(
        "train {:.0} | eval {eval} | best {:.1} | kl {:.4} clip {:.2} ev {:.2} ent {:.2} | {:.0} dec/s",
        r.train_throughput,
        r.best_eval,
        s.approx_kl,
        s.clip_frac,
        s.explained_variance,
        s.entropy,
        r.decisions_per_s
    )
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
