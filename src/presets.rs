//! Built-in scenarios: the founding report's stages (`seed-*`), the environment's default, a
//! realistic 5+5 chain, and crashworthiness cases in the style of EN 15227 (`en15227-*`, and the
//! peer simulator's passenger vehicle into a wall, `peer-c1-wall`).
//!
//! The report (an 80 t, 50 km/h rear-end collision modelled in Simulink) joins every pair of
//! bodies through two dampers `b` in series, i.e. `c = b/2`; it does not print `b`, and
//! `b = 400 kN·s/m` (`c = 200 kN·s/m`) reproduces its figures. Carriages are 50 m long, μs = 0.15,
//! μk = 0.05, g = 9.81.

use crate::error::{Domain, Error, Result};
use crate::scenario::{
    Absorber, Carriage, Crush, DraftGear, Elastic, Hysteresis, Interface, Resistance, Scenario, SemiActive, Train,
    ValidScenario, Vehicle,
};

/// The scenario an env uses when none is given.
pub const DEFAULT: &str = "default-2v2";

/// Names of the built-in presets.
pub const NAMES: [&str; 15] = [
    "seed-1v1-frictionless",
    "seed-1v1",
    "seed-extra-cart",
    "seed-2v1",
    "seed-2v2",
    "default-2v2",
    "single-1v1",
    "realistic",
    "en15227-s1-units-36",
    "en15227-s2-wagon-36",
    "en15227-s3-obstacle-110",
    "en15227-s1-semiactive-36",
    "lumped-unit-semiactive-36",
    "peer-c1-wall",
    "peer-ice1-wall",
];

/// The report's mass, kg.
pub const SEED_MASS: f64 = 80_000.0;
/// The report's impact speed, km/h.
pub const SEED_SPEED_KMH: f64 = 50.0;
/// The report's series damping `b/2`, N·s/m.
pub const SEED_DAMPING: f64 = 200_000.0;

fn seed_carriage() -> Carriage {
    Carriage {
        mass: SEED_MASS,
        length: 50.0,
        brake_force: 0.0,
        brake_lag: 1.0,
    }
}

fn seed_train(n: usize, speed_kmh: f64) -> Train {
    Train {
        carriages: vec![seed_carriage(); n],
        coupler: Interface::damper(SEED_DAMPING),
        speed_kmh,
        vehicles: vec![],
    }
}

fn seed(name: &str, description: &str, striking: usize, struck: usize) -> Scenario {
    Scenario {
        name: name.into(),
        description: description.into(),
        trains: vec![seed_train(striking, SEED_SPEED_KMH), seed_train(struck, 0.0)],
        contact: Interface::damper(SEED_DAMPING),
        barrier: None,
        resistance: Resistance::default(),
        adhesion: 0.15,
        g: 9.81,
        substep: 1e-3,
        gap: 0.0,
    }
}

fn semi(lo: f64, hi: f64) -> Option<SemiActive> {
    Some(SemiActive {
        c_min: lo,
        c_max: hi,
        lag: 0.02,
    })
}

/// The environment's default: two trains of two 80 t, 25 m carriages. Contact: a crash absorber
/// with 1 m stroke and a semi-active damper (20 kN·s/m – 3 MN·s/m, 20 ms lag); couplers: 5 MN/m
/// springs with 0.25 m stroke and semi-active dampers of the same range; stiff end stops
/// (1e8 N/m); 120 kN emergency brakes per carriage (1 s build-up, limited by 0.15 adhesion);
/// the seed's Coulomb friction.
pub fn default_2v2() -> Scenario {
    let car = Carriage {
        mass: SEED_MASS,
        length: 25.0,
        brake_force: 120_000.0,
        brake_lag: 1.0,
    };
    let coupler = Interface {
        stiffness: 5e6,
        damping: SEED_DAMPING,
        stroke: Some(0.25),
        end_stop_stiffness: 1e8,
        end_stop_damping: 1e6,
        semi_active: semi(2e4, 3e6),
        crush: None,
        elastic: None,
        absorbers: vec![],
    };
    let contact = Interface {
        stiffness: 0.0,
        damping: SEED_DAMPING,
        stroke: Some(1.0),
        end_stop_stiffness: 1e8,
        end_stop_damping: 1e6,
        semi_active: semi(2e4, 3e6),
        crush: None,
        elastic: None,
        absorbers: vec![],
    };
    let train = |v| Train {
        carriages: vec![car.clone(); 2],
        coupler: coupler.clone(),
        speed_kmh: v,
        vehicles: vec![],
    };
    Scenario {
        name: "default-2v2".into(),
        description: "environment default: 2+2 carriages of 80 t, 1 m semi-active crash absorber".into(),
        trains: vec![train(SEED_SPEED_KMH), train(0.0)],
        contact,
        barrier: None,
        resistance: Resistance::default(),
        adhesion: 0.15,
        g: 9.81,
        substep: 1e-3,
        gap: 0.0,
    }
}

