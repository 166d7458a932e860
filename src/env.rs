//! Episode logic, written once for the single environment and the batch alike: configuration and
//! its validation, action mapping, observations, reward, termination and reset sampling, over a
//! [`Chunk`] of lanes.

use rand::{Rng, SeedableRng};
use rand_pcg::Pcg64;
use serde::{Deserialize, Serialize};

use crate::error::{num, Domain, Error, Result};
use crate::physics::{Chunk, Ledger, Model};
use crate::scenario::{check_between, substeps_per, ValidScenario, MAX_LENGTH, MAX_SPEED_KMH};

/// What the agent commands.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ActionMode {
    /// Semi-active damping of every controllable interface.
    Damping,
    /// Brake application of every train.
    Braking,
    /// Both: damping commands first, then brakes.
    Both,
}

impl ActionMode {
    /// Parse `"damping" | "braking" | "both"`.
    pub fn parse(s: &str) -> Result<Self> {
        match s {
            "damping" => Ok(ActionMode::Damping),
            "braking" => Ok(ActionMode::Braking),
            "both" => Ok(ActionMode::Both),
            _ => Err(Error::config(
                "action_mode",
                format!("{s:?}"),
                "must be one of \"damping\", \"braking\", \"both\"",
            )),
        }
    }
    /// The name.
    pub fn as_str(&self) -> &'static str {
        match self {
            ActionMode::Damping => "damping",
            ActionMode::Braking => "braking",
            ActionMode::Both => "both",
        }
    }
    /// Commands damping.
    pub fn damping(&self) -> bool {
        matches!(self, ActionMode::Damping | ActionMode::Both)
    }
    /// Commands brakes.
    pub fn braking(&self) -> bool {
        matches!(self, ActionMode::Braking | ActionMode::Both)
    }
}

/// Environment configuration (everything but the scenario).
#[derive(Debug, Clone, PartialEq)]
pub struct EnvConfig {
    /// What the agent commands. Default damping.
    pub action_mode: ActionMode,
    /// Striking train's initial speed is drawn uniformly from this range, km/h. Default (20, 60).
    pub speed_range_kmh: (f64, f64),
    /// Initial gap at the contacts is drawn uniformly from this range, m. Default (0.5, 0.5) in
    /// damping mode (a short approach so the first actions can set the dampers before impact),
    /// (5, 30) in braking modes (so braking before impact matters).
    pub gap_range_m: (f64, f64),
    /// Control step, s (a whole multiple of the scenario's substep). Default 0.01.
    pub control_dt: f64,
    /// Time limit, s: `truncated` after this. Default 3 in damping mode, 8 with braking.
    pub max_time: f64,
    /// Weight of the run-out term: −w per metre the centre of mass travels after impact. Default 0.
    pub w_runout: f64,
    /// Weight of the jerk term: −w per g of change in any carriage's acceleration between
    /// control steps. Default 0.
    pub w_jerk: f64,
    /// Append each carriage's mean acceleration over the last control step to the observation
    /// (`accel[i]`, over [`PEAK_SCALE_G`] g, after `time`). Default false.
    pub observe_accel: bool,
}

/// Control steps of an episode at most: the time limit over the control step, rounded (at least
/// one); the env truncates itself there.
pub fn max_steps_of(max_time: f64, control_dt: f64) -> u32 {
    (max_time / control_dt).round().max(1.0) as u32
}

impl EnvConfig {
    /// The env keyword argument of each field, in the order of the fields; the env's keyword
    /// arguments are `scenario` and these (what the binding's signatures, the Python faces and
    /// the stubs are checked against).
    pub const KEYS: [&'static str; 8] = [
        "action_mode",
        "speed_range_kmh",
        "gap_range_m",
        "control_dt",
        "max_time",
        "reward_runout",
        "reward_jerk",
        "observe_accel",
    ];

    /// Defaults for an action mode.
    pub fn defaults(mode: ActionMode) -> Self {
        let braking = mode.braking();
        EnvConfig {
            action_mode: mode,
            speed_range_kmh: (20.0, 60.0),
            gap_range_m: if braking { (5.0, 30.0) } else { (0.5, 0.5) },
            control_dt: 0.01,
            max_time: if braking { 8.0 } else { 3.0 },
            w_runout: 0.0,
            w_jerk: 0.0,
            observe_accel: false,
        }
    }
}

/// Largest number of lanes in one chunk. A chunk's rows stay in L1/L2 over a whole control
/// step; 128 lanes amortise each row loop's set-up better than 64 (about 5 % faster here) while
/// the state of a chunk (about 50 kB for `default-2v2`) stays in L1 and L2.
pub const MAX_LANES: usize = 128;

/// Closing rate below which an interface counts as settled, m/s.
pub const SETTLED_RATE: f64 = 0.05;

/// Bound of every observation entry: the observation space is `Box(-OBS_BOUND, OBS_BOUND)`.
/// Entries are normalised to order one (a deflection at an end stop is about 1.1-1.6, a 30 g
/// peak is 3); what lies beyond the bound (an open gap of kilometres over a 1 m stroke, speeds
/// far above the drawn range) saturates at it.
pub const OBS_BOUND: f64 = 100.0;

/// The running-peak observation is the peak deceleration divided by this many g.
pub const PEAK_SCALE_G: f64 = 10.0;

/// A validated model plus configuration: everything the episode logic needs that is shared.
#[derive(Debug, Clone)]
pub struct EnvSpec {
    /// Compiled scenario.
    pub model: Model,
    /// Configuration.
    pub cfg: EnvConfig,
    /// Substeps per control step.
    pub n_sub: usize,
    /// Control steps before truncation.
    pub max_steps: u32,
    /// Velocity scale for observations, m/s (top of the speed range).
    pub v_scale: f64,
    /// Gap scale for observations, m (top of the gap range, at least 1 m).
    pub gap_scale: f64,
    /// Stroke scale per interface for observations, m (the stroke, 1 m when unlimited).
    pub stroke_scale: Vec<f64>,
    /// Action dimension.
    pub act_dim: usize,
    /// Observation dimension.
    pub obs_dim: usize,
}

/// Longest control step, s.
pub const MAX_CONTROL_DT: f64 = 10.0;
/// Longest time limit, s.
pub const MAX_EPISODE_TIME: f64 = 1e5;
/// Largest optional reward weight.
pub const MAX_WEIGHT: f64 = 1e6;

fn check_range(field: &str, r: (f64, f64), max: f64, unit: &str) -> Result<()> {
    let (lo, hi) = r;
    if !(lo.is_finite() && hi.is_finite() && lo >= 0.0 && hi >= lo && hi <= max) {
        return Err(Error::config(
            field,
            format!("({}, {})", num(lo), num(hi)),
            format!("must be a (low, high) pair of finite numbers with 0 <= low <= high <= {max} ({unit})"),
        ));
    }
    Ok(())
}

