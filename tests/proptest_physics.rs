//! Property tests of the physics core over random valid scenarios and random commands (the
//! invariants in docs/robustness.md): all state finite, resistance never accelerates a carriage,
//! contacts never pull, a carriage under a force below its static capacity stays exactly at rest,
//! the energy ledger balances (and its error shrinks with the substep), momentum is conserved
//! without friction, brakes and barrier.
//!
//! Scenarios: 1–2 trains of 1–6 carriages, log-uniform masses (5–100 t), random couplers and
//! contact (spring, damper, stroke, end stop, semi-active range), optional barrier, Coulomb and
//! Davis resistance, brakes, gaps and speeds; substep `min(1 ms, ½·max_stable_substep)`.
//!
//! Cases per property: 24 by default (about 10 s in release); `PROPTEST_CASES=2000 cargo test
//! --release --test integration proptest_physics::` for a long run.
//!
//! Energy tolerance: the ledger's relative balance error `|K + U + dissipated − E0| / E0` is
//! first order in the substep. Over random scenarios at h = 1 ms it stays below [`LEDGER_TOL`] =
//! 0.15 at every substep of a 1 s run (measured over 2000 cases: median 6e-4, 90th percentile
//! 6e-3, worst 0.11: light 5 t carriages on stiff, lightly damped couplers with friction and
//! brakes); on the built-in presets it stays below [`PRESET_LEDGER_TOL`] = 2e-2. It shrinks with
//! the substep: at `h/4` it is at most 0.5× the error at `h` (measured: ≈ ¼) whenever the error at
//! `h` is resolvable (above 1e-6).

use crash_env::physics::{interface_force, project};
use crash_env::scenario::{Carriage, Interface, Resistance, SemiActive, Train};
use crash_env::{Chunk, Model, Scenario, ValidScenario};
use proptest::prelude::*;

use crate::common::cfg;

/// Relative energy-balance tolerance at substep ≤ 1 ms, random scenarios.
const LEDGER_TOL: f64 = 0.15;
/// Relative energy-balance tolerance at 1 ms on the built-in presets.
const PRESET_LEDGER_TOL: f64 = 2e-2;
/// The ledger is checked relative to the initial energy when that is at least 1 J: a carriage
/// that stops within a substep is charged `m·(v* − 0)·0 = 0` of friction work, so its last
/// `½·m·v*²` goes missing from the ledger (negligible unless the whole initial energy is that small).
const MIN_ENERGY: f64 = 1.0;
/// Relative momentum tolerance without friction, brakes and barrier.
const MOMENTUM_TOL: f64 = 1e-9;
/// Physical time simulated per case, s.
const DURATION: f64 = 1.0;
/// Substeps per control step (commands change every `N_SUB` substeps).
const N_SUB: usize = 10;

/// Reads numbers in [0, 1) from the strategy's vector, cyclically.
struct Draw<'a> {
    u: &'a [f64],
    k: usize,
}

impl Draw<'_> {
    fn next(&mut self) -> f64 {
        let x = self.u[self.k % self.u.len()];
        self.k += 1;
        x
    }
    fn range(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.next()
    }
    fn log(&mut self, lo: f64, hi: f64) -> f64 {
        (lo.ln() + (hi.ln() - lo.ln()) * self.next()).exp()
    }
    fn chance(&mut self, p: f64) -> bool {
        self.next() < p
    }
}

fn interface(d: &mut Draw<'_>) -> Interface {
    let semi = d.chance(0.5);
    let mut i = Interface {
        stiffness: if d.chance(0.6) { d.log(1e4, 2e7) } else { 0.0 },
        damping: if d.chance(0.8) { d.log(1e3, 1e6) } else { 0.0 },
        stroke: if d.chance(0.7) { Some(d.range(0.05, 1.0)) } else { None },
        end_stop_stiffness: d.log(1e6, 1e8),
        end_stop_damping: if d.chance(0.5) { d.log(1e3, 1e6) } else { 0.0 },
        semi_active: None,
        crush: None,
        elastic: None,
        absorbers: vec![],
    };
    if semi {
        let c_min = d.log(1e3, 1e5);
        let c_max = c_min * d.log(1.0, 100.0);
        i.damping = c_min * (c_max / c_min).powf(d.next());
        i.semi_active = Some(SemiActive {
            c_min,
            c_max,
            lag: d.range(0.0, 0.05),
        });
    }
    i
}