/// A realistic 5+5 chain: a 60 t power car and 40–55 t coaches of 25 m per train, draft-gear
/// couplers (10 MN/m, 100 kN·s/m, 0.1 m stroke, semi-active 20 kN·s/m – 2 MN·s/m), a 1 m
/// semi-active crash absorber at the contact, Davis rolling resistance (A = 10 N/t,
/// B = 0.3 N·s/(m·t), C = 0.02 N·s²/(m²·t)) instead of Coulomb friction, and emergency brakes of
/// 0.15·m·g per carriage (2 s build-up) limited by 0.12 adhesion.
pub fn realistic() -> Scenario {
    let masses = [40_000.0, 50_000.0, 45_000.0, 55_000.0, 60_000.0];
    let mk = |m: f64| Carriage {
        mass: m,
        length: 25.0,
        brake_force: 0.15 * m * 9.81,
        brake_lag: 2.0,
    };
    let coupler = Interface {
        stiffness: 1e7,
        damping: 1e5,
        stroke: Some(0.1),
        end_stop_stiffness: 1e8,
        end_stop_damping: 1e6,
        semi_active: semi(2e4, 2e6),
        crush: None,
        elastic: None,
        absorbers: vec![],
    };
    let contact = Interface {
        stiffness: 0.0,
        damping: SEED_DAMPING,
        stroke: Some(1.0),
        end_stop_stiffness: 1e8,
        end_stop_damping: 1e6,
        semi_active: semi(2e4, 3e6),
        crush: None,
        elastic: None,
        absorbers: vec![],
    };
    // Striking train rear to front: coaches then the power car at its front; the struck train
    // has its power car at its rear (facing the impact).
    let striking: Vec<Carriage> = masses.iter().map(|&m| mk(m)).collect();
    let struck: Vec<Carriage> = masses.iter().rev().map(|&m| mk(m)).collect();
    Scenario {
        name: "realistic".into(),
        description: "5+5 carriages of 40-60 t, Davis resistance, adhesion-limited brakes".into(),
        trains: vec![
            Train {
                carriages: striking,
                coupler: coupler.clone(),
                speed_kmh: SEED_SPEED_KMH,
                vehicles: vec![],
            },
            Train {
                carriages: struck,
                coupler,
                speed_kmh: 0.0,
                vehicles: vec![],
            },
        ],
        contact,
        barrier: None,
        resistance: Resistance {
            mu_s: 0.0,
            mu_k: 0.0,
            davis_a: 10.0,
            davis_b: 0.3,
            davis_c: 0.02,
        },
        adhesion: 0.12,
        g: 9.81,
        substep: 1e-3,
        gap: 0.0,
    }
}

// --- Crashworthiness (EN 15227 style) -------------------------------------------------------
//
// Figures from the public peer simulator railway-impact-simulator (its `data/en15227/` files and
// its case `configs/en15227/generic_passenger__EN15227_C1.yml`): the interface curves, the
// partners' masses and its 7-mass passenger vehicle. Its Bouc-Wen springs between the masses
// (yield force 17.8 MN at 80 mm) become one vehicle's bilateral structure: elastic-perfectly-
// plastic with the same yield force and elastic slope, in compression and in tension.

