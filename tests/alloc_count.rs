//! Stepping allocates nothing: a counting global allocator around `Chunk::substep` and, after a
//! warm-up, `Batch::step` (auto-reset inside the measured window included). On one thread the
//! count is exactly zero. On a rayon pool the stepping itself allocates nothing; rayon's job
//! injection from the calling thread recycles one queue block per few dozen calls, so the test
//! pins that to well under one allocation per step (amortised and bounded, not per step).
//!
//! Everything runs in one `#[test]` so that no other test thread allocates while we count.

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicUsize, Ordering};

use crash_env::env::MAX_LANES;
use crash_env::{preset, ActionMode, Batch, Chunk, EnvConfig, EnvSpec, Model, ResetOptions};

struct Counting;

static ALLOCS: AtomicUsize = AtomicUsize::new(0);

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        ALLOCS.fetch_add(1, Ordering::SeqCst);
        unsafe { System.alloc(layout) }
    }
    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        ALLOCS.fetch_add(1, Ordering::SeqCst);
        unsafe { System.alloc_zeroed(layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        ALLOCS.fetch_add(1, Ordering::SeqCst);
        unsafe { System.realloc(ptr, layout, new_size) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

fn allocations_during(f: impl FnOnce()) -> usize {
    let before = ALLOCS.load(Ordering::SeqCst);
    f();
    ALLOCS.load(Ordering::SeqCst) - before
}

fn check_chunk(name: &str) {
    let m = Model::new(&preset(name).unwrap());
    let mut ch = Chunk::new(&m, MAX_LANES);
    ch.substep(&m);
    let n = allocations_during(|| {
        for _ in 0..3000 {
            ch.substep(&m);
        }
    });
    assert_eq!(n, 0, "{name}: Chunk::substep allocated {n} times in 3000 substeps");
}

fn check_batch(name: &str, mode: ActionMode, num_envs: usize, threads: usize) {
    let sc = preset(name).unwrap();
    let spec = EnvSpec::new(&sc, EnvConfig::defaults(mode)).unwrap();
    let (ad, od) = (spec.act_dim, spec.obs_dim);
    let max_steps = spec.max_steps as usize;
    let mut b = Batch::new(spec, num_envs, threads, true).unwrap();
    let actions: Vec<f32> = (0..num_envs * ad).map(|k| ((k % 7) as f32 - 3.0) / 3.0).collect();
    let mut obs = vec![0.0f32; num_envs * od];
    let mut final_obs = vec![0.0f32; num_envs * od];
    let mut reward = vec![0.0f32; num_envs];
    let mut terminated = vec![false; num_envs];
    let mut truncated = vec![false; num_envs];
    b.reset(&[7], &ResetOptions::default(), None, &mut obs).unwrap();
    // One step; returns how many episodes ended in it.
    let mut step = || {
        b.step(
            &actions,
            &mut obs,
            &mut reward,
            &mut terminated,
            &mut truncated,
            &mut final_obs,
        )
        .unwrap();
        terminated.iter().zip(&truncated).filter(|(a, b)| **a || **b).count()
    };
    for _ in 0..10 {
        step();
    }
    let mut ended = 0;
    let steps = max_steps + 10;
    let n = allocations_during(|| {
        // Longer than an episode can last, so every lane auto-resets inside the window.
        for _ in 0..steps {
            ended += step();
        }
    });
    assert!(ended >= num_envs, "{name}: only {ended} episodes ended in the window");
    if threads == 1 {
        assert_eq!(
            n, 0,
            "{name}, {num_envs} envs: Batch::step allocated {n} times after warm-up"
        );
    } else {
        assert!(
            n * 16 <= steps,
            "{name}, {num_envs} envs, {threads} threads: {n} allocations in {steps} steps"
        );
    }
    eprintln!("{name}, {num_envs} envs, {threads} threads: {n} allocations in {steps} steps");
}

#[test]
fn stepping_allocates_nothing() {
    for name in ["default-2v2", "realistic", "seed-2v2", "seed-extra-cart"] {
        check_chunk(name);
    }
    for threads in [1, 2] {
        check_batch("default-2v2", ActionMode::Damping, 256, threads);
        check_batch("default-2v2", ActionMode::Both, 100, threads);
        check_batch("realistic", ActionMode::Braking, 130, threads);
    }
}
