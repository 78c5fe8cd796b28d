//! The decision loop, written once: run to the next decision, build the
//! observation if the deciding policy reads it, hand the policy its
//! [`Decision`], act. [`drive`] runs it to the end of the episode with
//! [`Hooks`] for what callers watch (progress, traces of what was decided);
//! [`Sim::ask`] is one turn of it for callers that step decisions themselves
//! (the reinforcement-learning environment).

use super::Sim;
use crate::decision::{AgentClass, Decision, DispatchPolicy, Pending};
use crate::rng::Stream;

/// What a caller of [`drive`] may watch. Every method has an empty default.
pub trait Hooks {
    /// After decision `n` (counted from 1) was answered with `action`.
    fn decided(&mut self, _sim: &Sim, _pending: Pending, _action: u32, _n: u64) {}
    /// Once, when the episode is over.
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

/// Runs `sim` to the end of its episode: `incoming` answers the incoming
/// agents, `junction` the junctions, drawing from `rng`. The observation is
/// written (into the engine's own buffer, so nothing is allocated) only for
/// a policy that reads it.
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
        let junction_turn = pd.class == AgentClass::Junction;
        if needs[junction_turn as usize] {
            sim.observe(pd.agent as usize, &mut obs);
        }
        let policy: &mut dyn DispatchPolicy = if junction_turn {
            &mut *junction
        } else {
            &mut *incoming
        };
        let a = policy.decide(
            &Decision {
                pending: pd,
                obs: &obs,
                view: sim.view(),
            },
            rng,
        );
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
        if policy.needs_observation() {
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
