//! Frequency-domain models of the loop elements of 001 for margin computations:
//! PI controllers and ZV input shapers, continuous and discrete, and pure delays.
//!
//! These evaluate transfer functions only; the per-sample controllers live in
//! [`crate::controller`].

use nalgebra::Complex;
use thiserror::Error;

/// Why a loop element was refused.
#[derive(Debug, Error, Clone, Copy, PartialEq)]
pub enum LoopPartError {
    /// A gain or amplitude is NaN or infinite.
    #[error("field `{field}`: {value} is not allowed (allowed: any finite number)")]
    NotFinite {
        /// Which parameter.
        field: &'static str,
        /// The value given.
        value: f64,
    },
    /// A time is negative or not finite.
    #[error("field `t2_s`: {0} s is not allowed (allowed: finite and >= 0)")]
    Delay(f64),
    /// The sample time is not a positive finite number.
    #[error("field `ts_s`: {0} is not allowed (allowed: finite and > 0)")]
    SampleTime(f64),
}

fn finite(field: &'static str, value: f64) -> Result<(), LoopPartError> {
    if value.is_finite() {
        Ok(())
    } else {
        Err(LoopPartError::NotFinite { field, value })
    }
}

fn sample_time(ts_s: f64) -> Result<(), LoopPartError> {
    if ts_s.is_finite() && ts_s > 0.0 {
        Ok(())
    } else {
        Err(LoopPartError::SampleTime(ts_s))
    }
}

/// A pure delay `e^{-s τ}` at a complex point.
pub fn delay(s: Complex<f64>, tau_s: f64) -> Complex<f64> {
    (-s * tau_s).exp()
}

/// Continuous PI `C(s) = kp + ki / s = (kp s + ki) / s` (001 Table 1).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PiTf {
    kp: f64,
    ki: f64,
}

impl PiTf {
    /// Proportional gain `kp` and integral gain `ki` (1/s).
    pub fn new(kp: f64, ki: f64) -> Result<Self, LoopPartError> {
        finite("kp", kp)?;
        finite("ki", ki)?;
        Ok(Self { kp, ki })
    }

    /// `C(s)`.
    pub fn eval(&self, s: Complex<f64>) -> Complex<f64> {
        s.inv() * self.ki + self.kp
    }
}

/// Discrete PI with a backward-Euler integrator, `C(z) = kp + ki·ts_s·z / (z - 1)`,
/// i.e. `u(k) = kp e(k) + ki ts_s Σ_{j≤k} e(j)`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DiscretePiTf {
    kp: f64,
    ki: f64,
    ts_s: f64,
}

impl DiscretePiTf {
    /// Gains `kp`, `ki` (1/s) and the sample time.
    pub fn new(kp: f64, ki: f64, ts_s: f64) -> Result<Self, LoopPartError> {
        finite("kp", kp)?;
        finite("ki", ki)?;
        sample_time(ts_s)?;
        Ok(Self { kp, ki, ts_s })
    }

    /// `C(z)`.
    pub fn eval(&self, z: Complex<f64>) -> Complex<f64> {
        z / (z - 1.0) * (self.ki * self.ts_s) + self.kp
    }
}

/// Zero-vibration input shaper `IS(s) = A1 + A2 e^{-s t2}` (001 eq. 6).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ZvTf {
    a1: f64,
    a2: f64,
    t2_s: f64,
}

impl ZvTf {
    /// Amplitudes `a1`, `a2` and the second impulse time `t2_s` (001 eq. 5).
    pub fn new(a1: f64, a2: f64, t2_s: f64) -> Result<Self, LoopPartError> {
        finite("a1", a1)?;
        finite("a2", a2)?;
        if !(t2_s.is_finite() && t2_s >= 0.0) {
            return Err(LoopPartError::Delay(t2_s));
        }
        Ok(Self { a1, a2, t2_s })
    }

    /// `IS(s)`.
    pub fn eval(&self, s: Complex<f64>) -> Complex<f64> {
        delay(s, self.t2_s) * self.a2 + self.a1
    }

    /// The discrete counterpart at sample time `ts_s`.
    pub fn discretise(&self, ts_s: f64) -> Result<DiscreteZvTf, LoopPartError> {
        sample_time(ts_s)?;
        let ratio = self.t2_s / ts_s;
        let m = ratio.floor();
        if !m.is_finite() || m > u32::MAX as f64 {
            return Err(LoopPartError::SampleTime(ts_s));
        }
        Ok(DiscreteZvTf {
            a1: self.a1,
            a2: self.a2,
            m: m as u32,
            f: ratio - m,
        })
    }
}

/// Discrete ZV shaper `A1 + A2 z^{-m} ((1 - f) + f z^{-1})`: the delay `t2 / ts = m + f`
/// with its fractional part by linear interpolation between two samples.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DiscreteZvTf {
    a1: f64,
    a2: f64,
    m: u32,
    f: f64,
}

impl DiscreteZvTf {
    /// Whole samples of delay `m`.
    pub fn m(&self) -> u32 {
        self.m
    }

    /// Fractional sample `f` in [0, 1).
    pub fn f(&self) -> f64 {
        self.f
    }

    /// `IS(z)`.
    pub fn eval(&self, z: Complex<f64>) -> Complex<f64> {
        let zi = z.inv();
        zi.powu(self.m) * (zi * self.f + (1.0 - self.f)) * self.a2 + self.a1
    }
}
