//! Whole episodes under heuristics, run in Rust (the evaluator behind
//! `mhs_des.evaluate`, used by the Ray Tune example).

use crate::plantspec::PlantHandle;
use mhs_des::decision::AgentClass;
use mhs_des::registry::{resolve, Options, PolicySpec};
use pyo3::exceptions::{PyRuntimeError, PyUserWarning, PyValueError};
use pyo3::prelude::*;
use rayon::prelude::*;

/// The incoming and junction policies of `incoming` / `junction`, paired
/// and checked against the plant by [`mhs_des::registry::resolve`] once per
/// call (a checkpoint file is read here, not once per episode), as on the
/// command line; its notes (an untuned plant, ...) become Python warnings.
fn specs(
    py: Python<'_>,
    plant: &PlantHandle,
    incoming: &str,
    junction: &str,
) -> PyResult<(PolicySpec, PolicySpec)> {
    let pair = resolve(incoming, junction, &plant.plant, Options::default())
        .map_err(|e| PyValueError::new_err(e.to_string()))?;
    for note in &pair.notes {
        let msg = std::ffi::CString::new(note.as_str()).unwrap_or_default();
        PyErr::warn(py, &py.get_type::<PyUserWarning>(), &msg, 1)?;
    }
    Ok((pair.incoming, pair.junction))
}

fn episode_json(
    plant: &PlantHandle,
    seed: u64,
    inc: &PolicySpec,
    jun: &PolicySpec,
) -> Result<String, String> {
    let mut i = inc
        .build(&plant.plant, AgentClass::Incoming)
        .map_err(|e| e.to_string())?;
    let mut j = jun
        .build(&plant.plant, AgentClass::Junction)
        .map_err(|e| e.to_string())?;
    let k = mhs_des::sim::episode::run_episode(&plant.plant, seed, i.as_mut(), j.as_mut());
    serde_json::to_string(&k).map_err(|e| e.to_string())
}

/// One episode on `seed` under `incoming` / `junction` (words as for
/// `mhs-des run --policy/--junction`); returns the KPIs as JSON.
#[pyfunction]
#[pyo3(signature = (plant, seed = 0, incoming = "high", junction = "rule"))]
pub fn run_episode(
    py: Python<'_>,
    plant: &PlantHandle,
    seed: u64,
    incoming: &str,
    junction: &str,
) -> PyResult<String> {
    let (inc, jun) = specs(py, plant, incoming, junction)?;
    py.detach(|| episode_json(plant, seed, &inc, &jun))
        .map_err(PyRuntimeError::new_err)
}

/// Episodes on every seed of `seeds`, in parallel on `threads` Rust threads
/// (default: all cores) with the GIL released; KPIs as JSON, in seed order.
#[pyfunction]
#[pyo3(signature = (plant, seeds, incoming = "high", junction = "rule", threads = None))]
pub fn evaluate(
    py: Python<'_>,
    plant: &PlantHandle,
    seeds: Vec<u64>,
    incoming: &str,
    junction: &str,
    threads: Option<usize>,
) -> PyResult<Vec<String>> {
    let (inc, jun) = specs(py, plant, incoming, junction)?;
    let threads = threads
        .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |x| x.get()))
        .max(1);
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .map_err(|e| PyRuntimeError::new_err(e.to_string()))?;
    let out: Result<Vec<String>, String> = py.detach(|| {
        pool.install(|| {
            seeds
                .par_iter()
                .map(|&s| episode_json(plant, s, &inc, &jun))
                .collect()
        })
    });
    out.map_err(PyRuntimeError::new_err)
}
