//! Vehicles held together by a bilateral structure, and the nonlinear elastic contact law,
//! against closed forms: a Hertz (`k·δ^n`) impact of a mass on a wall reaches
//! `δ_max = ((n+1)·m·v²/(2k))^(1/(n+1))` and lasts `2·(δ_max/v)·∫₀¹ dx/√(1 − x^(n+1))`, and
//! rebounds at the impact speed; a tabulated elastic curve stores its integral; the
//! hysteresis damping takes energy as damper work and the ledger closes; the bilateral crush
//! element is elastic in tension up to its yield force, then flows; validation rejects a
//! vehicle that cannot carry tension; in every preset no structure link opens beyond its
//! elastic range.

use crash_env::physics::{bilateral_crush_force, CrushModel};
use crash_env::scenario::{Carriage, Crush, Elastic, Hysteresis, Interface, Resistance, Train, Vehicle};
use crash_env::{preset, presets, Chunk, Model, Scenario, ValidScenario};
use proptest::prelude::*;

use crate::common::{self, cfg};

/// One mass `m` at `v` into a barrier carrying `law`; no friction.
fn mass_on_wall(m: f64, v: f64, law: Elastic, h: f64) -> ValidScenario {
    let barrier = Interface {
        elastic: Some(law),
        ..Interface::default()
    };
    common::mass_into_barrier(m, 10.0, v, barrier, h)
}

fn power(k: f64, n: f64, hysteresis: Hysteresis, e: f64) -> Elastic {
    Elastic {
        stiffness: k,
        exponent: n,
        curve: None,
        hysteresis,
        restitution: e,
    }
}

/// (largest deflection, contact duration, rebound speed, worst relative ledger error).
fn impact(sc: &ValidScenario) -> (f64, f64, f64, f64) {
    let m = Model::new(sc);
    let mut ch = Chunk::new(&m, 1);
    let (mut d_max, mut t_on, mut worst) = (0.0f64, 0usize, 0.0f64);
    for _ in 0..10_000_000 {
        ch.substep(&m);
        d_max = d_max.max(ch.delta[0]);
        worst = worst.max(ch.ledger(&m, 0).relative_error().abs());
        if ch.delta[0] > 0.0 {
            t_on += 1;
        } else if t_on > 0 {
            break;
        }
    }
    (d_max, t_on as f64 * m.h, -ch.v[0], worst)
}

/// `∫₀¹ dx/√(1 − x^p)`, by the substitution `x = 1 − u²` (no singularity) and the midpoint rule.
fn duration_integral(p: f64) -> f64 {
    let n = 200_000;
    (0..n)
        .map(|i| {
            let u = (i as f64 + 0.5) / n as f64;
            let x: f64 = 1.0 - u * u;
            2.0 * u / (1.0 - x.powf(p)).sqrt() / n as f64
        })
        .sum()
}

#[test]
fn hertz_impact_matches_the_closed_form() {
    for (m, v, k, n) in [
        (4000.0, 22.22, 45e6, 1.5),
        (80_000.0, 10.0, 2e8, 1.5),
        (1000.0, 3.0, 1e6, 1.0),
    ] {
        let (d_max, t, v_out, worst) = impact(&mass_on_wall(m, v, power(k, n, Hysteresis::None, 1.0), 1e-6));
        let want = ((n + 1.0) * m * v * v / (2.0 * k)).powf(1.0 / (n + 1.0));
        let t_want = 2.0 * want / v * duration_integral(n + 1.0);
        assert!((d_max - want).abs() < 1e-4 * want, "n {n}: δ_max {d_max} vs {want}");
        assert!((t - t_want).abs() < 1e-3 * t_want, "n {n}: duration {t} vs {t_want}");
        assert!((v_out - v).abs() < 1e-3 * v, "n {n}: rebound {v_out} vs {v}");
        assert!(worst < 1e-4, "ledger error {worst}");
        if n == 1.0 {
            // The linear spring: half a period, π·√(m/k).
            let half = std::f64::consts::PI * (m / k).sqrt();
            assert!((t - half).abs() < 1e-3 * half, "{t} vs {half}");
        }
    }
}

#[test]
fn ice1_wall_penetration_from_the_exponent() {
    // The peer's ice1 wall, 45e6·δ^1.5 (N, m), under its 4 t front mass alone at 22.22 m/s:
    // 313 mm, where a linear 45 MN/m spring gives v·√(m/k) = 209.5 mm.
    let want = (2.5 * 4000.0 * 22.22f64.powi(2) / (2.0 * 45e6)).powf(0.4);
    assert!((want - 0.3131).abs() < 1e-3, "{want}");
    let (d_lin, ..) = impact(&mass_on_wall(
        4000.0,
        22.22,
        power(45e6, 1.0, Hysteresis::None, 1.0),
        1e-5,
    ));
    assert!(
        (d_lin - 22.22 * (4000.0f64 / 45e6).sqrt()).abs() < 1e-3 * d_lin,
        "{d_lin}"
    );
    let (d_max, ..) = impact(&mass_on_wall(
        4000.0,
        22.22,
        power(45e6, 1.5, Hysteresis::None, 1.0),
        1e-5,
    ));
    assert!((d_max - want).abs() < 1e-3 * want, "{d_max} vs {want}");
}

