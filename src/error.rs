//! The crate's one error type. The pyo3 layer maps it onto Python exceptions in a single `From`
//! impl (`src/python/mod.rs`): every variant becomes a `ValueError`, except [`Error::Internal`].

use thiserror::Error;

/// Everything that can go wrong in crash_env's core.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum Error {
    /// A scenario or environment field is out of its allowed range.
    #[error("{field} = {value}: {allowed}")]
    Invalid {
        /// Dotted path of the field, e.g. `trains[0].carriages[1].mass`.
        field: String,
        /// The offending value, as the user wrote it.
        value: String,
        /// The allowed range, in words, with units.
        allowed: String,
    },
    /// A scenario document could not be parsed (unknown field, wrong type, bad syntax).
    #[error("{0}")]
    Parse(String),
    /// An unknown preset name.
    #[error("unknown preset {name:?}; known presets: {known}")]
    UnknownPreset {
        /// What was asked for.
        name: String,
        /// Comma-separated list of the built-in presets.
        known: String,
    },
    /// An array handed in has the wrong shape or contains NaN/inf.
    #[error("{0}")]
    BadInput(String),
    /// A bug: something the core guarantees did not hold. Never expected.
    #[error("internal error: {0}")]
    Internal(String),
}

impl Error {
    /// Shorthand for [`Error::Invalid`].
    pub fn invalid(field: impl Into<String>, value: impl ToString, allowed: impl Into<String>) -> Self {
        Error::Invalid {
            field: field.into(),
            value: value.to_string(),
            allowed: allowed.into(),
        }
    }
}

/// Result alias used across the crate.
pub type Result<T> = std::result::Result<T, Error>;
