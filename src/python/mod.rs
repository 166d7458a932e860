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
fn memory_limit() -> u64 {
    crate::limits::max_bytes()
}

/// Set the memory limit, bytes (at least 1 MiB); returns the previous one.
#[pyfunction]
fn set_memory_limit(max_bytes: u64) -> PyResult<u64> {
    let old = crate::limits::max_bytes();
    crate::limits::set_max_bytes(max_bytes)?;
    Ok(old)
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
    m.add_function(wrap_pyfunction!(set_memory_limit, m)?)?;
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