#[test]
fn hysteresis_damping_dissipates_and_restitution_follows_it() {
    let (m, v, k, n) = (4000.0, 5.0, 45e6, 1.5);
    let (d_el, ..) = impact(&mass_on_wall(m, v, power(k, n, Hysteresis::None, 1.0), 1e-6));
    for model in [Hysteresis::LankaraniNikravesh, Hysteresis::HuntCrossley] {
        let mut last = 1.0;
        for e in [0.95, 0.9, 0.8] {
            let sc = mass_on_wall(m, v, power(k, n, model, e), 1e-6);
            let (d_max, _, v_out, worst) = impact(&sc);
            let e_got = v_out / v;
            // Both laws are derived for e near 1: within 0.02 of the target there, 0.06 at 0.8.
            let tol = if e >= 0.9 { 0.02 } else { 0.06 };
            assert!((e_got - e).abs() < tol, "{model:?} e {e}: got {e_got}");
            assert!(e_got < last, "{model:?}: restitution falls with e");
            last = e_got;
            assert!(d_max < d_el, "damping shortens the penetration");
            assert!(worst < 1e-4, "ledger error {worst}");
            // What the rebound lost went to the damper ledger.
            let model_ = Model::new(&sc);
            let mut ch = Chunk::new(&model_, 1);
            ch.advance(&model_, 200_000);
            let led = ch.ledger(&model_, 0);
            let lost = 0.5 * m * (v * v - led.kinetic * 2.0 / m);
            assert!((led.damper - lost).abs() < 1e-4 * 0.5 * m * v * v, "{led:?}");
        }
    }
}

#[test]
fn tabulated_elastic_curve_stores_its_integral_and_gives_it_back() {
    // The side-buffer pair: 0 -> 1.18 MN over 0.105 m, held beyond. A 20 t mass at 5 m/s holds
    // 250 kJ: 61.95 kJ up to 0.105 m, the rest at 1.18 MN: δ_max = 0.105 + 188.05e3 / 1.18e6.
    let law = Elastic {
        stiffness: 0.0,
        exponent: 1.0,
        curve: Some(vec![[0.0, 0.0], [0.105, 1.18e6]]),
        hysteresis: Hysteresis::None,
        restitution: 1.0,
    };
    assert!((law.energy(0.105) - 0.5 * 0.105 * 1.18e6).abs() < 1e-6);
    assert!((law.energy(0.2) - (0.5 * 0.105 * 1.18e6 + 0.095 * 1.18e6)).abs() < 1e-6);
    assert!((law.energy(0.05) - 0.5 * 0.05 * 0.05 / 0.105 * 1.18e6).abs() < 1e-6);
    let (m, v) = (20_000.0, 5.0);
    let (d_max, _, v_out, worst) = impact(&mass_on_wall(m, v, law, 2e-6));
    let want = 0.105 + (0.5 * m * v * v - 0.5 * 0.105 * 1.18e6) / 1.18e6;
    assert!((d_max - want).abs() < 1e-4 * want, "{d_max} vs {want}");
    assert!((v_out - v).abs() < 1e-3 * v, "elastic: rebound {v_out}");
    assert!(worst < 1e-4, "ledger error {worst}");
}

#[test]
fn bilateral_crush_is_elastic_both_ways_then_flows() {
    let (fy, k) = (8e6, 8e7);
    let cr = CrushModel {
        j: 0,
        curve: vec![[0.0, 0.0], [0.1, fy]],
        k_u: k,
        f_t: fy,
    };
    // Elastic in tension up to -fy, then flowing: p = δ + fy/k.
    assert_eq!(bilateral_crush_force(&cr, -0.05, 0.0), (-4e6, 0.0));
    let (f, p) = bilateral_crush_force(&cr, -0.15, 0.0);
    assert!(f == -fy && (p - (-0.15 + 0.1)).abs() < 1e-15);
    // Back towards zero it unloads elastically from the set p = -0.05, and then in compression
    // the cap is the curve at the elastic deflection: fy after 0.1 m more.
    assert!((bilateral_crush_force(&cr, -0.05, p).0).abs() < 1e-6);
    let (f, p2) = bilateral_crush_force(&cr, 0.06, p);
    assert!(f == fy && (p2 - (0.06 - 0.1)).abs() < 1e-12, "{f} {p2}");
    // A compression set then tension: kinematic, no slack.
    let (f, _) = bilateral_crush_force(&cr, 0.19, 0.1);
    assert!((f - 0.09 * k).abs() < 1e-6 && f < fy);
}

