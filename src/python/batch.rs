//! `BatchEnv`: the native batch of environments behind the single env and both vector envs.
//! Arguments are converted here and checked by the core; outputs are written into the caller's
//! numpy buffers without copies.

use std::sync::{Mutex, MutexGuard, TryLockError};
use std::thread::ThreadId;

use numpy::ndarray::Dimension;
use numpy::{
    Element, IntoPyArray, PyArray, PyArray1, PyArray2, PyArray3, PyArrayMethods, PyReadwriteArray,
    PyUntypedArrayMethods,
};
use pyo3::prelude::*;
use pyo3::types::{PyBool, PyBytes, PyDict, PyFloat};

use super::convert::{self, count, number, pair, show};
use super::errors::{guarded, interruptible};
use super::scenario::PyScenario;
use crate::batch::{Batch, MAX_ENVS, MAX_THREADS};
use crate::env::{ActionMode, Autoreset, EnvConfig, EnvSpec, InfoEntry, INFO_ENTRIES};
use crate::error::{Domain, Error};

/// The native batch of environments (the core of `TrainCollisionEnv` and both vector envs).
/// Not thread-safe: a call while another thread is inside one, or holds the env in a `with`
/// block, raises `StateError`.
#[pyclass(name = "BatchEnv", module = "crash_env._core")]
pub struct PyBatch {
    inner: Mutex<Batch>,
    /// The thread that holds the env for a `with` block, and how many blocks deep.
    held: Mutex<Option<(ThreadId, usize)>>,
    /// A batch of one serving a single env: actions have shape `(act_dim,)`.
    single: bool,
}

/// An argument that was given and is not `None`.
fn given<'py>(o: Option<&Bound<'py, PyAny>>) -> Option<Bound<'py, PyAny>> {
    o.filter(|o| !o.is_none()).cloned()
}

/// An `EnvConfig` from the env keyword arguments; `None` is the core's default.
#[allow(clippy::too_many_arguments)]
fn config(
    action_mode: Option<&Bound<'_, PyAny>>,
    speed_range_kmh: Option<&Bound<'_, PyAny>>,
    gap_range_m: Option<&Bound<'_, PyAny>>,
    control_dt: Option<&Bound<'_, PyAny>>,
    max_time: Option<&Bound<'_, PyAny>>,
    reward_runout: Option<&Bound<'_, PyAny>>,
    reward_jerk: Option<&Bound<'_, PyAny>>,
    observe_accel: Option<&Bound<'_, PyAny>>,
) -> Result<EnvConfig, Error> {
    let mode = match given(action_mode) {
        None => ActionMode::Damping,
        Some(m) => match m.extract::<String>() {
            Ok(s) => ActionMode::parse(&s)?,
            Err(_) => ActionMode::parse(&show(&m))?,
        },
    };
    let mut cfg = EnvConfig::defaults(mode);
    if let Some(r) = given(speed_range_kmh) {
        cfg.speed_range_kmh = pair(&r, "speed_range_kmh", "km/h")?;
    }
    if let Some(r) = given(gap_range_m) {
        cfg.gap_range_m = pair(&r, "gap_range_m", "m")?;
    }
    let num = |o: Bound<'_, PyAny>, field: &str, allowed: &str| number(&o, Domain::Config, field, allowed);
    if let Some(c) = given(control_dt) {
        cfg.control_dt = num(
            c,
            "control_dt",
            "must be a finite number > 0 (s), a whole multiple of the substep",
        )?;
    }
    if let Some(t) = given(max_time) {
        cfg.max_time = num(t, "max_time", "must be a finite number >= control_dt (s)")?;
    }
    if let Some(w) = given(reward_runout) {
        cfg.w_runout = num(w, "reward_runout", "must be a finite number >= 0")?;
    }
    if let Some(w) = given(reward_jerk) {
        cfg.w_jerk = num(w, "reward_jerk", "must be a finite number >= 0")?;
    }
    if let Some(b) = given(observe_accel) {
        cfg.observe_accel = b
            .extract::<bool>()
            .map_err(|_| Error::config("observe_accel", show(&b), "must be True or False"))?;
    }
    Ok(cfg)
}

