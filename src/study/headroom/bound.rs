//! The rollout rule behind `headroom`'s bound: at each decision, fork the
//! plant, play the candidates ahead under the base and keep the best
//! (clairvoyant, or on fresh futures), optionally recording each judged
//! decision as a [`TeacherRow`]. Costs a fork and `look` of simulation per
//! candidate (times the futures) at every judged decision.

use super::Base;
use crate::decision::{AgentClass, Pending};
use crate::model::layout::ticks;
use crate::model::plant::{Plant, Tick};
use crate::progress::Meter;
use crate::rng::{Stream, Streams};
use crate::sim::engine::Sim;
use crate::sim::{drive, Hooks};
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
    rows: Option<&mut Vec<TeacherRow>>,
) -> (u64, bool) {
    let ns = plant.storages.len();
    let mut rule = RolloutRule {
        seed,
        base,
        cfg,
        look: ticks(cfg.look_s).max(1),
        k: cfg.k.min(ns.saturating_sub(1)),
        order: Vec::with_capacity(ns),
        decision: 0,
        pb,
        shown: 0,
        horizon: plant.horizon,
        obs: vec![0.0f32; if rows.is_some() { plant.obs_len() } else { 0 }],
        rows,
    };
    let mut sim = Sim::new(plant.clone(), seed);
    let (mut i, mut j) = (base.incoming, base.junction);
    drive(
        &mut sim,
        &mut i,
        &mut j,
        &mut Streams::new(seed).policy(),
        &mut rule,
    );
    (sim.throughput(), sim.kpis().gridlock.is_some())
}

/// The rollout rule as a hook of the base's episode: at each decision the
/// base has answered, it plays the candidates ahead on forks and takes the
/// best (ties: the base's).
struct RolloutRule<'a> {
    seed: u64,
    base: &'a Base,
    cfg: &'a BoundConfig,
    /// Ticks each fork is played ahead.
    look: Tick,
    /// Storages tried besides the base's choice.
    k: usize,
    /// Reused for every decision: the candidates, lowest In first.
    order: Vec<u32>,
    /// Decisions so far, this one included (names its fresh futures).
    decision: u64,
    pb: &'a dyn Meter,
    /// Ticks `pb` has been advanced by.
    shown: Tick,
    horizon: Tick,
    /// Scratch for the teacher rows' observations.
    obs: Vec<f32>,
    rows: Option<&'a mut Vec<TeacherRow>>,
}

impl Hooks for RolloutRule<'_> {
    fn answered(&mut self, sim: &Sim, pd: Pending, _: &[f32], base_a: u32, rng: &Stream) -> u32 {
        self.pb.inc((pd.tick - self.shown).max(0) as u64);
        self.shown = self.shown.max(pd.tick);
        self.decision += 1;
        let Some((a, vb, va, second)) = self.judge(sim, pd, base_a, rng) else {
            return base_a;
        };
        if let Some(rows) = self.rows.as_deref_mut() {
            sim.observe(pd.agent as usize, &mut self.obs);
            let per = self.cfg.futures.max(1) as f64;
            rows.push(TeacherRow {
                seed: self.seed,
                tick: pd.tick,
                class: pd.class,
                agent: pd.agent,
                base_action: base_a,
                action: a,
                base_value: vb as f64 / per,
                value: va as f64 / per,
                runner_up: second as f64 / per,
                obs: self.obs.clone(),
            });
        }
        a
    }

    fn finished(&mut self, _: &Sim) {
        self.pb.inc((self.horizon - self.shown).max(0) as u64);
    }
}

impl RolloutRule<'_> {
    /// The kept action for `pd` and the rollout values of the base's
    /// action, of the kept one and of the best other candidate; None when
    /// the decision has no candidates (the base's action stands).
    fn judge(
        &mut self,
        sim: &Sim,
        pd: Pending,
        base_a: u32,
        rng: &Stream,
    ) -> Option<(u32, u64, u64, u64)> {
        if pd.class == AgentClass::Junction && self.cfg.junctions {
            let other = u32::from(base_a == 0);
            let (vb, vo) = (
                self.value(sim, pd, base_a, rng),
                self.value(sim, pd, other, rng),
            );
            let a = if vo > vb { other } else { base_a };
            return Some((a, vb, vb.max(vo), vb.min(vo)));
        }
        if pd.class != AgentClass::Incoming || self.k == 0 {
            return None;
        }
        let vb = self.value(sim, pd, base_a, rng);
        let (mut a, mut best, mut second) = (base_a, vb, 0);
        let v = sim.view();
        let mut order = std::mem::take(&mut self.order);
        order.clear();
        order.extend((0..v.in_s.len() as u32).filter(|&s| s != base_a));
        order.sort_unstable_by_key(|&s| (v.in_s[s as usize], s));
        for &cand in &order[..self.k] {
            let tp = self.value(sim, pd, cand, rng);
            if tp > best {
                second = best;
                best = tp;
                a = cand;
            } else {
                second = second.max(tp);
            }
        }
        self.order = order;
        Some((a, vb, best, second))
    }

    /// Rollout value of answering `pd` with `action`: the fork's
    /// completions up to `look` ahead, summed over the fresh futures when
    /// there are any.
    fn value(&self, sim: &Sim, pd: Pending, action: u32, rng: &Stream) -> u64 {
        let until = pd.tick.saturating_add(self.look);
        if self.cfg.futures == 0 {
            return rollout(sim, action, until, self.base, rng, None);
        }
        (0..self.cfg.futures as u64)
            .map(|j| {
                let fresh = future_seed(self.seed, self.decision, j);
                rollout(sim, action, until, self.base, rng, Some(fresh))
            })
            .sum()
    }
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
    let (mut i, mut j) = (base.incoming, base.junction);
    drive(&mut c, &mut i, &mut j, &mut r, &mut Until(until));
    c.throughput()
}

/// Stops [`drive`] at the first decision at or after its tick.
struct Until(Tick);

impl Hooks for Until {
    fn stop(&mut self, _: &Sim, pd: Pending) -> bool {
        pd.tick >= self.0
    }
}
