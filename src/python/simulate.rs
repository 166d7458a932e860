//! `simulate`: one scenario open-loop, its time series as numpy arrays.

use numpy::{PyArray1, PyArray2, PyArrayMethods, PyReadonlyArray2, PyUntypedArrayMethods};
use pyo3::prelude::*;
use pyo3::types::PyDict;

use super::convert::number;
use super::errors::interruptible;
use super::scenario::PyScenario;
use crate::error::{Domain, Error};
use crate::sim::{simulate_with, Controls};

fn controls_rows(a: Option<PyReadonlyArray2<'_, f64>>) -> Option<(usize, Vec<f64>)> {
    a.map(|a| {
        let rows = a.shape()[0];
        (rows, a.as_array().iter().copied().collect())
    })
}

/// Simulate a scenario open-loop; returns a dict of numpy arrays (see `crash_env.simulate`).
/// The run length and sampling interval of a simulation, s, as numbers (the core checks their
/// ranges against the scenario).
fn times(duration: &Bound<'_, PyAny>, sample_dt: &Bound<'_, PyAny>) -> Result<(f64, f64), Error> {
    let duration = number(duration, Domain::Config, "duration", "must be a finite number > 0 (s)")?;
    let sample_dt = number(
        sample_dt,
        Domain::Config,
        "sample_dt",
        "must be a finite number > 0 (s), a whole multiple of the substep",
    )?;
    Ok((duration, sample_dt))
}

#[pyfunction]
#[pyo3(signature = (scenario, duration, sample_dt, damping=None, brake=None))]
pub(crate) fn simulate<'py>(
    py: Python<'py>,
    scenario: &PyScenario,
    duration: &Bound<'py, PyAny>,
    sample_dt: &Bound<'py, PyAny>,
    damping: Option<PyReadonlyArray2<'py, f64>>,
    brake: Option<PyReadonlyArray2<'py, f64>>,
) -> PyResult<Bound<'py, PyDict>> {
    let (duration, sample_dt) = times(duration, sample_dt)?;
    let controls = Controls {
        damping: controls_rows(damping),
        brake: controls_rows(brake),
    };
    let sc = &scenario.inner;
    let s = interruptible(py, "simulate", |stop| {
        simulate_with(sc, duration, sample_dt, &controls, stop)
    })?;
    // The vectors become the arrays' memory (no copies): the peak is what the core estimated.
    let (n, n_car, n_if) = (s.n, s.n_car, s.n_if);
    let d = PyDict::new(py);
    let mat = |v: Vec<f64>, cols: usize| -> PyResult<Bound<'py, PyArray2<f64>>> {
        PyArray1::from_vec(py, v).reshape([n, cols])
    };
    let vec = |v: Vec<f64>| PyArray1::from_vec(py, v);
    d.set_item("t", vec(s.t))?;
    d.set_item("x", mat(s.x, n_car)?)?;
    d.set_item("v", mat(s.v, n_car)?)?;
    d.set_item("a", mat(s.a, n_car)?)?;
    d.set_item("force", mat(s.force, n_if)?)?;
    d.set_item("deflection", mat(s.deflection, n_if)?)?;
    d.set_item("damping", mat(s.damping, n_if)?)?;
    d.set_item("crush", mat(s.crush, n_if)?)?;
    d.set_item("brake", mat(s.brake, n_car)?)?;
    let n_ab = s.n_ab;
    let ab = PyDict::new(py);
    ab.set_item("force", mat(s.absorber_force, n_ab)?)?;
    ab.set_item("draft_gear", mat(s.absorber_draft_gear, n_ab)?)?;
    ab.set_item("tube", mat(s.absorber_tube, n_ab)?)?;
    ab.set_item("broken", mat(s.absorber_broken, n_ab)?)?;
    ab.set_item("work", mat(s.absorber_work, n_ab)?)?;
    ab.set_item("stages", mat(s.absorber_stages, s.n_stage)?)?;
    d.set_item("absorbers", ab)?;
    let e = PyDict::new(py);
    e.set_item("kinetic", vec(s.kinetic))?;
    e.set_item("spring", vec(s.spring))?;
    e.set_item("damper", vec(s.e_damper))?;
    e.set_item("friction", vec(s.e_friction))?;
    e.set_item("brake", vec(s.e_brake))?;
    e.set_item("plastic", vec(s.e_plastic))?;
    e.set_item("balance_error", vec(s.balance_error))?;
    e.set_item("initial", s.initial_energy)?;
    d.set_item("energy", e)?;
    Ok(d)
}

/// Memory `simulate` would take for these arguments, bytes (checked as `simulate` checks them).
#[pyfunction]
pub(crate) fn simulation_bytes(
    scenario: &PyScenario,
    duration: &Bound<'_, PyAny>,
    sample_dt: &Bound<'_, PyAny>,
) -> PyResult<u64> {
    let (duration, sample_dt) = times(duration, sample_dt)?;
    Ok(crate::sim::simulation_bytes(&scenario.inner, duration, sample_dt)?)
}
