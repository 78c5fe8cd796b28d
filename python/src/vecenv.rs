//! Many plants stepped together: one call answers the pending decision of
//! every plant and runs each to its next decision, on Rust threads with the
//! GIL released, writing straight into numpy arrays.

use crate::plantspec::PlantHandle;
use mhs_des::env::{Env, Status};
use mhs_des::model::plant::Plant;
use numpy::{PyArray1, PyArray2, PyArrayMethods, PyReadonlyArray1, PyUntypedArrayMethods};
use pyo3::exceptions::{PyRuntimeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use rayon::prelude::*;
use std::sync::Arc;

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

/// A batch of `n` plants stepped together (the Rust side of
/// `mhs_des.VecEnv`).
#[pyclass(module = "mhs_des._core")]
pub struct VecEnv {
    plant: Arc<Plant>,
    slots: Vec<Slot>,
    base: u64,
    pool: Option<rayon::ThreadPool>,
    max_actions: usize,
    /// No step since construction: a seedless `reset` replays the first seeds.
    fresh: bool,
}

impl VecEnv {
    /// The environments, in batch order.
    pub fn envs_mut(&mut self) -> impl Iterator<Item = &mut Env> {
        self.slots.iter_mut().map(|s| &mut s.ep)
    }

    fn fill(&self, slot: &Slot, row: Row<'_>) {
        let ep = &slot.ep;
        *row.seed = ep.seed();
        match ep.pending() {
            Some(pd) => {
                let a = pd.agent as usize;
                ep.observe(a, row.obs);
                *row.agent = a as i64;
                for (m, &ok) in row.mask.iter_mut().zip(ep.mask_of(a)) {
                    *m = ok as i8;
                }
                *row.reward = ep.reward_since_decision(a) as f32;
            }
            None => {
                ep.observe(0, row.obs);
                *row.agent = -1;
            }
        }
    }

    /// Runs `f` over (slot, row) pairs, in parallel when a pool exists.
    fn for_each_row<'a, F>(
        pool: Option<&rayon::ThreadPool>,
        slots: &mut [Slot],
        rows: Vec<Row<'a>>,
        f: F,
    ) where
        F: Fn(&mut Slot, Row<'a>) + Sync + Send,
    {
        match pool {
            Some(pool) if slots.len() > 1 => {
                let min = (slots.len() / (4 * pool.current_num_threads())).max(1);
                pool.install(|| {
                    slots
                        .par_iter_mut()
                        .zip(rows.into_par_iter())
                        .with_min_len(min)
                        .for_each(|(s, r)| f(s, r))
                })
            }
            _ => slots.iter_mut().zip(rows).for_each(|(s, r)| f(s, r)),
        }
    }

    /// Allocates the result arrays, runs `f` on every plant with its row,
    /// GIL released, and packs the arrays into Python objects.
    fn run<'py, F>(&mut self, py: Python<'py>, f: F) -> PyResult<Bound<'py, PyDict>>
    where
        F: Fn(&mut Slot) -> (Option<Status>, Vec<f32>, i64) + Sync + Send,
    {
        let n = self.slots.len();
        let na = self.plant.n_agents();
        let l = self.plant.obs_len();
        let w = self.max_actions;
        let obs = PyArray2::<f32>::zeros(py, [n, l], false);
        let mask = PyArray2::<i8>::zeros(py, [n, w], false);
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
            let (o, m, a, r, te, tr, fi, et, se) = unsafe {
                (
                    obs.as_slice_mut().map_err(|_| err())?,
                    mask.as_slice_mut().map_err(|_| err())?,
                    agent.as_slice_mut().map_err(|_| err())?,
                    reward.as_slice_mut().map_err(|_| err())?,
                    term.as_slice_mut().map_err(|_| err())?,
                    trunc.as_slice_mut().map_err(|_| err())?,
                    fin.as_slice_mut().map_err(|_| err())?,
                    etp.as_slice_mut().map_err(|_| err())?,
                    seeds.as_slice_mut().map_err(|_| err())?,
                )
            };
            let rows: Vec<Row<'_>> = o
                .chunks_mut(l)
                .zip(m.chunks_mut(w))
                .zip(a.iter_mut())
                .zip(r.iter_mut())
                .zip(te.iter_mut())
                .zip(tr.iter_mut())
                .zip(fi.chunks_mut(na.max(1)))
                .zip(et.iter_mut())
                .zip(se.iter_mut())
                .map(
                    |(
                        (
                            (
                                (((((obs, mask), agent), reward), terminated), truncated),
                                final_reward,
                            ),
                            episode_throughput,
                        ),
                        seed,
                    )| Row {
                        obs,
                        mask,
                        agent,
                        reward,
                        terminated,
                        truncated,
                        final_reward,
                        episode_throughput,
                        seed,
                    },
                )
                .collect();
            let mut slots = std::mem::take(&mut self.slots);
            let this = &*self;
            py.detach(|| {
                Self::for_each_row(this.pool.as_ref(), &mut slots, rows, |slot, row| {
                    *row.episode_throughput = -1;
                    let (done, finals, tp) = f(slot);
                    if let Some(st) = done {
                        *row.terminated = st == Status::Terminated;
                        *row.truncated = st == Status::Truncated;
                        row.final_reward.copy_from_slice(&finals);
                        *row.episode_throughput = tp;
                    }
                    this.fill(slot, row);
                })
            });
            self.slots = slots;
        }
        let d = PyDict::new(py);
        let o = PyDict::new(py);
        o.set_item("observation", obs)?;
        o.set_item("action_mask", mask)?;
        o.set_item("agent", agent)?;
        d.set_item("obs", o)?;
        d.set_item("reward", reward)?;
        d.set_item("terminated", term)?;
        d.set_item("truncated", trunc)?;
        d.set_item("final_reward", fin)?;
        d.set_item("episode_throughput", etp)?;
        d.set_item("seed", seeds)?;
        Ok(d)
    }
}

