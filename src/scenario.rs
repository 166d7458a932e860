//! Scenario structure: trains of carriages, interface elements, resistance, brakes, initial
//! conditions and the substep. Parsed from TOML (or any `toml::Value`, which is how Python dicts
//! arrive), validated field by field, and checked for the explicit scheme's stability limit.
//!
//! Track coordinate `x` points in the striking train's direction of travel. `trains[0]` is the
//! striking train, its carriages listed rear to front; every later train stands ahead of it, also
//! listed rear to front. Carriage index `i` counts over all trains in that order, so carriage 0 is
//! the rearmost carriage of the striking train.

use nalgebra::{DMatrix, SymmetricEigen};
use serde::{Deserialize, Serialize};

use crate::error::{num, Domain, Error, Result};

/// Largest number of carriages in one train.
pub const MAX_CARRIAGES_PER_TRAIN: usize = 32;
/// Largest number of trains in one scenario.
pub const MAX_TRAINS: usize = 8;

fn d_g() -> f64 {
    9.81
}
fn d_substep() -> f64 {
    1e-3
}
fn d_mu_s() -> f64 {
    0.15
}
fn d_mu_k() -> f64 {
    0.05
}
fn d_adhesion() -> f64 {
    0.15
}
fn d_length() -> f64 {
    25.0
}
fn d_brake_lag() -> f64 {
    1.0
}
fn d_stop_k() -> f64 {
    1e8
}
fn d_stop_c() -> f64 {
    1e6
}
fn d_semi_lag() -> f64 {
    0.02
}
fn is_zero(x: &f64) -> bool {
    *x == 0.0
}

/// One carriage (a lumped mass).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Carriage {
    /// Mass, kg (> 0). No default.
    pub mass: f64,
    /// Length, m (> 0). Default 25. Only used for positions and drawing.
    #[serde(default = "d_length")]
    pub length: f64,
    /// Brake force at full application `u = 1`, N (≥ 0). Default 0 (no brake). The force
    /// actually available is further limited by adhesion, `adhesion·m·g`.
    #[serde(default)]
    pub brake_force: f64,
    /// Brake build-up time constant (first-order lag), s (≥ 0). Default 1.
    #[serde(default = "d_brake_lag")]
    pub brake_lag: f64,
}

/// Semi-active damper range of an interface element.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SemiActive {
    /// Lowest damping coefficient, N·s/m (> 0).
    pub c_min: f64,
    /// Highest damping coefficient, N·s/m (≥ `c_min`).
    pub c_max: f64,
    /// Time constant of the first-order lag between command and damping, s (≥ 0). Default 0.02.
    #[serde(default = "d_semi_lag")]
    pub lag: f64,
}

/// An interface element: a coupler inside a train (bilateral) or the contact between two trains
/// or against the barrier (unilateral: compression only).
///
/// Force inside the stroke `|δ| ≤ s`: `k·δ + c·δ̇`. Beyond it the element goes solid and adds
/// `k_stop·(δ ∓ s) + c_stop·δ̇`. A contact transmits no force while its gap is open and never pulls.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Interface {
    /// Spring stiffness `k`, N/m (≥ 0). Default 0.
    #[serde(default)]
    pub stiffness: f64,
    /// Damping coefficient `c`, N·s/m (≥ 0). Default 0. For a semi-active element this is the
    /// passive setting the damper starts at, inside `[c_min, c_max]`.
    #[serde(default)]
    pub damping: f64,
    /// Stroke `s` before the end stop, m (> 0). Omitted: unlimited, no end stop.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub stroke: Option<f64>,
    /// End-stop stiffness `k_stop`, N/m (≥ 0). Default 1e8.
    #[serde(default = "d_stop_k")]
    pub end_stop_stiffness: f64,
    /// End-stop damping `c_stop`, N·s/m (≥ 0). Default 1e6.
    #[serde(default = "d_stop_c")]
    pub end_stop_damping: f64,
    /// Semi-active range; omitted: passive damper.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub semi_active: Option<SemiActive>,
    /// A crush element (energy absorber) in parallel with the spring and damper; omitted: none.
    /// Its maximum crush is the stroke: beyond it the end stop acts.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub crush: Option<Crush>,
    /// A nonlinear elastic contact law (Hertz / Hunt–Crossley / Lankarani–Nikravesh, or a
    /// tabulated elastic curve) in parallel with the rest; omitted: none.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub elastic: Option<Elastic>,
    /// An absorber stack: energy-absorbing paths in parallel with the rest, each engaging after
    /// its own gap (see [`Absorber`]); at most [`MAX_ABSORBERS`]. Default none.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub absorbers: Vec<Absorber>,
}

impl Default for Interface {
    fn default() -> Self {
        Interface {
            stiffness: 0.0,
            damping: 0.0,
            stroke: None,
            end_stop_stiffness: d_stop_k(),
            end_stop_damping: d_stop_c(),
            semi_active: None,
            crush: None,
            elastic: None,
            absorbers: vec![],
        }
    }
}

/// Most absorber paths at one interface.
pub const MAX_ABSORBERS: usize = 8;

/// A draft gear (or a side buffer): a hysteretic elastic element, compression only, with a
/// stroke after which it is solid. Its force at deflection `u` (m, ≥ 0) is `k·u + z`, where the
/// friction part `z` follows the deflection at `transition_stiffness` `k_t` and is bounded by
/// `±friction·k·u`: loading runs along `(1 + μ)·k·u`, unloading along `(1 − μ)·k·u`, and a
/// reversal crosses between them at slope `k + k_t`. A loop `0 → u_m → 0` dissipates
/// `μ·k·u_m²·(1 − μk/k_t)/(1 + μk/k_t)` (its area; `μ·k·u_m²` as `k_t → ∞`). It stores
/// `k·u²/2 + z²/(2·k_t)`. Beyond its stroke it is solid: the force then holds its value at the
/// stroke plus whatever the next stage of its path takes. A `bilateral` one works the same way
/// in draft (tension, `u < 0`), solid at `k_t` beyond its stroke.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DraftGear {
    /// Elastic stiffness `k`, N/m (> 0).
    pub stiffness: f64,
    /// Friction ratio `μ` of the hysteresis, in [0, 1). Default 0 (no hysteresis).
    #[serde(default)]
    pub friction: f64,
    /// Stiffness `k_t` of the crossing between the loading and unloading branches, N/m
    /// (> `friction·stiffness`). Default 100 × `stiffness`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub transition_stiffness: Option<f64>,
    /// Stroke, m (> 0): solid beyond.
    pub stroke: f64,
    /// It also works in draft (tension), symmetrically, up to its stroke, then solid at slope
    /// `k_t`: a coupler's draft gear, which keeps two vehicles together. Only on a path without a
    /// gap, and not at a contact (which never pulls). Default false (buff only).
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub bilateral: bool,
}

impl DraftGear {
    /// `k_t`, N/m.
    pub fn k_t(&self) -> f64 {
        self.transition_stiffness.unwrap_or(100.0 * self.stiffness)
    }
    /// Largest force it reaches inside its stroke (loading branch at the stroke), N.
    pub fn closing_force(&self) -> f64 {
        (1.0 + self.friction) * self.stiffness * self.stroke
    }
    fn validate(&self, field: &str) -> Result<()> {
        check_pos(&format!("{field}.stiffness"), self.stiffness, MAX_COEFF, "N/m")?;
        check_between(
            Domain::Scenario,
            &format!("{field}.friction"),
            self.friction,
            0.0,
            true,
            0.999,
            "dimensionless",
        )?;
        check_pos(&format!("{field}.stroke"), self.stroke, MAX_LENGTH, "m")?;
        if let Some(kt) = self.transition_stiffness {
            let lo = self.friction * self.stiffness;
            check_between(
                Domain::Scenario,
                &format!("{field}.transition_stiffness"),
                kt,
                lo,
                false,
                MAX_COEFF,
                "N/m; above friction * stiffness",
            )?;
        }
        Ok(())
    }
}

