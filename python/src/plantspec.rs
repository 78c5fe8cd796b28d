//! Loading a plant from Python: a layout name or file, an optional episode
//! length, and layout overrides addressed by field paths.

use mhs_des::decision::AgentClass;
use mhs_des::model::layout::Layout;
use mhs_des::model::plant::Plant;
use pyo3::exceptions::{PyTypeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{PyBool, PyDict, PyFloat, PyInt, PyString};
use serde_json::Value;
use std::path::Path;
use std::sync::Arc;

/// One step of an override path.
#[derive(Debug, Clone, PartialEq)]
enum Step {
    /// A field of a struct.
    Key(String),
    /// An element of a list by position.
    Index(usize),
    /// An element of a list by its `name` (or, for connectors, `from`).
    Named(String),
    /// Every element of a list.
    All,
}

/// Parses `connectors[*].cap`, `loops[0].nodes[S1].buffer`, `pallets`.
fn parse_path(path: &str) -> Result<Vec<Step>, String> {
    let mut steps = Vec::new();
    if path.is_empty() {
        return Err("empty override path".into());
    }
    for part in path.split('.') {
        let (key, mut rest) = match part.find('[') {
            Some(i) => (&part[..i], &part[i..]),
            None => (part, ""),
        };
        if key.is_empty() {
            return Err(format!("override path \"{path}\": empty field name"));
        }
        steps.push(Step::Key(key.to_string()));
        while !rest.is_empty() {
            let close = rest
                .find(']')
                .filter(|_| rest.starts_with('['))
                .ok_or_else(|| format!("override path \"{path}\": malformed brackets"))?;
            let inner = &rest[1..close];
            steps.push(if inner == "*" {
                Step::All
            } else if let Ok(i) = inner.parse::<usize>() {
                Step::Index(i)
            } else if !inner.is_empty() {
                Step::Named(inner.to_string())
            } else {
                return Err(format!("override path \"{path}\": empty brackets"));
            });
            rest = &rest[close + 1..];
        }
    }
    Ok(steps)
}

fn element_named<'a>(v: &'a mut [Value], name: &str) -> Option<&'a mut Value> {
    v.iter_mut().find(|e| {
        e.get("name").and_then(Value::as_str) == Some(name)
            || e.get("from").and_then(Value::as_str) == Some(name)
    })
}

/// Sets every place `steps` addresses in `doc` to `new`; returns how many.
fn set_path(doc: &mut Value, steps: &[Step], new: &Value, path: &str) -> Result<usize, String> {
    let Some((first, rest)) = steps.split_first() else {
        *doc = new.clone();
        return Ok(1);
    };
    match (first, doc) {
        (Step::Key(k), Value::Object(map)) => {
            let known: Vec<String> = map.keys().cloned().collect();
            match map.get_mut(k) {
                Some(child) => set_path(child, rest, new, path),
                None => Err(format!(
                    "override path \"{path}\": no field \"{k}\" here (fields: {})",
                    known.join(", ")
                )),
            }
        }
        (Step::Index(i), Value::Array(items)) => {
            let n = items.len();
            match items.get_mut(*i) {
                Some(child) => set_path(child, rest, new, path),
                None => Err(format!(
                    "override path \"{path}\": index {i} out of range (0..{n})"
                )),
            }
        }
        (Step::Named(name), Value::Array(items)) => match element_named(items, name) {
            Some(child) => set_path(child, rest, new, path),
            None => Err(format!(
                "override path \"{path}\": no element named \"{name}\""
            )),
        },
        (Step::All, Value::Array(items)) => {
            let mut n = 0;
            for child in items.iter_mut() {
                n += set_path(child, rest, new, path)?;
            }
            Ok(n)
        }
        (Step::Key(k), _) => Err(format!(
            "override path \"{path}\": \"{k}\" is not a field of a struct"
        )),
        (_, _) => Err(format!(
            "override path \"{path}\": brackets used on something that is not a list"
        )),
    }
}