/// The peer's 7-mass generic passenger vehicle, 80 t: masses, kg.
const PEER_UNIT_MASSES: [f64; 7] = [
    80_000.0 / 9.0,
    160_000.0 / 9.0,
    80_000.0 / 9.0,
    80_000.0 / 9.0,
    80_000.0 / 9.0,
    160_000.0 / 9.0,
    80_000.0 / 9.0,
];
/// Yield force of the structure between two masses, N, reached at this deflection, m.
const PEER_UNIT_YIELD: (f64, f64) = (160e6 / 9.0, 0.08);

/// The peer's ice1 car, front mass first: masses, kg.
const ICE1_MASSES: [f64; 7] = [4000.0, 10_000.0, 4000.0, 4000.0, 4000.0, 10_000.0, 4000.0];
/// Its structure's yield force between two masses, N, reached at this deflection, m.
const ICE1_YIELD: (f64, f64) = (8.0e6, 0.10);
/// Its wall contact law `k·δ^n` with Lankarani–Nikravesh damping: `k` (N/m^n), `n`, restitution.
const ICE1_WALL: (f64, f64, f64) = (45.0e6, 1.5, 0.8);

/// A curve as crush points.
fn curve(points: &[[f64; 2]]) -> Vec<[f64; 2]> {
    points.to_vec()
}

/// A crush element of `points` with unloading slope `k_u`, stroke `stroke` (then the end stop).
fn crush_interface(points: &[[f64; 2]], k_u: f64, stroke: Option<f64>) -> Interface {
    Interface {
        stroke,
        crush: Some(Crush {
            curve: curve(points),
            unloading_stiffness: k_u,
            tension_force: None,
        }),
        ..Interface::default()
    }
}

/// A bilateral elastic–perfectly-plastic structure yielding at `fy` after `uy` (m) in
/// compression and in tension: the peer's Bouc–Wen spring with its yield made sharp.
fn structure(fy: f64, uy: f64) -> Interface {
    Interface {
        crush: Some(Crush {
            curve: curve(&[[0.0, 0.0], [uy, fy]]),
            unloading_stiffness: fy / uy,
            tension_force: Some(fy),
        }),
        ..Interface::default()
    }
}

/// One vehicle of `n` lumped masses joined by `structure`, no crush-zone masses marked.
fn one_vehicle(n: usize, structure: Interface) -> Vec<Vehicle> {
    vec![Vehicle {
        masses: n,
        structure: Some(structure),
        crush_zone: vec![],
    }]
}

/// The passenger vehicle at `speed_kmh`, its masses listed rear to front: one vehicle whose
/// masses are joined by the bilateral structure (yield 17.8 MN at 80 mm, either way).
fn passenger_unit(speed_kmh: f64) -> Train {
    let (fy, uy) = PEER_UNIT_YIELD;
    let mut t = passenger_unit_lumped(speed_kmh);
    t.coupler = Interface::default();
    t.vehicles = one_vehicle(PEER_UNIT_MASSES.len(), structure(fy, uy));
    t
}

/// The passenger unit as its seven masses with compression-only crush elements between them and
/// no vehicle: links that carry no tension. Kept for `lumped-unit-semiactive-36`, the scenario the
/// `DampingEN15227-v0` task ran on before it moved to `en15227-s1-semiactive-36`.
fn passenger_unit_lumped(speed_kmh: f64) -> Train {
    let (fy, uy) = PEER_UNIT_YIELD;
    Train {
        carriages: PEER_UNIT_MASSES
            .iter()
            .map(|&m| Carriage {
                mass: m,
                length: 10.0 / 3.0,
                brake_force: 0.0,
                brake_lag: 1.0,
            })
            .collect(),
        coupler: crush_interface(&[[0.0, 0.0], [uy, fy]], fy / uy, None),
        speed_kmh,
        vehicles: vec![],
    }
}

/// A standing partner of `mass` kg.
fn partner(mass: f64, length: f64) -> Train {
    Train {
        carriages: vec![Carriage {
            mass,
            length,
            brake_force: 0.0,
            brake_lag: 1.0,
        }],
        coupler: Interface::default(),
        speed_kmh: 0.0,
        vehicles: vec![],
    }
}

