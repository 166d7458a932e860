//! The pyo3 binding, `crash_env._core`: the only place that knows about Python. It converts
//! arguments, maps [`Error`] onto Python exceptions in one `From` impl, lets numpy buffers cross
//! without copies, releases the GIL around batch steps and turns any panic into a `RuntimeError`.

use std::panic::{catch_unwind, AssertUnwindSafe};

use numpy::{
    IntoPyArray, PyArray1, PyArray2, PyArrayMethods, PyReadonlyArray2, PyReadwriteArray1, PyReadwriteArray2,
    PyReadwriteArray3, PyUntypedArrayMethods,
};
use pyo3::exceptions::{PyRuntimeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{PyBool, PyDict, PyFloat, PyInt, PyList, PyString, PyTuple};

use crate::batch::Batch;
use crate::env::{ActionMode, EnvConfig, EnvSpec, Info, ResetOptions};
use crate::error::Error;
use crate::presets as preset_lib;
use crate::scenario::Scenario;
use crate::sim::{simulate as run_simulation, Controls};
use crate::Chunk;

impl From<Error> for PyErr {
    fn from(e: Error) -> PyErr {
        match e {
            Error::Internal(_) => PyRuntimeError::new_err(e.to_string()),
            _ => PyValueError::new_err(e.to_string()),
        }
    }
}

/// Run `f`, turning a panic into `Error::Internal` with `what` as context.
fn guarded<T>(what: &str, f: impl FnOnce() -> Result<T, Error>) -> Result<T, Error> {
    match catch_unwind(AssertUnwindSafe(f)) {
        Ok(r) => r,
        Err(p) => {
            let msg = p
                .downcast_ref::<&str>()
                .map(|s| s.to_string())
                .or_else(|| p.downcast_ref::<String>().cloned())
                .unwrap_or_else(|| "unknown panic".into());
            Err(Error::Internal(format!("{what}: {msg}")))
        }
    }
}

/// Convert a Python object tree (dicts, lists, numbers, strings) into a `toml::Value`.
/// `None` values in dicts are dropped (the field takes its default).
fn to_value(obj: &Bound<'_, PyAny>, path: &str) -> Result<toml::Value, Error> {
    let bad = |what: &str| Error::Parse(format!("scenario field {path}: {what}"));
    if obj.is_instance_of::<PyBool>() {
        return Ok(toml::Value::Boolean(
            obj.extract::<bool>().map_err(|e| bad(&e.to_string()))?,
        ));
    }
    if obj.is_instance_of::<PyInt>() {
        return match obj.extract::<i64>() {
            Ok(i) => Ok(toml::Value::Integer(i)),
            Err(_) => Ok(toml::Value::Float(
                obj.extract::<f64>().map_err(|e| bad(&e.to_string()))?,
            )),
        };
    }
    if obj.is_instance_of::<PyFloat>() {
        return Ok(toml::Value::Float(
            obj.extract::<f64>().map_err(|e| bad(&e.to_string()))?,
        ));
    }
    if let Ok(s) = obj.cast::<PyString>() {
        return Ok(toml::Value::String(s.to_string()));
    }
    if let Ok(d) = obj.cast::<PyDict>() {
        let mut t = toml::map::Map::new();
        for (k, v) in d.iter() {
            let key: String = k.extract().map_err(|_| {
                bad(&format!(
                    "keys must be strings, got {}",
                    k.repr().map(|r| r.to_string()).unwrap_or_default()
                ))
            })?;
            if v.is_none() {
                continue;
            }
            let sub = if path.is_empty() {
                key.clone()
            } else {
                format!("{path}.{key}")
            };
            t.insert(key, to_value(&v, &sub)?);
        }
        return Ok(toml::Value::Table(t));
    }
    if obj.is_instance_of::<PyList>() || obj.is_instance_of::<PyTuple>() {
        let mut out = Vec::new();
        for (i, v) in obj.try_iter().map_err(|e| bad(&e.to_string()))?.enumerate() {
            let v = v.map_err(|e| bad(&e.to_string()))?;
            out.push(to_value(&v, &format!("{path}[{i}]"))?);
        }
        return Ok(toml::Value::Array(out));
    }
    // numpy scalars and anything else float-like.
    if let Ok(f) = obj.extract::<f64>() {
        return Ok(toml::Value::Float(f));
    }
    let tname = obj.get_type().name().map(|n| n.to_string()).unwrap_or_default();
    Err(bad(&format!(
        "unsupported type {tname}; expected a number, string, list or dict"
    )))
}

fn json_to_py<'py>(py: Python<'py>, v: &serde_json::Value) -> PyResult<Bound<'py, PyAny>> {
    use serde_json::Value as J;
    Ok(match v {
        J::Null => py.None().into_bound(py),
        J::Bool(b) => PyBool::new(py, *b).to_owned().into_any(),
        J::Number(n) => match n.as_i64() {
            Some(i) if !n.is_f64() => i.into_pyobject(py)?.into_any(),
            _ => n.as_f64().unwrap_or(f64::NAN).into_pyobject(py)?.into_any(),
        },
        J::String(s) => s.into_pyobject(py)?.into_any(),
        J::Array(a) => {
            let l = PyList::empty(py);
            for x in a {
                l.append(json_to_py(py, x)?)?;
            }
            l.into_any()
        }
        J::Object(o) => {
            let d = PyDict::new(py);
            for (k, x) in o {
                d.set_item(k, json_to_py(py, x)?)?;
            }
            d.into_any()
        }
    })
}

