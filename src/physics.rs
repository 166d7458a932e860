//! The lumped-mass model: a compiled [`Model`] (flat parameter arrays) and a [`Chunk`] of
//! independent copies of its state laid out struct-of-arrays, `field[row * lanes + lane]`, so one
//! substep sweeps every lane of a row in a tight loop. The single simulator is a chunk of one lane.
//!
//! One substep `h` (semi-implicit Euler):
//! 1. damping and brake application follow their commands through first-order lags;
//! 2. interface forces from deflection `δ` and closing rate `δ̇ = v_j − v_{j+1}` (couplers are
//!    bilateral, contacts transmit only compression, end stops beyond the stroke);
//! 3. velocity-level stick-slip projection per carriage: the friction-free velocity `v*`; a
//!    carriage at rest stays exactly at rest while `|f| ≤` its static capacity; otherwise its
//!    kinetic resistance (Coulomb, Davis, brakes) is applied against its motion, but resistance
//!    never pushes it through zero within the step: it stops there, and the static test decides
//!    next. (The applied force may reverse it, a rebound: then it passes through rest within the
//!    step, sticks if what remains is within the static capacity, and otherwise moves on with
//!    resistance against its new direction. Without resistance `v' = v*`: momentum is conserved.)
//! 4. deflections and positions advance with the new velocities. The energy ledger charges
//!    resistance with `½m(v*² − v'²)` and dampers with their force times the closing rate at the
//!    mean of `v` and `v*`; together these equal the scheme's own kinetic-energy change, so the
//!    ledger is exact to rounding for dampers and friction, and what remains is the springs'
//!    first-order error (the force uses `δ` at the start of the substep).
//!
//! Stepping allocates nothing: every buffer is sized when the chunk is made.

use serde::{Deserialize, Serialize};

use crate::scenario::{
    Absorber, Crush, Elastic, Kind, ValidScenario, MAX_COEFF, MAX_SPEED_KMH, MAX_STAGES, MIN_ONSET_RATE,
};

/// Carriage-to-carriage index of "no right neighbour" (the fixed barrier).
pub const BARRIER: usize = usize::MAX;

/// A scenario compiled into flat arrays for the stepping loops. Interface `j` always sits between
/// carriage `j` and carriage `j + 1` (or the barrier when `j` is the last carriage).
#[derive(Debug, Clone)]
pub struct Model {
    /// The scenario it was compiled from.
    pub scenario: ValidScenario,
    /// Number of carriages.
    pub n_car: usize,
    /// Number of interface elements.
    pub n_if: usize,
    /// Number of trains.
    pub n_trains: usize,
    /// Substep, s.
    pub h: f64,
    /// Gravitational acceleration, m/s².
    pub g: f64,
    /// Carriage masses, kg.
    pub mass: Vec<f64>,
    /// Reciprocal masses, 1/kg.
    pub inv_mass: Vec<f64>,
    /// Carriage lengths, m.
    pub length: Vec<f64>,
    /// Train index of each carriage.
    pub train_of: Vec<usize>,
    /// Static capacity without brakes, N: `μs·m·g + A·m/1000`.
    pub r_static: Vec<f64>,
    /// Kinetic resistance at zero speed without brakes, N: `μk·m·g + A·m/1000`.
    pub r_kin: Vec<f64>,
    /// Davis linear term per carriage, N·s/m.
    pub davis_b: Vec<f64>,
    /// Davis quadratic term per carriage, N·s²/m².
    pub davis_c: Vec<f64>,
    /// Brake force at `u = 1` after the adhesion limit, N.
    pub brake_max: Vec<f64>,
    /// Per carriage, 1 where its deceleration counts towards an episode's peak, 0 for a mass its
    /// vehicle marks `crush_zone` (the peak is the survival spaces').
    pub in_peak: Vec<f64>,
    /// Brake lag factor per substep, `1 − exp(−h/τ)` (1 for τ = 0).
    pub brake_alpha: Vec<f64>,
    /// Interface is a contact (unilateral).
    pub is_contact: Vec<bool>,
    /// Interface's right carriage is the barrier.
    pub is_barrier: Vec<bool>,
    /// Spring stiffness, N/m.
    pub k: Vec<f64>,
    /// Passive / initial damping, N·s/m.
    pub c_passive: Vec<f64>,
    /// Stroke, m (`inf` when unlimited).
    pub stroke: Vec<f64>,
    /// End-stop stiffness, N/m.
    pub k_stop: Vec<f64>,
    /// End-stop damping, N·s/m.
    pub c_stop: Vec<f64>,
    /// Semi-active range lower end (equal to passive damping for a passive element), N·s/m.
    pub c_min: Vec<f64>,
    /// Semi-active range upper end, N·s/m.
    pub c_max: Vec<f64>,
    /// Damping lag factor per substep.
    pub c_alpha: Vec<f64>,
    /// Indices of semi-active interfaces, chain order.
    pub semi: Vec<usize>,
    /// Indices of contact interfaces, chain order.
    pub contacts: Vec<usize>,
    /// Initial carriage centre positions for zero gap, m (the striking train's front at x = 0).
    pub x0: Vec<f64>,
    /// Crush elements: the interface each sits at, its loading curve and unloading stiffness.
    /// Empty for scenarios without them, which then step exactly as if the feature did not exist.
    pub crush: Vec<CrushModel>,
    /// Nonlinear elastic contact laws: the interface each sits at and its law. Empty for
    /// scenarios without them, which then step exactly as if the feature did not exist.
    pub elastic: Vec<ElasticModel>,
    /// Absorber paths: the interface each sits at and its stages. Empty for scenarios without
    /// them, which then step exactly as if the feature did not exist.
    pub absorbers: Vec<AbsorberModel>,
}

fn lag_factor(h: f64, tau: f64) -> f64 {
    if tau <= 0.0 {
        1.0
    } else {
        1.0 - (-h / tau).exp()
    }
}

impl Model {
    /// Compile a validated scenario.
    pub fn new(sc: &ValidScenario) -> Model {
        let n_car = sc.n_carriages();
        let h = sc.substep;
        let g = sc.g;
        let r = &sc.resistance;
        let mut m = Model {
            scenario: sc.clone(),
            n_car,
            n_if: 0,
            n_trains: sc.trains.len(),
            h,
            g,
            mass: vec![],
            inv_mass: vec![],
            length: vec![],
            train_of: vec![],
            r_static: vec![],
            r_kin: vec![],
            davis_b: vec![],
            davis_c: vec![],
            brake_max: vec![],
            brake_alpha: vec![],
            in_peak: sc
                .trains
                .iter()
                .flat_map(|t| t.in_crush_zone())
                .map(|z| if z { 0.0 } else { 1.0 })
                .collect(),
            is_contact: vec![],
            is_barrier: vec![],
            k: vec![],
            c_passive: vec![],
            stroke: vec![],
            k_stop: vec![],
            c_stop: vec![],
            c_min: vec![],
            c_max: vec![],
            c_alpha: vec![],
            semi: vec![],
            contacts: vec![],
            x0: vec![],
            crush: vec![],
            elastic: vec![],
            absorbers: vec![],
        };
        for (ti, c) in sc.carriages() {
            let tonnes = c.mass / 1000.0;
            m.mass.push(c.mass);
            m.inv_mass.push(1.0 / c.mass);
            m.length.push(c.length);
            m.train_of.push(ti);
            m.r_static.push(r.mu_s * c.mass * g + r.davis_a * tonnes);
            m.r_kin.push(r.mu_k * c.mass * g + r.davis_a * tonnes);
            m.davis_b.push(r.davis_b * tonnes);
            m.davis_c.push(r.davis_c * tonnes);
            m.brake_max.push(c.brake_force.min(sc.adhesion * c.mass * g));
            m.brake_alpha.push(lag_factor(h, c.brake_lag));
        }
        for (j, slot) in sc.interfaces().iter().enumerate() {
            debug_assert_eq!(slot.left, j);
            let s = slot.spec;
            m.is_contact.push(slot.kind == Kind::Contact);
            m.is_barrier.push(slot.right.is_none());
            m.k.push(s.stiffness);
            m.c_passive.push(s.damping);
            m.stroke.push(s.stroke.unwrap_or(f64::INFINITY));
            m.k_stop.push(s.end_stop_stiffness);
            m.c_stop.push(s.end_stop_damping);
            match &s.semi_active {
                Some(sa) => {
                    m.c_min.push(sa.c_min);
                    m.c_max.push(sa.c_max);
                    m.c_alpha.push(lag_factor(h, sa.lag));
                    m.semi.push(j);
                }
                None => {
                    m.c_min.push(s.damping);
                    m.c_max.push(s.damping);
                    m.c_alpha.push(1.0);
                }
            }
            if let Some(cr) = &s.crush {
                m.crush.push(CrushModel {
                    j,
                    curve: cr.curve.clone(),
                    k_u: cr.unloading_stiffness,
                    f_t: cr.tension_force.unwrap_or(0.0),
                });
            }
            if let Some(el) = &s.elastic {
                m.elastic.push(ElasticModel {
                    j,
                    chi: el.hysteresis.chi(el.restitution),
                    law: el.clone(),
                });
            }
            for ab in &s.absorbers {
                m.absorbers.push(AbsorberModel::new(j, ab));
            }
            if slot.kind == Kind::Contact {
                m.contacts.push(j);
            }
        }
        m.n_if = m.k.len();
        // Centres laid end to end, rear to front; the striking train's front at x = 0.
        let len0: f64 = sc.trains[0].carriages.iter().map(|c| c.length).sum();
        let mut front = -len0;
        for &l in &m.length {
            m.x0.push(front + 0.5 * l);
            front += l;
        }
        m
    }

