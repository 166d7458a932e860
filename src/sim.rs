//! The plain simulator: one scenario, open-loop commands, time series sampled every `sample_dt`.

use crate::error::{Error, Result};
use crate::physics::{Chunk, Model};
use crate::scenario::Scenario;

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

/// Simulate `duration` seconds, sampling every `sample_dt` (a whole multiple of the substep).
pub fn simulate(sc: &Scenario, duration: f64, sample_dt: f64, controls: &Controls) -> Result<Series> {
    sc.validate()?;
    if !(duration.is_finite() && duration > 0.0) {
        return Err(Error::invalid("duration", duration, "must be a finite number > 0 (s)"));
    }
    let h = sc.substep;
    let n_sub = (sample_dt / h).round();
    if !(sample_dt.is_finite() && sample_dt > 0.0) || n_sub < 1.0 || (n_sub * h - sample_dt).abs() > 1e-9 * sample_dt {
        return Err(Error::invalid(
            "sample_dt",
            sample_dt,
            format!("must be a whole multiple (>= 1) of the scenario's substep {h} s"),
        ));
    }
    let n_sub = n_sub as usize;
    let steps = (duration / sample_dt).round().max(1.0) as usize;
    if steps > 10_000_000 {
        return Err(Error::invalid("duration", duration, "at most 1e7 samples"));
    }
    let m = Model::new(sc);
    let check = |name: &str, c: &Option<(usize, Vec<f64>)>, cols: usize| -> Result<()> {
        if let Some((rows, d)) = c {
            if *rows == 0 || d.len() != rows * cols {
                return Err(Error::BadInput(format!(
                    "controls[{name:?}] must have shape (rows, {cols}) with rows >= 1; got {} values in {rows} rows",
                    d.len()
                )));
            }
            if d.iter().any(|x| !x.is_finite()) {
                return Err(Error::BadInput(format!("controls[{name:?}] contains NaN or inf")));
            }
        }
        Ok(())
    };
    check("damping", &controls.damping, m.semi.len())?;
    check("brake", &controls.brake, m.n_trains)?;

    let mut ch = Chunk::new(&m, 1);
    let n = steps + 1;
    let mut s = Series {
        n,
        n_car: m.n_car,
        n_if: m.n_if,
        initial_energy: ch.e_initial[0],
        ..Default::default()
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
        s.balance_error.push(led.balance_error());
    };
    record(&mut s, &ch, 0.0);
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
    }
    s.a = vec![0.0; n * m.n_car];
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
