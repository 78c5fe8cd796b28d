//! Loading a plant from Python: a layout name or file, an optional episode
//! length, and layout overrides addressed by field paths.

use mhs_des::decision::AgentClass;
use mhs_des::model::layout::{Layout, LayoutError};
use mhs_des::model::params::{paths_help, Param};
use mhs_des::model::plant::Plant;
use pyo3::exceptions::{PyTypeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{PyBool, PyDict, PyString};
use std::path::Path;
use std::sync::Arc;

/// Reads one override value from Python: a number (ints and floats; bools
/// and strings are refused, since every parameter path names a number).
fn to_number(v: &Bound<'_, PyAny>, path: &str) -> PyResult<f64> {
    if v.is_instance_of::<PyBool>() || v.is_instance_of::<PyString>() || v.is_none() {
        return Err(PyValueError::new_err(format!(
            "override \"{path}\": expected a number"
        )));
    }
    v.extract::<f64>()
        .map_err(|_| PyValueError::new_err(format!("override \"{path}\": expected a number")))
}

/// Applies `(path, value)` overrides to a layout, with the parameter paths
/// of `mhs-des sweep --set` (see `mhs_des::model::params`).
pub fn apply_overrides(layout: &Layout, overrides: &[(String, f64)]) -> Result<Layout, String> {
    let mut out = layout.clone();
    let mut scales = Vec::new();
    for (path, v) in overrides {
        let p = Param::parse(path, layout)
            .map_err(|e| format!("override {e}; valid parameters:\n{}", paths_help()))?;
        p.check_value(*v)
            .map_err(|why| format!("override \"{path}\" {why}"))?;
        // Scales multiply whatever the other overrides left, as in a sweep.
        if p.is_scale() {
            scales.push((p, *v));
        } else {
            p.apply(&mut out, *v);
        }
    }
    for (p, v) in scales {
        p.apply(&mut out, v);
    }
    Ok(out)
}

/// A layout word that is not a file: `three_loop` or `tiny`.
fn built_in(layout: &str) -> Option<Layout> {
    match layout {
        "three_loop" => Some(Layout::three_loop()),
        "tiny" => Some(Layout::tiny()),
        _ => None,
    }
}

/// Loads and compiles a plant (pure Rust; errors as text) from a layout
/// word: `three_loop`, `tiny`, or a RON file (a packaged layout is a file
/// the Python side found; `packaged` as for [`load_plant`]). Files go
/// through [`Plant::load_with`], the command line's loader, so their
/// problems name their lines here too.
pub fn build_plant(
    layout: &str,
    hours: Option<f64>,
    overrides: &[(String, f64)],
    packaged: bool,
) -> Result<Plant, String> {
    if let Some(h) = hours {
        if !(h.is_finite() && h > 0.0) {
            return Err(format!("hours must be > 0 (got {h})"));
        }
    }
    let change = |mut l: Layout| -> Result<Layout, String> {
        if let Some(h) = hours {
            l.horizon_s = h * 3600.0;
        }
        apply_overrides(&l, overrides)
    };
    if let Some(l) = built_in(layout) {
        return Plant::compile(change(l)?, layout).map_err(|e| e.to_string());
    }
    if !Path::new(layout).exists() {
        return Err(format!(
            "unknown layout \"{layout}\": use three_loop, tiny, a packaged layout name, or a .ron file"
        ));
    }
    // A file's plant finds its tuned constants from where the file lies
    // (made absolute: Python may change folders before a policy is built);
    // the packaged layouts take the built-in constants.
    let plant = Plant::load_with(Path::new(layout), |l| change(l).map_err(LoadError::Change))
        .map_err(|e| e.to_string())?;
    let read = match packaged {
        true => None,
        false => Some(std::path::absolute(layout).map_err(|e| format!("{layout}: {e}"))?),
    };
    Ok(plant.with_layout_file(read.as_deref()))
}

/// Why [`build_plant`] could not load a file: the layout, or a change the
/// caller asked for (its message as it is).
enum LoadError {
    Layout(LayoutError),
    Change(String),
}

impl From<LayoutError> for LoadError {
    fn from(e: LayoutError) -> LoadError {
        LoadError::Layout(e)
    }
}

impl std::fmt::Display for LoadError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            LoadError::Layout(e) => e.fmt(f),
            LoadError::Change(m) => f.write_str(m),
        }
    }
}

/// Reads an overrides dict from Python.
pub fn overrides_from(d: Option<&Bound<'_, PyDict>>) -> PyResult<Vec<(String, f64)>> {
    let mut out = Vec::new();
    if let Some(d) = d {
        for (k, v) in d.iter() {
            let k: String = k
                .extract()
                .map_err(|_| PyTypeError::new_err("override keys must be strings"))?;
            let x = to_number(&v, &k)?;
            out.push((k, x));
        }
    }
    Ok(out)
}