    /// Initial velocity of each carriage from the trains' speeds (km/h), m/s.
    pub fn speeds_from_trains(&self, speeds_kmh: &[f64]) -> impl Iterator<Item = f64> + '_ {
        let v: Vec<f64> = speeds_kmh.iter().map(|s| s / 3.6).collect();
        self.train_of.iter().map(move |&t| v[t])
    }
}

/// One crush element as the physics uses it (see [`crate::scenario::Crush`]).
#[derive(Debug, Clone, PartialEq)]
pub struct CrushModel {
    /// Its interface.
    pub j: usize,
    /// Loading curve, `[crush m, force N]`.
    pub curve: Vec<[f64; 2]>,
    /// Unloading and reloading stiffness, N/m.
    pub k_u: f64,
    /// Tension yield force, N; 0 for a compression-only element.
    pub f_t: f64,
}

impl CrushModel {
    /// Elastic energy stored at deflection `d` with permanent crush `p`, J.
    #[inline]
    pub fn stored(&self, d: f64, p: f64) -> f64 {
        if self.f_t > 0.0 {
            let f = bilateral_crush_force(self, d, p).0;
            return 0.5 * f * f / self.k_u;
        }
        let e = (d - p).max(0.0);
        // Never more than the curve lets it hold at this crush.
        let f = (self.k_u * e).min(Crush::force_at(&self.curve, d));
        0.5 * f * f / self.k_u
    }
}

/// One absorber path as the physics uses it (see [`crate::scenario::Absorber`]).
#[derive(Debug, Clone, PartialEq)]
pub struct AbsorberModel {
    /// Its interface.
    pub j: usize,
    /// Engagement gap, m.
    pub gap: f64,
    /// Draft gear `(k N/m, μ, k_t N/m, stroke m)`; stroke 0 and k 0 without one.
    pub dg: (f64, f64, f64, f64),
    /// The draft gear works in tension too.
    pub bilateral: bool,
    /// Crush stages in series after the draft gear (empty without one).
    pub stages: Vec<StageModel>,
    /// Elastic slope beyond the closed draft gear, N/m: the stages' in series, `1/Σ(1/k_u)`, or
    /// the draft gear's `k_t` on a path of a draft gear alone (solid beyond its stroke).
    pub k_e: f64,
    /// Shear-off force, N (`inf` if it never breaks).
    pub shear: f64,
}

/// One crush stage of an absorber path as the physics uses it.
#[derive(Debug, Clone, PartialEq)]
pub struct StageModel {
    /// Loading curve, `[stage crush m, force N]`.
    pub curve: Vec<[f64; 2]>,
    /// Stroke, m (`inf`: unlimited): solid once its permanent crush reaches it.
    pub stroke: f64,
    /// Its share of the path's elastic deflection beyond the draft gear, `k_e/k_u` (1 for a single
    /// stage): elements in series carry the same force.
    pub share: f64,
}

/// The state of one absorber path in one lane.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct AbsorberState {
    /// Draft-gear deflection at the last force evaluation, m (in `[0, stroke]`).
    pub u_dg: f64,
    /// Draft-gear friction force, N (within `±μ·k·u_dg`).
    pub z: f64,
    /// The crush stages' permanent crush, m (≥ 0; their sum).
    pub p: f64,
    /// The crush stages' elastic deflection beyond the closed draft gear at the last evaluation, m.
    pub e: f64,
    /// The path has sheared off.
    pub broken: bool,
    /// Its force at the last substep, N.
    pub f: f64,
    /// Work done on it so far, J.
    pub work: f64,
    /// Permanent crush of each crush stage, m (in `[0, its stroke]`; 0 past the path's stages).
    #[serde(default)]
    pub crush: [f64; MAX_STAGES],
}

impl AbsorberModel {
    /// The path `ab` at interface `j`.
    pub fn new(j: usize, ab: &Absorber) -> Self {
        let dg = ab
            .draft_gear
            .as_ref()
            .map_or((0.0, 0.0, 0.0, 0.0), |d| (d.stiffness, d.friction, d.k_t(), d.stroke));
        let stages = ab.crush_stages();
        let k_e = if stages.is_empty() { dg.2 } else { ab.stages_stiffness() };
        AbsorberModel {
            j,
            gap: ab.gap,
            dg,
            bilateral: ab.draft_gear.as_ref().is_some_and(|d| d.bilateral),
            stages: stages
                .iter()
                .map(|(_, c, stroke)| StageModel {
                    curve: c.curve.clone(),
                    stroke: *stroke,
                    share: k_e / c.unloading_stiffness,
                })
                .collect(),
            k_e,
            shear: ab.shear_off.unwrap_or(f64::INFINITY),
        }
    }

    /// Force (N) at interface deflection `d`, updating `st` (see [`crate::scenario::Absorber`]):
    /// the draft gear takes `u = d − gap − p` up to its stroke; beyond it the stages' series
    /// elastic slope `k_e`, capped by the lowest flow force of the stages not yet solid (the
    /// larger of its curve at its own crush plus its share of the elastic deflection and the draft
    /// gear's force), where that stage flows; a stage that reaches its stroke goes solid and the
    /// next-lowest takes over; at the shear-off force the path breaks for good.
    #[inline]
    pub fn force(&self, d: f64, st: &mut AbsorberState) -> f64 {
        if st.broken {
            return 0.0;
        }
        let (k, mu, kt, s) = self.dg;
        let k_e = self.k_e;
        let u = d - self.gap - st.p;
        let udg = u.clamp(if self.bilateral { -s } else { 0.0 }, s);
        let cap = mu * k * udg.abs();
        st.z = (st.z + kt * (udg - st.u_dg)).clamp(-cap, cap);
        st.u_dg = udg;
        let f_dg = k * udg + st.z;
        let e = (u - s).max(0.0);
        // In draft beyond its stroke a bilateral draft gear is solid at k_t.
        let e_t = if self.bilateral { (-s - u).max(0.0) } else { 0.0 };
        let mut f = f_dg + k_e * e - kt * e_t;
        st.e = e;
        if e > 0.0 {
            // Each pass either ends the flow or makes one more stage solid.
            for _ in 0..self.stages.len() {
                let mut weakest: Option<(usize, f64)> = None;
                for (i, sm) in self.stages.iter().enumerate() {
                    if st.crush[i] < sm.stroke {
                        let fc = Crush::force_at(&sm.curve, st.crush[i] + sm.share * st.e).max(f_dg);
                        if !matches!(weakest, Some((_, w)) if fc >= w) {
                            weakest = Some((i, fc));
                        }
                    }
                }
                let Some((i, fc)) = weakest else { break };
                if f <= fc {
                    break;
                }
                let others: f64 = (0..self.stages.len()).filter(|&q| q != i).map(|q| st.crush[q]).sum();
                let e_new = (fc - f_dg) / k_e;
                let p_new = d - self.gap - s - e_new;
                let c_new = p_new - others;
                if c_new <= self.stages[i].stroke {
                    f = fc;
                    st.e = e_new;
                    st.p = p_new;
                    st.crush[i] = c_new;
                    break;
                }
                // Solid at its stroke: the rest of the deflection is elastic until the next stage
                // (if any) flows.
                st.crush[i] = self.stages[i].stroke;
                st.p = others + st.crush[i];
                st.e = d - self.gap - s - st.p;
                f = f_dg + k_e * st.e;
            }
        }
        if f >= self.shear {
            st.broken = true;
            st.e = 0.0;
            return 0.0;
        }
        f
    }

