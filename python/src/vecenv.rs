//! Many plants stepped together: one call answers the pending decision of
//! every plant and runs each to its next decision, on Rust threads with the
//! GIL released, writing straight into numpy arrays.
//!
//! With `threads = t > 1` the plants are cut into t equal runs, one per
//! thread of a [`Gang`] (the caller's first), the same every step so that
//! each plant stays in one core's cache; a thread done early takes the last
//! chunks of another's run. No thread wake-up while steps keep coming, and
//! no waiting for a worker the OS has not scheduled.

use crate::aec::{observation_of, state_len_of, write_state};
use crate::gang::Gang;
use crate::plantspec::PlantHandle;
use mhs_des::env::{Env, Status};
use mhs_des::model::plant::Plant;
use numpy::{PyArray1, PyArray2, PyArrayMethods, PyReadonlyArray1, PyUntypedArrayMethods};
use pyo3::exceptions::{PyRuntimeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyTuple};
use std::sync::{Arc, Mutex, PoisonError};

/// The result arrays of one step (or of a chunk of it) as flat slices:
/// plant `i`'s rows start at `i * width`.
struct Out<'a> {
    obs: &'a mut [f32],
    mask: &'a mut [i8],
    agent: &'a mut [i64],
    reward: &'a mut [f32],
    terminated: &'a mut [bool],
    truncated: &'a mut [bool],
    final_reward: &'a mut [f32],
    episode_throughput: &'a mut [i64],
    seed: &'a mut [u64],
}

/// Row widths of [`Out`]: observation, mask, final rewards.
#[derive(Clone, Copy)]
struct Widths {
    obs: usize,
    mask: usize,
    agents: usize,
}

impl<'a> Out<'a> {
    /// Splits off the rows of the first `k` plants.
    fn split(self, k: usize, w: Widths) -> (Out<'a>, Out<'a>) {
        let (o0, o1) = self.obs.split_at_mut(k * w.obs);
        let (m0, m1) = self.mask.split_at_mut(k * w.mask);
        let (a0, a1) = self.agent.split_at_mut(k);
        let (r0, r1) = self.reward.split_at_mut(k);
        let (te0, te1) = self.terminated.split_at_mut(k);
        let (tr0, tr1) = self.truncated.split_at_mut(k);
        let (f0, f1) = self.final_reward.split_at_mut(k * w.agents);
        let (e0, e1) = self.episode_throughput.split_at_mut(k);
        let (s0, s1) = self.seed.split_at_mut(k);
        (
            Out {
                obs: o0,
                mask: m0,
                agent: a0,
                reward: r0,
                terminated: te0,
                truncated: tr0,
                final_reward: f0,
                episode_throughput: e0,
                seed: s0,
            },
            Out {
                obs: o1,
                mask: m1,
                agent: a1,
                reward: r1,
                terminated: te1,
                truncated: tr1,
                final_reward: f1,
                episode_throughput: e1,
                seed: s1,
            },
        )
    }

    /// Plant `i`'s row.
    fn row(&mut self, i: usize, w: Widths) -> Row<'_> {
        Row {
            obs: &mut self.obs[i * w.obs..(i + 1) * w.obs],
            mask: &mut self.mask[i * w.mask..(i + 1) * w.mask],
            agent: &mut self.agent[i],
            reward: &mut self.reward[i],
            terminated: &mut self.terminated[i],
            truncated: &mut self.truncated[i],
            final_reward: &mut self.final_reward[i * w.agents..(i + 1) * w.agents],
            episode_throughput: &mut self.episode_throughput[i],
            seed: &mut self.seed[i],
        }
    }
}

/// Per-plant outputs of one step, as mutable rows of the result arrays.
struct Row<'a> {
    obs: &'a mut [f32],
    mask: &'a mut [i8],
    agent: &'a mut i64,
    reward: &'a mut f32,
    terminated: &'a mut bool,
    truncated: &'a mut bool,
    final_reward: &'a mut [f32],
    episode_throughput: &'a mut i64,
    seed: &'a mut u64,
}