#[pymethods]
impl PyBatch {
    #[new]
    #[pyo3(signature = (scenario=None, action_mode=None, speed_range_kmh=None, gap_range_m=None, control_dt=None, max_time=None, reward_runout=None, reward_jerk=None, observe_accel=None, num_envs=None, num_threads=None, autoreset="disabled", single=false))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        scenario: Option<&Bound<'_, PyAny>>,
        action_mode: Option<&Bound<'_, PyAny>>,
        speed_range_kmh: Option<&Bound<'_, PyAny>>,
        gap_range_m: Option<&Bound<'_, PyAny>>,
        control_dt: Option<&Bound<'_, PyAny>>,
        max_time: Option<&Bound<'_, PyAny>>,
        reward_runout: Option<&Bound<'_, PyAny>>,
        reward_jerk: Option<&Bound<'_, PyAny>>,
        observe_accel: Option<&Bound<'_, PyAny>>,
        num_envs: Option<&Bound<'_, PyAny>>,
        num_threads: Option<&Bound<'_, PyAny>>,
        autoreset: &str,
        single: bool,
    ) -> PyResult<Self> {
        let sc = PyScenario::coerce(scenario)?;
        let cfg = config(
            action_mode,
            speed_range_kmh,
            gap_range_m,
            control_dt,
            max_time,
            reward_runout,
            reward_jerk,
            observe_accel,
        )?;
        let n = match given(num_envs) {
            None => 1,
            Some(o) => count(
                &o,
                "num_envs",
                1,
                MAX_ENVS as u64,
                &format!("must be an integer >= 1 and <= {MAX_ENVS}"),
            )?,
        } as usize;
        let t = match given(num_threads) {
            None => 1,
            Some(o) => count(
                &o,
                "num_threads",
                0,
                MAX_THREADS as u64,
                &format!("must be an integer >= 0 (0: one per core) and <= {MAX_THREADS}"),
            )?,
        } as usize;
        if single && n != 1 {
            return Err(Error::config("num_envs", n, "a single env's batch holds one env").into());
        }
        let spec = EnvSpec::new(&sc, cfg)?;
        let autoreset = Autoreset::parse(autoreset)?;
        let inner = guarded("BatchEnv", || Batch::new(spec, n, t, autoreset))?;
        Ok(PyBatch {
            inner: Mutex::new(inner),
            held: Mutex::new(None),
            single,
        })
    }

    /// The scenario.
    #[getter]
    fn scenario(&self) -> PyResult<PyScenario> {
        Ok(PyScenario {
            inner: self.lock()?.spec.model.scenario.clone(),
        })
    }
    /// Number of environments.
    #[getter]
    fn num_envs(&self) -> PyResult<usize> {
        Ok(self.lock()?.num_envs)
    }
    /// Worker threads (the calling one included), resolved: 0 asked for one per core.
    #[getter]
    fn num_threads(&self) -> PyResult<usize> {
        Ok(self.lock()?.num_threads())
    }
    /// Observation dimension.
    #[getter]
    fn obs_dim(&self) -> PyResult<usize> {
        Ok(self.lock()?.spec.obs_dim)
    }
    /// Action dimension.
    #[getter]
    fn act_dim(&self) -> PyResult<usize> {
        Ok(self.lock()?.spec.act_dim)
    }
    /// Observation entry names.
    #[getter]
    fn obs_names(&self) -> PyResult<Vec<String>> {
        Ok(self.lock()?.spec.obs_names())
    }
    /// Action entry names.
    #[getter]
    fn action_names(&self) -> PyResult<Vec<String>> {
        Ok(self.lock()?.spec.action_names())
    }
    /// What each observation entry is divided by, in its physical unit (m/s, m, m/s² for the
    /// peak, s for the time, 1 for brakes); NaN for the log-normalised damping entries.
    #[getter]
    fn obs_scales(&self) -> PyResult<Vec<f64>> {
        Ok(self.lock()?.spec.obs_scales())
    }
    /// Action mode.
    #[getter]
    fn action_mode(&self) -> PyResult<&'static str> {
        Ok(self.lock()?.spec.cfg.action_mode.as_str())
    }
    /// The resolved configuration, as a dict of the env's keyword arguments.
    #[getter]
    fn config<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        config_dict(py, &self.lock()?.spec.cfg)
    }
    /// Control step, s.
    #[getter]
    fn control_dt(&self) -> PyResult<f64> {
        Ok(self.lock()?.spec.cfg.control_dt)
    }
    /// Time limit, s.
    #[getter]
    fn max_time(&self) -> PyResult<f64> {
        Ok(self.lock()?.spec.cfg.max_time)
    }
    /// Control steps before truncation.
    #[getter]
    fn max_steps(&self) -> PyResult<u32> {
        Ok(self.lock()?.spec.max_steps)
    }
    /// Substeps per control step.
    #[getter]
    fn n_sub(&self) -> PyResult<usize> {
        Ok(self.lock()?.spec.n_sub)
    }
    /// Speed range, km/h.
    #[getter]
    fn speed_range_kmh(&self) -> PyResult<(f64, f64)> {
        Ok(self.lock()?.spec.cfg.speed_range_kmh)
    }
    /// Gap range, m.
    #[getter]
    fn gap_range_m(&self) -> PyResult<(f64, f64)> {
        Ok(self.lock()?.spec.cfg.gap_range_m)
    }
    /// Reward weights `(runout, jerk)`.
    #[getter]
    fn reward_weights(&self) -> PyResult<(f64, f64)> {
        let b = self.lock()?;
        Ok((b.spec.cfg.w_runout, b.spec.cfg.w_jerk))
    }
    /// Passive (initial) damping of every interface, N·s/m.
    #[getter]
    fn passive_damping(&self) -> PyResult<Vec<f64>> {
        Ok(self.lock()?.spec.model.c_passive.clone())
    }
    /// Damping range `(c_min, c_max)` of every interface, N·s/m (equal ends when passive).
    #[getter]
    fn damping_range(&self) -> PyResult<Vec<(f64, f64)>> {
        let b = self.lock()?;
        let m = &b.spec.model;
        Ok(m.c_min.iter().zip(&m.c_max).map(|(&a, &b)| (a, b)).collect())
    }
    /// When finished envs reset: `"next_step"`, `"same_step"` or `"disabled"`.
    #[getter]
    fn autoreset(&self) -> PyResult<&'static str> {
        Ok(self.lock()?.autoreset.as_str())
    }
    /// Which envs' episodes have ended and not been reset yet (next-step and disabled modes).
    fn ended<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray1<bool>>> {
        Ok(PyArray1::from_vec(py, self.lock()?.ended()))
    }

    /// Damping (N·s/m) of interface `j` for a normalised command `a` (a float or an array).
    fn damping_of_action<'py>(
        &self,
        py: Python<'py>,
        j: &Bound<'py, PyAny>,
        a: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyAny>> {
        let b = self.lock()?;
        let j = check_if(&b, j)?;
        map_elementwise(py, a, "a", |x| b.spec.damping_of_action(j, x))
    }
    /// Normalised command for damping `c` (N·s/m) of interface `j` (a float or an array).
    fn action_of_damping<'py>(
        &self,
        py: Python<'py>,
        j: &Bound<'py, PyAny>,
        c: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyAny>> {
        let b = self.lock()?;
        let j = check_if(&b, j)?;
        map_elementwise(py, c, "c", |x| b.spec.action_of_damping(j, x))
    }

    /// Hold the env for the calling thread over a `with` block: until it ends, a call from any
    /// other thread raises `StateError` (as a call while another is inside one does), so that a
    /// face's step and its copies out of the shared buffers are one call to other threads.
    /// Blocks nest on one thread.
    fn __enter__(slf: PyRef<'_, Self>) -> PyResult<PyRef<'_, Self>> {
        {
            let _batch = slf.lock()?;
            let me = std::thread::current().id();
            let mut held = slf.held.lock().unwrap_or_else(|p| p.into_inner());
            *held = match *held {
                None => Some((me, 1)),
                Some((t, depth)) if t == me => Some((t, depth + 1)),
                Some(_) => return Err(in_use().into()),
            };
        }
        Ok(slf)
    }

    /// End a `with` block (see `__enter__`); never suppresses an exception.
    fn __exit__(&self, _kind: &Bound<'_, PyAny>, _value: &Bound<'_, PyAny>, _tb: &Bound<'_, PyAny>) -> bool {
        let me = std::thread::current().id();
        let mut held = self.held.lock().unwrap_or_else(|p| p.into_inner());
        if let Some((t, depth)) = *held {
            if t == me {
                *held = if depth > 1 { Some((t, depth - 1)) } else { None };
            }
        }
        false
    }

    /// Reset envs into `obs` (`[num_envs, obs_dim]` float32, written in place). `seed`: None, one
    /// base seed (env i gets seed + i) or one per env; `options`: `speed_kmh`, `gap_m`, and
    /// `reset_mask` (reset only those envs) where `allow_mask`. Nothing changes when anything
    /// is rejected.
    #[pyo3(signature = (obs, seed=None, options=None, allow_mask=false))]
    fn reset(
        &self,
        obs: &Bound<'_, PyArray2<f32>>,
        seed: Option<&Bound<'_, PyAny>>,
        options: Option<&Bound<'_, PyAny>>,
        allow_mask: bool,
    ) -> PyResult<()> {
        let mut b = self.lock()?;
        let seeds = convert::seeds(seed, b.num_envs, self.single)?;
        let (opt, only) = convert::reset_options(options, b.num_envs, allow_mask)?;
        let mut obs = writable(obs, "obs")?;
        let obs = obs.as_slice_mut().map_err(|_| contiguous("obs"))?;
        let b = &mut *b;
        guarded("reset", || b.reset(&seeds, &opt, only.as_deref(), obs))?;
        Ok(())
    }

    /// One control step of every env, with the GIL released; Ctrl-C interrupts a long one.
    /// `actions`: anything numpy reads as a real array of shape `(num_envs, act_dim)` (or
    /// `(act_dim,)` for a single env's batch), copied into the core and checked there. Buffers
    /// are written in place.
    #[allow(clippy::too_many_arguments)]
    fn step(
        &self,
        py: Python<'_>,
        actions: &Bound<'_, PyAny>,
        obs: &Bound<'_, PyArray2<f32>>,
        reward: &Bound<'_, PyArray1<f32>>,
        terminated: &Bound<'_, PyArray1<bool>>,
        truncated: &Bound<'_, PyArray1<bool>>,
        final_obs: &Bound<'_, PyArray2<f32>>,
    ) -> PyResult<()> {
        // The lock first, then the buffers: a second thread gets StateError, never numpy's
        // "already borrowed".
        let mut guard = self.lock()?;
        convert::load_actions(&mut guard, actions, self.single)?;
        let mut obs = writable(obs, "obs")?;
        let mut reward = writable(reward, "reward")?;
        let mut terminated = writable(terminated, "terminated")?;
        let mut truncated = writable(truncated, "truncated")?;
        let mut final_obs = writable(final_obs, "final_obs")?;
        let slices = (
            obs.as_slice_mut(),
            reward.as_slice_mut(),
            terminated.as_slice_mut(),
            truncated.as_slice_mut(),
            final_obs.as_slice_mut(),
        );
        let (Ok(o), Ok(r), Ok(te), Ok(tr), Ok(fo)) = slices else {
            return Err(contiguous("output").into());
        };
        let b: &mut Batch = &mut guard;
        interruptible(py, "step", |stop| b.step_set(o, r, te, tr, fo, stop))
    }

    /// The complete mutable state (physics, episode statistics, generators) as bytes.
    /// Built in the bytes object itself (no copy), refused beyond the memory limit.
    fn snapshot<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyBytes>> {
        let b = self.lock()?;
        let len = b.snapshot_len()?;
        PyBytes::new_with(py, len, |buf| Ok(b.snapshot_into(buf)?))
    }

    /// The size of `snapshot()`, bytes, counted without building it (refused beyond the memory
    /// limit as `snapshot()` would be).
    fn snapshot_size(&self) -> PyResult<usize> {
        Ok(self.lock()?.snapshot_len()?)
    }

    /// Restore a `snapshot()` of a batch built with the same arguments (any thread count);
    /// exact round trip. Everything is checked first: nothing changes when it does not fit.
    fn restore(&self, state: &Bound<'_, PyAny>) -> PyResult<()> {
        let state = state.cast::<PyBytes>().map_err(|_| {
            Error::rejected(
                Domain::State,
                "state",
                show(state),
                "bytes from snapshot()",
                format!("state = {}: must be the bytes snapshot() returned", show(state)),
            )
        })?;
        let state = state.as_bytes();
        let mut b = self.lock()?;
        let b = &mut *b;
        guarded("restore", || b.restore(state))?;
        Ok(())
    }

    /// Episode summary of env `e` (the one that just ended when `final_episode`).
    #[pyo3(signature = (e, final_episode=false))]
    fn info<'py>(&self, py: Python<'py>, e: &Bound<'py, PyAny>, final_episode: bool) -> PyResult<Bound<'py, PyDict>> {
        let b = self.lock()?;
        let e = env_index(&b, e)?;
        let i = b.info(e, final_episode);
        let d = PyDict::new(py);
        for (name, entry) in INFO_ENTRIES {
            let value = match entry {
                InfoEntry::Float(f) => PyFloat::new(py, f(&i)).into_any(),
                InfoEntry::Flag(f) => PyBool::new(py, f(&i)).to_owned().into_any(),
                InfoEntry::PerInterface(f) => PyArray1::from_slice(py, f(&i)).into_any(),
            };
            put_nested(&d, name, value)?;
        }
        Ok(d)
    }

    /// The info schema: the entries of an episode summary in order, as `(name, kind)` pairs:
    /// kind `"float"`, `"flag"` or `"per_interface"`; `energy.<x>` names nest under `"energy"`
    /// in the dicts. The row order of the blocks `infos_into` fills.
    #[staticmethod]
    fn info_layout() -> Vec<(&'static str, &'static str)> {
        INFO_ENTRIES.iter().map(|(name, e)| (*name, e.kind())).collect()
    }

    /// Write the episode summaries of the envs `envs` into their columns of three blocks, one
    /// row per entry of its kind in `info_layout()` order: `floats [n_float × num_envs]`, `flags
    /// [n_flag × num_envs]`, `per_interface [n_per_interface × num_envs × interfaces]`. Other
    /// columns are left as they are.
    #[pyo3(signature = (envs, floats, flags, per_interface, final_episode=false))]
    fn infos_into(
        &self,
        envs: &Bound<'_, PyAny>,
        floats: &Bound<'_, PyArray2<f64>>,
        flags: &Bound<'_, PyArray2<bool>>,
        per_interface: &Bound<'_, PyArray3<f64>>,
        final_episode: bool,
    ) -> PyResult<()> {
        let b = self.lock()?;
        let envs: Vec<i64> = envs
            .extract()
            .map_err(|_| Error::config("envs", show(envs), "must be a list of env indices"))?;
        let envs: Vec<usize> = envs
            .iter()
            .map(|&e| {
                usize::try_from(e).map_err(|_| {
                    Error::config(
                        "envs",
                        e,
                        format!("env indices must be >= 0 and < num_envs = {}", b.num_envs),
                    )
                })
            })
            .collect::<Result<_, _>>()?;
        let mut floats = writable(floats, "floats")?;
        let mut flags = writable(flags, "flags")?;
        let mut per_interface = writable(per_interface, "per_interface")?;
        let (n, n_if) = (b.num_envs, b.spec.model.n_if);
        let (nf, nb, nr) = Batch::info_rows();
        for (name, got, want) in [
            ("floats", floats.shape().to_vec(), vec![nf, n]),
            ("flags", flags.shape().to_vec(), vec![nb, n]),
            ("per_interface", per_interface.shape().to_vec(), vec![nr, n, n_if]),
        ] {
            if got != want {
                let msg = format!("{name} has shape {got:?}, expected {want:?}");
                return Err(Error::rejected(Domain::State, name, format!("{got:?}"), format!("{want:?}"), msg).into());
            }
        }
        let (Ok(fb), Ok(bb), Ok(rb)) = (
            floats.as_slice_mut(),
            flags.as_slice_mut(),
            per_interface.as_slice_mut(),
        ) else {
            return Err(contiguous("infos_into block").into());
        };
        Ok(b.infos_into(&envs, final_episode, fb, bb, rb)?)
    }

    /// Peak deceleration (g) of every env's current episode, or of the episodes that just ended.
    /// Written into `out` (a float64 array of `num_envs`) and returned when given, so that a
    /// caller can reuse its memory; a new array otherwise.
    #[pyo3(signature = (final_episode=false, out=None))]
    fn peak_decel_g<'py>(
        &self,
        py: Python<'py>,
        final_episode: bool,
        out: Option<Bound<'py, PyArray1<f64>>>,
    ) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let b = self.lock()?;
        let out = match out {
            Some(o) => o,
            None => PyArray1::zeros(py, b.num_envs, false),
        };
        {
            let mut w = out.try_readwrite().map_err(|_| contiguous("out"))?;
            let o = w.as_slice_mut().map_err(|_| contiguous("out"))?;
            b.peaks_into(final_episode, o)?;
        }
        Ok(out)
    }

    /// Physical state of env `e`: positions, velocities, last-step accelerations, brake
    /// application (per carriage), deflections, forces, damping (per interface), time.
    fn state<'py>(&self, py: Python<'py>, e: &Bound<'py, PyAny>) -> PyResult<Bound<'py, PyDict>> {
        let s = {
            let b = self.lock()?;
            let e = env_index(&b, e)?;
            b.lane_state(e)?
        };
        let d = PyDict::new(py);
        d.set_item("x", s.x.into_pyarray(py))?;
        d.set_item("v", s.v.into_pyarray(py))?;
        d.set_item("a", s.a.into_pyarray(py))?;
        d.set_item("brake", s.brake.into_pyarray(py))?;
        d.set_item("deflection", s.deflection.into_pyarray(py))?;
        d.set_item("force", s.force.into_pyarray(py))?;
        d.set_item("damping", s.damping.into_pyarray(py))?;
        d.set_item("time", s.time)?;
        Ok(d)
    }
}