/// The central coupler's energy-absorbing curve (EN 15227 scenario 1 and 2 couplers), crush m / N.
const CENTRAL_COUPLER: [[f64; 2]; 4] = [[0.0, 0.0], [0.05, 5.0e5], [0.245, 1.05e6], [0.475, 1.35e6]];
/// A pair of side buffers, crush m / N.
const SIDE_BUFFERS: [[f64; 2]; 2] = [[0.0, 0.0], [0.105, 1.18e6]];
/// The deformable obstacle's minimum curve, crush m / N.
const OBSTACLE: [[f64; 2]; 3] = [[0.0, 0.0], [0.7, 4.5e6], [1.5, 3.0e6]];

fn crash_scenario(name: &str, description: &str, trains: Vec<Train>, contact: Interface) -> Scenario {
    Scenario {
        name: name.into(),
        description: description.into(),
        trains,
        contact,
        barrier: None,
        resistance: Resistance::default(),
        adhesion: 0.15,
        g: 9.81,
        substep: 1e-4,
        gap: 0.0,
    }
}

fn identical_units_of(name: &str, unit: fn(f64) -> Train) -> Scenario {
    // Two couplers in series: the same force, twice the crush.
    let doubled: Vec<[f64; 2]> = CENTRAL_COUPLER.iter().map(|&[x, f]| [2.0 * x, f]).collect();
    let mut standing = unit(0.0);
    standing.carriages.reverse();
    crash_scenario(
        name,
        "EN 15227-style scenario 1: the 7-mass 80 t passenger unit into an identical standing unit at 36 km/h, central couplers",
        vec![unit(36.0), standing],
        crush_interface(&doubled, 1e8, Some(2.0 * 0.475)),
    )
}

// --- EN 15227 scenarios 1-3 with full formations and absorber stacks ----------------------
//
// A generic four-car unit (every figure an assumption, named in docs/crashworthiness.md): two
// 45 t cab cars (a 3 t front crush-zone mass and a 42 t body joined by a bilateral structure)
// and two 45 t intermediate cars, 180 t; each cab end carries an automatic coupler (draft gear,
// deformation tube, shear-off) and behind it crash boxes then the cab's crumple zone; each
// intermediate end a semi-permanent coupler (draft gear, deformation tube) and anti-climbers.

/// Cab car: front crush-zone mass and body, kg.
const CAB_MASSES: (f64, f64) = (3_000.0, 42_000.0);
/// Intermediate car, kg.
const CAR_MASS: f64 = 45_000.0;
/// Cab car structure between its crush-zone mass and its body: yield force N at deflection m.
const CAB_STRUCTURE: (f64, f64) = (20e6, 0.01);
/// Elastic slope of the tubes' and crash boxes' unloading, N/m.
const ABSORBER_K_U: f64 = 1e9;

fn dg(k: f64, mu: f64, stroke: f64) -> DraftGear {
    DraftGear {
        stiffness: k,
        friction: mu,
        transition_stiffness: None,
        stroke,
        bilateral: false,
    }
}

fn absorber(
    name: &str,
    gap: f64,
    draft_gear: Option<DraftGear>,
    tube: Option<&[[f64; 2]]>,
    shear: Option<f64>,
    stroke: f64,
) -> Absorber {
    Absorber {
        name: name.into(),
        gap,
        draft_gear,
        tube: tube.map(|c| Crush {
            curve: c.to_vec(),
            unloading_stiffness: ABSORBER_K_U,
            tension_force: None,
        }),
        stages: vec![],
        shear_off: shear,
        stroke: Some(stroke),
    }
}

/// One cab end: the automatic coupler (draft gear 5 MN/m, μ 0.3, 75 mm: closed at 0.49 MN;
/// deformation tube 1.0 MN over 0.30 m, its end rising to 1.6 MN; shear-off at 1.4 MN) and,
/// after a 0.40 m gap, crash boxes (3.0 MN over 0.90 m) then the crumple zone (5.0 MN over
/// 0.58 m) in series: one tube whose curve runs through both.
fn cab_end() -> Vec<Absorber> {
    vec![
        absorber(
            "automatic coupler",
            0.0,
            Some(dg(5e6, 0.3, 0.075)),
            Some(&[[0.0, 1.0e6], [0.30, 1.0e6], [0.31, 1.6e6]]),
            Some(1.4e6),
            0.40,
        ),
        absorber(
            "crash boxes, then crumple zone",
            0.40,
            None,
            Some(&[[0.0, 0.0], [0.02, 3.0e6], [0.90, 3.0e6], [0.92, 5.0e6]]),
            None,
            1.50,
        ),
    ]
}