impl Row<'_> {
    /// Records that the episode of `env` ended with `status`: each agent's
    /// reward since its last decision and the episode's throughput.
    fn ended(&mut self, env: &Env, status: Status) {
        *self.terminated = status == Status::Terminated;
        *self.truncated = status == Status::Truncated;
        for (a, r) in self.final_reward.iter_mut().enumerate() {
            *r = env.reward_since_decision(a) as f32;
        }
        *self.episode_throughput = env.throughput() as i64;
    }

    /// Writes what the next decision of `env` needs: seed, agent,
    /// observation (its first `obs_len(agent)` numbers: the row is zero
    /// beyond), mask and that agent's reward since its last decision.
    fn fill(&mut self, env: &Env) {
        *self.seed = env.seed();
        match env.pending() {
            Some(pd) => {
                let a = pd.agent as usize;
                env.observe(a, &mut self.obs[..env.obs_len(a)]);
                *self.agent = a as i64;
                for (m, &ok) in self.mask.iter_mut().zip(env.mask_of(a)) {
                    *m = ok as i8;
                }
                *self.reward = env.reward_since_decision(a) as f32;
            }
            None => {
                env.observe(0, &mut self.obs[..env.obs_len(0)]);
                *self.agent = -1;
            }
        }
    }
}

/// One plant of the batch and its seed schedule.
struct Slot {
    ep: Env,
    /// Index of the plant in the batch.
    index: u64,
    /// Episodes started so far by this plant.
    episodes: u64,
}

/// The seed of plant `i`'s `k`-th episode: `base + k * n + i`.
fn seed_of(base: u64, n: u64, i: u64, k: u64) -> u64 {
    base.wrapping_add(k.wrapping_mul(n)).wrapping_add(i)
}

/// What a chunk of a step holds until a thread works on it.
type Chunk<'a> = Mutex<Option<(&'a mut [Slot], Out<'a>)>>;

/// A batch of `n` plants stepped together (the Rust side of
/// `mhs_des.VecEnv`).
#[pyclass(module = "mhs_des._core")]
pub struct VecEnv {
    plant: Arc<Plant>,
    slots: Vec<Slot>,
    /// Width of the observation rows: the longest observation.
    obs_width: usize,
    base: u64,
    /// The threads (None: one thread, the caller's).
    gang: Option<Gang>,
    max_actions: usize,
    /// No step since construction: a seedless `reset` replays the first seeds.
    fresh: bool,
    /// Each plant's pending agent after the last step (-1: none), valid
    /// while `pending_valid`: `step` checks the actions against it, as
    /// asking every engine costs a cache miss per plant in the serial part
    /// of a step (about 25 ns each at n = 256).
    pending: Vec<i64>,
    pending_valid: bool,
    /// Per agent: its action count if its mask allows every action (an
    /// action below it is legal), else 0 (ask the engine).
    all_legal: Vec<u64>,
    /// Per agent: its action count (`sample_actions`).
    n_actions: Vec<i64>,
    /// The checked actions of a step (kept to reuse the allocation).
    acts: Vec<u32>,
}

impl VecEnv {
    /// The environments, in batch order.
    pub fn envs_mut(&mut self) -> impl Iterator<Item = &mut Env> {
        // The caller may step them: forget the pending agents seen last.
        self.pending_valid = false;
        self.slots.iter_mut().map(|s| &mut s.ep)
    }

    /// Checks `actions` (one per plant) against each plant's pending
    /// decision, into `self.acts`.
    fn check(&mut self, actions: &[i64]) -> PyResult<()> {
        self.acts.clear();
        let fast = self.pending_valid.then_some(&self.pending[..]);
        for (i, (&x, slot)) in actions.iter().zip(&self.slots).enumerate() {
            if let Some(&ag) = fast.and_then(|p| p.get(i)) {
                // A negative action wraps to a huge u64 and fails here.
                if ag >= 0 && (x as u64) < self.all_legal[ag as usize] {
                    self.acts.push(x as u32);
                    continue;
                }
            }
            let a = slot
                .ep
                .check(x)
                .map_err(|e| PyValueError::new_err(format!("plant {i}: {e}")))?;
            self.acts.push(a);
        }
        Ok(())
    }

