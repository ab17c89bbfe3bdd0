//! The closed-loop scenario runner: plant + controller + reference → traces and metrics.
//!
//! A run is deterministic: the same plant, controller and reference give the same
//! traces to the last bit. The runner follows the closed-loop timing convention of
//! the whole crate: at sample k the sensor reads `y(k) = C x(k) + D w(k-1)` (before
//! the new command is applied), the controller computes `u(k)`, the command is
//! clamped to the stage's safe input range, and the plant advances.

use crate::controller::Controller;
use crate::hysteresis::{PlayBank, PrandtlIshlinskii};
use crate::linear::{DiscreteSs, PaddedSs, SsState};
use crate::metrics::{maxe, rmse};
use thiserror::Error;

/// A stage that takes one command per sample and is read once per sample.
pub trait Plant {
    /// The sensor reading at the current sample, before the new command is applied.
    fn measure(&self) -> f64;
    /// Applies the command `u(k)` and advances to the next sample.
    fn apply(&mut self, u: f64);
    /// Returns to the initial (zero) state.
    fn reset(&mut self);
}

/// The papers' stage model: rate-independent hysteresis H followed by linear dynamics G.
///
/// `u → H → w → G → y`, with zero initial state (`F_r[u](0) = f_r(u(0), 0)`, `x(0) = 0`).
#[derive(Debug, Clone)]
pub struct HammersteinPlant {
    /// The operators of H (fixed-size arrays and a tree sum), or `None` for `w = u`.
    play: Option<PlayBank>,
    dynamics: DiscreteSs,
    state: Dynamics,
    /// `y(k)`, the reading at the current sample.
    y: f64,
}

/// The state of the linear part: fixed-size and unrolled up to order 8, general above.
///
/// The padded variant is the one the hot loop uses; it stays inline rather than
/// boxed so that a sample does not chase a pointer.
#[derive(Debug, Clone)]
#[allow(clippy::large_enum_variant)]
enum Dynamics {
    Padded(PaddedSs),
    General(SsState),
}

impl HammersteinPlant {
    /// A stage with hysteresis `hysteresis` (or none: `w = u`) and dynamics `dynamics`.
    pub fn new(hysteresis: Option<PrandtlIshlinskii>, dynamics: DiscreteSs) -> Self {
        let play = hysteresis
            .as_ref()
            .map(|h| PlayBank::new(h.thresholds(), h.weights()));
        let state = match PaddedSs::new(&dynamics) {
            Some(p) => Dynamics::Padded(p),
            None => Dynamics::General(dynamics.zero_state()),
        };
        Self {
            play,
            dynamics,
            state,
            y: 0.0,
        }
    }

    /// The linear part.
    pub fn dynamics(&self) -> &DiscreteSs {
        &self.dynamics
    }
}

impl Plant for HammersteinPlant {
    #[inline]
    fn measure(&self) -> f64 {
        self.y
    }

    #[inline]
    fn apply(&mut self, u: f64) {
        let w = match &mut self.play {
            Some(b) => b.step(u),
            None => u,
        };
        self.y = match &mut self.state {
            Dynamics::Padded(p) => p.advance(w),
            Dynamics::General(x) => {
                self.dynamics.advance(x, w);
                self.dynamics.output_strict(x) + self.dynamics.d() * w
            }
        };
    }

    fn reset(&mut self) {
        if let Some(b) = &mut self.play {
            b.reset();
        }
        match &mut self.state {
            Dynamics::Padded(p) => p.reset(),
            Dynamics::General(x) => *x = self.dynamics.zero_state(),
        }
        self.y = 0.0;
    }
}

/// Why a scenario was refused.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum ScenarioError {
    /// The reference has no samples.
    #[error("field `reference`: it has no samples (allowed: at least 1)")]
    EmptyReference,
    /// A reference sample is NaN or infinite.
    #[error("field `reference`: sample {0} is not finite")]
    NonFiniteReference(usize),
    /// The input range is empty or not finite.
    #[error("field `u_range_v`: [{0}, {1}] is not allowed (allowed: finite, min < max)")]
    InputRange(f64, f64),
}

/// The stage's safe input range; every command is clamped into it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct InputRange {
    u_min_v: f64,
    u_max_v: f64,
}

