//! The MAPPO recipe's loop, top to bottom as CleanRL's `ppo.py`: pick the
//! warm start, then per update collect episodes in parallel, fit (the
//! critic alone first), update, log the diagnostics, and every few updates
//! evaluate the actors greedy and sampled on the selection seeds; keep the
//! best candidate (the warm start is one, so the result never ends below
//! where it started on those seeds) and report it against the plant's tuned
//! High and Medium on held-out seeds.
//!
//! Everything a later update depends on is in [`State`] (weights, Adam's
//! moments, the value normalisation, the candidates so far; each update's
//! seeds and shuffling follow from the run seed and the update's number),
//! so a run continued from the state after update `k` gives the same bits
//! as one that never stopped.

use super::checkpoint::{assistant_of, MappoModel, MappoRecord};
use super::features::Features;
use super::nets::{is_critic, set_junction_start, FastActors, Params, Sizes, Trainable};
use super::ppo::{AdamState, Learner, ValueNorm};
pub use super::record::{Arms, Candidate, CurveRow, Serve};
use super::rollout::{collect_all, evaluate, Play};
use super::{MappoConfig, MappoError, Warm, SELECT_SEED_BASE, TRAIN_SEED_BASE};
use crate::learn::episodes::Episodes;
use crate::model::plant::Plant;
use crate::policy::Heuristic;
use crate::rng::Stream;
use crate::sim::episode::seeds;
use rand::SeedableRng;
use std::sync::Arc;
use std::time::Instant;

/// How long one update took.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Timing {
    /// Wall seconds collecting the training episodes.
    pub collect_s: f64,
    /// Wall seconds updating.
    pub update_s: f64,
    /// Decisions per second over both.
    pub decisions_per_s: f64,
}

/// Everything a run carries from one update to the next.
#[derive(Debug, Clone, PartialEq)]
pub struct State {
    /// Updates done.
    pub update: usize,
    /// The warm start's word (`high`, `medium`, or a search checkpoint's
    /// file).
    pub warm_word: String,
    /// The actors now.
    pub actors: Params,
    /// The critic now.
    pub critic: Params,
    /// Adam's moments.
    pub adam: AdamState,
    /// The returns' normalisation.
    pub value_norm: ValueNorm,
    /// Episodes simulated so far.
    pub episodes: usize,
    /// Every candidate evaluated so far.
    pub candidates: Vec<Candidate>,
    /// The best of them.
    pub kept: Candidate,
    /// Its actors.
    pub kept_actors: Params,
    /// The learning curve so far.
    pub curve: Vec<CurveRow>,
}

impl State {
    /// The updates the run trains, known once its first update is in
    /// ([`MappoConfig::updates_for`] of that update's decisions).
    pub fn updates(&self, cfg: &MappoConfig) -> Option<usize> {
        let first = self.curve.first()?;
        Some(cfg.updates_for(first.stats.decisions.iter().sum()))
    }
}

/// What a run made.
pub struct Outcome {
    /// The state at the end.
    pub state: State,
    /// How the actors play: the warm start (its choices are features:
    /// served with it), the classes that learn, the assistant.
    pub play: Play,
    /// The network sizes.
    pub sizes: Sizes,
    /// Wall seconds of this process's part of the run.
    pub seconds: f64,
    /// The arms, where this is the kept one of several
    /// ([`super::arms::train_arms`]).
    pub arms: Option<Arms>,
}

/// What the loop reports as it goes.
pub trait Watch {
    /// One update done; `state` is what a resumed run would continue from.
    fn update(&mut self, _row: &CurveRow, _timing: &Timing, _state: &State) {}
    /// Whether to stop now (Ctrl-C).
    fn stop(&self) -> bool {
        false
    }
}

/// No watching.
impl Watch for () {}

fn mean(xs: &[u64]) -> f64 {
    xs.iter().sum::<u64>() as f64 / xs.len().max(1) as f64
}

