//! Reference trajectories of both papers as validated specifications.
//!
//! Every reference is built once by a `new` that checks its fields, and then
//! yields a sample vector with [`Reference::samples`] (the loop needs future
//! samples for preview, so whole vectors are generated up front) and, where the
//! signal is analytic, its value at any time with [`Reference::value_at`].
//! Sample `k` is the value at `t = k·ts_s`.
//!
//! References also have a one-line text form, `kind:key=value,key=value`, parsed
//! by [`FromStr`](std::str::FromStr) and written by [`Display`](std::fmt::Display):
//!
//! ```
//! use control::reference::Reference;
//! let r: Reference = "sine:amp_um=25,freq_hz=1,offset_um=25".parse().unwrap();
//! assert!((r.value_at(0.25).unwrap() - 50.0).abs() < 1e-12);
//! assert_eq!(r.to_string().parse::<Reference>().unwrap(), r);
//! ```

mod parse;

pub use parse::ParseReferenceError;

use std::f64::consts::PI;

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use rustfft::FftPlanner;
use rustfft::num_complex::Complex64;
use thiserror::Error;

/// A reference field outside its allowed range.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum ReferenceError {
    /// A numeric field is out of range.
    #[error("field `{field}`: {value} is not allowed (allowed: {allowed})")]
    OutOfRange {
        /// Field name, as in the text form.
        field: &'static str,
        /// The rejected value.
        value: f64,
        /// The allowed range, in words.
        allowed: &'static str,
    },
    /// A list field is empty.
    #[error("field `{0}`: an empty list is not allowed (allowed: at least one entry)")]
    EmptyList(&'static str),
}

/// Why samples could not be generated.
#[derive(Debug, Error, Clone, Copy, PartialEq)]
pub enum SamplesError {
    /// The sample time is not a positive finite number.
    #[error("field `ts_s`: {0} is not allowed (allowed: finite and > 0)")]
    SampleTime(f64),
}

/// The range a numeric field must lie in.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Range {
    Finite,
    Positive,
    NonNegative,
}

impl Range {
    fn contains(self, value: f64) -> bool {
        value.is_finite()
            && match self {
                Range::Finite => true,
                Range::Positive => value > 0.0,
                Range::NonNegative => value >= 0.0,
            }
    }
    fn text(self) -> &'static str {
        match self {
            Range::Finite => "any finite number",
            Range::Positive => "finite and > 0",
            Range::NonNegative => "finite and >= 0",
        }
    }
}

fn check(field: &'static str, value: f64, allowed: Range) -> Result<(), ReferenceError> {
    if allowed.contains(value) {
        Ok(())
    } else {
        Err(ReferenceError::OutOfRange {
            field,
            value,
            allowed: allowed.text(),
        })
    }
}

/// `offset_um + amp_um · sin(2π freq_hz t + phase_rad)`.
#[derive(Debug, Clone, PartialEq)]
pub struct Sine {
    amp_um: f64,
    freq_hz: f64,
    offset_um: f64,
    phase_rad: f64,
}

impl Sine {
    /// Validates a sine: `amp_um >= 0`, `freq_hz > 0`, offset and phase finite.
    pub fn new(
        amp_um: f64,
        freq_hz: f64,
        offset_um: f64,
        phase_rad: f64,
    ) -> Result<Self, ReferenceError> {
        check("amp_um", amp_um, Range::NonNegative)?;
        check("freq_hz", freq_hz, Range::Positive)?;
        check("offset_um", offset_um, Range::Finite)?;
        check("phase_rad", phase_rad, Range::Finite)?;
        Ok(Self {
            amp_um,
            freq_hz,
            offset_um,
            phase_rad,
        })
    }
    /// Amplitude.
    pub fn amp_um(&self) -> f64 {
        self.amp_um
    }
    /// Frequency.
    pub fn freq_hz(&self) -> f64 {
        self.freq_hz
    }
    /// Offset added to the sine.
    pub fn offset_um(&self) -> f64 {
        self.offset_um
    }
    /// Phase at `t = 0`.
    pub fn phase_rad(&self) -> f64 {
        self.phase_rad
    }
    /// The value at time `t_s`.
    pub fn value_at(&self, t_s: f64) -> f64 {
        self.offset_um + self.amp_um * (2.0 * PI * self.freq_hz * t_s + self.phase_rad).sin()
    }
}

