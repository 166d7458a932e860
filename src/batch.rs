//! The native batch: `N` environment lanes over one scenario, split into struct-of-arrays chunks
//! that the calling thread and a rayon pool step in parallel. Lanes are independent, so results
//! do not depend on the chunking or the number of threads. The single environment is a batch of
//! one.
//!
//! With one thread a step allocates nothing. With `T` threads the stepping itself allocates
//! nothing; handing the pool its `T - 1` shares costs one small job box each, freed before the
//! step returns, so live memory never grows: `tests/alloc_count.rs` pins both.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Mutex;
use std::time::Instant;

use crate::env::{Autoreset, EnvChunk, EnvSpec, Info, InfoEntry, ResetOptions, StepOut, INFO_ENTRIES, MAX_LANES};
use crate::error::{Domain, Error, Result};
use crate::limits;

/// Smallest step (envs × carriages) that is shared out with the pool: below it the calling thread
/// steps every chunk alone, since waking a parked worker costs more than it saves for small
/// batches (docs/benchmarks.md has the measurements behind the value).
pub const PARALLEL_MIN_CARRIAGE_LANES: usize = 4096;

/// Most environments in one batch.
pub const MAX_ENVS: usize = 1 << 24;

/// Most threads one batch may use (the calling thread included).
pub const MAX_THREADS: usize = 256;

/// How often long work asks its caller whether to stop: at least this long between two asks.
pub const INTERRUPT_POLL: std::time::Duration = std::time::Duration::from_millis(20);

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
    pub autoreset: Autoreset,
    pool: Option<rayon::ThreadPool>,
    num_threads: usize,
    /// The actions of the next step, copied in by [`Batch::set_actions`] and checked there: what
    /// the step uses is what was checked, whatever happens to the caller's buffer meanwhile.
    actions: Vec<f32>,
    /// A step was interrupted part-way: some envs moved on and some did not, so every env must
    /// be reset before the next step.
    interrupted: bool,
    /// The actions last given were accepted (a rejected set is never stepped with).
    actions_ok: bool,
}

/// The physical state of one env, per carriage and per interface.
#[derive(Debug, Clone, PartialEq)]
pub struct LaneState {
    /// Carriage centre positions, m.
    pub x: Vec<f64>,
    /// Velocities, m/s.
    pub v: Vec<f64>,
    /// Mean accelerations over the last control step, m/s².
    pub a: Vec<f64>,
    /// Brake application per carriage, 0-1.
    pub brake: Vec<f64>,
    /// Interface deflections (compression positive), m.
    pub deflection: Vec<f64>,
    /// Interface forces (compression positive), N.
    pub force: Vec<f64>,
    /// Interface damping, N·s/m.
    pub damping: Vec<f64>,
    /// Episode time, s.
    pub time: f64,
}

impl Batch {
    /// `num_envs` lanes; `num_threads` workers (0: one per core, 1: the calling thread only).
    /// Refused beyond [`MAX_ENVS`], [`MAX_THREADS`] or the memory limit ([`limits::max_bytes`]).
    pub fn new(spec: EnvSpec, num_envs: usize, num_threads: usize, autoreset: impl Into<Autoreset>) -> Result<Self> {
        let autoreset = autoreset.into();
        if !(1..=MAX_ENVS).contains(&num_envs) {
            return Err(Error::config(
                "num_envs",
                num_envs,
                format!("must be an integer >= 1 and <= {MAX_ENVS}"),
            ));
        }
        let bytes = Self::bytes_needed(&spec, num_envs);
        limits::check_bytes("num_envs", num_envs, bytes, "a batch of that many envs")?;
        // The system may still refuse what the limit admits (an address-space limit): ask for
        // the memory once, fallibly, so that a refusal is an error (MemoryError) rather than an
        // abort part-way through building the chunks. Never touched, so never paged in.
        drop(limits::try_vec::<u8>(
            usize::try_from(bytes).unwrap_or(usize::MAX),
            "a batch of that many envs",
        )?);
        let threads = resolve_threads(num_threads)?;
        // The calling thread is one of the `threads`: the pool holds the others.
        let pool = if threads > 1 {
            Some(
                rayon::ThreadPoolBuilder::new()
                    .num_threads(threads - 1)
                    .build()
                    .map_err(|e| {
                        Error::config(
                            "num_threads",
                            num_threads,
                            format!("could not start {} worker threads: {e}", threads - 1),
                        )
                    })?,
            )
        } else {
            None
        };
        let lpc = num_envs.div_ceil(threads).clamp(1, MAX_LANES);
        let mut chunks = Vec::new();
        let mut first = 0;
        while first < num_envs {
            let n = lpc.min(num_envs - first);
            chunks.push(EnvChunk::new(&spec, n));
            first += n;
        }
        Ok(Batch {
            actions: vec![0.0; num_envs * spec.act_dim],
            spec,
            chunks,
            lanes_per_chunk: lpc,
            num_envs,
            autoreset,
            pool,
            num_threads: threads,
            interrupted: false,
            actions_ok: true,
        })
    }