fn two_mass_vehicle(structure: Interface) -> Scenario {
    let mut s = preset("peer-c1-wall").unwrap().into_inner();
    s.trains[0].carriages.truncate(2);
    s.trains[0].vehicles = vec![Vehicle {
        masses: 2,
        structure: Some(structure),
        crush_zone: vec![],
    }];
    s
}

#[test]
fn a_vehicle_that_cannot_carry_tension_is_rejected() {
    let compression_only = Interface {
        crush: Some(Crush {
            curve: vec![[0.0, 0.0], [0.08, 1e7]],
            unloading_stiffness: 1.25e8,
            tension_force: None,
        }),
        ..Interface::default()
    };
    let e = ValidScenario::new(two_mass_vehicle(compression_only.clone()))
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("trains[0].vehicles[0].structure") && e.contains("carry tension"),
        "{e}"
    );
    let e = ValidScenario::new(two_mass_vehicle(Interface::damper(1e6)))
        .unwrap_err()
        .to_string();
    assert!(e.contains("carry tension"), "{e}");
    // A spring, or the crush element made bilateral, carries tension.
    ValidScenario::new(two_mass_vehicle(Interface {
        stiffness: 1e8,
        ..Interface::default()
    }))
    .unwrap();
    let mut bilateral = compression_only;
    bilateral.crush.as_mut().unwrap().tension_force = Some(1e7);
    ValidScenario::new(two_mass_vehicle(bilateral)).unwrap();
    // Masses must add up; crush-zone indices inside the vehicle; no structure for several masses.
    let mut s = two_mass_vehicle(Interface {
        stiffness: 1e8,
        ..Interface::default()
    });
    s.trains[0].vehicles[0].masses = 3;
    assert!(ValidScenario::new(s.clone())
        .unwrap_err()
        .to_string()
        .contains("trains[0].vehicles"));
    s.trains[0].vehicles[0].masses = 2;
    s.trains[0].vehicles[0].crush_zone = vec![2];
    assert!(ValidScenario::new(s.clone())
        .unwrap_err()
        .to_string()
        .contains("vehicles[0].crush_zone[0]"));
    s.trains[0].vehicles[0].crush_zone = vec![0, 1];
    assert!(ValidScenario::new(s.clone())
        .unwrap_err()
        .to_string()
        .contains("survival space"));
    s.trains[0].vehicles[0].crush_zone = vec![];
    s.trains[0].vehicles[0].structure = None;
    assert!(ValidScenario::new(s)
        .unwrap_err()
        .to_string()
        .contains("needs a structure"));
}

/// The one preset whose masses are not grouped into vehicles: the `DampingEN15227-v0` task's
/// earlier scenario, kept as its earlier results were computed on it.
const LUMPED_PRESETS: [&str; 1] = ["lumped-unit-semiactive-36"];

#[test]
fn in_every_preset_the_vehicles_hold_together() {
    for name in presets::NAMES {
        let sc = preset(name).unwrap();
        // (interface, elastic range) of every structure link.
        let mut links = vec![];
        for (j, slot) in sc.interfaces().iter().enumerate() {
            if let Some((t, rest)) = slot
                .field
                .strip_prefix("trains[")
                .and_then(|f| f.split_once("].vehicles["))
            {
                let v: usize = rest.split(']').next().unwrap().parse().unwrap();
                let t: usize = t.parse().unwrap();
                links.push((j, sc.trains[t].vehicles[v].elastic_range()));
            }
        }
        let crash = name.starts_with("en15227") || name.starts_with("peer");
        if LUMPED_PRESETS.contains(&name) || !crash {
            continue;
        }
        assert!(!links.is_empty(), "{name}: its vehicles have structure links");
        let m = Model::new(&sc);
        let mut ch = Chunk::new(&m, 1);
        let steps = (1.0 / m.h).round() as usize;
        let mut worst = 0.0f64;
        for _ in 0..steps {
            ch.substep(&m);
            for &(j, range) in &links {
                assert!(
                    ch.delta[j] >= -range,
                    "{name}: link {j} opens by {} m, beyond its elastic range {range} m",
                    -ch.delta[j]
                );
                // The EN 15227 vehicles stay elastic in compression too (the peer's ice1 car is
                // meant to crush its structure: its wall force passes the yield force).
                assert!(
                    !name.starts_with("en15227") || ch.delta[j] <= range,
                    "{name}: link {j} is compressed by {} m, beyond its elastic range {range} m",
                    ch.delta[j]
                );
                worst = worst.max(-ch.delta[j] / range);
            }
        }
        eprintln!("{name}: largest opening {:.3} of the elastic range", worst);
    }
}