/// A compiled plant, shared (read-only) by environments.
#[pyclass(module = "mhs_des._core", frozen)]
pub struct PlantHandle {
    /// The plant.
    pub plant: Arc<Plant>,
    /// PettingZoo agent names: `incoming_0..`, then `junction_0..`.
    pub names: Vec<String>,
}

impl PlantHandle {
    /// Wraps a compiled plant.
    pub fn new(plant: Plant) -> PlantHandle {
        let n_in = plant.incoming.len();
        let names = (0..plant.n_agents())
            .map(|a| {
                if a < n_in {
                    format!("incoming_{a}")
                } else {
                    format!("junction_{}", a - n_in)
                }
            })
            .collect();
        PlantHandle {
            plant: Arc::new(plant),
            names,
        }
    }

    /// Class of agent `a`.
    pub fn class_of(&self, a: usize) -> AgentClass {
        if a < self.plant.incoming.len() {
            AgentClass::Incoming
        } else {
            AgentClass::Junction
        }
    }

    /// Number of actions of agent `a`.
    pub fn actions_of(&self, a: usize) -> usize {
        mhs_des::env::n_actions(&self.plant, a)
    }
}

#[pymethods]
impl PlantHandle {
    /// Layout name.
    #[getter]
    fn name(&self) -> String {
        self.plant.name.clone()
    }

    /// Number of agents (incoming points, then junctions).
    #[getter]
    fn n_agents(&self) -> usize {
        self.plant.n_agents()
    }

    /// Number of incoming agents.
    #[getter]
    fn n_incoming(&self) -> usize {
        self.plant.incoming.len()
    }

    /// Number of junction agents.
    #[getter]
    fn n_junctions(&self) -> usize {
        self.plant.junctions.len()
    }

    /// Number of storage points (the incoming agents' actions).
    #[getter]
    fn n_storages(&self) -> usize {
        self.plant.storages.len()
    }

    /// Number of loops.
    #[getter]
    fn n_loops(&self) -> usize {
        self.plant.loops.len()
    }

    /// Length of the paper's observation (every agent's with
    /// `observation="paper"`).
    #[getter]
    fn obs_len(&self) -> usize {
        self.plant.obs_len()
    }

    /// Episode length in ticks of 0.1 s.
    #[getter]
    fn horizon(&self) -> i64 {
        self.plant.horizon
    }

    /// Pallets in the plant.
    #[getter]
    fn pallets(&self) -> u32 {
        self.plant.pallets
    }

    /// PettingZoo agent names.
    #[getter]
    fn agent_names(&self) -> Vec<String> {
        self.names.clone()
    }

    /// The plant's node name of each agent (`I1`, `J12`, ...).
    #[getter]
    fn agent_nodes(&self) -> Vec<String> {
        (0..self.plant.n_agents())
            .map(|a| self.plant.agent_name(a).to_string())
            .collect()
    }

    /// Number of actions of each agent.
    #[getter]
    fn n_actions(&self) -> Vec<usize> {
        (0..self.plant.n_agents())
            .map(|a| self.actions_of(a))
            .collect()
    }

    /// Storage point names (the meaning of an incoming agent's action).
    #[getter]
    fn storage_names(&self) -> Vec<String> {
        self.plant
            .storages
            .iter()
            .map(|&p| self.plant.point_name(p).to_string())
            .collect()
    }

    /// Counts, capacities and travel times, as `mhs-des layout check` prints.
    fn summary(&self) -> String {
        self.plant.summary()
    }

    /// The layout (after overrides) as RON.
    fn layout_ron(&self) -> String {
        self.plant.layout.to_ron()
    }

    fn __repr__(&self) -> String {
        format!(
            "PlantHandle(name={:?}, agents={}, storages={}, horizon={})",
            self.plant.name,
            self.plant.n_agents(),
            self.plant.storages.len(),
            self.plant.horizon
        )
    }
}

/// Loads a plant: `layout` is `three_loop`, `tiny` or a RON file; `hours`
/// replaces the episode length; `overrides` maps parameter paths, the same
/// as `mhs-des sweep --set` takes (`pallets`, `connector.cap`,
/// `connector[J12].cap`, `node[S1].buffer`, `loop[L1].length`), to numbers.
/// `packaged`: the file is a layout shipped in the package, taken by name,
/// whose tuned constants are the built-in ones (none are looked for beside
/// it).
#[pyfunction]
#[pyo3(signature = (layout = "three_loop", hours = None, overrides = None, packaged = false))]
pub fn load_plant(
    layout: &str,
    hours: Option<f64>,
    overrides: Option<&Bound<'_, PyDict>>,
    packaged: bool,
) -> PyResult<PlantHandle> {
    let ov = overrides_from(overrides)?;
    build_plant(layout, hours, &ov, packaged)
        .map(PlantHandle::new)
        .map_err(PyValueError::new_err)
}
