//! A fixed amount of stepping for instruction-count profiles (`valgrind --tool=callgrind`) and
//! before/after comparisons; see docs/benchmarks.md.
//!
//! `cargo run --release --example profile_step -- [batch|chunk] [preset] [num_envs] [steps] [threads] [mode] [actions]`
//!
//! * `batch`: `steps` control steps of a [`Batch`] of `num_envs` envs in action mode `mode`
//!   (`damping`, the default, `braking` or `both`; auto-reset
//!   in the same step), after 50 warm-up steps so that impacts and resets are in the mix;
//!   `actions`: `zero` (the default: every command at mid-range) or `random` (eight fixed sets
//!   of uniform commands in [-1, 1], taken in turn, so that every command changes every step);
//! * `chunk`: the physics alone, `steps` control steps' worth of substeps of one chunk of
//!   [`MAX_LANES`] lanes.

use std::hint::black_box;

use crash_env::env::MAX_LANES;
use crash_env::{preset, ActionMode, Batch, Chunk, EnvConfig, EnvSpec, Model, ResetOptions};

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let arg = |i: usize, d: &str| args.get(i).cloned().unwrap_or_else(|| d.to_string());
    let what = arg(0, "batch");
    let name = arg(1, "default-2v2");
    let n: usize = arg(2, "4096").parse().expect("num_envs");
    let steps: usize = arg(3, "100").parse().expect("steps");
    let threads: usize = arg(4, "1").parse().expect("threads");
    let mode = match arg(5, "damping").as_str() {
        "damping" => ActionMode::Damping,
        "braking" => ActionMode::Braking,
        "both" => ActionMode::Both,
        m => panic!("mode {m}: damping, braking or both"),
    };
    let random = match arg(6, "zero").as_str() {
        "zero" => false,
        "random" => true,
        a => panic!("actions {a}: zero or random"),
    };
    let sc = preset(&name).expect("preset");
    match what.as_str() {
        "batch" => {
            let spec = EnvSpec::new(&sc, EnvConfig::defaults(mode)).unwrap();
            let (ad, od) = (spec.act_dim, spec.obs_dim);
            let mut b = Batch::new(spec, n, threads, true).unwrap();
            let mut seed = 12345u64;
            let mut draw = || {
                seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
                if random {
                    (seed >> 40) as f32 / (1u64 << 23) as f32 - 1.0
                } else {
                    0.0
                }
            };
            let sets: Vec<Vec<f32>> = (0..8).map(|_| (0..n * ad).map(|_| draw()).collect()).collect();
            let mut t = 0;
            let (mut obs, mut fin) = (vec![0.0f32; n * od], vec![0.0f32; n * od]);
            let (mut rew, mut te, mut tr) = (vec![0.0f32; n], vec![false; n], vec![false; n]);
            b.reset(&[0], &ResetOptions::default(), None, &mut obs).unwrap();
            let mut step = || {
                t += 1;
                b.step(black_box(&sets[t % 8]), &mut obs, &mut rew, &mut te, &mut tr, &mut fin)
                    .unwrap()
            };
            for _ in 0..50 {
                step();
            }
            measured(steps, step);
        }
        "chunk" => {
            let m = Model::new(&sc);
            let mut ch = Chunk::new(&m, MAX_LANES);
            let n_sub = 10;
            ch.advance(&m, 50 * n_sub);
            measured(steps, || ch.advance(black_box(&m), n_sub));
            black_box(&ch);
        }
        _ => panic!("batch or chunk"),
    }
}

/// The measured part: `callgrind --toggle-collect='profile_step::measured*'` counts only this.
#[inline(never)]
fn measured(steps: usize, mut f: impl FnMut()) {
    for _ in 0..steps {
        f();
    }
}
