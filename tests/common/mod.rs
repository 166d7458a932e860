//! Shared by the test binaries.

use crash_env::scenario::{Carriage, Interface, Resistance, Train};
use crash_env::{Scenario, ValidScenario};
use proptest::test_runner::Config;

/// Proptest settings: `default_cases` cases unless `PROPTEST_CASES` says otherwise (the long fuzz
/// runs set it), and no failure-persistence files (shrunk failures are pinned as tests instead).
#[allow(dead_code)] // not every test binary that shares this module uses it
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

/// One carriage of `m` kg and `length` m at `v` m/s into a fixed barrier through the interface
/// `barrier`; no friction, no gap, substep `h`: the closed-form cases of the element tests.
#[allow(dead_code)] // not every test binary that shares this module uses it
pub fn mass_into_barrier(m: f64, length: f64, v: f64, barrier: Interface, h: f64) -> ValidScenario {
    ValidScenario::new(Scenario {
        name: "one mass into a barrier".into(),
        description: String::new(),
        trains: vec![Train {
            carriages: vec![Carriage {
                mass: m,
                length,
                brake_force: 0.0,
                brake_lag: 0.0,
            }],
            coupler: Interface::default(),
            speed_kmh: v * 3.6,
            vehicles: vec![],
        }],
        contact: Interface::default(),
        barrier: Some(barrier),
        resistance: Resistance {
            mu_s: 0.0,
            mu_k: 0.0,
            ..Default::default()
        },
        adhesion: 0.0,
        g: 9.81,
        substep: h,
        gap: 0.0,
    })
    .unwrap()
}
