//! Fuzzing of scenario parsing and env configuration (the bad-input rules in docs/robustness.md:
//! no panic, only `Err`).
//!
//! * random text, and the presets' TOML/JSON with random mutations (numbers swapped for extreme
//!   values, tokens inserted, bytes deleted, keys misspelled), through `ValidScenario::from_toml_str` /
//!   `from_json_str`;
//! * random `toml::Value` trees over the scenario's field names through `Scenario::from_value`
//!   (how Python dicts arrive);
//! * random environment configurations through `EnvSpec::new` and a few batch steps.
//!
//! Whatever parses must be a valid scenario that round-trips through TOML and, simulated, stays
//! finite ([`accepted_scenarios_stay_finite`]).
//!
//! 256 cases per test by default (a few seconds in release); the long mode is
//! `PROPTEST_CASES=100000 cargo test --release --test integration fuzz_scenario::`.

use std::collections::BTreeMap;

use crash_env::env::{ActionMode, EnvConfig, EnvSpec, ResetOptions};
use crash_env::{preset, Batch, Chunk, Model, Scenario, ValidScenario};
use proptest::prelude::*;

use crate::common::cfg;

/// Values that stress validation: signs, zero, subnormals, huge, non-finite, wrong types.
const EXTREME: &[&str] = &[
    "nan",
    "+nan",
    "-nan",
    "inf",
    "-inf",
    "0",
    "0.0",
    "-0.0",
    "-1",
    "-1e-300",
    "1e-320",
    "5e-324",
    "1e-300",
    "1e300",
    "1.7976931348623157e308",
    "9223372036854775807",
    "-9223372036854775808",
    "1e-9",
    "1e9",
    "1e15",
    "\"x\"",
    "true",
    "[]",
    "{}",
    "[1.0]",
    "{ mass = 1.0 }",
];

/// Tokens to insert: structure, misspelled and duplicated keys.
const TOKENS: &[&str] = &[
    "[",
    "]",
    "{",
    "}",
    "=",
    ",",
    "\n",
    "\"",
    "#",
    ".",
    "[[trains]]\n",
    "[[trains.carriages]]\nmass = 1.0\n",
    "[trains.coupler]\n",
    "[contact]\n",
    "[barrier]\n",
    "[resistance]\n",
    "masss = 1.0\n",
    "mass = 2.0\n",
    "substep = 1.0\n",
    "stroke = 0.0\n",
    "semi_active = { c_min = 2.0, c_max = 1.0 }\n",
    "trains = []\n",
    "gap = -1\n",
    "speed_kmh = nan\n",
    "\u{0}",
    "\u{feff}",
    "é",
    "[[trains]]\ncarriages = []\n",
];

fn preset_texts() -> Vec<String> {
    crash_env::presets::NAMES
        .iter()
        .flat_map(|n| {
            let s = preset(n).unwrap();
            [s.to_toml(), s.to_json()]
        })
        .collect()
}

#[derive(Debug, Clone)]
enum Mutation {
    /// Replace the `k`-th number in the text with an extreme value.
    Number(usize, usize),
    /// Insert a token at a fractional position.
    Insert(f64, usize),
    /// Delete `n` bytes at a fractional position.
    Delete(f64, usize),
    /// Duplicate a line.
    DupLine(usize),
    /// Flip one character of an identifier (misspell a key).
    Misspell(usize, char),
}

fn mutation() -> impl Strategy<Value = Mutation> {
    prop_oneof![
        4 => (any::<usize>(), 0..EXTREME.len()).prop_map(|(k, e)| Mutation::Number(k, e)),
        2 => (0.0f64..1.0, 0..TOKENS.len()).prop_map(|(p, t)| Mutation::Insert(p, t)),
        1 => (0.0f64..1.0, 1usize..8).prop_map(|(p, n)| Mutation::Delete(p, n)),
        1 => any::<usize>().prop_map(Mutation::DupLine),
        1 => (any::<usize>(), prop::char::range('a', 'z')).prop_map(|(k, c)| Mutation::Misspell(k, c)),
    ]
}