/// A validated collision scenario (see the README's scenario reference).
#[pyclass(name = "Scenario", module = "crash_env._core", frozen, eq)]
#[derive(Clone, PartialEq)]
pub struct PyScenario {
    pub(crate) inner: Scenario,
}

#[pymethods]
impl PyScenario {
    /// A built-in preset by name.
    #[staticmethod]
    fn preset(name: &str) -> PyResult<Self> {
        Ok(PyScenario {
            inner: preset_lib::preset(name)?,
        })
    }

    /// Build from a dict (unknown fields are rejected; `None` means "use the default").
    #[staticmethod]
    fn from_dict(d: &Bound<'_, PyAny>) -> PyResult<Self> {
        if !d.is_instance_of::<PyDict>() {
            return Err(PyValueError::new_err("scenario: expected a dict"));
        }
        let v = to_value(d, "")?;
        Ok(PyScenario {
            inner: Scenario::from_value(v)?,
        })
    }

    /// Parse a TOML document.
    #[staticmethod]
    fn from_toml(text: &str) -> PyResult<Self> {
        Ok(PyScenario {
            inner: Scenario::from_toml_str(text)?,
        })
    }

    /// Load a scenario file: `.toml`, `.json`, or `.yaml`/`.yml` (read with PyYAML).
    #[staticmethod]
    fn from_file(py: Python<'_>, path: std::path::PathBuf) -> PyResult<Self> {
        let text = std::fs::read_to_string(&path)
            .map_err(|e| PyValueError::new_err(format!("scenario file {}: {e}", path.display())))?;
        let ext = path
            .extension()
            .and_then(|e| e.to_str())
            .unwrap_or("")
            .to_ascii_lowercase();
        let ctx = |e: PyErr| PyValueError::new_err(format!("scenario file {}: {}", path.display(), e.value(py)));
        match ext.as_str() {
            "toml" => Self::from_toml(&text).map_err(ctx),
            "json" => Self::from_json(&text).map_err(ctx),
            "yaml" | "yml" => {
                let d = py.import("yaml")?.call_method1("safe_load", (text,))?;
                Self::from_dict(&d).map_err(ctx)
            }
            _ => Err(PyValueError::new_err(format!(
                "scenario file {}: unknown extension {ext:?}; expected .toml, .json, .yaml or .yml",
                path.display()
            ))),
        }
    }

    /// Parse a JSON document.
    #[staticmethod]
    fn from_json(text: &str) -> PyResult<Self> {
        Ok(PyScenario {
            inner: Scenario::from_json_str(text)?,
        })
    }