/// One energy-absorbing path of an absorber stack, in parallel with the interface's other
/// elements and paths: after its engagement `gap` it takes the interface's deflection beyond it,
/// `u = δ − gap`, through its stages in series, in the order a vehicle end uses them: a
/// `draft_gear` (hysteretic elastic, up to its stroke, then solid), crush stages (a coupler
/// deformation tube, crash boxes, anti-climbers, a crumple zone: either one `tube` or a list of
/// `stages`), and a `shear_off` force: once the path's force reaches it the path breaks and
/// carries nothing from then on (a coupler's shear-off bolts). Compression only.
///
/// Elements in series carry the same force. The crush stages take the deflection after the draft
/// gear has closed, at their series elastic slope `1/Σ(1/k_u)` (the closed draft gear is solid);
/// where the force would pass the lowest flow force of the stages not yet solid, that stage flows
/// (its permanent crush grows), a stage's flow force being the larger of its curve at its own
/// crush and the draft gear's force. A stage whose permanent crush reaches its stroke is solid (a
/// compacted block, elastic at its slope) and the next-lowest takes over; once every stage is
/// solid the path is a solid block at that slope. A path of a draft gear alone is solid beyond the
/// draft gear's stroke at its `transition_stiffness`, as a bilateral one is in draft.
///
/// Its usable stroke (from engagement) is [`Absorber::usable_stroke`]: the `stroke` given with a
/// `tube` (the tube may crush `stroke` minus the draft gear's), the draft gear's plus the stages'
/// strokes with `stages`, the draft gear's alone without either.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Absorber {
    /// Free text naming the stage ("coupler", "crash boxes", ...). Default "".
    #[serde(default, skip_serializing_if = "String::is_empty")]
    pub name: String,
    /// Engagement gap, m (≥ 0): the interface deflection before the path takes load. Default 0.
    #[serde(default, skip_serializing_if = "is_zero")]
    pub gap: f64,
    /// Draft gear (first stage); omitted: none.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub draft_gear: Option<DraftGear>,
    /// One crush stage after the draft gear, its stroke the path's `stroke` less the draft gear's
    /// (unlimited without a `stroke`); omitted: none. Compression only (no `tension_force`). Not
    /// with `stages`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub tube: Option<Crush>,
    /// Crush stages in series after the draft gear, each with its own stroke (1 to
    /// [`MAX_STAGES`]); default none. Not with `tube` or `stroke`.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub stages: Vec<CrushStage>,
    /// Shear-off force, N (> 0); omitted: the path never breaks.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub shear_off: Option<f64>,
    /// Usable stroke of the path from engagement, m (> 0; at least the draft gear's, equal to it
    /// on a path without a `tube`); only with a `tube` or a draft gear alone (with `stages` it is
    /// theirs). Omitted: unlimited with a `tube`, the draft gear's without.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub stroke: Option<f64>,
}

/// Most crush stages in series on one absorber path.
pub const MAX_STAGES: usize = 4;

/// One crush stage of an absorber path's series: a crush element (compression only) that crushes
/// up to its own stroke, then is solid.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CrushStage {
    /// Free text naming the stage ("crash boxes", ...). Default "".
    #[serde(default, skip_serializing_if = "String::is_empty")]
    pub name: String,
    /// Its crush element: the loading curve is force against this stage's own crush (m, N), its
    /// `unloading_stiffness` (N/m) the stage's elastic slope, also once solid. No `tension_force`.
    pub crush: Crush,
    /// Usable crush, m (> 0): once the stage's permanent crush reaches it the stage is solid.
    pub stroke: f64,
}

impl Absorber {
    fn validate(&self, field: &str) -> Result<()> {
        check_nonneg(&format!("{field}.gap"), self.gap, MAX_LENGTH, "m")?;
        if self.draft_gear.is_none() && self.tube.is_none() && self.stages.is_empty() {
            return Err(Error::scenario(
                field,
                "no stage",
                "an absorber needs a draft_gear, a tube or stages, or a draft_gear with either",
            ));
        }
        if let Some(dg) = &self.draft_gear {
            dg.validate(&format!("{field}.draft_gear"))?;
            if dg.bilateral && self.gap != 0.0 {
                return Err(Error::scenario(
                    format!("{field}.gap"),
                    num(self.gap),
                    "must be 0 for a bilateral draft gear (it is coupled from the start)",
                ));
            }
        }
        let compression_only = |c: &Crush, f: String| -> Result<()> {
            c.validate(&f)?;
            match c.tension_force {
                Some(ft) => Err(Error::scenario(
                    format!("{f}.tension_force"),
                    num(ft),
                    "an absorber acts in compression only: omit the tension_force",
                )),
                None => Ok(()),
            }
        };
        if let Some(t) = &self.tube {
            compression_only(t, format!("{field}.tube"))?;
        }
        if !self.stages.is_empty() {
            if self.tube.is_some() {
                return Err(Error::scenario(
                    format!("{field}.stages"),
                    format!("{} stages and a tube", self.stages.len()),
                    "either one tube or a list of stages, not both",
                ));
            }
            if self.stages.len() > MAX_STAGES {
                return Err(Error::scenario(
                    format!("{field}.stages"),
                    format!("{} stages", self.stages.len()),
                    format!("1 to {MAX_STAGES} crush stages in series"),
                ));
            }
            if let Some(s) = self.stroke {
                return Err(Error::scenario(
                    format!("{field}.stroke"),
                    num(s),
                    "omit it with stages: the path's stroke is its draft gear's plus its stages' strokes",
                ));
            }
            for (k, st) in self.stages.iter().enumerate() {
                let f = format!("{field}.stages[{k}]");
                compression_only(&st.crush, format!("{f}.crush"))?;
                check_pos(&format!("{f}.stroke"), st.stroke, MAX_LENGTH, "m")?;
            }
        }
        if let Some(fs) = self.shear_off {
            check_pos(
                &format!("{field}.shear_off"),
                fs,
                MAX_COEFF,
                "N; omit it for a path that never breaks",
            )?;
        }
        if let Some(s) = self.stroke {
            check_pos(&format!("{field}.stroke"), s, MAX_LENGTH, "m; omit it for unlimited")?;
            let lo = self.draft_gear.as_ref().map_or(0.0, |d| d.stroke);
            if s < lo {
                return Err(Error::scenario(
                    format!("{field}.stroke"),
                    num(s),
                    format!("must be >= the draft gear's stroke {} (m)", num(lo)),
                ));
            }
            if self.tube.is_none() && s != lo {
                return Err(Error::scenario(
                    format!("{field}.stroke"),
                    num(s),
                    format!(
                        "a draft gear alone is solid beyond its stroke: omit it or give the draft gear's {} (m)",
                        num(lo)
                    ),
                ));
            }
        }
        Ok(())
    }