fn char_floor(s: &str, mut i: usize) -> usize {
    i = i.min(s.len());
    while !s.is_char_boundary(i) {
        i -= 1;
    }
    i
}

fn apply(text: &str, m: &Mutation) -> String {
    let mut s = text.to_string();
    match *m {
        Mutation::Number(k, e) => {
            // Spans of numbers (digits, signs, '.', 'e') that follow "= " or ": " or "[ ".
            let b = s.as_bytes();
            let mut spans = vec![];
            let mut i = 0;
            while i < b.len() {
                if (b[i].is_ascii_digit() || b[i] == b'-') && i > 0 && matches!(b[i - 1], b' ' | b':' | b'[' | b',') {
                    let j = (i..b.len())
                        .find(|&j| !(b[j].is_ascii_digit() || matches!(b[j], b'.' | b'e' | b'E' | b'-' | b'+')))
                        .unwrap_or(b.len());
                    spans.push((i, j));
                    i = j;
                } else {
                    i += 1;
                }
            }
            if !spans.is_empty() {
                let (a, z) = spans[k % spans.len()];
                s.replace_range(a..z, EXTREME[e]);
            }
        }
        Mutation::Insert(p, t) => {
            let at = char_floor(&s, (p * s.len() as f64) as usize);
            s.insert_str(at, TOKENS[t]);
        }
        Mutation::Delete(p, n) => {
            let a = char_floor(&s, (p * s.len() as f64) as usize);
            let z = char_floor(&s, a + n);
            s.replace_range(a..z, "");
        }
        Mutation::DupLine(k) => {
            let lines: Vec<&str> = s.lines().collect();
            if !lines.is_empty() {
                let k = k % lines.len();
                let mut out: Vec<&str> = lines[..=k].to_vec();
                out.push(lines[k]);
                out.extend_from_slice(&lines[k + 1..]);
                s = out.join("\n");
            }
        }
        Mutation::Misspell(k, c) => {
            let idx: Vec<usize> = s
                .char_indices()
                .filter(|(_, ch)| ch.is_ascii_lowercase())
                .map(|(i, _)| i)
                .collect();
            if !idx.is_empty() {
                let i = idx[k % idx.len()];
                s.replace_range(i..i + 1, &c.to_string());
            }
        }
    }
    s
}

/// What must hold for any scenario a parser accepted.
fn check_accepted(sc: &ValidScenario) -> Result<(), TestCaseError> {
    prop_assert!(sc.validate().is_ok());
    let back = ValidScenario::from_toml_str(&sc.to_toml());
    prop_assert!(back.as_ref() == Ok(sc), "TOML round trip: {back:?}");
    let back = ValidScenario::from_json_str(&sc.to_json());
    prop_assert!(back.as_ref() == Ok(sc), "JSON round trip: {back:?}");
    let h_max = sc.max_stable_substep();
    prop_assert!(
        h_max > 0.0 && sc.substep <= h_max,
        "h = {}, h_max = {h_max}",
        sc.substep
    );
    Ok(())
}

/// Simulate 200 substeps (at most 0.5 s) of an accepted scenario: state stays finite.
fn check_finite(sc: &ValidScenario) -> Result<(), TestCaseError> {
    let m = Model::new(sc);
    let mut ch = Chunk::new(&m, 1);
    prop_assert!(ch.e_initial[0].is_finite(), "initial energy {}", ch.e_initial[0]);
    let n = ((0.5 / sc.substep) as usize).clamp(1, 200);
    for s in 0..n {
        ch.substep(&m);
        let ok = [&ch.x, &ch.v, &ch.delta, &ch.force, &ch.e_damper, &ch.e_friction]
            .iter()
            .all(|v| v.iter().all(|x| x.is_finite()));
        prop_assert!(
            ok,
            "non-finite state at substep {s}: v = {:?}, force = {:?}",
            ch.v,
            ch.force
        );
    }
    prop_assert!(ch.ledger(&m, 0).balance_error().is_finite());
    Ok(())
}