/// A random valid scenario: `cars[t]` carriages in train `t`.
fn scenario(cars: &[usize], u: &[f64]) -> Scenario {
    let mut d = Draw { u, k: 0 };
    let trains = cars
        .iter()
        .enumerate()
        .map(|(t, &n)| Train {
            carriages: (0..n)
                .map(|_| Carriage {
                    mass: d.log(5e3, 1e5),
                    length: d.range(5.0, 30.0),
                    brake_force: if d.chance(0.7) { d.range(0.0, 3e5) } else { 0.0 },
                    brake_lag: d.range(0.0, 2.0),
                })
                .collect(),
            coupler: interface(&mut d),
            speed_kmh: if t == 0 {
                d.range(0.0, 100.0)
            } else {
                d.range(-30.0, 30.0)
            },
            vehicles: vec![],
        })
        .collect();
    let mu_k = d.range(0.0, 0.2);
    let davis = d.chance(0.3);
    let mut sc = Scenario {
        name: "prop".into(),
        description: String::new(),
        trains,
        contact: interface(&mut d),
        barrier: if d.chance(0.3) { Some(interface(&mut d)) } else { None },
        resistance: Resistance {
            mu_k,
            mu_s: mu_k + d.range(0.0, 0.2),
            davis_a: if davis { d.range(0.0, 20.0) } else { 0.0 },
            davis_b: if davis { d.range(0.0, 1.0) } else { 0.0 },
            davis_c: if davis { d.range(0.0, 0.05) } else { 0.0 },
        },
        adhesion: d.range(0.0, 0.3),
        g: 9.81,
        substep: 1e-3,
        gap: if d.chance(0.5) { 0.0 } else { d.range(0.0, 1.0) },
    };
    sc.substep = (0.5 * sc.max_stable_substep()).min(1e-3);
    sc.validate().expect("generated scenarios are valid");
    sc
}

/// A generated scenario as the model takes it (generated scenarios are valid).
fn valid(sc: &Scenario) -> ValidScenario {
    ValidScenario::new(sc.clone()).expect("generated scenarios are valid")
}

/// The same scenario without friction, Davis terms, brakes and barrier.
fn frictionless(mut sc: Scenario) -> Scenario {
    sc.resistance = Resistance {
        mu_s: 0.0,
        mu_k: 0.0,
        davis_a: 0.0,
        davis_b: 0.0,
        davis_c: 0.0,
    };
    sc.barrier = None;
    for t in &mut sc.trains {
        for c in &mut t.carriages {
            c.brake_force = 0.0;
        }
    }
    sc.substep = (0.5 * sc.max_stable_substep()).min(1e-3);
    sc.validate().unwrap();
    sc
}

fn scenarios() -> impl Strategy<Value = Scenario> {
    (
        prop::collection::vec(1usize..=6, 1..=2),
        prop::collection::vec(0.0f64..1.0, 128),
    )
        .prop_map(|(cars, u)| scenario(&cars, &u))
}

fn commands() -> impl Strategy<Value = Vec<f64>> {
    prop::collection::vec(0.0f64..1.0, 1..48)
}

/// Apply control step `k`'s commands: damping log-scaled over each semi-active range, brakes in [0, 1].
fn command(m: &Model, ch: &mut Chunk, cmd: &[f64], k: usize) {
    let mut q = k * (m.semi.len() + m.n_trains);
    let mut next = || {
        q += 1;
        cmd[q % cmd.len()]
    };
    for &j in &m.semi {
        let (lo, hi) = (m.c_min[j], m.c_max[j]);
        let c = lo * (hi / lo).powf(next());
        ch.set_damping(m, 0, j, c);
    }
    for t in 0..m.n_trains {
        ch.set_brake(0, t, next());
    }
}

fn n_steps(m: &Model) -> usize {
    ((DURATION / m.h).round() as usize).min(60_000)
}

/// Net non-resistive force on carriage `i` in the last substep, summed as the core sums it.
fn net_force(m: &Model, ch: &Chunk, i: usize) -> f64 {
    let mut f = 0.0;
    if i > 0 {
        f += ch.force[i - 1];
    }
    if i < m.n_if {
        f -= ch.force[i];
    }
    f
}

fn all_finite(ch: &Chunk) -> bool {
    [
        &ch.x,
        &ch.v,
        &ch.delta,
        &ch.force,
        &ch.c,
        &ch.u,
        &ch.e_damper,
        &ch.e_friction,
        &ch.e_brake,
    ]
    .iter()
    .all(|v| v.iter().all(|x| x.is_finite()))
}