/// One intermediate end: the semi-permanent coupler (draft gear 10 MN/m, μ 0.3, 50 mm either
/// way: closed at 0.65 MN; deformation tube 2.8 MN over 0.25 m) and, after a 0.35 m gap,
/// anti-climbers (4.0 MN over 0.40 m).
fn intermediate_end() -> Vec<Absorber> {
    vec![
        absorber(
            "semi-permanent coupler",
            0.0,
            Some(DraftGear {
                bilateral: true,
                ..dg(1e7, 0.3, 0.05)
            }),
            Some(&[[0.0, 2.8e6]]),
            None,
            0.30,
        ),
        absorber(
            "anti-climbers",
            0.35,
            None,
            Some(&[[0.0, 0.0], [0.02, 4.0e6]]),
            None,
            0.40,
        ),
    ]
}

/// Two identical ends meeting, in series: the same forces, every deflection doubled (both ends
/// crush alike), so the draft gears' stiffness halves.
fn in_series(end: Vec<Absorber>) -> Vec<Absorber> {
    end.into_iter()
        .map(|mut a| {
            a.gap *= 2.0;
            a.stroke = a.stroke.map(|s| 2.0 * s);
            if let Some(d) = &mut a.draft_gear {
                let kt = d.k_t();
                d.stiffness *= 0.5;
                d.transition_stiffness = Some(0.5 * kt);
                d.stroke *= 2.0;
            }
            if let Some(t) = &mut a.tube {
                t.curve.iter_mut().for_each(|p| p[0] *= 2.0);
                t.unloading_stiffness *= 0.5;
            }
            a
        })
        .collect()
}

/// An interface of absorber paths whose end stop sits where the longest path is used up.
fn stack(absorbers: Vec<Absorber>) -> Interface {
    let stroke = absorbers
        .iter()
        .map(|a| a.gap + a.stroke.unwrap_or(0.0))
        .fold(0.0, f64::max);
    Interface {
        stroke: Some(stroke),
        absorbers,
        ..Interface::default()
    }
}

fn cab_structure() -> Interface {
    structure(CAB_STRUCTURE.0, CAB_STRUCTURE.1)
}

/// The four-car unit at `speed_kmh`, listed rear to front (its leading cab last).
fn four_car_unit(speed_kmh: f64) -> Train {
    let car = |m: f64, length: f64| Carriage {
        mass: m,
        length,
        brake_force: 0.0,
        brake_lag: 1.0,
    };
    let (nose, body) = CAB_MASSES;
    let cab = |crush_zone: usize| Vehicle {
        masses: 2,
        structure: Some(cab_structure()),
        crush_zone: vec![crush_zone],
    };
    let single = || Vehicle {
        masses: 1,
        structure: None,
        crush_zone: vec![],
    };
    Train {
        carriages: vec![
            car(nose, 2.0),
            car(body, 24.0),
            car(CAR_MASS, 26.0),
            car(CAR_MASS, 26.0),
            car(body, 24.0),
            car(nose, 2.0),
        ],
        coupler: stack(in_series(intermediate_end())),
        speed_kmh,
        vehicles: vec![cab(0), single(), single(), cab(1)],
    }
}

/// A train listed the other way round (its vehicles and their crush-zone marks with it).
fn reversed(mut t: Train) -> Train {
    t.carriages.reverse();
    t.vehicles.reverse();
    for v in &mut t.vehicles {
        v.crush_zone = v.crush_zone.iter().map(|&c| v.masses - 1 - c).collect();
    }
    t
}

