//! Python bindings of mhs-des (the `mhs_des._core` extension module).
//!
//! The simulation state lives in Rust: [`aec::AecCore`] drives one episode
//! for the PettingZoo AEC and parallel environments written in Python
//! (`python/mhs_des/_env.py`), [`vecenv::VecEnv`] steps many plants at once on Rust
//! threads with the GIL released, [`policy::Policy`] exposes the heuristics,
//! [`eval::evaluate`] runs whole episodes for sweeps, and [`train::Training`]
//! runs `mhs-des train` with its episodes handed to Python (Ray). Observations and
//! action masks are written straight into numpy arrays.
//!
//! Everything here is a thin layer over the root crate: every environment
//! wraps [`mhs_des::env::Env`], the same one the trainer uses (rewards,
//! masks, turns), and plant loading is in [`plantspec`].

pub mod aec;
pub mod eval;
mod gang;
pub mod plantspec;
pub mod policy;
pub mod train;
pub mod vecenv;

use pyo3::prelude::*;

/// The extension module `mhs_des._core`.
#[pymodule]
#[pyo3(name = "_core")]
fn core_module(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("REWARD_SCALE", mhs_des::env::REWARD_SCALE)?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    m.add_class::<plantspec::PlantHandle>()?;
    m.add_class::<aec::AecCore>()?;
    m.add_class::<vecenv::VecEnv>()?;
    m.add_class::<policy::Policy>()?;
    m.add_class::<train::Training>()?;
    m.add_function(wrap_pyfunction!(train::run_task, m)?)?;
    m.add_function(wrap_pyfunction!(plantspec::load_plant, m)?)?;
    m.add_function(wrap_pyfunction!(eval::evaluate, m)?)?;
    m.add_function(wrap_pyfunction!(eval::run_episode, m)?)?;
    Ok(())
}