/// Converts a Python override value to JSON.
fn to_json(v: &Bound<'_, PyAny>, path: &str) -> PyResult<Value> {
    if v.is_none() {
        return Ok(Value::Null);
    }
    if v.is_instance_of::<PyBool>() {
        return Ok(Value::Bool(v.extract::<bool>()?));
    }
    if v.is_instance_of::<PyInt>() || (v.hasattr("__index__")? && !v.is_instance_of::<PyFloat>()) {
        let i: i64 = v.extract().map_err(|_| {
            PyValueError::new_err(format!("override \"{path}\": integer out of range"))
        })?;
        return Ok(Value::from(i));
    }
    if let Ok(f) = v.extract::<f64>() {
        return serde_json::Number::from_f64(f)
            .map(Value::Number)
            .ok_or_else(|| {
                PyValueError::new_err(format!("override \"{path}\": {f} is not finite"))
            });
    }
    if v.is_instance_of::<PyString>() {
        return Ok(Value::String(v.extract::<String>()?));
    }
    Err(PyTypeError::new_err(format!(
        "override \"{path}\": expected a number, bool, string or None"
    )))
}

/// Applies `(path, value)` overrides to a layout.
pub fn apply_overrides(layout: &Layout, overrides: &[(String, Value)]) -> Result<Layout, String> {
    if overrides.is_empty() {
        return Ok(layout.clone());
    }
    let mut doc = serde_json::to_value(layout).map_err(|e| e.to_string())?;
    for (path, v) in overrides {
        let steps = parse_path(path)?;
        if set_path(&mut doc, &steps, v, path)? == 0 {
            return Err(format!("override path \"{path}\" matched nothing"));
        }
    }
    serde_json::from_value(doc).map_err(|e| format!("overrides do not fit the layout: {e}"))
}

/// Resolves a layout word: `three_loop`, `tiny`, or a RON file.
pub fn resolve_layout(layout: &str) -> Result<(Layout, String), String> {
    match layout {
        "three_loop" => Ok((Layout::three_loop(), "three_loop".into())),
        "tiny" => Ok((Layout::tiny(), "tiny".into())),
        file => {
            if !Path::new(file).exists() {
                return Err(format!(
                    "unknown layout \"{file}\": use three_loop, tiny, a packaged layout name, or a .ron file"
                ));
            }
            Layout::load(Path::new(file))
                .map(|l| (l, file.to_string()))
                .map_err(|e| e.to_string())
        }
    }
}

/// Loads and compiles a plant (pure Rust; errors as text).
pub fn build_plant(
    layout: &str,
    hours: Option<f64>,
    overrides: &[(String, Value)],
) -> Result<Plant, String> {
    let (mut l, file) = resolve_layout(layout)?;
    if let Some(h) = hours {
        if !(h.is_finite() && h > 0.0) {
            return Err(format!("hours must be > 0 (got {h})"));
        }
        l.horizon_s = h * 3600.0;
    }
    let l = apply_overrides(&l, overrides)?;
    Plant::compile(l, &file).map_err(|e| e.to_string())
}

/// Reads an overrides dict from Python.
pub fn overrides_from(d: Option<&Bound<'_, PyDict>>) -> PyResult<Vec<(String, Value)>> {
    let mut out = Vec::new();
    if let Some(d) = d {
        for (k, v) in d.iter() {
            let k: String = k
                .extract()
                .map_err(|_| PyTypeError::new_err("override keys must be strings"))?;
            let j = to_json(&v, &k)?;
            out.push((k, j));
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

    /// Length of an observation.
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
/// replaces the episode length; `overrides` maps field paths
/// (`pallets`, `connectors[*].cap`, `loops[0].nodes[S1].buffer`,
/// `connectors[J12].cap`) to new values.
#[pyfunction]
#[pyo3(signature = (layout = "three_loop", hours = None, overrides = None))]
pub fn load_plant(
    layout: &str,
    hours: Option<f64>,
    overrides: Option<&Bound<'_, PyDict>>,
) -> PyResult<PlantHandle> {
    let ov = overrides_from(overrides)?;
    build_plant(layout, hours, &ov)
        .map(PlantHandle::new)
        .map_err(PyValueError::new_err)
}