/// An EN 15227 scenario: no friction, no brakes (both trains roll free).
fn en15227_scenario(name: &str, description: &str, trains: Vec<Train>, contact: Interface) -> Scenario {
    let mut s = crash_scenario(name, description, trains, contact);
    s.resistance.mu_s = 0.0;
    s.resistance.mu_k = 0.0;
    s
}

/// The wagon's pair of side buffers, as a draft gear: loading 0 -> 1.18 MN over 105 mm (the
/// peer's curve), unloading at (1 − μ)/(1 + μ) of it, μ = 0.3.
fn side_buffers() -> DraftGear {
    let (f, s, mu) = (1.18e6, 0.105, 0.3);
    dg(f / ((1.0 + mu) * s), mu, s)
}

/// The deformable obstacle as a 1 t front plate and a 14 t body joined by its crush curve
/// (0 -> 4.5 MN at 0.7 m -> 3.0 MN at 1.5 m), listed front plate first (facing the train).
fn obstacle() -> Train {
    let car = |m: f64, length: f64| Carriage {
        mass: m,
        length,
        brake_force: 0.0,
        brake_lag: 1.0,
    };
    Train {
        carriages: vec![car(1_000.0, 0.5), car(14_000.0, 2.5)],
        coupler: crush_interface(&OBSTACLE, ABSORBER_K_U, Some(2.5)),
        speed_kmh: 0.0,
        vehicles: vec![],
    }
}

/// Range of `en15227-s1-semiactive-36`'s semi-active dampers (colliding interface and
/// inter-vehicle couplers), N·s/m (`c_min`, `c_max`).
const S1_SEMI_ACTIVE: (f64, f64) = (2e4, 3e6);

