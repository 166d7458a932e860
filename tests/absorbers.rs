//! Absorber stacks against closed forms: a tube of force `F` over a stroke `s` takes `F·s` (less
//! the elastic ramp it holds), a draft gear's loading–unloading loop encloses its hysteresis area,
//! a shear-off drops the path's force to zero for good while the next path engages after its gap,
//! a mass stopped by a stack crushes what its energy asks for, the ledger closes, and bad
//! parameters are refused with the field and the range named.

use crash_env::physics::{AbsorberModel, AbsorberState};
use crash_env::scenario::{Absorber, Crush, DraftGear, Interface};
use crash_env::{preset, Chunk, Model};

use crate::common;

fn tube(f: f64, k_u: f64) -> Crush {
    Crush {
        curve: vec![[0.0, f]],
        unloading_stiffness: k_u,
        tension_force: None,
    }
}

fn draft_gear(k: f64, mu: f64, kt: f64, s: f64) -> DraftGear {
    DraftGear {
        stiffness: k,
        friction: mu,
        transition_stiffness: Some(kt),
        stroke: s,
        bilateral: false,
    }
}

fn path(gap: f64, dg: Option<DraftGear>, tube: Option<Crush>, shear: Option<f64>) -> Absorber {
    Absorber {
        name: String::new(),
        gap,
        draft_gear: dg,
        tube,
        shear_off: shear,
        stroke: None,
    }
}

/// Drive a path along the deflections `ds`; the work `∫F dδ` (trapezoid on each step: the force
/// is evaluated at each deflection), the forces, and the final state.
fn drive(ab: &Absorber, ds: &[f64]) -> (f64, Vec<f64>, AbsorberState) {
    let m = AbsorberModel::new(0, ab);
    let mut st = AbsorberState::default();
    let mut fs = vec![];
    for &d in ds {
        fs.push(m.force(d, &mut st));
    }
    let w = (1..ds.len())
        .map(|k| 0.5 * (fs[k] + fs[k - 1]) * (ds[k] - ds[k - 1]))
        .sum();
    (w, fs, st)
}

fn ramp(a: f64, b: f64, n: usize) -> Vec<f64> {
    (0..=n).map(|k| a + (b - a) * k as f64 / n as f64).collect()
}

#[test]
fn a_tube_of_force_f_over_stroke_s_absorbs_f_times_s() {
    let (f, k_u, s) = (1.2e6, 1e9, 0.4);
    let ab = path(0.0, None, Some(tube(f, k_u)), None);
    let (w, fs, st) = drive(&ab, &ramp(0.0, s, 400_000));
    // Elastic at k_u up to F (F/k_u), then flowing at F: F·s − F²/(2 k_u).
    let expect = f * s - f * f / (2.0 * k_u);
    assert!((w - expect).abs() < 1e-9 * expect, "{w} vs {expect}");
    assert!((fs.last().unwrap() - f).abs() < 1e-6 * f);
    assert!((st.p - (s - f / k_u)).abs() < 1e-12, "permanent crush {}", st.p);
    // It holds F²/(2 k_u); the rest, F·(s − F/k_u), is dissipated.
    let m = AbsorberModel::new(0, &ab);
    let held = m.stored(s, &st);
    assert!((held - f * f / (2.0 * k_u)).abs() < 1e-6 * held, "{held}");
    // Unloading gives back only the elastic part and the crush stays.
    let (w_back, _, st2) = {
        let mut st2 = st;
        let ds = ramp(s, 0.0, 100_000);
        let mut fs = vec![];
        for &d in &ds {
            fs.push(m.force(d, &mut st2));
        }
        let w: f64 = (1..ds.len())
            .map(|k| 0.5 * (fs[k] + fs[k - 1]) * (ds[k] - ds[k - 1]))
            .sum();
        (w, fs, st2)
    };
    assert!((-w_back - held).abs() < 1e-6 * held, "{w_back} vs {held}");
    assert_eq!(st2.p, st.p);
}