    /// The path's crush stages in series after its draft gear: `(name, crush element, stroke m)`,
    /// a `tube` unnamed, its stroke the path's `stroke` less the draft gear's (`inf` without one).
    pub fn crush_stages(&self) -> Vec<(&str, &Crush, f64)> {
        match &self.tube {
            Some(t) => {
                let s_dg = self.draft_gear.as_ref().map_or(0.0, |d| d.stroke);
                vec![("", t, self.stroke.map_or(f64::INFINITY, |s| s - s_dg))]
            }
            None => self
                .stages
                .iter()
                .map(|st| (st.name.as_str(), &st.crush, st.stroke))
                .collect(),
        }
    }

    /// Usable stroke of the path from engagement, m: the `stroke` given with a tube (`inf`
    /// without one), else the draft gear's stroke plus its stages' strokes.
    pub fn usable_stroke(&self) -> f64 {
        if self.tube.is_some() {
            return self.stroke.unwrap_or(f64::INFINITY);
        }
        let s_dg = self.draft_gear.as_ref().map_or(0.0, |d| d.stroke);
        s_dg + self.stages.iter().map(|st| st.stroke).sum::<f64>()
    }

    /// Elastic slope of the path's crush stages in series, `1/Σ(1/k_u)`, N/m (a single stage's own
    /// `k_u`); 0 without a crush stage.
    pub fn stages_stiffness(&self) -> f64 {
        let stages = self.crush_stages();
        match stages.as_slice() {
            [] => 0.0,
            [(_, c, _)] => c.unloading_stiffness,
            more => 1.0 / more.iter().map(|(_, c, _)| 1.0 / c.unloading_stiffness).sum::<f64>(),
        }
    }

    /// Largest tangent stiffness of the path, N/m (for the stability limit).
    pub fn stiffness(&self) -> f64 {
        let dg = self.draft_gear.as_ref().map_or(0.0, |d| d.stiffness + d.k_t());
        dg.max(self.stages_stiffness())
    }
}

/// A crush element: a plastic, irreversible force–crush law for crash energy absorbers
/// (deformation tubes, crush zones, buffers), acting in compression only.
///
/// Loading follows the piecewise-linear `curve` of force against total crush `δ`; unloading and
/// reloading are elastic at `unloading_stiffness` `k_u`; the permanent crush `p` never recovers.
/// With `F_c(δ)` the curve, the force is `min(k_u·(δ − p), F_c(δ))` when positive, else 0; when
/// `k_u·(δ − p)` would exceed the curve, the element flows: `p = δ − F_c(δ)/k_u`. The work it
/// absorbs is stored (`F²/(2·k_u)`, given back on unloading) or plastic (dissipated for good).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Crush {
    /// Loading curve, `[crush m, force N]` points (1 to 64), crush strictly increasing from 0,
    /// forces >= 0; linear between points, the last force held beyond the last point.
    pub curve: Vec<[f64; 2]>,
    /// Slope of elastic unloading and reloading, N/m (> 0).
    pub unloading_stiffness: f64,
    /// Tension yield force, N (> 0). Omitted: the element acts in compression only. Given, it is
    /// bilateral (a structure that carries tension): elastic at `k_u` in tension too up to this
    /// force, then flowing in tension (kinematic, like a Bouc–Wen spring with a sharp yield:
    /// `p = δ + F_t/k_u`); after net tensile flow (`p < 0`) the compression cap is the curve at
    /// the elastic deflection `δ − p`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub tension_force: Option<f64>,
}

/// Most points of a crush element's curve.
pub const MAX_CURVE_POINTS: usize = 64;

impl Crush {
    fn validate(&self, field: &str) -> Result<()> {
        validate_curve(&format!("{field}.curve"), &self.curve, "crush")?;
        if let Some(ft) = self.tension_force {
            check_pos(
                &format!("{field}.tension_force"),
                ft,
                MAX_COEFF,
                "N; omit it for a compression-only element",
            )?;
        }
        check_pos(
            &format!("{field}.unloading_stiffness"),
            self.unloading_stiffness,
            MAX_COEFF,
            "N/m",
        )
    }

    /// The loading curve's force at total crush `d`, N (the first force below 0, the last beyond
    /// the last point).
    #[inline(always)]
    pub fn force_at(curve: &[[f64; 2]], d: f64) -> f64 {
        let mut f = curve[0][1];
        for w in curve.windows(2) {
            let ([x0, f0], [x1, f1]) = (w[0], w[1]);
            let t = ((d - x0) / (x1 - x0)).clamp(0.0, 1.0);
            f = if d > x0 { f0 + t * (f1 - f0) } else { f };
        }
        f
    }
}

/// Hysteresis damping of a nonlinear elastic contact law: the force `F_e(δ)·(1 + χ·δ̇/δ̇⁻)` with
/// `δ̇⁻` the closing rate when contact began and `e` the coefficient of restitution.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Hysteresis {
    /// No damping: `χ = 0` (Hertz).
    #[default]
    None,
    /// Hunt–Crossley: `χ = 3(1 − e)/2`.
    HuntCrossley,
    /// Lankarani–Nikravesh: `χ = 3(1 − e²)/4`.
    LankaraniNikravesh,
}

impl Hysteresis {
    /// The damping factor `χ` for restitution `e`.
    pub fn chi(self, e: f64) -> f64 {
        match self {
            Hysteresis::None => 0.0,
            Hysteresis::HuntCrossley => 1.5 * (1.0 - e),
            Hysteresis::LankaraniNikravesh => 0.75 * (1.0 - e * e),
        }
    }
}

fn d_exponent() -> f64 {
    1.0
}
fn d_restitution() -> f64 {
    1.0
}
fn is_none_hysteresis(h: &Hysteresis) -> bool {
    *h == Hysteresis::None
}

/// A nonlinear elastic contact law, compression only: the elastic force `F_e(δ)` is
/// `stiffness·δ^exponent` (Hertz: exponent 1.5) or, when `curve` is given, that tabulated curve
/// (linear between points, the last force held beyond the last point; loading and unloading on
/// the same curve). With `hysteresis` the force is `F_e(δ)·(1 + χ·δ̇/δ̇⁻)`, never negative, where
/// `δ̇⁻` is the closing rate in the substep the contact began (at least 1 mm/s). Elastic energy:
/// `∫₀^δ F_e`. The stability check counts its tangent stiffness at the interface's stroke (1 m
/// without one) or the curve's steepest segment; its damping is not counted.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Elastic {
    /// `k` of `k·δ^n`, N/m^n (≥ 0). Default 0. Must be 0 when `curve` is given.
    #[serde(default)]
    pub stiffness: f64,
    /// `n` of `k·δ^n`, in [1, 3]. Default 1.
    #[serde(default = "d_exponent")]
    pub exponent: f64,
    /// Tabulated elastic curve, `[deflection m, force N]` points (1 to 64), deflection strictly
    /// increasing from 0, forces ≥ 0. Omitted: the power law.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub curve: Option<Vec<[f64; 2]>>,
    /// Hysteresis damping: `none`, `hunt-crossley` or `lankarani-nikravesh`. Default none.
    #[serde(default, skip_serializing_if = "is_none_hysteresis")]
    pub hysteresis: Hysteresis,
    /// Coefficient of restitution `e` of the damping, in (0, 1]. Default 1 (no damping).
    #[serde(default = "d_restitution")]
    pub restitution: f64,
}

/// Smallest contact-onset closing rate the hysteresis damping divides by, m/s.
pub const MIN_ONSET_RATE: f64 = 1e-3;

