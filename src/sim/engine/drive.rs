//! The decision loop, written once: run to the next decision, build the
//! observation if the deciding policy reads it, hand the policy its
//! [`Decision`], act. [`drive`] runs it to the end of the episode (or until
//! a hook stops it) with [`Hooks`] for what callers watch or add: progress,
//! what was observed and decided (the MAPPO rollout's transitions), a
//! look-ahead that overrules the policy (the headroom bound); [`Sim::ask`]
//! is one turn of it for callers that step decisions themselves (the
//! reinforcement-learning environment).

use super::Sim;
use crate::decision::{AgentClass, Decision, DispatchPolicy, Pending};
use crate::rng::Stream;

/// What a caller of [`drive`] may watch or add at each turn of the loop, in
/// the order of the methods below. Every method has a default that does
/// nothing (and costs nothing: [`drive`] is generic over its hooks).
pub trait Hooks {
    /// Before the pending decision `pd` is put to its policy: `true` ends
    /// [`drive`] here, the decision left pending (how a fork is played
    /// only up to a tick).
    fn stop(&mut self, _sim: &Sim, _pd: Pending) -> bool {
        false
    }
    /// The policy answered `pd` with `action`; the engine has not acted on
    /// it yet. `obs` is the observation the policy was handed (written only
    /// for a policy that reads it, stale otherwise) and `rng` the policy
    /// stream as the policy left it. Returns the action the engine takes:
    /// `action`, unless the hook overrules the policy.
    fn answered(
        &mut self,
        _sim: &Sim,
        _pd: Pending,
        _obs: &[f32],
        action: u32,
        _rng: &Stream,
    ) -> u32 {
        action
    }
    /// After the engine acted on decision `n` (counted from 1) with `action`.
    fn decided(&mut self, _sim: &Sim, _pending: Pending, _action: u32, _n: u64) {}
    /// Once, when [`drive`] returns (the episode over, or a hook stopped it).
    fn finished(&mut self, _sim: &Sim) {}
}

/// No hooks.
impl Hooks for () {}

/// Calls a function with the current tick every `every` decisions and once
/// at the end: how `mhs-des run` shows how far a long horizon has got.
pub struct Progress<'a> {
    /// Decisions between two calls (0 counts as 1).
    pub every: u64,
    /// Called with the current tick.
    pub report: &'a mut dyn FnMut(crate::model::plant::Tick),
}

impl Hooks for Progress<'_> {
    fn decided(&mut self, sim: &Sim, _: Pending, _: u32, n: u64) {
        if n.is_multiple_of(self.every.max(1)) {
            (self.report)(sim.now());
        }
    }
    fn finished(&mut self, sim: &Sim) {
        (self.report)(sim.now());
    }
}

/// Runs `sim` to the end of its episode, or until [`Hooks::stop`] says so:
/// `incoming` answers the incoming agents, `junction` the junctions,
/// drawing from `rng`. The observation is written (into the engine's own
/// buffer, so nothing is allocated) only for a policy that reads it.
pub fn drive<H: Hooks + ?Sized>(
    sim: &mut Sim,
    incoming: &mut dyn DispatchPolicy,
    junction: &mut dyn DispatchPolicy,
    rng: &mut Stream,
    hooks: &mut H,
) {
    let needs = [incoming.needs_observation(), junction.needs_observation()];
    let mut obs = std::mem::take(&mut sim.obs.buf);
    let mut n = 0;
    while let Some(pd) = sim.next_decision() {
        if hooks.stop(sim, pd) {
            break;
        }
        let junction_turn = pd.class == AgentClass::Junction;
        let policy: &mut dyn DispatchPolicy = if junction_turn {
            &mut *junction
        } else {
            &mut *incoming
        };
        let a = sim.put(policy, needs[junction_turn as usize], pd, &mut obs, rng);
        let a = hooks.answered(sim, pd, &obs, a, rng);
        sim.act(a);
        n += 1;
        hooks.decided(sim, pd, a, n);
    }
    sim.obs.buf = obs;
    hooks.finished(sim);
}

impl Sim {
    /// Runs the episode to its end with the given policies ([`drive`] with
    /// no hooks).
    pub fn run(
        &mut self,
        incoming: &mut dyn DispatchPolicy,
        junction: &mut dyn DispatchPolicy,
        rng: &mut Stream,
    ) {
        drive(self, incoming, junction, rng, &mut ());
    }

    /// What `policy` answers to the pending decision `pd`, asked as
    /// [`drive`] asks it: `obs` (`obs_len` long) is written first if the
    /// policy reads observations. Does not act.
    pub fn ask(
        &self,
        policy: &mut dyn DispatchPolicy,
        pd: Pending,
        obs: &mut [f32],
        rng: &mut Stream,
    ) -> u32 {
        let observe = policy.needs_observation();
        self.put(policy, observe, pd, obs, rng)
    }

    /// One turn's question: `obs` written if `observe`, then `policy`
    /// asked. [`drive`] knows `observe` per class before the loop; [`Sim::ask`]
    /// asks the policy each time.
    #[inline(always)]
    fn put(
        &self,
        policy: &mut dyn DispatchPolicy,
        observe: bool,
        pd: Pending,
        obs: &mut [f32],
        rng: &mut Stream,
    ) -> u32 {
        if observe {
            self.observe(pd.agent as usize, obs);
        }
        let d = Decision {
            pending: pd,
            obs,
            view: self.view(),
        };
        policy.decide(&d, rng)
    }
}
