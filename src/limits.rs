//! Resource limits: how much memory one batch, simulation, file or snapshot may take. Every
//! guarded call estimates the memory it will allocate at its peak (growth, copies, serialised
//! text included) before it allocates anything and is refused beyond the limit, so no input can
//! exhaust the machine's memory; an allocation the system still refuses (an address-space limit)
//! becomes [`Error::OutOfMemory`] rather than an abort.

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::OnceLock;

use crate::error::{Domain, Error, Result};

/// The default memory limit, bytes: 4 GiB. `CRASH_ENV_MAX_BYTES` in the environment sets another
/// at start-up, [`set_max_bytes`] at any time.
pub const DEFAULT_MAX_BYTES: u64 = 4 << 30;

/// The smallest memory limit, bytes: 1 MiB (below it not even a small env fits).
pub const MIN_MAX_BYTES: u64 = 1 << 20;

/// The environment variable that sets the memory limit at start-up.
pub const MAX_BYTES_VAR: &str = "CRASH_ENV_MAX_BYTES";

/// Largest scenario file, bytes.
pub const MAX_FILE_BYTES: u64 = 1 << 20;

/// The limit set by [`set_max_bytes`]; 0 until then.
static SET_BYTES: AtomicU64 = AtomicU64::new(0);

/// The limit `CRASH_ENV_MAX_BYTES` asks for, read once.
static FROM_ENV: OnceLock<Result<u64>> = OnceLock::new();

const ALLOWED: &str = "must be a whole number of bytes (decimal digits only) >= 1048576 (1 MiB) and < 2**64";

/// `CRASH_ENV_MAX_BYTES` as written: decimal digits (surrounding whitespace ignored) for a
/// number of bytes in `[MIN_MAX_BYTES, 2**64)`; anything else (a sign, an exponent, a unit, an
/// empty value, an overflowing number) is an error naming the variable.
pub fn parse_max_bytes(text: &str) -> Result<u64> {
    let t = text.trim();
    let bad = || Error::config(MAX_BYTES_VAR, format!("{text:?}"), ALLOWED);
    if t.is_empty() || !t.bytes().all(|b| b.is_ascii_digit()) {
        return Err(bad());
    }
    let v: u64 = t.parse().map_err(|_| bad())?;
    if v < MIN_MAX_BYTES {
        return Err(bad());
    }
    Ok(v)
}

/// The memory limit in force, bytes: the last [`set_max_bytes`], else `CRASH_ENV_MAX_BYTES`,
/// else [`DEFAULT_MAX_BYTES`]. An invalid `CRASH_ENV_MAX_BYTES` is an error (every guarded call
/// raises it) until [`set_max_bytes`] sets a limit.
pub fn max_bytes() -> Result<u64> {
    match SET_BYTES.load(Ordering::Relaxed) {
        0 => FROM_ENV
            .get_or_init(|| match std::env::var(MAX_BYTES_VAR) {
                Err(std::env::VarError::NotPresent) => Ok(DEFAULT_MAX_BYTES),
                Err(std::env::VarError::NotUnicode(s)) => Err(Error::config(MAX_BYTES_VAR, format!("{s:?}"), ALLOWED)),
                Ok(s) => parse_max_bytes(&s),
            })
            .clone(),
        v => Ok(v),
    }
}

/// Set the memory limit, bytes (at least [`MIN_MAX_BYTES`]).
pub fn set_max_bytes(bytes: u64) -> Result<()> {
    if bytes < MIN_MAX_BYTES {
        return Err(Error::config("max_bytes", bytes, ALLOWED));
    }
    SET_BYTES.store(bytes, Ordering::Relaxed);
    Ok(())
}

/// The message of a limit refusal's allowed range.
pub fn limit_allowed(what: &str, bytes: u64, limit: u64) -> String {
    format!(
        "{what} would need about {}, beyond the memory limit of {} (crash_env.set_memory_limit or CRASH_ENV_MAX_BYTES sets it)",
        gib(bytes),
        gib(limit)
    )
}