fn en15227(name: &str) -> Option<Scenario> {
    Some(match name {
        "en15227-s1-units-36" => en15227_scenario(
            name,
            "EN 15227 scenario 1: a 180 t four-car unit at 36 km/h into an identical standing unit, both cab ends' absorber stacks in series",
            vec![four_car_unit(36.0), reversed(four_car_unit(0.0))],
            stack(in_series(cab_end())),
        ),
        "en15227-s2-wagon-36" => {
            // The wagon's side buffers meet the unit's crash boxes (its automatic coupler is
            // assumed to pass the wagon's screw coupling and meet nothing).
            let boxes = cab_end().into_iter().nth(1).expect("a cab end has crash boxes");
            let front = Absorber {
                name: "wagon side buffers, then crash boxes and crumple zone".into(),
                gap: 0.0,
                draft_gear: Some(side_buffers()),
                stroke: boxes.stroke.map(|s| s + side_buffers().stroke),
                ..boxes
            };
            en15227_scenario(
                name,
                "EN 15227 scenario 2: the 180 t four-car unit at 36 km/h into a standing 80 t wagon with side buffers",
                vec![four_car_unit(36.0), partner(80_000.0, 15.0)],
                stack(vec![front]),
            )
        }
        "en15227-s3-obstacle-110" => en15227_scenario(
            name,
            "EN 15227 scenario 3: the 180 t four-car unit at 110 km/h into a free 15 t deformable obstacle",
            vec![four_car_unit(110.0), obstacle()],
            stack(cab_end()),
        ),
        "en15227-s1-semiactive-36" => {
            // Scenario 1 with semi-active dampers where a damper can act: one at the colliding
            // interface, in parallel with the two cab ends' stacks, and one in every
            // inter-vehicle coupler, in parallel with its draft gear and tube (both units fitted
            // alike). The cab cars' structures stay passive. The scenario of DampingEN15227-v0.
            let mut s = en15227("en15227-s1-units-36")?;
            let (lo, hi) = S1_SEMI_ACTIVE;
            s.name = name.into();
            s.description = format!(
                "{}; semi-active dampers (20 kN·s/m – 3 MN·s/m, 20 ms lag) at the colliding interface and in every inter-vehicle coupler",
                s.description
            );
            for i in std::iter::once(&mut s.contact).chain(s.trains.iter_mut().map(|t| &mut t.coupler)) {
                i.damping = lo;
                i.semi_active = semi(lo, hi);
            }
            s
        }
        "lumped-unit-semiactive-36" => {
            // The 7-mass 80 t unit with compression-only links (no tension, no vehicle) into an
            // identical one through two central-coupler curves in series, a semi-active damper
            // in parallel: the DampingEN15227-v0 task's earlier scenario, kept as the model its
            // earlier results (and the benchmarks' lumped case) were computed on.
            let mut s = identical_units_of(name, passenger_unit_lumped);
            s.description = "the 7-mass 80 t lumped unit (links without tension) into an identical one at 36 km/h through central-coupler crush curves with a semi-active damper (20 kN·s/m – 3 MN·s/m, 20 ms lag) in parallel".into();
            s.contact.damping = 2e4;
            s.contact.semi_active = semi(2e4, 3e6);
            s
        }
        "peer-c1-wall" => {
            // The peer's C1 case (its own label: "EN15227-inspired ... (not compliance)", the wagon
            // replaced by a rigid wall): the vehicle at 36 km/h into the wall through its
            // tabulated side-buffer law, nonlinear elastic (the same curve loading and unloading,
            // its last force held beyond its last point, no damping), its friction pair.
            let mut s = crash_scenario(
                name,
                "the peer simulator's 7-mass 80 t passenger vehicle into a rigid wall at 36 km/h (its EN 15227 C1 case)",
                vec![passenger_unit(36.0)],
                Interface::default(),
            );
            s.barrier = Some(Interface {
                elastic: Some(Elastic {
                    stiffness: 0.0,
                    exponent: 1.0,
                    curve: Some(curve(&SIDE_BUFFERS)),
                    hysteresis: Hysteresis::None,
                    restitution: 1.0,
                }),
                ..Interface::default()
            });
            s.resistance.mu_s = 0.35;
            s.resistance.mu_k = 0.25;
            s.gap = 0.01;
            s
        }
        "peer-ice1-wall" => {
            // The peer's ice1 case: its 7-mass ICE-1-style car (4 and 10 t masses, Bouc-Wen
            // structure yielding at 8 MN after 0.1 m) at 80 km/h into a rigid wall through its
            // Lankarani-Nikravesh contact 45e6·δ^1.5 (N, m), restitution 0.8, μs/μk 0.40/0.30,
            // 10 mm gap.
            let (fy, uy) = ICE1_YIELD;
            let car = |m: f64| Carriage {
                mass: m,
                length: 20.0 / 6.0,
                brake_force: 0.0,
                brake_lag: 1.0,
            };
            let mut s = crash_scenario(
                name,
                "the peer simulator's 7-mass ICE-1-style car into a rigid wall at 80 km/h (its ice1 case)",
                vec![Train {
                    carriages: ICE1_MASSES.iter().rev().map(|&m| car(m)).collect(),
                    coupler: Interface::default(),
                    speed_kmh: 22.22 * 3.6,
                    vehicles: one_vehicle(ICE1_MASSES.len(), structure(fy, uy)),
                }],
                Interface::default(),
            );
            s.barrier = Some(Interface {
                elastic: Some(Elastic {
                    stiffness: ICE1_WALL.0,
                    exponent: ICE1_WALL.1,
                    curve: None,
                    hysteresis: Hysteresis::LankaraniNikravesh,
                    restitution: ICE1_WALL.2,
                }),
                ..Interface::default()
            });
            s.resistance.mu_s = 0.40;
            s.resistance.mu_k = 0.30;
            s.gap = 0.01;
            s
        }
        _ => return None,
    })
}

