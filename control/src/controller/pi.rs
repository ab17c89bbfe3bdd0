//! Discrete PI feedback of 001 (`C(s) = (Kp s + Ki)/s`, Table 1), backward Euler.
//!
//! The discrete form is `C(z) = kp + ki·Ts·z/(z − 1)`, i.e.
//! `u(k) = kp·e(k) + ki·Ts·Σ_{j≤k} e(j)`: the integral includes the current error,
//! so the controller has direct feedthrough `kp + ki·Ts`. The discrete margins are
//! computed elsewhere from exactly this form; keep the two in step.

use thiserror::Error;

/// Why a [`PiConfig`] was refused.
#[derive(Debug, Error, Clone, Copy, PartialEq)]
pub enum PiConfigError {
    /// The proportional gain is negative or not finite.
    #[error("field `kp`: {0} is not allowed (allowed: finite and >= 0)")]
    Kp(f64),
    /// The integral gain is negative or not finite.
    #[error("field `ki`: {0} is not allowed (allowed: finite and >= 0, in 1/s)")]
    Ki(f64),
    /// The sample time is not positive and finite.
    #[error("field `ts_s`: {0} is not allowed (allowed: finite and > 0)")]
    SampleTime(f64),
}

/// Validated gains of a discrete PI controller.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PiConfig {
    kp: f64,
    ki: f64,
    ts_s: f64,
}

impl PiConfig {
    /// Validates `kp` (001 `K_p`), `ki` (001 `K_i`, 1/s) and the sample time `ts_s`.
    pub fn new(kp: f64, ki: f64, ts_s: f64) -> Result<Self, PiConfigError> {
        if !(kp.is_finite() && kp >= 0.0) {
            return Err(PiConfigError::Kp(kp));
        }
        if !(ki.is_finite() && ki >= 0.0) {
            return Err(PiConfigError::Ki(ki));
        }
        if !(ts_s.is_finite() && ts_s > 0.0) {
            return Err(PiConfigError::SampleTime(ts_s));
        }
        Ok(Self { kp, ki, ts_s })
    }

    /// Proportional gain `K_p` of 001.
    pub fn kp(&self) -> f64 {
        self.kp
    }

    /// Integral gain `K_i` of 001, in 1/s.
    pub fn ki(&self) -> f64 {
        self.ki
    }

    /// Sample time in seconds.
    pub fn ts_s(&self) -> f64 {
        self.ts_s
    }
}

/// Discrete PI controller `u(k) = kp·e(k) + ki·Ts·Σ_{j≤k} e(j)`.
#[derive(Debug, Clone, PartialEq)]
pub struct Pi {
    cfg: PiConfig,
    ki_ts: f64,
    integral: f64,
    /// `e(k−1)`, kept for the bumpless transfer of [`Pi::adopt_state`].
    e_prev: f64,
}

impl Pi {
    /// A PI controller with zero integral state.
    pub fn new(cfg: PiConfig) -> Self {
        Self {
            cfg,
            ki_ts: cfg.ki * cfg.ts_s,
            integral: 0.0,
            e_prev: 0.0,
        }
    }

    /// The gains this controller was built with.
    pub fn config(&self) -> &PiConfig {
        &self.cfg
    }

    /// Returns `u(k)` for the error `e(k)` and accumulates it.
    #[inline]
    pub fn update(&mut self, e: f64) -> f64 {
        self.integral += self.ki_ts * e;
        self.e_prev = e;
        self.cfg.kp * e + self.integral
    }

    /// Takes back the last update's integration of `e(k)`: the integral holds at
    /// `ki·Ts·Σ_{j<k} e(j)` (conditional integration, the anti-windup of
    /// [`crate::controller::PiLoop::with_amplifier`]). Call it at most once after each
    /// [`update`](Self::update), with the same `e`.
    #[inline]
    pub fn hold(&mut self, e: f64) {
        self.integral -= self.ki_ts * e;
    }

    /// The integral part `ki·Ts·Σ e` after the last update.
    pub fn integral(&self) -> f64 {
        self.integral
    }

    /// The error `e(k−1)` of the last update (0 before the first).
    pub fn last_error(&self) -> f64 {
        self.e_prev
    }

    /// The output `u(k−1) = kp·e(k−1) + ki·Ts·Σ_{j≤k−1} e(j)` of the last update.
    pub fn last_output(&self) -> f64 {
        self.cfg.kp * self.e_prev + self.integral
    }

    /// Bumpless transfer from a running controller `old` with other gains.
    ///
    /// Takes over `e(k−1)` and sets the integral to `I_old + (kp_old − kp)·e(k−1)`,
    /// so that [`Pi::last_output`] equals `old`'s: the next output is
    /// `u(k−1) + kp·(e(k) − e(k−1)) + ki·Ts·e(k)`, with no jump from the change of `kp`.
    pub fn adopt_state(&mut self, old: &Pi) {
        self.e_prev = old.e_prev;
        self.integral = old.integral + (old.cfg.kp - self.cfg.kp) * old.e_prev;
    }

    /// Clears the integral and the last error.
    pub fn reset(&mut self) {
        self.integral = 0.0;
        self.e_prev = 0.0;
    }
}
