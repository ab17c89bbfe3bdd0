//! The always-on output guard: every command is clamped to the stage's safe range and
//! moved at most one slew step from the previous command; why a run ended.

use thiserror::Error;

/// Why the safety limits were refused.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum SafetyError {
    /// The output range is empty or not finite.
    #[error("field `u_range_v`: [{0}, {1}] is not allowed (allowed: finite, min < max)")]
    Range(f64, f64),
    /// The slew limit is not finite and positive.
    #[error("field `slew_v_per_s`: {0} is not allowed (allowed: finite and > 0)")]
    Slew(f64),
    /// The safe output lies outside the range.
    #[error("field `safe_output_v`: {value} is not allowed (allowed: inside [{min}, {max}])")]
    SafeOutput {
        /// The value given.
        value: f64,
        /// Range minimum.
        min: f64,
        /// Range maximum.
        max: f64,
    },
    /// The sensor range is empty or not finite.
    #[error("field `y_range`: [{0}, {1}] is not allowed (allowed: finite, min < max)")]
    SensorRange(f64, f64),
    /// The sample time is not finite and positive.
    #[error("field `ts_s`: {0} is not allowed (allowed: finite and > 0)")]
    SampleTime(f64),
}

/// The stage's limits, validated once.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SafetyLimits {
    u_min_v: f64,
    u_max_v: f64,
    slew_v_per_s: f64,
    safe_output_v: f64,
}

impl SafetyLimits {
    /// Range `[u_min_v, u_max_v]`, slew limit `slew_v_per_s`, and the output the stage
    /// is driven to when a run ends (e.g. 0 V for a one-sided stack).
    pub fn new(
        u_min_v: f64,
        u_max_v: f64,
        slew_v_per_s: f64,
        safe_output_v: f64,
    ) -> Result<Self, SafetyError> {
        if !(u_min_v.is_finite() && u_max_v.is_finite() && u_min_v < u_max_v) {
            return Err(SafetyError::Range(u_min_v, u_max_v));
        }
        if !(slew_v_per_s.is_finite() && slew_v_per_s > 0.0) {
            return Err(SafetyError::Slew(slew_v_per_s));
        }
        if !(safe_output_v.is_finite() && (u_min_v..=u_max_v).contains(&safe_output_v)) {
            return Err(SafetyError::SafeOutput {
                value: safe_output_v,
                min: u_min_v,
                max: u_max_v,
            });
        }
        Ok(Self {
            u_min_v,
            u_max_v,
            slew_v_per_s,
            safe_output_v,
        })
    }

    /// Lower bound of the output, V.
    pub fn u_min_v(&self) -> f64 {
        self.u_min_v
    }

    /// Upper bound of the output, V.
    pub fn u_max_v(&self) -> f64 {
        self.u_max_v
    }

    /// Slew limit, V/s.
    pub fn slew_v_per_s(&self) -> f64 {
        self.slew_v_per_s
    }

    /// The output a finished or aborted run leaves the stage at, V.
    pub fn safe_output_v(&self) -> f64 {
        self.safe_output_v
    }
}

/// A stage's hard limits: what its amplifier and actuator may be driven to, set on
/// the lab machine only (`piezolab stage limits`), never by a request. Every run on
/// the stage clamps to the intersection of these and what the model and controller
/// allow, so nothing a request stores can widen them.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StageLimits {
    /// Lowest output, V.
    pub u_min_v: f64,
    /// Highest output, V.
    pub u_max_v: f64,
    /// Fastest change of the output, V/s.
    pub slew_v_per_s: f64,
    /// The output a run leaves the stage at, V (inside the range); absent: 0 V if
    /// inside the range, else the bound nearest to it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub safe_output_v: Option<f64>,
    /// The sensor's range, output unit: a reading outside it ends the run (ramped to
    /// the safe output). Absent: no sensor limit.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub y_range: Option<(f64, f64)>,
}

