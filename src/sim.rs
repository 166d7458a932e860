//! The plain simulator: one scenario, open-loop commands, time series sampled every `sample_dt`.

use std::time::Instant;

use crate::batch::INTERRUPT_POLL;
use crate::error::{num, Domain, Error, Result};
use crate::limits;
use crate::physics::{Chunk, Model};
use crate::scenario::{check_between, substeps_per, ValidScenario};

/// Longest simulated duration, s.
pub const MAX_DURATION: f64 = 1e6;
/// Most samples in one simulation.
pub const MAX_SAMPLES: usize = 10_000_000;

/// Time series of one simulation. Matrices are row-major `[samples × columns]`.
#[derive(Debug, Clone, Default)]
pub struct Series {
    /// Samples.
    pub n: usize,
    /// Carriages.
    pub n_car: usize,
    /// Interfaces.
    pub n_if: usize,
    /// Time, s.
    pub t: Vec<f64>,
    /// Carriage centre positions, m.
    pub x: Vec<f64>,
    /// Velocities, m/s.
    pub v: Vec<f64>,
    /// Mean acceleration over the preceding sample interval, m/s² (row 0 repeats row 1).
    pub a: Vec<f64>,
    /// Interface forces (compression positive), N.
    pub force: Vec<f64>,
    /// Interface deflections (compression positive), m.
    pub deflection: Vec<f64>,
    /// Interface damping coefficients, N·s/m.
    pub damping: Vec<f64>,
    /// Brake application per carriage, 0–1.
    pub brake: Vec<f64>,
    /// Energy ledger per sample, J: kinetic, spring, damper, friction, brake, balance error.
    pub kinetic: Vec<f64>,
    /// Stored elastic energy, J.
    pub spring: Vec<f64>,
    /// Dissipated by dampers, J.
    pub e_damper: Vec<f64>,
    /// Dissipated by friction / rolling resistance, J.
    pub e_friction: Vec<f64>,
    /// Dissipated by brakes, J.
    pub e_brake: Vec<f64>,
    /// Dissipated by crush elements as permanent crush, J.
    pub e_plastic: Vec<f64>,
    /// Permanent crush of each interface, m (0 without a crush element).
    pub crush: Vec<f64>,
    /// Absorber paths.
    pub n_ab: usize,
    /// Force of each absorber path, N `[samples × absorbers]`.
    pub absorber_force: Vec<f64>,
    /// Draft-gear deflection of each absorber path, m.
    pub absorber_draft_gear: Vec<f64>,
    /// Deflection of each absorber path's crush stages (its tube or its stages in series: their
    /// permanent crush plus elastic part), m.
    pub absorber_tube: Vec<f64>,
    /// 1 once the path has sheared off, else 0.
    pub absorber_broken: Vec<f64>,
    /// Work done on each absorber path so far (the scheme's own sum), J.
    pub absorber_work: Vec<f64>,
    /// Crush stages over all absorber paths, in path order (each path's in its order).
    pub n_stage: usize,
    /// Deflection of each crush stage (its permanent crush plus its share of the path's elastic
    /// deflection beyond the draft gear), m `[samples × stages]`.
    pub absorber_stages: Vec<f64>,
    /// `kinetic + spring + dissipated − initial`, J.
    pub balance_error: Vec<f64>,
    /// Initial energy, J.
    pub initial_energy: f64,
}

/// Open-loop commands: row `k` applies from sample `k` to `k + 1`; the last row is held.
#[derive(Debug, Clone, Default)]
pub struct Controls {
    /// Damping commands, N·s/m, `[rows × n_semi]` (clipped to each range).
    pub damping: Option<(usize, Vec<f64>)>,
    /// Brake commands per train, 0–1, `[rows × n_trains]` (clipped).
    pub brake: Option<(usize, Vec<f64>)>,
}