fn mutated_docs() -> impl Strategy<Value = (bool, String)> {
    let texts = preset_texts();
    (0..texts.len(), prop::collection::vec(mutation(), 1..6)).prop_map(move |(i, ms)| {
        let mut s = texts[i].clone();
        for m in &ms {
            s = apply(&s, m);
        }
        (i % 2 == 0, s)
    })
}

/// Field names the value trees draw from (plus a few near misses).
const KEYS: &[&str] = &[
    "name",
    "description",
    "trains",
    "carriages",
    "mass",
    "length",
    "brake_force",
    "brake_lag",
    "coupler",
    "speed_kmh",
    "contact",
    "barrier",
    "resistance",
    "mu_s",
    "mu_k",
    "davis_a",
    "davis_b",
    "davis_c",
    "adhesion",
    "g",
    "substep",
    "gap",
    "stiffness",
    "damping",
    "stroke",
    "end_stop_stiffness",
    "end_stop_damping",
    "semi_active",
    "c_min",
    "c_max",
    "lag",
    "masss",
    "Mass",
    "",
];

fn leaf() -> impl Strategy<Value = toml::Value> {
    prop_oneof![
        4 => prop_oneof![
            any::<f64>(),
            Just(f64::NAN),
            Just(f64::INFINITY),
            Just(f64::MIN_POSITIVE / 4.0),
            -1e6f64..1e6,
            0.0f64..1.0,
            1e3f64..1e8,
        ]
        .prop_map(toml::Value::Float),
        1 => any::<i64>().prop_map(toml::Value::Integer),
        1 => any::<bool>().prop_map(toml::Value::Boolean),
        1 => "[a-z_]{0,8}".prop_map(toml::Value::String),
    ]
}

fn value_tree() -> impl Strategy<Value = toml::Value> {
    leaf().prop_recursive(5, 96, 8, |inner| {
        prop_oneof![
            prop::collection::vec(inner.clone(), 0..4).prop_map(toml::Value::Array),
            prop::collection::btree_map(prop::sample::select(KEYS), inner, 0..8).prop_map(|m: BTreeMap<&str, _>| {
                toml::Value::Table(m.into_iter().map(|(k, v)| (k.to_string(), v)).collect())
            }),
        ]
    })
}

/// A preset as a value tree with one field somewhere replaced by a random leaf or subtree.
fn perturbed_preset() -> impl Strategy<Value = toml::Value> {
    let presets: Vec<toml::Value> = crash_env::presets::NAMES
        .iter()
        .map(|n| toml::Value::try_from(&*preset(n).unwrap()).unwrap())
        .collect();
    (
        0..presets.len(),
        prop::collection::vec((any::<usize>(), prop_oneof![3 => leaf(), 1 => value_tree()]), 1..4),
    )
        .prop_map(move |(i, edits)| {
            let mut v = presets[i].clone();
            for (k, new) in edits {
                replace_nth(&mut v, k, new);
            }
            v
        })
}

fn count(v: &toml::Value) -> usize {
    1 + match v {
        toml::Value::Table(t) => t.values().map(count).sum(),
        toml::Value::Array(a) => a.iter().map(count).sum(),
        _ => 0,
    }
}

fn replace_nth(v: &mut toml::Value, k: usize, new: toml::Value) {
    let n = count(v);
    let mut target = k % n;
    fn walk(v: &mut toml::Value, target: &mut usize, new: &mut Option<toml::Value>) {
        if *target == 0 {
            if let Some(x) = new.take() {
                *v = x;
            }
            return;
        }
        *target -= 1;
        match v {
            toml::Value::Table(t) => t.iter_mut().for_each(|(_, x)| walk(x, target, new)),
            toml::Value::Array(a) => a.iter_mut().for_each(|x| walk(x, target, new)),
            _ => {}
        }
    }
    walk(v, &mut target, &mut Some(new));
}