    /// The scenario as a plain dict (every field, defaults filled in).
    fn to_dict<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let v = serde_json::to_value(&self.inner).map_err(|e| Error::Internal(e.to_string()))?;
        json_to_py(py, &v)
    }

    /// The scenario as TOML text.
    fn to_toml(&self) -> String {
        self.inner.to_toml()
    }

    /// The scenario as JSON text.
    fn to_json(&self) -> String {
        self.inner.to_json()
    }

    /// A copy with some top-level fields replaced (same rules as `from_dict`).
    fn replace(&self, py: Python<'_>, changes: &Bound<'_, PyDict>) -> PyResult<Self> {
        let d = self.to_dict(py)?.cast_into::<PyDict>()?;
        for (k, v) in changes.iter() {
            d.set_item(k, v)?;
        }
        Self::from_dict(d.as_any())
    }

    /// Name.
    #[getter]
    fn name(&self) -> String {
        self.inner.name.clone()
    }
    /// Description.
    #[getter]
    fn description(&self) -> String {
        self.inner.description.clone()
    }
    /// Substep, s.
    #[getter]
    fn substep(&self) -> f64 {
        self.inner.substep
    }
    /// Gravitational acceleration, m/s².
    #[getter]
    fn g(&self) -> f64 {
        self.inner.g
    }
    /// Number of carriages.
    #[getter]
    fn n_carriages(&self) -> usize {
        self.inner.n_carriages()
    }
    /// Number of trains.
    #[getter]
    fn n_trains(&self) -> usize {
        self.inner.trains.len()
    }
    /// Number of interface elements.
    #[getter]
    fn n_interfaces(&self) -> usize {
        self.inner.interfaces().len()
    }
    /// Carriage masses, kg.
    #[getter]
    fn masses(&self) -> Vec<f64> {
        self.inner.carriages().map(|(_, c)| c.mass).collect()
    }
    /// Carriage lengths, m.
    #[getter]
    fn lengths(&self) -> Vec<f64> {
        self.inner.carriages().map(|(_, c)| c.length).collect()
    }
    /// Train index of each carriage.
    #[getter]
    fn train_of(&self) -> Vec<usize> {
        self.inner.carriages().map(|(t, _)| t).collect()
    }
    /// Kind of each interface, `"coupler"` or `"contact"`.
    #[getter]
    fn interface_kinds(&self) -> Vec<&'static str> {
        self.inner
            .interfaces()
            .iter()
            .map(|s| match s.kind {
                crate::scenario::Kind::Coupler => "coupler",
                crate::scenario::Kind::Contact => "contact",
            })
            .collect()
    }
    /// Stroke of each interface, m (`inf` when unlimited).
    #[getter]
    fn strokes(&self) -> Vec<f64> {
        self.inner
            .interfaces()
            .iter()
            .map(|s| s.spec.stroke.unwrap_or(f64::INFINITY))
            .collect()
    }
    /// Whether a fixed barrier stands ahead of the last train.
    #[getter]
    fn has_barrier(&self) -> bool {
        self.inner.barrier.is_some()
    }
    /// Indices of the semi-active interfaces.
    #[getter]
    fn semi_active_interfaces(&self) -> Vec<usize> {
        self.inner.semi_active_interfaces()
    }
    /// Indices of the contact interfaces.
    #[getter]
    fn contact_interfaces(&self) -> Vec<usize> {
        self.inner.contact_interfaces()
    }
    /// The compiled model: per-carriage and per-interface parameters as the physics uses them
    /// (resistances and brake limits in N, strokes `inf` when unlimited).
    fn compiled<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let m = crate::physics::Model::new(&self.inner);
        let d = PyDict::new(py);
        d.set_item("mass", m.mass.clone())?;
        d.set_item("length", m.length.clone())?;
        d.set_item("train_of", m.train_of.clone())?;
        d.set_item("x0", m.x0.clone())?;
        d.set_item("r_static", m.r_static.clone())?;
        d.set_item("r_kin", m.r_kin.clone())?;
        d.set_item("davis_b", m.davis_b.clone())?;
        d.set_item("davis_c", m.davis_c.clone())?;
        d.set_item("brake_max", m.brake_max.clone())?;
        d.set_item("brake_alpha", m.brake_alpha.clone())?;
        d.set_item(
            "brake_lag",
            self.inner.carriages().map(|(_, c)| c.brake_lag).collect::<Vec<_>>(),
        )?;
        d.set_item(
            "kind",
            m.is_contact
                .iter()
                .map(|&c| if c { "contact" } else { "coupler" })
                .collect::<Vec<_>>(),
        )?;
        d.set_item("is_barrier", m.is_barrier.clone())?;
        d.set_item("stiffness", m.k.clone())?;
        d.set_item("damping", m.c_passive.clone())?;
        d.set_item("stroke", m.stroke.clone())?;
        d.set_item("end_stop_stiffness", m.k_stop.clone())?;
        d.set_item("end_stop_damping", m.c_stop.clone())?;
        d.set_item("c_min", m.c_min.clone())?;
        d.set_item("c_max", m.c_max.clone())?;
        d.set_item("c_alpha", m.c_alpha.clone())?;
        d.set_item(
            "lag",
            self.inner
                .interfaces()
                .iter()
                .map(|s| s.spec.semi_active.as_ref().map_or(0.0, |sa| sa.lag))
                .collect::<Vec<_>>(),
        )?;
        d.set_item("semi", m.semi.clone())?;
        d.set_item("contacts", m.contacts.clone())?;
        d.set_item("g", m.g)?;
        d.set_item("substep", m.h)?;
        d.set_item("mu_k", self.inner.resistance.mu_k)?;
        d.set_item("mu_s", self.inner.resistance.mu_s)?;
        d.set_item("has_barrier", self.inner.barrier.is_some())?;
        Ok(d)
    }
    /// Highest natural frequency of the chain with end stops engaged, rad/s.
    fn highest_natural_frequency(&self) -> f64 {
        self.inner.highest_natural_frequency()
    }
    /// Largest substep the explicit scheme is stable at, s.
    fn max_stable_substep(&self) -> f64 {
        self.inner.max_stable_substep()
    }
    fn __repr__(&self) -> String {
        format!(
            "Scenario(name={:?}, trains={:?}, substep={})",
            self.inner.name,
            self.inner.trains.iter().map(|t| t.carriages.len()).collect::<Vec<_>>(),
            self.inner.substep
        )
    }
    fn __reduce__<'py>(slf: &Bound<'py, Self>) -> PyResult<(Bound<'py, PyAny>, (String,))> {
        let ctor = slf.get_type().getattr("from_json")?;
        Ok((ctor, (slf.get().inner.to_json(),)))
    }
}