/// Eq. (32) of 000, scaled: `scale · [0.77(1 − cos(2π f t/9)) + 0.69(1 − cos(10π f t/9)) + 1.05(1 − cos(2π f t))]`
/// with `f = f_max_hz`.
///
/// The unscaled signal starts at 0, has period `9/f_max_hz` and peaks at 5.02.
#[derive(Debug, Clone, PartialEq)]
pub struct ComplexSignal {
    f_max_hz: f64,
    scale: f64,
}

impl ComplexSignal {
    /// Validates the signal: `f_max_hz > 0`, `scale` finite.
    pub fn new(f_max_hz: f64, scale: f64) -> Result<Self, ReferenceError> {
        check("f_max_hz", f_max_hz, Range::Positive)?;
        check("scale", scale, Range::Finite)?;
        Ok(Self { f_max_hz, scale })
    }
    /// The highest frequency component `f_max`.
    pub fn f_max_hz(&self) -> f64 {
        self.f_max_hz
    }
    /// The factor applied to eq. (32).
    pub fn scale(&self) -> f64 {
        self.scale
    }
    /// The value at time `t_s`.
    pub fn value_at(&self, t_s: f64) -> f64 {
        let w = 2.0 * PI * self.f_max_hz * t_s;
        self.scale
            * (0.77 * (1.0 - (w / 9.0).cos())
                + 0.69 * (1.0 - (5.0 * w / 9.0).cos())
                + 1.05 * (1.0 - w.cos()))
    }
}

/// `initial_um` before `time_s`, `final_um` from `time_s` on.
#[derive(Debug, Clone, PartialEq)]
pub struct Step {
    time_s: f64,
    initial_um: f64,
    final_um: f64,
}

impl Step {
    /// Validates a step: `time_s >= 0`, levels finite.
    pub fn new(time_s: f64, initial_um: f64, final_um: f64) -> Result<Self, ReferenceError> {
        check("time_s", time_s, Range::NonNegative)?;
        check("initial_um", initial_um, Range::Finite)?;
        check("final_um", final_um, Range::Finite)?;
        Ok(Self {
            time_s,
            initial_um,
            final_um,
        })
    }
    /// The step time.
    pub fn time_s(&self) -> f64 {
        self.time_s
    }
    /// The level before the step.
    pub fn initial_um(&self) -> f64 {
        self.initial_um
    }
    /// The level after the step.
    pub fn final_um(&self) -> f64 {
        self.final_um
    }
    /// The value at time `t_s`.
    pub fn value_at(&self, t_s: f64) -> f64 {
        if t_s < self.time_s {
            self.initial_um
        } else {
            self.final_um
        }
    }
}

/// Triangles of growing (or any) amplitude, one per period, as in Fig. 10 of 001.
///
/// Period `i` (of length `1/freq_hz`) rises linearly from `offset_um` to
/// `offset_um + amps_um[i]` at mid-period and falls back; after the last
/// amplitude the sequence repeats.
#[derive(Debug, Clone, PartialEq)]
pub struct MultiTriangle {
    amps_um: Vec<f64>,
    freq_hz: f64,
    offset_um: f64,
}

impl MultiTriangle {
    /// Validates the signal: at least one finite amplitude, `freq_hz > 0`, offset finite.
    pub fn new(amps_um: Vec<f64>, freq_hz: f64, offset_um: f64) -> Result<Self, ReferenceError> {
        if amps_um.is_empty() {
            return Err(ReferenceError::EmptyList("amps_um"));
        }
        for &a in &amps_um {
            check("amps_um", a, Range::Finite)?;
        }
        check("freq_hz", freq_hz, Range::Positive)?;
        check("offset_um", offset_um, Range::Finite)?;
        Ok(Self {
            amps_um,
            freq_hz,
            offset_um,
        })
    }
    /// The peak of each period, above the offset.
    pub fn amps_um(&self) -> &[f64] {
        &self.amps_um
    }
    /// Triangles per second.
    pub fn freq_hz(&self) -> f64 {
        self.freq_hz
    }
    /// The level every triangle starts and ends at.
    pub fn offset_um(&self) -> f64 {
        self.offset_um
    }
    /// The value at time `t_s`.
    pub fn value_at(&self, t_s: f64) -> f64 {
        let cycles = t_s * self.freq_hz;
        let period = cycles.floor();
        let phase = cycles - period;
        let n = self.amps_um.len() as f64;
        let index = period.rem_euclid(n) as usize;
        let shape = 1.0 - (1.0 - 2.0 * phase).abs();
        self.offset_um + self.amps_um[index.min(self.amps_um.len() - 1)] * shape
    }
}