#[pymethods]
impl VecEnv {
    /// `n` plants; plant `i` plays seeds `seed + i`, `seed + n + i`, ...;
    /// `threads` Rust threads step them (default: all cores, 1 = no pool).
    #[new]
    #[pyo3(signature = (plant, n, seed = 0, threads = None))]
    fn new(plant: &PlantHandle, n: usize, seed: u64, threads: Option<usize>) -> PyResult<VecEnv> {
        if n == 0 {
            return Err(PyValueError::new_err("VecEnv needs at least one plant"));
        }
        let threads = threads
            .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |x| x.get()))
            .clamp(1, n);
        let pool = if threads > 1 {
            Some(
                rayon::ThreadPoolBuilder::new()
                    .num_threads(threads)
                    .thread_name(|i| format!("mhs-vecenv-{i}"))
                    .build()
                    .map_err(|e| PyRuntimeError::new_err(e.to_string()))?,
            )
        } else {
            None
        };
        let p = Arc::clone(&plant.plant);
        let nu = n as u64;
        let slots = (0..nu)
            .map(|i| Slot {
                ep: Env::new(Arc::clone(&p), seed_of(seed, nu, i, 0)),
                index: i,
                episodes: 1,
            })
            .collect();
        let max_actions = (0..p.n_agents())
            .map(|a| plant.actions_of(a))
            .max()
            .unwrap_or(1)
            .max(1);
        Ok(VecEnv {
            plant: p,
            slots,
            base: seed,
            pool,
            max_actions,
            fresh: true,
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
        self.pool.as_ref().map_or(1, |p| p.current_num_threads())
    }

    /// Restarts every plant: with `seed`, plant `i` plays `seed + i` (and
    /// then `seed + n + i`, ...); without, each moves on to its next seed.
    /// Returns the step dict (see `step`), with nothing done.
    #[pyo3(signature = (seed = None))]
    fn reset<'py>(&mut self, py: Python<'py>, seed: Option<u64>) -> PyResult<Bound<'py, PyDict>> {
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
        let na = self.plant.n_agents();
        self.run(py, move |slot| {
            slot.ep.reset(seed_of(base, n, slot.index, slot.episodes));
            slot.episodes += 1;
            (None, vec![0.0; na], 0)
        })
    }

    /// Answers every plant's pending decision with `actions[i]` (int64, one
    /// per plant; for a junction, 0 stay / 1 cross) and runs each to its next
    /// decision. A plant whose episode ends starts its next one at once.
    /// Returns a dict of numpy arrays: `obs` (`observation` (n, obs_len),
    /// `action_mask` (n, max_actions), `agent` (n,): whose turn it is),
    /// `reward` (n,): that agent's reward for its previous decision (0 at its
    /// first), `terminated`/`truncated` (n,): the episode ended in this step
    /// (gridlock / horizon), `final_reward` (n, n_agents): each agent's
    /// reward since its last decision until that end, `episode_throughput`
    /// (n,): the ended episode's throughput (-1 where none ended), `seed`
    /// (n,): the seed now playing.
    fn step<'py>(
        &mut self,
        py: Python<'py>,
        actions: PyReadonlyArray1<'py, i64>,
    ) -> PyResult<Bound<'py, PyDict>> {
        let n = self.slots.len();
        if actions.len() != n {
            return Err(PyValueError::new_err(format!(
                "expected {n} actions, got {}",
                actions.len()
            )));
        }
        let acts: Vec<u32> = {
            let a = actions.as_slice()?;
            let mut out = Vec::with_capacity(n);
            for (i, (&x, slot)) in a.iter().zip(&self.slots).enumerate() {
                out.push(
                    slot.ep
                        .check(x)
                        .map_err(|e| PyValueError::new_err(format!("plant {i}: {e}")))?,
                );
            }
            out
        };
        self.fresh = false;
        let base = self.base;
        let nu = n as u64;
        let na = self.plant.n_agents();
        self.run(py, move |slot| {
            let i = slot.index as usize;
            // Every action was checked above (the same test `step` makes),
            // so this cannot fail; a failure would leave the plant as it was.
            let _ = slot.ep.step(acts[i]);
            let st = slot.ep.status();
            if st == Status::Running {
                return (None, Vec::new(), 0);
            }
            let finals: Vec<f32> = (0..na)
                .map(|a| slot.ep.reward_since_decision(a) as f32)
                .collect();
            let tp = slot.ep.throughput() as i64;
            slot.ep.reset(seed_of(base, nu, slot.index, slot.episodes));
            slot.episodes += 1;
            (Some(st), finals, tp)
        })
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
