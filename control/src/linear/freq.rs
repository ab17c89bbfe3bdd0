//! Frequency responses of continuous and discrete systems, Bode data with
//! unwrapped phase, and logarithmic frequency grids.

use std::f64::consts::PI;

use nalgebra::{Complex, DMatrix, DVector};
use thiserror::Error;

use super::continuous::ContinuousSs;
use super::ss::DiscreteSs;
use super::tf::TransferFunction;

/// Why a frequency grid was refused.
#[derive(Debug, Error, Clone, Copy, PartialEq)]
pub enum LogSpaceError {
    /// A bound is not a positive finite frequency.
    #[error("field `{field}`: {value} Hz is not allowed (allowed: finite and > 0)")]
    Bound {
        /// `f0_hz` or `f1_hz`.
        field: &'static str,
        /// The value given.
        value: f64,
    },
}

/// A system whose complex frequency response can be evaluated.
pub trait FreqResponse {
    /// The response at `freq_hz`: `G(j2πf)` for continuous systems, `G(e^{j2πf·Ts})`
    /// for discrete ones; non-finite at a pole on the axis.
    fn freq_response(&self, freq_hz: f64) -> Complex<f64>;
}

impl FreqResponse for TransferFunction {
    fn freq_response(&self, freq_hz: f64) -> Complex<f64> {
        self.eval(Complex::new(0.0, 2.0 * PI * freq_hz))
    }
}

impl FreqResponse for ContinuousSs {
    fn freq_response(&self, freq_hz: f64) -> Complex<f64> {
        self.eval(Complex::new(0.0, 2.0 * PI * freq_hz))
    }
}

impl FreqResponse for DiscreteSs {
    fn freq_response(&self, freq_hz: f64) -> Complex<f64> {
        DiscreteSs::freq_response(self, freq_hz)
    }
}

impl DiscreteSs {
    /// `(zI - A)^-1 B` at a complex point, or `None` at a pole.
    fn resolvent_b(&self, z: Complex<f64>) -> Option<DVector<Complex<f64>>> {
        let n = self.order();
        let a = self.a_flat();
        let m = DMatrix::from_fn(n, n, |i, j| {
            let diag = if i == j { z } else { Complex::new(0.0, 0.0) };
            diag - Complex::new(a[i * n + j], 0.0)
        });
        let rhs = DVector::from_iterator(n, self.b_flat().iter().map(|&v| Complex::new(v, 0.0)));
        m.lu().solve(&rhs)
    }

    fn c_dot(&self, x: &DVector<Complex<f64>>) -> Complex<f64> {
        x.iter().zip(self.c_flat()).map(|(xi, ci)| xi * *ci).sum()
    }

    /// `G(z) = C (zI - A)^-1 B + D` at a complex point; non-finite at a pole.
    pub fn eval_z(&self, z: Complex<f64>) -> Complex<f64> {
        match self.resolvent_b(z) {
            Some(x) => self.c_dot(&x) + self.d(),
            None => Complex::new(f64::INFINITY, f64::NAN),
        }
    }

    /// The plant as the closed loop sees it: `C (zI - A)^-1 B + D z^-1`.
    ///
    /// Under the crate's timing convention the sensor reads `y(k) = C x(k) + D u(k-1)`
    /// before `u(k)` is applied, so the feedthrough arrives one sample late. Loop
    /// margins of discrete controllers with direct feedthrough use this response.
    pub fn eval_z_sensor(&self, z: Complex<f64>) -> Complex<f64> {
        match self.resolvent_b(z) {
            Some(x) => self.c_dot(&x) + self.d() / z,
            None => Complex::new(f64::INFINITY, f64::NAN),
        }
    }

    /// `G(e^{jωTs})` at `freq_hz` (ω = 2π·freq_hz).
    pub fn freq_response(&self, freq_hz: f64) -> Complex<f64> {
        self.eval_z(Complex::from_polar(1.0, 2.0 * PI * freq_hz * self.ts_s()))
    }
}

/// One point of a Bode plot.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BodePoint {
    /// Frequency in Hz.
    pub freq_hz: f64,
    /// `20 log10 |G|`.
    pub mag_db: f64,
    /// Phase of `G` in degrees, unwrapped along the grid.
    pub phase_deg: f64,
}

/// Bode data of `sys` at the given frequencies.
///
/// The phase starts at its principal value in (-180°, 180°] and then moves by
/// whole turns so that no step between neighbouring points exceeds 180°; the grid
/// must be dense enough for that to follow the true phase.
pub fn bode(sys: &impl FreqResponse, freqs_hz: &[f64]) -> Vec<BodePoint> {
    let mut out = Vec::with_capacity(freqs_hz.len());
    let mut prev: Option<f64> = None;
    for &f in freqs_hz {
        let g = sys.freq_response(f);
        let raw = g.arg().to_degrees();
        let phase_deg = match prev {
            Some(p) => raw + 360.0 * ((p - raw) / 360.0).round(),
            None => raw,
        };
        if phase_deg.is_finite() {
            prev = Some(phase_deg);
        }
        out.push(BodePoint {
            freq_hz: f,
            mag_db: 20.0 * g.norm().log10(),
            phase_deg,
        });
    }
    out
}

/// `n` frequencies from `f0_hz` to `f1_hz` (both included) equally spaced in log scale.
pub fn log_space(f0_hz: f64, f1_hz: f64, n: usize) -> Result<Vec<f64>, LogSpaceError> {
    for (field, value) in [("f0_hz", f0_hz), ("f1_hz", f1_hz)] {
        if !(value.is_finite() && value > 0.0) {
            return Err(LogSpaceError::Bound { field, value });
        }
    }
    let (l0, l1) = (f0_hz.ln(), f1_hz.ln());
    Ok(match n {
        0 => Vec::new(),
        1 => vec![f0_hz],
        _ => (0..n)
            .map(|i| {
                if i == 0 {
                    f0_hz
                } else if i + 1 == n {
                    f1_hz
                } else {
                    (l0 + (l1 - l0) * i as f64 / (n - 1) as f64).exp()
                }
            })
            .collect(),
    })
}
