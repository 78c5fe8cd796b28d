//! Whole episodes under heuristics, run in Rust (the evaluator behind
//! `mhs_des.evaluate`, used by the Ray Tune example).

use crate::plantspec::PlantHandle;
use mhs_des::decision::AgentClass;
use mhs_des::decision::DispatchPolicy;
use mhs_des::registry::PolicySpec;
use pyo3::exceptions::{PyRuntimeError, PyValueError};
use pyo3::prelude::*;
use rayon::prelude::*;

fn build(plant: &PlantHandle, word: &str, class: AgentClass) -> PyResult<Box<dyn DispatchPolicy>> {
    PolicySpec::parse(word, &plant.plant)
        .and_then(|s| s.build(&plant.plant, class))
        .map_err(|e| PyValueError::new_err(e.to_string()))
}

/// The junction word actually used: as on the command line, a checkpoint
/// with junction actors given as the incoming policy also takes the
/// junctions when the junction policy is the default rule.
fn junction_word<'a>(plant: &PlantHandle, incoming: &'a str, junction: &'a str) -> &'a str {
    let takes = junction.eq_ignore_ascii_case("rule")
        && PolicySpec::parse(incoming, &plant.plant).is_ok_and(|s| s.has_junction_actors());
    if takes {
        incoming
    } else {
        junction
    }
}

fn episode_json(
    plant: &PlantHandle,
    seed: u64,
    incoming: &str,
    junction: &str,
) -> Result<String, String> {
    let junction = junction_word(plant, incoming, junction);
    let mut inc = build(plant, incoming, AgentClass::Incoming).map_err(|e| e.to_string())?;
    let mut jun = build(plant, junction, AgentClass::Junction).map_err(|e| e.to_string())?;
    let k = mhs_des::sim::episode::run_episode(&plant.plant, seed, inc.as_mut(), jun.as_mut());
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
    build(plant, incoming, AgentClass::Incoming)?;
    build(plant, junction, AgentClass::Junction)?;
    py.detach(|| episode_json(plant, seed, incoming, junction))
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
    build(plant, incoming, AgentClass::Incoming)?;
    build(plant, junction, AgentClass::Junction)?;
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
                .map(|&s| episode_json(plant, s, incoming, junction))
                .collect()
        })
    });
    out.map_err(PyRuntimeError::new_err)
}
