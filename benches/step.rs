//! Nanoseconds per carriage-substep.
//!
//! * `batch_step/<preset>/threads=<t>`: one control step of a [`Batch`] of 4096 environments
//!   (actions, `n_sub` substeps, observations, reward, termination, auto-reset), as the native
//!   vector envs call it. Throughput is counted in carriage-substeps
//!   (`num_envs × n_carriages × n_sub` per iteration), so criterion's `thrpt` line is
//!   carriage-substeps per second and `time / elements` is ns per carriage-substep.
//! * `chunk_substep/<preset>`: the bare physics, [`Chunk::advance`] by one control step's
//!   substeps ([`SUBSTEPS`]) over one chunk of [`MAX_LANES`] lanes, single-threaded.
//! * `chunks_substep` (summary only): the same over a batch's worth of chunks (4096 lanes) in
//!   turn, as a batch step runs them: the physics share of `batch_step`.
//!
//! Run with `cargo bench --features bench --bench step` (add `-- --quick` for a short run). Besides criterion's
//! own report, a one-line summary per benchmark with ns per carriage-substep is printed at the end.

use std::hint::black_box;
use std::time::{Duration, Instant};

use criterion::{criterion_group, BenchmarkId, Criterion, Throughput};

use crash_env::env::MAX_LANES;
use crash_env::{preset, ActionMode, Batch, Chunk, EnvConfig, EnvSpec, Model, ResetOptions};

const NUM_ENVS: usize = 4096;
const PRESETS: [&str; 2] = ["default-2v2", "realistic"];
/// Substeps per control step at the defaults (10 ms control step, 1 ms substep).
const SUBSTEPS: usize = 10;

struct Buffers {
    actions: Vec<f32>,
    obs: Vec<f32>,
    final_obs: Vec<f32>,
    reward: Vec<f32>,
    terminated: Vec<bool>,
    truncated: Vec<bool>,
}

fn make_batch(name: &str, num_envs: usize, threads: usize) -> (Batch, Buffers) {
    let sc = preset(name).unwrap();
    let spec = EnvSpec::new(&sc, EnvConfig::defaults(ActionMode::Damping)).unwrap();
    let (ad, od) = (spec.act_dim, spec.obs_dim);
    let mut b = Batch::new(spec, num_envs, threads, true).unwrap();
    let mut buf = Buffers {
        // A fixed mid-range damping command for every semi-active interface.
        actions: vec![0.0; num_envs * ad],
        obs: vec![0.0; num_envs * od],
        final_obs: vec![0.0; num_envs * od],
        reward: vec![0.0; num_envs],
        terminated: vec![false; num_envs],
        truncated: vec![false; num_envs],
    };
    b.reset(&[0], &ResetOptions::default(), None, &mut buf.obs).unwrap();
    (b, buf)
}

fn step(b: &mut Batch, buf: &mut Buffers) {
    b.step(
        black_box(&buf.actions),
        &mut buf.obs,
        &mut buf.reward,
        &mut buf.terminated,
        &mut buf.truncated,
        &mut buf.final_obs,
    )
    .unwrap();
}

/// Carriage-substeps in one batch step.
fn work(b: &Batch) -> u64 {
    (b.num_envs * b.spec.model.n_car * b.spec.n_sub) as u64
}

fn bench_batch(c: &mut Criterion) {
    let mut g = c.benchmark_group("batch_step");
    g.measurement_time(Duration::from_secs(4)).sample_size(20);
    for name in PRESETS {
        for threads in [1, 2] {
            let (mut b, mut buf) = make_batch(name, NUM_ENVS, threads);
            // Warm-up: run well into the episodes so resets and impacts are in the mix.
            for _ in 0..50 {
                step(&mut b, &mut buf);
            }
            g.throughput(Throughput::Elements(work(&b)));
            g.bench_function(BenchmarkId::new(name, format!("threads={threads}")), |bch| {
                bch.iter(|| step(&mut b, &mut buf))
            });
        }
    }
    g.finish();
}

fn bench_chunk(c: &mut Criterion) {
    let mut g = c.benchmark_group("chunk_substep");
    g.measurement_time(Duration::from_secs(3)).sample_size(20);
    for name in PRESETS {
        let m = Model::new(&preset(name).unwrap());
        let mut ch = Chunk::new(&m, MAX_LANES);
        g.throughput(Throughput::Elements((m.n_car * MAX_LANES * SUBSTEPS) as u64));
        g.bench_function(BenchmarkId::new(name, format!("lanes={MAX_LANES}")), |bch| {
            bch.iter(|| {
                ch.advance(black_box(&m), SUBSTEPS);
            })
        });
        black_box(&ch);
    }
    g.finish();
}

/// Nanoseconds this thread has run on a CPU, from `/proc/thread-self/schedstat` (Linux; `None`
/// elsewhere). On a virtual machine it leaves out the time the host took the CPU away (steal).
fn thread_cpu_ns() -> Option<u64> {
    let s = std::fs::read_to_string("/proc/thread-self/schedstat").ok()?;
    s.split_whitespace().next()?.parse().ok()
}