impl EnvSpec {
    /// Validate the configuration against the scenario.
    pub fn new(sc: &ValidScenario, cfg: EnvConfig) -> Result<Self> {
        check_range("speed_range_kmh", cfg.speed_range_kmh, MAX_SPEED_KMH, "km/h")?;
        check_range("gap_range_m", cfg.gap_range_m, MAX_LENGTH, "m")?;
        check_between(
            Domain::Config,
            "control_dt",
            cfg.control_dt,
            0.0,
            false,
            MAX_CONTROL_DT,
            "s",
        )?;
        let n_sub = substeps_per("control_dt", cfg.control_dt, sc.substep)?;
        if !(cfg.max_time.is_finite() && cfg.max_time >= cfg.control_dt && cfg.max_time <= MAX_EPISODE_TIME) {
            return Err(Error::config(
                "max_time",
                num(cfg.max_time),
                format!(
                    "must be a finite number >= control_dt = {} and <= {MAX_EPISODE_TIME:e} (s)",
                    cfg.control_dt
                ),
            ));
        }
        check_between(
            Domain::Config,
            "reward_runout",
            cfg.w_runout,
            0.0,
            true,
            MAX_WEIGHT,
            "per m",
        )?;
        check_between(
            Domain::Config,
            "reward_jerk",
            cfg.w_jerk,
            0.0,
            true,
            MAX_WEIGHT,
            "per g",
        )?;
        let model = Model::new(sc);
        let mode = cfg.action_mode;
        let has_semi = !model.semi.is_empty();
        let has_brakes = model.brake_max.iter().any(|&b| b > 0.0);
        // Suggest the other mode only where it applies: a scenario with neither dampers nor
        // brakes to command (the report's seed cases) must not send the caller back and forth.
        let missing = match (mode.damping() && !has_semi, mode.braking() && !has_brakes) {
            (false, false) => None,
            (true, _) if has_brakes => Some("has no semi-active interface; use \"braking\"".to_string()),
            (_, true) if has_semi => Some("has no brakes (every brake_force is 0); use \"damping\"".to_string()),
            _ => Some(
                "has no semi-active interface and no brakes (every brake_force is 0), so no action mode \
                 applies: simulate it, or give it a semi-active interface or brakes"
                    .to_string(),
            ),
        };
        if let Some(why) = missing {
            return Err(Error::config(
                "action_mode",
                format!("{:?}", mode.as_str()),
                format!("scenario {:?} {why}", sc.name),
            ));
        }
        let act_dim =
            if mode.damping() { model.semi.len() } else { 0 } + if mode.braking() { model.n_trains } else { 0 };
        let obs_dim = model.n_car
            + 2 * model.n_if
            + model.semi.len()
            + model.n_trains
            + model.contacts.len()
            + 2
            + if cfg.observe_accel { model.n_car } else { 0 };
        let stroke_scale = model
            .stroke
            .iter()
            .map(|&s| if s.is_finite() { s } else { 1.0 })
            .collect();
        Ok(EnvSpec {
            v_scale: (cfg.speed_range_kmh.1 / 3.6).max(1.0 / 3.6),
            gap_scale: cfg.gap_range_m.1.max(1.0),
            max_steps: max_steps_of(cfg.max_time, cfg.control_dt),
            n_sub,
            stroke_scale,
            act_dim,
            obs_dim,
            model,
            cfg,
        })
    }

    /// Names of the observation entries, in order (the documented table).
    pub fn obs_names(&self) -> Vec<String> {
        let m = &self.model;
        let mut n = Vec::with_capacity(self.obs_dim);
        n.extend((0..m.n_car).map(|i| format!("v[{i}]")));
        n.extend((0..m.n_if).map(|j| format!("deflection[{j}]")));
        n.extend((0..m.n_if).map(|j| format!("closing_rate[{j}]")));
        n.extend(m.semi.iter().map(|j| format!("damping[{j}]")));
        n.extend((0..m.n_trains).map(|t| format!("brake[{t}]")));
        n.extend(m.contacts.iter().map(|j| format!("gap[{j}]")));
        n.push("peak_decel".into());
        n.push("time".into());
        if self.cfg.observe_accel {
            n.extend((0..m.n_car).map(|i| format!("accel[{i}]")));
        }
        n
    }

    /// Names of the action entries, in order.
    pub fn action_names(&self) -> Vec<String> {
        let mut n = Vec::new();
        if self.cfg.action_mode.damping() {
            n.extend(self.model.semi.iter().map(|j| format!("damping[{j}]")));
        }
        if self.cfg.action_mode.braking() {
            n.extend((0..self.model.n_trains).map(|t| format!("brake[{t}]")));
        }
        n
    }

    /// What each observation entry is divided by, in the entry's physical unit (m/s for
    /// velocities and closing rates, m for deflections and gaps, m/s² for the peak, s for the
    /// time, 1 for brake applications, m/s² for accelerations); NaN for the damping entries, which are log-normalised
    /// (see [`Self::action_of_damping`]). In [`Self::obs_names`] order.
    pub fn obs_scales(&self) -> Vec<f64> {
        let m = &self.model;
        let mut s = Vec::with_capacity(self.obs_dim);
        s.extend((0..m.n_car).map(|_| self.v_scale));
        s.extend(self.stroke_scale.iter().copied());
        s.extend((0..m.n_if).map(|_| self.v_scale));
        s.extend(m.semi.iter().map(|_| f64::NAN));
        s.extend((0..m.n_trains).map(|_| 1.0));
        s.extend(m.contacts.iter().map(|_| self.gap_scale));
        s.push(self.peak_scale());
        s.push(self.max_steps as f64 * self.cfg.control_dt);
        if self.cfg.observe_accel {
            s.extend((0..m.n_car).map(|_| self.peak_scale()));
        }
        s
    }

    /// Scale of the running-peak observation, m/s²: 10 g.
    #[inline]
    pub fn peak_scale(&self) -> f64 {
        PEAK_SCALE_G * self.model.g
    }

    /// Damping for a normalised command `a ∈ [−1, 1]`, log-scaled onto `[c_min, c_max]`, N·s/m.
    #[inline]
    pub fn damping_of_action(&self, j: usize, a: f64) -> f64 {
        LogRange::new(self.model.c_min[j], self.model.c_max[j]).damping(a)
    }

    /// Normalised command `a ∈ [−1, 1]` for a damping value (inverse of [`Self::damping_of_action`]).
    pub fn action_of_damping(&self, j: usize, c: f64) -> f64 {
        LogRange::new(self.model.c_min[j], self.model.c_max[j]).action(c)
    }
}

/// A damping range with its logarithms, so that loops over lanes take them once per interface.
/// The one place the log-scaled action map is written.
#[derive(Debug, Clone, Copy)]
struct LogRange {
    lo: f64,
    hi: f64,
    ln_lo: f64,
    ln_hi: f64,
}

impl LogRange {
    #[inline]
    fn new(lo: f64, hi: f64) -> Self {
        LogRange {
            lo,
            hi,
            ln_lo: lo.ln(),
            ln_hi: hi.ln(),
        }
    }

    /// Damping for a normalised command `a ∈ [−1, 1]`.
    #[inline]
    fn damping(&self, a: f64) -> f64 {
        self.exponent(a).exp()
    }

    /// The logarithm of the damping for a command: [`Self::damping`] is its `exp`.
    #[inline(always)]
    fn exponent(&self, a: f64) -> f64 {
        let t = 0.5 * (clamp(a, -1.0, 1.0) + 1.0);
        self.ln_lo + t * (self.ln_hi - self.ln_lo)
    }

    /// Normalised command for a damping value; 0 for a range with no logarithmic width (`c_max`
    /// equal to `c_min`, or so close above it that the two logarithms are equal).
    #[inline]
    fn action(&self, c: f64) -> f64 {
        if self.flat() {
            return 0.0;
        }
        self.action_of_ln(clamp(c, self.lo, self.hi).ln())
    }

    /// No logarithmic width: [`Self::action`] is 0.
    #[inline(always)]
    fn flat(&self) -> bool {
        self.ln_hi - self.ln_lo <= 0.0
    }

    /// [`Self::action`] from the logarithm of the clamped damping.
    #[inline(always)]
    fn action_of_ln(&self, ln_c: f64) -> f64 {
        let span = self.ln_hi - self.ln_lo;
        clamp(2.0 * (ln_c - self.ln_lo) / span - 1.0, -1.0, 1.0)
    }

    /// [`Self::damping`] of every command in `a` into `c`, in passes (the exponents, their
    /// `exp`, the clamp to the range) so that the arithmetic around the libm call vectorises;
    /// each value goes through the same operations as in [`Self::damping`] and
    /// [`crate::physics::Chunk::set_damping`]. The `exp` is taken only where the exponent is not
    /// `memo`'s key, else the clamped damping is read from it (see [`memoised`]). The same values:
    /// the damping depends on the exponent alone (a held command hits).
    #[inline(always)]
    fn damping_clamped_into_memo(&self, a: impl Iterator<Item = f64>, c: &mut [f64], memo: MemoRows<'_>) {
        for (c, a) in c.iter_mut().zip(a) {
            *c = self.exponent(a);
        }
        memoised(
            c,
            memo,
            |c| self.exp_clamped_in_place(c),
            |y| clamp(y.exp(), self.lo, self.hi),
        );
    }

