//! `Scenario`: a validated scenario, built from a preset, a dict, a file or a document.

use std::path::PathBuf;

use pyo3::prelude::*;
use pyo3::types::{PyDict, PyString};

use super::convert::{document, show};
use crate::error::{Domain, Error};
use crate::limits::MAX_FILE_BYTES;
use crate::presets as preset_lib;
use crate::scenario::ValidScenario;

/// A validated collision scenario (see docs/scenarios.md).
#[pyclass(name = "Scenario", module = "crash_env._core", frozen, eq)]
#[derive(Clone, PartialEq)]
pub struct PyScenario {
    pub(crate) inner: ValidScenario,
}

impl PyScenario {
    /// What users pass as a scenario: a `Scenario`, a preset name, a path to a `.toml`,
    /// `.json`, `.yaml` or `.yml` file, or a dict; `None` is the default preset.
    pub(crate) fn coerce(obj: Option<&Bound<'_, PyAny>>) -> PyResult<ValidScenario> {
        let Some(obj) = obj.filter(|o| !o.is_none()) else {
            return Ok(preset_lib::preset(preset_lib::DEFAULT)?);
        };
        if let Ok(s) = obj.cast::<PyScenario>() {
            return Ok(s.get().inner.clone());
        }
        if obj.is_instance_of::<PyDict>() {
            return Ok(document(obj)?);
        }
        let path: Option<PathBuf> = if obj.is_instance_of::<PyString>() || obj.hasattr("__fspath__")? {
            obj.extract().ok()
        } else {
            None
        };
        let Some(path) = path else {
            return Err(Error::config(
                "scenario",
                show(obj),
                "expected a preset name, a scenario file path, a dict or a Scenario",
            )
            .into());
        };
        let s = path.to_string_lossy();
        if preset_lib::NAMES.contains(&s.as_ref()) || path.extension().is_none() {
            return Ok(preset_lib::preset(&s)?);
        }
        Ok(load_file(&path)?)
    }
}

/// A str argument, else a `ScenarioError` naming `field`.
fn str_arg(obj: &Bound<'_, PyAny>, field: &str, allowed: &str) -> Result<String, Error> {
    obj.cast::<PyString>()
        .map(|s| s.to_string())
        .map_err(|_| Error::scenario(field, show(obj), format!("must be {allowed}")))
}

/// Read and parse a scenario file by its extension, refusing one larger than [`MAX_FILE_BYTES`].
fn load_file(path: &std::path::Path) -> Result<ValidScenario, Error> {
    let shown = path.display().to_string();
    let file_error = |what: String| {
        Error::rejected(
            Domain::Scenario,
            "path",
            &shown,
            "a readable .toml, .json, .yaml or .yml scenario file",
            format!("scenario file {shown}: {what}"),
        )
    };
    let ext = path
        .extension()
        .and_then(|e| e.to_str())
        .unwrap_or("")
        .to_ascii_lowercase();
    if !matches!(ext.as_str(), "toml" | "json" | "yaml" | "yml") {
        return Err(file_error(format!(
            "unknown extension {ext:?}; expected .toml, .json, .yaml or .yml"
        )));
    }
    let size = std::fs::metadata(path).map_err(|e| file_error(e.to_string()))?.len();
    if size > MAX_FILE_BYTES {
        return Err(file_error(format!(
            "{size} bytes; a scenario file holds at most {MAX_FILE_BYTES} bytes"
        )));
    }
    let text = std::fs::read_to_string(path).map_err(|e| file_error(e.to_string()))?;
    let parsed = match ext.as_str() {
        "toml" => ValidScenario::from_toml_str(&text),
        "json" => ValidScenario::from_json_str(&text),
        _ => ValidScenario::from_yaml_str(&text),
    };
    parsed.map_err(|e| e.context(&format!("scenario file {shown}")))
}

#[pymethods]
impl PyScenario {
    /// A built-in preset by name.
    #[staticmethod]
    fn preset(name: &Bound<'_, PyAny>) -> PyResult<Self> {
        Ok(PyScenario {
            inner: preset_lib::preset(&str_arg(name, "preset", "a preset name (str)")?)?,
        })
    }

    /// Build from a dict (unknown fields are rejected; `None` means "use the default").
    #[staticmethod]
    fn from_dict(d: &Bound<'_, PyAny>) -> PyResult<Self> {
        Ok(PyScenario { inner: document(d)? })
    }

    /// Parse a TOML document.
    #[staticmethod]
    fn from_toml(text: &Bound<'_, PyAny>) -> PyResult<Self> {
        Ok(PyScenario {
            inner: ValidScenario::from_toml_str(&str_arg(text, "text", "a TOML document (str)")?)?,
        })
    }

    /// Parse a JSON document.
    #[staticmethod]
    fn from_json(text: &Bound<'_, PyAny>) -> PyResult<Self> {
        Ok(PyScenario {
            inner: ValidScenario::from_json_str(&str_arg(text, "text", "a JSON document (str)")?)?,
        })
    }

    /// Parse a YAML document.
    #[staticmethod]
    fn from_yaml(text: &Bound<'_, PyAny>) -> PyResult<Self> {
        Ok(PyScenario {
            inner: ValidScenario::from_yaml_str(&str_arg(text, "text", "a YAML document (str)")?)?,
        })
    }

    /// Load a scenario file: `.toml`, `.json`, or `.yaml`/`.yml` (at most 1 MiB).
    #[staticmethod]
    fn from_file(path: &Bound<'_, PyAny>) -> PyResult<Self> {
        let p: PathBuf = path
            .extract()
            .map_err(|_| Error::config("path", show(path), "a file path (str or os.PathLike)"))?;
        Ok(PyScenario { inner: load_file(&p)? })
    }

    /// A `Scenario`, a preset name, a scenario file path or a dict as a `Scenario`.
    #[staticmethod]
    fn coerce_from(obj: &Bound<'_, PyAny>) -> PyResult<Self> {
        Ok(PyScenario {
            inner: Self::coerce(Some(obj))?,
        })
    }

    /// The scenario as a plain dict (every field, defaults filled in).
    fn to_dict<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        pythonize::pythonize(py, &*self.inner).map_err(|e| Error::Internal(e.to_string()).into())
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
    fn replace(&self, py: Python<'_>, changes: &Bound<'_, PyAny>) -> PyResult<Self> {
        let changes = changes
            .cast::<PyDict>()
            .map_err(|_| Error::config("changes", show(changes), "a dict of scenario fields"))?;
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
    /// Usable stroke of each absorber path from its engagement, m, in interface order (`inf`:
    /// unlimited): its draft gear's plus its crush stages'.
    #[getter]
    fn absorber_strokes(&self) -> Vec<f64> {
        self.inner
            .interfaces()
            .iter()
            .flat_map(|s| s.spec.absorbers.iter().map(|a| a.usable_stroke()))
            .collect()
    }
    /// Each absorber path's crush stages in series, in interface order: `(name, stroke m)` each
    /// (a `tube` unnamed; `inf`: unlimited), the columns of a simulation's `absorbers["stages"]`.
    #[getter]
    fn absorber_stages(&self) -> Vec<Vec<(String, f64)>> {
        self.inner
            .interfaces()
            .iter()
            .flat_map(|s| s.spec.absorbers.iter())
            .map(|a| {
                a.crush_stages()
                    .into_iter()
                    .map(|(n, _, s)| (n.to_string(), s))
                    .collect()
            })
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