impl Elastic {
    fn validate(&self, field: &str) -> Result<()> {
        check_nonneg(&format!("{field}.stiffness"), self.stiffness, MAX_COEFF, "N/m^n")?;
        check_between(
            Domain::Scenario,
            &format!("{field}.exponent"),
            self.exponent,
            1.0,
            true,
            3.0,
            "dimensionless",
        )?;
        check_pos(&format!("{field}.restitution"), self.restitution, 1.0, "dimensionless")?;
        if let Some(curve) = &self.curve {
            validate_curve(&format!("{field}.curve"), curve, "deflection")?;
            if self.stiffness != 0.0 {
                return Err(Error::scenario(
                    format!("{field}.stiffness"),
                    num(self.stiffness),
                    "must be 0 (or omitted) when a tabulated curve is given",
                ));
            }
        }
        Ok(())
    }

    /// Elastic force at deflection `d`, N (0 for `d <= 0`).
    #[inline(always)]
    pub fn force(&self, d: f64) -> f64 {
        if d <= 0.0 {
            return 0.0;
        }
        match &self.curve {
            Some(c) => Crush::force_at(c, d),
            None => self.stiffness * d.powf(self.exponent),
        }
    }

    /// Elastic energy `∫₀^d F_e`, J (0 for `d <= 0`).
    pub fn energy(&self, d: f64) -> f64 {
        if d <= 0.0 {
            return 0.0;
        }
        let Some(c) = &self.curve else {
            return self.stiffness * d.powf(self.exponent + 1.0) / (self.exponent + 1.0);
        };
        // The curve is linear between points: the trapezoid rule is exact on each segment.
        let mut e = 0.0;
        for w in c.windows(2) {
            let (x0, x1) = (w[0][0], w[1][0]);
            if d <= x0 {
                return e;
            }
            let x = d.min(x1);
            e += 0.5 * (w[0][1] + Crush::force_at(c, x)) * (x - x0);
        }
        // Beyond the last point its force is held.
        let [x_last, f_last] = c[c.len() - 1];
        e + f_last * (d - x_last).max(0.0)
    }

    /// Largest tangent stiffness up to deflection `d_ref` (power law) or over the curve, N/m.
    pub fn tangent_stiffness(&self, d_ref: f64) -> f64 {
        match &self.curve {
            Some(c) => c
                .windows(2)
                .map(|w| ((w[1][1] - w[0][1]) / (w[1][0] - w[0][0])).max(0.0))
                .fold(0.0, f64::max),
            None if self.exponent == 1.0 => self.stiffness,
            None => self.exponent * self.stiffness * d_ref.powf(self.exponent - 1.0),
        }
    }
}

/// A vehicle (carbody): consecutive lumped masses of a train joined by its bilateral structure.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Vehicle {
    /// Number of lumped masses, the train's next ones rear to front (≥ 1).
    pub masses: usize,
    /// The structure between its neighbouring masses: bilateral (it must carry tension: a
    /// stiffness > 0 or a crush element with a `tension_force`). Its elastic range is its stroke
    /// (a crush element's: the tension force over `k_u`). Required when `masses` > 1.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub structure: Option<Interface>,
    /// Indices (within the vehicle, rear first) of masses that belong to its crush zones, left
    /// out of its survival-space deceleration. Default none.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub crush_zone: Vec<usize>,
}

impl Vehicle {
    /// The deflection range (±, m) inside which its structure stays elastic: its stroke, or its
    /// crush element's yield deflection (the smaller of the tension force and the curve's first
    /// non-zero force, over `k_u`); infinite for a plain spring without a stroke.
    pub fn elastic_range(&self) -> f64 {
        let Some(s) = &self.structure else {
            return f64::INFINITY;
        };
        let mut r = s.stroke.unwrap_or(f64::INFINITY);
        if let Some(cr) = &s.crush {
            if let Some(ft) = cr.tension_force {
                r = r.min(ft / cr.unloading_stiffness);
            }
        }
        r
    }
}

/// A `[x m, force N]` curve (`x` named `what`): 1 to 64 points, `x` strictly increasing from 0,
/// forces ≥ 0.
fn validate_curve(field: &str, curve: &[[f64; 2]], what: &str) -> Result<()> {
    let n = curve.len();
    if n == 0 || n > MAX_CURVE_POINTS {
        return Err(Error::scenario(
            field,
            format!("{n} points"),
            format!("must hold 1 to {MAX_CURVE_POINTS} [{what} m, force N] points"),
        ));
    }
    for (i, &[x, f]) in curve.iter().enumerate() {
        let at = format!("{field}[{i}]");
        check_nonneg(&format!("{at}[0]"), x, MAX_LENGTH, "m")?;
        check_nonneg(&format!("{at}[1]"), f, MAX_COEFF, "N")?;
        if i == 0 && x != 0.0 {
            return Err(Error::scenario(
                format!("{at}[0]"),
                num(x),
                format!("the curve starts at {what} 0 (m)"),
            ));
        }
        if i > 0 && x <= curve[i - 1][0] {
            return Err(Error::scenario(
                format!("{at}[0]"),
                num(x),
                format!("{what} must increase along the curve: > {} (m)", num(curve[i - 1][0])),
            ));
        }
    }
    Ok(())
}

impl Interface {
    /// A pure damper, no spring, no stroke limit (the seed's elements).
    pub fn damper(c: f64) -> Self {
        Interface {
            damping: c,
            ..Default::default()
        }
    }
}

/// A train: carriages listed rear to front, all coupled by the same coupler element.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Train {
    /// Carriages, rear to front (1 to 32).
    pub carriages: Vec<Carriage>,
    /// Coupler between neighbouring carriages. Default: no spring, no damper, unlimited stroke.
    #[serde(default)]
    pub coupler: Interface,
    /// Initial speed, km/h (finite). Default 0.
    #[serde(default)]
    pub speed_kmh: f64,
    /// Vehicles (carbodies), rear to front, grouping the carriages (lumped masses) in order:
    /// their `masses` add up to the number of carriages. Links inside a vehicle are its
    /// structure, links between vehicles the `coupler`. Omitted: every carriage is a vehicle.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub vehicles: Vec<Vehicle>,
}

impl Train {
    /// The vehicle index of each carriage (`None` for all when no vehicles are given, or past
    /// their count while invalid).
    pub fn vehicle_of(&self) -> Vec<Option<usize>> {
        let mut out = vec![None; self.carriages.len()];
        let mut i = 0;
        for (v, veh) in self.vehicles.iter().enumerate() {
            for _ in 0..veh.masses {
                if i < out.len() {
                    out[i] = Some(v);
                }
                i += 1;
            }
        }
        out
    }

    /// Per carriage, whether its vehicle marks it `crush_zone` (outside the survival space).
    pub fn in_crush_zone(&self) -> Vec<bool> {
        let mut out = Vec::with_capacity(self.carriages.len());
        for veh in &self.vehicles {
            out.extend((0..veh.masses).map(|k| veh.crush_zone.contains(&k)));
        }
        out.resize(self.carriages.len(), false);
        out
    }