/// A random pair: a vehicle of `n` masses (bilateral elastic-perfectly-plastic structure) at a
/// random speed into a standing one of `n2` masses, through a random elastic contact law (power
/// law or tabulated, either damping), no friction: momentum is conserved.
fn random_pair(n: usize, n2: usize, u: &[f64]) -> Scenario {
    let mut k = 0;
    let mut next = || {
        k += 1;
        u[k % u.len()]
    };
    let vehicle = |n: usize, speed: f64, next: &mut dyn FnMut() -> f64| {
        let fy = 1e6 * (1.0 + 19.0 * next());
        let uy = 0.02 + 0.1 * next();
        Train {
            carriages: (0..n)
                .map(|_| Carriage {
                    mass: 2000.0 + 20_000.0 * next(),
                    length: 4.0,
                    brake_force: 0.0,
                    brake_lag: 0.0,
                })
                .collect(),
            coupler: Interface::default(),
            speed_kmh: speed,
            vehicles: vec![Vehicle {
                masses: n,
                structure: (n > 1).then(|| Interface {
                    crush: Some(Crush {
                        curve: vec![[0.0, 0.0], [uy, fy]],
                        unloading_stiffness: fy / uy,
                        tension_force: Some(fy * (0.5 + next())),
                    }),
                    ..Interface::default()
                }),
                crush_zone: vec![],
            }],
        }
    };
    let striking = vehicle(n, 20.0 + 100.0 * next(), &mut next);
    let standing = vehicle(n2, 0.0, &mut next);
    let hysteresis = [
        Hysteresis::None,
        Hysteresis::HuntCrossley,
        Hysteresis::LankaraniNikravesh,
    ][(next() * 3.0) as usize % 3];
    let law = if next() < 0.5 {
        power(
            1e6 * (1.0 + 100.0 * next()),
            1.0 + 1.5 * next(),
            hysteresis,
            0.3 + 0.7 * next(),
        )
    } else {
        Elastic {
            stiffness: 0.0,
            exponent: 1.0,
            curve: Some(vec![
                [0.0, 0.0],
                [0.05 + 0.1 * next(), 1e6 * (0.5 + 2.0 * next())],
                [0.5, 3e6],
            ]),
            hysteresis,
            restitution: 0.3 + 0.7 * next(),
        }
    };
    let mut sc = Scenario {
        name: "pair".into(),
        description: String::new(),
        trains: vec![striking, standing],
        contact: Interface {
            elastic: Some(law),
            ..Interface::default()
        },
        barrier: None,
        resistance: Resistance {
            mu_s: 0.0,
            mu_k: 0.0,
            ..Default::default()
        },
        adhesion: 0.0,
        g: 9.81,
        substep: 1e-3,
        gap: 0.1 * next(),
    };
    sc.substep = (0.25 * sc.max_stable_substep()).min(1e-4);
    sc
}

proptest! {
    #![proptest_config(cfg(24))]

    /// Random pairs of held-together vehicles through a random elastic contact: state finite, the
    /// contact never pulls, every structure force within [−F_t, F_y], momentum conserved, the
    /// ledger balanced (first order in the substep: within 2 % of the initial energy here).
    #[test]
    fn vehicles_and_contact_laws_keep_the_invariants(
        n in 1usize..=5, n2 in 1usize..=4, u in prop::collection::vec(0.0f64..1.0, 64)
    ) {
        let sc = ValidScenario::new(random_pair(n, n2, &u)).unwrap();
        let m = Model::new(&sc);
        let mut ch = Chunk::new(&m, 1);
        let p0: f64 = (0..m.n_car).map(|i| m.mass[i] * ch.v[i]).sum();
        let contact = n - 1;
        let steps = ((0.5 / m.h).round() as usize).min(200_000);
        let mut worst = 0.0f64;
        for _ in 0..steps {
            ch.substep(&m);
            prop_assert!(ch.force[contact] >= 0.0, "contact pulls: {}", ch.force[contact]);
            for (q, cr) in m.crush.iter().enumerate() {
                let f = ch.crush_f[q];
                prop_assert!(f >= -cr.f_t - 1e-6 && f <= cr.curve[1][1] + 1e-6, "structure force {f}");
            }
            worst = worst.max(ch.ledger(&m, 0).relative_error().abs());
        }
        prop_assert!(ch.v.iter().chain(&ch.x).chain(&ch.delta).all(|x| x.is_finite()));
        let p: f64 = (0..m.n_car).map(|i| m.mass[i] * ch.v[i]).sum();
        prop_assert!((p - p0).abs() <= 1e-9 * p0.abs(), "momentum {p} vs {p0}");
        prop_assert!(worst < 2e-2, "ledger error {worst}");
    }
}
