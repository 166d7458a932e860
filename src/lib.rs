//! crash_env's core: a one-dimensional lumped-mass model of a rear-end train collision
//! (carriages, couplers, dampers, Coulomb stick-slip friction, brakes), the episode logic of the
//! reinforcement-learning environment, and a batch of environments stepped on a thread pool.
//!
//! Everything here is plain Rust; the Python binding lives in `python/` behind the `python`
//! feature.
#![warn(missing_docs)]

pub mod batch;
pub mod env;
pub mod error;
pub mod limits;
pub mod physics;
pub mod presets;
pub mod scenario;
pub mod sim;

// The unit tests leave the binding out (it has none of its own; the Python tests exercise it), so
// `cargo test --features python` compiles it once, in the library, and not again in the test build.
#[cfg(all(feature = "python", not(test)))]
mod python;

pub use batch::Batch;
pub use env::{ActionMode, Autoreset, EnvConfig, EnvSpec, Info, ResetOptions};
pub use error::{Error, Result};
pub use physics::{Chunk, Ledger, Model};
pub use presets::preset;
pub use scenario::{Scenario, ValidScenario};
pub use sim::{simulate, simulate_with, Controls, Series};