    fn validate_vehicles(&self, ti: usize) -> Result<()> {
        if self.vehicles.is_empty() {
            return Ok(());
        }
        let total: usize = self.vehicles.iter().map(|v| v.masses).sum();
        if total != self.carriages.len() {
            return Err(Error::scenario(
                format!("trains[{ti}].vehicles"),
                format!("{total} masses"),
                format!(
                    "the vehicles' masses must add up to the train's {} carriages",
                    self.carriages.len()
                ),
            ));
        }
        for (v, veh) in self.vehicles.iter().enumerate() {
            let f = format!("trains[{ti}].vehicles[{v}]");
            if veh.masses == 0 {
                return Err(Error::scenario(
                    format!("{f}.masses"),
                    "0",
                    "a vehicle holds at least 1 mass",
                ));
            }
            match &veh.structure {
                None if veh.masses > 1 => {
                    return Err(Error::scenario(
                        format!("{f}.structure"),
                        "none",
                        "a vehicle of several masses needs a structure between them",
                    ))
                }
                None => {}
                Some(s) => {
                    s.validate(&format!("{f}.structure"))?;
                    let tension = s.stiffness > 0.0 || s.crush.as_ref().is_some_and(|c| c.tension_force.is_some());
                    if !tension {
                        return Err(Error::scenario(
                            format!("{f}.structure"),
                            "no tension capacity",
                            "a vehicle's structure must carry tension: a stiffness > 0 (N/m) or a crush element with a tension_force (N)",
                        ));
                    }
                    if !s.absorbers.is_empty() {
                        return Err(Error::scenario(
                            format!("{f}.structure.absorbers"),
                            format!("{} absorbers", s.absorbers.len()),
                            "a vehicle's structure is bilateral; absorbers (compression only) belong to a coupler or a contact",
                        ));
                    }
                    if s.elastic.is_some() {
                        return Err(Error::scenario(
                            format!("{f}.structure.elastic"),
                            "a contact law",
                            "a vehicle's structure is bilateral; a compression-only contact law belongs to a contact",
                        ));
                    }
                }
            }
            for (k, &c) in veh.crush_zone.iter().enumerate() {
                if c >= veh.masses || veh.crush_zone[..k].contains(&c) {
                    return Err(Error::scenario(
                        format!("{f}.crush_zone[{k}]"),
                        c.to_string(),
                        format!("distinct mass indices below the vehicle's {} masses", veh.masses),
                    ));
                }
            }
            if veh.crush_zone.len() >= veh.masses {
                return Err(Error::scenario(
                    format!("{f}.crush_zone"),
                    format!("{} masses", veh.crush_zone.len()),
                    "at least one mass of a vehicle is its survival space",
                ));
            }
        }
        Ok(())
    }
}

/// Resistance to motion on every carriage: Coulomb friction on its weight plus Davis terms.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Resistance {
    /// Static Coulomb coefficient μs (≥ μk). Default 0.15.
    #[serde(default = "d_mu_s")]
    pub mu_s: f64,
    /// Kinetic Coulomb coefficient μk (≥ 0). Default 0.05.
    #[serde(default = "d_mu_k")]
    pub mu_k: f64,
    /// Davis constant term A, N per tonne of carriage mass (≥ 0). Default 0. Acts as kinetic
    /// resistance while moving and adds to the static capacity at rest.
    #[serde(default, skip_serializing_if = "is_zero")]
    pub davis_a: f64,
    /// Davis linear term B, N·s/m per tonne (≥ 0). Default 0.
    #[serde(default, skip_serializing_if = "is_zero")]
    pub davis_b: f64,
    /// Davis quadratic term C, N·s²/m² per tonne (≥ 0). Default 0.
    #[serde(default, skip_serializing_if = "is_zero")]
    pub davis_c: f64,
}

impl Default for Resistance {
    fn default() -> Self {
        Resistance {
            mu_s: d_mu_s(),
            mu_k: d_mu_k(),
            davis_a: 0.0,
            davis_b: 0.0,
            davis_c: 0.0,
        }
    }
}

/// A collision scenario. See the module docs for the ordering convention.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scenario {
    /// Name (free text). Default "".
    #[serde(default)]
    pub name: String,
    /// One-line description (free text). Default "".
    #[serde(default, skip_serializing_if = "String::is_empty")]
    pub description: String,
    /// Trains, striking train first (1 to 8).
    pub trains: Vec<Train>,
    /// Contact element between consecutive trains (unilateral). Default: no spring, no damper.
    #[serde(default)]
    pub contact: Interface,
    /// A fixed barrier ahead of the last train, with this contact element. Omitted: no barrier.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub barrier: Option<Interface>,
    /// Resistance (Coulomb friction and Davis terms). Default μs 0.15, μk 0.05.
    #[serde(default)]
    pub resistance: Resistance,
    /// Wheel–rail adhesion coefficient limiting brake force to `adhesion·m·g` (≥ 0). Default 0.15.
    #[serde(default = "d_adhesion")]
    pub adhesion: f64,
    /// Gravitational acceleration, m/s² (> 0). Default 9.81.
    #[serde(default = "d_g")]
    pub g: f64,
    /// Integration substep `h`, s (> 0, below the stability limit). Default 0.001.
    #[serde(default = "d_substep")]
    pub substep: f64,
    /// Initial open gap at every contact (between trains and at the barrier), m (≥ 0). Default 0.
    #[serde(default)]
    pub gap: f64,
}

/// Which kind of element an interface is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Kind {
    /// Inside a train: bilateral.
    Coupler,
    /// Between trains or against the barrier: unilateral.
    Contact,
}

/// Where an interface sits in the chain.
#[derive(Debug, Clone, PartialEq)]
pub struct InterfaceSlot<'a> {
    /// Carriage behind the element.
    pub left: usize,
    /// Carriage ahead of it, `None` for the fixed barrier.
    pub right: Option<usize>,
    /// Coupler or contact.
    pub kind: Kind,
    /// Its parameters.
    pub spec: &'a Interface,
    /// Field path for error messages.
    pub field: String,
}

/// Largest stiffness (springs, end stops), N/m, and damping, N·s/m, a scenario may hold.
pub const MAX_COEFF: f64 = 1e12;
/// Largest carriage mass, kg, and smallest (keeps `1/m` and the eigenvalues finite).
pub const MASS_RANGE: (f64, f64) = (1.0, 1e7);
/// Largest length, stroke and gap, m.
pub const MAX_LENGTH: f64 = 1e4;
/// Largest |initial speed|, km/h.
pub const MAX_SPEED_KMH: f64 = 1000.0;
/// Largest time constant (lags) and substep, s.
pub const MAX_TIME: f64 = 1e4;
/// Smallest substep, s: ten thousand times finer than the default, and far below what the
/// stiffest valid element needs, so finer substeps only make a step take longer.
pub const MIN_SUBSTEP: f64 = 1e-7;
/// Most substeps in one control step or sample interval.
pub const MAX_SUBSTEPS_PER_STEP: f64 = 1e6;

/// How many substeps `h` make up `dt` (a control step or a sample interval, named `field`): a
/// whole multiple, at least one, at most [`MAX_SUBSTEPS_PER_STEP`]. The one place that rule is
/// written.
pub fn substeps_per(field: &str, dt: f64, h: f64) -> Result<usize> {
    let n = (dt / h).round();
    let whole = dt.is_finite() && dt >= h * (1.0 - 1e-9) && (n * h - dt).abs() <= 1e-9 * dt.max(h);
    if !whole {
        return Err(Error::config(
            field,
            num(dt),
            format!("must be a whole multiple (>= 1) of the scenario's substep {h} s"),
        ));
    }
    if n > MAX_SUBSTEPS_PER_STEP {
        return Err(Error::config(
            field,
            num(dt),
            format!(
                "holds {} substeps of {h} s; at most {} substeps make one step",
                num(n),
                num(MAX_SUBSTEPS_PER_STEP)
            ),
        ));
    }
    Ok(n as usize)
}