    /// Elastic energy the path holds at deflection `d` in state `st`, J (0 once broken): the
    /// draft gear's `k·u²/2 + z²/(2k_t)` and, beyond its stroke, the stages' elastic part
    /// `F_dg·e + k_e·e²/2`, the state advanced to `d` as a trial.
    pub fn stored(&self, d: f64, st: &AbsorberState) -> f64 {
        let mut t = *st;
        self.force(d, &mut t);
        if t.broken {
            return 0.0;
        }
        let (k, _, kt, _) = self.dg;
        let dg = 0.5 * k * t.u_dg * t.u_dg + if kt > 0.0 { 0.5 * t.z * t.z / kt } else { 0.0 };
        let f_dg = k * t.u_dg + t.z;
        let e_t = if self.bilateral {
            (-self.dg.3 - (d - self.gap - t.p)).max(0.0)
        } else {
            0.0
        };
        dg + f_dg * t.e + 0.5 * self.k_e * t.e * t.e - f_dg * e_t + 0.5 * kt * e_t * e_t
    }
}

/// One nonlinear elastic contact law as the physics uses it (see [`crate::scenario::Elastic`]).
#[derive(Debug, Clone, PartialEq)]
pub struct ElasticModel {
    /// Its interface.
    pub j: usize,
    /// Its hysteresis damping factor `χ`.
    pub chi: f64,
    /// The law.
    pub law: Elastic,
}

/// Energy ledger of one lane, J.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Ledger {
    /// Kinetic energy now.
    pub kinetic: f64,
    /// Elastic energy stored in springs and end stops now.
    pub spring: f64,
    /// Dissipated by dampers (including end-stop damping and contact separation losses).
    pub damper: f64,
    /// Dissipated by friction and rolling resistance.
    pub friction: f64,
    /// Dissipated by brakes.
    pub brake: f64,
    /// Dissipated by crush elements as permanent crush (plastic work).
    #[serde(default)]
    pub plastic: f64,
    /// Energy at the start.
    pub initial: f64,
}

impl Ledger {
    /// `kinetic + spring + damper + friction + brake + plastic − initial`.
    pub fn balance_error(&self) -> f64 {
        self.kinetic + self.spring + self.damper + self.friction + self.brake + self.plastic - self.initial
    }
    /// Balance error as a fraction of the initial energy (0 when there was none).
    pub fn relative_error(&self) -> f64 {
        if self.initial > 0.0 {
            self.balance_error() / self.initial
        } else {
            0.0
        }
    }
}

/// `lanes` independent states of one model, struct-of-arrays.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Chunk {
    /// Number of lanes.
    pub lanes: usize,
    /// Carriage centre positions, m, `[n_car × lanes]`.
    pub x: Vec<f64>,
    /// Carriage velocities, m/s, `[n_car × lanes]`.
    pub v: Vec<f64>,
    /// Interface deflections (compression positive), m, `[n_if × lanes]`.
    pub delta: Vec<f64>,
    /// Interface forces of the last substep (compression positive), N, `[n_if × lanes]`.
    pub force: Vec<f64>,
    /// Elastic part of the last force, N, `[n_if × lanes]`.
    force_el: Vec<f64>,
    /// Mean of the old and the friction-free new velocity of the last substep, m/s,
    /// `[n_car × lanes]`: what the damper work is charged at (see `substep`).
    v_mid: Vec<f64>,
    /// Current damping coefficients, N·s/m, `[n_if × lanes]`.
    pub c: Vec<f64>,
    /// Damping commands, N·s/m, `[n_if × lanes]`.
    pub c_cmd: Vec<f64>,
    /// Brake application, `[n_car × lanes]`, in [0, 1].
    pub u: Vec<f64>,
    /// Brake commands per train, `[n_trains × lanes]`, in [0, 1].
    pub u_cmd: Vec<f64>,
    /// Dissipated by dampers, J, `[lanes]`.
    pub e_damper: Vec<f64>,
    /// Dissipated by friction / rolling resistance, J, `[lanes]`.
    pub e_friction: Vec<f64>,
    /// Dissipated by brakes, J, `[lanes]`.
    pub e_brake: Vec<f64>,
    /// Initial energy, J, `[lanes]`.
    pub e_initial: Vec<f64>,
    /// Any end stop engaged during the last [`Chunk::advance`] (at any of its substeps), `[lanes]`.
    pub end_stop_now: Vec<bool>,
    /// Permanent crush of each crush element, m, `[n_crush × lanes]`.
    #[serde(default)]
    pub crush_p: Vec<f64>,
    /// Force of each crush element in the last substep, N, `[n_crush × lanes]`.
    #[serde(default)]
    pub crush_f: Vec<f64>,
    /// Work absorbed by crush elements (stored plus plastic), J, `[lanes]` (empty without them).
    #[serde(default)]
    pub e_crush: Vec<f64>,
    /// Closing rate at contact onset of each elastic contact law, m/s (0 while open),
    /// `[n_elastic × lanes]`.
    #[serde(default)]
    pub elastic_onset: Vec<f64>,
    /// State of each absorber path, `[n_absorbers × lanes]`.
    #[serde(default)]
    pub absorber: Vec<AbsorberState>,
}

/// `rows × lanes` values, each finite and within `[lo, hi]`; else why not.
pub(crate) fn check_rows(
    name: &str,
    v: &[f64],
    rows: usize,
    lanes: usize,
    lo: f64,
    hi: f64,
) -> std::result::Result<(), String> {
    if v.len() != rows * lanes {
        return Err(format!("{name} holds {} values, expected {}", v.len(), rows * lanes));
    }
    if let Some(x) = v.iter().find(|x| !(x.is_finite() && **x >= lo && **x <= hi)) {
        return Err(format!("{name} holds {x}, outside [{lo:e}, {hi:e}]"));
    }
    Ok(())
}

/// Largest |velocity| a state may hold, m/s: twice the fastest scenario speed.
pub const MAX_STATE_SPEED: f64 = 2.0 * MAX_SPEED_KMH / 3.6;
/// Largest |position| or |deflection| a state may hold, m.
pub const MAX_STATE_LENGTH: f64 = 1e7;
/// Largest |force| or energy a state may hold, N or J.
pub const MAX_STATE_FORCE: f64 = 1e30;