fn any_number() -> impl Strategy<Value = f64> {
    prop_oneof![
        3 => -10.0f64..100.0,
        1 => any::<f64>(),
        1 => prop::sample::select(vec![0.0, -0.0, f64::NAN, f64::INFINITY, f64::NEG_INFINITY, 1e-3, 1e-4, 0.0105, 1e300]),
    ]
}

proptest! {
    #![proptest_config(cfg(256))]

    /// Arbitrary text: an `Err`, never a panic.
    #[test]
    fn random_text_never_panics(s in "\\PC{0,400}") {
        let _ = ValidScenario::from_toml_str(&s);
        let _ = ValidScenario::from_json_str(&s);
    }

    /// Presets' TOML and JSON, mutated: an `Err`, or a valid scenario that round-trips.
    #[test]
    fn mutated_documents_never_panic((is_toml, text) in mutated_docs()) {
        let r = if is_toml { ValidScenario::from_toml_str(&text) } else { ValidScenario::from_json_str(&text) };
        match r {
            Ok(sc) => check_accepted(&sc)?,
            Err(e) => prop_assert!(!e.to_string().is_empty()),
        }
    }

    /// Random value trees (Python dicts): an `Err`, never a panic.
    #[test]
    fn random_value_trees_never_panic(v in value_tree()) {
        if let Ok(sc) = ValidScenario::from_value(v) {
            check_accepted(&sc)?;
        }
    }

    /// Presets with random fields replaced: an `Err` naming something, or a valid scenario.
    #[test]
    fn perturbed_presets_never_panic(v in perturbed_preset()) {
        match ValidScenario::from_value(v) {
            Ok(sc) => check_accepted(&sc)?,
            Err(e) => prop_assert!(!e.to_string().is_empty()),
        }
    }
}

fn stays_finite(v: toml::Value) -> Result<(), TestCaseError> {
    if let Ok(sc) = ValidScenario::from_value(v) {
        if sc.n_carriages() <= 64 {
            check_finite(&sc)?;
        }
    }
    Ok(())
}

#[allow(clippy::too_many_arguments)]
fn env_steps_finite(
    p: usize,
    mode: usize,
    speed: (f64, f64),
    gap: (f64, f64),
    control_dt: f64,
    max_time: f64,
    w: (f64, f64),
    reset_speed: Option<f64>,
    actions: &[f32],
) -> Result<(), TestCaseError> {
    let sc = preset(crash_env::presets::NAMES[p]).unwrap();
    let action_mode = [ActionMode::Damping, ActionMode::Braking, ActionMode::Both][mode];
    let cfg = EnvConfig {
        action_mode,
        speed_range_kmh: speed,
        gap_range_m: gap,
        // Keep accepted control steps short enough for a quick test (the core allows up to 10 s).
        control_dt: if control_dt.abs() > 1.0 { 1.0 } else { control_dt },
        max_time,
        w_runout: w.0,
        w_jerk: w.1,
        observe_accel: w.0 > w.1,
    };
    let Ok(spec) = EnvSpec::new(&sc, cfg) else {
        return Ok(());
    };
    let (n, od, ad) = (3usize, spec.obs_dim, spec.act_dim);
    let mut b = Batch::new(spec, n, 1, true).unwrap();
    let mut obs = vec![0f32; n * od];
    let opt = ResetOptions {
        seed: None,
        speed_kmh: reset_speed.map(|s| s.min(200.0)),
        gap_m: None,
    };
    if b.reset(&[1], &opt, None, &mut obs).is_err() {
        return Ok(());
    }
    let (mut r, mut te, mut tr, mut fo) = (vec![0f32; n], vec![false; n], vec![false; n], vec![0f32; n * od]);
    for k in 0..3 {
        let a: Vec<f32> = (0..n * ad).map(|q| actions[(k * n * ad + q) % actions.len()]).collect();
        b.step(&a, &mut obs, &mut r, &mut te, &mut tr, &mut fo).unwrap();
        prop_assert!(obs.iter().chain(&r).all(|x| x.is_finite()), "obs {obs:?} reward {r:?}");
    }
    Ok(())
}

