//! The Rust side of the PettingZoo environments (`mhs_des._env`): one
//! episode, stepped one decision at a time, with the reward dictionaries of
//! the AEC API updated in place.

use crate::plantspec::PlantHandle;
use mhs_des::env::{reward, Env, Observation, Status};
use mhs_des::model::plant::TICKS_PER_SECOND;
use numpy::{PyArray1, PyArrayMethods};
use pyo3::exceptions::{PyKeyError, PyRuntimeError, PyTypeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyFloat, PyString};
use std::fmt::Write as _;
use std::sync::Arc;

/// Reads an action: a Python or numpy integer.
pub fn extract_action(action: &Bound<'_, PyAny>) -> PyResult<i64> {
    if action.is_none() {
        return Err(PyValueError::new_err(
            "action is None, but the agent is not done (None is only for done agents)",
        ));
    }
    action.extract::<i64>().map_err(|_| {
        PyTypeError::new_err(format!(
            "action must be an integer, got {}",
            action
                .get_type()
                .name()
                .map(|n| n.to_string())
                .unwrap_or_else(|_| "?".into())
        ))
    })
}

/// A read-only int8 array: 1 where `mask` allows the action, 0 elsewhere,
/// or all 0 for an agent that is not to move (`live = false`).
fn const_mask(py: Python<'_>, mask: &[bool], live: bool) -> PyResult<Py<PyArray1<i8>>> {
    let v = mask.iter().map(|&m| (live && m) as i8).collect();
    let a = PyArray1::<i8>::from_vec(py, v);
    a.getattr("flags")?.setattr("writeable", false)?;
    Ok(a.unbind())
}

/// The observation option named `word` (a ValueError naming the choices
/// otherwise).
pub fn observation_of(word: &str) -> PyResult<Observation> {
    Observation::parse(word).map_err(|e| PyValueError::new_err(e.to_string()))
}

/// Length of the global state the Python envs hand out for `env`'s
/// option: with `paper` the observation without the agent id (as before
/// the option existed), with `features` [`Env::state`].
pub fn state_len_of(env: &Env) -> usize {
    match env.observation_kind() {
        Observation::Paper => env.plant().obs_len() - 1,
        Observation::Features => env.state_len(),
    }
}

/// Writes `env`'s global state into `out` ([`state_len_of`] numbers).
pub fn write_state(env: &Env, out: &mut [f32]) {
    match env.observation_kind() {
        Observation::Paper => {
            let p = env.plant();
            let mut buf = vec![0.0; p.obs_len()];
            env.observe(0, &mut buf);
            out.copy_from_slice(&buf[p.obs_layout().state_range()]);
        }
        Observation::Features => env.state(out),
    }
}

/// An environment error as the Python exception the envs raise for it.
pub fn env_err(e: mhs_des::env::EnvError) -> PyErr {
    PyValueError::new_err(e.to_string())
}

/// One episode behind an AEC or parallel environment.
#[pyclass(module = "mhs_des._core")]
pub struct AecCore {
    ep: Env,
    names: Vec<Py<PyString>>,
    ones: Vec<Py<PyArray1<i8>>>,
    zeros: Vec<Py<PyArray1<i8>>>,
    rewards: Option<Py<PyDict>>,
    cum: Option<Py<PyDict>>,
    cum_v: Vec<f64>,
    dirty: bool,
}

impl AecCore {
    /// The environment (for policies).
    pub fn env_mut(&mut self) -> &mut Env {
        &mut self.ep
    }

    fn check_agent(&self, agent: usize) -> PyResult<()> {
        if agent >= self.names.len() {
            return Err(PyValueError::new_err(format!(
                "agent index {agent} out of range (0..{})",
                self.names.len()
            )));
        }
        Ok(())
    }

    fn obs_array<'py>(&self, py: Python<'py>, agent: usize) -> Bound<'py, PyArray1<f32>> {
        let n = self.ep.obs_len(agent);
        let arr = PyArray1::<f32>::zeros(py, n, false);
        // SAFETY: the array was just created here and nobody else holds it.
        let out = unsafe { arr.as_slice_mut() }.expect("fresh arrays are contiguous");
        self.ep.observe(agent, out);
        arr
    }

    fn mask_of(&self, py: Python<'_>, agent: usize) -> Py<PyArray1<i8>> {
        let live = self.ep.pending().map(|p| p.agent as usize) == Some(agent);
        if live {
            self.ones[agent].clone_ref(py)
        } else {
            self.zeros[agent].clone_ref(py)
        }
    }
}

