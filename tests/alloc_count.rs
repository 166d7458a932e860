//! Stepping allocates nothing: a counting global allocator around `Chunk::substep` and, after a
//! warm-up, `Batch::step` (auto-reset inside the measured window included). On one thread the
//! count is exactly zero. With `T` threads the stepping itself allocates nothing; handing the
//! pool its `T - 1` shares boxes one small rayon job each (plus, every few dozen calls, a
//! recycled job-queue block), all freed before the step returns. The test pins the count to that
//! and the live bytes to no growth at all.
//!
//! Everything runs in one `#[test]` so that no other test thread allocates while we count; a
//! one-thread window counts only the measuring thread's allocations (the test harness's own
//! thread may allocate at any time), a pooled one every thread's.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};

use crash_env::env::MAX_LANES;
use crash_env::{preset, ActionMode, Batch, Chunk, EnvConfig, EnvSpec, Model, ResetOptions};

struct Counting;

static ALLOCS: AtomicUsize = AtomicUsize::new(0);
/// Bytes allocated minus bytes freed.
static LIVE: AtomicUsize = AtomicUsize::new(0);

/// Count every thread's allocations (a pool's workers too), not only the measuring thread's.
static ALL_THREADS: AtomicBool = AtomicBool::new(true);

thread_local! {
    /// Whether this thread is the one measuring.
    static MEASURING: Cell<bool> = const { Cell::new(false) };
}

fn counted() -> bool {
    ALL_THREADS.load(Ordering::SeqCst) || MEASURING.try_with(Cell::get).unwrap_or(false)
}

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        if counted() {
            ALLOCS.fetch_add(1, Ordering::SeqCst);
            LIVE.fetch_add(layout.size(), Ordering::SeqCst);
        }
        unsafe { System.alloc(layout) }
    }
    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        if counted() {
            ALLOCS.fetch_add(1, Ordering::SeqCst);
            LIVE.fetch_add(layout.size(), Ordering::SeqCst);
        }
        unsafe { System.alloc_zeroed(layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        if counted() {
            ALLOCS.fetch_add(1, Ordering::SeqCst);
            LIVE.fetch_add(new_size, Ordering::SeqCst);
            LIVE.fetch_sub(layout.size(), Ordering::SeqCst);
        }
        unsafe { System.realloc(ptr, layout, new_size) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        if counted() {
            LIVE.fetch_sub(layout.size(), Ordering::SeqCst);
        }
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

/// Allocations made while `f` runs, and the growth of live bytes (as a signed number): of every
/// thread, or only of this one.
fn allocations_during(all_threads: bool, f: impl FnOnce()) -> (usize, isize) {
    MEASURING.with(|m| m.set(true));
    ALL_THREADS.store(all_threads, Ordering::SeqCst);
    let (before, live) = (ALLOCS.load(Ordering::SeqCst), LIVE.load(Ordering::SeqCst));
    f();
    let counts = (
        ALLOCS.load(Ordering::SeqCst) - before,
        LIVE.load(Ordering::SeqCst) as isize - live as isize,
    );
    ALL_THREADS.store(true, Ordering::SeqCst);
    MEASURING.with(|m| m.set(false));
    counts
}

fn check_chunk(name: &str) {
    let m = Model::new(&preset(name).unwrap());
    let mut ch = Chunk::new(&m, MAX_LANES);
    ch.substep(&m);
    let (n, _) = allocations_during(false, || {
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
    let (n, growth) = allocations_during(threads > 1, || {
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
        // One job box per pool share per step, and a queue block now and then.
        assert!(
            n <= steps * (threads - 1) + steps / 16,
            "{name}, {num_envs} envs, {threads} threads: {n} allocations in {steps} steps"
        );
    }
    // Whatever a step allocates is freed by the time it returns, up to what rayon holds between
    // steps: a queue block kept for reuse, and job memory whose release the epoch-based
    // reclamation of its queues defers (on a busy machine, until a worker thread is scheduled
    // again). That stays bounded; a leak of more than about 200 bytes a step (64 KiB over a window
    // of 300 steps or more) exceeds the bound. Live bytes may fall: the worker threads of the previous
    // batches' pools exit, and free what they held, in the background.
    let bound = if threads == 1 { 0 } else { 64 * 1024 };
    assert!(
        growth <= bound,
        "{name}, {num_envs} envs, {threads} threads: live bytes grew by {growth} in {steps} steps"
    );
    eprintln!("{name}, {num_envs} envs, {threads} threads: {n} allocations in {steps} steps, live bytes {growth:+}");
}

#[test]
fn stepping_allocates_nothing() {
    for name in ["default-2v2", "realistic", "seed-2v2", "seed-extra-cart"] {
        check_chunk(name);
    }
    for threads in [1, 2, 3] {
        // 1100 envs of 4 carriages: large enough that the pool takes a share.
        check_batch("default-2v2", ActionMode::Damping, 1100, threads);
        check_batch("default-2v2", ActionMode::Damping, 256, threads);
        check_batch("default-2v2", ActionMode::Both, 100, threads);
        check_batch("realistic", ActionMode::Braking, 130, threads);
    }
}