/// Self-test of the panic guard: panics inside it, which must surface as a `RuntimeError`.
#[pyfunction]
fn _panic_self_test() -> PyResult<()> {
    guarded("panic self-test", || -> Result<(), Error> {
        panic!("deliberate panic")
    })?;
    Ok(())
}

/// Names of the built-in presets.
#[pyfunction]
fn presets() -> Vec<&'static str> {
    preset_lib::NAMES.to_vec()
}

/// How one entry of an episode summary is read off an [`Info`].
#[derive(Clone, Copy)]
enum Entry {
    Float(fn(&Info) -> f64),
    Flag(fn(&Info) -> bool),
    /// One value per interface.
    PerInterface(fn(&Info) -> &[f64]),
}

impl Entry {
    fn kind(&self) -> &'static str {
        match self {
            Entry::Float(_) => "float",
            Entry::Flag(_) => "flag",
            Entry::PerInterface(_) => "per_interface",
        }
    }
}

/// The entries of an episode summary, in the order the dicts list them; `energy.<x>` entries nest
/// under `"energy"`. `info`, `infos_into` and `info_layout` all follow this one list.
const INFO_ENTRIES: [(&str, Entry); 18] = [
    ("peak_decel_g", Entry::Float(|i| i.peak_decel_g)),
    ("impact_speed_kmh", Entry::Float(|i| i.impact_speed_kmh)),
    ("speed_kmh", Entry::Float(|i| i.speed_kmh)),
    ("gap_m", Entry::Float(|i| i.gap_m)),
    ("stroke_used", Entry::PerInterface(|i| i.stroke_used.as_slice())),
    (
        "max_deflection_m",
        Entry::PerInterface(|i| i.max_deflection_m.as_slice()),
    ),
    ("end_stop_hit", Entry::Flag(|i| i.end_stop_hit)),
    ("impacted", Entry::Flag(|i| i.impacted)),
    ("runout_m", Entry::Float(|i| i.runout_m)),
    ("time", Entry::Float(|i| i.time)),
    ("energy.kinetic", Entry::Float(|i| i.ledger.kinetic)),
    ("energy.spring", Entry::Float(|i| i.ledger.spring)),
    ("energy.damper", Entry::Float(|i| i.ledger.damper)),
    ("energy.friction", Entry::Float(|i| i.ledger.friction)),
    ("energy.brake", Entry::Float(|i| i.ledger.brake)),
    ("energy.initial", Entry::Float(|i| i.ledger.initial)),
    ("energy.balance_error", Entry::Float(|i| i.ledger.balance_error())),
    ("energy.relative_error", Entry::Float(|i| i.ledger.relative_error())),
];

/// `d[name] = value`, with `outer.inner` names going into the dict `d[outer]` (made on first use).
fn put_nested<'py>(d: &Bound<'py, PyDict>, name: &str, value: Bound<'py, PyAny>) -> PyResult<()> {
    let Some((outer, inner)) = name.split_once('.') else {
        return d.set_item(name, value);
    };
    let sub = match d.get_item(outer)? {
        Some(sub) => sub.cast_into::<PyDict>()?,
        None => {
            let sub = PyDict::new(d.py());
            d.set_item(outer, &sub)?;
            sub
        }
    };
    sub.set_item(inner, value)
}

fn controls_rows(a: Option<PyReadonlyArray2<'_, f64>>) -> Option<(usize, Vec<f64>)> {
    a.map(|a| {
        let rows = a.shape()[0];
        (rows, a.as_array().iter().copied().collect())
    })
}

/// Simulate a scenario open-loop; returns a dict of numpy arrays (see `crash_env.simulate`).
#[pyfunction]
#[pyo3(signature = (scenario, duration, sample_dt, damping=None, brake=None))]
fn simulate<'py>(
    py: Python<'py>,
    scenario: &PyScenario,
    duration: f64,
    sample_dt: f64,
    damping: Option<PyReadonlyArray2<'py, f64>>,
    brake: Option<PyReadonlyArray2<'py, f64>>,
) -> PyResult<Bound<'py, PyDict>> {
    let controls = Controls {
        damping: controls_rows(damping),
        brake: controls_rows(brake),
    };
    let sc = scenario.inner.clone();
    let s = py.detach(move || guarded("simulate", || run_simulation(&sc, duration, sample_dt, &controls)))?;
    let d = PyDict::new(py);
    let mat = |v: Vec<f64>, cols: usize| -> PyResult<Bound<'py, PyArray2<f64>>> {
        PyArray1::from_vec(py, v).reshape([s.n, cols])
    };
    d.set_item("t", PyArray1::from_vec(py, s.t.clone()))?;
    d.set_item("x", mat(s.x.clone(), s.n_car)?)?;
    d.set_item("v", mat(s.v.clone(), s.n_car)?)?;
    d.set_item("a", mat(s.a.clone(), s.n_car)?)?;
    d.set_item("force", mat(s.force.clone(), s.n_if)?)?;
    d.set_item("deflection", mat(s.deflection.clone(), s.n_if)?)?;
    d.set_item("damping", mat(s.damping.clone(), s.n_if)?)?;
    d.set_item("brake", mat(s.brake.clone(), s.n_car)?)?;
    let e = PyDict::new(py);
    e.set_item("kinetic", PyArray1::from_vec(py, s.kinetic.clone()))?;
    e.set_item("spring", PyArray1::from_vec(py, s.spring.clone()))?;
    e.set_item("damper", PyArray1::from_vec(py, s.e_damper.clone()))?;
    e.set_item("friction", PyArray1::from_vec(py, s.e_friction.clone()))?;
    e.set_item("brake", PyArray1::from_vec(py, s.e_brake.clone()))?;
    e.set_item("balance_error", PyArray1::from_vec(py, s.balance_error.clone()))?;
    e.set_item("initial", s.initial_energy)?;
    d.set_item("energy", e)?;
    Ok(d)
}