fn fmt_bound(x: f64) -> String {
    if x != 0.0 && (x.abs() >= 1e5 || x.abs() < 1e-3) {
        format!("{x:e}")
    } else {
        format!("{x}")
    }
}

/// `lo < v <= hi` (or `lo <= v` when `closed`), finite.
pub(crate) fn check_between(
    domain: Domain,
    field: &str,
    v: f64,
    lo: f64,
    closed: bool,
    hi: f64,
    unit: &str,
) -> Result<()> {
    let low_ok = if closed { v >= lo } else { v > lo };
    if v.is_finite() && low_ok && v <= hi {
        Ok(())
    } else {
        let op = if closed { ">=" } else { ">" };
        Err(Error::invalid(
            domain,
            field,
            num(v),
            format!(
                "must be a finite number {op} {} and <= {} ({unit})",
                fmt_bound(lo),
                fmt_bound(hi)
            ),
        ))
    }
}

fn check_pos(field: &str, v: f64, hi: f64, unit: &str) -> Result<()> {
    check_between(Domain::Scenario, field, v, 0.0, false, hi, unit)
}

fn check_nonneg(field: &str, v: f64, hi: f64, unit: &str) -> Result<()> {
    check_between(Domain::Scenario, field, v, 0.0, true, hi, unit)
}

impl Interface {
    fn validate(&self, field: &str) -> Result<()> {
        check_nonneg(&format!("{field}.stiffness"), self.stiffness, MAX_COEFF, "N/m")?;
        check_nonneg(&format!("{field}.damping"), self.damping, MAX_COEFF, "N*s/m")?;
        if let Some(s) = self.stroke {
            check_pos(
                &format!("{field}.stroke"),
                s,
                MAX_LENGTH,
                "m; omit it for an unlimited stroke",
            )?;
        }
        check_nonneg(
            &format!("{field}.end_stop_stiffness"),
            self.end_stop_stiffness,
            MAX_COEFF,
            "N/m",
        )?;
        check_nonneg(
            &format!("{field}.end_stop_damping"),
            self.end_stop_damping,
            MAX_COEFF,
            "N*s/m",
        )?;
        if let Some(cr) = &self.crush {
            cr.validate(&format!("{field}.crush"))?;
        }
        if let Some(el) = &self.elastic {
            el.validate(&format!("{field}.elastic"))?;
        }
        if self.absorbers.len() > MAX_ABSORBERS {
            return Err(Error::scenario(
                format!("{field}.absorbers"),
                format!("{} absorbers", self.absorbers.len()),
                format!("at most {MAX_ABSORBERS} absorber paths at one interface"),
            ));
        }
        for (a, ab) in self.absorbers.iter().enumerate() {
            ab.validate(&format!("{field}.absorbers[{a}]"))?;
        }
        if let Some(sa) = &self.semi_active {
            check_pos(&format!("{field}.semi_active.c_min"), sa.c_min, MAX_COEFF, "N*s/m")?;
            check_pos(&format!("{field}.semi_active.c_max"), sa.c_max, MAX_COEFF, "N*s/m")?;
            if sa.c_max < sa.c_min {
                return Err(Error::scenario(
                    format!("{field}.semi_active.c_max"),
                    sa.c_max,
                    format!("must be >= c_min = {} (N*s/m)", sa.c_min),
                ));
            }
            check_nonneg(&format!("{field}.semi_active.lag"), sa.lag, MAX_TIME, "s")?;
            if self.damping < sa.c_min || self.damping > sa.c_max {
                return Err(Error::scenario(
                    format!("{field}.damping"),
                    self.damping,
                    format!(
                        "a semi-active element starts inside its range [{}, {}] (N*s/m)",
                        sa.c_min, sa.c_max
                    ),
                ));
            }
        }
        Ok(())
    }
}

impl Scenario {
    /// Total number of carriages.
    pub fn n_carriages(&self) -> usize {
        self.trains.iter().map(|t| t.carriages.len()).sum()
    }

    /// Carriages in train order, with their train index.
    pub fn carriages(&self) -> impl Iterator<Item = (usize, &Carriage)> {
        self.trains
            .iter()
            .enumerate()
            .flat_map(|(ti, t)| t.carriages.iter().map(move |c| (ti, c)))
    }