    /// The exponents in `c` replaced by their `exp`, clamped to the range.
    #[inline(always)]
    fn exp_clamped_in_place(&self, c: &mut [f64]) {
        // A saturated command (a = ±1, common with clipped policies) has one of two exponents,
        // whose `exp` is taken once here rather than once per lane: the same value.
        let (y_lo, y_hi) = (self.exponent(-1.0), self.exponent(1.0));
        // Whether any command is saturated, in one pass that vectorises: without one (the usual
        // case for a continuous policy), the loop around the libm call has no compares.
        if c.iter().fold(false, |s, &y| s | (y == y_lo) | (y == y_hi)) {
            let (e_lo, e_hi) = (y_lo.exp(), y_hi.exp());
            for c in c.iter_mut() {
                *c = if *c == y_lo {
                    e_lo
                } else if *c == y_hi {
                    e_hi
                } else {
                    c.exp()
                };
            }
        } else {
            for c in c.iter_mut() {
                *c = c.exp();
            }
        }
        for c in c.iter_mut() {
            *c = clamp(*c, self.lo, self.hi);
        }
    }

    /// [`Self::action`] of every damping in `c` into `out`, in passes like
    /// [`Self::damping_clamped_into_memo`].
    #[inline(always)]
    fn actions_into(&self, c: &[f64], out: &mut [f64]) {
        if self.flat() {
            out.fill(0.0);
            return;
        }
        for (o, &c) in out.iter_mut().zip(c) {
            *o = clamp(c, self.lo, self.hi);
        }
        self.ln_in_place(out, self.any_at_end(out));
        for o in out.iter_mut() {
            *o = self.action_of_ln(*o);
        }
    }

    /// The logarithms of the clamped dampings in `out`, in place. A damper at either end of its
    /// range (saturated commands) has the logarithm taken in `new`: the same value without the
    /// call, and without the compares when none is (`at_end`: [`Self::any_at_end`] of `out`).
    #[inline(always)]
    fn ln_in_place(&self, out: &mut [f64], at_end: bool) {
        if at_end {
            for o in out.iter_mut() {
                *o = self.ln_clamped(*o);
            }
        } else {
            for o in out.iter_mut() {
                *o = o.ln();
            }
        }
    }

    /// Whether any of the clamped dampings `c` is at an end of the range (one pass that
    /// vectorises).
    #[inline(always)]
    fn any_at_end(&self, c: &[f64]) -> bool {
        c.iter().fold(false, |s, &c| s | (c == self.lo) | (c == self.hi))
    }

    /// The logarithm of a clamped damping, the ends' taken from `new`: the same values.
    #[inline(always)]
    fn ln_clamped(&self, c: f64) -> f64 {
        if c == self.lo {
            self.ln_lo
        } else if c == self.hi {
            self.ln_hi
        } else {
            c.ln()
        }
    }

    /// [`Self::actions_into`], taking the logarithm only where the clamped damping is not `memo`'s
    /// key, else reading it from it (see [`memoised`]). The same values: the logarithm depends on
    /// the clamped value alone, so the memo holds whatever the range.
    #[inline(always)]
    fn actions_into_memo(&self, c: &[f64], memo: MemoRows<'_>, out: &mut [f64]) {
        if self.flat() {
            out.fill(0.0);
            return;
        }
        for (o, &c) in out.iter_mut().zip(c) {
            *o = clamp(c, self.lo, self.hi);
        }
        let at_end = self.any_at_end(out);
        memoised(
            out,
            memo,
            |o| self.ln_in_place(o, at_end),
            |o| if at_end { self.ln_clamped(o) } else { o.ln() },
        );
        for o in out.iter_mut() {
            *o = self.action_of_ln(*o);
        }
    }
}

/// `f` of every value in `x`, in place, reading `memo` where a value's bits are its key: `all`
/// maps a whole slice and `one` a value, the same map. Where a key misses, the key and value
/// are updated. The hits are counted first, in a pass that vectorises, so that with none (values
/// that change) or all (values held) the loop around the map has no per-lane test.
#[inline(always)]
fn memoised(x: &mut [f64], memo: MemoRows<'_>, all: impl FnOnce(&mut [f64]), one: impl Fn(f64) -> f64) {
    let (key, value) = memo;
    let hits = x
        .iter()
        .zip(key.iter())
        .fold(0usize, |n, (a, b)| n + usize::from(a.to_bits() == b.to_bits()));
    if hits == x.len() {
        x.copy_from_slice(value);
    } else if hits == 0 {
        key.copy_from_slice(x);
        all(x);
        value.copy_from_slice(x);
    } else {
        for ((x, k), v) in x.iter_mut().zip(key.iter_mut()).zip(value.iter_mut()) {
            if x.to_bits() != k.to_bits() {
                *k = *x;
                *v = one(*x);
            }
            *x = *v;
        }
    }
}

/// `x.clamp(lo, hi)` for `lo <= hi` (the same comparisons in the same order, so the same result
/// for every `x`, NaN included), written as selects so that loops over it vectorise.
#[inline(always)]
fn clamp(x: f64, lo: f64, hi: f64) -> f64 {
    debug_assert!(lo <= hi);
    let x = if x < lo { lo } else { x };
    if x > hi {
        hi
    } else {
        x
    }
}

/// Per-lane episode statistics (struct-of-arrays).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Stats {
    /// Control steps taken.
    pub steps: Vec<u32>,
    /// Running peak deceleration, m/s².
    pub peak: Vec<f64>,
    /// Contact has been made.
    pub impacted: Vec<bool>,
    /// Closing speed at the first contact, m/s.
    pub impact_speed: Vec<f64>,
    /// Any end stop engaged at some substep.
    pub end_stop: Vec<bool>,
    /// Distance the centre of mass travelled since the impact, m.
    pub runout: Vec<f64>,
    /// Centre of mass at impact, m.
    pub com_impact: Vec<f64>,
    /// Initial speed of the striking train, km/h.
    pub speed_kmh: Vec<f64>,
    /// Initial gap, m.
    pub gap_m: Vec<f64>,
    /// Largest deflection magnitude per interface (compression only for contacts), m, `[n_if × lanes]`.
    pub max_def: Vec<f64>,
    /// Energy ledger at the episode's end, kept in [`EnvChunk::final_stats`] only (the running
    /// episode's is read off the physics state, see [`EnvChunk::info`]).
    pub ledger: Vec<Ledger>,
}

impl Stats {
    fn new(n_if: usize, lanes: usize) -> Self {
        Stats {
            steps: vec![0; lanes],
            peak: vec![0.0; lanes],
            impacted: vec![false; lanes],
            impact_speed: vec![0.0; lanes],
            end_stop: vec![false; lanes],
            runout: vec![0.0; lanes],
            com_impact: vec![0.0; lanes],
            speed_kmh: vec![0.0; lanes],
            gap_m: vec![0.0; lanes],
            max_def: vec![0.0; n_if * lanes],
            ledger: vec![Ledger::default(); lanes],
        }
    }

    /// Copy lane `l` from `from`, all but the ledger (which the caller takes off the state).
    fn copy_lane(&mut self, from: &Stats, l: usize, lanes: usize, n_if: usize) {
        self.steps[l] = from.steps[l];
        self.peak[l] = from.peak[l];
        self.impacted[l] = from.impacted[l];
        self.impact_speed[l] = from.impact_speed[l];
        self.end_stop[l] = from.end_stop[l];
        self.runout[l] = from.runout[l];
        self.com_impact[l] = from.com_impact[l];
        self.speed_kmh[l] = from.speed_kmh[l];
        self.gap_m[l] = from.gap_m[l];
        for j in 0..n_if {
            self.max_def[j * lanes + l] = from.max_def[j * lanes + l];
        }
    }
}

/// One lane's episode summary, as handed to Python in `info`.
#[derive(Debug, Clone, PartialEq)]
pub struct Info {
    /// Peak control-step mean deceleration over all carriages, g.
    pub peak_decel_g: f64,
    /// Closing speed at first contact, km/h (0 before impact).
    pub impact_speed_kmh: f64,
    /// Initial speed of the striking train, km/h.
    pub speed_kmh: f64,
    /// Initial gap, m.
    pub gap_m: f64,
    /// Fraction of each interface's stroke used (largest |deflection| / stroke; 0 when unlimited).
    pub stroke_used: Vec<f64>,
    /// Largest |deflection| per interface, m.
    pub max_deflection_m: Vec<f64>,
    /// An end stop was hit.
    pub end_stop_hit: bool,
    /// Run-out of the centre of mass after impact, m.
    pub runout_m: f64,
    /// Episode time, s.
    pub time: f64,
    /// Contact has been made.
    pub impacted: bool,
    /// Energy ledger, J.
    pub ledger: Ledger,
}