/// Largest relative ledger error over a run at substep `h` (commands held per 10 ms).
fn max_ledger_error(sc: &Scenario, cmd: &[f64]) -> f64 {
    let m = Model::new(&valid(sc));
    let mut ch = Chunk::new(&m, 1);
    let per_cmd = (0.01 / m.h).round().max(1.0) as usize;
    let mut worst: f64 = 0.0;
    for s in 0..n_steps(&m) {
        if s % per_cmd == 0 {
            command(&m, &mut ch, cmd, s / per_cmd);
        }
        ch.substep(&m);
        if ch.e_initial[0] >= MIN_ENERGY {
            worst = worst.max(ch.ledger(&m, 0).relative_error().abs());
        }
    }
    worst
}

fn momentum(m: &Model, ch: &Chunk) -> f64 {
    (0..m.n_car).map(|i| m.mass[i] * ch.v[i]).sum()
}

proptest! {
    #![proptest_config(cfg(24))]

    /// Every substep along a random trajectory: state finite, the projection never lets resistance
    /// accelerate a carriage or flip its direction, contacts push only, a carriage at rest under
    /// a force within its static capacity stays exactly at rest, the ledger balances.
    #[test]
    fn trajectory_invariants(sc in scenarios(), cmd in commands()) {
        let m = Model::new(&valid(&sc));
        let mut ch = Chunk::new(&m, 1);
        let mut v_old = ch.v.clone();
        let mut worst: f64 = 0.0;
        for s in 0..n_steps(&m) {
            if s % N_SUB == 0 {
                command(&m, &mut ch, &cmd, s / N_SUB);
            }
            v_old.copy_from_slice(&ch.v);
            ch.substep(&m);
            prop_assert!(all_finite(&ch), "non-finite state at substep {s}: {ch:?}");
            for j in 0..m.n_if {
                if m.is_contact[j] {
                    prop_assert!(ch.force[j] >= 0.0, "contact {j} pulls: {} N at substep {s}", ch.force[j]);
                }
            }
            #[allow(clippy::needless_range_loop)]
            for i in 0..m.n_car {
                let f = net_force(&m, &ch, i);
                let v_star = v_old[i] + m.h * f * m.inv_mass[i];
                let v_new = ch.v[i];
                prop_assert!(v_new.abs() <= v_star.abs(),
                    "carriage {i} accelerated by resistance: v* = {v_star}, v = {v_new} (substep {s})");
                prop_assert!(v_new * v_star >= 0.0, "carriage {i} flipped: v* = {v_star}, v = {v_new}");
                let capacity = m.r_static[i] + ch.u[i] * m.brake_max[i];
                if v_old[i] == 0.0 && f.abs() <= capacity {
                    prop_assert_eq!(v_new, 0.0, "carriage {} at rest under {} N <= {} N moved", i, f, capacity);
                }
            }
            if ch.e_initial[0] >= MIN_ENERGY {
                worst = worst.max(ch.ledger(&m, 0).relative_error().abs());
            }
        }
        prop_assert!(worst <= LEDGER_TOL, "relative ledger error {worst:.3e} > {LEDGER_TOL} (h = {})\n{}", m.h, valid(&sc).to_toml());
    }

    /// The ledger error shrinks with the substep (first order): at h/4 at most half of that at h.
    #[test]
    fn ledger_error_shrinks_with_substep(sc in scenarios(), cmd in commands()) {
        let e1 = max_ledger_error(&sc, &cmd);
        let mut fine = sc.clone();
        fine.substep = sc.substep / 4.0;
        let e4 = max_ledger_error(&fine, &cmd);
        prop_assert!(e4 <= 0.5 * e1 || e1 < 1e-6, "error {e1:.3e} at h = {}, {e4:.3e} at h/4", sc.substep);
    }

    /// The projection on its own, over arbitrary inputs.
    #[test]
    fn projection_never_accelerates(
        v in prop_oneof![Just(0.0), -50.0f64..50.0, -1e-4f64..1e-4],
        f in prop_oneof![Just(0.0), -1e7f64..1e7, -1e3f64..1e3],
        h in 1e-6f64..1e-2,
        m_inv in 1e-6f64..1e-3,
        r_static in prop_oneof![Just(0.0), 0.0f64..3e5],
        r_kin in prop_oneof![Just(0.0), 0.0f64..3e5],
    ) {
        let vs = v + h * f * m_inv;
        let vn = project(v, f, h, m_inv, r_static, r_kin);
        prop_assert!(vn.is_finite());
        prop_assert!(vn.abs() <= vs.abs(), "v = {v}, v* = {vs}, v_new = {vn}");
        prop_assert!(vn * vs >= 0.0, "sign flip: v* = {vs}, v_new = {vn}");
        if v == 0.0 && f.abs() <= r_static {
            prop_assert_eq!(vn, 0.0);
        }
        // Sliding on, same direction, resistance small enough not to stop it: exactly kinetic.
        if v != 0.0 && vs * v > 0.0 && (vs.abs() - h * r_kin * m_inv) > 1e-9 * vs.abs() {
            let want = vs - v.signum() * h * r_kin * m_inv;
            prop_assert!((vn - want).abs() <= 1e-12 * vs.abs(), "v_new = {vn}, want {want}");
        }
    }

    /// Interface elements: contacts never pull and are slack while open; inside the stroke a
    /// coupler is exactly k·δ + c·δ̇; the end-stop flag says whether the stroke is exceeded.
    #[test]
    fn interface_force_laws(
        contact in any::<bool>(),
        k in 0.0f64..1e8, c in 0.0f64..1e7, s in 0.01f64..2.0, ks in 0.0f64..1e9, cs in 0.0f64..1e7,
        d in -3.0f64..3.0, rate in -40.0f64..40.0,
    ) {
        let (f, fel, stop) = interface_force(contact, k, c, s, ks, cs, d, rate);
        prop_assert!(f.is_finite() && fel.is_finite());
        if contact {
            prop_assert!(f >= 0.0, "contact pulls: {f}");
            if d <= 0.0 {
                prop_assert_eq!((f, fel, stop), (0.0, 0.0, false));
            }
            prop_assert_eq!(stop, d > s);
        } else {
            prop_assert_eq!(stop, d.abs() > s);
            if d.abs() <= s {
                prop_assert_eq!(f, k * d + c * rate);
                prop_assert_eq!(fel, k * d);
            }
        }
    }

    /// A carriage pushed by less than its static capacity never moves, whatever the force's history.
    #[test]
    fn stuck_below_static_capacity(
        forces in prop::collection::vec(-1.0f64..1.0, 1..200),
        h in 1e-5f64..1e-2, m_inv in 1e-6f64..1e-3, r_static in 0.0f64..3e5, kin_frac in 0.0f64..1.0,
    ) {
        let mut v = 0.0;
        for x in forces {
            v = project(v, x * r_static, h, m_inv, r_static, kin_frac * r_static);
            prop_assert_eq!(v, 0.0);
        }
    }
}

