//! The heuristics (and anything else `mhs-des run --policy` accepts) as
//! Python objects that decide for an environment's pending agent.

use crate::aec::AecCore;
use crate::vecenv::VecEnv;
use mhs_des::decision::AgentClass;
use mhs_des::decision::DispatchPolicy;
use mhs_des::model::plant::Plant;
use mhs_des::policy::{Heuristic, Tunable};
use mhs_des::registry::PolicySpec;
use numpy::PyArray1;
use pyo3::exceptions::{PyRuntimeError, PyValueError};
use pyo3::prelude::*;
use std::sync::{Arc, Mutex};

/// A built policy and the plant it was built for: a checkpoint is checked
/// against each plant it meets, so it is rebuilt when the plant changes.
type Slot = Mutex<Option<(Arc<Plant>, Box<dyn DispatchPolicy>)>>;

/// A dispatching policy for incoming agents, junction agents, or both.
#[pyclass(module = "mhs_des._core", frozen)]
pub struct Policy {
    name: String,
    specs: [Option<PolicySpec>; 2],
    /// `medium` / `high` by word: their constants are the plant's own, so
    /// they are looked up for each plant the policy meets.
    tuned_word: Option<String>,
    incoming: Slot,
    junction: Slot,
}

fn build(spec: &PolicySpec, class: AgentClass) -> Option<PolicySpec> {
    spec.decides(class).then(|| spec.clone())
}

impl Policy {
    fn from_specs(name: String, inc: Option<PolicySpec>, jun: Option<PolicySpec>) -> Policy {
        Policy {
            name,
            tuned_word: None,
            incoming: Mutex::new(None),
            junction: Mutex::new(None),
            specs: [inc, jun],
        }
    }

    fn spec(&self, class: AgentClass) -> Option<&PolicySpec> {
        match class {
            AgentClass::Incoming => self.specs[0].as_ref(),
            AgentClass::Junction => self.specs[1].as_ref(),
        }
    }

    /// The policy of `class` for `plant`, built on first use on that plant.
    fn ready<'a>(
        &self,
        slot: &'a mut Option<(Arc<Plant>, Box<dyn DispatchPolicy>)>,
        plant: &Arc<Plant>,
        class: AgentClass,
    ) -> PyResult<&'a mut dyn DispatchPolicy> {
        let stale = !matches!(slot, Some((p, _)) if Arc::ptr_eq(p, plant));
        if stale {
            let err = |e: mhs_des::registry::RegistryError| PyValueError::new_err(e.to_string());
            let spec = match (&self.tuned_word, class) {
                (Some(w), AgentClass::Incoming) => PolicySpec::parse(w, plant).map_err(err)?,
                _ => self.spec(class).ok_or_else(|| self.missing(class))?.clone(),
            };
            let p = spec.build(plant, class).map_err(err)?;
            *slot = Some((plant.clone(), p));
        }
        match slot {
            Some((_, p)) => Ok(p.as_mut()),
            None => Err(self.missing(class)),
        }
    }
}

type Guard<'a> = std::sync::MutexGuard<'a, Option<(Arc<Plant>, Box<dyn DispatchPolicy>)>>;

fn lock(slot: &Slot) -> PyResult<Guard<'_>> {
    slot.lock()
        .map_err(|_| PyRuntimeError::new_err("policy poisoned by an earlier panic"))
}

impl Policy {
    fn slot(&self, class: AgentClass) -> &Slot {
        match class {
            AgentClass::Incoming => &self.incoming,
            AgentClass::Junction => &self.junction,
        }
    }

    fn missing(&self, class: AgentClass) -> PyErr {
        PyValueError::new_err(format!(
            "policy \"{}\" does not decide for {} agents (combine two with mhs_des.policies.pair)",
            self.name,
            match class {
                AgentClass::Incoming => "incoming",
                AgentClass::Junction => "junction",
            }
        ))
    }
}