/// (stolen, total) jiffies of the whole machine, from `/proc/stat` (Linux; `None` elsewhere).
fn steal_counters() -> Option<(u64, u64)> {
    let s = std::fs::read_to_string("/proc/stat").ok()?;
    let t: Vec<u64> = s
        .lines()
        .next()?
        .split_whitespace()
        .skip(1)
        .take(8)
        .filter_map(|x| x.parse().ok())
        .collect();
    (t.len() == 8).then(|| (t[7], t.iter().sum()))
}

/// Time `rounds` rounds of `f`, each worth `work` carriage-substeps: medians of wall-clock ns and
/// of this thread's CPU ns per carriage-substep, the wall-clock min and max, and the median share
/// of the machine's CPU time stolen by the host.
fn timed(rounds: usize, work: f64, mut f: impl FnMut()) -> [f64; 5] {
    let median = |v: &mut Vec<f64>| {
        v.sort_by(f64::total_cmp);
        v.get(v.len() / 2).copied().unwrap_or(f64::NAN)
    };
    let (mut wall, mut cpu, mut steal) = (Vec::new(), Vec::new(), Vec::new());
    for _ in 0..rounds {
        let (s0, c0, t0) = (steal_counters(), thread_cpu_ns(), Instant::now());
        f();
        let w = t0.elapsed().as_secs_f64() * 1e9;
        let (c1, s1) = (thread_cpu_ns(), steal_counters());
        wall.push(w / work);
        if let (Some(a), Some(b)) = (c0, c1) {
            cpu.push((b - a) as f64 / work);
        }
        if let (Some((sa, ta)), Some((sb, tb))) = (s0, s1) {
            if tb > ta {
                steal.push((sb - sa) as f64 / (tb - ta) as f64);
            }
        }
    }
    let w = median(&mut wall);
    [w, wall[0], wall[rounds - 1], median(&mut cpu), median(&mut steal)]
}

/// A plain timing loop (median of rounds) so the summary does not depend on criterion's output
/// format: ns per carriage-substep for each benchmark above. Rounds of 50-100 ms: some virtual
/// machines account a thread's CPU time in 4 ms ticks. Besides wall-clock time, rows that
/// run on this thread alone give its CPU time per carriage-substep, which the host's steal does
/// not inflate; every row gives the steal during its rounds.
fn summary() {
    let rounds = 7;
    println!("\nsummary: ns per carriage-substep (median of {rounds} rounds; cpu: this thread's CPU time)");
    let line = |what: &str, name: &str, cfg: String, threads: usize, [w, lo, hi, cpu, steal]: [f64; 5]| {
        let cpu = if threads == 1 {
            format!(", cpu {cpu:.2}")
        } else {
            String::new()
        };
        println!(
            "  {what:<14} {name:<12} threads={threads} {cfg:<15} {w:6.2} ns (min {lo:.2}, max {hi:.2}{cpu}; steal {:.0}%)",
            100.0 * steal
        );
    };
    for name in PRESETS {
        for threads in [1, 2] {
            let (mut b, mut buf) = make_batch(name, NUM_ENVS, threads);
            for _ in 0..20 {
                step(&mut b, &mut buf);
            }
            let steps = 100;
            let t = timed(rounds, (steps as u64 * work(&b)) as f64, || {
                for _ in 0..steps {
                    step(&mut b, &mut buf);
                }
            });
            line("batch_step", name, format!("num_envs={NUM_ENVS}:"), threads, t);
        }
        let m = Model::new(&preset(name).unwrap());
        let mut ch = Chunk::new(&m, MAX_LANES);
        let n = 100_000;
        let t = timed(rounds, (n * m.n_car * MAX_LANES) as f64, || {
            for _ in 0..n / SUBSTEPS {
                ch.advance(black_box(&m), SUBSTEPS);
            }
        });
        line("chunk_substep", name, format!("lanes={MAX_LANES}:"), 1, t);
        // The same physics over a batch's worth of chunks in turn, as a batch step runs them:
        // each chunk's state comes back from beyond L1/L2 once per control step.
        let mut chunks: Vec<Chunk> = (0..NUM_ENVS / MAX_LANES).map(|_| Chunk::new(&m, MAX_LANES)).collect();
        let steps = 300;
        let t = timed(rounds, (steps * SUBSTEPS * m.n_car * NUM_ENVS) as f64, || {
            for _ in 0..steps {
                for ch in chunks.iter_mut() {
                    ch.advance(black_box(&m), SUBSTEPS);
                }
            }
        });
        line("chunks_substep", name, format!("num_envs={NUM_ENVS}:"), 1, t);
    }
}

criterion_group!(benches, bench_batch, bench_chunk);

fn main() {
    benches();
    Criterion::default().configure_from_args().final_summary();
    summary();
}