/// The native batch of environments (the core of `TrainCollisionEnv` and both vector envs).
#[pyclass(name = "BatchEnv", module = "crash_env._core")]
pub struct PyBatch {
    inner: Batch,
    scenario: Scenario,
}

#[pymethods]
impl PyBatch {
    #[new]
    #[pyo3(signature = (scenario, action_mode="damping", speed_range_kmh=None, gap_range_m=None, control_dt=None, max_time=None, reward_runout=0.0, reward_jerk=0.0, num_envs=1, num_threads=1, autoreset=false))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        scenario: &PyScenario,
        action_mode: &str,
        speed_range_kmh: Option<(f64, f64)>,
        gap_range_m: Option<(f64, f64)>,
        control_dt: Option<f64>,
        max_time: Option<f64>,
        reward_runout: f64,
        reward_jerk: f64,
        num_envs: i64,
        num_threads: i64,
        autoreset: bool,
    ) -> PyResult<Self> {
        let mode = ActionMode::parse(action_mode)?;
        let mut cfg = EnvConfig::defaults(mode);
        if let Some(r) = speed_range_kmh {
            cfg.speed_range_kmh = r;
        }
        if let Some(r) = gap_range_m {
            cfg.gap_range_m = r;
        }
        if let Some(c) = control_dt {
            cfg.control_dt = c;
        }
        if let Some(t) = max_time {
            cfg.max_time = t;
        }
        cfg.w_runout = reward_runout;
        cfg.w_jerk = reward_jerk;
        if num_envs < 1 {
            return Err(Error::invalid("num_envs", num_envs, "must be an integer >= 1").into());
        }
        if num_threads < 0 {
            return Err(Error::invalid("num_threads", num_threads, "must be an integer >= 0 (0: one per core)").into());
        }
        let spec = EnvSpec::new(&scenario.inner, cfg)?;
        let inner = guarded("BatchEnv", || {
            Batch::new(spec, num_envs as usize, num_threads as usize, autoreset)
        })?;
        Ok(PyBatch {
            inner,
            scenario: scenario.inner.clone(),
        })
    }

    /// The scenario.
    #[getter]
    fn scenario(&self) -> PyScenario {
        PyScenario {
            inner: self.scenario.clone(),
        }
    }
    /// Number of environments.
    #[getter]
    fn num_envs(&self) -> usize {
        self.inner.num_envs
    }
    /// Worker threads.
    #[getter]
    fn num_threads(&self) -> usize {
        self.inner.num_threads()
    }
    /// Observation dimension.
    #[getter]
    fn obs_dim(&self) -> usize {
        self.inner.spec.obs_dim
    }
    /// Action dimension.
    #[getter]
    fn act_dim(&self) -> usize {
        self.inner.spec.act_dim
    }
    /// Observation entry names.
    #[getter]
    fn obs_names(&self) -> Vec<String> {
        self.inner.spec.obs_names()
    }
    /// Action entry names.
    #[getter]
    fn action_names(&self) -> Vec<String> {
        self.inner.spec.action_names()
    }
    /// Action mode.
    #[getter]
    fn action_mode(&self) -> &'static str {
        self.inner.spec.cfg.action_mode.as_str()
    }
    /// Control step, s.
    #[getter]
    fn control_dt(&self) -> f64 {
        self.inner.spec.cfg.control_dt
    }
    /// Time limit, s.
    #[getter]
    fn max_time(&self) -> f64 {
        self.inner.spec.cfg.max_time
    }
    /// Control steps before truncation.
    #[getter]
    fn max_steps(&self) -> u32 {
        self.inner.spec.max_steps
    }
    /// Speed range, km/h.
    #[getter]
    fn speed_range_kmh(&self) -> (f64, f64) {
        self.inner.spec.cfg.speed_range_kmh
    }
    /// Gap range, m.
    #[getter]
    fn gap_range_m(&self) -> (f64, f64) {
        self.inner.spec.cfg.gap_range_m
    }
    /// Reward weights `(runout, jerk)`.
    #[getter]
    fn reward_weights(&self) -> (f64, f64) {
        (self.inner.spec.cfg.w_runout, self.inner.spec.cfg.w_jerk)
    }
    /// Passive (initial) damping of every interface, N·s/m.
    #[getter]
    fn passive_damping(&self) -> Vec<f64> {
        self.inner.spec.model.c_passive.clone()
    }
    /// Damping range `(c_min, c_max)` of every interface, N·s/m (equal ends when passive).
    #[getter]
    fn damping_range(&self) -> Vec<(f64, f64)> {
        let m = &self.inner.spec.model;
        m.c_min.iter().zip(&m.c_max).map(|(&a, &b)| (a, b)).collect()
    }
    /// Whether finished envs reset inside `step`.
    #[getter]
    fn autoreset(&self) -> bool {
        self.inner.autoreset
    }

    /// Damping (N·s/m) of interface `j` for a normalised command `a` (a float or an array).
    fn damping_of_action<'py>(&self, py: Python<'py>, j: usize, a: &Bound<'py, PyAny>) -> PyResult<Bound<'py, PyAny>> {
        self.check_if(j)?;
        map_elementwise(py, a, "a", |x| self.inner.spec.damping_of_action(j, x))
    }
    /// Normalised command for damping `c` (N·s/m) of interface `j` (a float or an array).
    fn action_of_damping<'py>(&self, py: Python<'py>, j: usize, c: &Bound<'py, PyAny>) -> PyResult<Bound<'py, PyAny>> {
        self.check_if(j)?;
        map_elementwise(py, c, "c", |x| self.inner.spec.action_of_damping(j, x))
    }
    /// What each observation entry is divided by, in its physical unit (m/s, m, m/s² for the
    /// peak, s for the time, 1 for brakes); NaN for the log-normalised damping entries.
    #[getter]
    fn obs_scales(&self) -> Vec<f64> {
        self.inner.spec.obs_scales()
    }
    /// The resolved configuration, as a dict of the env's keyword arguments.
    #[getter]
    fn config<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        config_dict(py, &self.inner.spec.cfg)
    }

    /// Reset envs into `obs` (`[num_envs, obs_dim]` float32, written in place). `seeds`: empty,
    /// one base seed (env i gets seed + i) or one per env; `only`: the envs to reset (all if None).
    #[pyo3(signature = (obs, seeds=vec![], speed_kmh=None, gap_m=None, only=None))]
    fn reset(
        &mut self,
        mut obs: PyReadwriteArray2<'_, f32>,
        seeds: Vec<u64>,
        speed_kmh: Option<f64>,
        gap_m: Option<f64>,
        only: Option<Vec<usize>>,
    ) -> PyResult<()> {
        let obs = obs
            .as_slice_mut()
            .map_err(|e| Error::BadInput(format!("obs buffer: {e}")))?;
        let opt = ResetOptions {
            seed: None,
            speed_kmh,
            gap_m,
        };
        let b = &mut self.inner;
        guarded("reset", || b.reset(&seeds, &opt, only.as_deref(), obs))?;
        Ok(())
    }

    /// One control step of every env, with the GIL released. Buffers are written in place.
    #[allow(clippy::too_many_arguments)]
    fn step(
        &mut self,
        py: Python<'_>,
        actions: PyReadonlyArray2<'_, f32>,
        mut obs: PyReadwriteArray2<'_, f32>,
        mut reward: PyReadwriteArray1<'_, f32>,
        mut terminated: PyReadwriteArray1<'_, bool>,
        mut truncated: PyReadwriteArray1<'_, bool>,
        mut final_obs: PyReadwriteArray2<'_, f32>,
    ) -> PyResult<()> {
        let (n, ad) = (self.inner.num_envs, self.inner.spec.act_dim);
        let shape = actions.shape();
        if shape != [n, ad] {
            return Err(Error::BadInput(format!("action has shape {shape:?}, expected ({n}, {ad})")).into());
        }
        let a = actions
            .as_slice()
            .map_err(|e| Error::BadInput(format!("actions: {e}")))?;
        let slices = (
            obs.as_slice_mut(),
            reward.as_slice_mut(),
            terminated.as_slice_mut(),
            truncated.as_slice_mut(),
            final_obs.as_slice_mut(),
        );
        let (Ok(o), Ok(r), Ok(te), Ok(tr), Ok(fo)) = slices else {
            return Err(Error::BadInput("output buffers must be C-contiguous numpy arrays".into()).into());
        };
        let b = &mut self.inner;
        py.detach(|| guarded("step", || b.step(a, o, r, te, tr, fo)))?;
        Ok(())
    }

    /// The complete mutable state (physics, episode statistics, generators) as bytes.
    fn snapshot<'py>(&self, py: Python<'py>) -> Bound<'py, pyo3::types::PyBytes> {
        pyo3::types::PyBytes::new(py, &self.inner.snapshot())
    }

    /// Restore a `snapshot()` of a batch built with the same arguments; exact round trip.
    fn restore(&mut self, state: &[u8]) -> PyResult<()> {
        let b = &mut self.inner;
        guarded("restore", || b.restore(state))?;
        Ok(())
    }

    /// Episode summary of env `e` (the one that just ended when `final=True`).
    #[pyo3(signature = (e, final_episode=false))]
    fn info<'py>(&self, py: Python<'py>, e: usize, final_episode: bool) -> PyResult<Bound<'py, PyDict>> {
        self.check_env(e)?;
        let i: Info = self.inner.info(e, final_episode);
        let d = PyDict::new(py);
        for (name, entry) in INFO_ENTRIES {
            let value = match entry {
                Entry::Float(f) => PyFloat::new(py, f(&i)).into_any(),
                Entry::Flag(f) => PyBool::new(py, f(&i)).to_owned().into_any(),
                Entry::PerInterface(f) => PyArray1::from_slice(py, f(&i)).into_any(),
            };
            put_nested(&d, name, value)?;
        }
        Ok(d)
    }

    /// The entries of an episode summary in order, as `(name, kind)` pairs: kind `"float"`,
    /// `"flag"` or `"per_interface"`; `energy.<x>` names are nested under `"energy"` in the dicts.
    /// The row order of the blocks `infos_into` fills.
    #[staticmethod]
    fn info_layout() -> Vec<(&'static str, &'static str)> {
        INFO_ENTRIES.iter().map(|(name, e)| (*name, e.kind())).collect()
    }

    /// Write the episode summaries of the envs `envs` into rows `envs` of three blocks, one row per
    /// entry of its kind in [`info_layout`] order: `floats [n_float × num_envs]`, `flags
    /// [n_flag × num_envs]`, `per_interface [n_per_interface × num_envs × interfaces]`. Other rows
    /// are left as they are. The batched `final_info` of the vector env, without a Python loop.
    #[pyo3(signature = (envs, floats, flags, per_interface, final_episode=false))]
    fn infos_into(
        &self,
        envs: Vec<usize>,
        mut floats: PyReadwriteArray2<'_, f64>,
        mut flags: PyReadwriteArray2<'_, bool>,
        mut per_interface: PyReadwriteArray3<'_, f64>,
        final_episode: bool,
    ) -> PyResult<()> {
        for &e in &envs {
            self.check_env(e)?;
        }
        let (n, n_if) = (self.inner.num_envs, self.inner.spec.model.n_if);
        let count = |kind: &str| INFO_ENTRIES.iter().filter(|(_, e)| e.kind() == kind).count();
        let check = |name: &str, got: &[usize], want: &[usize]| -> PyResult<()> {
            if got != want {
                return Err(Error::BadInput(format!("{name} has shape {got:?}, expected {want:?}")).into());
            }
            Ok(())
        };
        check("floats", floats.shape(), &[count("float"), n])?;
        check("flags", flags.shape(), &[count("flag"), n])?;
        check(
            "per_interface",
            per_interface.shape(),
            &[count("per_interface"), n, n_if],
        )?;
        let contiguous = || Error::BadInput("infos_into: blocks must be C-contiguous arrays".into());
        let fb = floats.as_slice_mut().map_err(|_| contiguous())?;
        let bb = flags.as_slice_mut().map_err(|_| contiguous())?;
        let rb = per_interface.as_slice_mut().map_err(|_| contiguous())?;
        for &e in &envs {
            let i = self.inner.info(e, final_episode);
            let (mut kf, mut kb, mut kr) = (0, 0, 0);
            for (_, entry) in INFO_ENTRIES {
                match entry {
                    Entry::Float(f) => {
                        fb[kf * n + e] = f(&i);
                        kf += 1;
                    }
                    Entry::Flag(f) => {
                        bb[kb * n + e] = f(&i);
                        kb += 1;
                    }
                    Entry::PerInterface(f) => {
                        let at = (kr * n + e) * n_if;
                        rb[at..at + n_if].copy_from_slice(f(&i));
                        kr += 1;
                    }
                }
            }
        }
        Ok(())
    }

    /// Peak deceleration (g) of every env's current episode, or of the episodes that just ended.
    /// Written into `out` (a float64 array of `num_envs`) and returned when given, so that a
    /// caller can reuse its memory; a new array otherwise.
    #[pyo3(signature = (final_episode=false, out=None))]
    fn peak_decel_g<'py>(
        &self,
        py: Python<'py>,
        final_episode: bool,
        out: Option<Bound<'py, PyArray1<f64>>>,
    ) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let g = self.inner.spec.model.g;
        let peaks = self.inner.chunks.iter().flat_map(|c| {
            let st = if final_episode { &c.final_stats } else { &c.stats };
            st.peak.iter().map(move |p| p / g)
        });
        let Some(out) = out else {
            return Ok(PyArray1::from_iter(py, peaks));
        };
        {
            let mut w = out.try_readwrite().map_err(|e| Error::BadInput(format!("out: {e}")))?;
            let o = w
                .as_slice_mut()
                .map_err(|_| Error::BadInput("out must be a C-contiguous float64 array".into()))?;
            if o.len() != self.inner.num_envs {
                return Err(Error::BadInput(format!(
                    "out holds {} values, expected num_envs = {}",
                    o.len(),
                    self.inner.num_envs
                ))
                .into());
            }
            for (o, p) in o.iter_mut().zip(peaks) {
                *o = p;
            }
        }
        Ok(out)
    }

    /// Physical state of env `e`: positions, velocities, last-step accelerations (per carriage),
    /// deflections, forces, damping (per interface), brake application, time.
    fn state<'py>(&self, py: Python<'py>, e: usize) -> PyResult<Bound<'py, PyDict>> {
        self.check_env(e)?;
        let (c, l) = self.inner.locate(e);
        let ch = &self.inner.chunks[c];
        let ph: &Chunk = &ch.phys;
        let nl = ph.lanes;
        let m = &self.inner.spec.model;
        let col = |v: &[f64], rows: usize| -> Vec<f64> { (0..rows).map(|r| v[r * nl + l]).collect() };
        let d = PyDict::new(py);
        d.set_item("x", PyArray1::from_vec(py, col(&ph.x, m.n_car)))?;
        d.set_item("v", PyArray1::from_vec(py, col(&ph.v, m.n_car)))?;
        d.set_item("a", PyArray1::from_vec(py, col(&ch.accel, m.n_car)))?;
        d.set_item("brake", PyArray1::from_vec(py, col(&ph.u, m.n_car)))?;
        d.set_item("deflection", PyArray1::from_vec(py, col(&ph.delta, m.n_if)))?;
        d.set_item("force", PyArray1::from_vec(py, col(&ph.force, m.n_if)))?;
        d.set_item("damping", PyArray1::from_vec(py, col(&ph.c, m.n_if)))?;
        d.set_item("time", ch.stats.steps[l] as f64 * self.inner.spec.cfg.control_dt)?;
        Ok(d)
    }
}