impl Chunk {
    /// Whether this state can be stepped with `model`: every array's length, and every value
    /// finite and within the physical bounds (damping inside its range, brakes in [0, 1]).
    pub fn check(&self, model: &Model) -> std::result::Result<(), String> {
        let (n, nc, ni, nt) = (self.lanes, model.n_car, model.n_if, model.n_trains);
        let big = MAX_STATE_FORCE;
        check_rows("phys.x", &self.x, nc, n, -MAX_STATE_LENGTH, MAX_STATE_LENGTH)?;
        check_rows("phys.v", &self.v, nc, n, -MAX_STATE_SPEED, MAX_STATE_SPEED)?;
        check_rows("phys.v_mid", &self.v_mid, nc, n, -MAX_STATE_SPEED, MAX_STATE_SPEED)?;
        check_rows("phys.delta", &self.delta, ni, n, -MAX_STATE_LENGTH, MAX_STATE_LENGTH)?;
        check_rows("phys.force", &self.force, ni, n, -big, big)?;
        check_rows("phys.force_el", &self.force_el, ni, n, -big, big)?;
        check_rows("phys.u", &self.u, nc, n, 0.0, 1.0)?;
        check_rows("phys.u_cmd", &self.u_cmd, nt, n, 0.0, 1.0)?;
        for (name, v) in [("phys.c", &self.c), ("phys.c_cmd", &self.c_cmd)] {
            check_rows(name, v, ni, n, 0.0, MAX_COEFF)?;
            for j in 0..ni {
                let (lo, hi) = (model.c_min[j], model.c_max[j]);
                if let Some(c) = v[j * n..(j + 1) * n].iter().find(|&&c| c < lo || c > hi) {
                    return Err(format!(
                        "{name} holds {c} at interface {j}, outside its range [{lo}, {hi}]"
                    ));
                }
            }
        }
        for (name, v) in [
            ("phys.e_damper", &self.e_damper),
            ("phys.e_friction", &self.e_friction),
            ("phys.e_brake", &self.e_brake),
            ("phys.e_initial", &self.e_initial),
        ] {
            check_rows(name, v, 1, n, -big, big)?;
        }
        let nq = model.crush.len();
        check_rows(
            "phys.crush_p",
            &self.crush_p,
            nq,
            n,
            -MAX_STATE_LENGTH,
            MAX_STATE_LENGTH,
        )?;
        check_rows("phys.crush_f", &self.crush_f, nq, n, -big, big)?;
        for (q, cr) in model.crush.iter().enumerate() {
            // A compression-only element never flows in tension nor pulls.
            let (p, f) = (&self.crush_p[q * n..(q + 1) * n], &self.crush_f[q * n..(q + 1) * n]);
            if cr.f_t == 0.0 && p.iter().chain(f).any(|&x| x < 0.0) {
                return Err(format!(
                    "phys.crush_p / phys.crush_f hold a negative value at compression-only crush element {q}"
                ));
            }
        }
        check_rows(
            "phys.elastic_onset",
            &self.elastic_onset,
            model.elastic.len(),
            n,
            0.0,
            MAX_STATE_SPEED,
        )?;
        check_rows(
            "phys.e_crush",
            &self.e_crush,
            usize::from(nq > 0 || !model.absorbers.is_empty()),
            n,
            -big,
            big,
        )?;
        if self.absorber.len() != model.absorbers.len() * n {
            return Err(format!(
                "phys.absorber holds {} states, expected {}",
                self.absorber.len(),
                model.absorbers.len() * n
            ));
        }
        for (i, st) in self.absorber.iter().enumerate() {
            let ab = &model.absorbers[i / n.max(1)];
            let (s, lo) = (ab.dg.3, if ab.bilateral { -ab.dg.3 } else { 0.0 });
            // Each stage within its stroke, and together the path's permanent crush (to rounding).
            let stages_ok = st.crush.iter().enumerate().all(|(q, &c)| match ab.stages.get(q) {
                Some(sm) => (0.0..=sm.stroke).contains(&c),
                None => c == 0.0,
            }) && (st.crush.iter().sum::<f64>() - st.p).abs() <= 1e-12 * (1.0 + st.p);
            let ok = [st.u_dg, st.z, st.p, st.e, st.f, st.work]
                .iter()
                .all(|x| x.is_finite() && x.abs() <= big)
                && (lo..=s).contains(&st.u_dg)
                && st.p >= 0.0
                && st.e >= 0.0
                && stages_ok
                && (ab.bilateral || st.f >= 0.0);
            if !ok {
                return Err(format!(
                    "phys.absorber holds an impossible state at absorber {}: {st:?}",
                    i / n.max(1)
                ));
            }
        }
        if self.end_stop_now.len() != n {
            return Err(format!(
                "phys.end_stop_now holds {} values, expected {n}",
                self.end_stop_now.len()
            ));
        }
        Ok(())
    }

    /// A chunk of `lanes` copies, all at the scenario's initial state.
    pub fn new(model: &Model, lanes: usize) -> Chunk {
        let nc = model.n_car * lanes;
        let ni = model.n_if * lanes;
        let mut ch = Chunk {
            lanes,
            x: vec![0.0; nc],
            v: vec![0.0; nc],
            delta: vec![0.0; ni],
            force: vec![0.0; ni],
            force_el: vec![0.0; ni],
            v_mid: vec![0.0; nc],
            c: vec![0.0; ni],
            c_cmd: vec![0.0; ni],
            u: vec![0.0; nc],
            u_cmd: vec![0.0; model.n_trains * lanes],
            e_damper: vec![0.0; lanes],
            e_friction: vec![0.0; lanes],
            e_brake: vec![0.0; lanes],
            e_initial: vec![0.0; lanes],
            end_stop_now: vec![false; lanes],
            crush_p: vec![0.0; model.crush.len() * lanes],
            crush_f: vec![0.0; model.crush.len() * lanes],
            e_crush: if model.crush.is_empty() && model.absorbers.is_empty() {
                vec![]
            } else {
                vec![0.0; lanes]
            },
            elastic_onset: vec![0.0; model.elastic.len() * lanes],
            absorber: vec![AbsorberState::default(); model.absorbers.len() * lanes],
        };
        let speeds: Vec<f64> = model.scenario.trains.iter().map(|t| t.speed_kmh).collect();
        for l in 0..lanes {
            ch.reset_lane(model, l, &speeds, model.scenario.gap);
        }
        ch
    }

    /// Put lane `l` at rest-length deflections with the given train speeds (km/h) and contact gap
    /// (m), passive damping, brakes released, ledger cleared.
    pub fn reset_lane(&mut self, model: &Model, l: usize, speeds_kmh: &[f64], gap: f64) {
        let nl = self.lanes;
        let mut shift = 0.0;
        // As `Model::speeds_from_trains`, without its buffer: resets inside a step allocate nothing.
        for (i, v0) in model.train_of.iter().map(|&t| speeds_kmh[t] / 3.6).enumerate() {
            if i > 0 && model.is_contact[i - 1] {
                shift += gap;
            }
            self.x[i * nl + l] = model.x0[i] + shift;
            self.v[i * nl + l] = v0;
            self.u[i * nl + l] = 0.0;
        }
        for j in 0..model.n_if {
            let o = j * nl + l;
            self.delta[o] = if model.is_contact[j] { -gap } else { 0.0 };
            self.force[o] = 0.0;
            self.force_el[o] = 0.0;
            self.c[o] = model.c_passive[j];
            self.c_cmd[o] = model.c_passive[j];
        }
        for t in 0..model.n_trains {
            self.u_cmd[t * nl + l] = 0.0;
        }
        self.e_damper[l] = 0.0;
        self.e_friction[l] = 0.0;
        self.e_brake[l] = 0.0;
        self.end_stop_now[l] = false;
        for q in 0..model.crush.len() {
            self.crush_p[q * nl + l] = 0.0;
            self.crush_f[q * nl + l] = 0.0;
        }
        if !self.e_crush.is_empty() {
            self.e_crush[l] = 0.0;
        }
        for q in 0..model.absorbers.len() {
            self.absorber[q * nl + l] = AbsorberState::default();
        }
        for q in 0..model.elastic.len() {
            self.elastic_onset[q * nl + l] = 0.0;
        }
        self.e_initial[l] = self.kinetic(model, l) + self.spring(model, l);
    }

    /// Command the damping of interface `j` in lane `l`, N·s/m; clipped to its range.
    #[inline]
    pub fn set_damping(&mut self, model: &Model, l: usize, j: usize, c: f64) {
        self.c_cmd[j * self.lanes + l] = c.clamp(model.c_min[j], model.c_max[j]);
    }

    /// Command the brake of train `t` in lane `l`; clipped to [0, 1].
    #[inline]
    pub fn set_brake(&mut self, l: usize, t: usize, u: f64) {
        self.u_cmd[t * self.lanes + l] = u.clamp(0.0, 1.0);
    }

    /// Kinetic energy of lane `l`, J.
    pub fn kinetic(&self, model: &Model, l: usize) -> f64 {
        (0..model.n_car)
            .map(|i| 0.5 * model.mass[i] * self.v[i * self.lanes + l].powi(2))
            .sum()
    }

    /// Elastic energy of lane `l`, J.
    pub fn spring(&self, model: &Model, l: usize) -> f64 {
        let springs: f64 = (0..model.n_if)
            .map(|j| elastic_energy(model, j, self.delta[j * self.lanes + l]))
            .sum();
        let springs = springs
            + model
                .elastic
                .iter()
                .map(|el| el.law.energy(self.delta[el.j * self.lanes + l]))
                .sum::<f64>();
        if model.crush.is_empty() && model.absorbers.is_empty() {
            return springs;
        }
        springs + self.crush_stored(model, l)
    }

    /// Elastic energy held by the crush elements of lane `l`, J.
    fn crush_stored(&self, model: &Model, l: usize) -> f64 {
        let nl = self.lanes;
        model
            .crush
            .iter()
            .enumerate()
            .map(|(q, cr)| cr.stored(self.delta[cr.j * nl + l], self.crush_p[q * nl + l]))
            .sum::<f64>()
            + model
                .absorbers
                .iter()
                .enumerate()
                .map(|(q, ab)| ab.stored(self.delta[ab.j * nl + l], &self.absorber[q * nl + l]))
                .sum::<f64>()
    }

    /// The energy ledger of lane `l`.
    pub fn ledger(&self, model: &Model, l: usize) -> Ledger {
        Ledger {
            kinetic: self.kinetic(model, l),
            spring: self.spring(model, l),
            damper: self.e_damper[l],
            friction: self.e_friction[l],
            brake: self.e_brake[l],
            // What the crush elements absorbed and do not hold is dissipated for good.
            plastic: if self.e_crush.is_empty() {
                0.0
            } else {
                self.e_crush[l] - self.crush_stored(model, l)
            },
            initial: self.e_initial[l],
        }
    }