/// How one entry of an episode summary is read off an [`Info`].
#[derive(Clone, Copy)]
pub enum InfoEntry {
    /// A number.
    Float(fn(&Info) -> f64),
    /// A flag.
    Flag(fn(&Info) -> bool),
    /// One number per interface.
    PerInterface(fn(&Info) -> &[f64]),
}

impl InfoEntry {
    /// `"float"`, `"flag"` or `"per_interface"`.
    pub fn kind(&self) -> &'static str {
        match self {
            InfoEntry::Float(_) => "float",
            InfoEntry::Flag(_) => "flag",
            InfoEntry::PerInterface(_) => "per_interface",
        }
    }
}

/// The info schema: the entries of an episode summary, in the order the dicts list them;
/// `energy.<x>` entries nest under `"energy"`. Every face's `info` and batched infos follow it.
pub const INFO_ENTRIES: &[(&str, InfoEntry)] = &[
    ("peak_decel_g", InfoEntry::Float(|i| i.peak_decel_g)),
    ("impact_speed_kmh", InfoEntry::Float(|i| i.impact_speed_kmh)),
    ("speed_kmh", InfoEntry::Float(|i| i.speed_kmh)),
    ("gap_m", InfoEntry::Float(|i| i.gap_m)),
    ("stroke_used", InfoEntry::PerInterface(|i| i.stroke_used.as_slice())),
    (
        "max_deflection_m",
        InfoEntry::PerInterface(|i| i.max_deflection_m.as_slice()),
    ),
    ("end_stop_hit", InfoEntry::Flag(|i| i.end_stop_hit)),
    ("impacted", InfoEntry::Flag(|i| i.impacted)),
    ("runout_m", InfoEntry::Float(|i| i.runout_m)),
    ("time", InfoEntry::Float(|i| i.time)),
    ("energy.kinetic", InfoEntry::Float(|i| i.ledger.kinetic)),
    ("energy.spring", InfoEntry::Float(|i| i.ledger.spring)),
    ("energy.damper", InfoEntry::Float(|i| i.ledger.damper)),
    ("energy.friction", InfoEntry::Float(|i| i.ledger.friction)),
    ("energy.brake", InfoEntry::Float(|i| i.ledger.brake)),
    ("energy.plastic", InfoEntry::Float(|i| i.ledger.plastic)),
    ("energy.initial", InfoEntry::Float(|i| i.ledger.initial)),
    ("energy.balance_error", InfoEntry::Float(|i| i.ledger.balance_error())),
    ("energy.relative_error", InfoEntry::Float(|i| i.ledger.relative_error())),
];

/// A chunk of environment lanes: physics state, episode statistics and per-lane RNGs.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EnvChunk {
    /// Physics state.
    pub phys: Chunk,
    /// Current episode statistics.
    pub stats: Stats,
    /// Statistics of the episode that ended at the last step (valid where it ended).
    pub final_stats: Stats,
    /// Per-lane random generators.
    pub rng: Vec<Pcg64>,
    /// Lane's episode has ended and it has not been reset.
    pub done: Vec<bool>,
    /// Lane has been reset at least once.
    pub started: Vec<bool>,
    /// Signed mean acceleration over the last control step, m/s², `[n_car × lanes]`.
    pub accel: Vec<f64>,
    v_start: Vec<f64>,
    /// The damping observations' logarithms, keyed on the clamped damping they were taken of:
    /// read rather than taken again where a damper's damping has not changed since the last
    /// observation (passive dampers in braking mode, a held command once its lag has settled).
    #[serde(skip)]
    ln_memo: Memo,
    /// The clamped dampings of the damping commands, keyed on their exponents: read rather than
    /// taken again where a command is held.
    #[serde(skip)]
    cmd_memo: Memo,
}

/// Per semi-active interface and lane, `[semi × lanes]`: a key (its bits) and the value a map
/// gave it (see [`memoised`]). Keyed on the map's input, so it is never stale. A cache, not state:
/// never saved or compared; sized in `new`, empty after a restore until next used.
#[derive(Debug, Clone, Default)]
struct Memo {
    key: Vec<f64>,
    value: Vec<f64>,
}

/// One interface's rows of a [`Memo`]: its keys and values over a chunk's lanes.
type MemoRows<'a> = (&'a mut [f64], &'a mut [f64]);

impl PartialEq for Memo {
    /// A cache, not state: two chunks in the same state are equal whatever their caches hold.
    fn eq(&self, _: &Self) -> bool {
        true
    }
}

impl Memo {
    /// Sized for `semi × lanes` (every entry a miss), unless it is already.
    fn fit(&mut self, semi: usize, lanes: usize) {
        if self.key.len() != semi * lanes {
            // NaN: no input has these bits (the state checks refuse a NaN damping, the actions a
            // NaN command).
            self.key = vec![f64::NAN; semi * lanes];
            self.value = vec![f64::NAN; semi * lanes];
        }
    }

    /// A memo sized for `semi × lanes`.
    fn fitted(semi: usize, lanes: usize) -> Self {
        let mut memo = Memo::default();
        memo.fit(semi, lanes);
        memo
    }

    /// The rows of interface `q` over `lanes` of a chunk of `nl` lanes.
    fn rows(&mut self, q: usize, nl: usize, lanes: std::ops::Range<usize>) -> MemoRows<'_> {
        let r = q * nl + lanes.start..q * nl + lanes.end;
        (&mut self.key[r.clone()], &mut self.value[r])
    }
}

/// Options for one lane's reset.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct ResetOptions {
    /// Reseed the lane's generator first.
    pub seed: Option<u64>,
    /// Fix the striking train's speed, km/h, instead of drawing it.
    pub speed_kmh: Option<f64>,
    /// Fix the gap, m, instead of drawing it.
    pub gap_m: Option<f64>,
}

impl ResetOptions {
    /// Check the overrides: within the same bounds as the scenario's speeds and gaps.
    pub fn validate(&self) -> Result<()> {
        if let Some(s) = self.speed_kmh {
            check_between(
                Domain::Config,
                "options[\"speed_kmh\"]",
                s,
                0.0,
                true,
                MAX_SPEED_KMH,
                "km/h",
            )?;
        }
        if let Some(g) = self.gap_m {
            check_between(Domain::Config, "options[\"gap_m\"]", g, 0.0, true, MAX_LENGTH, "m")?;
        }
        Ok(())
    }
}

/// When a batch resets an env whose episode ended (Gymnasium's autoreset modes).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Autoreset {
    /// At the next step: the ending step returns the episode's last observation; the next step
    /// ignores the env's action, resets it and returns the new episode's first observation with
    /// reward 0 and both flags false. Gymnasium's default.
    NextStep,
    /// In the same step: the ending step returns the new episode's first observation; the last
    /// one is kept aside (`final_obs`, the final statistics).
    SameStep,
    /// Never: an ended env must be reset by the caller before it steps again.
    Disabled,
}

impl Autoreset {
    /// Parse `"next_step" | "same_step" | "disabled"`.
    pub fn parse(s: &str) -> Result<Self> {
        match s {
            "next_step" => Ok(Autoreset::NextStep),
            "same_step" => Ok(Autoreset::SameStep),
            "disabled" => Ok(Autoreset::Disabled),
            _ => Err(Error::config(
                "autoreset_mode",
                format!("{s:?}"),
                "must be one of \"next_step\", \"same_step\", \"disabled\"",
            )),
        }
    }
    /// The name.
    pub fn as_str(&self) -> &'static str {
        match self {
            Autoreset::NextStep => "next_step",
            Autoreset::SameStep => "same_step",
            Autoreset::Disabled => "disabled",
        }
    }
}

impl From<bool> for Autoreset {
    /// `true`: [`Autoreset::SameStep`]; `false`: [`Autoreset::Disabled`].
    fn from(b: bool) -> Self {
        if b {
            Autoreset::SameStep
        } else {
            Autoreset::Disabled
        }
    }
}