impl PyBatch {
    fn check_env(&self, e: usize) -> PyResult<()> {
        if e >= self.inner.num_envs {
            return Err(Error::invalid("env index", e, format!("must be < num_envs = {}", self.inner.num_envs)).into());
        }
        Ok(())
    }
    fn check_if(&self, j: usize) -> PyResult<()> {
        if j >= self.inner.spec.model.n_if {
            return Err(Error::invalid("interface", j, format!("must be < {}", self.inner.spec.model.n_if)).into());
        }
        Ok(())
    }
}

/// `f` applied to a float (returns a float) or to every entry of an array (returns a float64
/// array of the same shape).
fn map_elementwise<'py>(
    py: Python<'py>,
    x: &Bound<'py, PyAny>,
    name: &str,
    f: impl Fn(f64) -> f64,
) -> PyResult<Bound<'py, PyAny>> {
    if let Ok(v) = x.extract::<f64>() {
        return Ok(PyFloat::new(py, f(v)).into_any());
    }
    let a: numpy::PyArrayLikeDyn<'py, f64, numpy::AllowTypeChange> = x
        .extract()
        .map_err(|_| Error::BadInput(format!("{name} must be a number or an array of numbers")))?;
    Ok(a.as_array().mapv(f).into_pyarray(py).into_any())
}