/// A built-in scenario by name.
pub fn preset(name: &str) -> Result<ValidScenario> {
    let s = match name {
        "seed-1v1-frictionless" => {
            let mut s = seed(
                name,
                "report Fig. 3-6: one 80 t carriage into another at 50 km/h, dampers only, no friction",
                1,
                1,
            );
            s.resistance.mu_s = 0.0;
            s.resistance.mu_k = 0.0;
            s
        }
        "seed-1v1" => seed(
            name,
            "report Fig. 8-11: one carriage into one, Coulomb stick-slip friction",
            1,
            1,
        ),
        "seed-extra-cart" => {
            let mut s = seed(
                name,
                "report Fig. 12-15: one carriage at 13.9 m/s stopped by its damper and friction",
                1,
                1,
            );
            s.trains.truncate(1);
            s.barrier = Some(Interface::damper(SEED_DAMPING));
            s
        }
        "seed-2v1" => seed(name, "report Fig. 16-20: a two-carriage train into one carriage", 2, 1),
        "seed-2v2" => seed(name, "report Fig. 21-25: the fully coupled 2+2 system", 2, 2),
        "default-2v2" => default_2v2(),
        "single-1v1" => {
            // One interface only, so the constant-force lower bound of the evaluation is exact.
            let mut s = default_2v2();
            for t in &mut s.trains {
                t.carriages.truncate(1);
            }
            s.name = name.into();
            s.description =
                "one 80 t carriage into another, 1 m semi-active crash absorber (default-2v2 cut to 1+1)".into();
            s
        }
        "realistic" => realistic(),
        other => match en15227(other) {
            Some(s) => s,
            None => {
                let known = NAMES.join(", ");
                return Err(Error::rejected(
                    Domain::Scenario,
                    "preset",
                    format!("{name:?}"),
                    format!("one of {known}"),
                    format!("unknown preset {name:?}; known presets: {known}"),
                ));
            }
        },
    };
    ValidScenario::new(s)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::physics::{Chunk, Model};

    /// `en15227-s1-semiactive-36` is scenario 1 with semi-active dampers at the colliding
    /// interface and the six inter-vehicle couplers and nothing else changed; it validates, and
    /// with every damper at either end of its range no end stop engages and no structure link
    /// leaves its elastic range (the vehicles hold together).
    #[test]
    fn scenario_1_semi_active_is_scenario_1_with_dampers() {
        let s1 = preset("en15227-s1-units-36").unwrap();
        let sa = preset("en15227-s1-semiactive-36").unwrap();
        assert_eq!(sa.n_carriages(), s1.n_carriages());
        let (a, b) = (sa.interfaces(), s1.interfaces());
        assert_eq!(a.len(), b.len());
        let mut semi_at = vec![];
        for (j, (x, y)) in a.iter().zip(&b).enumerate() {
            let mut x_spec = x.spec.clone();
            if x_spec.semi_active.is_some() {
                semi_at.push(j);
                assert_eq!(x_spec.semi_active, semi(S1_SEMI_ACTIVE.0, S1_SEMI_ACTIVE.1));
                x_spec.semi_active = None;
                x_spec.damping = 0.0;
            }
            assert_eq!(&x_spec, y.spec, "interface {j}");
        }
        // Trains of masses [nose, body, car, car, body, nose]: couplers 1-3 and 7-9, contact 5.
        assert_eq!(semi_at, vec![1, 2, 3, 5, 7, 8, 9]);
        assert_eq!(sa.semi_active_interfaces(), semi_at);
        // Every structure link is a cab car's, of one elastic range.
        let range = sa.trains[0].vehicles[0].elastic_range();
        let links: Vec<usize> = a
            .iter()
            .enumerate()
            .filter(|(_, s)| s.field.contains("].vehicles["))
            .map(|(j, _)| j)
            .collect();
        assert_eq!(links.len(), 4, "two cab cars per unit");
        let m = Model::new(&sa);
        for c in [S1_SEMI_ACTIVE.0, S1_SEMI_ACTIVE.1] {
            let mut ch = Chunk::new(&m, 1);
            for &j in &m.semi {
                ch.set_damping(&m, 0, j, c);
            }
            for _ in 0..(1.5 / m.h).round() as usize {
                ch.substep(&m);
                assert!(!ch.end_stop_now[0], "c = {c}: an end stop engaged");
                for &j in &links {
                    assert!(ch.delta[j].abs() <= range, "c = {c}: link {j} at {} m", ch.delta[j]);
                }
            }
            assert!(ch.ledger(&m, 0).relative_error().abs() < 1e-9);
        }
        // The peak leaves out the cab cars' crush-zone masses (the front and rear noses).
        assert_eq!(m.in_peak, [0., 1., 1., 1., 1., 0., 0., 1., 1., 1., 1., 0.]);
    }
}
