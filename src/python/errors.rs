//! The one mapping from the core's [`Error`] to Python exceptions, the exception classes, the
//! panic guard and the signal check that long calls use.

use std::panic::{catch_unwind, AssertUnwindSafe};

use pyo3::create_exception;
use pyo3::exceptions::{PyKeyboardInterrupt, PyMemoryError, PyRuntimeError, PyValueError};
use pyo3::prelude::*;

use crate::error::{Domain, Error};

create_exception!(
    crash_env,
    ValidationError,
    PyValueError,
    "Bad input: carries `.field` (what was wrong), `.value` (as given) and `.allowed` (the allowed range or form)."
);
create_exception!(
    crash_env,
    ScenarioError,
    ValidationError,
    "A scenario document or field is invalid."
);
create_exception!(
    crash_env,
    EnvConfigError,
    ValidationError,
    "An env or simulation argument, reset option or seed is invalid, or beyond a resource limit."
);
create_exception!(
    crash_env,
    ActionError,
    ValidationError,
    "An action or control schedule is invalid."
);
create_exception!(
    crash_env,
    StateError,
    ValidationError,
    "A state snapshot does not fit, or the env's state does not allow the call now."
);

impl From<Error> for PyErr {
    fn from(e: Error) -> PyErr {
        let msg = e.to_string();
        match e {
            Error::Invalid {
                domain,
                field,
                value,
                allowed,
                ..
            } => {
                let err = match domain {
                    Domain::Scenario => ScenarioError::new_err(msg),
                    Domain::Config => EnvConfigError::new_err(msg),
                    Domain::Action => ActionError::new_err(msg),
                    Domain::State => StateError::new_err(msg),
                };
                Python::attach(|py| {
                    let v = err.value(py);
                    // Setting attributes on a fresh exception instance cannot fail.
                    let _ = v.setattr("field", field);
                    let _ = v.setattr("value", value);
                    let _ = v.setattr("allowed", allowed);
                });
                err
            }
            Error::Interrupted => PyKeyboardInterrupt::new_err(msg),
            Error::OutOfMemory { .. } => PyMemoryError::new_err(msg),
            Error::Internal(_) => PyRuntimeError::new_err(msg),
        }
    }
}

/// Run `f`, turning a panic into `Error::Internal` with `what` as context.
pub(crate) fn guarded<T>(what: &str, f: impl FnOnce() -> Result<T, Error>) -> Result<T, Error> {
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

/// Long work with the GIL released that stops when Python has a signal to deliver: `f` gets an
/// interrupt check that briefly takes the GIL and runs Python's signal handlers; if one raises
/// (Ctrl-C: `KeyboardInterrupt`), the work stops and that exception is what the call raises.
pub(crate) fn interruptible<T: Send>(
    py: Python<'_>,
    what: &str,
    f: impl FnOnce(&mut dyn FnMut() -> bool) -> Result<T, Error> + Send,
) -> PyResult<T> {
    let mut raised: Option<PyErr> = None;
    let r = py.detach(|| {
        let mut check = || {
            Python::attach(|py| match py.check_signals() {
                Ok(()) => false,
                Err(e) => {
                    raised = Some(e);
                    true
                }
            })
        };
        guarded(what, || f(&mut check))
    });
    match r {
        Err(Error::Interrupted) => Err(raised.unwrap_or_else(|| PyKeyboardInterrupt::new_err("interrupted"))),
        r => Ok(r?),
    }
}

/// The exception the one mapping raises for an invalid `field` of `domain` (`"scenario"`,
/// `"config"`, `"action"` or `"state"`): for the checks that only the Python faces can make.
#[pyfunction]
#[pyo3(signature = (domain, field, value, allowed, message=None))]
pub(crate) fn invalid(
    domain: &str,
    field: String,
    value: String,
    allowed: String,
    message: Option<String>,
) -> PyResult<PyErr> {
    let domain = match domain {
        "scenario" => Domain::Scenario,
        "config" => Domain::Config,
        "action" => Domain::Action,
        "state" => Domain::State,
        _ => {
            return Err(PyValueError::new_err(format!(
                "domain = {domain:?}: must be one of \"scenario\", \"config\", \"action\", \"state\""
            )))
        }
    };
    Ok(match message {
        Some(m) => Error::rejected(domain, field, value, allowed, m),
        None => Error::invalid(domain, field, value, allowed),
    }
    .into())
}

/// Register the exception classes on the module.
pub(crate) fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    let py = m.py();
    m.add("ValidationError", py.get_type::<ValidationError>())?;
    m.add("ScenarioError", py.get_type::<ScenarioError>())?;
    m.add("EnvConfigError", py.get_type::<EnvConfigError>())?;
    m.add("ActionError", py.get_type::<ActionError>())?;
    m.add("StateError", py.get_type::<StateError>())?;
    m.add_function(wrap_pyfunction!(invalid, m)?)?;
    Ok(())
}
