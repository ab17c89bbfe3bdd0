//! The frequency response of a model's linear chain, as the simulated stage realises
//! it: from the hysteresis output `w` to the sensor (before its static polynomial),
//!
//! `H(z) = gain · z⁻ᵈ · Π M_i(z) · (G(z) + Σ modes + Σ creep + Σ log creep)`,
//!
//! each element the ZOH discretisation the stage runs (so the Bode plot of a model is
//! the response of its simulation). The cross-coupling paths start at other inputs
//! and are not part of it.

use nalgebra::Complex;

use super::{Mode, Series, mode_zoh, structural_zoh};
use crate::model::Model;

/// `C (zI − A)⁻¹ B` of a two-state recursion.
fn two_state(a: &[[f64; 2]; 2], b: &[f64; 2], c: &[f64; 2], z: Complex<f64>) -> Complex<f64> {
    // (zI − A)⁻¹ = adj / det for a 2 × 2 matrix.
    let (m00, m01, m10, m11) = (z - a[0][0], -a[0][1], -a[1][0], z - a[1][1]);
    let det = m00 * m11 - m01 * m10;
    let x0 = (m11 * b[0] - m01 * b[1]) / det;
    let x1 = (-m10 * b[0] + m00 * b[1]) / det;
    x0 * c[0] + x1 * c[1]
}

impl Mode {
    fn response(&self, z: Complex<f64>) -> Complex<f64> {
        two_state(&self.a, &self.b, &self.c, z)
    }
}

impl Series {
    fn response(&self, z: Complex<f64>) -> Complex<f64> {
        two_state(&self.a, &self.b, &self.c, z) + self.d
    }
}

/// `1 − a` over `z − a`: a lag `s(k+1) = a s(k) + (1 − a) w(k)` read as `s(k)`.
fn lag(ts_s: f64, tau_s: f64, z: Complex<f64>) -> Complex<f64> {
    let a = (-ts_s / tau_s).exp();
    (1.0 - a) / (z - a)
}

/// The linear chain's response at `freq_hz` (input delay, structural modes, dynamics
/// and every parallel branch, gain error), in output unit per unit of `w`.
pub fn linear_chain_response(model: &Model, freq_hz: f64) -> Complex<f64> {
    let ts_s = 1.0 / model.sample_rate_hz();
    let x = model.extensions();
    let z = Complex::from_polar(1.0, 2.0 * std::f64::consts::PI * freq_hz * ts_s);
    let mut h = model.dynamics().freq_response(freq_hz);
    h += x
        .resonances
        .iter()
        .filter_map(|r| mode_zoh(r, ts_s))
        .map(|m| m.response(z))
        .sum::<Complex<f64>>();
    h += x
        .creep
        .iter()
        .map(|c| c.gain * lag(ts_s, c.tau_s, z))
        .sum::<Complex<f64>>();
    if let Some(l) = &x.log_creep {
        h += l
            .terms()
            .iter()
            .map(|t| t.gain * lag(ts_s, t.tau_s, z))
            .sum::<Complex<f64>>();
    }
    for m in x
        .structural_modes
        .iter()
        .filter_map(|m| structural_zoh(m, ts_s))
    {
        h *= m.response(z);
    }
    h * x.gain * z.powi(-(x.input_delay as i32))
}
