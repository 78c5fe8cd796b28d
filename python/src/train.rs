//! `mhs-des train` with its episodes run by Python (`mhs_des.train`, on
//! Ray): the recipe is the CLI's own, on a thread of its own, asking for
//! episodes through a [`Remote`] runner; Python takes each [`Ask`]'s
//! tasks, runs them anywhere with [`run_task`] and tells the throughputs
//! back. The checkpoint is written by the same code as the CLI's, so it is
//! the same bytes.

use mhs_des::cli::train::{train_on, Trained, Where};
use mhs_des::cli::Command;
use mhs_des::learn::episodes::{self, Answer, Ask, Remote};
use mhs_des::model::plant::Plant;
use pyo3::exceptions::{PyRuntimeError, PyValueError};
use pyo3::prelude::*;
use std::collections::HashMap;
use std::sync::mpsc::{Receiver, RecvTimeoutError, Sender};
use std::sync::{Arc, Mutex, OnceLock};
use std::thread::JoinHandle;
use std::time::Duration;

/// What the recipe's thread ends with: the closing summary as JSON.
type Ending = Result<String, String>;

/// A `train` run whose episodes the caller runs: `ask()` for the next
/// tasks, `tell()` their throughputs, until `ask()` returns `None`; then
/// `finish()` for the summary (or the run's error).
#[pyclass(module = "mhs_des._core")]
pub struct Training {
    asks: Mutex<Receiver<Ask>>,
    answers: Option<Sender<Answer>>,
    /// Task counts of the ask not yet answered.
    pending: Option<Vec<usize>>,
    thread: Option<JoinHandle<Ending>>,
}

/// The summary of a finished search: where it wrote, what it kept, the
/// held-out comparisons.
fn summary(t: &Trained) -> Ending {
    let Trained::Search(l) = t else {
        return Err("only the search recipe runs on remote episodes".into());
    };
    let r = &l.model.meta.record;
    serde_json::to_string(&serde_json::json!({
        "out": l.model.origin,
        "episodes": l.episodes,
        "selected": r.selected,
        "selection_means": r.selection_means,
        "held_out": r.held_out,
    }))
    .map_err(|e| e.to_string())
}

#[pymethods]
impl Training {
    /// Starts `mhs-des train ARGS` (the words after `train`, checked by the
    /// CLI's own parser) with tasks of at most `seeds_per_task` seeds.
    #[new]
    #[pyo3(signature = (args, seeds_per_task = 8))]
    fn new(args: Vec<String>, seeds_per_task: usize) -> PyResult<Training> {
        let words = ["mhs-des".to_string(), "train".to_string()]
            .into_iter()
            .chain(args);
        let cli = mhs_des::cli::try_parse_from(words)
            .map_err(|e| PyValueError::new_err(e.render().to_string()))?;
        let Command::Train(a) = cli.command else {
            return Err(PyValueError::new_err("not a train command line"));
        };
        let (remote, driver) = Remote::new(seeds_per_task);
        let thread = std::thread::Builder::new()
            .name("mhs-des-train".into())
            .spawn(move || {
                let t = train_on(&a, Where::On(&remote)).map_err(|e| format!("{e:#}"))?;
                summary(&t)
            })
            .map_err(|e| PyRuntimeError::new_err(e.to_string()))?;
        Ok(Training {
            asks: Mutex::new(driver.asks),
            answers: Some(driver.answers),
            pending: None,
            thread: Some(thread),
        })
    }