impl InputRange {
    /// A range `[u_min_v, u_max_v]`, finite and non-empty.
    pub fn new(u_min_v: f64, u_max_v: f64) -> Result<Self, ScenarioError> {
        if u_min_v.is_finite() && u_max_v.is_finite() && u_min_v < u_max_v {
            Ok(Self { u_min_v, u_max_v })
        } else {
            Err(ScenarioError::InputRange(u_min_v, u_max_v))
        }
    }

    /// Lower bound.
    pub fn min_v(&self) -> f64 {
        self.u_min_v
    }

    /// Upper bound.
    pub fn max_v(&self) -> f64 {
        self.u_max_v
    }

    /// Clamps `u` into the range; NaN goes to the lower bound (the safe side of a
    /// one-sided piezo stack).
    #[inline]
    pub fn clamp(&self, u: f64) -> f64 {
        if u.is_nan() {
            self.u_min_v
        } else {
            u.clamp(self.u_min_v, self.u_max_v)
        }
    }
}

/// The traces of one run, sample by sample.
#[derive(Debug, Clone, PartialEq)]
pub struct Trace {
    /// Sample time in seconds.
    pub ts_s: f64,
    /// Reference `r(k)`.
    pub r: Vec<f64>,
    /// Command `u(k)` after clamping.
    pub u: Vec<f64>,
    /// Measurement `y(k)`.
    pub y: Vec<f64>,
    /// How many commands the clamp changed.
    pub clamped: usize,
}

impl Trace {
    /// Tracking error `e(k) = r(k) - y(k)`.
    pub fn error(&self) -> Vec<f64> {
        self.r.iter().zip(&self.y).map(|(r, y)| r - y).collect()
    }

    /// Time of sample k in seconds.
    pub fn time_s(&self, k: usize) -> f64 {
        k as f64 * self.ts_s
    }

    /// RMSE and MAXE (000 eqs 30-31) of the samples from `skip` on.
    pub fn tracking(&self, skip: usize) -> Tracking {
        let e: Vec<f64> = self.error().into_iter().skip(skip).collect();
        let (lo, hi) = self
            .r
            .iter()
            .skip(skip)
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), &r| {
                (lo.min(r), hi.max(r))
            });
        Tracking {
            rmse: rmse(&e),
            maxe: maxe(&e),
            reference_range: hi - lo,
        }
    }
}

/// RMSE and MAXE of a run, with the reference's range for percentages.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Tracking {
    /// Eq. (30) of 000.
    pub rmse: f64,
    /// Eq. (31) of 000.
    pub maxe: f64,
    /// Peak-to-peak of the reference over the same samples.
    pub reference_range: f64,
}

impl Tracking {
    /// RMSE as % of the reference's range.
    pub fn rmse_pct(&self) -> f64 {
        100.0 * self.rmse / self.reference_range
    }

    /// MAXE as % of the reference's range.
    pub fn maxe_pct(&self) -> f64 {
        100.0 * self.maxe / self.reference_range
    }
}

/// Runs `controller` against `plant` over the whole `reference`, from the current states.
///
/// The controller's preview past the end of the reference repeats the last sample.
pub fn run_closed_loop<P: Plant + ?Sized, C: Controller + ?Sized>(
    plant: &mut P,
    controller: &mut C,
    reference: &[f64],
    range: InputRange,
    ts_s: f64,
) -> Result<Trace, ScenarioError> {
    if reference.is_empty() {
        return Err(ScenarioError::EmptyReference);
    }
    if let Some(i) = reference.iter().position(|r| !r.is_finite()) {
        return Err(ScenarioError::NonFiniteReference(i));
    }
    let n = reference.len();
    let preview = controller.preview();
    // The reference padded with its last value so that every window is a plain slice.
    let mut padded = Vec::with_capacity(n + preview);
    padded.extend_from_slice(reference);
    padded.resize(n + preview, reference[n - 1]);

    let mut u = Vec::with_capacity(n);
    let mut y = Vec::with_capacity(n);
    let mut clamped = 0;
    for k in 0..n {
        let yk = plant.measure();
        let raw = controller.step(&padded[k..=k + preview], yk);
        let uk = range.clamp(raw);
        if uk != raw {
            clamped += 1;
        }
        plant.apply(uk);
        u.push(uk);
        y.push(yk);
    }
    Ok(Trace {
        ts_s,
        r: reference.to_vec(),
        u,
        y,
        clamped,
    })
}