/// The warm start of `word`: `high`, `medium` or `low`, `best` (the better of
/// tuned High and Medium on the selection seeds), `none` (from scratch),
/// or a search-recipe checkpoint's file. Returns it with the word it
/// settled on.
fn warm_start(
    plant: &Arc<Plant>,
    word: &str,
    select: &[u64],
    tick: &(dyn Fn() + Sync),
) -> Result<(Warm, String), MappoError> {
    if word == "none" {
        return Ok((Warm::None, word.to_string()));
    }
    if !["best", "high", "medium", "low"].contains(&word) {
        let m = crate::learn::search::model::ScorerModel::load(std::path::Path::new(word))
            .and_then(|m| m.check_plant(plant).map(|_| m))
            .map_err(|e| {
                MappoError::Config(format!(
                    "--warm {word}: not best, high, medium, low, none or a search-recipe checkpoint of this plant: {e}"
                ))
            })?;
        return Ok((Warm::Scorer(m.weights), word.to_string()));
    }
    if word != "best" {
        let h = Heuristic::parse(word, &**plant)?;
        return Ok((Warm::Heuristic(h), word.to_string()));
    }
    let mut best: Option<(f64, Heuristic, &str)> = None;
    for w in ["high", "medium"] {
        let h = Heuristic::parse(w, &**plant)?;
        let m = mean(&Episodes::local(tick).heuristic(plant, h, select)?);
        if best.is_none_or(|b| m > b.0) {
            best = Some((m, h, w));
        }
    }
    let (_, h, w) = best.ok_or_else(|| MappoError::Config("no warm start".into()))?;
    Ok((Warm::Heuristic(h), w.to_string()))
}

/// The network sizes of `cfg` on `plant`.
pub fn sizes_of(plant: &Plant, cfg: &MappoConfig) -> Sizes {
    let feats = Features::with_facts(plant, cfg.facts);
    Sizes {
        actor_hidden: cfg.actor_hidden,
        critic_hidden: cfg.critic_hidden,
        global: feats.global_len(),
        storages: feats.storages(),
        separate_critic: cfg.critic == crate::learn::net::CriticDesign::Separate,
        facts: cfg.facts,
        junctions: if cfg.agent_bias {
            plant.junctions.len()
        } else {
            0
        },
        agent_bias: cfg.agent_bias,
    }
}

fn check(cfg: &MappoConfig) -> Result<(), MappoError> {
    let bad = |s: &str| Err(MappoError::Config(s.into()));
    if cfg.updates == 0 || cfg.episodes_per_update == 0 || cfg.minibatches == 0 {
        return bad("--updates, --episodes-per-update and --minibatches must be at least 1");
    }
    if cfg.select_seeds == 0 {
        return bad("--select-seeds must be at least 1");
    }
    if !(cfg.horizon_s > 0.0 && cfg.lambda_s > 0.0) {
        return bad("--horizon-s and --lambda-s must be positive");
    }
    if !(cfg.junction_start > 0.0 && cfg.junction_start < 1.0) {
        return bad("--ppo-junction-start must be in (0, 1)");
    }
    Ok(())
}

/// Greedy and sampled means of `fast` on the selection seeds.
struct Judge<'a> {
    plant: &'a Arc<Plant>,
    play: Play,
    select: Vec<u64>,
    /// Whether serving greedy with the junctions sampled is a candidate
    /// (`serve_junctions`, where junction actors learn).
    junctions: bool,
    tick: &'a (dyn Fn() + Sync),
}

impl<'a> Judge<'a> {
    /// The judge of `cfg`'s run on `plant`, its warm start `word`'s (and
    /// the word it resolved to).
    fn new(
        plant: &'a Arc<Plant>,
        cfg: &MappoConfig,
        word: &str,
        tick: &'a (dyn Fn() + Sync),
    ) -> Result<(Judge<'a>, String), MappoError> {
        let select = seeds(SELECT_SEED_BASE, cfg.select_seeds);
        let (warm, warm_word) = warm_start(plant, word, &select, tick)?;
        let assist = assistant_of(&cfg.assist, plant)
            .map_err(|e| MappoError::Config(format!("--ppo-assist {}: {e}", cfg.assist)))?;
        let judge = Judge {
            plant,
            play: Play {
                warm,
                learn: cfg.learn,
                assist,
            },
            select,
            junctions: cfg.serve_junctions
                && cfg.learn == super::Learn::Both
                && !plant.junctions.is_empty(),
            tick,
        };
        Ok((judge, warm_word))
    }