    /// The next batch: `(plants, tasks)`, `plants` the `(number, layout
    /// JSON)` of plants first named here, `tasks` the `(plant number, task
    /// JSON)` to run with `run_task`; `None` when the recipe has ended. The
    /// GIL is released while the recipe works; Ctrl-C interrupts the wait.
    #[allow(clippy::type_complexity)]
    fn ask(
        &mut self,
        py: Python<'_>,
    ) -> PyResult<Option<(Vec<(u32, String)>, Vec<(u32, String)>)>> {
        if self.pending.is_some() {
            return Err(PyRuntimeError::new_err(
                "tell() the last ask's answers first",
            ));
        }
        let asks = &self.asks;
        let wait = || {
            let rx = asks.lock().unwrap_or_else(|e| e.into_inner());
            rx.recv_timeout(Duration::from_millis(100))
        };
        loop {
            match py.detach(wait) {
                Ok(ask) => {
                    self.pending = Some(ask.tasks.iter().map(|t| t.seeds.len()).collect());
                    let tasks = ask.tasks.iter().map(|t| (t.plant, t.to_json())).collect();
                    return Ok(Some((ask.plants, tasks)));
                }
                Err(RecvTimeoutError::Timeout) => py.check_signals()?,
                Err(RecvTimeoutError::Disconnected) => return Ok(None),
            }
        }
    }

    /// The throughputs of the last ask's tasks, one list per task in order.
    fn tell(&mut self, results: Vec<Vec<u64>>) -> PyResult<()> {
        let Some(sizes) = self.pending.take() else {
            return Err(PyRuntimeError::new_err("tell() without an ask()"));
        };
        let fits =
            results.len() == sizes.len() && results.iter().zip(&sizes).all(|(r, &n)| r.len() == n);
        if !fits {
            self.pending = Some(sizes);
            return Err(PyValueError::new_err(
                "tell(): one list of throughputs per task, one per seed of the task",
            ));
        }
        self.send(Ok(results))
    }

    /// Stops the run without a checkpoint (its progress log stays, for
    /// `resume=True`): the pending ask is answered with `why`.
    fn abort(&mut self, why: String) -> PyResult<()> {
        if self.pending.take().is_some() {
            self.send(Err(why))?;
        }
        self.answers = None;
        Ok(())
    }

    /// Waits for the recipe's thread: the summary as JSON, or its error.
    fn finish(&mut self, py: Python<'_>) -> PyResult<String> {
        self.answers = None;
        let Some(t) = self.thread.take() else {
            return Err(PyRuntimeError::new_err("finish() was called already"));
        };
        py.detach(|| t.join())
            .map_err(|_| PyRuntimeError::new_err("the training thread panicked"))?
            .map_err(PyRuntimeError::new_err)
    }
}

impl Training {
    fn send(&self, a: Answer) -> PyResult<()> {
        let Some(tx) = &self.answers else {
            return Err(PyRuntimeError::new_err("the run was aborted"));
        };
        // A recipe that has stopped (an error) says why in finish().
        let _ = tx.send(a);
        Ok(())
    }
}

/// Plants a worker has built, by their layout JSON: every task of a run
/// names one of a few plants, built once per worker process.
fn plant(layout_json: &str) -> Result<Arc<Plant>, String> {
    static BUILT: OnceLock<Mutex<HashMap<String, Arc<Plant>>>> = OnceLock::new();
    let built = BUILT.get_or_init(Default::default);
    if let Some(p) = built
        .lock()
        .unwrap_or_else(|e| e.into_inner())
        .get(layout_json)
    {
        return Ok(p.clone());
    }
    let p = Arc::new(episodes::plant_of_json(layout_json).map_err(|e| e.to_string())?);
    built
        .lock()
        .unwrap_or_else(|e| e.into_inner())
        .insert(layout_json.to_string(), p.clone());
    Ok(p)
}

/// Runs one task of an `ask()` on the plant of `layout_json`: the
/// throughput on each of its seeds, in order (on this thread, GIL
/// released). What a Ray worker calls.
#[pyfunction]
pub fn run_task(py: Python<'_>, layout_json: &str, task_json: &str) -> PyResult<Vec<u64>> {
    py.detach(|| {
        let p = plant(layout_json)?;
        episodes::run_task(&p, task_json).map_err(|e| e.to_string())
    })
    .map_err(PyRuntimeError::new_err)
}