proptest! {
    #![proptest_config(cfg(256))]

    /// Every scenario the parsers accept simulates finitely (presets with fields replaced by any
    /// number, including subnormal, huge and non-finite ones, or by random subtrees).
    #[test]
    fn accepted_scenarios_stay_finite(v in perturbed_preset()) {
        stays_finite(v)?;
    }

    /// Random environment configurations: an `Err`, or an env that resets and steps finitely.
    #[test]
    fn env_configs_never_panic(
        p in 0..crash_env::presets::NAMES.len(),
        mode in 0..3usize,
        speed in (any_number(), any_number()),
        gap in (any_number(), any_number()),
        control_dt in any_number(),
        max_time in any_number(),
        w in (any_number(), any_number()),
        reset_speed in prop::option::of(any_number()),
        actions in prop::collection::vec(-3.0f32..3.0, 1..64),
    ) {
        env_steps_finite(p, mode, speed, gap, control_dt, max_time, w, reset_speed, &actions)?;
    }
}

/// What the fuzzer found while validation was being hardened, as concrete documents that
/// validation must reject: each was once accepted and then overflowed to inf/NaN while stepping.
#[test]
fn fuzz_findings_are_rejected() {
    let base = || preset("default-2v2").unwrap().into_inner();
    let mut bad: Vec<(&str, Scenario)> = vec![];
    let mut s = base();
    s.trains[1].speed_kmh = -4e162;
    bad.push(("A: speed_kmh -4e162 (kinetic energy inf)", s));
    let mut s = base();
    s.trains[0].carriages[1].mass = 9.2e-309;
    bad.push(("B: subnormal mass", s));
    let mut s = base();
    s.gap = 2.5e116;
    bad.push(("C: gap 2.5e116 m", s));
    let mut s = base();
    s.trains[0].coupler.end_stop_damping = 5e275;
    bad.push(("E: end_stop_damping 5e275 (gamma^2 overflows)", s));
    let mut s = base();
    s.contact.stiffness = 1e308;
    s.contact.end_stop_stiffness = 1e308;
    bad.push((
        "F: stiffness + end_stop_stiffness overflow to inf (eigenvalues NaN, treated as 0)",
        s,
    ));
    let mut failures = vec![];
    for (what, sc) in &bad {
        if sc.validate().is_ok() {
            failures.push(format!(
                "{what}: accepted, max_stable_substep = {:e}",
                sc.max_stable_substep()
            ));
        }
    }
    let sc = base();
    let env_bad = [
        (
            "A: speed_range_kmh (0, 3e52)",
            EnvConfig {
                speed_range_kmh: (0.0, 3e52),
                ..EnvConfig::defaults(ActionMode::Damping)
            },
        ),
        (
            "C: gap_range_m (0, 2.5e116)",
            EnvConfig {
                gap_range_m: (0.0, 2.5e116),
                ..EnvConfig::defaults(ActionMode::Damping)
            },
        ),
        (
            "D: reward_jerk 4e57",
            EnvConfig {
                w_jerk: 4e57,
                ..EnvConfig::defaults(ActionMode::Damping)
            },
        ),
        (
            "G: control_dt 1e6 s (1e9 substeps per step)",
            EnvConfig {
                control_dt: 1e6,
                max_time: 1e6,
                ..EnvConfig::defaults(ActionMode::Damping)
            },
        ),
    ];
    for (what, cfg) in env_bad {
        if EnvSpec::new(&ValidScenario::new(sc.clone()).unwrap(), cfg).is_ok() {
            failures.push(format!("{what}: accepted"));
        }
    }
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}