    /// A run's state before its first update: fresh weights from `cfg`'s
    /// seed, the warm start evaluated as the first candidates (greedy, it
    /// is the heuristic, and sampled), then a learning junction actor moved
    /// to where training starts (`cfg.junction_start`) and evaluated there
    /// with the junctions sampled.
    fn fresh(
        &self,
        sizes: &Sizes,
        cfg: &MappoConfig,
        warm_word: String,
    ) -> Result<State, MappoError> {
        let (actors, critic) = sizes.init(cfg.seed);
        let mut st = State {
            update: 0,
            warm_word,
            kept_actors: actors.clone(),
            actors,
            critic,
            adam: AdamState::default(),
            value_norm: ValueNorm::default(),
            episodes: 0,
            candidates: Vec::new(),
            kept: Candidate {
                update: 0,
                serve: Serve::Greedy,
                mean: f64::NEG_INFINITY,
            },
            curve: Vec::new(),
        };
        let (fast, params) = (Arc::new(FastActors::new(&st.actors)?), st.actors.clone());
        self.candidates(&fast, &mut st, &params, &[Serve::Greedy, Serve::Sampled])?;
        // Only a learning junction actor with a rule to read starts apart
        // (a frozen one keeps its start weights bit for bit).
        if cfg.learn == super::Learn::Both && !matches!(self.play.warm, Warm::None) {
            set_junction_start(&mut st.actors, cfg.junction_start);
        }
        // The junctions sampled are tried where training really starts, so
        // the kept actors are never below that start on the selection
        // seeds (at a coin, sampling is all the junction actor does yet).
        if self.junctions {
            let (fast, params) = (Arc::new(FastActors::new(&st.actors)?), st.actors.clone());
            self.candidates(&fast, &mut st, &params, &[Serve::Junctions])?;
        }
        Ok(st)
    }

    /// How every update's candidates are served: greedy, sampled and,
    /// where `self.junctions`, greedy with the junctions sampled.
    fn modes(&self) -> &'static [Serve] {
        if self.junctions {
            &[Serve::Greedy, Serve::Sampled, Serve::Junctions]
        } else {
            &[Serve::Greedy, Serve::Sampled]
        }
    }

    /// Evaluates `params` (as `fast`) served in each of `modes` on the
    /// selection seeds; each is a candidate. Returns the means in that
    /// order.
    fn candidates(
        &self,
        fast: &Arc<FastActors>,
        st: &mut State,
        params: &Params,
        modes: &[Serve],
    ) -> Result<Vec<f64>, MappoError> {
        let mut out = Vec::with_capacity(modes.len());
        for &serve in modes {
            let xs = evaluate(
                self.plant,
                fast,
                &self.play,
                (serve, false),
                &self.select,
                self.tick,
            )?;
            st.episodes += xs.len();
            let c = Candidate {
                update: st.update,
                serve,
                mean: mean(&xs),
            };
            out.push(c.mean);
            if c.mean > st.kept.mean {
                st.kept = c.clone();
                st.kept_actors = params.clone();
            }
            st.candidates.push(c);
        }
        Ok(out)
    }
}