impl PyBatch {
    /// The batch, or `StateError` if another thread is inside a call on it or holds it in a
    /// `with` block (checked while holding the lock, so that `__enter__` cannot race a call).
    fn lock(&self) -> Result<MutexGuard<'_, Batch>, Error> {
        let b = match self.inner.try_lock() {
            Ok(b) => b,
            Err(TryLockError::Poisoned(p)) => p.into_inner(),
            Err(TryLockError::WouldBlock) => return Err(in_use()),
        };
        let held = *self.held.lock().unwrap_or_else(|p| p.into_inner());
        match held {
            Some((t, _)) if t != std::thread::current().id() => Err(in_use()),
            _ => Ok(b),
        }
    }
}

fn in_use() -> Error {
    Error::rejected(
        Domain::State,
        "env",
        "in use",
        "one call at a time",
        "this env is in use by another thread: an env is not thread-safe; use one env per thread",
    )
}

/// A caller's output buffer, borrowed for writing (after the lock: see `step`).
fn writable<'py, T: Element, D: Dimension>(
    a: &Bound<'py, PyArray<T, D>>,
    name: &str,
) -> Result<PyReadwriteArray<'py, T, D>, Error> {
    a.try_readwrite().map_err(|_| {
        Error::rejected(
            Domain::State,
            name,
            "in use",
            "a writeable array nobody else is using",
            format!("the {name} buffer is read-only or in use elsewhere (passed twice, or by another env)"),
        )
    })
}

