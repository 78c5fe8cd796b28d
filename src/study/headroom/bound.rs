//! The rollout rule behind `headroom`'s bound: at each decision, fork the
//! plant, play the candidates ahead under the base and keep the best
//! (clairvoyant, or on fresh futures), optionally recording each judged
//! decision as a [`TeacherRow`]. Costs a fork and `look` of simulation per
//! candidate (times the futures) at every judged decision.

use super::Base;
use crate::decision::AgentClass;
use crate::model::layout::ticks;
use crate::model::plant::{Plant, Tick};
use crate::progress::Meter;
use crate::rng::{Stream, Streams};
use crate::sim::engine::Sim;
use serde::{Deserialize, Serialize};
use std::sync::Arc;

/// Settings of the clairvoyant rollout bound.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct BoundConfig {
    /// Seconds each fork is played ahead (to its first decision at or after
    /// that; a fork reaching the horizon first ends there).
    pub look_s: f64,
    /// Storages tried besides the base's choice, those of lowest In(s)
    /// (ties: lower index); at least the storage count less one means all.
    pub k: usize,
    /// Also improve the junction decisions: at each, the other direction is
    /// played ahead too and the better kept (ties: the base's). Off, the
    /// bound is on incoming decisions only.
    #[serde(default)]
    pub junctions: bool,
    /// 0: every fork meets the episode's own future (clairvoyant). M > 0:
    /// each candidate is played on M fresh random futures of goods, orders
    /// and policy draws ([`Sim::refresh_future`]), the same M for every
    /// candidate of a decision, and judged by its mean: a rule that knows
    /// the plant's state but not what is coming.
    #[serde(default)]
    pub futures: usize,
}

/// One decision the rollout rule judged, with what an actor would have
/// seen there: imitation data for a student of the rollout policy
/// (`headroom --teacher-out`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TeacherRow {
    /// Episode seed.
    pub seed: u64,
    /// Tick of the decision.
    pub tick: Tick,
    /// Incoming or junction.
    pub class: AgentClass,
    /// Agent index (incoming agents first, then junctions).
    pub agent: u32,
    /// The base's action.
    pub base_action: u32,
    /// The rule's action (the base's unless a candidate did better).
    pub action: u32,
    /// Rollout throughput of the base's action: the fork's completions up
    /// to `look` (mean over the futures with [`BoundConfig::futures`]).
    pub base_value: f64,
    /// The same for the rule's action.
    pub value: f64,
    /// The best value among the other candidates tried (at a junction, the
    /// other direction's): `value - runner_up` is how sure the rule is.
    pub runner_up: f64,
    /// The agent's observation (docs/semantics.md; [`Sim::observe`]).
    pub obs: Vec<f32>,
}