/// Runs the recipe on `plant`, from the start or (`resume`) from a saved
/// [`State`] of the same plant and configuration: one run, at `cfg.entropy`
/// (its `entropy_arms` are [`super::arms::train_arms`]'s). `on_episode` is called
/// once per simulated episode (from worker threads), `watch` after every
/// update.
pub fn train(
    plant: &Arc<Plant>,
    cfg: &MappoConfig,
    resume: Option<State>,
    on_episode: &(dyn Fn() + Sync),
    watch: &mut dyn Watch,
) -> Result<Outcome, MappoError> {
    check(cfg)?;
    let t0 = Instant::now();
    let feats = Features::with_facts(plant, cfg.facts);
    let sizes = sizes_of(plant, cfg);
    let word = resume
        .as_ref()
        .map_or(cfg.warm.as_str(), |s| s.warm_word.as_str());
    let (judge, warm_word) = Judge::new(plant, cfg, word, on_episode)?;
    let mut st = match resume {
        Some(s) => s,
        None => judge.fresh(&sizes, cfg, warm_word)?,
    };
    let mut learner = Learner::new(
        Trainable::new(&st.actors, &st.critic)?,
        &st.adam,
        st.value_norm,
        cfg,
    )?;
    let mut fast = Arc::new(FastActors::new(&st.actors)?);
    // Known once the first update's episodes are in (`min_decisions`).
    let mut total = st.updates(cfg);
    while total.is_none_or(|n| st.update < n) {
        if watch.stop() {
            return Err(MappoError::Stopped(st.update));
        }
        let u = st.update;
        let t = Instant::now();
        let base = TRAIN_SEED_BASE + cfg.seed * 1_000_003 + (u * cfg.episodes_per_update) as u64;
        let train_seeds = seeds(base, cfg.episodes_per_update);
        let eps = collect_all(plant, &fast, &judge.play, &train_seeds, on_episode)?;
        let collect_s = t.elapsed().as_secs_f64();
        let updates = *total.get_or_insert_with(|| {
            let n = eps
                .iter()
                .map(|e| e.incoming.len() + e.junction.len())
                .sum();
            cfg.updates_for(n)
        });
        st.episodes += eps.len();
        let mut rng =
            Stream::seed_from_u64(cfg.seed ^ (u as u64).wrapping_mul(0x9e37_79b9_7f4a_7c15));
        if u == 0 && cfg.critic_warmup_epochs > 0 {
            learner.update(&eps, &feats, 0.0, false, &mut rng)?;
        }
        let frac = u as f64 / updates as f64;
        let stats = learner.update(&eps, &feats, frac, true, &mut rng)?;
        st.actors = learner.nets.params(|n| !is_critic(n))?;
        st.critic = learner.nets.params(is_critic)?;
        st.adam = learner.adam_state()?;
        st.value_norm = learner.value_norm;
        st.update = u + 1;
        fast = Arc::new(FastActors::new(&st.actors)?);
        let decisions: usize = stats.decisions.iter().sum();
        let secs = t.elapsed().as_secs_f64();
        let timing = Timing {
            collect_s,
            update_s: secs - collect_s,
            decisions_per_s: decisions as f64 / secs.max(1e-9),
        };
        let evaluate_now = st.update % cfg.select_every.max(1) == 0 || st.update == updates;
        let eval = if evaluate_now {
            let params = st.actors.clone();
            Some(judge.candidates(&fast, &mut st, &params, judge.modes())?)
        } else {
            None
        };
        let row = CurveRow {
            update: st.update,
            episodes: st.episodes,
            train_throughput: eps.iter().map(|e| e.throughput as f64).sum::<f64>()
                / eps.len() as f64,
            stats,
            eval: eval.as_ref().map(|e| [e[0], e[1]]),
            eval_junctions: eval.as_ref().and_then(|e| e.get(2).copied()),
        };
        st.curve.push(row.clone());
        watch.update(&row, &timing, &st);
    }
    Ok(Outcome {
        state: st,
        play: judge.play,
        sizes,
        seconds: t0.elapsed().as_secs_f64(),
        arms: None,
    })
}

/// The kept actors of `o` against the plant's tuned High and Medium on
/// `test` held-out seeds from 0, paired.
pub fn held_out(
    plant: &Arc<Plant>,
    o: &Outcome,
    test: usize,
    on_episode: &(dyn Fn() + Sync),
) -> Result<Vec<crate::learn::search::model::Comparison>, MappoError> {
    let s = seeds(0, test);
    let fast = Arc::new(FastActors::new(&o.state.kept_actors)?);
    let xs = evaluate(
        plant,
        &fast,
        &o.play,
        (o.state.kept.serve, false),
        &s,
        on_episode,
    )?;
    let mut out = Vec::new();
    for w in ["high", "medium"] {
        let h = Heuristic::parse(w, &**plant)?;
        let base = Episodes::local(on_episode).heuristic(plant, h, &s)?;
        out.push(crate::learn::search::compare(w, &s, &xs, &base));
    }
    Ok(out)
}

impl Outcome {
    /// The checkpoint of this finished run of `config` on `plant`: its
    /// kept actors, served as they were selected, with `held_out`, the
    /// closing report.
    pub fn checkpoint(
        &self,
        plant: &Plant,
        config: &MappoConfig,
        held_out: Vec<crate::learn::search::model::Comparison>,
    ) -> crate::learn::Result<MappoModel> {
        let st = &self.state;
        let record = MappoRecord {
            kept: st.kept.clone(),
            candidates: st.candidates.clone(),
            held_out,
            episodes: st.episodes,
            value_norm: st.value_norm,
            curve: st.curve.clone(),
            arms: self.arms.clone(),
        };
        MappoModel::new(
            plant,
            self.sizes,
            st.kept_actors.clone(),
            st.critic.clone(),
            (self.play.warm.clone(), st.warm_word.clone()),
            st.kept.serve,
            config.clone(),
            record,
        )
    }
}
