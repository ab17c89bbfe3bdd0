//! Zero-vibration (ZV) input shaper of 001 (eqs 4-6, 20), designed from one
//! vibration mode and realised as a two-tap discrete filter.
//!
//! The continuous shaper `IS(s) = A1 + A2·e^{−s·t2}` has a delay `t2 = π/ωd` that is
//! rarely a whole number of samples (5.33 samples for 001's 1878 Hz mode at
//! 20 kHz). [`DelayMode::Interpolate`] splits the delayed impulse between the two
//! neighbouring samples (linear interpolation of the delayed input), which keeps
//! the shaper's zero within a fraction of a sample of the mode; [`DelayMode::Round`]
//! moves it to the nearest whole sample, as 001's Remark 2 describes.

use std::f64::consts::PI;
use thiserror::Error;

/// Longest delay a discrete shaper may hold, in samples; it bounds the ring buffer
/// allocated in [`ZvShaper::new`] (one second at 100 kHz).
pub const MAX_DELAY_SAMPLES: usize = 100_000;

/// Why a [`ZvShaperDesign`] was refused.
#[derive(Debug, Error, Clone, Copy, PartialEq)]
pub enum ZvShaperDesignError {
    /// The natural frequency is not positive and finite.
    #[error("field `freq_hz`: {0} is not allowed (allowed: finite and > 0)")]
    Frequency(f64),
    /// The damping ratio is outside `[0, 1)`.
    #[error("field `zeta`: {0} is not allowed (allowed: 0 <= zeta < 1)")]
    Damping(f64),
    /// An impulse amplitude is not positive and finite.
    #[error("field `{field}`: {value} is not allowed (allowed: finite and > 0)")]
    Amplitude {
        /// `a1` or `a2`.
        field: &'static str,
        /// The refused value.
        value: f64,
    },
    /// The amplitudes do not add up to one (the shaper's DC gain).
    #[error("field `a2`: a1 + a2 = {0} is not allowed (allowed: |a1 + a2 - 1| <= 1e-6)")]
    AmplitudeSum(f64),
    /// The delay of the second impulse is not positive and finite.
    #[error("field `t2_s`: {0} is not allowed (allowed: finite and > 0)")]
    Delay(f64),
}

/// Why a [`ZvShaper`] could not be built from a design.
#[derive(Debug, Error, Clone, Copy, PartialEq)]
pub enum ZvShaperError {
    /// The sample time is not positive and finite.
    #[error("field `ts_s`: {0} is not allowed (allowed: finite and > 0)")]
    SampleTime(f64),
    /// The delay `t2/ts` is longer than the ring buffer may be.
    #[error(
        "field `ts_s`: t2/ts = {delay_samples} samples is not allowed (allowed: <= {max} samples)"
    )]
    DelayTooLong {
        /// The requested delay in samples.
        delay_samples: f64,
        /// [`MAX_DELAY_SAMPLES`].
        max: usize,
    },
}

/// How a fractional delay `t2/Ts` is realised.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum DelayMode {
    /// Linear interpolation between the two neighbouring delayed samples.
    #[default]
    Interpolate,
    /// The nearest whole number of samples.
    Round,
}

/// The continuous ZV shaper `IS(s) = a1 + a2·e^{−s·t2}` (001 eq 6).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ZvShaperDesign {
    a1: f64,
    a2: f64,
    t2_s: f64,
}

impl ZvShaperDesign {
    /// Eq. (5) of 001 from the mode's natural frequency `freq_hz` (ωn/2π) and damping `zeta`:
    /// `K = exp(−ζπ/√(1−ζ²))`, `A1 = 1/(1+K)`, `A2 = K/(1+K)`, `t2 = π/ωd`, `ωd = ωn√(1−ζ²)`.
    pub fn from_mode(freq_hz: f64, zeta: f64) -> Result<Self, ZvShaperDesignError> {
        if !(freq_hz.is_finite() && freq_hz > 0.0) {
            return Err(ZvShaperDesignError::Frequency(freq_hz));
        }
        if !(zeta.is_finite() && (0.0..1.0).contains(&zeta)) {
            return Err(ZvShaperDesignError::Damping(zeta));
        }
        let root = (1.0 - zeta * zeta).sqrt();
        let k = (-zeta * PI / root).exp();
        let wd = 2.0 * PI * freq_hz * root;
        Self::from_parts(1.0 / (1.0 + k), k / (1.0 + k), PI / wd)
    }

    /// A shaper from printed amplitudes and delay, e.g. 001 eq 20 (`0.5334`, `0.4666`, `2.6641e-4`).
    pub fn from_parts(a1: f64, a2: f64, t2_s: f64) -> Result<Self, ZvShaperDesignError> {
        for (field, value) in [("a1", a1), ("a2", a2)] {
            if !(value.is_finite() && value > 0.0) {
                return Err(ZvShaperDesignError::Amplitude { field, value });
            }
        }
        if (a1 + a2 - 1.0).abs() > 1e-6 {
            return Err(ZvShaperDesignError::AmplitudeSum(a1 + a2));
        }
        if !(t2_s.is_finite() && t2_s > 0.0) {
            return Err(ZvShaperDesignError::Delay(t2_s));
        }
        Ok(Self { a1, a2, t2_s })
    }