#[pymethods]
impl Policy {
    /// Builds a policy from a word `mhs-des run --policy/--junction`
    /// accepts: `random`, `low`, `medium`, `high`, `rule`,
    /// `junction-random`, a `policies/*.ron` file or a MARL checkpoint.
    /// `medium` and `high` take the constants tuned for each plant they run
    /// on (`policies/<layout>/` beside or above its layout file, else the
    /// built-in ones), as the CLI does.
    #[staticmethod]
    fn parse(word: &str) -> PyResult<Policy> {
        let three_loop = Plant::three_loop();
        let spec = PolicySpec::parse(word, &three_loop)
            .map_err(|e| PyValueError::new_err(e.to_string()))?;
        let inc = build(&spec, AgentClass::Incoming);
        let jun = build(&spec, AgentClass::Junction);
        if inc.is_none() && jun.is_none() {
            return Err(PyValueError::new_err(format!(
                "policy \"{word}\" decides for no agent class"
            )));
        }
        let mut p = Policy::from_specs(spec.name(), inc, jun);
        if Tunable::from_word(word).is_some() {
            p.tuned_word = Some(word.to_string());
        }
        Ok(p)
    }

    /// High with the given constants.
    #[staticmethod]
    fn high(c1: f64, c2: f64, c3: f64) -> Policy {
        let h = PolicySpec::Heuristic(Heuristic::High { c1, c2, c3 });
        Policy::from_specs("high".into(), Some(h), None)
    }

    /// Medium with the given constants.
    #[staticmethod]
    fn medium(c1: f64, c_l: f64) -> Policy {
        let h = PolicySpec::Heuristic(Heuristic::Medium { c1, c_l });
        Policy::from_specs("medium".into(), Some(h), None)
    }

    /// Incoming decisions as `incoming` makes them, junction decisions as
    /// `junction` does (fresh copies of both).
    #[staticmethod]
    fn pair(incoming: &Policy, junction: &Policy) -> PyResult<Policy> {
        let (Some(inc), Some(jun)) = (&incoming.specs[0], &junction.specs[1]) else {
            return Err(PyValueError::new_err(
                "pair(incoming, junction): the first must decide for incoming agents and the second for junctions",
            ));
        };
        let mut p = Policy::from_specs(
            format!("{}+{}", incoming.name, junction.name),
            Some(inc.clone()),
            Some(jun.clone()),
        );
        p.tuned_word = incoming.tuned_word.clone();
        Ok(p)
    }

    /// The incoming heuristic's constants as JSON (e.g.
    /// `{"High":{"c1":50.0,"c2":40.0,"c3":3.0}}`); None for other policies.
    fn constants(&self) -> Option<String> {
        match &self.specs[0] {
            Some(PolicySpec::Heuristic(h)) => serde_json::to_string(h).ok(),
            _ => None,
        }
    }

    /// Short name.
    #[getter]
    fn name(&self) -> String {
        self.name.clone()
    }

    /// Whether it decides for incoming agents.
    #[getter]
    fn decides_incoming(&self) -> bool {
        self.specs[0].is_some()
    }

    /// Whether it decides for junction agents.
    #[getter]
    fn decides_junction(&self) -> bool {
        self.specs[1].is_some()
    }

    /// The action for the pending decision of an environment core (uses the
    /// episode's policy stream, as `mhs-des run` does). None once over.
    fn decide(&self, core: &Bound<'_, AecCore>) -> PyResult<Option<u32>> {
        let mut core = core.borrow_mut();
        let ep = core.env_mut();
        let Some(class) = ep.pending().map(|p| p.class) else {
            return Ok(None);
        };
        let mut g = lock(self.slot(class))?;
        let plant = ep.plant().clone();
        let p = self.ready(&mut g, &plant, class)?;
        Ok(ep.decide(p))
    }

    /// Actions for the pending decision of every plant of a `VecEnv`.
    fn decide_batch<'py>(
        &self,
        py: Python<'py>,
        venv: &Bound<'py, VecEnv>,
    ) -> PyResult<Bound<'py, PyArray1<i64>>> {
        let mut venv = venv.borrow_mut();
        let mut inc = lock(&self.incoming)?;
        let mut jun = lock(&self.junction)?;
        let mut out = Vec::new();
        for ep in venv.envs_mut() {
            let a = match ep.pending().map(|p| p.class) {
                None => 0,
                Some(class) => {
                    let slot = match class {
                        AgentClass::Incoming => &mut *inc,
                        AgentClass::Junction => &mut *jun,
                    };
                    let plant = ep.plant().clone();
                    let p = self.ready(slot, &plant, class)?;
                    ep.decide(p).unwrap_or(0)
                }
            };
            out.push(a as i64);
        }
        Ok(PyArray1::from_vec(py, out))
    }

    fn __repr__(&self) -> String {
        format!("Policy({:?})", self.name)
    }
}