/// The throughput of one episode of the clairvoyant rollout rule (see the
/// module docs). `pb` advances by simulated ticks, to `plant.horizon`.
/// Returns the throughput and whether the episode gridlocked; with `rows`,
/// also one [`TeacherRow`] per decision that had candidates.
pub fn bound_episode(
    plant: &Arc<Plant>,
    seed: u64,
    base: &Base,
    cfg: &BoundConfig,
    pb: &dyn Meter,
    mut rows: Option<&mut Vec<TeacherRow>>,
) -> (u64, bool) {
    let look = ticks(cfg.look_s).max(1);
    let ns = plant.storages.len();
    let k = cfg.k.min(ns.saturating_sub(1));
    let mut sim = Sim::new(plant.clone(), seed);
    let mut rng = Streams::new(seed).policy();
    // Reused for every decision: the candidates, lowest In first.
    let mut order: Vec<u32> = Vec::with_capacity(ns);
    let mut shown: Tick = 0;
    let mut decision: u64 = 0;
    let mut obs = vec![0.0f32; if rows.is_some() { plant.obs_len() } else { 0 }];
    let per = cfg.futures.max(1) as f64;
    while let Some(pd) = sim.next_decision() {
        pb.inc((pd.tick - shown).max(0) as u64);
        shown = shown.max(pd.tick);
        let base_a = base.decide(&sim, pd, &mut rng);
        let mut a = base_a;
        // Rollout values of the base's action and of the kept one, when
        // candidates were compared.
        let mut judged: Option<(u64, u64, u64)> = None;
        decision += 1;
        let value = |action: u32| {
            let until = pd.tick.saturating_add(look);
            if cfg.futures == 0 {
                return rollout(&sim, action, until, base, &rng, None);
            }
            (0..cfg.futures as u64)
                .map(|j| {
                    rollout(
                        &sim,
                        action,
                        until,
                        base,
                        &rng,
                        Some(future_seed(seed, decision, j)),
                    )
                })
                .sum()
        };
        if pd.class == AgentClass::Junction && cfg.junctions {
            let other = u32::from(base_a == 0);
            let (vb, vo) = (value(base_a), value(other));
            if vo > vb {
                a = other;
            }
            judged = Some((vb, vb.max(vo), vb.min(vo)));
        } else if pd.class == AgentClass::Incoming && k > 0 {
            let vb = value(base_a);
            let (mut best, mut second) = (vb, 0);
            let v = sim.view();
            order.clear();
            order.extend((0..ns as u32).filter(|&s| s != base_a));
            order.sort_unstable_by_key(|&s| (v.in_s[s as usize], s));
            for &cand in &order[..k] {
                let tp = value(cand);
                if tp > best {
                    second = best;
                    best = tp;
                    a = cand;
                } else {
                    second = second.max(tp);
                }
            }
            judged = Some((vb, best, second));
        }
        if let (Some(rows), Some((vb, va, second))) = (rows.as_deref_mut(), judged) {
            sim.observe(pd.agent as usize, &mut obs);
            rows.push(TeacherRow {
                seed,
                tick: pd.tick,
                class: pd.class,
                agent: pd.agent,
                base_action: base_a,
                action: a,
                base_value: vb as f64 / per,
                value: va as f64 / per,
                runner_up: second as f64 / per,
                obs: obs.clone(),
            });
        }
        sim.act(a);
    }
    pb.inc((plant.horizon - shown).max(0) as u64);
    (sim.throughput(), sim.kpis().gridlock.is_some())
}

/// The seed of fresh future `j` of the `decision`-th decision of the
/// episode on `seed` (a splitmix-style mix, so nearby triples differ in
/// every bit).
fn future_seed(seed: u64, decision: u64, j: u64) -> u64 {
    let mut z = seed
        .wrapping_mul(0x9E37_79B9_7F4A_7C15)
        .wrapping_add(decision.wrapping_mul(0xBF58_476D_1CE4_E5B9))
        .wrapping_add(j.wrapping_mul(0x94D0_49BB_1331_11EB));
    z ^= z >> 31;
    z = z.wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z ^ (z >> 29)
}

/// Throughput of a fork of `sim` that answers its pending decision with
/// `action` and the base after it, up to its first decision at or after
/// `until`. Without `fresh` the fork's policy stream is a copy of the
/// episode's, so the base's own action replays the episode's future
/// exactly; with `fresh`, goods, orders and policy draws after now come from
/// that seed instead.
fn rollout(
    sim: &Sim,
    action: u32,
    until: Tick,
    base: &Base,
    rng: &Stream,
    fresh: Option<u64>,
) -> u64 {
    let mut c = sim.clone();
    let mut r = match fresh {
        None => rng.clone(),
        Some(s) => {
            c.refresh_future(s);
            Streams::new(s).policy()
        }
    };
    c.act(action);
    while let Some(pd) = c.next_decision() {
        if pd.tick >= until {
            break;
        }
        let a = base.decide(&c, pd, &mut r);
        c.act(a);
    }
    c.throughput()
}
