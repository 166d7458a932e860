//! Shared by the property-test binaries.

use proptest::test_runner::Config;

/// Proptest settings: `default_cases` cases unless `PROPTEST_CASES` says otherwise (the long fuzz
/// runs set it), and no failure-persistence files (shrunk failures are pinned as tests instead).
pub fn cfg(default_cases: u32) -> Config {
    let cases = std::env::var("PROPTEST_CASES")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(default_cases);
    Config {
        cases,
        failure_persistence: None,
        ..Config::default()
    }
}