impl StageLimits {
    /// Checks the limits: a finite range with `u_min_v < u_max_v`, a finite slew > 0,
    /// a safe output inside the range, a finite sensor range with min < max.
    pub fn validated(self) -> Result<Self, SafetyError> {
        let (lo, hi) = (self.u_min_v, self.u_max_v);
        if !(lo.is_finite() && hi.is_finite() && lo < hi) {
            return Err(SafetyError::Range(lo, hi));
        }
        let safe = self.safe_output_v.unwrap_or(0.0_f64.clamp(lo, hi));
        SafetyLimits::new(self.u_min_v, self.u_max_v, self.slew_v_per_s, safe)?;
        if let Some((lo, hi)) = self.y_range
            && !(lo.is_finite() && hi.is_finite() && lo < hi)
        {
            return Err(SafetyError::SensorRange(lo, hi));
        }
        Ok(self)
    }
}

/// What the guard did to one command.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Guarded {
    /// Passed unchanged.
    Unchanged,
    /// Cut to the range.
    Clamped,
    /// Cut to the slew step (possibly also out of range before).
    SlewLimited,
}

/// Applies [`SafetyLimits`] sample by sample.
#[derive(Debug, Clone)]
pub struct OutputGuard {
    limits: SafetyLimits,
    step_v: f64,
    last_v: f64,
}

impl OutputGuard {
    /// A guard at sample time `ts_s`, starting from the output `initial_v` (clamped).
    pub fn new(limits: SafetyLimits, ts_s: f64, initial_v: f64) -> Result<Self, SafetyError> {
        if !(ts_s.is_finite() && ts_s > 0.0) {
            return Err(SafetyError::SampleTime(ts_s));
        }
        let initial = if initial_v.is_finite() {
            initial_v.clamp(limits.u_min_v, limits.u_max_v)
        } else {
            limits.safe_output_v
        };
        Ok(Self {
            limits,
            step_v: limits.slew_v_per_s * ts_s,
            last_v: initial,
        })
    }

    /// The limits.
    pub fn limits(&self) -> &SafetyLimits {
        &self.limits
    }

    /// The largest change of the output in one sample, V.
    pub fn step_v(&self) -> f64 {
        self.step_v
    }

    /// The last output, V.
    pub fn last_v(&self) -> f64 {
        self.last_v
    }

    /// The safe command nearest to `raw_v`; a NaN goes to the previous output.
    #[inline]
    pub fn apply(&mut self, raw_v: f64) -> (f64, Guarded) {
        let target = if raw_v.is_nan() { self.last_v } else { raw_v };
        let clamped = target.clamp(self.limits.u_min_v, self.limits.u_max_v);
        let lo = self.last_v - self.step_v;
        let hi = self.last_v + self.step_v;
        let u = clamped.clamp(lo, hi);
        let what = if u != clamped {
            Guarded::SlewLimited
        } else if clamped != raw_v {
            Guarded::Clamped
        } else {
            Guarded::Unchanged
        };
        self.last_v = u;
        (u, what)
    }

    /// The next output on the way to the safe output at the slew limit, and whether it
    /// has been reached.
    #[inline]
    pub fn ramp_to_safe(&mut self) -> (f64, bool) {
        let (u, _) = self.apply(self.limits.safe_output_v);
        (u, u == self.limits.safe_output_v)
    }
}

/// Why a run ended; small and `Copy` so the tick can record it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum EndReason {
    /// The reference ran to its end (or the replay's recording did).
    Completed,
    /// A stop command: the output ramped to the safe value.
    Stopped,
    /// The e-stop: the output ramped to the safe value at once, at the slew limit.
    EStop,
    /// No DAQ reading for this many consecutive ticks.
    DaqTimeout {
        /// Consecutive ticks without a reading.
        ticks: u32,
    },
    /// The device reported an OS error.
    DeviceError {
        /// The OS error code.
        code: i32,
    },
    /// A reading was NaN or infinite.
    NonFiniteReading {
        /// Tick of the reading.
        tick: u64,
    },
    /// The controller produced NaN or an infinite command.
    NonFiniteCommand {
        /// Tick of the command.
        tick: u64,
    },
    /// This many consecutive ticks missed their deadline.
    Overruns {
        /// Consecutive missed deadlines.
        consecutive: u32,
    },
    /// The sensor read outside the stage's sensor range (a hard limit).
    SensorRange {
        /// Tick of the reading.
        tick: u64,
    },
    /// The loop panicked (a bug): the runner caught it, ramped the output to the safe
    /// value and stopped the backend.
    Panicked {
        /// The tick that panicked.
        tick: u64,
    },
    /// The run's samples could not be stored (a full disk, say): the program asked
    /// the loop to end through its abort latch ([`crate::abort::AbortLatch`]).
    Storage,
}