/// How a sweep's instantaneous frequency moves from `f0_hz` to `f1_hz`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SweepLaw {
    /// `f(t) = f0 + (f1 − f0) t / T`.
    Linear,
    /// `f(t) = f0 (f1/f0)^(t/T)`: equal time per decade.
    Logarithmic,
}

/// A sine sweep `offset_um + amp_um sin(φ(t))`, `φ' = 2π f(t)`, over `[0, duration_s]`;
/// outside that interval it holds `offset_um`.
#[derive(Debug, Clone, PartialEq)]
pub struct Sweep {
    f0_hz: f64,
    f1_hz: f64,
    duration_s: f64,
    amp_um: f64,
    offset_um: f64,
    law: SweepLaw,
}

impl Sweep {
    /// Validates a sweep: `f0_hz >= 0` (> 0 for a logarithmic law), `f1_hz > 0`,
    /// `duration_s > 0`, `amp_um >= 0`, offset finite.
    pub fn new(
        f0_hz: f64,
        f1_hz: f64,
        duration_s: f64,
        amp_um: f64,
        offset_um: f64,
        law: SweepLaw,
    ) -> Result<Self, ReferenceError> {
        match law {
            SweepLaw::Linear => check("f0_hz", f0_hz, Range::NonNegative)?,
            SweepLaw::Logarithmic => check("f0_hz", f0_hz, Range::Positive)?,
        }
        check("f1_hz", f1_hz, Range::Positive)?;
        check("duration_s", duration_s, Range::Positive)?;
        check("amp_um", amp_um, Range::NonNegative)?;
        check("offset_um", offset_um, Range::Finite)?;
        Ok(Self {
            f0_hz,
            f1_hz,
            duration_s,
            amp_um,
            offset_um,
            law,
        })
    }
    /// Start frequency.
    pub fn f0_hz(&self) -> f64 {
        self.f0_hz
    }
    /// End frequency.
    pub fn f1_hz(&self) -> f64 {
        self.f1_hz
    }
    /// Sweep length.
    pub fn duration_s(&self) -> f64 {
        self.duration_s
    }
    /// Amplitude.
    pub fn amp_um(&self) -> f64 {
        self.amp_um
    }
    /// Offset.
    pub fn offset_um(&self) -> f64 {
        self.offset_um
    }
    /// Frequency law.
    pub fn law(&self) -> SweepLaw {
        self.law
    }
    fn log_ratio(&self) -> f64 {
        (self.f1_hz / self.f0_hz).ln()
    }
    /// The instantaneous frequency at `t_s` (clamped to the sweep interval).
    pub fn freq_at(&self, t_s: f64) -> f64 {
        let x = (t_s / self.duration_s).clamp(0.0, 1.0);
        match self.law {
            SweepLaw::Linear => self.f0_hz + (self.f1_hz - self.f0_hz) * x,
            SweepLaw::Logarithmic => self.f0_hz * (self.log_ratio() * x).exp(),
        }
    }
    /// The phase `φ(t) = 2π ∫₀ᵗ f` inside the sweep interval.
    fn phase(&self, t_s: f64) -> f64 {
        let big_t = self.duration_s;
        match self.law {
            SweepLaw::Linear => {
                2.0 * PI
                    * (self.f0_hz * t_s + (self.f1_hz - self.f0_hz) * t_s * t_s / (2.0 * big_t))
            }
            SweepLaw::Logarithmic => {
                let l = self.log_ratio();
                if l.abs() < 1e-12 {
                    2.0 * PI * self.f0_hz * t_s
                } else {
                    // exp_m1 keeps the phase accurate near t = 0.
                    2.0 * PI * self.f0_hz * big_t * (l * t_s / big_t).exp_m1() / l
                }
            }
        }
    }
    /// The value at time `t_s`.
    pub fn value_at(&self, t_s: f64) -> f64 {
        if (0.0..=self.duration_s).contains(&t_s) {
            self.offset_um + self.amp_um * self.phase(t_s).sin()
        } else {
            self.offset_um
        }
    }
}

/// Band-limited Gaussian white noise for frequency-response tests (001 §4.3).
///
/// A record of `n` samples is drawn from ChaCha8 seeded with `seed`, transformed
/// with one FFT, every bin above `band_hz` (and the DC bin) set to zero,
/// transformed back and scaled so that its RMS about `offset_um` is exactly
/// `rms_um`. The record is a whole: the same `(seed, ts_s, n)` always gives the
/// same samples, but a longer record is not an extension of a shorter one.
#[derive(Debug, Clone, PartialEq)]
pub struct BandLimitedNoise {
    band_hz: f64,
    rms_um: f64,
    seed: u64,
    offset_um: f64,
}