/// Outputs of one lane's step, written into the caller's buffers.
pub struct StepOut<'a> {
    /// Observation after the step (after the reset, if the lane auto-reset), `[lanes × obs_dim]`.
    pub obs: &'a mut [f32],
    /// Rewards, `[lanes]`.
    pub reward: &'a mut [f32],
    /// Terminated flags, `[lanes]`.
    pub terminated: &'a mut [bool],
    /// Truncated flags, `[lanes]`.
    pub truncated: &'a mut [bool],
    /// Final observation of lanes whose episode ended, `[lanes × obs_dim]` (untouched elsewhere).
    pub final_obs: &'a mut [f32],
}

/// Entry `k` of every observation row of `obs` (`[rows × od]`, at most [`MAX_LANES`] rows) from
/// `vals`, one per row. The values go through a contiguous scratch column first: computing them
/// straight into the strided entries would keep the arithmetic from vectorising.
#[inline(always)]
fn put_column(obs: &mut [f32], od: usize, k: usize, vals: impl Iterator<Item = f64>) {
    let mut col = [0.0f32; MAX_LANES];
    let rows = obs.len() / od;
    for (c, x) in col[..rows].iter_mut().zip(vals) {
        // Selects rather than `clamp`, so that the loop stays a compare and a blend per entry.
        let x = if x > OBS_BOUND { OBS_BOUND } else { x };
        *c = (if x < -OBS_BOUND { -OBS_BOUND } else { x }) as f32;
    }
    // Four rows per iteration: the stores are strided, so this loop costs more than the
    // arithmetic above; unrolled it spends fewer instructions on the loop itself.
    assert!(k < od);
    let quads = obs.chunks_exact_mut(4 * od);
    let rest = rows % 4;
    for (o, c) in quads.zip(col[..rows - rest].chunks_exact(4)) {
        let (o01, o23) = o.split_at_mut(2 * od);
        let (o0, o1) = o01.split_at_mut(od);
        let (o2, o3) = o23.split_at_mut(od);
        o0[k] = c[0];
        o1[k] = c[1];
        o2[k] = c[2];
        o3[k] = c[3];
    }
    for (o, &c) in obs[(rows - rest) * od..]
        .chunks_exact_mut(od)
        .zip(&col[rows - rest..rows])
    {
        o[k] = c;
    }
}

impl EnvChunk {
    /// `lanes` lanes, each with its own PCG64 drawn from OS entropy (a reset with a seed reseeds
    /// it). Not reset yet.
    pub fn new(spec: &EnvSpec, lanes: usize) -> Self {
        let m = &spec.model;
        let rng = (0..lanes).map(|_| Pcg64::from_os_rng()).collect();
        EnvChunk {
            phys: Chunk::new(m, lanes),
            stats: Stats::new(m.n_if, lanes),
            final_stats: Stats::new(m.n_if, lanes),
            rng,
            done: vec![false; lanes],
            started: vec![false; lanes],
            accel: vec![0.0; m.n_car * lanes],
            v_start: vec![0.0; m.n_car * lanes],
            ln_memo: Memo::fitted(m.semi.len(), lanes),
            cmd_memo: Memo::fitted(m.semi.len(), lanes),
        }
    }

    /// Number of lanes.
    pub fn lanes(&self) -> usize {
        self.phys.lanes
    }

    /// Whether this chunk (e.g. restored from a snapshot) fits `spec`: every array's length and
    /// every value's range; else why not.
    pub fn check(&self, spec: &EnvSpec) -> std::result::Result<(), String> {
        use crate::physics::{check_rows, MAX_STATE_FORCE, MAX_STATE_LENGTH, MAX_STATE_SPEED};
        let m = &spec.model;
        let n = self.lanes();
        if !(1..=MAX_LANES).contains(&n) {
            return Err(format!("{n} lanes, expected 1 to {MAX_LANES}"));
        }
        self.phys.check(m)?;
        let accel = MAX_STATE_SPEED / spec.cfg.control_dt;
        check_rows("accel", &self.accel, m.n_car, n, -accel, accel)?;
        check_rows("v_start", &self.v_start, m.n_car, n, -MAX_STATE_SPEED, MAX_STATE_SPEED)?;
        for (name, st) in [("stats", &self.stats), ("final_stats", &self.final_stats)] {
            let f = |what: &str| format!("{name}.{what}");
            if st.steps.len() != n || st.steps.iter().any(|&s| s > spec.max_steps) {
                return Err(f("steps: wrong length or beyond the time limit"));
            }
            check_rows(&f("peak"), &st.peak, 1, n, 0.0, accel)?;
            check_rows(
                &f("impact_speed"),
                &st.impact_speed,
                1,
                n,
                -MAX_STATE_SPEED,
                MAX_STATE_SPEED,
            )?;
            check_rows(&f("runout"), &st.runout, 1, n, -MAX_STATE_LENGTH, MAX_STATE_LENGTH)?;
            check_rows(
                &f("com_impact"),
                &st.com_impact,
                1,
                n,
                -MAX_STATE_LENGTH,
                MAX_STATE_LENGTH,
            )?;
            check_rows(&f("speed_kmh"), &st.speed_kmh, 1, n, 0.0, MAX_SPEED_KMH)?;
            check_rows(&f("gap_m"), &st.gap_m, 1, n, 0.0, MAX_LENGTH)?;
            check_rows(&f("max_def"), &st.max_def, m.n_if, n, 0.0, MAX_STATE_LENGTH)?;
            if st.impacted.len() != n || st.end_stop.len() != n || st.ledger.len() != n {
                return Err(f("flags or ledger: wrong length"));
            }
            for l in &st.ledger {
                let e = [l.kinetic, l.spring, l.damper, l.friction, l.brake, l.initial];
                if e.iter().any(|x| !(x.is_finite() && x.abs() <= MAX_STATE_FORCE)) {
                    return Err(f("ledger: a value that is not finite or out of bounds"));
                }
            }
        }
        if self.rng.len() != n || self.done.len() != n || self.started.len() != n {
            return Err("generators or flags: wrong length".into());
        }
        Ok(())
    }

    /// Reset lane `l`: reseed if asked, draw speed and gap (two draws, always, so that seeded
    /// sequences do not depend on the overrides), apply overrides, write its observation.
    pub fn reset_lane(&mut self, spec: &EnvSpec, l: usize, opt: &ResetOptions, obs: &mut [f32]) {
        let m = &spec.model;
        let nl = self.lanes();
        if let Some(s) = opt.seed {
            self.rng[l] = Pcg64::seed_from_u64(s);
        }
        let (slo, shi) = spec.cfg.speed_range_kmh;
        let (glo, ghi) = spec.cfg.gap_range_m;
        let u1: f64 = self.rng[l].random();
        let u2: f64 = self.rng[l].random();
        let speed = opt.speed_kmh.unwrap_or(slo + (shi - slo) * u1);
        let gap = opt.gap_m.unwrap_or(glo + (ghi - glo) * u2);
        let mut speeds = [0.0; crate::scenario::MAX_TRAINS];
        for (t, tr) in m.scenario.trains.iter().enumerate() {
            speeds[t] = tr.speed_kmh;
        }
        speeds[0] = speed;
        self.phys.reset_lane(m, l, &speeds[..m.n_trains], gap);
        let st = &mut self.stats;
        st.steps[l] = 0;
        st.peak[l] = 0.0;
        st.impacted[l] = false;
        st.impact_speed[l] = 0.0;
        st.end_stop[l] = false;
        st.runout[l] = 0.0;
        st.com_impact[l] = 0.0;
        st.speed_kmh[l] = speed;
        st.gap_m[l] = gap;
        for j in 0..m.n_if {
            st.max_def[j * nl + l] = 0.0;
        }
        for i in 0..m.n_car {
            self.accel[i * nl + l] = 0.0;
        }
        self.done[l] = false;
        self.started[l] = true;
        self.write_obs_memo(spec, l..l + 1, obs);
    }

    /// Write lane `l`'s observation into `obs` (length `obs_dim`).
    pub fn write_obs(&self, spec: &EnvSpec, l: usize, obs: &mut [f32]) {
        self.write_obs_lanes(spec, l..l + 1, obs, None);
    }

    /// [`Self::write_obs_lanes`] reading and updating the chunk's logarithm memo.
    #[inline(always)]
    fn write_obs_memo(&mut self, spec: &EnvSpec, lanes: std::ops::Range<usize>, obs: &mut [f32]) {
        let mut memo = std::mem::take(&mut self.ln_memo);
        memo.fit(spec.model.semi.len(), self.lanes());
        self.write_obs_lanes(spec, lanes, obs, Some(&mut memo));
        self.ln_memo = memo;
    }