/// Refuse `bytes` of `what` beyond the limit, naming `field = value` as the cause.
pub fn check_bytes(field: &str, value: impl ToString, bytes: u64, what: &str) -> Result<()> {
    let limit = max_bytes()?;
    if bytes > limit {
        let value = value.to_string();
        let allowed = limit_allowed(what, bytes, limit);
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

/// A vector with room for exactly `n` values, or [`Error::OutOfMemory`] naming `what` when the
/// system refuses the allocation (instead of the abort of an infallible allocation).
pub fn try_vec<T>(n: usize, what: &str) -> Result<Vec<T>> {
    let mut v = Vec::new();
    try_grow(&mut v, n, what)?;
    Ok(v)
}

/// Room for `more` values beyond `v`'s length, exactly, or [`Error::OutOfMemory`].
pub fn try_grow<T>(v: &mut Vec<T>, more: usize, what: &str) -> Result<()> {
    v.try_reserve_exact(more).map_err(|_| Error::OutOfMemory {
        what: what.to_string(),
        bytes: (more as u64).saturating_mul(std::mem::size_of::<T>() as u64),
    })
}

/// Counts the bytes written to it and keeps nothing: the size of a text before it is built.
#[derive(Debug, Default, Clone, Copy)]
pub struct ByteCount(pub u64);

impl std::io::Write for ByteCount {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        self.0 += buf.len() as u64;
        Ok(buf.len())
    }
    fn flush(&mut self) -> std::io::Result<()> {
        Ok(())
    }
}

/// At least the number of values (scalars and containers) in a JSON text: every value but the
/// first follows a `,`, a `[` or a `:`, so their count plus one bounds it (text inside strings
/// only adds to the bound). One pass that the compiler vectorises: a bound on what parsing the
/// text can allocate, before it is parsed.
pub fn json_values_bound(text: &[u8]) -> u64 {
    1 + text.iter().filter(|&&b| b == b',' || b == b'[' || b == b':').count() as u64
}

fn gib(bytes: u64) -> String {
    format!("{:.3} GiB", bytes as f64 / (1u64 << 30) as f64)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_variable_is_parsed_strictly() {
        assert_eq!(parse_max_bytes("1048576").unwrap(), 1 << 20);
        assert_eq!(parse_max_bytes(" 536870912\n").unwrap(), 512 << 20);
        assert_eq!(parse_max_bytes("18446744073709551615").unwrap(), u64::MAX);
        for bad in [
            "",
            " ",
            "abc",
            "-1",
            "+5000000",
            "1e9",
            "512MiB",
            "1_000_000_000",
            "0x100000",
            "1048575",
            "1",
            "0",
            "18446744073709551616",
            "99999999999999999999999",
            "1.5e6",
            "2097152.0",
        ] {
            let e = parse_max_bytes(bad).unwrap_err();
            match &e {
                Error::Invalid { field, allowed, .. } => {
                    assert_eq!(field, MAX_BYTES_VAR, "{bad:?}");
                    assert!(allowed.contains("1048576") && allowed.contains("2**64"), "{e}");
                }
                _ => panic!("{bad:?}: {e}"),
            }
        }
    }

    #[test]
    fn the_floor_is_the_same_for_the_variable_and_the_setter() {
        assert!(set_max_bytes(MIN_MAX_BYTES - 1).is_err());
        assert!(parse_max_bytes(&(MIN_MAX_BYTES - 1).to_string()).is_err());
        assert!(parse_max_bytes(&MIN_MAX_BYTES.to_string()).is_ok());
    }

    #[test]
    fn json_values_are_bounded() {
        let text = br#"[{"x":[1.5,-2e-3,0],"s\"k":"a,1","b":true,"n":null}]"#;
        let values = 1 + 1 + 1 + 3 + 3; // the list, the dict, "x"'s list and its 3 numbers, 3 more
        assert!(json_values_bound(text) >= values);
        let v = vec![1.0f64, 2.5, 1e300];
        let mut w = ByteCount::default();
        serde_json::to_writer(&mut w, &v).unwrap();
        assert_eq!(w.0, serde_json::to_vec(&v).unwrap().len() as u64);
        assert_eq!(json_values_bound(b"[1,2,3]"), 4);
    }

    #[test]
    fn a_refused_allocation_is_an_error_not_an_abort() {
        let e = try_vec::<u64>(usize::MAX / 4, "a test buffer").unwrap_err();
        assert!(matches!(e, Error::OutOfMemory { .. }), "{e}");
    }
}