    /// Advance every lane by one substep: [`Self::advance`] by 1.
    pub fn substep(&mut self, model: &Model) {
        self.advance(model, 1);
    }

    /// Advance every lane by `n` substeps (see the module docs); `end_stop_now` then says whether
    /// an end stop was engaged at any of them.
    ///
    /// The loops run row by row (one interface or carriage at a time) over all lanes, branch-free
    /// inside a row so that they vectorise; on x86-64 CPUs with AVX-512F or AVX2 a copy compiled
    /// for them is picked at run time. Every copy does the same IEEE operations in the same order
    /// (no fused multiply-add), so results are bit-identical whichever runs. While no lane of the
    /// chunk has a brake applied or commanded, a copy without the brake lag and the brake's share
    /// of the resistance work (a division per carriage) runs: the same bits, as those terms are
    /// then exactly zero.
    pub fn advance(&mut self, model: &Model, n: usize) {
        // A fold rather than `any`: no early exit, so it vectorises (this runs every call).
        let brakes = self.u.iter().chain(&self.u_cmd).fold(false, |b, &u| b | (u != 0.0));
        self.end_stop_now.fill(false);
        #[cfg(target_arch = "x86_64")]
        {
            if std::arch::is_x86_feature_detected!("avx512f") {
                // SAFETY: the CPU supports AVX-512F, checked just above.
                unsafe { self.advance_avx512(model, n, brakes) };
                return;
            }
            if std::arch::is_x86_feature_detected!("avx2") {
                // SAFETY: the CPU supports AVX2, checked just above.
                unsafe { self.advance_avx2(model, n, brakes) };
                return;
            }
        }
        self.advance_impl(model, n, brakes);
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    unsafe fn advance_avx2(&mut self, model: &Model, n: usize, brakes: bool) {
        self.advance_impl(model, n, brakes);
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx512f")]
    unsafe fn advance_avx512(&mut self, model: &Model, n: usize, brakes: bool) {
        self.advance_impl(model, n, brakes);
    }

    #[inline(always)]
    fn advance_impl(&mut self, model: &Model, n: usize, brakes: bool) {
        for _ in 0..n {
            if brakes {
                self.substep_impl::<true>(model);
            } else {
                self.substep_impl::<false>(model);
            }
        }
    }

    #[inline(always)]
    fn substep_impl<const BRAKES: bool>(&mut self, model: &Model) {
        let nl = self.lanes;
        let h = model.h;
        let Chunk {
            x,
            v,
            delta,
            force,
            force_el,
            v_mid,
            c,
            c_cmd,
            u,
            u_cmd,
            e_damper,
            e_friction,
            e_brake,
            end_stop_now,
            crush_p,
            crush_f,
            e_crush,
            elastic_onset,
            absorber,
            ..
        } = self;
        let (n_car, n_if) = (model.n_car, model.n_if);
        let v_rows = &mut v[..n_car * nl];
        let e_damper = &mut e_damper[..nl];
        let e_friction = &mut e_friction[..nl];
        let e_brake = &mut e_brake[..nl];
        let end_stop_now = &mut end_stop_now[..nl];

        // 1. Lags.
        // A passive element's command is its damping, so its lag would add exactly 0: skipped.
        for &j in &model.semi {
            let a = model.c_alpha[j];
            let row = j * nl..(j + 1) * nl;
            for (c, &cmd) in c[row.clone()].iter_mut().zip(&c_cmd[row]) {
                *c += a * (cmd - *c);
            }
        }
        if BRAKES {
            for ((u, &a), &t) in u
                .chunks_exact_mut(nl)
                .zip(&model.brake_alpha[..n_car])
                .zip(&model.train_of[..n_car])
            {
                for (u, &cmd) in u.iter_mut().zip(&u_cmd[t * nl..(t + 1) * nl]) {
                    *u += a * (cmd - *u);
                }
            }
        }

        // 2. Interface forces from the old velocities (end-stop flags accumulate over `advance`).
        for j in 0..n_if {
            let (k, s, ks, cs) = (model.k[j], model.stroke[j], model.k_stop[j], model.c_stop[j]);
            let row = j * nl..(j + 1) * nl;
            let vl = &v_rows[row.clone()];
            // The barrier's "velocity" row is never read (see `forces_row`); any row will do.
            let vr = if model.is_barrier[j] {
                vl
            } else {
                &v_rows[(j + 1) * nl..(j + 2) * nl]
            };
            let rows = (vl, vr, &delta[row.clone()], &c[row.clone()]);
            let outs = (&mut force[row.clone()], &mut force_el[row], &mut *end_stop_now);
            match (model.is_contact[j], model.is_barrier[j]) {
                (false, false) => forces_row::<false, false>(k, s, ks, cs, rows, outs),
                (false, true) => forces_row::<false, true>(k, s, ks, cs, rows, outs),
                (true, false) => forces_row::<true, false>(k, s, ks, cs, rows, outs),
                (true, true) => forces_row::<true, true>(k, s, ks, cs, rows, outs),
            }
        }

        // Crush elements, in parallel with their interface's spring, damper and end stop.
        for (q, cr) in model.crush.iter().enumerate() {
            let (row, qr) = (cr.j * nl..(cr.j + 1) * nl, q * nl..(q + 1) * nl);
            let lanes = delta[row.clone()]
                .iter()
                .zip(&mut force[row.clone()])
                .zip(&mut force_el[row])
                .zip(crush_p[qr.clone()].iter_mut().zip(&mut crush_f[qr]));
            if cr.f_t > 0.0 {
                for (((&d, f), fel), (p, fc)) in lanes {
                    let (fq, pq) = bilateral_crush_force(cr, d, *p);
                    *p = pq;
                    *fc = fq;
                    *f += fq;
                    *fel += fq;
                }
                continue;
            }
            for (((&d, f), fel), (p, fc)) in lanes {
                let (fq, pq) = crush_force(cr, d, *p);
                *p = pq;
                *fc = fq;
                *f += fq;
                // Counted as the element's own work below, not as damper work.
                *fel += fq;
            }
        }

        // Absorber paths, in parallel: their work is counted as the crush elements' below.
        for (q, ab) in model.absorbers.iter().enumerate() {
            let row = ab.j * nl..(ab.j + 1) * nl;
            for ((&d, (f, fel)), st) in delta[row.clone()]
                .iter()
                .zip(force[row.clone()].iter_mut().zip(&mut force_el[row]))
                .zip(&mut absorber[q * nl..(q + 1) * nl])
            {
                let fa = ab.force(d, st);
                st.f = fa;
                *f += fa;
                *fel += fa;
            }
        }

        // Nonlinear elastic contact laws, in parallel (compression only): the elastic part is
        // spring energy, the hysteresis part damper work.
        for (q, el) in model.elastic.iter().enumerate() {
            let j = el.j;
            for l in 0..nl {
                let o = j * nl + l;
                let rate = v_rows[o] - if model.is_barrier[j] { 0.0 } else { v_rows[o + nl] };
                let onset = &mut elastic_onset[q * nl + l];
                let (fq, fe) = elastic_force(el, delta[o], rate, onset);
                force[o] += fq;
                force_el[o] += fe;
            }
        }

        // 3. Velocity update with the stick-slip projection, carriage by carriage; in the same
        // pass over the lanes, with the new velocities: 4. the deflection and the damper work of
        // the interface behind the carriage (both its carriages are then done) and the
        // carriage's position. Per lane these are the operations of the separate passes in the
        // same order (damper work in interface order), so the same bits; only the rows are not
        // loaded again.
        for i in 0..n_car {
            let p = CarriageRow {
                h,
                m_inv: model.inv_mass[i],
                m: model.mass[i],
                rs0: model.r_static[i],
                rk0: model.r_kin[i],
                db: model.davis_b[i],
                dc: model.davis_c[i],
                bmax: model.brake_max[i],
            };
            let (v_done, v_rest) = v_rows.split_at_mut(i * nl);
            let (vm_done, vm_rest) = v_mid.split_at_mut(i * nl);
            // Interface i - 1 pushes from behind, interface i from ahead (when they exist).
            let b = if i > 0 { (i - 1) * nl..i * nl } else { 0..0 };
            let rows = CarriageRows {
                v: &mut v_rest[..nl],
                v_mid: &mut vm_rest[..nl],
                u: &u[i * nl..(i + 1) * nl],
                x: &mut x[i * nl..(i + 1) * nl],
                behind: &force[b.clone()],
                ahead: if i < n_if {
                    &force[i * nl..(i + 1) * nl]
                } else {
                    &force[..0]
                },
                e_brake: &mut *e_brake,
                e_friction: &mut *e_friction,
                v_behind: &v_done[b.clone()],
                v_mid_behind: &vm_done[b.clone()],
                force_el_behind: &force_el[b.clone()],
                delta_behind: &mut delta[b],
                e_damper: &mut *e_damper,
            };
            match (i > 0, i < n_if) {
                (true, true) => velocity_row_for::<BRAKES, true, true>(&p, rows),
                (false, true) => velocity_row_for::<BRAKES, false, true>(&p, rows),
                (true, false) => velocity_row_for::<BRAKES, true, false>(&p, rows),
                (false, false) => velocity_row_for::<BRAKES, false, false>(&p, rows),
            }
        }
        // 4. for the barrier's interface (the last one), after all the others.
        for j in (0..n_if).filter(|&j| model.is_barrier[j]) {
            let row = j * nl..(j + 1) * nl;
            let vl = &v_rows[row.clone()];
            let ml = &v_mid[row.clone()];
            let (d, f, fel) = (&mut delta[row.clone()], &force[row.clone()], &force_el[row]);
            for (((((d, &vl), &ml), &f), &fel), ed) in
                d.iter_mut().zip(vl).zip(ml).zip(f).zip(fel).zip(e_damper.iter_mut())
            {
                *d += h * (vl - 0.0);
                *ed += (f - fel) * (h * (ml - 0.0));
            }
        }
        // Work on the crush elements, charged at the same velocities as the damper work.
        for (q, cr) in model.crush.iter().enumerate() {
            let j = cr.j;
            let ml = &v_mid[j * nl..(j + 1) * nl];
            let fq = &crush_f[q * nl..(q + 1) * nl];
            for (l, (&f, &ml)) in fq.iter().zip(ml).enumerate() {
                let mr = if model.is_barrier[j] {
                    0.0
                } else {
                    v_mid[(j + 1) * nl + l]
                };
                e_crush[l] += f * (h * (ml - mr));
            }
        }
        for (q, ab) in model.absorbers.iter().enumerate() {
            let j = ab.j;
            for l in 0..nl {
                let mr = if model.is_barrier[j] {
                    0.0
                } else {
                    v_mid[(j + 1) * nl + l]
                };
                let st = &mut absorber[q * nl + l];
                let w = st.f * (h * (v_mid[j * nl + l] - mr));
                st.work += w;
                e_crush[l] += w;
            }
        }
    }
}

/// Force (N) and new permanent crush (m) of a crush element at deflection `d` with permanent
/// crush `p`: elastic at `k_u` below the loading curve, flowing along it above.
#[inline(always)]
pub fn crush_force(cr: &CrushModel, d: f64, p: f64) -> (f64, f64) {
    let fc = Crush::force_at(&cr.curve, d);
    let trial = cr.k_u * (d - p);
    if trial > fc {
        (fc, d - fc / cr.k_u)
    } else {
        (trial.max(0.0), p)
    }
}

/// Force (N) and new permanent crush (m) of a bilateral crush element (`f_t > 0`): elastic at
/// `k_u` between the tension yield `−f_t` and the compression cap, the loading curve at the
/// elastic deflection measured from any net tensile set, `F_c(δ − min(p, 0))`; flowing beyond.
#[inline(always)]
pub fn bilateral_crush_force(cr: &CrushModel, d: f64, p: f64) -> (f64, f64) {
    let fc = Crush::force_at(&cr.curve, d - p.min(0.0));
    let trial = cr.k_u * (d - p);
    if trial > fc {
        (fc, d - fc / cr.k_u)
    } else if trial < -cr.f_t {
        (-cr.f_t, d + cr.f_t / cr.k_u)
    } else {
        (trial, p)
    }
}

/// Force and elastic force (N) of a nonlinear elastic contact law at deflection `d` and closing
/// rate `rate`; `onset` holds the closing rate when the contact began (0 while open).
#[inline(always)]
pub fn elastic_force(el: &ElasticModel, d: f64, rate: f64, onset: &mut f64) -> (f64, f64) {
    if d <= 0.0 {
        *onset = 0.0;
        return (0.0, 0.0);
    }
    if *onset == 0.0 {
        *onset = rate.clamp(MIN_ONSET_RATE, MAX_STATE_SPEED);
    }
    let fe = el.law.force(d);
    let f = if el.chi == 0.0 {
        fe
    } else {
        (fe * (1.0 + el.chi * rate / *onset)).max(0.0)
    };
    (f, fe)
}

/// Per-carriage constants of one row of the velocity update.
struct CarriageRow {
    h: f64,
    m_inv: f64,
    m: f64,
    rs0: f64,
    rk0: f64,
    db: f64,
    dc: f64,
    bmax: f64,
}

/// Interface forces of one interface row over all lanes: [`interface_force`] written branch-free
/// (selects instead of jumps) with the element's kind fixed at compile time. Same operations in
/// the same order, so the same bits.
#[inline(always)]
#[allow(clippy::type_complexity)]
fn forces_row<const CONTACT: bool, const BARRIER: bool>(
    k: f64,
    s: f64,
    ks: f64,
    cs: f64,
    (vl, vr, delta, c): (&[f64], &[f64], &[f64], &[f64]),
    (force, force_el, stop_now): (&mut [f64], &mut [f64], &mut [bool]),
) {
    let ins = vl.iter().zip(vr).zip(delta).zip(c);
    for ((((&vl, &vr), &d), &c), ((f_out, fel_out), stop_out)) in
        ins.zip(force.iter_mut().zip(force_el.iter_mut()).zip(stop_now.iter_mut()))
    {
        let rate = if BARRIER { vl - 0.0 } else { vl - vr };
        let kd = k * d;
        let f0 = kd + c * rate;
        let over_c = d > s;
        let over_t = !CONTACT && d < -s;
        let stop = over_c | over_t;
        let e = if over_c { ks * (d - s) } else { ks * (d + s) };
        let mut fel = if stop { kd + e } else { kd };
        let mut f = if stop { f0 + (e + cs * rate) } else { f0 };
        if CONTACT {
            // Open gap: nothing at all; closed: compression only.
            let open = d <= 0.0;
            f = if open || f < 0.0 { 0.0 } else { f };
            fel = if open { 0.0 } else { fel };
        }
        *f_out = f;
        *fel_out = fel;
        *stop_out |= stop;
    }
}

/// The rows one carriage's pass reads and writes: its own (velocity, mean velocity, brake
/// application, position), the force rows of the interfaces behind and ahead (empty where there
/// is none), the lanes' resistance work, and what the interface behind needs once the carriage
/// has its new velocity (the carriage behind's new and mean velocities, the elastic force, the
/// deflection, the damper work; empty for the first carriage).
struct CarriageRows<'a> {
    v: &'a mut [f64],
    v_mid: &'a mut [f64],
    u: &'a [f64],
    x: &'a mut [f64],
    behind: &'a [f64],
    ahead: &'a [f64],
    e_brake: &'a mut [f64],
    e_friction: &'a mut [f64],
    v_behind: &'a [f64],
    v_mid_behind: &'a [f64],
    force_el_behind: &'a [f64],
    delta_behind: &'a mut [f64],
    e_damper: &'a mut [f64],
}

/// [`velocity_row`] with the Davis terms compiled in only where the carriage has them: without
/// them they would add exactly 0 (to a sum that is never −0).
#[inline(always)]
fn velocity_row_for<const BRAKES: bool, const BEHIND: bool, const AHEAD: bool>(p: &CarriageRow, rows: CarriageRows) {
    if p.db != 0.0 || p.dc != 0.0 {
        velocity_row::<BRAKES, true, BEHIND, AHEAD>(p, rows);
    } else {
        velocity_row::<BRAKES, false, BEHIND, AHEAD>(p, rows);
    }
}

/// Velocity update of one carriage row over all lanes: [`project`] and the resistance work,
/// branch-free; then, with `BEHIND`, the deflection and damper work of the interface behind, and
/// the position. The const flags say which interfaces exist (a missing one contributes nothing).
#[inline(always)]
fn velocity_row<const BRAKES: bool, const DAVIS: bool, const BEHIND: bool, const AHEAD: bool>(
    p: &CarriageRow,
    r: CarriageRows,
) {
    let CarriageRow {
        h,
        m_inv,
        m,
        rs0,
        rk0,
        db,
        dc,
        bmax,
    } = *p;
    // The rows as separate references, each its own function argument: only those are known
    // not to overlap (which the loop needs to vectorise), fields of a struct are not.
    velocity_lanes::<BRAKES, DAVIS, BEHIND, AHEAD>(
        (h, m_inv, m, rs0, rk0, db, dc, bmax),
        r.v,
        r.v_mid,
        r.u,
        r.x,
        r.behind,
        r.ahead,
        r.e_brake,
        r.e_friction,
        r.v_behind,
        r.v_mid_behind,
        r.force_el_behind,
        r.delta_behind,
        r.e_damper,
    );
}

/// The lane loop of [`velocity_row`].
#[inline(always)]
#[allow(clippy::too_many_arguments, clippy::type_complexity)]
fn velocity_lanes<const BRAKES: bool, const DAVIS: bool, const BEHIND: bool, const AHEAD: bool>(
    (h, m_inv, m, rs0, rk0, db, dc, bmax): (f64, f64, f64, f64, f64, f64, f64, f64),
    v: &mut [f64],
    v_mid: &mut [f64],
    u: &[f64],
    x: &mut [f64],
    behind: &[f64],
    ahead: &[f64],
    e_brake: &mut [f64],
    e_friction: &mut [f64],
    v_behind: &[f64],
    v_mid_behind: &[f64],
    force_el_behind: &[f64],
    delta_behind: &mut [f64],
    e_damper: &mut [f64],
) {
    let n = v.len();
    // Every row this pass touches holds `n` lanes: the bounds checks below then go away.
    assert!(v_mid.len() == n && u.len() == n && x.len() == n);
    assert!(e_brake.len() == n && e_friction.len() == n && e_damper.len() == n);
    if BEHIND {
        assert!(behind.len() == n && v_behind.len() == n && v_mid_behind.len() == n);
        assert!(force_el_behind.len() == n && delta_behind.len() == n);
    }
    if AHEAD {
        assert!(ahead.len() == n);
    }
    for l in 0..n {
        let mut f = 0.0;
        if BEHIND {
            f += behind[l];
        }
        if AHEAD {
            f -= ahead[l];
        }
        let v0 = v[l];
        let r_davis = if DAVIS { rk0 + db * v0.abs() + dc * v0 * v0 } else { rk0 };
        let (r_kin, r_static, fb) = if BRAKES {
            let fb = u[l] * bmax;
            (r_davis + fb, rs0 + fb, fb)
        } else {
            // No brake anywhere in the chunk: fb = 0 adds nothing (the sums are never −0).
            (r_davis, rs0, 0.0)
        };
        let vs = v0 + h * f * m_inv;
        // `h · r · m⁻¹` once per lane (once per row when the resistance is a row constant).
        let vn = project_scaled(v0, vs, f, h * r_kin * m_inv, h * r_static * m_inv, r_static);
        // Resistance only shrinks |v*| (never through zero), so the kinetic energy it takes,
        // ½m(v*² − v'²), is its work, ≥ 0. With the damper work charged at the mean of v and v*
        // (step 4) this is exactly the scheme's own kinetic-energy change.
        let w = 0.5 * m * (vs * vs - vn * vn);
        if BRAKES {
            let share = if r_kin > 0.0 { fb / r_kin } else { 0.0 };
            e_brake[l] += share * w;
            e_friction[l] += (1.0 - share) * w;
        } else {
            // share = 0: the brake's part is +0 and the friction's 1.0 · w = w, bit for bit.
            e_friction[l] += w;
        }
        let vm = 0.5 * (v0 + vs);
        v_mid[l] = vm;
        v[l] = vn;
        if BEHIND {
            // 4. The interface behind: its left carriage's new velocity is already in.
            delta_behind[l] += h * (v_behind[l] - vn);
            e_damper[l] += (behind[l] - force_el_behind[l]) * (h * (v_mid_behind[l] - vm));
        }
        x[l] += h * vn;
    }
}

/// Force of one interface element (compression positive), its elastic part, and whether an end
/// stop is engaged.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
pub fn interface_force(contact: bool, k: f64, c: f64, s: f64, ks: f64, cs: f64, d: f64, rate: f64) -> (f64, f64, bool) {
    if contact && d <= 0.0 {
        return (0.0, 0.0, false);
    }
    let mut fel = k * d;
    let mut f = fel + c * rate;
    let mut stop = false;
    if d > s {
        let e = ks * (d - s);
        fel += e;
        f += e + cs * rate;
        stop = true;
    } else if !contact && d < -s {
        let e = ks * (d + s);
        fel += e;
        f += e + cs * rate;
        stop = true;
    }
    if contact && f < 0.0 {
        f = 0.0;
    }
    (f, fel, stop)
}

/// Elastic energy of interface `j` at deflection `d`, J.
pub fn elastic_energy(model: &Model, j: usize, d: f64) -> f64 {
    let (k, s, ks) = (model.k[j], model.stroke[j], model.k_stop[j]);
    if model.is_contact[j] {
        if d <= 0.0 {
            return 0.0;
        }
        let over = (d - s).max(0.0);
        0.5 * k * d * d + 0.5 * ks * over * over
    } else {
        let over = (d.abs() - s).max(0.0);
        0.5 * k * d * d + 0.5 * ks * over * over
    }
}

/// Velocity-level stick-slip projection of one carriage over one substep.
///
/// `v`: velocity now; `f`: net applied (non-resistive) force; `r_static`: static capacity;
/// `r_kin`: kinetic resistance magnitude. Returns the new velocity. Resistance only ever reduces
/// `|v*|` (the friction-free velocity) and never carries the carriage through zero; the applied
/// force may (a rebound), in which case the carriage passes through rest and the static test on
/// what remains, `|v*| ≤ h·r_static/m`, decides whether it sticks there.
#[inline(always)]
pub fn project(v: f64, f: f64, h: f64, m_inv: f64, r_static: f64, r_kin: f64) -> f64 {
    project_scaled(
        v,
        v + h * f * m_inv,
        f,
        h * r_kin * m_inv,
        h * r_static * m_inv,
        r_static,
    )
}

/// [`project`] given the friction-free velocity `vs = v + h·f·m⁻¹` and the velocity changes the
/// kinetic resistance and the static capacity can make within the step, `dk = h·r_kin·m⁻¹` and
/// `ds = h·r_static·m⁻¹`. The same bits: the direction `dir` is ±1, so `dir·dk` is exactly the
/// `dir·h·r_kin·m⁻¹` of the step's definition (rounding is symmetric in sign).
#[inline(always)]
fn project_scaled(v: f64, vs: f64, f: f64, dk: f64, ds: f64, r_static: f64) -> f64 {
    // Written with selects rather than early returns so that the row loop in `velocity_row`,
    // which calls it, stays branch-free and vectorises.
    let at_rest = v == 0.0;
    // The applied force alone brings a moving carriage to (or through) zero within the step: it
    // passes through rest, where the static test decides; resistance then acts against the new
    // direction, and still never carries it back through zero.
    let crossed = !at_rest && vs * v <= 0.0;
    // The direction resistance acts against: the sign of f at rest, of v* after a crossing, of v
    // otherwise (`copysign` is `signum` for every non-NaN value, ±0 included, and cheaper).
    let dir = 1.0f64.copysign(if at_rest {
        f
    } else if crossed {
        vs
    } else {
        v
    });
    let vk = vs - dir * dk;
    let vk = if vk * dir > 0.0 { vk } else { 0.0 };
    let stuck = (at_rest && f.abs() <= r_static) || (crossed && vs.abs() <= ds);
    if stuck {
        0.0
    } else {
        vk
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::presets::preset;
    use crate::scenario::{Carriage, Interface, Resistance, Scenario, Train};

    fn one_carriage(mu_s: f64, mu_k: f64, speed_kmh: f64) -> (Model, Chunk) {
        let sc = Scenario {
            name: "one".into(),
            description: String::new(),
            trains: vec![Train {
                carriages: vec![Carriage {
                    mass: 1000.0,
                    length: 10.0,
                    brake_force: 0.0,
                    brake_lag: 0.0,
                }],
                coupler: Interface::default(),
                speed_kmh,
                vehicles: vec![],
            }],
            contact: Interface::default(),
            barrier: None,
            resistance: Resistance {
                mu_s,
                mu_k,
                ..Default::default()
            },
            adhesion: 0.15,
            g: 10.0,
            substep: 1e-3,
            gap: 0.0,
        };
        let m = Model::new(&ValidScenario::new(sc).unwrap());
        let ch = Chunk::new(&m, 1);
        (m, ch)
    }

    #[test]
    fn stays_stuck_below_static_capacity() {
        // Static capacity 0.15 * 1000 * 10 = 1500 N.
        for f in [0.0, 500.0, -1499.0, 1500.0] {
            assert_eq!(project(0.0, f, 1e-3, 1e-3, 1500.0, 500.0), 0.0, "f = {f}");
        }
    }

    #[test]
    fn breaks_away_above_static_capacity() {
        let v = project(0.0, 1600.0, 1e-3, 1e-3, 1500.0, 500.0);
        // Net (1600 - 500) N over 1 ms on 1000 kg.
        assert!((v - 1.1e-3).abs() < 1e-15, "{v}");
        let v = project(0.0, -1600.0, 1e-3, 1e-3, 1500.0, 500.0);
        assert!((v + 1.1e-3).abs() < 1e-15, "{v}");
    }

    #[test]
    fn never_reverses_within_a_step() {
        // Tiny forward speed, kinetic friction would carry it well past zero: it stops at zero.
        assert_eq!(project(1e-5, 0.0, 1e-3, 1e-3, 1500.0, 500.0), 0.0);
        assert_eq!(project(-1e-5, 0.0, 1e-3, 1e-3, 1500.0, 500.0), 0.0);
        // A large reverse applied force carries it through rest: v* = 1e-3 - 1 = -0.999 m/s, then
        // kinetic friction (500 N for 1 ms on 1000 kg, 5e-4 m/s) acts against the new direction.
        let v = project(1e-3, -1e6, 1e-3, 1e-3, 1500.0, 500.0);
        assert!((v - (-0.999 + 5e-4)).abs() < 1e-12, "{v}");
        // ... unless what is left after reaching rest is within the static capacity: it sticks.
        assert_eq!(project(1e-3, -2000.0, 1e-3, 1e-3, 1500.0, 500.0), 0.0);
        // Without resistance the applied force passes straight through: momentum is conserved.
        assert_eq!(project(1e-3, -1e6, 1e-3, 1e-3, 0.0, 0.0), 1e-3 - 1.0);
    }

    #[test]
    fn slides_down_at_mu_k_g_and_sticks() {
        let (m, mut ch) = one_carriage(0.15, 0.05, 36.0); // 10 m/s, mu_k g = 0.5 m/s^2
        ch.advance(&m, 1000);
        let v = ch.v[0];
        assert!((v - (10.0 - 0.5)).abs() < 1e-9, "v after 1 s = {v}");
        ch.advance(&m, 19_500); // 20.5 s in total: rest at 20 s
        assert_eq!(ch.v[0], 0.0);
        let x_rest = ch.x[0];
        ch.advance(&m, 1000);
        assert_eq!(ch.x[0], x_rest, "stays at rest");
        // Distance 10^2 / (2 * 0.5) = 100 m from the start position -5 m, within O(h).
        assert!((x_rest - (-5.0 + 100.0)).abs() < 0.02, "{x_rest}");
        let led = ch.ledger(&m, 0);
        assert!(led.relative_error().abs() < 1e-3, "{led:?}");
        assert_eq!(led.kinetic, 0.0);
    }

    #[test]
    fn contact_never_pulls_and_end_stop_engages() {
        // Separating contact: force clipped to zero, never negative.
        let (f, _, _) = interface_force(true, 1e6, 1e6, 1.0, 1e8, 1e6, 0.1, -10.0);
        assert_eq!(f, 0.0);
        // Open gap: nothing at all.
        assert_eq!(
            interface_force(true, 1e6, 1e6, 1.0, 1e8, 1e6, -0.1, 5.0),
            (0.0, 0.0, false)
        );
        // Beyond the stroke: the end stop adds k_stop (d - s).
        let (f, fel, stop) = interface_force(true, 0.0, 0.0, 1.0, 1e8, 0.0, 1.01, 0.0);
        assert!(stop && (f - 1e6).abs() < 1e-3 && (fel - 1e6).abs() < 1e-3);
        // Couplers are bilateral, with an end stop in tension too.
        let (f, _, stop) = interface_force(false, 0.0, 0.0, 0.2, 1e8, 0.0, -0.21, 0.0);
        assert!(stop && (f + 1e6).abs() < 1e-3);
    }

    #[test]
    fn contact_force_is_never_negative_over_a_rebound() {
        let mut sc = preset("seed-1v1-frictionless").unwrap().into_inner();
        sc.contact.stiffness = 5e6;
        sc.contact.damping = 2e4;
        let m = Model::new(&ValidScenario::new(sc).unwrap());
        let mut ch = Chunk::new(&m, 1);
        let mut separated = false;
        for _ in 0..5000 {
            ch.substep(&m);
            assert!(ch.force[0] >= 0.0);
            separated |= ch.delta[0] < 0.0;
        }
        assert!(
            separated,
            "a stiff, lightly damped contact lets the trains rebound apart"
        );
        // Momentum conserved without friction.
        let p: f64 = (0..2).map(|i| m.mass[i] * ch.v[i]).sum();
        let p0 = 80_000.0 * 50.0 / 3.6;
        assert!((p - p0).abs() < 1e-6 * p0);
        assert!(ch.ledger(&m, 0).relative_error().abs() < 5e-3);
    }

    #[test]
    fn end_stop_engages_when_stroke_is_exhausted() {
        let mut sc = preset("default-2v2").unwrap().into_inner();
        sc.contact.semi_active = None;
        sc.contact.damping = 2e4; // far too soft: the 1 m stroke runs out
        let m = Model::new(&ValidScenario::new(sc).unwrap());
        let mut ch = Chunk::new(&m, 1);
        let mut hit = false;
        for _ in 0..3000 {
            ch.substep(&m);
            hit |= ch.end_stop_now[0];
        }
        assert!(hit);
    }

    #[test]
    fn lanes_are_independent_and_identical() {
        let m = Model::new(&preset("seed-2v2").unwrap());
        let mut one = Chunk::new(&m, 1);
        let mut many = Chunk::new(&m, 5);
        one.advance(&m, 3000);
        many.advance(&m, 3000);
        for l in 0..5 {
            for i in 0..m.n_car {
                assert_eq!(one.v[i], many.v[i * 5 + l]);
            }
        }
    }

    /// Every compiled copy of the substep this CPU can run gives the baseline copy's bits, with
    /// and without brakes, on a chunk whose lanes start at different speeds and take different
    /// damping commands.
    #[test]
    fn every_compiled_copy_of_advance_gives_the_same_bits() {
        let m = Model::new(&preset("realistic").unwrap());
        let lanes = 21;
        let mut base = Chunk::new(&m, lanes);
        for l in 0..lanes {
            base.reset_lane(&m, l, &[20.0 + 3.0 * l as f64, 0.0], 0.1 * l as f64);
            for (k, &j) in m.semi.iter().enumerate() {
                let t = ((l + k) % 5) as f64 / 4.0;
                base.set_damping(&m, l, j, m.c_min[j] + t * (m.c_max[j] - m.c_min[j]));
            }
        }
        type Advance = fn(&mut Chunk, &Model, usize, bool);
        let mut copies: Vec<(&str, Advance)> = vec![];
        #[cfg(target_arch = "x86_64")]
        {
            if std::arch::is_x86_feature_detected!("avx2") {
                // SAFETY: only run where the CPU has AVX2.
                copies.push(("avx2", |c, m, n, b| unsafe { c.advance_avx2(m, n, b) }));
            }
            if std::arch::is_x86_feature_detected!("avx512f") {
                // SAFETY: only run where the CPU has AVX-512F.
                copies.push(("avx512", |c, m, n, b| unsafe { c.advance_avx512(m, n, b) }));
            }
        }
        let mut others: Vec<Chunk> = copies.iter().map(|_| base.clone()).collect();
        for round in 0..40 {
            // Brakes on every lane of train 0 halfway through: the braked copy takes over.
            let brakes = round >= 20;
            if round == 20 {
                for c in std::iter::once(&mut base).chain(&mut others) {
                    for l in 0..lanes {
                        c.set_brake(l, 0, 1.0);
                    }
                }
            }
            base.advance_impl(&m, 50, brakes);
            for ((label, advance), c) in copies.iter().zip(&mut others) {
                advance(c, &m, 50, brakes);
                assert_eq!(*c, base, "{label} copy, round {round}");
            }
        }
        assert!(base.x.iter().all(|x| x.is_finite()));
    }
}