    /// Write the observations of lanes `lanes` into `obs` (`[lanes.len() × obs_dim]`), entry by
    /// entry across the lanes: each column reads one contiguous state row. The only observation
    /// writer, so a lane's observation has the same bits whichever path wrote it. With `memo`
    /// (sized for the chunk), damping logarithms are read from it where the damping is unchanged.
    #[inline(always)]
    fn write_obs_lanes(
        &self,
        spec: &EnvSpec,
        lanes: std::ops::Range<usize>,
        obs: &mut [f32],
        mut memo: Option<&mut Memo>,
    ) {
        let m = &spec.model;
        let ph = &self.phys;
        let nl = self.lanes();
        let od = spec.obs_dim;
        // Lanes `lanes` of state row `r`.
        let row = |r: usize| r * nl + lanes.start..r * nl + lanes.end;
        let obs = &mut obs[..lanes.len() * od];
        let mut k = 0;
        for i in 0..m.n_car {
            put_column(obs, od, k, ph.v[row(i)].iter().map(|&v| v / spec.v_scale));
            k += 1;
        }
        for j in 0..m.n_if {
            let s = spec.stroke_scale[j];
            put_column(obs, od, k, ph.delta[row(j)].iter().map(|&d| d / s));
            k += 1;
        }
        for j in 0..m.n_if {
            let vl = &ph.v[row(j)];
            if m.is_barrier[j] {
                put_column(obs, od, k, vl.iter().map(|&v| (v - 0.0) / spec.v_scale));
            } else {
                let vr = &ph.v[row(j + 1)];
                put_column(obs, od, k, vl.iter().zip(vr).map(|(&a, &b)| (a - b) / spec.v_scale));
            }
            k += 1;
        }
        let mut scratch = [0.0f64; MAX_LANES];
        let scratch = &mut scratch[..lanes.len()];
        for (q, &j) in m.semi.iter().enumerate() {
            let r = LogRange::new(m.c_min[j], m.c_max[j]);
            match memo.as_deref_mut() {
                Some(memo) => r.actions_into_memo(&ph.c[row(j)], memo.rows(q, nl, lanes.clone()), scratch),
                None => r.actions_into(&ph.c[row(j)], scratch),
            }
            put_column(obs, od, k, scratch.iter().copied());
            k += 1;
        }
        for t in 0..m.n_trains {
            // A train's carriages are consecutive: the mean of their brake applications, summed
            // in carriage order (row by row over the lanes, the same sums as lane by lane).
            let (lo, hi) = (
                m.train_of.partition_point(|&x| x < t),
                m.train_of.partition_point(|&x| x <= t),
            );
            let n = (lo..hi).fold(0.0, |n, _| n + 1.0);
            scratch.fill(0.0);
            for i in lo..hi {
                for (s, &u) in scratch.iter_mut().zip(&ph.u[row(i)]) {
                    *s += u;
                }
            }
            put_column(obs, od, k, scratch.iter().map(|&s| s / n));
            k += 1;
        }
        for &j in &m.contacts {
            let d = &ph.delta[row(j)];
            put_column(obs, od, k, d.iter().map(|&d| (-d).max(0.0) / spec.gap_scale));
            k += 1;
        }
        let st = &self.stats;
        let peak_scale = spec.peak_scale();
        put_column(obs, od, k, st.peak[lanes.clone()].iter().map(|&p| p / peak_scale));
        let max_steps = spec.max_steps as f64;
        put_column(
            obs,
            od,
            k + 1,
            st.steps[lanes.clone()].iter().map(|&s| s as f64 / max_steps),
        );
        k += 2;
        if spec.cfg.observe_accel {
            for i in 0..m.n_car {
                put_column(obs, od, k, self.accel[row(i)].iter().map(|&a| a / peak_scale));
                k += 1;
            }
        }
        debug_assert_eq!(k, od);
    }

    /// Apply one lane's action row (already checked finite); out-of-range values are clipped.
    pub fn apply_action(&mut self, spec: &EnvSpec, l: usize, a: &[f32]) {
        let m = &spec.model;
        let mut k = 0;
        if spec.cfg.action_mode.damping() {
            for &j in &m.semi {
                let c = spec.damping_of_action(j, a[k] as f64);
                self.phys.set_damping(m, l, j, c);
                k += 1;
            }
        }
        if spec.cfg.action_mode.braking() {
            for t in 0..m.n_trains {
                let u = 0.5 * ((a[k] as f64).clamp(-1.0, 1.0) + 1.0);
                self.phys.set_brake(l, t, u);
                k += 1;
            }
        }
    }

    /// [`Self::apply_action`] for every lane, interface by interface (so each damping range's
    /// logarithms are taken once per step, not once per lane). Same results.
    #[inline(always)]
    fn apply_actions(&mut self, spec: &EnvSpec, actions: &[f32]) {
        let m = &spec.model;
        let (nl, ad) = (self.lanes(), spec.act_dim);
        let mut k = 0;
        if spec.cfg.action_mode.damping() {
            self.cmd_memo.fit(m.semi.len(), nl);
            for &j in &m.semi {
                let r = LogRange::new(m.c_min[j], m.c_max[j]);
                let cmd = &mut self.phys.c_cmd[j * nl..(j + 1) * nl];
                // As `Chunk::set_damping`: clipped to the range.
                let memo = self.cmd_memo.rows(k, nl, 0..nl);
                r.damping_clamped_into_memo(actions.chunks_exact(ad).map(|a| a[k] as f64), cmd, memo);
                k += 1;
            }
        }
        if spec.cfg.action_mode.braking() {
            for t in 0..m.n_trains {
                let cmd = &mut self.phys.u_cmd[t * nl..(t + 1) * nl];
                for (u, a) in cmd.iter_mut().zip(actions.chunks_exact(ad)) {
                    // As `Chunk::set_brake`: clipped to [0, 1].
                    *u = (0.5 * ((a[k] as f64).clamp(-1.0, 1.0) + 1.0)).clamp(0.0, 1.0);
                }
                k += 1;
            }
        }
    }

