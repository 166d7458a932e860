//! The pyo3 binding, `crash_env._core`: the only place that knows about Python. It converts
//! arguments and calls the core, one file per concept: errors (the one error mapping), convert
//! (Python values into the core's types), scenario, batch (the native env batch) and simulate.

mod batch;
mod convert;
mod errors;
mod scenario;
mod simulate;

use pyo3::prelude::*;

use crate::error::Error;
use crate::presets as preset_lib;

/// Self-test of the panic guard: panics inside it, which must surface as a `RuntimeError`.
#[pyfunction]
fn _panic_self_test() -> PyResult<()> {
    errors::guarded("panic self-test", || -> Result<(), Error> {
        panic!("deliberate panic")
    })?;
    Ok(())
}

/// Names of the built-in presets.
#[pyfunction]
fn presets() -> Vec<&'static str> {
    preset_lib::NAMES.to_vec()
}

/// The memory limit in force, bytes: batches, simulations, files and snapshots are refused
/// beyond it, before anything is allocated.
#[pyfunction]
fn memory_limit() -> PyResult<u64> {
    Ok(crate::limits::max_bytes()?)
}

/// Set the memory limit, bytes (an integer >= 1 MiB and < 2**64); returns the previous one
/// (None if `CRASH_ENV_MAX_BYTES` was invalid).
#[pyfunction]
fn set_memory_limit(max_bytes: &Bound<'_, PyAny>) -> PyResult<Option<u64>> {
    use crate::limits::{set_max_bytes, MIN_MAX_BYTES};
    let bytes = convert::count(
        max_bytes,
        "max_bytes",
        MIN_MAX_BYTES,
        u64::MAX,
        "must be a whole number of bytes >= 1048576 (1 MiB) and < 2**64",
    )?;
    let old = crate::limits::max_bytes().ok();
    set_max_bytes(bytes)?;
    Ok(old)
}

/// Refuse `bytes` of `what` beyond the memory limit, naming `field = value` (for the Python
/// faces' own work, such as the crashworthiness report's, under the same rule as the core's).
#[pyfunction]
fn check_memory(field: &str, value: &str, bytes: u64, what: &str) -> PyResult<()> {
    Ok(crate::limits::check_bytes(field, value, bytes, what)?)
}

/// Control steps of an episode at most for a time limit and a control step (s): where the env
/// truncates itself.
#[pyfunction]
fn max_episode_steps(max_time: f64, control_dt: f64) -> u32 {
    crate::env::max_steps_of(max_time, control_dt)
}

/// The native module.
#[pymodule]
fn _core(m: &Bound<'_, PyModule>) -> PyResult<()> {
    errors::register(m)?;
    m.add_class::<scenario::PyScenario>()?;
    m.add_class::<batch::PyBatch>()?;
    m.add_function(wrap_pyfunction!(presets, m)?)?;
    m.add_function(wrap_pyfunction!(simulate::simulate, m)?)?;
    m.add_function(wrap_pyfunction!(batch::env_defaults, m)?)?;
    m.add_function(wrap_pyfunction!(memory_limit, m)?)?;
    m.add_function(wrap_pyfunction!(max_episode_steps, m)?)?;
    m.add_function(wrap_pyfunction!(set_memory_limit, m)?)?;
    m.add_function(wrap_pyfunction!(check_memory, m)?)?;
    m.add_function(wrap_pyfunction!(simulate::simulation_bytes, m)?)?;
    m.add_function(wrap_pyfunction!(_panic_self_test, m)?)?;
    m.add("DEFAULT_SCENARIO", preset_lib::DEFAULT)?;
    m.add("SETTLED_RATE", crate::env::SETTLED_RATE)?;
    m.add("PEAK_SCALE_G", crate::env::PEAK_SCALE_G)?;
    m.add("OBS_BOUND", crate::env::OBS_BOUND)?;
    m.add("MAX_ENVS", crate::batch::MAX_ENVS)?;
    m.add("MAX_THREADS", crate::batch::MAX_THREADS)?;
    m.add("ENV_KEYS", {
        let mut keys = vec!["scenario"];
        keys.extend(crate::env::EnvConfig::KEYS);
        keys
    })?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    Ok(())
}