/// An env index: an integer in `[0, num_envs)`.
fn env_index(b: &Batch, e: &Bound<'_, PyAny>) -> Result<usize, Error> {
    let n = b.num_envs as u64;
    let i = count(
        e,
        "env index",
        0,
        n - 1,
        &format!("must be an integer >= 0 and < num_envs = {n}"),
    )?;
    Ok(i as usize)
}

/// An interface index: an integer in `[0, n_if)`.
fn check_if(b: &Batch, j: &Bound<'_, PyAny>) -> Result<usize, Error> {
    let n_if = b.spec.model.n_if as u64;
    let allowed = format!("must be an integer >= 0 and < {n_if} (the scenario's interfaces)");
    if n_if == 0 {
        return Err(Error::config("interface", show(j), allowed));
    }
    Ok(count(j, "interface", 0, n_if - 1, &allowed)? as usize)
}

fn contiguous(name: &str) -> Error {
    Error::rejected(
        Domain::State,
        name,
        "",
        "C-contiguous numpy arrays of the documented dtype",
        format!("{name} buffers must be C-contiguous numpy arrays"),
    )
}

/// `d[name] = value`, with `outer.inner` names going into the dict `d[outer]` (made on first use).
fn put_nested<'py>(d: &Bound<'py, PyDict>, name: &str, value: Bound<'py, PyAny>) -> PyResult<()> {
    let Some((outer, inner)) = name.split_once('.') else {
        return d.set_item(name, value);
    };
    let sub = match d.get_item(outer)? {
        Some(sub) => sub.cast_into::<PyDict>()?,
        None => {
            let sub = PyDict::new(d.py());
            d.set_item(outer, &sub)?;
            sub
        }
    };
    sub.set_item(inner, value)
}

