//! The native batch: `N` environment lanes over one scenario, split into struct-of-arrays chunks
//! that the calling thread and a rayon pool step in parallel. Lanes are independent, so results
//! do not depend on the chunking or the number of threads. The single environment is a batch of
//! one.
//!
//! With one thread a step allocates nothing. With `T` threads the stepping itself allocates
//! nothing; handing the pool its `T - 1` shares costs one small job box each, freed before the
//! step returns, so live memory never grows: `tests/alloc_count.rs` pins both.

use std::sync::Mutex;

use crate::env::{EnvChunk, EnvSpec, Info, ResetOptions, StepOut, MAX_LANES};
use crate::error::{Error, Result};

/// Smallest step (envs × carriages) that is shared out with the pool: below it the calling thread
/// steps every chunk alone. Waking a parked worker costs more than it saves for small batches; on
/// the 2-vCPU VM this was tuned on, 2 threads took 2.5× longer than one at 256 `default-2v2` envs
/// (1024 carriage-lanes), broke even at 1024 envs and were 1.3-1.6× faster at 4096.
pub const PARALLEL_MIN_CARRIAGE_LANES: usize = 4096;

/// One chunk with its slices of the action and output buffers, as the zipped iterators yield it.
type ChunkWork<'a> = (
    (((&'a mut EnvChunk, &'a [f32]), &'a mut [f32]), &'a mut [f32]),
    (&'a mut [bool], (&'a mut [bool], &'a mut [f32])),
);

/// `N` environments stepped together.
pub struct Batch {
    /// Shared model and configuration.
    pub spec: EnvSpec,
    /// The chunks, in lane order; every chunk but the last holds `lanes_per_chunk` lanes.
    pub chunks: Vec<EnvChunk>,
    /// Lanes per chunk.
    pub lanes_per_chunk: usize,
    /// Number of environments.
    pub num_envs: usize,
    /// Reset finished lanes inside `step`.
    pub autoreset: bool,
    pool: Option<rayon::ThreadPool>,
    num_threads: usize,
}

impl Batch {
    /// `num_envs` lanes; `num_threads` workers (0: one per core, 1: the calling thread only).
    pub fn new(spec: EnvSpec, num_envs: usize, num_threads: usize, autoreset: bool) -> Result<Self> {
        if num_envs == 0 {
            return Err(Error::invalid("num_envs", 0, "must be an integer >= 1"));
        }
        let threads = if num_threads == 0 {
            std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1)
        } else {
            num_threads
        };
        // The calling thread is one of the `threads`: the pool holds the others.
        let pool = if threads > 1 {
            Some(
                rayon::ThreadPoolBuilder::new()
                    .num_threads(threads - 1)
                    .build()
                    .map_err(|e| Error::Internal(format!("thread pool: {e}")))?,
            )
        } else {
            None
        };
        let lpc = num_envs.div_ceil(threads).clamp(1, MAX_LANES);
        let mut chunks = Vec::new();
        let mut first = 0;
        while first < num_envs {
            let n = lpc.min(num_envs - first);
            chunks.push(EnvChunk::new(&spec, n, first));
            first += n;
        }
        Ok(Batch {
            spec,
            chunks,
            lanes_per_chunk: lpc,
            num_envs,
            autoreset,
            pool,
            num_threads: threads,
        })
    }

    /// Worker threads in use.
    pub fn num_threads(&self) -> usize {
        self.num_threads
    }

    /// Chunk and lane of environment `e`.
    #[inline]
    pub fn locate(&self, e: usize) -> (usize, usize) {
        (e / self.lanes_per_chunk, e % self.lanes_per_chunk)
    }

    /// Reset environments. `seeds`: none, one base seed (env `i` gets `seed + i`), or one per env.
    /// `only`: reset just these envs (all when `None`). Observations of the reset envs are
    /// written into `obs` `[num_envs × obs_dim]`.
    pub fn reset(&mut self, seeds: &[u64], opt: &ResetOptions, only: Option<&[usize]>, obs: &mut [f32]) -> Result<()> {
        opt.validate()?;
        let od = self.spec.obs_dim;
        if obs.len() != self.num_envs * od {
            return Err(Error::BadInput(format!(
                "observation buffer holds {} values, expected {} x {}",
                obs.len(),
                self.num_envs,
                od
            )));
        }
        if !(seeds.len() <= 1 || seeds.len() == self.num_envs) {
            return Err(Error::invalid(
                "seed",
                format!("{} seeds", seeds.len()),
                format!("give one seed, or one per environment ({})", self.num_envs),
            ));
        }
        let all: Vec<usize>;
        let envs = match only {
            Some(e) => {
                if let Some(&bad) = e.iter().find(|&&e| e >= self.num_envs) {
                    return Err(Error::invalid(
                        "env index",
                        bad,
                        format!("must be < num_envs = {}", self.num_envs),
                    ));
                }
                e
            }
            None => {
                all = (0..self.num_envs).collect();
                &all
            }
        };
        for &e in envs {
            let seed = match seeds.len() {
                0 => None,
                1 => Some(seeds[0].wrapping_add(e as u64)),
                _ => Some(seeds[e]),
            };
            let (c, l) = self.locate(e);
            let o = ResetOptions { seed, ..*opt };
            self.chunks[c].reset_lane(&self.spec, l, &o, &mut obs[e * od..(e + 1) * od]);
        }
        Ok(())
    }

    /// Check an action batch: shape and finiteness, before anything is touched.
    pub fn check_actions(&self, actions: &[f32]) -> Result<()> {
        let ad = self.spec.act_dim;
        if actions.len() != self.num_envs * ad {
            return Err(Error::BadInput(format!(
                "action has {} values, expected {} (num_envs {} x action dimension {})",
                actions.len(),
                self.num_envs * ad,
                self.num_envs,
                ad
            )));
        }
        if let Some(k) = actions.iter().position(|a| !a.is_finite()) {
            return Err(Error::BadInput(format!(
                "action contains NaN or inf ({}) at env {}, entry {}; every entry must be finite (values outside [-1, 1] are clipped)",
                actions[k],
                k / ad.max(1),
                k % ad.max(1)
            )));
        }
        for (c, ch) in self.chunks.iter().enumerate() {
            for l in 0..ch.lanes() {
                let e = c * self.lanes_per_chunk + l;
                if !ch.started[l] {
                    return Err(Error::BadInput(format!("env {e}: step() before reset()")));
                }
                if ch.done[l] {
                    return Err(Error::BadInput(format!(
                        "env {e}: step() after the episode ended; call reset() first"
                    )));
                }
            }
        }
        Ok(())
    }

    /// One control step of every environment. Buffers: `actions [N × act_dim]`, `obs` and
    /// `final_obs [N × obs_dim]`, `reward`, `terminated`, `truncated [N]`. Nothing changes when
    /// the actions are rejected.
    pub fn step(
        &mut self,
        actions: &[f32],
        obs: &mut [f32],
        reward: &mut [f32],
        terminated: &mut [bool],
        truncated: &mut [bool],
        final_obs: &mut [f32],
    ) -> Result<()> {
        self.check_actions(actions)?;
        let (n, od, ad, lpc) = (
            self.num_envs,
            self.spec.obs_dim,
            self.spec.act_dim,
            self.lanes_per_chunk,
        );
        if obs.len() != n * od
            || final_obs.len() != n * od
            || reward.len() != n
            || terminated.len() != n
            || truncated.len() != n
        {
            return Err(Error::BadInput("output buffers have the wrong size".into()));
        }
        let spec = &self.spec;
        let autoreset = self.autoreset;
        let work = |((((ch, a), o), r), (te, (tr, fo))): ChunkWork<'_>| {
            ch.step(
                spec,
                a,
                autoreset,
                StepOut {
                    obs: o,
                    reward: r,
                    terminated: te,
                    truncated: tr,
                    final_obs: fo,
                },
            );
        };
        // act_dim >= 1 always (EnvSpec::new rejects a mode with nothing to command).
        let act_chunk = lpc * ad;
        let items = self
            .chunks
            .iter_mut()
            .zip(actions.chunks(act_chunk))
            .zip(obs.chunks_mut(lpc * od))
            .zip(reward.chunks_mut(lpc))
            .zip(
                terminated
                    .chunks_mut(lpc)
                    .zip(truncated.chunks_mut(lpc).zip(final_obs.chunks_mut(lpc * od))),
            );
        let threads = self.num_threads;
        match self
            .pool
            .as_ref()
            .filter(|_| n * spec.model.n_car >= PARALLEL_MIN_CARRIAGE_LANES)
        {
            // One thread, or too little work to be worth waking a worker for.
            None => items.for_each(work),
            // The calling thread takes chunks too, from the same queue as the pool's
            // `threads - 1` workers: it starts at once instead of waiting for a parked worker
            // to wake, and whoever is quicker takes more chunks.
            Some(pool) => {
                let items = Mutex::new(items);
                let drain = || loop {
                    let next = items.lock().unwrap_or_else(|e| e.into_inner()).next();
                    match next {
                        Some(w) => work(w),
                        None => break,
                    }
                };
                pool.in_place_scope(|s| {
                    for _ in 1..threads {
                        s.spawn(|_| drain());
                    }
                    drain();
                });
            }
        }
        Ok(())
    }

    /// Summary of env `e`: the current episode, or the one that ended at the last step.
    pub fn info(&self, e: usize, final_episode: bool) -> Info {
        let (c, l) = self.locate(e);
        self.chunks[c].info(&self.spec, l, final_episode)
    }

    /// The whole mutable state (every lane's physics, episode statistics and generator) as
    /// bytes; [`Batch::restore`] puts it back exactly.
    pub fn snapshot(&self) -> Vec<u8> {
        serde_json::to_vec(&self.chunks).expect("finite state serialises")
    }

    /// Restore a [`Batch::snapshot`] taken from a batch of the same scenario, configuration and
    /// number of envs. Nothing changes when the snapshot does not fit.
    pub fn restore(&mut self, bytes: &[u8]) -> Result<()> {
        let chunks: Vec<EnvChunk> =
            serde_json::from_slice(bytes).map_err(|e| Error::BadInput(format!("state snapshot: {e}")))?;
        let m = &self.spec.model;
        let fits = chunks.len() == self.chunks.len()
            && chunks.iter().zip(&self.chunks).all(|(a, b)| {
                a.lanes() == b.lanes()
                    && a.phys.v.len() == m.n_car * a.lanes()
                    && a.phys.delta.len() == m.n_if * a.lanes()
                    && a.phys.u_cmd.len() == m.n_trains * a.lanes()
                    && a.stats.max_def.len() == m.n_if * a.lanes()
                    && a.rng.len() == a.lanes()
            });
        if !fits {
            return Err(Error::BadInput(
                "state snapshot does not fit this batch (different scenario, number of envs or threads layout)".into(),
            ));
        }
        self.chunks = chunks;
        Ok(())
    }

    /// Current observation of env `e`.
    pub fn observe(&self, e: usize, obs: &mut [f32]) {
        let (c, l) = self.locate(e);
        self.chunks[c].write_obs(&self.spec, l, obs);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::env::{ActionMode, EnvConfig};
    use crate::presets::preset;

    /// The calling thread and any number of pool workers share the chunks out differently from
    /// step to step; the results are the same bits whatever the split, and as on one thread.
    #[test]
    fn results_do_not_depend_on_the_thread_count() {
        let spec = EnvSpec::new(&preset("default-2v2").unwrap(), EnvConfig::defaults(ActionMode::Both)).unwrap();
        let (ad, od) = (spec.act_dim, spec.obs_dim);
        let run = |threads: usize, n: usize| {
            let mut b = Batch::new(spec.clone(), n, threads, true).unwrap();
            let (mut obs, mut fin) = (vec![0.0f32; n * od], vec![0.0f32; n * od]);
            let (mut rew, mut te, mut tr) = (vec![0.0f32; n], vec![false; n], vec![false; n]);
            b.reset(&[9], &ResetOptions::default(), None, &mut obs).unwrap();
            let mut trace = Vec::new();
            for k in 0..250 {
                let a: Vec<f32> = (0..n * ad)
                    .map(|i| (((i * 31 + k * 17) % 41) as f32 / 20.0) - 1.0)
                    .collect();
                b.step(&a, &mut obs, &mut rew, &mut te, &mut tr, &mut fin).unwrap();
                trace.extend(obs.iter().chain(&rew).chain(&fin).map(|x| x.to_bits()));
                trace.extend(te.iter().chain(&tr).map(|&f| f as u32));
            }
            trace
        };
        // Below and above the size from which the pool takes a share.
        for n in [300, PARALLEL_MIN_CARRIAGE_LANES / spec.model.n_car + 76] {
            let one = run(1, n);
            for threads in [2, 3, 5] {
                assert!(run(threads, n) == one, "{n} envs: {threads} threads differ from one");
            }
        }
    }
}
