//! Absorber stacks against closed forms: a tube of force `F` over a stroke `s` takes `F·s` (less
//! the elastic ramp it holds), a draft gear's loading–unloading loop encloses its hysteresis area,
//! a shear-off drops the path's force to zero for good while the next path engages after its gap,
//! a mass stopped by a stack crushes what its energy asks for, the ledger closes, and bad
//! parameters are refused with the field and the range named.

use crash_env::physics::{AbsorberModel, AbsorberState};
use crash_env::scenario::{Absorber, Crush, CrushStage, DraftGear, Interface};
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
        stages: vec![],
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
            "a draft_gear, a tube or stages",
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
        (
            Absorber {
                stages: vec![stage(1e6, 1e9, 0.2)],
                ..path(0.0, None, Some(tube(1e6, 1e9)), None)
            },
            "contact.absorbers[0].stages",
            "not both",
        ),
        (
            series(0.0, None, vec![stage(1e6, 1e9, 0.2); 5]),
            "contact.absorbers[0].stages",
            "1 to 4 crush stages",
        ),
        (
            Absorber {
                stroke: Some(0.5),
                ..series(0.0, None, vec![stage(1e6, 1e9, 0.2)])
            },
            "contact.absorbers[0].stroke",
            "omit it with stages",
        ),
        (
            series(0.0, None, vec![stage(1e6, 1e9, 0.2), stage(2e6, 1e9, 0.0)]),
            "contact.absorbers[0].stages[1].stroke",
            "> 0",
        ),
        (
            series(
                0.0,
                None,
                vec![
                    stage(1e6, 1e9, 0.2),
                    CrushStage {
                        crush: Crush {
                            tension_force: Some(1e6),
                            ..tube(2e6, 1e9)
                        },
                        ..stage(2e6, 1e9, 0.2)
                    },
                ],
            ),
            "contact.absorbers[0].stages[1].crush.tension_force",
            "compression only",
        ),
        (
            series(0.0, None, vec![stage(1e6, -1.0, 0.2)]),
            "contact.absorbers[0].stages[0].crush.unloading_stiffness",
            "> 0",
        ),
        (
            Absorber {
                stroke: Some(0.2),
                ..path(0.0, Some(draft_gear(1e7, 0.0, 1e9, 0.1)), None, None)
            },
            "contact.absorbers[0].stroke",
            "a draft gear alone is solid beyond its stroke",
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
            .flat_map(|s| s.spec.absorbers.iter().map(|a| a.usable_stroke()))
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

fn stage(f: f64, k_u: f64, stroke: f64) -> CrushStage {
    CrushStage {
        name: String::new(),
        crush: tube(f, k_u),
        stroke,
    }
}

fn series(gap: f64, dg: Option<DraftGear>, stages: Vec<CrushStage>) -> Absorber {
    Absorber {
        stages,
        ..path(gap, dg, None, None)
    }
}

/// Stop a mass `m` at `v` m/s against a barrier of `barrier` (substep `h`): the largest
/// deflection, the time of it (the first substep the velocity is no longer positive), the final
/// state of each path and the ledger's worst relative error.
fn stop(m: f64, v: f64, barrier: Interface, h: f64) -> (f64, f64, Vec<AbsorberState>, f64) {
    let sc = common::mass_into_barrier(m, 20.0, v, barrier, h);
    let model = Model::new(&sc);
    let mut ch = Chunk::new(&model, 1);
    let (mut d_max, mut worst, mut n) = (0.0f64, 0.0f64, 0usize);
    while ch.v[0] > 0.0 {
        ch.substep(&model);
        n += 1;
        d_max = d_max.max(ch.delta[0]);
        worst = worst.max(ch.ledger(&model, 0).relative_error().abs());
    }
    (d_max, n as f64 * h, ch.absorber.clone(), worst)
}

#[test]
fn stages_in_series_crush_weakest_first_each_up_to_its_stroke() {
    // Listed strong first: a 2.0 MN stage over 0.3 m and a 1.2 MN one over 0.2 m, each 1e9 N/m
    // (in series 5e8 N/m). The weaker flows first, its full 0.2 m, then the stronger, its 0.3 m;
    // then the path is a solid block at 5e8 N/m.
    let (f1, s1, f2, s2, k) = (1.2e6, 0.2, 2.0e6, 0.3, 1e9);
    let ab = series(0.0, None, vec![stage(f2, k, s2), stage(f1, k, s1)]);
    let k_e = 0.5 * k;
    let end = s1 + s2 + 0.1;
    let ds = ramp(0.0, end, 600_000);
    let (w, fs, st) = drive(&ab, &ds);
    let exact = |d: f64| -> f64 {
        // The closed form: ramps at k_e between the plateaus F1 and F2, solid after both.
        (k_e * d).min(f1).max((k_e * (d - s1)).min(f2)).max(k_e * (d - s1 - s2))
    };
    for (&d, &f) in ds.iter().zip(&fs) {
        assert!((f - exact(d)).abs() < 1e-6 * f2, "at {d}: {f} vs {}", exact(d));
    }
    assert_eq!(st.crush[..2], [s2, s1], "both stages solid at their strokes: {st:?}");
    assert!((st.p - (s1 + s2)).abs() < 1e-15, "{st:?}");
    // Work: F1·s1 + F2·s2 + what the solid block holds, (k_e·(end − s1 − s2))²/(2k_e).
    let f_end = k_e * (end - s1 - s2);
    let expect = f1 * s1 + f2 * s2 + f_end * f_end / (2.0 * k_e);
    assert!((w - expect).abs() < 1e-6 * expect, "{w} vs {expect}");
    let held = AbsorberModel::new(0, &ab).stored(end, &st);
    assert!((held - f_end * f_end / (2.0 * k_e)).abs() < 1e-9 * held, "{held}");
    // Half way into the weaker stage only it has crushed.
    let (_, _, st_half) = drive(&ab, &ramp(0.0, 0.1 + f1 / k_e, 1000));
    assert!(
        st_half.crush[0] == 0.0 && (st_half.crush[1] - 0.1).abs() < 1e-12,
        "{st_half:?}"
    );
}

#[test]
fn a_state_whose_stages_disagree_with_the_path_is_refused() {
    // After the weaker of two stages has crushed, a restored state must keep each stage within
    // its stroke and their sum equal to the path's permanent crush.
    let barrier = Interface {
        absorbers: vec![series(0.0, None, vec![stage(2e6, 1e9, 0.3), stage(1e6, 1e9, 0.2)])],
        ..Interface::default()
    };
    let sc = common::mass_into_barrier(10_000.0, 20.0, 10.0, barrier, 1e-5);
    let model = Model::new(&sc);
    let mut ch = Chunk::new(&model, 1);
    ch.advance(&model, 2_000);
    let st = ch.absorber[0];
    assert!(st.crush[1] > 0.1 && st.crush[0] == 0.0 && st.p == st.crush[1], "{st:?}");
    assert_eq!(ch.check(&model), Ok(()));
    for bad in [
        [0.1, st.crush[1], 0.0, 0.0],
        [0.0, 0.25, 0.0, 0.0],
        [0.0, st.crush[1], 0.1, 0.0],
    ] {
        let mut c = ch.clone();
        c.absorber[0].crush = bad;
        let why = c.check(&model).unwrap_err();
        assert!(why.contains("impossible state at absorber 0"), "{why}");
    }
}

#[test]
fn a_mass_stopped_by_two_stages_in_series_crushes_and_stops_as_the_closed_form() {
    // 20 t at 10 m/s (1 MJ) into a wall through F1 = 1 MN over s1 = 0.3 m, then F2 = 2 MN
    // (unlimited): the first takes F1·s1 = 0.3 MJ, the second the rest.
    let (m, v, f1, s1, f2, k) = (20_000.0, 10.0, 1e6, 0.3, 2e6, 2e10);
    let barrier = Interface {
        absorbers: vec![series(0.0, None, vec![stage(f2, k, 10.0), stage(f1, k, s1)])],
        ..Interface::default()
    };
    let (d_max, t_stop, st, worst) = stop(m, v, barrier, 1e-6);
    let k_e = 0.5 * k;
    let e0 = 0.5 * m * v * v;
    // m v²/2 = F1 s1 + F2 x2 + F2²/(2 k_e); the largest deflection s1 + x2 + F2/k_e.
    let x2 = (e0 - f1 * s1 - f2 * f2 / (2.0 * k_e)) / f2;
    assert!(
        (d_max - (s1 + x2 + f2 / k_e)).abs() < 1e-5,
        "{d_max} vs {}",
        s1 + x2 + f2 / k_e
    );
    assert!(
        (st[0].crush[1] - s1).abs() < 1e-15 && (st[0].crush[0] - x2).abs() < 1e-5,
        "{:?}",
        st[0]
    );
    // Piecewise constant deceleration F1/m over s1, then F2/m to rest.
    let v1 = (v * v - 2.0 * f1 * s1 / m).sqrt();
    let t_expect = m * (v - v1) / f1 + m * v1 / f2;
    assert!((t_stop - t_expect).abs() < 3e-4 * t_expect, "{t_stop} vs {t_expect}");
    assert!(worst < 1e-6, "ledger error {worst}");
}

#[test]
fn a_path_is_solid_past_its_stroke_and_gives_back_what_it_holds() {
    // A 1 MN tube with a 0.2 m stroke stopping 10 t at 8 m/s (320 kJ): it takes F·s = 200 kJ,
    // then is a solid block at k_u holding the remaining 120 kJ elastically, which it gives back:
    // the mass rebounds at √(2·(E − F·s)/m) and the crush stays at the stroke.
    let (m, v, f, s, k) = (10_000.0, 8.0, 1e6, 0.2, 1e9);
    let coupler = Absorber {
        stroke: Some(s),
        ..path(0.0, None, Some(tube(f, k)), None)
    };
    let barrier = Interface {
        absorbers: vec![coupler.clone()],
        ..Interface::default()
    };
    let sc = common::mass_into_barrier(m, 20.0, v, barrier, 1e-6);
    let model = Model::new(&sc);
    let mut ch = Chunk::new(&model, 1);
    let (mut d_max, mut worst) = (0.0f64, 0.0f64);
    while ch.delta[0] > 0.0 || ch.v[0] > 0.0 {
        ch.substep(&model);
        d_max = d_max.max(ch.delta[0]);
        worst = worst.max(ch.ledger(&model, 0).relative_error().abs());
    }
    let e_solid = 0.5 * m * v * v - f * s;
    let f_max = (2.0 * k * e_solid).sqrt();
    assert!((d_max - (s + f_max / k)).abs() < 1e-5, "{d_max} vs {}", s + f_max / k);
    assert_eq!((ch.absorber[0].p, ch.absorber[0].crush[0]), (s, s));
    let v_back = (2.0 * e_solid / m).sqrt();
    assert!((ch.v[0] + v_back).abs() < 1e-3 * v_back, "{} vs {}", ch.v[0], -v_back);
    assert!(worst < 1e-6, "ledger error {worst}");
    // The same path written as one stage: the same force, bit for bit.
    let (dg_s, total) = (0.125, 0.5);
    let as_tube = Absorber {
        stroke: Some(total),
        ..path(0.0, Some(draft_gear(1e7, 0.3, 1e9, dg_s)), Some(tube(f, k)), None)
    };
    let as_stage = series(
        0.0,
        Some(draft_gear(1e7, 0.3, 1e9, dg_s)),
        vec![stage(f, k, total - dg_s)],
    );
    let mut ds = ramp(0.0, 0.7, 7000);
    ds.extend(ramp(0.7, 0.3, 4000));
    let (w1, f1, _) = drive(&as_tube, &ds);
    let (w2, f2, _) = drive(&as_stage, &ds);
    assert_eq!((w1.to_bits(), &f1), (w2.to_bits(), &f2));
    // A draft gear alone is solid beyond its stroke at its transition stiffness.
    let (k_dg, mu, kt, s_dg) = (1e7, 0.2, 5e8, 0.1);
    let (_, fs, _) = drive(
        &path(0.0, Some(draft_gear(k_dg, mu, kt, s_dg)), None, None),
        &[0.0, 0.05, 0.1, 0.11],
    );
    let closed = (1.0 + mu) * k_dg * s_dg;
    assert!((fs[3] - (closed + kt * 0.01)).abs() < 1e-6 * closed, "{fs:?}");
}

proptest::proptest! {
    #![proptest_config(common::cfg(48))]

    /// Random stacks (a coupler path of draft gear, tube and maybe a shear-off; crash boxes after
    /// a gap; three stages in series behind a draft gear) stopping a mass: a compression-only path never pulls, a sheared path stays at zero,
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
        series_f in proptest::array::uniform3(2e5..3e6f64),
        series_s in proptest::array::uniform3(0.01..0.3f64),
    ) {
        // A third path: three crush stages in series behind a draft gear, after the same gap.
        let stages = series_f.iter().zip(&series_s).map(|(&f, &s)| stage(f, 1e9, s)).collect();
        let barrier = Interface {
            absorbers: vec![
                path(0.0, Some(draft_gear(k, mu, 100.0 * k, s_dg)), Some(tube(f_tube, 1e9)), shear),
                path(gap, None, Some(tube(f_box, 1e9)), None),
                series(gap, Some(draft_gear(k, mu, 100.0 * k, s_dg)), stages),
            ],
            ..Interface::default()
        };
        let sc = common::mass_into_barrier(m, 20.0, v, barrier, 1e-4);
        let model = Model::new(&sc);
        let mut ch = Chunk::new(&model, 1);
        let (mut worst, mut p_prev, mut was_broken) = (0.0f64, [0.0f64; 3], false);
        let mut c_prev = [0.0f64; 3];
        for _ in 0..20_000 {
            ch.substep(&model);
            for (q, st) in ch.absorber.iter().enumerate() {
                proptest::prop_assert!(st.f >= 0.0, "path {q} pulls: {st:?}");
                proptest::prop_assert!(st.p >= p_prev[q] - 1e-15, "path {q}'s crush recovered");
                p_prev[q] = st.p;
            }
            // Each stage in series crushes within its stroke and never recovers.
            let st = ch.absorber[2];
            for (c, (&now, &s)) in c_prev.iter_mut().zip(st.crush.iter().zip(&series_s)) {
                proptest::prop_assert!(now >= *c && now <= s, "{st:?}");
                *c = now;
            }
            let st = ch.absorber[0];
            proptest::prop_assert!(!was_broken || (st.broken && st.f == 0.0), "{st:?}");
            was_broken = st.broken;
            worst = worst.max(ch.ledger(&model, 0).relative_error().abs());
        }
        proptest::prop_assert!(worst < 1e-5, "ledger error {worst}");
    }
}