#[test]
fn a_draft_gear_loop_encloses_its_hysteresis_area() {
    let (k, mu, kt, s) = (1e7, 0.4, 2e8, 0.1);
    let um = 0.08;
    let ab = path(0.0, Some(draft_gear(k, mu, kt, s)), None, None);
    let mut ds = ramp(0.0, um, 200_000);
    ds.extend(ramp(um, 0.0, 200_000).into_iter().skip(1));
    let (loop_area, fs, st) = drive(&ab, &ds);
    // Loading along (1 + μ)k·u; at the reversal the force crosses at slope k + k_t down to the
    // unloading branch (1 − μ)k·u, reached at u₁ = u_m (k_t − μk)/(k_t + μk).
    let f_m = (1.0 + mu) * k * um;
    let u1 = um * (kt - mu * k) / (kt + mu * k);
    let f1 = (1.0 - mu) * k * u1;
    let load = 0.5 * f_m * um;
    let unload = 0.5 * (f_m + f1) * (um - u1) + 0.5 * (1.0 - mu) * k * u1 * u1;
    let expect = load - unload;
    assert!((loop_area - expect).abs() < 1e-6 * expect, "{loop_area} vs {expect}");
    // The closed form of the scenario docs: μ k u_m² (1 − a)/(1 + a), a = μk/k_t.
    let a = mu * k / kt;
    let doc = mu * k * um * um * (1.0 - a) / (1.0 + a);
    assert!((expect - doc).abs() < 1e-9 * doc, "{expect} vs {doc}");
    assert!((fs[200_000] - f_m).abs() < 1e-6 * f_m, "peak {}", fs[200_000]);
    assert_eq!((st.u_dg, st.z, *fs.last().unwrap()), (0.0, 0.0, 0.0));
    // Nothing held at the end; without friction the loop encloses nothing.
    assert_eq!(AbsorberModel::new(0, &ab).stored(0.0, &st), 0.0);
    let (w0, _, _) = drive(&path(0.0, Some(draft_gear(k, 0.0, kt, s)), None, None), &ds);
    assert!(w0.abs() < 1e-9 * load, "{w0}");
}

#[test]
fn a_shear_off_drops_the_force_to_zero_and_the_next_path_engages_after_its_gap() {
    let (k, s_dg, k_u) = (1e7, 0.1, 1e9);
    // Draft gear closes at 1 MN after 0.1 m; the tube would crush at 1.5 MN, but the path shears
    // off at 1.2 MN first, reached 0.2 MN / k_u after the draft gear closed.
    let coupler = path(
        0.0,
        Some(draft_gear(k, 0.0, 1e9, s_dg)),
        Some(tube(1.5e6, k_u)),
        Some(1.2e6),
    );
    let d_shear = s_dg + 0.2e6 / k_u;
    let ds = ramp(0.0, 0.5, 500_000);
    let (_, fs, st) = drive(&coupler, &ds);
    assert!(st.broken && st.p == 0.0, "{st:?}");
    let first_zero = ds.iter().zip(&fs).position(|(&d, &f)| d > 0.05 && f == 0.0).unwrap();
    assert!((ds[first_zero] - d_shear).abs() < 2e-6, "sheared at {}", ds[first_zero]);
    assert!(fs[first_zero - 1] < 1.2e6 && fs[first_zero - 1] > 1.19e6);
    assert!(fs[first_zero..].iter().all(|&f| f == 0.0), "stays broken");
    // The crash boxes behind it engage at a 0.3 m gap: nothing before, their force after.
    let boxes = path(0.3, None, Some(tube(2.5e6, k_u)), None);
    let (w, fs, _) = drive(&boxes, &ds);
    for (&d, &f) in ds.iter().zip(&fs) {
        if d <= 0.3 {
            assert_eq!(f, 0.0, "at {d}");
        }
        if d > 0.3 + 2.5e6 / k_u + 1e-6 {
            assert!((f - 2.5e6).abs() < 1e-3, "at {d}: {f}");
        }
    }
    let expect = 2.5e6 * 0.2 - 2.5e6 * 2.5e6 / (2.0 * k_u);
    assert!((w - expect).abs() < 1e-6 * expect, "{w} vs {expect}");
}

