//! Integral error compensation of 000 (eqs 28-29), as a discrete integrator.
//!
//! 000 writes `Δu_e(k) = K_i (r(k) − y(k))` and adds it to the MPC output `u(k)`.
//! Read literally as a proportional term, `K_i = 350` (or 595) on an error in µm
//! would make the loop diverge at once; the term is an integral ("integral type
//! error compensation"), so this crate uses the discrete integrator
//! `u_i(k) = u_i(k−1) + K_i·Ts·e(k)`, `e(k) = r(k) − y(k)`, `u_i(−1) = 0`
//! (backward Euler, the current error included), with `K_i` in 1/s.

use thiserror::Error;

/// Why an [`IntegralConfig`] was refused.
#[derive(Debug, Error, Clone, Copy, PartialEq)]
pub enum IntegralConfigError {
    /// The gain is negative or not finite.
    #[error("field `ki`: {0} is not allowed (allowed: finite and >= 0, in 1/s)")]
    Ki(f64),
    /// The sample time is not positive and finite.
    #[error("field `ts_s`: {0} is not allowed (allowed: finite and > 0)")]
    SampleTime(f64),
}

/// Validated gain of the integral error compensation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct IntegralConfig {
    ki: f64,
    ts_s: f64,
}

impl IntegralConfig {
    /// Validates `ki` (`K_i` of 000 eq 28, in 1/s) and the sample time `ts_s`.
    pub fn new(ki: f64, ts_s: f64) -> Result<Self, IntegralConfigError> {
        if !(ki.is_finite() && ki >= 0.0) {
            return Err(IntegralConfigError::Ki(ki));
        }
        if !(ts_s.is_finite() && ts_s > 0.0) {
            return Err(IntegralConfigError::SampleTime(ts_s));
        }
        Ok(Self { ki, ts_s })
    }

    /// `K_i` of 000 eq 28, in 1/s.
    pub fn ki(&self) -> f64 {
        self.ki
    }

    /// Sample time in seconds.
    pub fn ts_s(&self) -> f64 {
        self.ts_s
    }
}

/// The running integral `u_i(k) = u_i(k−1) + K_i·Ts·(r(k) − y(k))` (000 eqs 28-29).
#[derive(Debug, Clone, PartialEq)]
pub struct IntegralCompensator {
    cfg: IntegralConfig,
    ki_ts: f64,
    ui: f64,
}

impl IntegralCompensator {
    /// A compensator with `u_i(−1) = 0`.
    pub fn new(cfg: IntegralConfig) -> Self {
        Self {
            cfg,
            ki_ts: cfg.ki * cfg.ts_s,
            ui: 0.0,
        }
    }

    /// The gain this compensator was built with.
    pub fn config(&self) -> &IntegralConfig {
        &self.cfg
    }

    /// Accumulates `e(k) = r − y` and returns `u_i(k)`.
    #[inline]
    pub fn update(&mut self, r: f64, y: f64) -> f64 {
        self.ui += self.ki_ts * (r - y);
        self.ui
    }

    /// `K_i·Ts`, the gain on each sample's error.
    #[inline]
    pub fn ki_ts(&self) -> f64 {
        self.ki_ts
    }

    /// `u_i` after the last update.
    pub fn value(&self) -> f64 {
        self.ui
    }

    /// Sets `u_i(k−1)`, e.g. to take over a running compensator's value in a parameter swap.
    pub fn set_value(&mut self, ui: f64) {
        self.ui = ui;
    }

    /// Returns to `u_i = 0`.
    pub fn reset(&mut self) {
        self.ui = 0.0;
    }
}