/// Memory the series of `n` samples of model `m` take, bytes: per sample, time, x, v, a and
/// brake per carriage; force, deflection, damping and crush per interface; five per absorber
/// path and one per crush stage; seven ledger terms. Each is allocated once at its final size, so this is the
/// simulation's peak too.
pub fn series_bytes(m: &Model, n: usize) -> u64 {
    let per_sample = 8 * (1 + 4 * m.n_car + 4 * m.n_if + 5 * m.absorbers.len() + n_stages(m) + 7) as u64;
    per_sample.saturating_mul(n as u64)
}

/// Crush stages over all absorber paths of `m`.
fn n_stages(m: &Model) -> usize {
    m.absorbers.iter().map(|a| a.stages.len()).sum()
}

/// `(substeps per sample, samples after the first)` of a simulation of `duration` seconds
/// sampled every `sample_dt`, both checked.
fn sampling(sc: &ValidScenario, duration: f64, sample_dt: f64) -> Result<(usize, usize)> {
    check_between(Domain::Config, "duration", duration, 0.0, false, MAX_DURATION, "s")?;
    let n_sub = substeps_per("sample_dt", sample_dt, sc.substep)?;
    let steps = (duration / sample_dt).round().max(1.0);
    if steps > MAX_SAMPLES as f64 {
        return Err(Error::config(
            "duration",
            num(duration),
            format!("at most {} samples (duration / sample_dt)", num(MAX_SAMPLES as f64)),
        ));
    }
    Ok((n_sub, steps as usize))
}

/// Memory [`simulate`] would take for these arguments, bytes (checked as it checks them).
pub fn simulation_bytes(sc: &ValidScenario, duration: f64, sample_dt: f64) -> Result<u64> {
    let (_, steps) = sampling(sc, duration, sample_dt)?;
    Ok(series_bytes(&Model::new(sc), steps + 1))
}

/// Simulate `duration` seconds, sampling every `sample_dt` (a whole multiple of the substep).
/// Refused when the series would pass the memory limit ([`crate::limits::max_bytes`]).
pub fn simulate(sc: &ValidScenario, duration: f64, sample_dt: f64, controls: &Controls) -> Result<Series> {
    simulate_with(sc, duration, sample_dt, controls, &mut || false)
}