    /// Memory a batch of `num_envs` envs needs, bytes: the core's state and the caller's
    /// observation, final-observation, reward and info buffers (what a vector env holds).
    pub fn bytes_needed(spec: &EnvSpec, num_envs: usize) -> u64 {
        let m = &spec.model;
        // f64 rows per lane: physics (x, v, u, accel, v_start per carriage; deflection, force,
        // damping, command, largest deflection twice per interface; brake commands; ledger
        // terms), statistics twice; f32: observations twice plus actions; the info blocks.
        let f64s = 5 * m.n_car + 6 * m.n_if + m.n_trains + 8 + 2 * 16 + INFO_ENTRIES.len() * (1 + m.n_if);
        let f32s = 2 * spec.obs_dim + spec.act_dim + 1;
        let per_lane = 8 * f64s + 4 * f32s + 64;
        (per_lane as u64).saturating_mul(num_envs as u64)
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

    /// Check an env index.
    pub fn check_env(&self, e: usize) -> Result<()> {
        if e >= self.num_envs {
            return Err(Error::config(
                "env index",
                e,
                format!("must be < num_envs = {}", self.num_envs),
            ));
        }
        Ok(())
    }

    /// Reset environments. `seeds`: none, one base seed (env `i` gets `seed + i`), or one per env.
    /// `only`: reset just these envs (all when `None`). Observations of the reset envs are
    /// written into `obs` `[num_envs × obs_dim]`. Nothing changes when anything is rejected.
    pub fn reset(&mut self, seeds: &[u64], opt: &ResetOptions, only: Option<&[usize]>, obs: &mut [f32]) -> Result<()> {
        opt.validate()?;
        let od = self.spec.obs_dim;
        if obs.len() != self.num_envs * od {
            return Err(buffer_error("obs", obs.len(), self.num_envs * od));
        }
        if !(seeds.len() <= 1 || seeds.len() == self.num_envs) {
            return Err(Error::config(
                "seed",
                format!("{} seeds", seeds.len()),
                format!("give one seed, or one per environment ({})", self.num_envs),
            ));
        }
        if let [base] = seeds {
            if only.is_none() && base.checked_add(self.num_envs as u64 - 1).is_none() {
                return Err(Error::config("seed", base, "seed + num_envs - 1 must stay below 2**64"));
            }
        }
        let all: Vec<usize>;
        let envs = match only {
            Some(e) => {
                if let Some(&bad) = e.iter().find(|&&e| e >= self.num_envs) {
                    self.check_env(bad)?;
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
        if only.is_none() {
            self.interrupted = false;
        }
        Ok(())
    }

    /// The shape an action batch must have: `(num_envs, act_dim)`, or `(act_dim,)` for a single
    /// env's actions when `single` is set.
    pub fn check_action_shape(&self, shape: &[usize], single: bool) -> Result<()> {
        let ad = self.spec.act_dim;
        let want: Vec<usize> = if single { vec![ad] } else { vec![self.num_envs, ad] };
        if shape != want.as_slice() {
            let fmt = |s: &[usize]| match s {
                [a] => format!("({a},)"),
                _ => format!("({})", s.iter().map(|x| x.to_string()).collect::<Vec<_>>().join(", ")),
            };
            return Err(Error::rejected(
                Domain::Action,
                "action",
                fmt(shape),
                format!("shape {}", fmt(&want)),
                format!("action has shape {}, expected {}", fmt(shape), fmt(&want)),
            ));
        }
        Ok(())
    }

    /// Copy the next step's actions (`[num_envs × act_dim]`, row-major) into the batch and check
    /// them there: a wrong count, NaN or inf is refused (the next step then refuses to run until
    /// actions are accepted); finite values outside [-1, 1] are clipped. Values are taken as f64
    /// so that a value too large for f32 is clipped rather than turned into inf.
    pub fn set_actions(&mut self, actions: impl ExactSizeIterator<Item = f64>) -> Result<()> {
        self.check_action_count(actions.len())?;
        let mut finite = true;
        for (dst, a) in self.actions.iter_mut().zip(actions) {
            finite &= a.is_finite();
            *dst = a.clamp(-1.0, 1.0) as f32;
        }
        self.accept_actions(finite)
    }

    /// [`Batch::set_actions`] from f32 values (the same results: clipping an f32 in f32 or in
    /// f64 gives the same value), in one loop that vectorises.
    pub fn set_actions_f32(&mut self, actions: &[f32]) -> Result<()> {
        self.check_action_count(actions.len())?;
        let mut finite = true;
        for (dst, &a) in self.actions.iter_mut().zip(actions) {
            finite &= a.is_finite();
            *dst = a.clamp(-1.0, 1.0);
        }
        self.accept_actions(finite)
    }

    fn check_action_count(&self, got: usize) -> Result<()> {
        let ad = self.spec.act_dim;
        let n = self.num_envs * ad;
        if got != n {
            return Err(Error::rejected(
                Domain::Action,
                "action",
                format!("{got} values"),
                format!("{n} values"),
                format!(
                    "action has {got} values, expected {n} (num_envs {} x action dimension {ad})",
                    self.num_envs
                ),
            ));
        }
        Ok(())
    }

    /// After the copy: accept the actions, or refuse them naming the first non-finite entry.
    fn accept_actions(&mut self, finite: bool) -> Result<()> {
        self.actions_ok = finite;
        if finite {
            return Ok(());
        }
        let ad = self.spec.act_dim.max(1);
        let k = self.actions.iter().position(|a| !a.is_finite()).unwrap_or(0);
        let a = self.actions[k];
        Err(Error::rejected(
            Domain::Action,
            "action",
            a,
            "finite numbers",
            format!(
                "action contains NaN or inf ({a}) at env {}, entry {}; every entry must be finite (values outside [-1, 1] are clipped)",
                k / ad,
                k % ad
            ),
        ))
    }

    /// Check that every env may step now.
    fn check_steppable(&self) -> Result<()> {
        if !self.actions_ok {
            return Err(Error::rejected(
                Domain::Action,
                "action",
                "refused",
                "finite numbers",
                "the last actions given were refused; give accepted actions before stepping",
            ));
        }
        let state_error = |e: Option<usize>, msg: String| {
            Error::rejected(
                Domain::State,
                "env",
                e.map_or_else(|| "all".to_string(), |e| e.to_string()),
                "an env that has been reset and whose episode has not ended",
                msg,
            )
        };
        if self.interrupted {
            return Err(state_error(
                None,
                "the last step() was interrupted part-way; call reset() before stepping again".into(),
            ));
        }
        for (c, ch) in self.chunks.iter().enumerate() {
            for l in 0..ch.lanes() {
                let e = c * self.lanes_per_chunk + l;
                if !ch.started[l] {
                    return Err(state_error(Some(e), format!("env {e}: step() before reset()")));
                }
                if ch.done[l] && self.autoreset != Autoreset::NextStep {
                    return Err(state_error(
                        Some(e),
                        format!("env {e}: step() after the episode ended; call reset() first"),
                    ));
                }
            }
        }
        Ok(())
    }

    /// One control step of every environment with the actions given (see
    /// [`Batch::set_actions`], here from f32). Nothing changes when they are rejected.
    pub fn step(
        &mut self,
        actions: &[f32],
        obs: &mut [f32],
        reward: &mut [f32],
        terminated: &mut [bool],
        truncated: &mut [bool],
        final_obs: &mut [f32],
    ) -> Result<()> {
        self.set_actions_f32(actions)?;
        self.step_set(obs, reward, terminated, truncated, final_obs, &mut || false)
    }

    /// One control step of every environment with the actions last given to
    /// [`Batch::set_actions`]. Buffers: `obs` and `final_obs [N × obs_dim]`, `reward`,
    /// `terminated`, `truncated [N]`. The calling thread asks `interrupt` at most every
    /// [`INTERRUPT_POLL`] between chunks whether to stop; if it says so, the step ends with
    /// [`Error::Interrupted`] and every env must be reset before the next step.
    pub fn step_set(
        &mut self,
        obs: &mut [f32],
        reward: &mut [f32],
        terminated: &mut [bool],
        truncated: &mut [bool],
        final_obs: &mut [f32],
        interrupt: &mut dyn FnMut() -> bool,
    ) -> Result<()> {
        self.check_steppable()?;
        let (n, od, ad, lpc) = (
            self.num_envs,
            self.spec.obs_dim,
            self.spec.act_dim,
            self.lanes_per_chunk,
        );
        for (name, got, want) in [
            ("obs", obs.len(), n * od),
            ("final_obs", final_obs.len(), n * od),
            ("reward", reward.len(), n),
            ("terminated", terminated.len(), n),
            ("truncated", truncated.len(), n),
        ] {
            if got != want {
                return Err(buffer_error(name, got, want));
            }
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
        let mut items = self
            .chunks
            .iter_mut()
            .zip(self.actions.chunks(act_chunk))
            .zip(obs.chunks_mut(lpc * od))
            .zip(reward.chunks_mut(lpc))
            .zip(
                terminated
                    .chunks_mut(lpc)
                    .zip(truncated.chunks_mut(lpc).zip(final_obs.chunks_mut(lpc * od))),
            );
        let threads = self.num_threads;
        // Asked by the calling thread between its chunks, at most every INTERRUPT_POLL.
        let stop = AtomicBool::new(false);
        let mut last_poll = Instant::now();
        let mut poll = || {
            if last_poll.elapsed() >= INTERRUPT_POLL {
                last_poll = Instant::now();
                if interrupt() {
                    stop.store(true, Ordering::Relaxed);
                }
            }
            stop.load(Ordering::Relaxed)
        };
        let stopped = match self
            .pool
            .as_ref()
            .filter(|_| n * spec.model.n_car >= PARALLEL_MIN_CARRIAGE_LANES)
        {
            // One thread, or too little work to be worth waking a worker for.
            None => loop {
                match items.next() {
                    Some(w) => work(w),
                    None => break false,
                }
                if poll() {
                    break true;
                }
            },
            // The calling thread takes chunks too, from the same queue as the pool's
            // `threads - 1` workers: it starts at once instead of waiting for a parked worker
            // to wake, and whoever is quicker takes more chunks.
            Some(pool) => {
                let items = Mutex::new(items);
                let next = || {
                    if stop.load(Ordering::Relaxed) {
                        return None;
                    }
                    items.lock().unwrap_or_else(|e| e.into_inner()).next()
                };
                pool.in_place_scope(|s| {
                    for _ in 1..threads {
                        s.spawn(|_| {
                            while let Some(w) = next() {
                                work(w);
                            }
                        });
                    }
                    while let Some(w) = next() {
                        work(w);
                        if poll() {
                            break;
                        }
                    }
                });
                stop.load(Ordering::Relaxed)
            }
        };
        if stopped {
            self.interrupted = true;
            return Err(Error::Interrupted);
        }
        Ok(())
    }

    /// Summary of env `e`: the current episode, or the one that ended at the last step.
    pub fn info(&self, e: usize, final_episode: bool) -> Info {
        let (c, l) = self.locate(e);
        self.chunks[c].info(&self.spec, l, final_episode)
    }

    /// Rows of each kind of [`INFO_ENTRIES`]: (floats, flags, per-interface entries).
    pub fn info_rows() -> (usize, usize, usize) {
        INFO_ENTRIES.iter().fold((0, 0, 0), |(f, b, r), (_, e)| match e {
            InfoEntry::Float(_) => (f + 1, b, r),
            InfoEntry::Flag(_) => (f, b + 1, r),
            InfoEntry::PerInterface(_) => (f, b, r + 1),
        })
    }

    /// Write the summaries of envs `envs` into three blocks, one row per entry of its kind in
    /// [`INFO_ENTRIES`] order: `floats [n_float × num_envs]`, `flags [n_flag × num_envs]` and
    /// `per_interface [n_per_interface × num_envs × n_if]`. Columns of other envs are left as
    /// they are.
    pub fn infos_into(
        &self,
        envs: &[usize],
        final_episode: bool,
        floats: &mut [f64],
        flags: &mut [bool],
        per_interface: &mut [f64],
    ) -> Result<()> {
        let (n, n_if) = (self.num_envs, self.spec.model.n_if);
        let (nf, nb, nr) = Self::info_rows();
        for (name, got, want) in [
            ("floats", floats.len(), nf * n),
            ("flags", flags.len(), nb * n),
            ("per_interface", per_interface.len(), nr * n * n_if),
        ] {
            if got != want {
                return Err(buffer_error(name, got, want));
            }
        }
        for &e in envs {
            self.check_env(e)?;
        }
        for &e in envs {
            let i = self.info(e, final_episode);
            let (mut kf, mut kb, mut kr) = (0, 0, 0);
            for (_, entry) in INFO_ENTRIES {
                match entry {
                    InfoEntry::Float(f) => {
                        floats[kf * n + e] = f(&i);
                        kf += 1;
                    }
                    InfoEntry::Flag(f) => {
                        flags[kb * n + e] = f(&i);
                        kb += 1;
                    }
                    InfoEntry::PerInterface(f) => {
                        let at = (kr * n + e) * n_if;
                        per_interface[at..at + n_if].copy_from_slice(f(&i));
                        kr += 1;
                    }
                }
            }
        }
        Ok(())
    }

    /// Peak deceleration (g) of every env's current episode, or of the episodes that just
    /// ended, into `out` (`num_envs` values).
    pub fn peaks_into(&self, final_episode: bool, out: &mut [f64]) -> Result<()> {
        if out.len() != self.num_envs {
            return Err(Error::rejected(
                Domain::State,
                "out",
                format!("{} values", out.len()),
                format!("{} values", self.num_envs),
                format!("out holds {} values, expected num_envs = {}", out.len(), self.num_envs),
            ));
        }
        let g = self.spec.model.g;
        let peaks = self.chunks.iter().flat_map(|c| {
            let st = if final_episode { &c.final_stats } else { &c.stats };
            st.peak.iter().map(move |p| p / g)
        });
        for (o, p) in out.iter_mut().zip(peaks) {
            *o = p;
        }
        Ok(())
    }

    /// Physical state of env `e`.
    pub fn lane_state(&self, e: usize) -> Result<LaneState> {
        self.check_env(e)?;
        let (c, l) = self.locate(e);
        let ch = &self.chunks[c];
        let ph = &ch.phys;
        let nl = ph.lanes;
        let m = &self.spec.model;
        let col = |v: &[f64], rows: usize| -> Vec<f64> { (0..rows).map(|r| v[r * nl + l]).collect() };
        Ok(LaneState {
            x: col(&ph.x, m.n_car),
            v: col(&ph.v, m.n_car),
            a: col(&ch.accel, m.n_car),
            brake: col(&ph.u, m.n_car),
            deflection: col(&ph.delta, m.n_if),
            force: col(&ph.force, m.n_if),
            damping: col(&ph.c, m.n_if),
            time: ch.stats.steps[l] as f64 * self.spec.cfg.control_dt,
        })
    }

    /// The whole mutable state (every lane's physics, episode statistics and generator) as
    /// bytes; [`Batch::restore`] puts it back exactly, also into a batch with another number of
    /// threads. Refused beyond the memory limit (the text's size is counted first).
    pub fn snapshot(&self) -> Result<Vec<u8>> {
        let len = self.snapshot_len()?;
        let mut out = limits::try_vec(len, "a state snapshot")?;
        serde_json::to_writer(&mut out, &self.chunks).map_err(|e| Error::Internal(e.to_string()))?;
        Ok(out)
    }

    /// The size of [`Batch::snapshot`], bytes, counted without building it, and checked against
    /// the memory limit.
    pub fn snapshot_len(&self) -> Result<usize> {
        let len = self.text_len();
        limits::check_bytes("state", format!("{len} bytes"), len, "a state snapshot")?;
        usize::try_from(len).map_err(|_| Error::Internal("snapshot size".into()))
    }

    /// Write [`Batch::snapshot`] into `out`, which holds exactly [`Batch::snapshot_len`] bytes
    /// (so that a caller can build it in its own memory, without a copy).
    pub fn snapshot_into(&self, out: &mut [u8]) -> Result<()> {
        let len = out.len();
        let mut w = &mut *out;
        serde_json::to_writer(&mut w, &self.chunks).map_err(|e| Error::Internal(e.to_string()))?;
        if !w.is_empty() {
            return Err(Error::Internal(format!("snapshot shorter than its {len} bytes")));
        }
        Ok(())
    }

    /// The length of the snapshot's text, bytes, counted as it is written (nothing kept).
    fn text_len(&self) -> u64 {
        let mut n = limits::ByteCount::default();
        serde_json::to_writer(&mut n, &self.chunks).expect("finite state serialises");
        n.0
    }

    /// Restore a [`Batch::snapshot`] taken from a batch of the same scenario, configuration and
    /// number of envs. Every array's length and every value's range is checked first; nothing
    /// changes when the snapshot does not fit. What parsing allocates is bounded before it
    /// starts: a snapshot that fits holds fewer values than this batch's own text has bytes
    /// (every value takes at least two; chunking differs with the thread count), and 16 bytes a
    /// value (8 per number, growth) are admitted.
    pub fn restore(&mut self, bytes: &[u8]) -> Result<()> {
        let misfit = |why: String| {
            Error::rejected(
                Domain::State,
                "state",
                format!("{} bytes", bytes.len()),
                "a snapshot() of a batch of the same scenario, configuration and number of envs",
                format!("state snapshot does not fit this batch: {why}"),
            )
        };
        let values = limits::json_values_bound(bytes);
        let own = self.text_len();
        if values > own + 1024 {
            return Err(misfit(format!(
                "it holds up to {values} values; a snapshot of this batch holds fewer than {own}"
            )));
        }
        let need = values.saturating_mul(16);
        limits::check_bytes(
            "state",
            format!("{} bytes", bytes.len()),
            need,
            "restoring a state snapshot",
        )?;
        // As in `new`: a refusal by the system is an error, not an abort inside the parser.
        drop(limits::try_vec::<u8>(
            usize::try_from(need).unwrap_or(usize::MAX),
            "restoring a state snapshot",
        )?);
        let chunks: Vec<EnvChunk> = serde_json::from_slice(bytes).map_err(|e| misfit(e.to_string()))?;
        let lanes: Vec<usize> = chunks.iter().map(|c| c.lanes()).collect();
        let lpc = lanes.first().copied().unwrap_or(0);
        if lanes.iter().sum::<usize>() != self.num_envs
            || !(1..=MAX_LANES).contains(&lpc)
            || lanes.iter().rev().skip(1).any(|&l| l != lpc)
            || lanes.last().is_some_and(|&l| l == 0 || l > lpc)
        {
            return Err(misfit(format!(
                "its chunks hold {lanes:?} envs; this batch has {} envs",
                self.num_envs
            )));
        }
        for (c, ch) in chunks.iter().enumerate() {
            ch.check(&self.spec)
                .map_err(|why| misfit(format!("chunk {c}: {why}")))?;
        }
        self.chunks = chunks;
        self.lanes_per_chunk = lpc;
        self.interrupted = false;
        Ok(())
    }

    /// Which envs' episodes have ended and not been reset yet.
    pub fn ended(&self) -> Vec<bool> {
        self.chunks.iter().flat_map(|c| c.done.iter().copied()).collect()
    }

    /// Current observation of env `e`.
    pub fn observe(&self, e: usize, obs: &mut [f32]) {
        let (c, l) = self.locate(e);
        self.chunks[c].write_obs(&self.spec, l, obs);
    }
}

/// `num_threads` resolved: 0 is one per core; at most [`MAX_THREADS`].
pub fn resolve_threads(num_threads: usize) -> Result<usize> {
    if num_threads > MAX_THREADS {
        return Err(Error::config(
            "num_threads",
            num_threads,
            format!("must be an integer >= 0 (0: one per core) and <= {MAX_THREADS}"),
        ));
    }
    Ok(if num_threads == 0 {
        std::thread::available_parallelism()
            .map_or(1, |n| n.get())
            .min(MAX_THREADS)
    } else {
        num_threads
    })
}

fn buffer_error(name: &str, got: usize, want: usize) -> Error {
    Error::rejected(
        Domain::State,
        name,
        format!("{got} values"),
        format!("{want} values"),
        format!("{name} buffer holds {got} values, expected {want}"),
    )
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