#[test]
fn the_tube_takes_the_stroke_after_the_draft_gear_closes() {
    // In series: the draft gear over its 0.1 m at up to (1 + μ) k s = 1.2 MN, then the tube at
    // its 2 MN. Work to 0.5 m: the draft gear's loading triangle, the tube's elastic ramp from
    // 1.2 to 2 MN, then 2 MN.
    let (k, mu, s, k_u, ft) = (1e7, 0.2, 0.1, 1e9, 2e6);
    let ab = path(0.0, Some(draft_gear(k, mu, 1e10, s)), Some(tube(ft, k_u)), None);
    let (w, fs, st) = drive(&ab, &ramp(0.0, 0.5, 500_000));
    let f_close = (1.0 + mu) * k * s;
    let e_ramp = (ft - f_close) / k_u;
    let expect = 0.5 * f_close * s + 0.5 * (f_close + ft) * e_ramp + ft * (0.5 - s - e_ramp);
    assert!((w - expect).abs() < 1e-6 * expect, "{w} vs {expect}");
    assert!((fs.last().unwrap() - ft).abs() < 1e-3);
    assert!(
        (st.u_dg - s).abs() < 1e-15 && (st.p - (0.5 - s - e_ramp)).abs() < 1e-12,
        "{st:?}"
    );
}

#[test]
fn a_mass_stopped_by_a_stack_crushes_what_its_energy_asks_and_the_ledger_closes() {
    // 20 t at 8 m/s (640 kJ) into a wall through: a draft gear (5 MN/m, 0.1 m, μ = 0.3: closes at
    // 650 kN, 32.5 kJ on loading) and a 1 MN tube behind it, in parallel with crash boxes of
    // 1.5 MN engaging after 0.3 m.
    let (m, v) = (20_000.0, 8.0);
    let (k, mu, s, k_u) = (5e6, 0.3, 0.1, 1e10);
    let barrier = Interface {
        absorbers: vec![
            path(0.0, Some(draft_gear(k, mu, 1e10, s)), Some(tube(1e6, k_u)), None),
            path(0.3, None, Some(tube(1.5e6, k_u)), None),
        ],
        ..Interface::default()
    };
    let sc = common::mass_into_barrier(m, 20.0, v, barrier, 2e-6);
    let model = Model::new(&sc);
    let mut ch = Chunk::new(&model, 1);
    let (mut d_max, mut worst) = (0.0f64, 0.0f64);
    while ch.v[0] > 0.0 {
        ch.substep(&model);
        d_max = d_max.max(ch.delta[0]);
        worst = worst.max(ch.ledger(&model, 0).relative_error().abs());
    }
    let e0 = 0.5 * m * v * v;
    let f_close = (1.0 + mu) * k * s;
    // Up to 0.3 m: the draft gear's triangle, then 1 MN (its elastic ramp neglected: 1e-10 m).
    let e_03 = 0.5 * f_close * s + 1e6 * 0.2;
    // Beyond: 2.5 MN.
    let expect = 0.3 + (e0 - e_03) / 2.5e6;
    assert!((d_max - expect).abs() < 1e-4, "{d_max} vs {expect}");
    assert!(worst < 1e-6, "ledger error {worst}");
}

#[test]
fn a_scenario_without_absorbers_steps_as_before() {
    let m = Model::new(&preset("realistic").unwrap());
    let ch = Chunk::new(&m, 3);
    assert!(m.absorbers.is_empty() && ch.absorber.is_empty());
}

#[test]
fn bad_absorbers_are_refused_naming_the_field_and_range() {
    let base = preset("seed-1v1").unwrap().into_inner();
    let cases: Vec<(Absorber, &str, &str)> = vec![
        (
            path(0.0, None, None, None),
            "contact.absorbers[0]",
            "draft_gear, a tube, or both",
        ),
        (
            path(0.0, Some(draft_gear(1e7, 1.5, 1e9, 0.1)), None, None),
            "contact.absorbers[0].draft_gear.friction",
            ">= 0 and <= 0.999",
        ),
        (
            path(0.0, Some(draft_gear(1e7, 0.5, 1e6, 0.1)), None, None),
            "contact.absorbers[0].draft_gear.transition_stiffness",
            "> 5e6",
        ),
        (
            path(0.0, Some(draft_gear(-1.0, 0.0, 1e9, 0.1)), None, None),
            "contact.absorbers[0].draft_gear.stiffness",
            "> 0",
        ),
        (
            path(-0.1, None, Some(tube(1e6, 1e9)), None),
            "contact.absorbers[0].gap",
            ">= 0",
        ),
        (
            path(0.0, None, Some(tube(1e6, 1e9)), Some(0.0)),
            "contact.absorbers[0].shear_off",
            "> 0",
        ),
        (
            Absorber {
                stroke: Some(0.05),
                ..path(0.0, Some(draft_gear(1e7, 0.0, 1e9, 0.1)), None, None)
            },
            "contact.absorbers[0].stroke",
            "draft gear's stroke",
        ),
        (
            path(
                0.0,
                None,
                Some(Crush {
                    tension_force: Some(1e6),
                    ..tube(1e6, 1e9)
                }),
                None,
            ),
            "contact.absorbers[0].tube.tension_force",
            "compression only",
        ),
    ];
    for (ab, field, range) in cases {
        let mut s = base.clone();
        s.contact.absorbers = vec![ab];
        let e = s.validate().unwrap_err();
        let msg = e.to_string();
        assert!(msg.contains(field) && msg.contains(range), "{msg}");
        assert!(matches!(e, crash_env::Error::Invalid { .. }), "{e:?}");
    }
}