/// An [`EnvConfig`] as a dict of the env keyword arguments that set it.
fn config_dict<'py>(py: Python<'py>, c: &EnvConfig) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("action_mode", c.action_mode.as_str())?;
    d.set_item("speed_range_kmh", c.speed_range_kmh)?;
    d.set_item("gap_range_m", c.gap_range_m)?;
    d.set_item("control_dt", c.control_dt)?;
    d.set_item("max_time", c.max_time)?;
    d.set_item("reward_runout", c.w_runout)?;
    d.set_item("reward_jerk", c.w_jerk)?;
    Ok(d)
}

/// The env configuration's defaults for an action mode, as a dict of keyword arguments.
#[pyfunction]
#[pyo3(signature = (action_mode="damping"))]
fn env_defaults<'py>(py: Python<'py>, action_mode: &str) -> PyResult<Bound<'py, PyDict>> {
    config_dict(py, &EnvConfig::defaults(ActionMode::parse(action_mode)?))
}

/// The native module.
#[pymodule]
fn _core(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PyScenario>()?;
    m.add_class::<PyBatch>()?;
    m.add_function(wrap_pyfunction!(presets, m)?)?;
    m.add_function(wrap_pyfunction!(simulate, m)?)?;
    m.add_function(wrap_pyfunction!(_panic_self_test, m)?)?;
    m.add_function(wrap_pyfunction!(env_defaults, m)?)?;
    m.add("SETTLED_RATE", crate::env::SETTLED_RATE)?;
    m.add("PEAK_SCALE_G", crate::env::PEAK_SCALE_G)?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    Ok(())
}