    /// Runs `f` on every plant with its row: on the gang's threads in
    /// chunks of contiguous plants, or here.
    fn for_each_row<F>(gang: Option<&mut Gang>, slots: &mut [Slot], out: Out<'_>, w: Widths, f: &F)
    where
        F: Fn(&mut Slot, &mut Row<'_>) + Sync,
    {
        let each = |slots: &mut [Slot], mut out: Out<'_>| {
            for (i, slot) in slots.iter_mut().enumerate() {
                f(slot, &mut out.row(i, w));
            }
        };
        let Some(gang) = gang else {
            return each(slots, out);
        };
        let t = gang.threads();
        let n = slots.len();
        let mut chunks: Vec<Chunk<'_>> = Vec::new();
        let mut ends = Vec::with_capacity(t);
        let (mut slots, mut out) = (slots, out);
        // Thread j's home is the j-th of t equal runs of plants, the same
        // every step (its engines stay in that core's cache), in guided
        // chunks: each takes a quarter of what is left of the run, so the
        // owner claims a few big chunks and a thread done early steals the
        // small ones at the end (a late worker: all of them).
        for j in 0..t {
            let mut left = (j + 1) * n / t - j * n / t;
            while left > 0 {
                let len = (left / 4).clamp(1, left);
                let (s0, s1) = slots.split_at_mut(len);
                let (o0, o1) = out.split(len, w);
                chunks.push(Mutex::new(Some((s0, o0))));
                slots = s1;
                out = o1;
                left -= len;
            }
            ends.push(chunks.len());
        }
        gang.run(&ends, &|k| {
            let chunk = chunks[k]
                .lock()
                .unwrap_or_else(PoisonError::into_inner)
                .take();
            if let Some((s, o)) = chunk {
                each(s, o);
            }
        });
    }

    /// Allocates the result arrays, runs `f` on every plant with its row,
    /// GIL released, and packs the arrays into the tuple `step` returns.
    fn run<'py, F>(&mut self, py: Python<'py>, f: F) -> PyResult<Bound<'py, PyTuple>>
    where
        F: Fn(&mut Slot, &mut Row<'_>) + Sync,
    {
        let n = self.slots.len();
        let na = self.plant.n_agents();
        let w = Widths {
            obs: self.obs_width,
            mask: self.max_actions,
            agents: na,
        };
        let obs = PyArray2::<f32>::zeros(py, [n, w.obs], false);
        let mask = PyArray2::<i8>::zeros(py, [n, w.mask], false);
        let agent = PyArray1::<i64>::zeros(py, n, false);
        let reward = PyArray1::<f32>::zeros(py, n, false);
        let term = PyArray1::<bool>::zeros(py, n, false);
        let trunc = PyArray1::<bool>::zeros(py, n, false);
        let fin = PyArray2::<f32>::zeros(py, [n, na], false);
        let etp = PyArray1::<i64>::zeros(py, n, false);
        let seeds = PyArray1::<u64>::zeros(py, n, false);
        {
            // SAFETY: all arrays were just created here; nobody else holds
            // them until they are returned.
            let err = || PyRuntimeError::new_err("fresh arrays are contiguous");
            let out = unsafe {
                Out {
                    obs: obs.as_slice_mut().map_err(|_| err())?,
                    mask: mask.as_slice_mut().map_err(|_| err())?,
                    agent: agent.as_slice_mut().map_err(|_| err())?,
                    reward: reward.as_slice_mut().map_err(|_| err())?,
                    terminated: term.as_slice_mut().map_err(|_| err())?,
                    truncated: trunc.as_slice_mut().map_err(|_| err())?,
                    final_reward: fin.as_slice_mut().map_err(|_| err())?,
                    episode_throughput: etp.as_slice_mut().map_err(|_| err())?,
                    seed: seeds.as_slice_mut().map_err(|_| err())?,
                }
            };
            self.pending_valid = false;
            let gang = self.gang.as_mut();
            let slots = &mut self.slots;
            py.detach(|| {
                Self::for_each_row(gang, slots, out, w, &|slot, row| {
                    *row.episode_throughput = -1;
                    f(slot, row);
                    row.fill(&slot.ep);
                })
            });
        }
        {
            let a = agent.readonly();
            self.pending.clear();
            self.pending.extend_from_slice(a.as_slice()?);
            self.pending_valid = true;
        }
        let o = PyDict::new(py);
        o.set_item(pyo3::intern!(py, "observation"), obs)?;
        o.set_item(pyo3::intern!(py, "action_mask"), mask)?;
        o.set_item(pyo3::intern!(py, "agent"), agent)?;
        let info = PyDict::new(py);
        info.set_item(pyo3::intern!(py, "final_reward"), fin)?;
        info.set_item(pyo3::intern!(py, "episode_throughput"), etp)?;
        info.set_item(pyo3::intern!(py, "seed"), seeds)?;
        let d = PyTuple::new(
            py,
            [
                o.into_any(),
                reward.into_any(),
                term.into_any(),
                trunc.into_any(),
                info.into_any(),
            ],
        )?;
        Ok(d)
    }
}

#[pymethods]
impl VecEnv {
    /// `n` plants; plant `i` plays seeds `seed + i`, `seed + n + i`, ...;
    /// `threads` Rust threads step them, the caller's included (default:
    /// all cores; 1: the caller's only); the agents observe `observation`
    /// (`paper` or `features`).
    #[new]
    #[pyo3(signature = (plant, n, seed = 0, threads = None, observation = "paper"))]
    fn new(
        plant: &PlantHandle,
        n: usize,
        seed: u64,
        threads: Option<usize>,
        observation: &str,
    ) -> PyResult<VecEnv> {
        let kind = observation_of(observation)?;
        if n == 0 {
            return Err(PyValueError::new_err("VecEnv needs at least one plant"));
        }
        if threads == Some(0) {
            return Err(PyValueError::new_err(
                "threads must be at least 1 (None: all cores), got 0",
            ));
        }
        let threads = threads
            .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |x| x.get()))
            .clamp(1, n);
        let gang = if threads > 1 {
            Some(Gang::new(threads).map_err(|e| PyRuntimeError::new_err(e.to_string()))?)
        } else {
            None
        };
        let p = Arc::clone(&plant.plant);
        let nu = n as u64;
        let slots: Vec<Slot> = (0..nu)
            .map(|i| Slot {
                ep: Env::with_observation(Arc::clone(&p), seed_of(seed, nu, i, 0), kind),
                index: i,
                episodes: 1,
            })
            .collect();
        let obs_width = slots[0].ep.max_obs_len();
        let max_actions = (0..p.n_agents())
            .map(|a| plant.actions_of(a))
            .max()
            .unwrap_or(1)
            .max(1);
        let all_legal = (0..p.n_agents())
            .map(|a| {
                let m = mhs_des::env::action_mask(&p, a);
                if m.iter().all(|&ok| ok) {
                    m.len() as u64
                } else {
                    0
                }
            })
            .collect();
        let n_actions = (0..p.n_agents())
            .map(|a| mhs_des::env::n_actions(&p, a) as i64)
            .collect();
        Ok(VecEnv {
            plant: p,
            slots,
            obs_width,
            base: seed,
            gang,
            max_actions,
            fresh: true,
            pending: Vec::with_capacity(n),
            pending_valid: false,
            all_legal,
            n_actions,
            acts: Vec::with_capacity(n),
        })
    }

    /// Number of plants.
    #[getter]
    fn num_envs(&self) -> usize {
        self.slots.len()
    }

    /// Width of the action-mask rows (the largest action count).
    #[getter]
    fn max_actions(&self) -> usize {
        self.max_actions
    }

    /// Threads stepping the plants.
    #[getter]
    fn threads(&self) -> usize {
        self.gang.as_ref().map_or(1, Gang::threads)
    }

    /// What the agents observe: `paper` or `features`.
    #[getter]
    fn observation(&self) -> &'static str {
        self.slots[0].ep.observation_kind().word()
    }

    /// Width of the observation rows (the longest observation).
    #[getter]
    fn obs_width(&self) -> usize {
        self.obs_width
    }

    /// Each agent's observation length (the first that many numbers of a
    /// row are its observation, the rest zero).
    #[getter]
    fn obs_lens(&self) -> Vec<usize> {
        let ep = &self.slots[0].ep;
        (0..ep.n_agents()).map(|a| ep.obs_len(a)).collect()
    }

    /// Length of a plant's global state (`state`).
    #[getter]
    fn state_len(&self) -> usize {
        state_len_of(&self.slots[0].ep)
    }

    /// Every plant's global state at its pending decision, (n, state_len)
    /// float32 (as the AEC env's `state()`: with `features`, who decides is
    /// `agent` of the last step's observation).
    fn state<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f32>>> {
        let w = self.state_len();
        let arr = PyArray2::<f32>::zeros(py, [self.slots.len(), w], false);
        {
            // SAFETY: the array was just created here and nobody else holds it.
            let out = unsafe { arr.as_slice_mut() }
                .map_err(|_| PyRuntimeError::new_err("fresh arrays are contiguous"))?;
            let slots = &self.slots;
            py.detach(|| {
                for (slot, row) in slots.iter().zip(out.chunks_exact_mut(w)) {
                    write_state(&slot.ep, row);
                }
            });
        }
        Ok(arr)
    }

    /// Restarts every plant: with `seed`, plant `i` plays `seed + i` (and
    /// then `seed + n + i`, ...); without, each moves on to its next seed.
    /// Returns the step tuple (see `step`), with nothing done.
    #[pyo3(signature = (seed = None))]
    fn reset<'py>(&mut self, py: Python<'py>, seed: Option<u64>) -> PyResult<Bound<'py, PyTuple>> {
        if let Some(s) = seed {
            self.base = s;
        }
        if seed.is_some() || self.fresh {
            for slot in &mut self.slots {
                slot.episodes = 0;
            }
        }
        self.fresh = false;
        let base = self.base;
        let n = self.slots.len() as u64;
        self.run(py, move |slot, _row| {
            slot.ep.reset(seed_of(base, n, slot.index, slot.episodes));
            slot.episodes += 1;
        })
    }

    /// Answers every plant's pending decision with `actions[i]` (int64, one
    /// per plant; for a junction, 0 stay / 1 cross) and runs each to its next
    /// decision. A plant whose episode ends starts its next one at once.
    /// Returns numpy arrays as `(obs, reward, terminated, truncated, info)`
    /// (what the Python `VecEnv.step` returns as is): `obs` a dict of
    /// `observation` (n, obs_width: plant i's pending agent's observation,
    /// zero beyond its `obs_lens`), `action_mask` (n, max_actions), `agent`
    /// (n,): whose turn it is; `reward` (n,): that agent's reward for its
    /// previous decision (0 at its first); `terminated`/`truncated` (n,):
    /// the episode ended in this step (gridlock / horizon); `info` a dict of
    /// `final_reward` (n, n_agents): each agent's reward since its last
    /// decision until that end, `episode_throughput` (n,): the ended
    /// episode's throughput (-1 where none ended), `seed` (n,): the seed now
    /// playing.
    fn step<'py>(
        &mut self,
        py: Python<'py>,
        actions: PyReadonlyArray1<'py, i64>,
    ) -> PyResult<Bound<'py, PyTuple>> {
        let n = self.slots.len();
        if actions.len() != n {
            return Err(PyValueError::new_err(format!(
                "expected {n} actions, got {}",
                actions.len()
            )));
        }
        self.check(actions.as_slice()?)?;
        self.fresh = false;
        let base = self.base;
        let nu = n as u64;
        let acts = std::mem::take(&mut self.acts);
        let r = self.run(py, |slot, row| {
            let i = slot.index as usize;
            // Every action was checked above (the same test `step` makes),
            // so this cannot fail; a failure would leave the plant as it was.
            let _ = slot.ep.step(acts[i]);
            let st = slot.ep.status();
            if st != Status::Running {
                row.ended(&slot.ep, st);
                slot.ep.reset(seed_of(base, nu, slot.index, slot.episodes));
                slot.episodes += 1;
            }
        });
        self.acts = acts;
        r
    }

    /// Random actions from uniform draws `u` (one per plant, in [0, 1)):
    /// `floor(u[i] * n_actions[agent[i]])`, what numpy's
    /// `(u * n_actions[agent]).astype(int64)` gives, negative agents
    /// indexing from the end as numpy does, in one call.
    fn scale_actions<'py>(
        &self,
        py: Python<'py>,
        agent: PyReadonlyArray1<'py, i64>,
        u: PyReadonlyArray1<'py, f64>,
    ) -> PyResult<Bound<'py, PyArray1<i64>>> {
        let (agent, u) = (agent.as_slice()?, u.as_slice()?);
        if agent.len() != u.len() {
            return Err(PyValueError::new_err("agent and u differ in length"));
        }
        let na = self.n_actions.len() as i64;
        let out = agent
            .iter()
            .zip(u)
            .map(|(&a, &x)| {
                let k = if a < 0 { a + na } else { a };
                match usize::try_from(k).ok().and_then(|k| self.n_actions.get(k)) {
                    Some(&m) => Ok((x * m as f64) as i64),
                    None => Err(PyValueError::new_err(format!("no agent {a}"))),
                }
            })
            .collect::<PyResult<Vec<i64>>>()?;
        Ok(PyArray1::from_vec(py, out))
    }

    fn __repr__(&self) -> String {
        format!(
            "VecEnv(plant={:?}, n={}, threads={})",
            self.plant.name,
            self.slots.len(),
            self.threads()
        )
    }
}