    /// `A1` of 001 eq 5, the amplitude of the undelayed impulse.
    pub fn a1(&self) -> f64 {
        self.a1
    }

    /// `A2` of 001 eq 5, the amplitude of the delayed impulse.
    pub fn a2(&self) -> f64 {
        self.a2
    }

    /// `t2` of 001 eq 5, the delay of the second impulse in seconds.
    pub fn t2_s(&self) -> f64 {
        self.t2_s
    }
}

/// A discrete ZV shaper `w(k) = a1·u(k) + w1·u(k−j1) + w2·u(k−j2)` over a ring buffer.
#[derive(Debug, Clone, PartialEq)]
pub struct ZvShaper {
    design: ZvShaperDesign,
    ts_s: f64,
    mode: DelayMode,
    delay_samples: f64,
    taps: [(usize, f64); 2],
    buf: Vec<f64>,
    pos: usize,
}

impl ZvShaper {
    /// Discretises `design` at `ts_s` with the delay `t2/ts` realised as `mode`.
    pub fn new(design: ZvShaperDesign, ts_s: f64, mode: DelayMode) -> Result<Self, ZvShaperError> {
        if !(ts_s.is_finite() && ts_s > 0.0) {
            return Err(ZvShaperError::SampleTime(ts_s));
        }
        let delay_samples = design.t2_s / ts_s;
        if delay_samples > MAX_DELAY_SAMPLES as f64 {
            return Err(ZvShaperError::DelayTooLong {
                delay_samples,
                max: MAX_DELAY_SAMPLES,
            });
        }
        let taps = match mode {
            DelayMode::Interpolate => {
                let m = delay_samples.floor();
                let f = delay_samples - m;
                let m = m as usize;
                [(m, design.a2 * (1.0 - f)), (m + 1, design.a2 * f)]
            }
            DelayMode::Round => [(delay_samples.round() as usize, design.a2), (0, 0.0)],
        };
        let len = taps[0].0.max(taps[1].0) + 1;
        Ok(Self {
            design,
            ts_s,
            mode,
            delay_samples,
            taps,
            buf: vec![0.0; len],
            pos: 0,
        })
    }

    /// The continuous design this shaper realises.
    pub fn design(&self) -> &ZvShaperDesign {
        &self.design
    }

    /// Sample time in seconds.
    pub fn ts_s(&self) -> f64 {
        self.ts_s
    }

    /// How the fractional delay is realised.
    pub fn mode(&self) -> DelayMode {
        self.mode
    }

    /// The exact delay `t2/ts` in samples (before interpolation or rounding).
    pub fn delay_samples(&self) -> f64 {
        self.delay_samples
    }

    /// The filter's impulse response `h(0..)` (its taps laid out; allocates, not for the hot path).
    pub fn impulse_response(&self) -> Vec<f64> {
        let mut h = vec![0.0; self.buf.len()];
        h[0] = self.design.a1;
        for &(j, w) in &self.taps {
            h[j] += w;
        }
        h
    }

    /// Returns the shaped `w(k)` for the input `u(k)`.
    #[inline]
    pub fn apply(&mut self, u: f64) -> f64 {
        let len = self.buf.len();
        self.buf[self.pos] = u;
        let mut w = self.design.a1 * u;
        for &(j, wj) in &self.taps {
            // `j < len`, so one conditional subtraction replaces a modulo.
            let idx = if self.pos >= j {
                self.pos - j
            } else {
                self.pos + len - j
            };
            w += wj * self.buf[idx];
        }
        self.pos = if self.pos + 1 == len { 0 } else { self.pos + 1 };
        w
    }

    /// The input `u(k−j)` held in the delay line after sample `k − 1`, `1 <= j <= len`.
    #[inline]
    fn past(&self, j: usize) -> f64 {
        let len = self.buf.len();
        self.buf[(self.pos + len - j) % len]
    }

    /// Takes over `old`'s past inputs for a parameter swap; returns whether they cover this delay line.
    ///
    /// The past inputs are the same signal whatever the design, so `old` (another
    /// design, same sample time) gives as many of them as its own delay line holds;
    /// older ones are set to the oldest it holds, as if the input had been steady
    /// before. No allocation.
    pub fn adopt_history(&mut self, old: &ZvShaper) -> bool {
        let (len, old_len) = (self.buf.len(), old.buf.len());
        for j in 1..=len {
            self.buf[len - j] = old.past(j.min(old_len));
        }
        self.pos = 0;
        old_len >= len
    }

    /// Fills the delay line as if the input had been `u` for ever (the output is then `u`).
    ///
    /// For a shaper added to a running loop: its unit DC gain then leaves a steady
    /// command unchanged instead of dropping it to `a1·u`.
    pub fn fill_history(&mut self, u: f64) {
        self.buf.fill(u);
        self.pos = 0;
    }

    /// Clears the delay line (all past inputs zero).
    pub fn reset(&mut self) {
        self.buf.fill(0.0);
        self.pos = 0;
    }
}