impl EndReason {
    /// Whether the run ended normally (completed or stopped on request).
    pub fn is_normal(&self) -> bool {
        matches!(self, EndReason::Completed | EndReason::Stopped)
    }
}

impl std::fmt::Display for EndReason {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            EndReason::Completed => write!(f, "completed"),
            EndReason::Stopped => write!(f, "stopped"),
            EndReason::EStop => write!(f, "aborted: e-stop"),
            EndReason::DaqTimeout { ticks } => {
                write!(f, "aborted: DAQ timeout ({ticks} ticks without a reading)")
            }
            EndReason::DeviceError { code } => write!(
                f,
                "aborted: device error ({})",
                std::io::Error::from_raw_os_error(*code)
            ),
            EndReason::NonFiniteReading { tick } => {
                write!(f, "aborted: non-finite reading at tick {tick}")
            }
            EndReason::NonFiniteCommand { tick } => {
                write!(f, "aborted: non-finite command at tick {tick}")
            }
            EndReason::Overruns { consecutive } => {
                write!(f, "aborted: {consecutive} consecutive missed deadlines")
            }
            EndReason::SensorRange { tick } => {
                write!(
                    f,
                    "aborted: the sensor read outside the stage's range at tick {tick}"
                )
            }
            EndReason::Panicked { tick } => {
                write!(f, "aborted: the loop panicked (at tick {tick})")
            }
            EndReason::Storage => write!(f, "aborted: storage"),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn guard() -> OutputGuard {
        let limits = SafetyLimits::new(0.0, 10.0, 1000.0, 0.0).expect("valid");
        OutputGuard::new(limits, 1e-3, 5.0).expect("valid")
    }

    #[test]
    fn commands_move_at_most_one_slew_step_inside_the_range() {
        let mut g = guard();
        assert_eq!(g.step_v(), 1.0);
        assert_eq!(g.apply(5.5), (5.5, Guarded::Unchanged));
        assert_eq!(g.apply(9.0), (6.5, Guarded::SlewLimited));
        assert_eq!(g.apply(f64::NAN), (6.5, Guarded::Clamped));
        let mut g = guard();
        for _ in 0..10 {
            g.apply(100.0);
        }
        assert_eq!(g.apply(100.0), (10.0, Guarded::Clamped));
        assert_eq!(g.apply(-1.0).0, 9.0);
    }

    #[test]
    fn ramp_reaches_the_safe_output_in_whole_steps() {
        let mut g = guard();
        let mut n = 0;
        while !g.ramp_to_safe().1 {
            n += 1;
        }
        assert_eq!(n, 4, "5 V down to 0 V at 1 V per sample: 4 steps, then 0");
        assert_eq!(g.last_v(), 0.0);
    }

    #[test]
    fn limits_refuse_bad_values_naming_the_field() {
        let e = SafetyLimits::new(0.0, 10.0, 0.0, 0.0).unwrap_err();
        assert!(e.to_string().contains("`slew_v_per_s`"), "{e}");
        let e = SafetyLimits::new(0.0, 10.0, 1.0, 11.0).unwrap_err();
        assert!(e.to_string().contains("`safe_output_v`"), "{e}");
        let e = SafetyLimits::new(1.0, 1.0, 1.0, 1.0).unwrap_err();
        assert!(e.to_string().contains("`u_range_v`"), "{e}");
    }
}