/// [`simulate`], asking `interrupt` at most every [`INTERRUPT_POLL`] whether to stop
/// ([`Error::Interrupted`] if it says so).
pub fn simulate_with(
    sc: &ValidScenario,
    duration: f64,
    sample_dt: f64,
    controls: &Controls,
    interrupt: &mut dyn FnMut() -> bool,
) -> Result<Series> {
    let (n_sub, steps) = sampling(sc, duration, sample_dt)?;
    let m = Model::new(sc);
    let n = steps + 1;
    limits::check_bytes("duration", num(duration), series_bytes(&m, n), "the time series")?;
    let check = |name: &str, c: &Option<(usize, Vec<f64>)>, cols: usize| -> Result<()> {
        if let Some((rows, d)) = c {
            let field = format!("controls[{name:?}]");
            if *rows == 0 || d.len() != rows * cols {
                return Err(Error::rejected(
                    Domain::Action,
                    &field,
                    format!("{} values in {rows} rows", d.len()),
                    format!("shape (rows, {cols}) with rows >= 1"),
                    format!(
                        "{field} must have shape (rows, {cols}) with rows >= 1; got {} values in {rows} rows",
                        d.len()
                    ),
                ));
            }
            if let Some(x) = d.iter().find(|x| !x.is_finite()) {
                return Err(Error::rejected(
                    Domain::Action,
                    &field,
                    x,
                    "finite numbers",
                    format!("{field} contains NaN or inf"),
                ));
            }
        }
        Ok(())
    };
    check("damping", &controls.damping, m.semi.len())?;
    check("brake", &controls.brake, m.n_trains)?;

    let mut ch = Chunk::new(&m, 1);
    // Every series at its final size, allocated once (no growth) and fallibly.
    let what = "the time series";
    let (nc, ni, na) = (n * m.n_car, n * m.n_if, n * m.absorbers.len());
    let n_stage = n_stages(&m);
    let mut s = Series {
        n,
        n_car: m.n_car,
        n_if: m.n_if,
        t: limits::try_vec(n, what)?,
        x: limits::try_vec(nc, what)?,
        v: limits::try_vec(nc, what)?,
        a: limits::try_vec(nc, what)?,
        force: limits::try_vec(ni, what)?,
        deflection: limits::try_vec(ni, what)?,
        damping: limits::try_vec(ni, what)?,
        brake: limits::try_vec(nc, what)?,
        kinetic: limits::try_vec(n, what)?,
        spring: limits::try_vec(n, what)?,
        e_damper: limits::try_vec(n, what)?,
        e_friction: limits::try_vec(n, what)?,
        e_brake: limits::try_vec(n, what)?,
        e_plastic: limits::try_vec(n, what)?,
        crush: limits::try_vec(ni, what)?,
        n_ab: m.absorbers.len(),
        absorber_force: limits::try_vec(na, what)?,
        absorber_draft_gear: limits::try_vec(na, what)?,
        absorber_tube: limits::try_vec(na, what)?,
        absorber_broken: limits::try_vec(na, what)?,
        absorber_work: limits::try_vec(na, what)?,
        n_stage,
        absorber_stages: limits::try_vec(n * n_stage, what)?,
        balance_error: limits::try_vec(n, what)?,
        initial_energy: ch.e_initial[0],
    };
    let record = |s: &mut Series, ch: &Chunk, t: f64| {
        s.t.push(t);
        s.x.extend_from_slice(&ch.x);
        s.v.extend_from_slice(&ch.v);
        s.force.extend_from_slice(&ch.force);
        s.deflection.extend_from_slice(&ch.delta);
        s.damping.extend_from_slice(&ch.c);
        s.brake.extend_from_slice(&ch.u);
        let led = ch.ledger(&m, 0);
        s.kinetic.push(led.kinetic);
        s.spring.push(led.spring);
        s.e_damper.push(led.damper);
        s.e_friction.push(led.friction);
        s.e_brake.push(led.brake);
        s.e_plastic.push(led.plastic);
        let base = s.crush.len();
        s.crush.resize(base + m.n_if, 0.0);
        for (q, cr) in m.crush.iter().enumerate() {
            s.crush[base + cr.j] = ch.crush_p[q];
        }
        for st in &ch.absorber {
            s.absorber_force.push(st.f);
            s.absorber_draft_gear.push(st.u_dg);
            s.absorber_tube.push(st.p + st.e);
            s.absorber_broken.push(f64::from(u8::from(st.broken)));
            s.absorber_work.push(st.work);
        }
        for (ab, st) in m.absorbers.iter().zip(&ch.absorber) {
            for (sm, &c) in ab.stages.iter().zip(&st.crush) {
                s.absorber_stages.push(c + sm.share * st.e);
            }
        }
        s.balance_error.push(led.balance_error());
    };
    record(&mut s, &ch, 0.0);
    let mut last_poll = Instant::now();
    for k in 0..steps {
        if let Some((rows, d)) = &controls.damping {
            let r = k.min(rows - 1);
            for (q, &j) in m.semi.iter().enumerate() {
                ch.set_damping(&m, 0, j, d[r * m.semi.len() + q]);
            }
        }
        if let Some((rows, d)) = &controls.brake {
            let r = k.min(rows - 1);
            for t in 0..m.n_trains {
                ch.set_brake(0, t, d[r * m.n_trains + t]);
            }
        }
        ch.advance(&m, n_sub);
        record(&mut s, &ch, (k + 1) as f64 * sample_dt);
        if last_poll.elapsed() >= INTERRUPT_POLL {
            last_poll = Instant::now();
            if interrupt() {
                return Err(Error::Interrupted);
            }
        }
    }
    s.a.resize(nc, 0.0);
    for k in 1..n {
        for i in 0..m.n_car {
            s.a[k * m.n_car + i] = (s.v[k * m.n_car + i] - s.v[(k - 1) * m.n_car + i]) / sample_dt;
        }
    }
    for i in 0..m.n_car {
        s.a[i] = s.a[m.n_car + i];
    }
    Ok(s)
}