impl BandLimitedNoise {
    /// Validates the noise: `band_hz > 0`, `rms_um >= 0`, offset finite.
    pub fn new(
        band_hz: f64,
        rms_um: f64,
        seed: u64,
        offset_um: f64,
    ) -> Result<Self, ReferenceError> {
        check("band_hz", band_hz, Range::Positive)?;
        check("rms_um", rms_um, Range::NonNegative)?;
        check("offset_um", offset_um, Range::Finite)?;
        Ok(Self {
            band_hz,
            rms_um,
            seed,
            offset_um,
        })
    }
    /// The band edge: bins above it are zero.
    pub fn band_hz(&self) -> f64 {
        self.band_hz
    }
    /// RMS about the offset.
    pub fn rms_um(&self) -> f64 {
        self.rms_um
    }
    /// The random seed.
    pub fn seed(&self) -> u64 {
        self.seed
    }
    /// The mean of the record.
    pub fn offset_um(&self) -> f64 {
        self.offset_um
    }

    fn generate(&self, ts_s: f64, n: usize) -> Vec<f64> {
        if n == 0 {
            return Vec::new();
        }
        let mut rng = ChaCha8Rng::seed_from_u64(self.seed);
        let mut buf: Vec<Complex64> = (0..n)
            .map(|_| Complex64::new(StandardNormal.sample(&mut rng), 0.0))
            .collect();
        let mut planner = FftPlanner::<f64>::new();
        planner.plan_fft_forward(n).process(&mut buf);
        let df_hz = 1.0 / (n as f64 * ts_s);
        buf[0] = Complex64::new(0.0, 0.0);
        for k in 1..n {
            // Bin k and bin n − k hold the same frequency, so the result stays real.
            let f_hz = k.min(n - k) as f64 * df_hz;
            if f_hz > self.band_hz {
                buf[k] = Complex64::new(0.0, 0.0);
            }
        }
        planner.plan_fft_inverse(n).process(&mut buf);
        let mut x: Vec<f64> = buf.iter().map(|c| c.re).collect();
        let rms = (x.iter().map(|v| v * v).sum::<f64>() / n as f64).sqrt();
        let gain = if rms > 0.0 { self.rms_um / rms } else { 0.0 };
        for v in &mut x {
            *v = self.offset_um + gain * *v;
        }
        x
    }
}

/// One reference trajectory.
#[derive(Debug, Clone, PartialEq)]
pub enum Reference {
    /// A sine.
    Sine(Sine),
    /// The complex signal CS of 000, eq. (32).
    ComplexSignal(ComplexSignal),
    /// A step.
    Step(Step),
    /// A multi-amplitude triangle.
    Triangle(MultiTriangle),
    /// A linear or logarithmic sine sweep.
    Sweep(Sweep),
    /// Band-limited white noise.
    Noise(BandLimitedNoise),
}

impl Reference {
    /// The value at `t_s`, or `None` for noise (which exists only as a whole record).
    pub fn value_at(&self, t_s: f64) -> Option<f64> {
        match self {
            Reference::Sine(s) => Some(s.value_at(t_s)),
            Reference::ComplexSignal(s) => Some(s.value_at(t_s)),
            Reference::Step(s) => Some(s.value_at(t_s)),
            Reference::Triangle(s) => Some(s.value_at(t_s)),
            Reference::Sweep(s) => Some(s.value_at(t_s)),
            Reference::Noise(_) => None,
        }
    }

    /// `n` samples at `t = k·ts_s`, `k = 0..n`, or an error for a bad sample time.
    pub fn try_samples(&self, ts_s: f64, n: usize) -> Result<Vec<f64>, SamplesError> {
        if !(ts_s.is_finite() && ts_s > 0.0) {
            return Err(SamplesError::SampleTime(ts_s));
        }
        Ok(match self {
            Reference::Noise(noise) => noise.generate(ts_s, n),
            analytic => (0..n)
                .map(|k| analytic.value_at(k as f64 * ts_s).unwrap_or(f64::NAN))
                .collect(),
        })
    }

    /// `n` samples at `t = k·ts_s`, `k = 0..n`.
    ///
    /// A sample time that is not finite and positive gives `n` NaN samples (so the
    /// error shows up downstream instead of an index panic); use
    /// [`Reference::try_samples`] to get the error itself.
    pub fn samples(&self, ts_s: f64, n: usize) -> Vec<f64> {
        self.try_samples(ts_s, n)
            .unwrap_or_else(|_| vec![f64::NAN; n])
    }
}