    /// The interface elements in chain order.
    pub fn interfaces(&self) -> Vec<InterfaceSlot<'_>> {
        let mut out = Vec::new();
        let mut i = 0usize;
        for (ti, t) in self.trains.iter().enumerate() {
            let vehicle_of = t.vehicle_of();
            for ci in 0..t.carriages.len() {
                let last_of_train = ci + 1 == t.carriages.len();
                let inside = !last_of_train && vehicle_of[ci] == vehicle_of[ci + 1];
                let structure = inside
                    .then(|| vehicle_of[ci].and_then(|v| t.vehicles[v].structure.as_ref().map(|s| (v, s))))
                    .flatten();
                if let Some((v, spec)) = structure {
                    out.push(InterfaceSlot {
                        left: i,
                        right: Some(i + 1),
                        kind: Kind::Coupler,
                        spec,
                        field: format!("trains[{ti}].vehicles[{v}].structure"),
                    });
                } else if !last_of_train {
                    out.push(InterfaceSlot {
                        left: i,
                        right: Some(i + 1),
                        kind: Kind::Coupler,
                        spec: &t.coupler,
                        field: format!("trains[{ti}].coupler"),
                    });
                } else if ti + 1 < self.trains.len() {
                    out.push(InterfaceSlot {
                        left: i,
                        right: Some(i + 1),
                        kind: Kind::Contact,
                        spec: &self.contact,
                        field: "contact".into(),
                    });
                } else if let Some(b) = &self.barrier {
                    out.push(InterfaceSlot {
                        left: i,
                        right: None,
                        kind: Kind::Contact,
                        spec: b,
                        field: "barrier".into(),
                    });
                }
                i += 1;
            }
        }
        out
    }

    /// Check every field; on success also the substep against the stability limit.
    pub fn validate(&self) -> Result<()> {
        if self.trains.is_empty() || self.trains.len() > MAX_TRAINS {
            return Err(Error::scenario(
                "trains",
                format!("{} trains", self.trains.len()),
                format!("must hold 1 to {MAX_TRAINS} trains"),
            ));
        }
        for (ti, t) in self.trains.iter().enumerate() {
            let n = t.carriages.len();
            if n == 0 || n > MAX_CARRIAGES_PER_TRAIN {
                return Err(Error::scenario(
                    format!("trains[{ti}].carriages"),
                    format!("{n} carriages"),
                    format!("a train holds 1 to {MAX_CARRIAGES_PER_TRAIN} carriages"),
                ));
            }
            for (ci, c) in t.carriages.iter().enumerate() {
                let f = format!("trains[{ti}].carriages[{ci}]");
                check_between(
                    Domain::Scenario,
                    &format!("{f}.mass"),
                    c.mass,
                    MASS_RANGE.0,
                    true,
                    MASS_RANGE.1,
                    "kg",
                )?;
                check_pos(&format!("{f}.length"), c.length, MAX_LENGTH, "m")?;
                check_nonneg(&format!("{f}.brake_force"), c.brake_force, MAX_COEFF, "N")?;
                check_nonneg(&format!("{f}.brake_lag"), c.brake_lag, MAX_TIME, "s")?;
            }
            t.coupler.validate(&format!("trains[{ti}].coupler"))?;
            t.validate_vehicles(ti)?;
            check_between(
                Domain::Scenario,
                &format!("trains[{ti}].speed_kmh"),
                t.speed_kmh,
                -MAX_SPEED_KMH,
                true,
                MAX_SPEED_KMH,
                "km/h",
            )?;
        }
        self.contact.validate("contact")?;
        if let Some(b) = &self.barrier {
            b.validate("barrier")?;
        }
        for (field, spec) in
            std::iter::once(("contact", &self.contact)).chain(self.barrier.iter().map(|b| ("barrier", b)))
        {
            if let Some(a) = spec
                .absorbers
                .iter()
                .position(|a| a.draft_gear.as_ref().is_some_and(|d| d.bilateral))
            {
                return Err(Error::scenario(
                    format!("{field}.absorbers[{a}].draft_gear.bilateral"),
                    "true",
                    "a contact never pulls: its draft gears act in buff only (false)",
                ));
            }
        }
        let r = &self.resistance;
        check_nonneg("resistance.mu_k", r.mu_k, 10.0, "dimensionless")?;
        check_nonneg("resistance.mu_s", r.mu_s, 10.0, "dimensionless")?;
        if r.mu_k > r.mu_s {
            return Err(Error::scenario(
                "resistance.mu_k",
                r.mu_k,
                format!("must be <= mu_s = {} (kinetic friction cannot exceed static)", r.mu_s),
            ));
        }
        check_nonneg("resistance.davis_a", r.davis_a, 1e6, "N per tonne")?;
        check_nonneg("resistance.davis_b", r.davis_b, 1e6, "N*s/m per tonne")?;
        check_nonneg("resistance.davis_c", r.davis_c, 1e6, "N*s^2/m^2 per tonne")?;
        check_nonneg("adhesion", self.adhesion, 10.0, "dimensionless")?;
        check_pos("g", self.g, 1000.0, "m/s^2")?;
        check_pos("substep", self.substep, 10.0, "s")?;
        check_nonneg("gap", self.gap, MAX_LENGTH, "m")?;
        let h_max = self.max_stable_substep();
        if self.substep < MIN_SUBSTEP {
            return Err(Error::scenario(
                "substep",
                num(self.substep),
                format!(
                    "must be >= {} s (a finer substep buys no accuracy: the stability limit here is {h_max:.6e} s)",
                    num(MIN_SUBSTEP)
                ),
            ));
        }
        if self.substep > h_max {
            return Err(Error::scenario(
                "substep",
                num(self.substep),
                format!(
                    "exceeds the explicit scheme's stability limit; the largest stable substep is {h_max:.6e} s \
                     (highest natural frequency {:.1} rad/s)",
                    self.highest_natural_frequency()
                ),
            ));
        }
        Ok(())
    }

    /// Mass-normalised stiffness `M^-1/2 K M^-1/2` (end stops engaged) and damping (semi-active
    /// elements at `c_max`, end-stop damping added) matrices.
    fn normalised_matrices(&self) -> (DMatrix<f64>, DMatrix<f64>) {
        let n = self.n_carriages();
        let mut k = DMatrix::<f64>::zeros(n, n);
        let mut c = DMatrix::<f64>::zeros(n, n);
        for slot in self.interfaces() {
            let s = slot.spec;
            let stop = s.stroke.is_some();
            let crush = s.crush.as_ref().map_or(0.0, |cr| cr.unloading_stiffness);
            let elastic = s
                .elastic
                .as_ref()
                .map_or(0.0, |el| el.tangent_stiffness(s.stroke.unwrap_or(1.0)));
            let absorbers: f64 = s.absorbers.iter().map(Absorber::stiffness).sum();
            let kk = s.stiffness + crush + elastic + absorbers + if stop { s.end_stop_stiffness } else { 0.0 };
            let c_hi = s.semi_active.as_ref().map_or(s.damping, |sa| sa.c_max.max(s.damping));
            let cc = c_hi + if stop { s.end_stop_damping } else { 0.0 };
            let (a, b) = (slot.left, slot.right);
            for (mat, val) in [(&mut k, kk), (&mut c, cc)] {
                mat[(a, a)] += val;
                if let Some(b) = b {
                    mat[(b, b)] += val;
                    mat[(a, b)] -= val;
                    mat[(b, a)] -= val;
                }
            }
        }
        let inv_sqrt_m: Vec<f64> = self.carriages().map(|(_, c)| 1.0 / c.mass.sqrt()).collect();
        for a in 0..n {
            for b in 0..n {
                k[(a, b)] *= inv_sqrt_m[a] * inv_sqrt_m[b];
                c[(a, b)] *= inv_sqrt_m[a] * inv_sqrt_m[b];
            }
        }
        (k, c)
    }

    /// Highest natural frequency of the chain, rad/s, with every end stop engaged: the square root
    /// of the largest eigenvalue of the mass-normalised stiffness matrix.
    pub fn highest_natural_frequency(&self) -> f64 {
        let (k, _) = self.normalised_matrices();
        let lam = SymmetricEigen::new(k).eigenvalues.max();
        lam.max(0.0).sqrt()
    }

    /// Largest substep for which semi-implicit Euler is stable on the stiffest, most damped mode.
    ///
    /// For `ẍ = −ω²x − γẋ` the scheme is stable iff `hγ ≤ 2` and `h²ω² + 2hγ ≤ 4`, i.e.
    /// `h ≤ (√(γ² + 4ω²) − γ)/ω² = 4/(γ + √(γ² + 4ω²))` (`2/ω` without damping, `2/γ` without
    /// stiffness). `ω²` and `γ` are the largest eigenvalues of the mass-normalised stiffness and
    /// damping matrices.
    pub fn max_stable_substep(&self) -> f64 {
        let (k, c) = self.normalised_matrices();
        let w2 = SymmetricEigen::new(k).eigenvalues.max().max(0.0);
        let gamma = SymmetricEigen::new(c).eigenvalues.max().max(0.0);
        if !(w2.is_finite() && gamma.is_finite()) {
            return 0.0;
        }
        // The same limit rationalised: no cancellation for γ² ≫ ω², no overflow of γ².
        let denom = gamma + gamma.hypot(2.0 * w2.sqrt());
        if denom > 0.0 {
            4.0 / denom
        } else {
            f64::INFINITY
        }
    }

    /// Indices (in chain order) of the semi-active interfaces.
    pub fn semi_active_interfaces(&self) -> Vec<usize> {
        self.interfaces()
            .iter()
            .enumerate()
            .filter(|(_, s)| s.spec.semi_active.is_some())
            .map(|(j, _)| j)
            .collect()
    }

    /// Indices of the contact interfaces (between trains, and at the barrier).
    pub fn contact_interfaces(&self) -> Vec<usize> {
        self.interfaces()
            .iter()
            .enumerate()
            .filter(|(_, s)| s.kind == Kind::Contact)
            .map(|(j, _)| j)
            .collect()
    }
}

fn path_error<E: std::fmt::Display>(e: serde_path_to_error::Error<E>) -> Error {
    let path = e.path().to_string();
    let full = e.into_inner().to_string();
    // TOML errors span several lines: "TOML parse error at line L, column C", the source excerpt,
    // then the message. Keep the message and the location.
    let lines: Vec<&str> = full.lines().map(str::trim).filter(|l| !l.is_empty()).collect();
    // Errors from a value tree put the message first and "in `path`" after it (the path is
    // already known here).
    let inner = match lines.as_slice() {
        [] => String::new(),
        [first, .., last] if first.starts_with("TOML parse error") => {
            format!("{last} ({})", first.trim_start_matches("TOML parse error "))
        }
        [first, ..] => first.to_string(),
    };
    parse_error(if path == "." { "" } else { &path }, inner)
}

