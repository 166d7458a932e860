//! The crate's one error type. The pyo3 layer maps it onto Python exceptions in a single `From`
//! impl (`src/python/errors.rs`): an [`Error::Invalid`] becomes the `ValueError` subclass of its
//! [`Domain`], carrying the field, the value and the allowed range.

/// What part of the input an error is about; it picks the Python exception class.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Domain {
    /// A scenario document or field (`ScenarioError`).
    Scenario,
    /// An environment or simulation argument, reset option or seed (`EnvConfigError`).
    Config,
    /// An action or control schedule (`ActionError`).
    Action,
    /// A state snapshot, or a call the env's state does not allow now (`StateError`).
    State,
}

/// Everything that can go wrong in crash_env's core.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum Error {
    /// Input out of its allowed range, or not of the allowed form.
    #[error("{}", invalid_message(.field, .value, .allowed, .message))]
    Invalid {
        /// Which part of the input.
        domain: Domain,
        /// Dotted path of the field, e.g. `trains[0].carriages[1].mass`.
        field: String,
        /// The offending value, as the user wrote it (compactly for numbers).
        value: String,
        /// The allowed range or form, in words, with units.
        allowed: String,
        /// The whole message, where it is not `"{field} = {value}: {allowed}"`.
        message: Option<String>,
    },
    /// Long work stopped because the caller asked (a signal, in Python: Ctrl-C).
    #[error("interrupted")]
    Interrupted,
    /// An allocation the memory limit admitted was refused by the system (an address-space
    /// limit, an overcommitted machine): in Python, `MemoryError`. Nothing changed.
    #[error("out of memory: {what} needs {bytes} bytes more, which the system refused")]
    OutOfMemory {
        /// What was being allocated.
        what: String,
        /// How much, bytes.
        bytes: u64,
    },
    /// A bug: something the core guarantees did not hold. Never expected.
    #[error("internal error: {0}")]
    Internal(String),
}

fn invalid_message(field: &str, value: &str, allowed: &str, message: &Option<String>) -> String {
    match message {
        Some(m) => m.clone(),
        None => format!("{field} = {value}: {allowed}"),
    }
}

impl Error {
    /// A field of `domain` out of range: `"{field} = {value}: {allowed}"`.
    pub fn invalid(domain: Domain, field: impl Into<String>, value: impl ToString, allowed: impl Into<String>) -> Self {
        Error::Invalid {
            domain,
            field: field.into(),
            value: value.to_string(),
            allowed: allowed.into(),
            message: None,
        }
    }

    /// Input of `domain` rejected with a message of its own.
    pub fn rejected(
        domain: Domain,
        field: impl Into<String>,
        value: impl ToString,
        allowed: impl Into<String>,
        message: impl Into<String>,
    ) -> Self {
        Error::Invalid {
            domain,
            field: field.into(),
            value: value.to_string(),
            allowed: allowed.into(),
            message: Some(message.into()),
        }
    }

    /// A scenario field out of range.
    pub fn scenario(field: impl Into<String>, value: impl ToString, allowed: impl Into<String>) -> Self {
        Self::invalid(Domain::Scenario, field, value, allowed)
    }

    /// An environment or simulation argument out of range.
    pub fn config(field: impl Into<String>, value: impl ToString, allowed: impl Into<String>) -> Self {
        Self::invalid(Domain::Config, field, value, allowed)
    }

    /// The same error with `context: ` before its message (fields, value and range kept).
    pub fn context(self, context: &str) -> Self {
        let message = format!("{context}: {self}");
        match self {
            Error::Invalid {
                domain,
                field,
                value,
                allowed,
                ..
            } => Error::rejected(domain, field, value, allowed, message),
            e => e,
        }
    }

    /// The domain, for an [`Error::Invalid`].
    pub fn domain(&self) -> Option<Domain> {
        match self {
            Error::Invalid { domain, .. } => Some(*domain),
            _ => None,
        }
    }
}

/// A number as an error message shows it: plain where that is short, in exponent form for very
/// large or small magnitudes (so `1e300` is not printed as a 301-digit integer).
pub fn num(x: f64) -> String {
    let a = x.abs();
    if x.is_finite() && a != 0.0 && !(1e-4..1e15).contains(&a) {
        format!("{x:e}")
    } else {
        format!("{x}")
    }
}

/// Result alias used across the crate.
pub type Result<T> = std::result::Result<T, Error>;