/// `f` applied to a float (returns a float) or to every entry of an array (returns a float64
/// array of the same shape).
fn map_elementwise<'py>(
    py: Python<'py>,
    x: &Bound<'py, PyAny>,
    name: &str,
    f: impl Fn(f64) -> f64,
) -> PyResult<Bound<'py, PyAny>> {
    if let Ok(v) = x.extract::<f64>() {
        return Ok(PyFloat::new(py, f(v)).into_any());
    }
    let a: numpy::PyArrayLikeDyn<'py, f64, numpy::AllowTypeChange> = x
        .extract()
        .map_err(|_| Error::config(name, show(x), "must be a number or an array of numbers"))?;
    Ok(a.as_array().mapv(f).into_pyarray(py).into_any())
}

/// An [`EnvConfig`] as a dict of the env keyword arguments that set it.
pub(crate) fn config_dict<'py>(py: Python<'py>, c: &EnvConfig) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("action_mode", c.action_mode.as_str())?;
    d.set_item("speed_range_kmh", c.speed_range_kmh)?;
    d.set_item("gap_range_m", c.gap_range_m)?;
    d.set_item("control_dt", c.control_dt)?;
    d.set_item("max_time", c.max_time)?;
    d.set_item("reward_runout", c.w_runout)?;
    d.set_item("reward_jerk", c.w_jerk)?;
    d.set_item("observe_accel", c.observe_accel)?;
    Ok(d)
}

/// The env configuration's defaults for an action mode, as a dict of keyword arguments.
#[pyfunction]
#[pyo3(signature = (action_mode="damping"))]
pub(crate) fn env_defaults<'py>(py: Python<'py>, action_mode: &str) -> PyResult<Bound<'py, PyDict>> {
    config_dict(py, &EnvConfig::defaults(ActionMode::parse(action_mode)?))
}