    /// Advance every lane of the chunk by one control step: actions `[lanes × act_dim]` (checked
    /// finite by the caller), outputs into `out`. Lanes whose episode ends are reset in place
    /// when `autoreset` is set (their final observation and statistics are kept), otherwise they
    /// are marked done.
    ///
    /// Like the physics, the episode logic runs row by row over the lanes (accelerations per
    /// carriage, impact and settling per interface, the centre of mass, the observation column
    /// by column), so that it vectorises; only the rare episode ends go lane by lane. Each lane
    /// sees the same operations in the same order as if it were alone.
    pub fn step(&mut self, spec: &EnvSpec, actions: &[f32], autoreset: Autoreset, out: StepOut<'_>) {
        // Compiled three times, like the physics, so that the row loops vectorise as wide as the
        // CPU allows; the operations, and so the results, are the same in every copy.
        #[cfg(target_arch = "x86_64")]
        {
            if std::arch::is_x86_feature_detected!("avx512f") {
                // SAFETY: the CPU supports AVX-512F, checked just above.
                unsafe { self.step_avx512(spec, actions, autoreset, out) };
                return;
            }
            if std::arch::is_x86_feature_detected!("avx2") {
                // SAFETY: the CPU supports AVX2, checked just above.
                unsafe { self.step_avx2(spec, actions, autoreset, out) };
                return;
            }
        }
        self.step_impl(spec, actions, autoreset, out);
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    unsafe fn step_avx2(&mut self, spec: &EnvSpec, actions: &[f32], autoreset: Autoreset, out: StepOut<'_>) {
        self.step_impl(spec, actions, autoreset, out);
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx512f")]
    unsafe fn step_avx512(&mut self, spec: &EnvSpec, actions: &[f32], autoreset: Autoreset, out: StepOut<'_>) {
        self.step_impl(spec, actions, autoreset, out);
    }

    #[inline(always)]
    fn step_impl(&mut self, spec: &EnvSpec, actions: &[f32], autoreset: Autoreset, out: StepOut<'_>) {
        let m = &spec.model;
        let nl = self.lanes();
        let od = spec.obs_dim;
        self.apply_actions(spec, &actions[..nl * spec.act_dim]);
        self.v_start.copy_from_slice(&self.phys.v);
        self.phys.advance(m, spec.n_sub);
        let dt = spec.cfg.control_dt;
        let g = m.g;
        // Per-lane scratch on the stack: a chunk holds at most MAX_LANES lanes.
        let mut a_max = [0.0f64; MAX_LANES];
        let mut jerk = [0.0f64; MAX_LANES];
        // Flags as 1.0 / 0.0 (selects on f64 lanes, no packing of compare masks into bytes).
        let mut settled = [1.0f64; MAX_LANES];
        let mut at_rest = [1.0f64; MAX_LANES];
        let mut com_x = [0.0f64; MAX_LANES];
        let (a_max, jerk) = (&mut a_max[..nl], &mut jerk[..nl]);
        let (settled, at_rest, com_x) = (&mut settled[..nl], &mut at_rest[..nl], &mut com_x[..nl]);
        // Mean accelerations over the step, the largest and the largest change; rest; the
        // centre of mass (positions weighted by mass, summed in carriage order).
        let mut w = 0.0;
        for i in 0..m.n_car {
            let row = i * nl..(i + 1) * nl;
            let (v, v0, x) = (
                &self.phys.v[row.clone()],
                &self.v_start[row.clone()],
                &self.phys.x[row.clone()],
            );
            let acc = &mut self.accel[row];
            let (mi, w_peak) = (m.mass[i], m.in_peak[i]);
            for l in 0..nl {
                let a = (v[l] - v0[l]) / dt;
                jerk[l] = jerk[l].max((a - acc[l]).abs());
                acc[l] = a;
                a_max[l] = a_max[l].max(w_peak * a.abs());
                at_rest[l] = if v[l] == 0.0 { at_rest[l] } else { 0.0 };
                com_x[l] += mi * x[l];
            }
            w += mi;
        }
        for c in com_x.iter_mut() {
            *c /= w;
        }
        let st = &mut self.stats;
        let zeros = [0.0; MAX_LANES];
        // Impact detection, largest deflections and settling, interface by interface.
        for j in 0..m.n_if {
            let row = j * nl..(j + 1) * nl;
            let (d, f, md) = (
                &self.phys.delta[row.clone()],
                &self.phys.force[row.clone()],
                &mut st.max_def[row.clone()],
            );
            let (vl, vl0) = (&self.phys.v[row.clone()], &self.v_start[row]);
            let (vr, vr0) = if m.is_barrier[j] {
                (&zeros[..nl], &zeros[..nl])
            } else {
                let r = (j + 1) * nl..(j + 2) * nl;
                (&self.phys.v[r.clone()], &self.v_start[r])
            };
            if m.is_contact[j] {
                for l in 0..nl {
                    let rate = vl[l] - vr[l];
                    // The first contact (selects, so that the loop vectorises).
                    let first = d[l] > 0.0 && !st.impacted[l];
                    st.impacted[l] |= first;
                    let speed = vl0[l] - vr0[l];
                    st.impact_speed[l] = if first { speed } else { st.impact_speed[l] };
                    st.com_impact[l] = if first { com_x[l] } else { st.com_impact[l] };
                    md[l] = md[l].max(d[l]);
                    // Separating: opening and transmitting nothing (gap open, or an absorber
                    // without a spring left compressed while the trains drift apart).
                    let separating = rate <= 0.0 && (d[l] <= 0.0 || f[l] <= 0.0);
                    let ok = separating || rate.abs() < SETTLED_RATE;
                    settled[l] = if ok { settled[l] } else { 0.0 };
                }
            } else {
                for l in 0..nl {
                    let rate = vl[l] - vr[l];
                    md[l] = md[l].max(d[l].abs());
                    settled[l] = if rate.abs() < SETTLED_RATE { settled[l] } else { 0.0 };
                }
            }
        }
        let (w_runout, w_jerk) = (spec.cfg.w_runout, spec.cfg.w_jerk);
        for l in 0..nl {
            let p_prev = st.peak[l];
            let p = p_prev.max(a_max[l]);
            st.peak[l] = p;
            st.steps[l] += 1;
            st.end_stop[l] |= self.phys.end_stop_now[l];
            let mut reward = -(p - p_prev) / g;
            // The run-out term after impact (selects, so that the loop vectorises).
            let r_new = com_x[l] - st.com_impact[l];
            let with_runout = reward - w_runout * (r_new - st.runout[l]);
            reward = if st.impacted[l] { with_runout } else { reward };
            st.runout[l] = if st.impacted[l] { r_new } else { st.runout[l] };
            reward -= w_jerk * jerk[l] / g;
            // Over once everything is at rest, or after impact once the interfaces have settled
            // and no carriage is mid-spike (each decelerating at most half the peak).
            let terminated = at_rest[l] != 0.0 || (st.impacted[l] && settled[l] != 0.0 && a_max[l] <= 0.5 * p);
            out.reward[l] = reward as f32;
            out.terminated[l] = terminated;
            out.truncated[l] = !terminated && st.steps[l] >= spec.max_steps;
        }
        self.write_obs_memo(spec, 0..nl, out.obs);
        for l in 0..nl {
            let obs = &mut out.obs[l * od..(l + 1) * od];
            if self.done[l] {
                // Next-step autoreset of an episode that ended at the last step: whatever the
                // physics just did to the lane is overwritten by the reset.
                self.reset_lane(spec, l, &ResetOptions::default(), obs);
                out.reward[l] = 0.0;
                out.terminated[l] = false;
                out.truncated[l] = false;
                continue;
            }
            if out.terminated[l] || out.truncated[l] {
                out.final_obs[l * od..(l + 1) * od].copy_from_slice(obs);
                self.final_stats.copy_lane(&self.stats, l, nl, m.n_if);
                self.final_stats.ledger[l] = self.phys.ledger(m, l);
                match autoreset {
                    Autoreset::SameStep => self.reset_lane(spec, l, &ResetOptions::default(), obs),
                    Autoreset::NextStep | Autoreset::Disabled => self.done[l] = true,
                }
            }
        }
    }

    /// Lane `l`'s summary from `stats` (current episode) or `final_stats` (the one that just ended).
    pub fn info(&self, spec: &EnvSpec, l: usize, final_episode: bool) -> Info {
        let st = if final_episode { &self.final_stats } else { &self.stats };
        let m = &spec.model;
        let nl = self.lanes();
        let max_def: Vec<f64> = (0..m.n_if).map(|j| st.max_def[j * nl + l]).collect();
        Info {
            peak_decel_g: st.peak[l] / m.g,
            impact_speed_kmh: st.impact_speed[l] * 3.6,
            speed_kmh: st.speed_kmh[l],
            gap_m: st.gap_m[l],
            stroke_used: max_def
                .iter()
                .zip(&m.stroke)
                .map(|(d, s)| if s.is_finite() { d / s } else { 0.0 })
                .collect(),
            max_deflection_m: max_def,
            end_stop_hit: st.end_stop[l],
            runout_m: st.runout[l],
            time: st.steps[l] as f64 * spec.cfg.control_dt,
            impacted: st.impacted[l],
            // The running episode's ledger is read off the state; an ended one's was kept.
            ledger: if final_episode {
                st.ledger[l]
            } else {
                self.phys.ledger(m, l)
            },
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::presets::preset;

    /// The step tests' cases: damping, both and braking mode, each with its spec.
    fn step_cases() -> Vec<(&'static str, ActionMode, EnvSpec)> {
        [
            ("default-2v2", ActionMode::Damping),
            ("realistic", ActionMode::Both),
            ("default-2v2", ActionMode::Braking),
        ]
        .into_iter()
        .map(|(name, mode)| {
            let spec = EnvSpec::new(&preset(name).unwrap(), EnvConfig::defaults(mode)).unwrap();
            (name, mode, spec)
        })
        .collect()
    }

    /// A chunk of `lanes` lanes, lane `l` reset with seed `l`, and the observations of the reset.
    fn seeded_chunk(spec: &EnvSpec, lanes: usize) -> (EnvChunk, Vec<f32>) {
        let mut ch = EnvChunk::new(spec, lanes);
        let mut obs = vec![0.0f32; lanes * spec.obs_dim];
        for l in 0..lanes {
            let o = ResetOptions {
                seed: Some(l as u64),
                ..Default::default()
            };
            ch.reset_lane(spec, l, &o, &mut obs[l * spec.obs_dim..(l + 1) * spec.obs_dim]);
        }
        (ch, obs)
    }

    /// The dispatched step (AVX-512 or AVX2 copy where the CPU has it) and every copy this CPU
    /// can run give the same bits as the baseline copy: observations, rewards, flags and state,
    /// with brakes and damping commanded and auto-resets in the mix.
    #[test]
    fn every_compiled_copy_of_the_step_gives_the_same_bits() {
        for (name, _, spec) in step_cases() {
            let lanes = 37;
            let (mut base, _) = seeded_chunk(&spec, lanes);
            type Step = fn(&mut EnvChunk, &EnvSpec, &[f32], Autoreset, StepOut<'_>);
            let mut copies: Vec<(&str, Step)> = vec![("dispatched", |c, s, a, r, o| c.step(s, a, r, o))];
            #[cfg(target_arch = "x86_64")]
            {
                if std::arch::is_x86_feature_detected!("avx2") {
                    // SAFETY: only run where the CPU has AVX2.
                    copies.push(("avx2", |c, s, a, r, o| unsafe { c.step_avx2(s, a, r, o) }));
                }
                if std::arch::is_x86_feature_detected!("avx512f") {
                    // SAFETY: only run where the CPU has AVX-512F.
                    copies.push(("avx512", |c, s, a, r, o| unsafe { c.step_avx512(s, a, r, o) }));
                }
            }
            let mut others: Vec<EnvChunk> = copies.iter().map(|_| base.clone()).collect();
            let run = |c: &mut EnvChunk, step: Step, a: &[f32]| {
                let (od, n) = (spec.obs_dim, lanes);
                let (mut obs, mut fin) = (vec![0.0f32; n * od], vec![0.0f32; n * od]);
                let (mut rew, mut te, mut tr) = (vec![0.0f32; n], vec![false; n], vec![false; n]);
                let out = StepOut {
                    obs: &mut obs,
                    reward: &mut rew,
                    terminated: &mut te,
                    truncated: &mut tr,
                    final_obs: &mut fin,
                };
                step(c, &spec, a, Autoreset::SameStep, out);
                let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
                (bits(&obs), bits(&fin), bits(&rew), te, tr)
            };
            let mut seed = 12345u64;
            let mut ends = 0;
            for _ in 0..400 {
                let a: Vec<f32> = (0..lanes * spec.act_dim)
                    .map(|_| {
                        seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
                        (seed >> 40) as f32 / (1u64 << 23) as f32 - 1.0
                    })
                    .collect();
                let want = run(&mut base, |c, s, a, r, o| c.step_impl(s, a, r, o), &a);
                ends += want.3.iter().chain(&want.4).filter(|&&d| d).count();
                for ((label, step), c) in copies.iter().zip(&mut others) {
                    assert_eq!(run(c, *step, &a), want, "{name}: {label} copy");
                    assert_eq!(*c, base, "{name}: {label} copy, state");
                }
            }
            assert!(ends > 0, "{name}: episodes should end (and auto-reset) within the run");
        }
    }

    /// A chunk's step outputs, for stepping it in the memo tests (same-step auto-reset).
    struct Outs {
        obs: Vec<f32>,
        fin: Vec<f32>,
        rew: Vec<f32>,
        te: Vec<bool>,
        tr: Vec<bool>,
    }

    impl Outs {
        fn new(obs: Vec<f32>, lanes: usize, od: usize) -> Self {
            let (fin, rew) = (vec![0.0f32; lanes * od], vec![0.0f32; lanes]);
            Outs {
                obs,
                fin,
                rew,
                te: vec![false; lanes],
                tr: vec![false; lanes],
            }
        }

        fn step(&mut self, ch: &mut EnvChunk, spec: &EnvSpec, a: &[f32]) {
            let out = StepOut {
                obs: &mut self.obs,
                reward: &mut self.rew,
                terminated: &mut self.te,
                truncated: &mut self.tr,
                final_obs: &mut self.fin,
            };
            ch.step(spec, a, Autoreset::SameStep, out);
        }
    }

    /// What the memo tests' actions do at step `t`.
    #[derive(Clone, Copy)]
    enum Commands {
        /// Every command a new value in [-1, 1].
        Random,
        /// Every command at a bound, -1 or +1.
        Saturated,
        /// Every third command halved and negated, the others held.
        SomeChange,
        /// Every command held.
        Held,
    }

    impl Commands {
        fn set(self, a: &mut [f32], t: usize) {
            match self {
                Commands::Random => a
                    .iter_mut()
                    .enumerate()
                    .for_each(|(k, x)| *x = ((k * 7 + t * 13) % 23) as f32 / 11.0 - 1.0),
                Commands::Saturated => a
                    .iter_mut()
                    .enumerate()
                    .for_each(|(k, x)| *x = if (k + t) % 3 == 0 { -1.0 } else { 1.0 }),
                Commands::SomeChange => a.iter_mut().step_by(3).for_each(|x| *x = -*x * 0.5),
                Commands::Held => {}
            }
        }
    }

    /// The damping commands a step sets, read from the command memo where a command is held, have
    /// the bits of `Chunk::set_damping` of the single env's action map: held, saturated and
    /// random commands, a memo emptied part-way (as after a restore).
    #[test]
    fn commands_read_from_the_memo_are_those_mapped_without_it() {
        for (name, mode, spec) in step_cases().into_iter().filter(|(_, m, _)| m.damping()) {
            let (lanes, od, ad) = (19, spec.obs_dim, spec.act_dim);
            let (mut ch, obs) = seeded_chunk(&spec, lanes);
            let mut o = Outs::new(obs, lanes, od);
            let mut a = vec![0.0f32; lanes * ad];
            for t in 0..120 {
                let cmds = match t % 30 {
                    0..5 => Commands::Random,
                    5..8 => Commands::Saturated,
                    8..12 => Commands::SomeChange,
                    _ => Commands::Held,
                };
                cmds.set(&mut a, t);
                if t == 60 {
                    ch.cmd_memo = Memo::default();
                }
                o.step(&mut ch, &spec, &a);
                // The step's commands, then each lane's mapped again by the single env's path
                // (but where the episode ended: the reset put its passive damping back).
                let stepped = ch.phys.c_cmd.clone();
                for l in (0..lanes).filter(|&l| !(o.te[l] || o.tr[l])) {
                    ch.apply_action(&spec, l, &a[l * ad..(l + 1) * ad]);
                    for &j in &spec.model.semi {
                        let o = j * lanes + l;
                        assert_eq!(
                            stepped[o].to_bits(),
                            ch.phys.c_cmd[o].to_bits(),
                            "{name} {mode:?}: step {t}, lane {l}, interface {j}"
                        );
                    }
                }
            }
        }
    }

    /// The step's damping observations, read from the logarithm memo where the damping has not
    /// moved, have the bits of observations written without it: held, saturated and random
    /// commands in damping mode, passive dampers in braking mode, a state restored with an empty
    /// memo, auto-resets in the mix.
    #[test]
    fn observations_read_from_the_memo_are_those_written_without_it() {
        for (name, mode, spec) in step_cases() {
            let (lanes, od, ad) = (19, spec.obs_dim, spec.act_dim);
            let (mut ch, obs) = seeded_chunk(&spec, lanes);
            let mut o = Outs::new(obs, lanes, od);
            let mut a = vec![0.0f32; lanes * ad];
            let mut fresh = vec![0.0f32; od];
            for t in 0..300 {
                // Random commands, then saturated ones, then the same commands held.
                let cmds = match t % 50 {
                    0..10 => Commands::Random,
                    10..15 => Commands::Saturated,
                    _ => Commands::Held,
                };
                cmds.set(&mut a, t);
                if t == 150 {
                    // As restored from a snapshot: the memo is not saved.
                    ch.ln_memo = Memo::default();
                }
                o.step(&mut ch, &spec, &a);
                for l in 0..lanes {
                    ch.write_obs(&spec, l, &mut fresh);
                    let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
                    assert_eq!(
                        bits(&o.obs[l * od..(l + 1) * od]),
                        bits(&fresh),
                        "{name} {mode:?}: step {t}, lane {l}"
                    );
                }
            }
        }
    }
}
