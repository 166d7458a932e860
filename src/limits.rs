//! Resource limits: how much memory one batch, simulation, file or snapshot may take. Sizes are
//! estimated before anything is allocated and refused beyond the limit, so no input can exhaust
//! the machine's memory.

use std::sync::atomic::{AtomicU64, Ordering};

use crate::error::{Domain, Error, Result};

/// The default memory limit, bytes: 4 GiB. `CRASH_ENV_MAX_BYTES` in the environment sets another
/// at start-up, [`set_max_bytes`] at any time.
pub const DEFAULT_MAX_BYTES: u64 = 4 << 30;

/// Largest scenario file, bytes.
pub const MAX_FILE_BYTES: u64 = 1 << 20;

/// 0 until first read.
static MAX_BYTES: AtomicU64 = AtomicU64::new(0);

/// The memory limit in force, bytes.
pub fn max_bytes() -> u64 {
    match MAX_BYTES.load(Ordering::Relaxed) {
        0 => {
            let v = std::env::var("CRASH_ENV_MAX_BYTES")
                .ok()
                .and_then(|s| s.trim().parse::<u64>().ok())
                .filter(|&v| v > 0)
                .unwrap_or(DEFAULT_MAX_BYTES);
            MAX_BYTES.store(v, Ordering::Relaxed);
            v
        }
        v => v,
    }
}

/// Set the memory limit, bytes (at least 1 MiB).
pub fn set_max_bytes(bytes: u64) -> Result<()> {
    if bytes < 1 << 20 {
        return Err(Error::config("max_bytes", bytes, "must be at least 1048576 (1 MiB)"));
    }
    MAX_BYTES.store(bytes, Ordering::Relaxed);
    Ok(())
}

/// Refuse `bytes` of `what` beyond the limit, naming `field = value` as the cause.
pub fn check_bytes(field: &str, value: impl ToString, bytes: u64, what: &str) -> Result<()> {
    let limit = max_bytes();
    if bytes > limit {
        let value = value.to_string();
        let allowed = format!(
            "{what} would need about {}, beyond the memory limit of {} (crash_env.set_memory_limit or CRASH_ENV_MAX_BYTES sets it)",
            gib(bytes),
            gib(limit)
        );
        return Err(Error::rejected(
            Domain::Config,
            field,
            &value,
            &allowed,
            format!("{field} = {value}: {allowed}"),
        ));
    }
    Ok(())
}

fn gib(bytes: u64) -> String {
    format!("{:.3} GiB", bytes as f64 / (1u64 << 30) as f64)
}