/// A scenario document that does not parse: at `path` (empty for the whole document), `what`.
pub(crate) fn parse_error(path: &str, what: String) -> Error {
    let message = if path.is_empty() {
        format!("scenario: {what}")
    } else {
        format!("scenario field {path}: {what}")
    };
    let field = if path.is_empty() { "scenario" } else { path };
    Error::rejected(Domain::Scenario, field, "", what, message)
}

/// A scenario that passed [`Scenario::validate`]: the only form the model, the environment and
/// the simulator accept, so nothing is validated twice. Its fields are read through `Deref`; a
/// changed copy goes through [`ValidScenario::new`] again.
#[derive(Debug, Clone, PartialEq)]
pub struct ValidScenario(Scenario);

impl ValidScenario {
    /// Validate `sc`.
    pub fn new(sc: Scenario) -> Result<Self> {
        sc.validate()?;
        Ok(ValidScenario(sc))
    }

    /// The scenario, to change and validate again.
    pub fn into_inner(self) -> Scenario {
        self.0
    }

    /// Parse a TOML document (unknown fields are rejected, the error names the path).
    pub fn from_toml_str(s: &str) -> Result<Self> {
        check_nesting(s)?;
        let de = toml::Deserializer::parse(s).map_err(|e| {
            let what = e.to_string();
            Error::rejected(
                Domain::Scenario,
                "scenario",
                "",
                &what,
                format!("scenario TOML: {what}"),
            )
        })?;
        Self::new(serde_path_to_error::deserialize(de).map_err(path_error)?)
    }

    /// Parse a JSON document.
    pub fn from_json_str(s: &str) -> Result<Self> {
        check_nesting(s)?;
        let mut de = serde_json::Deserializer::from_str(s);
        Self::new(serde_path_to_error::deserialize(&mut de).map_err(path_error)?)
    }

    /// Parse a YAML document (aliases are expanded, within the parser's repetition limit).
    pub fn from_yaml_str(s: &str) -> Result<Self> {
        check_nesting(s)?;
        let v: serde_yaml_ng::Value = serde_yaml_ng::from_str(s).map_err(|e| parse_error("", format!("YAML: {e}")))?;
        if !v.is_mapping() {
            return Err(parse_error(
                "",
                "expected a dict (a YAML mapping) at the top level".into(),
            ));
        }
        Self::deserialize(v)
    }

    /// Build from any serde deserializer (how Python dicts arrive, through `pythonize`); errors
    /// name the path of the field.
    pub fn deserialize<'de, D: serde::Deserializer<'de>>(de: D) -> Result<Self> {
        Self::new(serde_path_to_error::deserialize(de).map_err(path_error)?)
    }

    /// Build from a value tree (how Python dicts arrive, converted by `pythonize`).
    pub fn from_value(v: toml::Value) -> Result<Self> {
        Self::deserialize(v)
    }

    /// Serialise to JSON (all values are finite after validation).
    pub fn to_json(&self) -> String {
        serde_json::to_string(&self.0).expect("a validated scenario serialises")
    }

    /// Serialise to TOML.
    pub fn to_toml(&self) -> String {
        toml::to_string(&self.0).expect("a validated scenario serialises")
    }
}

impl std::ops::Deref for ValidScenario {
    type Target = Scenario;
    fn deref(&self) -> &Scenario {
        &self.0
    }
}

/// Deepest nesting of lists and tables a scenario document may have. A valid scenario needs 5
/// (`trains[0].carriages[0]` inside the document, plus a semi-active table); this leaves room and
/// keeps recursive parsers far from the end of the stack.
pub const MAX_NESTING: usize = 32;

/// Reject text whose brackets nest deeper than [`MAX_NESTING`] before any recursive parser sees
/// it (counting every `[`/`{`, also inside strings: conservative, and a scenario has no need for
/// either inside a name).
fn check_nesting(s: &str) -> Result<()> {
    let (mut depth, mut deepest) = (0usize, 0usize);
    for b in s.bytes() {
        match b {
            b'[' | b'{' => {
                depth += 1;
                deepest = deepest.max(depth);
            }
            b']' | b'}' => depth = depth.saturating_sub(1),
            _ => {}
        }
    }
    // YAML nests by indentation too; its parser has its own recursion limit.
    if deepest > MAX_NESTING {
        return Err(nesting_error(deepest));
    }
    Ok(())
}

pub(crate) fn nesting_error(depth: usize) -> Error {
    Error::rejected(
        Domain::Scenario,
        "scenario",
        format!("nesting depth {depth}"),
        format!("at most {MAX_NESTING} levels of lists and tables"),
        format!("scenario: nested {depth} levels deep; a scenario document nests at most {MAX_NESTING} levels of lists and tables"),
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::presets;

    #[test]
    fn presets_validate() {
        for name in presets::NAMES {
            let s = presets::preset(name).unwrap();
            s.validate().unwrap();
            let back = ValidScenario::from_toml_str(&s.to_toml()).unwrap();
            assert_eq!(back, s, "{name} round-trips through TOML");
            let back = ValidScenario::from_json_str(&s.to_json()).unwrap();
            assert_eq!(back, s, "{name} round-trips through JSON");
        }
    }

    #[test]
    fn unknown_field_named() {
        let e = ValidScenario::from_toml_str("[[trains]]\ncarriages = [{ mass = 1.0, masss = 2.0 }]\n").unwrap_err();
        let msg = e.to_string();
        assert!(msg.contains("masss"), "{msg}");
        assert!(msg.contains("trains[0].carriages[0]"), "{msg}");
    }

    #[test]
    fn bad_values_named() {
        let mut s = presets::preset("seed-2v2").unwrap().into_inner();
        s.trains[1].carriages[0].mass = -3.0;
        let msg = s.validate().unwrap_err().to_string();
        assert!(
            msg.contains("trains[1].carriages[0].mass") && msg.contains(">= 1 and <= 1e7 (kg)"),
            "{msg}"
        );
        let mut s = presets::preset("seed-2v2").unwrap().into_inner();
        s.resistance.mu_k = 0.2;
        assert!(s.validate().unwrap_err().to_string().contains("resistance.mu_k"));
    }

    #[test]
    fn stability_limit_rejects_and_names_largest_substep() {
        let mut s = presets::preset("default-2v2").unwrap().into_inner();
        s.contact.end_stop_stiffness = 1e12;
        s.substep = 1e-3;
        let e = s.validate().unwrap_err().to_string();
        assert!(e.contains("largest stable substep"), "{e}");
        let h = s.max_stable_substep();
        s.substep = h * 0.99;
        s.validate().unwrap();
    }

    #[test]
    fn frequency_of_two_masses_matches_analytic() {
        // Two masses m1, m2 joined by k: omega^2 = k (1/m1 + 1/m2).
        let mut s = presets::preset("seed-1v1").unwrap().into_inner();
        s.contact.stiffness = 4e6;
        let w = s.highest_natural_frequency();
        let expect = (4e6f64 * (2.0 / 80_000.0)).sqrt();
        assert!((w - expect).abs() < 1e-9 * expect, "{w} vs {expect}");
    }
}