/// Without friction, brakes and barrier the interface forces are internal: total momentum is
/// conserved to rounding over whole trajectories, rebounds (carriages reversing) included.
#[test]
fn momentum_conserved_without_friction() {
    let mut runner = proptest::test_runner::TestRunner::new(cfg(24));
    runner
        .run(&(scenarios(), commands()), |(sc, cmd)| {
            let sc = frictionless(sc);
            let m = Model::new(&valid(&sc));
            let mut ch = Chunk::new(&m, 1);
            let p0 = momentum(&m, &ch);
            let scale: f64 = (0..m.n_car).map(|i| m.mass[i] * ch.v[i].abs()).sum::<f64>().max(1.0);
            for s in 0..n_steps(&m) {
                if s % N_SUB == 0 {
                    command(&m, &mut ch, &cmd, s / N_SUB);
                }
                ch.substep(&m);
                let p = momentum(&m, &ch);
                prop_assert!(
                    (p - p0).abs() <= MOMENTUM_TOL * scale,
                    "momentum {p} vs {p0} at substep {s}"
                );
            }
            Ok(())
        })
        .unwrap();
}

/// With no resistance at all the projection is the identity (`v_new = v*`).
#[test]
fn projection_is_identity_without_resistance() {
    let mut runner = proptest::test_runner::TestRunner::new(cfg(256));
    runner
        .run(
            &(-50.0f64..50.0, -1e7f64..1e7, 1e-6f64..1e-2, 1e-6f64..1e-3),
            |(v, f, h, m_inv)| {
                let vs = v + h * f * m_inv;
                prop_assert_eq!(project(v, f, h, m_inv, 0.0, 0.0), vs);
                Ok(())
            },
        )
        .unwrap();
}

/// The ledger error at 1 ms on the seed's presets, as a fixed reference beside the random cases.
#[test]
fn ledger_balances_on_presets() {
    for name in crash_env::presets::NAMES {
        let sc = crash_env::preset(name).unwrap();
        let e = max_ledger_error(&sc, &[0.5]);
        assert!(e <= PRESET_LEDGER_TOL, "{name}: {e:.3e}");
    }
}
