//! Crush elements against analytic results: a constant-force crush stops a mass after exactly
//! `m·v²/(2F)` (plus the elastic part `F/k_u` at the turning point), unloading gives back only
//! the elastic energy `F²/(2·k_u)`, the crush never recovers, the ledger's plastic term closes the
//! balance, and a scenario without crush elements keeps every bit.

use crash_env::scenario::{Crush, Interface};
use crash_env::{preset, Chunk, Model, ValidScenario};

use crate::common;

/// One carriage of `m` kg at `v` m/s into a fixed barrier through a crush element of constant
/// force `f` and unloading stiffness `k_u`; no friction, no spring, no damper.
fn into_wall(m: f64, v: f64, f: f64, k_u: f64, h: f64) -> ValidScenario {
    let barrier = Interface {
        crush: Some(Crush {
            curve: vec![[0.0, f], [100.0, f]],
            unloading_stiffness: k_u,
            tension_force: None,
        }),
        ..Interface::default()
    };
    common::mass_into_barrier(m, 20.0, v, barrier, h)
}

/// Run until the carriage has left the wall again; (largest deflection, final permanent crush,
/// final speed, worst relative ledger error).
fn run(sc: &ValidScenario) -> (f64, f64, f64, f64) {
    let m = Model::new(sc);
    let mut ch = Chunk::new(&m, 1);
    let (mut d_max, mut worst) = (0.0f64, 0.0f64);
    for _ in 0..2_000_000 {
        ch.substep(&m);
        d_max = d_max.max(ch.delta[0]);
        let led = ch.ledger(&m, 0);
        worst = worst.max(led.relative_error().abs());
        if ch.v[0] < 0.0 && ch.delta[0] < ch.crush_p[0] {
            break;
        }
    }
    (d_max, ch.crush_p[0], ch.v[0], worst)
}

#[test]
fn constant_force_crush_stops_a_mass_after_m_v2_over_2f() {
    let (m, v, f, k_u) = (80_000.0, 10.0, 1.0e6, 1.0e10);
    let (d_max, p, v_end, worst) = run(&into_wall(m, v, f, k_u, 1e-5));
    let crush = m * v * v / (2.0 * f);
    // At the turning point the element holds F/k_u elastically on top of the permanent crush.
    let elastic = f / k_u;
    assert!(
        (d_max - (crush + 0.5 * elastic)).abs() < 1e-4 * crush,
        "{d_max} vs {crush}"
    );
    assert!((p - (crush - 0.5 * elastic)).abs() < 1e-4 * crush, "{p} vs {crush}");
    // Unloading gives back only the elastic part: ½ m v_end² = F²/(2 k_u).
    let rebound = (f * f / (k_u * m)).sqrt();
    assert!((-v_end - rebound).abs() < 0.05 * rebound, "{v_end} vs {rebound}");
    assert!(worst < 1e-3, "ledger error {worst}");
}

#[test]
fn unloading_is_elastic_and_crush_never_recovers() {
    let (m, v, f, k_u) = (20_000.0, 5.0, 4.0e5, 1.0e8);
    let sc = into_wall(m, v, f, k_u, 1e-5);
    let model = Model::new(&sc);
    let mut ch = Chunk::new(&model, 1);
    let mut p_prev = 0.0;
    let mut led = ch.ledger(&model, 0);
    for _ in 0..400_000 {
        ch.substep(&model);
        assert!(ch.crush_p[0] >= p_prev, "permanent crush fell");
        p_prev = ch.crush_p[0];
        led = ch.ledger(&model, 0);
        if ch.v[0] < 0.0 && ch.delta[0] < ch.crush_p[0] {
            break;
        }
    }
    let e0 = 0.5 * m * v * v;
    // What is left as kinetic energy is the elastic part alone; the rest is plastic.
    assert!(
        (led.kinetic - f * f / (2.0 * k_u)).abs() < 0.05 * f * f / (2.0 * k_u),
        "{led:?}"
    );
    assert!((led.plastic - (e0 - f * f / (2.0 * k_u))).abs() < 1e-3 * e0, "{led:?}");
    assert!(led.spring.abs() < 1e-9 * e0, "{led:?}");
}

#[test]
fn ledger_error_shrinks_with_the_substep() {
    let err = |h: f64| run(&into_wall(50_000.0, 12.0, 8.0e5, 5.0e8, h)).3;
    let (coarse, fine) = (err(4e-4), err(1e-4));
    assert!(
        fine <= 0.5 * coarse || fine < 1e-6,
        "{coarse:e} at 4e-4 s, {fine:e} at 1e-4 s"
    );
}

#[test]
fn piecewise_curve_is_followed_while_loading() {
    let curve = vec![[0.0, 0.0], [0.05, 5.0e5], [0.245, 1.05e6], [0.475, 1.35e6]];
    for (d, want) in [
        (-0.1, 0.0),
        (0.0, 0.0),
        (0.025, 2.5e5),
        (0.05, 5.0e5),
        (0.1475, 7.75e5),
        (0.475, 1.35e6),
        (2.0, 1.35e6),
    ] {
        let got = Crush::force_at(&curve, d);
        assert!((got - want).abs() < 1e-6 * want.max(1.0), "F({d}) = {got}, want {want}");
    }
}

#[test]
fn curves_are_validated() {
    let base = preset("default-2v2").unwrap().into_inner();
    for (curve, k_u, field) in [
        (vec![], 1e8, "crush.curve"),
        (vec![[0.1, 1e6]], 1e8, "crush.curve[0][0]"),
        (vec![[0.0, 1e6], [0.0, 2e6]], 1e8, "crush.curve[1][0]"),
        (vec![[0.0, -1.0]], 1e8, "crush.curve[0][1]"),
        (vec![[0.0, 1e6]], 0.0, "crush.unloading_stiffness"),
        (vec![[0.0, f64::NAN]], 1e8, "crush.curve[0][1]"),
    ] {
        let mut s = base.clone();
        s.contact.crush = Some(Crush {
            curve,
            unloading_stiffness: k_u,
            tension_force: None,
        });
        let e = ValidScenario::new(s).unwrap_err().to_string();
        assert!(e.contains(field), "{e}");
    }
}

#[test]
fn without_crush_elements_the_state_has_no_crush_rows() {
    let m = Model::new(&preset("realistic").unwrap());
    let ch = Chunk::new(&m, 7);
    assert!(m.crush.is_empty() && ch.crush_p.is_empty() && ch.e_crush.is_empty());
}