/// The EN 15227 presets are sized so that no absorber is used up: over the impact (1.5 s) no end
/// stop engages and every absorber path stays within its stroke.
#[test]
fn the_en15227_presets_do_not_bottom_out() {
    for name in ["en15227-s1-units-36", "en15227-s2-wagon-36", "en15227-s3-obstacle-110"] {
        let sc = preset(name).unwrap();
        let m = Model::new(&sc);
        assert!(!m.absorbers.is_empty(), "{name} has absorber stacks");
        let strokes: Vec<f64> = sc
            .interfaces()
            .iter()
            .flat_map(|s| s.spec.absorbers.iter().map(|a| a.stroke.unwrap()))
            .collect();
        let mut ch = Chunk::new(&m, 1);
        let mut used = vec![0.0f64; strokes.len()];
        for _ in 0..(1.5 / m.h).round() as usize {
            ch.advance(&m, 1);
            assert!(!ch.end_stop_now[0], "{name}: an end stop engaged");
            for (q, st) in ch.absorber.iter().enumerate() {
                used[q] = used[q].max(st.u_dg + st.p + st.e);
            }
        }
        for (q, (&u, &s)) in used.iter().zip(&strokes).enumerate() {
            assert!(u < s, "{name}: absorber {q} used {u} m of its {s} m");
        }
        let worst = ch.ledger(&m, 0).relative_error().abs();
        assert!(worst < 1e-9, "{name}: ledger error {worst}");
    }
}

proptest::proptest! {
    #![proptest_config(common::cfg(48))]

    /// Random stacks (a coupler path of draft gear, tube and maybe a shear-off; crash boxes after
    /// a gap) stopping a mass: a compression-only path never pulls, a sheared path stays at zero,
    /// permanent crush never recovers, and the ledger closes.
    #[test]
    fn random_stacks_never_pull_and_close_the_ledger(
        m in 5e3..5e4f64,
        v in 2.0..20.0f64,
        k in 1e6..2e7f64,
        mu in 0.0..0.9f64,
        s_dg in 0.02..0.2f64,
        f_tube in 2e5..3e6f64,
        shear in proptest::option::of(2e5..4e6f64),
        gap in 0.0..0.5f64,
        f_box in 5e5..4e6f64,
    ) {
        let barrier = Interface {
            absorbers: vec![
                path(0.0, Some(draft_gear(k, mu, 100.0 * k, s_dg)), Some(tube(f_tube, 1e9)), shear),
                path(gap, None, Some(tube(f_box, 1e9)), None),
            ],
            ..Interface::default()
        };
        let sc = common::mass_into_barrier(m, 20.0, v, barrier, 1e-4);
        let model = Model::new(&sc);
        let mut ch = Chunk::new(&model, 1);
        let (mut worst, mut p_prev, mut was_broken) = (0.0f64, [0.0f64; 2], false);
        for _ in 0..20_000 {
            ch.substep(&model);
            for (q, st) in ch.absorber.iter().enumerate() {
                proptest::prop_assert!(st.f >= 0.0, "path {q} pulls: {st:?}");
                proptest::prop_assert!(st.p >= p_prev[q], "path {q}'s crush recovered");
                p_prev[q] = st.p;
            }
            let st = ch.absorber[0];
            proptest::prop_assert!(!was_broken || (st.broken && st.f == 0.0), "{st:?}");
            was_broken = st.broken;
            worst = worst.max(ch.ledger(&model, 0).relative_error().abs());
        }
        proptest::prop_assert!(worst < 1e-5, "ledger error {worst}");
    }
}