#[pymethods]
impl AecCore {
    /// An episode of `plant` on `seed`, run to its first decision; the
    /// agents observe `observation` (`paper` or `features`).
    #[new]
    #[pyo3(signature = (plant, seed, observation = "paper"))]
    fn new(py: Python<'_>, plant: &PlantHandle, seed: u64, observation: &str) -> PyResult<AecCore> {
        let kind = observation_of(observation)?;
        let ep = Env::with_observation(Arc::clone(&plant.plant), seed, kind);
        let n = ep.n_agents();
        let names = plant
            .names
            .iter()
            .map(|s| PyString::intern(py, s).unbind())
            .collect();
        let ones = (0..n)
            .map(|a| const_mask(py, ep.mask_of(a), true))
            .collect::<PyResult<_>>()?;
        let zeros = (0..n)
            .map(|a| const_mask(py, ep.mask_of(a), false))
            .collect::<PyResult<_>>()?;
        Ok(AecCore {
            ep,
            names,
            ones,
            zeros,
            rewards: None,
            cum: None,
            cum_v: vec![0.0; n],
            dirty: false,
        })
    }

    /// What the agents observe: `paper` or `features`.
    #[getter]
    fn observation(&self) -> &'static str {
        self.ep.observation_kind().word()
    }

    /// Each agent's observation length.
    #[getter]
    fn obs_lens(&self) -> Vec<usize> {
        (0..self.ep.n_agents())
            .map(|a| self.ep.obs_len(a))
            .collect()
    }

    /// Length of the global state (`state`).
    #[getter]
    fn state_len(&self) -> usize {
        state_len_of(&self.ep)
    }

    /// Agent names (the same string objects `step` returns).
    #[getter]
    fn agent_names(&self, py: Python<'_>) -> Vec<Py<PyString>> {
        self.names.iter().map(|s| s.clone_ref(py)).collect()
    }

    /// Restarts on `seed`. `rewards` and `cumulative` are the AEC env's
    /// `rewards` and `_cumulative_rewards` dicts, which `step` keeps up to
    /// date (pass None for the parallel env). Returns the first agent to act
    /// (None if the episode has no decision at all).
    #[pyo3(signature = (seed, rewards = None, cumulative = None))]
    fn reset(
        &mut self,
        seed: u64,
        rewards: Option<Py<PyDict>>,
        cumulative: Option<Py<PyDict>>,
    ) -> Option<usize> {
        self.ep.reset(seed);
        self.rewards = rewards;
        self.cum = cumulative;
        self.cum_v.iter_mut().for_each(|x| *x = 0.0);
        self.dirty = false;
        self.ep.pending().map(|p| p.agent as usize)
    }

    /// AEC step: answers the pending decision with `action` and runs to the
    /// next one. Updates the bound reward dicts (every agent that has decided
    /// earns the throughput completed meanwhile, times 0.01; the acting
    /// agent's cumulative reward restarts from 0). Returns the next agent's
    /// name, or None when the episode is over.
    fn step(
        &mut self,
        py: Python<'_>,
        action: &Bound<'_, PyAny>,
    ) -> PyResult<Option<Py<PyString>>> {
        let a = extract_action(action)?;
        let a = self.ep.check(a).map_err(env_err)?;
        let sel = self.ep.pending().map(|p| p.agent as usize).unwrap_or(0);
        let (Some(rew), Some(cum)) = (self.rewards.as_ref(), self.cum.as_ref()) else {
            return Err(PyRuntimeError::new_err(
                "reset() was not given the reward dicts",
            ));
        };
        let (rew, cum) = (rew.bind(py), cum.bind(py));
        let d = self.ep.step(a).map_err(env_err)?;
        self.cum_v[sel] = 0.0;
        let r = reward(d);
        if d > 0 || self.dirty {
            let rf = PyFloat::new(py, r);
            for i in 0..self.names.len() {
                if self.ep.has_decided(i) {
                    rew.set_item(&self.names[i], &rf)?;
                }
            }
        }
        self.dirty = d > 0;
        for i in 0..self.names.len() {
            if self.ep.has_decided(i) && (d > 0 || i == sel) {
                self.cum_v[i] += r;
                cum.set_item(&self.names[i], self.cum_v[i])?;
            }
        }
        Ok(self
            .ep
            .pending()
            .map(|p| self.names[p.agent as usize].clone_ref(py)))
    }

    /// Parallel step: answers the pending decision with `actions[name]` (any
    /// mapping) of
    /// the agent whose event is pending and runs to the next one. Returns
    /// the parallel API's `(observations, rewards, terminations,
    /// truncations, infos)` dicts, built here in one call (every agent that
    /// has decided earns the throughput completed meanwhile, times 0.01; the
    /// others 0).
    #[allow(clippy::type_complexity)]
    fn parallel_step<'py>(
        &mut self,
        py: Python<'py>,
        actions: &Bound<'py, PyAny>,
    ) -> PyResult<(
        Bound<'py, PyDict>,
        Bound<'py, PyDict>,
        Bound<'py, PyDict>,
        Bound<'py, PyDict>,
        Bound<'py, PyDict>,
    )> {
        let Some(sel) = self.ep.pending().map(|p| p.agent as usize) else {
            return Err(PyRuntimeError::new_err("the episode is over: call reset()"));
        };
        let name = self.names[sel].bind(py);
        let action = match actions.get_item(name) {
            Ok(a) => a,
            Err(e) if e.is_instance_of::<PyKeyError>(py) => {
                return Err(PyValueError::new_err(format!(
                    "no action for {name}, the agent whose event is pending \
                     (its mask is non-zero and infos['{name}']['event'] is True)"
                )))
            }
            Err(e) => return Err(e),
        };
        let a = extract_action(&action)?;
        let d = self.ep.step(a).map_err(env_err)?;
        let r = PyFloat::new(py, reward(d));
        let zero = PyFloat::new(py, 0.0);
        let rewards = PyDict::new(py);
        for (i, n) in self.names.iter().enumerate() {
            let v = if self.ep.has_decided(i) { &r } else { &zero };
            rewards.set_item(n, v)?;
        }
        let status = self.ep.status();
        let (term, trunc) = (status == Status::Terminated, status == Status::Truncated);
        let terminations = PyDict::new(py);
        let truncations = PyDict::new(py);
        for n in &self.names {
            terminations.set_item(n, term)?;
            truncations.set_item(n, trunc)?;
        }
        let (obs, infos) = self.parallel_obs_infos(py, status != Status::Running)?;
        Ok((obs, rewards, terminations, truncations, infos))
    }

    /// The parallel API's `observations` and `infos` dicts for the current
    /// state: each agent's `{"observation", "action_mask"}` (see `observe`)
    /// and `{"event": whether its decision is pending}`, plus the episode's
    /// `"throughput"` in every info with `throughput = True` (the step that
    /// ends the episode).
    #[pyo3(signature = (throughput = false))]
    fn parallel_obs_infos<'py>(
        &self,
        py: Python<'py>,
        throughput: bool,
    ) -> PyResult<(Bound<'py, PyDict>, Bound<'py, PyDict>)> {
        let sel = self.ep.pending().map(|p| p.agent as usize);
        let k_obs = pyo3::intern!(py, "observation");
        let k_mask = pyo3::intern!(py, "action_mask");
        let k_event = pyo3::intern!(py, "event");
        let k_tp = pyo3::intern!(py, "throughput");
        let tp = throughput.then(|| self.ep.throughput());
        let obs = PyDict::new(py);
        let infos = PyDict::new(py);
        for (i, n) in self.names.iter().enumerate() {
            let o = PyDict::new(py);
            o.set_item(k_obs, self.obs_array(py, i))?;
            o.set_item(k_mask, self.mask_of(py, i))?;
            obs.set_item(n, o)?;
            let info = PyDict::new(py);
            info.set_item(k_event, sel == Some(i))?;
            if let Some(tp) = tp {
                info.set_item(k_tp, tp)?;
            }
            infos.set_item(n, info)?;
        }
        Ok((obs, infos))
    }

    /// `{"observation": float32[obs_lens[agent]], "action_mask": int8[n]}` of
    /// `agent`. The mask is all ones for the agent whose decision is
    /// pending, all zeros for every other agent (and for all once the
    /// episode is over); mask arrays are shared and read-only.
    fn observe<'py>(&self, py: Python<'py>, agent: usize) -> PyResult<Bound<'py, PyDict>> {
        self.check_agent(agent)?;
        let d = PyDict::new(py);
        d.set_item(pyo3::intern!(py, "observation"), self.obs_array(py, agent))?;
        d.set_item(pyo3::intern!(py, "action_mask"), self.mask_of(py, agent))?;
        Ok(d)
    }

    /// The global state (`state_len` numbers): with `paper` the
    /// observation without the agent id (in [0, 1]), with `features` the
    /// MAPPO critic's state (`mhs_des::env::Env::state`: that, the pallets
    /// per loop / 100, the time elapsed / the horizon, who decides,
    /// one-hot).
    fn state<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f32>> {
        let arr = PyArray1::<f32>::zeros(py, state_len_of(&self.ep), false);
        // SAFETY: the array was just created here and nobody else holds it.
        let out = unsafe { arr.as_slice_mut() }.expect("fresh arrays are contiguous");
        write_state(&self.ep, out);
        arr
    }

    /// Index of the agent whose decision is pending (None once over).
    #[getter]
    fn selected(&self) -> Option<usize> {
        self.ep.pending().map(|p| p.agent as usize)
    }

    /// `running`, `truncated` (horizon) or `terminated` (gridlock).
    #[getter]
    fn status(&self) -> &'static str {
        match self.ep.status() {
            Status::Running => "running",
            Status::Truncated => "truncated",
            Status::Terminated => "terminated",
        }
    }

    /// Throughput so far.
    #[getter]
    fn throughput(&self) -> u64 {
        self.ep.throughput()
    }

    /// Current tick (0.1 s).
    #[getter]
    fn tick(&self) -> i64 {
        self.ep.sim().now()
    }

    /// Seed of the episode.
    #[getter]
    fn seed(&self) -> u64 {
        self.ep.seed()
    }

    /// docs/semantics.md's reward of `agent` for its last decision so far.
    fn reward_since_decision(&self, agent: usize) -> PyResult<f64> {
        self.check_agent(agent)?;
        Ok(self.ep.reward_since_decision(agent))
    }

    /// The episode's KPIs as JSON (what `mhs-des run --json` prints).
    fn kpis_json(&self) -> PyResult<String> {
        serde_json::to_string(&self.ep.sim().kpis())
            .map_err(|e| PyRuntimeError::new_err(e.to_string()))
    }

    /// Whether episodes from the next reset on are recorded for
    /// `save_replay`.
    fn set_record(&mut self, on: bool) {
        self.ep.set_record(on);
    }

    /// Writes the episode so far as a replay page (docs/replay.md),
    /// atomically; `title` names the run on the page.
    fn save_replay(&self, path: std::path::PathBuf, title: &str) -> PyResult<()> {
        let rec = mhs_des::render::replay::Recording::from_env(&self.ep).ok_or_else(|| {
            PyRuntimeError::new_err(
                "this episode is not recorded: reset with options={\"record_replay\": True} first",
            )
        })?;
        mhs_des::render::replay::write_replay(self.ep.plant(), &rec, title, &path)
            .map_err(|e| pyo3::exceptions::PyOSError::new_err(format!("{}: {e}", path.display())))
    }

    /// A text summary of the plant state.
    fn render_text(&self) -> String {
        let ep = &self.ep;
        let p = &**ep.plant();
        let v = ep.view();
        let mut s = String::new();
        let status = match ep.status() {
            Status::Running => "running",
            Status::Truncated => "truncated (horizon)",
            Status::Terminated => "terminated (gridlock)",
        };
        let _ = writeln!(
            s,
            "{} seed {}  t = {:.1} s / {:.1} s  throughput {}  [{status}]",
            p.name,
            ep.seed(),
            ep.sim().now() as f64 / TICKS_PER_SECOND,
            p.horizon as f64 / TICKS_PER_SECOND,
            ep.throughput()
        );
        match ep.pending() {
            Some(pd) => {
                let _ = writeln!(
                    s,
                    "  turn: {} ({})",
                    self.names[pd.agent as usize],
                    p.agent_name(pd.agent as usize)
                );
            }
            None => {
                let _ = writeln!(s, "  turn: none");
            }
        }
        let loops: Vec<String> = p
            .loops
            .iter()
            .zip(v.loop_pallets)
            .map(|(l, n)| format!("{} {n}", l.name))
            .collect();
        let _ = writeln!(s, "  pallets per loop: {}", loops.join(", "));
        let mut obs = vec![0.0; p.obs_len()];
        ep.observe(0, &mut obs);
        let l = p.obs_layout();
        let conns: Vec<String> = (0..p.junctions.len())
            .map(|j| {
                format!(
                    "{} {:.0}%",
                    p.agent_name(p.incoming.len() + j),
                    100.0 * obs[l.connector(j)]
                )
            })
            .collect();
        if !conns.is_empty() {
            let _ = writeln!(s, "  connector load: {}", conns.join(", "));
        }
        let st: Vec<String> = (0..l.storages)
            .map(|k| {
                format!(
                    "{} {}/{}",
                    p.point_name(p.storages[k]),
                    v.in_s[k],
                    v.out_s[k]
                )
            })
            .collect();
        let _ = writeln!(s, "  storages In/Out: {}", st.join(" "));
        s
    }
}
