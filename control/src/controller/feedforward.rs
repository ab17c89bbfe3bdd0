//! Hysteresis compensators used as input stages: the inverse multiplicative
//! feedforward of 000 (eq 6) and the direct inverse of 001 (eq 3).
//!
//! Both sit between a controller's command and the actuator. [`HysteresisCompensator`]
//! names either one as a concrete enum, so a loop holding an `Option` of it inlines.

use thiserror::Error;

use super::loops::Handover;
use crate::hysteresis::{ModifiedPrandtlIshlinskii, PlayBank, PlayState, PrandtlIshlinskii};
use crate::stage::{Amplifier, Shapes};

/// Why an [`InverseMultiplicativeFf`] was refused.
#[derive(Debug, Error, Clone, Copy, PartialEq)]
pub enum InverseMultiplicativeFfError {
    /// A branch slope of the P-I model lies outside `[0, 2)`, so eq 6 would diverge.
    #[error(
        "field `weights`: q_1 + … + q_{count} = {sum} is not allowed (allowed: 0 <= every partial sum < 2; the iteration of 000 eq 6 diverges on a branch this steep or falling)"
    )]
    Slope {
        /// How many weights (in threshold order) were summed.
        count: usize,
        /// Their sum, the model's slope on that branch.
        sum: f64,
    },
    /// The forward model with its front (asymmetry, output asymmetry) falls somewhere
    /// in the input range, so it has no inverse there.
    #[error(
        "field `extensions`: the forward model's slope ranges over [{min:.3}, {max:.3}] on the input range {lo}..{hi} (allowed: a slope > 0 everywhere; a model that falls somewhere in its range has no inverse there)"
    )]
    FrontSlope {
        /// Smallest slope found.
        min: f64,
        /// Largest slope found.
        max: f64,
        /// Input range checked, low end.
        lo: f64,
        /// Input range checked, high end.
        hi: f64,
    },
}

/// What of the stage's front an [`InverseMultiplicativeFf`] inverts besides the P-I
/// (000 §2.3: the feedback path of eq 6 holds any forward model).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct FfFront {
    /// The amplifier's rails and slew limit: the FF's output stays within them and
    /// its model is stepped with what the amplifier passes (no windup of eq 6).
    pub amplifier: Amplifier,
    /// Threshold widening per unit of `|u(k) − u(k−1)|` (rate-dependent hysteresis).
    pub widen_per_step: Option<f64>,
    /// Shapes on the hysteresis output (asymmetry, output asymmetry).
    pub shapes: Shapes,
}

impl FfFront {
    /// Whether the front is the bare P-I of 000 eq 3.
    pub fn is_bare(&self) -> bool {
        self.amplifier.is_ideal() && self.widen_per_step.is_none() && self.shapes.is_identity()
    }
}

/// Eq. (6) of 000: `u(k) = v(k) + u(k−1) − H[u](k−1)`, `H` the classical P-I model of the plant.
///
/// With an exact model the hysteresis output follows the command, `h(k) ≈ v(k)`
/// (eqs 13-16), with an error `(H' − 1)·(u(k) − u(k−1))` that shrinks with the
/// sample period. Starts from `u(−1) = 0`, `H[u](−1) = 0` and zero operator outputs.
///
/// The recursion is a fixed-point iteration on `H[u] = v` whose error contracts
/// by `1 − H'` per sample, `H'` the model's slope on the current branch (a partial
/// sum of the weights in threshold order); [`InverseMultiplicativeFf::new`]
/// refuses models with a slope outside `[0, 2)`.
#[derive(Debug, Clone, PartialEq)]
pub struct InverseMultiplicativeFf {
    model: PrandtlIshlinskii,
    /// The model's operators, stepped here as a [`PlayBank`] (fixed-size arrays and a
    /// tree sum) rather than through [`PrandtlIshlinskii::step`].
    ops: PlayBank,
    /// `u(k−1) − H[u](k−1)`, formed after the last step so that the next `u` is one add after `v`.
    u_minus_h: f64,
    u_prev: f64,
    h_prev: f64,
    front: FfFront,
    /// `1/c` for the next sample: eq 6 is `u(k) = v(k)/c + u(k−1) − H[u](k−1)/c`,
    /// with `c = 1` (000) unless the front's slope reaches 2 where the model is
    /// ([`InverseMultiplicativeFf::with_front`]).
    inv_c: f64,
    /// The largest `c` over the input range the front was built for (1 without a front).
    c_max: f64,
    /// The smallest and largest partial sum of the weights: the P-I's branch slopes.
    branch_slopes: (f64, f64),
    /// Whether a sample has been applied since rest (the rate is 0 at the first).
    moved: bool,
    /// `v(k−1)`, the command the last input was formed for (the rate's widening).
    v_prev: f64,
    /// `|Δu|/|Δv|` averaged over the last samples of motion (the rate's widening).
    rate_ratio: f64,
}

/// Gain of the loop that [`InverseMultiplicativeFf`]'s average of `|Δu|/|Δv|` closes
/// through the widening: the newest sample's weight is this over `rate_s/T_s`, at
/// most 0.1. Measured on 000's stage with `rate_s` = 0.5 ms at 5 kHz (a 10 Hz sine of
/// 2.5 V): weights 0.005, 0.02, 0.1, 0.3 and 1 leave 12.5, 10.1, 5.8, 14.4 and
/// 52 mV RMS between the hysteresis output and the command (4.5 mV without the
/// rate effect).
const RATE_RATIO_LOOP_GAIN: f64 = 0.25;

impl InverseMultiplicativeFf {
    /// A compensator holding `model` (the plant's P-I of 000 eq 3) at rest.
    pub fn new(model: PrandtlIshlinskii) -> Result<Self, InverseMultiplicativeFfError> {
        let mut sum = 0.0;
        let mut branch_slopes = (f64::INFINITY, f64::NEG_INFINITY);
        for (i, q) in model.weights().iter().enumerate() {
            sum += q;
            if !(0.0..2.0).contains(&sum) {
                return Err(InverseMultiplicativeFfError::Slope { count: i + 1, sum });
            }
            branch_slopes = (branch_slopes.0.min(sum), branch_slopes.1.max(sum));
        }
        let ops = PlayBank::new(model.thresholds(), model.weights());
        Ok(Self {
            model,
            ops,
            u_minus_h: 0.0,
            u_prev: 0.0,
            h_prev: 0.0,
            front: FfFront::default(),
            inv_c: 1.0,
            c_max: 1.0,
            branch_slopes,
            moved: false,
            v_prev: 0.0,
            rate_ratio: 1.0,
        })
    }

    /// The compensator inverting the P-I with `front` on the input range `(lo, hi)`.
    ///
    /// The slope `F'` of the forward model is bounded on a grid of inputs and of
    /// operator sums over the range, for every branch slope of the P-I (its partial
    /// sums of weights), through [`Shapes::slope_range`] (the threshold widening only
    /// delays where a branch bends, so it is left out). Refused if the model falls
    /// (`F' <= 0`) somewhere in the range. Eq 6's error contracts by `1 − F'/c` per
    /// sample, and `c` is chosen at every sample where the model is
    /// ([`local_inv_c`](Self::local_inv_c)).
    pub fn with_front(
        mut self,
        front: FfFront,
        (lo, hi): (f64, f64),
    ) -> Result<Self, InverseMultiplicativeFfError> {
        self.c_max = 1.0;
        if !front.shapes.is_identity() {
            let (min, max) = front.shapes.slope_range(&self.model, (lo, hi));
            if !(min > 0.0 && max.is_finite()) {
                return Err(InverseMultiplicativeFfError::FrontSlope { min, max, lo, hi });
            }
            if max >= 2.0 {
                self.c_max = 0.5 * (min + max);
            }
        }
        self.front = front;
        self.inv_c = self.local_inv_c(0.0, 0.0);
        Ok(self)
    }

    /// `1/c` for a step from the input `v` with the operators' sum `w`: 1 as in 000
    /// while every branch's slope `F'` there is below 2, else `2/(min + max)` of the
    /// branch slopes there, which keeps the contraction `1 − F'/c` within `(−1, 1)`.
    /// A constant `c` for the whole range would slow the contraction where the slope
    /// is small (the foot of a branch) to keep it where it is large.
    #[inline]
    fn local_inv_c(&self, v: f64, w: f64) -> f64 {
        if self.front.shapes.is_identity() {
            return 1.0;
        }
        let a = self.front.shapes.slope(v, w, self.branch_slopes.0);
        let b = self.front.shapes.slope(v, w, self.branch_slopes.1);
        let (lo, hi) = (a.min(b), a.max(b));
        if hi < 2.0 {
            1.0
        } else {
            2.0 / (lo.max(0.0) + hi)
        }
    }

    /// `c` of eq 6 for the next sample: the change of the command `v` per unit of `u`
    /// (1 in 000).
    pub fn command_gain(&self) -> f64 {
        1.0 / self.inv_c
    }

    /// The largest `c` over the input range the front was built for (1 where the
    /// augmented model's slope stays below 2, and without a front).
    pub fn largest_command_gain(&self) -> f64 {
        self.c_max
    }

    /// `1/c`, the factor on `v(k)` in `u(k) = v(k)/c +` [`offset`](Self::offset).
    #[inline]
    pub fn inv_command_gain(&self) -> f64 {
        self.inv_c
    }

    /// The front this compensator inverts besides the P-I.
    pub fn front(&self) -> &FfFront {
        &self.front
    }

    /// The actuator input the amplifier passes for `u`, after the last one.
    #[inline]
    pub fn limit(&self, u: f64) -> f64 {
        self.front.amplifier.output(u, self.u_prev)
    }

    /// The P-I model inside the compensator.
    pub fn model(&self) -> &PrandtlIshlinskii {
        &self.model
    }

    /// `H[u](k)` of the internal model after the last [`apply`](Self::apply).
    pub fn model_output(&self) -> f64 {
        self.h_prev
    }

    /// `u(k−1) − H[u](k−1)/c`: the next output is `v(k)/c` plus this (eq 6; `c = 1`
    /// unless [`with_front`](Self::with_front) set it), before the amplifier's limits.
    #[inline]
    pub fn offset(&self) -> f64 {
        self.u_minus_h
    }

    /// Limits `u_raw`, formed by a loop as `v(k)/c +` [`offset`](Self::offset), to the
    /// amplifier and steps the model with it: `(over, u)`, `over` the cut in units of
    /// `v` at the `c` that formed `u_raw` (advancing sets the next sample's).
    #[inline]
    pub fn deliver(&mut self, u_raw: f64) -> (f64, f64) {
        let u = self.limit(u_raw);
        let over = (u_raw - u) * self.command_gain();
        self.advance(u);
        (over, u)
    }

    /// Returns the actuator input `u(k)` for the desired hysteresis output `v(k)`.
    #[inline]
    pub fn apply(&mut self, v: f64) -> f64 {
        let u = self.limit(v * self.inv_c + self.u_minus_h);
        self.advance(u);
        u
    }

    /// Steps the model with the output `u(k)` that [`apply`](Self::apply) returned for `v(k)`.
    ///
    /// For a loop that formed `u(k) = v(k) +` [`offset`](Self::offset) itself, earlier
    /// than `v(k)` alone was ready.
    ///
    /// With rate-dependent hysteresis the stage widens its thresholds by
    /// `rate_s/T_s·|u(k) − u(k−1)|`, which responds to `u(k)` faster than the
    /// operators do: a model widened by its own input would make eq 6's fixed-point
    /// iteration diverge. The model here is widened by the command's rate
    /// `|v(k) − v(k−1)|` (`v(k)` recovered from `u(k)` and the offset), which eq 6
    /// does not feed back, times the average ratio of the input's rate to the
    /// command's over the last samples of motion ([`RATE_RATIO_LOOP_GAIN`]), which
    /// brings it to the stage's widening where the motion is smooth.
    #[inline]
    pub fn advance(&mut self, u: f64) {
        let h = match self.front.widen_per_step {
            Some(f) => {
                let v = (u - self.u_minus_h) * self.command_gain();
                let (du, dv) = if self.moved {
                    ((u - self.u_prev).abs(), (v - self.v_prev).abs())
                } else {
                    (0.0, 0.0)
                };
                let dr = f * dv * self.rate_ratio;
                if dv > 0.0 {
                    let ratio = (du / dv).clamp(0.25, 4.0);
                    let weight = (RATE_RATIO_LOOP_GAIN / f).min(0.1);
                    self.rate_ratio += weight * (ratio - self.rate_ratio);
                }
                self.v_prev = v;
                self.ops.step_widened(u, dr)
            }
            None => self.ops.step(u),
        };
        let w = h;
        let h = self.front.shapes.apply(u, w);
        self.moved = true;
        self.h_prev = h;
        self.u_prev = u;
        self.inv_c = self.local_inv_c(u, w);
        self.u_minus_h = u - h * self.inv_c;
    }

    /// Takes over `old`'s last input `u(k−1)` and operator outputs for a parameter swap; returns whether the thresholds matched.
    ///
    /// With the same thresholds the operator outputs are valid as they are and
    /// `H[u](k−1)` is summed again with this model's weights. With other thresholds the
    /// operators are set on the initial loading curve at `u(k−1)` (as if the input had
    /// risen to it from rest), which keeps the next `u` near `u(k−1)`; their memory of
    /// earlier reversals is lost. No allocation.
    pub fn adopt_state(&mut self, old: &InverseMultiplicativeFf) -> bool {
        self.u_prev = old.u_prev;
        self.moved = old.moved;
        self.v_prev = old.v_prev;
        self.rate_ratio = old.rate_ratio;
        let same = self.model.thresholds() == old.model.thresholds();
        if same {
            self.ops.set_outputs(old.ops.outputs());
            // Another front shapes the same operator sums otherwise: H[u](k−1) is
            // formed again below.
            if self.model.weights() == old.model.weights() && self.front == old.front {
                self.h_prev = old.h_prev;
                self.inv_c = old.inv_c;
                self.u_minus_h = old.u_minus_h;
                return true;
            }
        } else {
            // From rest, one step to u(k−1) puts every operator on its loading curve.
            self.ops.reset();
            self.ops.step(self.u_prev);
        }
        let w = self.ops.output();
        self.h_prev = self.front.shapes.apply(self.u_prev, w);
        self.inv_c = self.local_inv_c(self.u_prev, w);
        self.u_minus_h = self.u_prev - self.h_prev * self.inv_c;
        same
    }

    /// Returns to `u(−1) = 0`, `H[u](−1) = 0` and zero operator outputs.
    pub fn reset(&mut self) {
        self.ops.reset();
        self.u_minus_h = 0.0;
        self.u_prev = 0.0;
        self.h_prev = 0.0;
        self.moved = false;
        self.v_prev = 0.0;
        self.rate_ratio = 1.0;
        self.inv_c = self.local_inv_c(0.0, 0.0);
    }
}

/// Eq. (3) of 001: the modified P-I model evaluated on the desired displacement gives the voltage.
#[derive(Debug, Clone, PartialEq)]
pub struct DirectInverse {
    model: ModifiedPrandtlIshlinskii,
    state: PlayState,
}

impl DirectInverse {
    /// A compensator holding the identified inverse `model` (001 eqs 1-3), at rest.
    pub fn new(model: ModifiedPrandtlIshlinskii) -> Self {
        let state = model.new_state();
        Self { model, state }
    }

    /// The modified P-I model inside the compensator.
    pub fn model(&self) -> &ModifiedPrandtlIshlinskii {
        &self.model
    }

    /// Returns the actuator input `v(k)` for the desired displacement `y_d(k)`.
    #[inline]
    pub fn apply(&mut self, y_d: f64) -> f64 {
        self.model.step(&mut self.state, y_d)
    }

    /// Takes over `old`'s operator outputs if the thresholds match (returns whether they did); else returns to rest.
    ///
    /// The operator outputs depend on the thresholds and the input history only, so
    /// new `a1`, `a2` or weights keep them. At rest, the next input loads the
    /// operators from zero (the initial loading curve). No allocation.
    pub fn adopt_state(&mut self, old: &DirectInverse) -> bool {
        if self.model.thresholds() == old.model.thresholds()
            && self.state.copy_from(&old.state).is_ok()
        {
            return true;
        }
        self.state.reset();
        false
    }

    /// Returns the play operators to zero.
    pub fn reset(&mut self) {
        self.state.reset();
    }
}

/// Either hysteresis compensator, as an input stage of a loop.
///
/// Both variants are kept inline (the feedforward's operators sit in fixed-size
/// arrays), so that a sample does not chase a pointer.
#[derive(Debug, Clone, PartialEq)]
#[allow(clippy::large_enum_variant)]
pub enum HysteresisCompensator {
    /// 000's inverse multiplicative feedforward (eq 6).
    InverseMultiplicative(InverseMultiplicativeFf),
    /// 001's direct inverse (eq 3).
    DirectInverse(DirectInverse),
}

impl HysteresisCompensator {
    /// Turns the command into the actuator input.
    #[inline]
    pub fn apply(&mut self, command: f64) -> f64 {
        match self {
            Self::InverseMultiplicative(f) => f.apply(command),
            Self::DirectInverse(f) => f.apply(command),
        }
    }

    /// Returns the compensator to rest.
    pub fn reset(&mut self) {
        match self {
            Self::InverseMultiplicative(f) => f.reset(),
            Self::DirectInverse(f) => f.reset(),
        }
    }

    /// Whether `other` is the same kind of compensator (so its input has the same meaning).
    pub fn same_kind(&self, other: &HysteresisCompensator) -> bool {
        matches!(
            (self, other),
            (
                Self::InverseMultiplicative(_),
                Self::InverseMultiplicative(_)
            ) | (Self::DirectInverse(_), Self::DirectInverse(_))
        )
    }

    /// Takes over the operator states of `old` for a parameter swap (no allocation).
    ///
    /// [`Handover::Adopted`] with the same thresholds; with others the inverse
    /// multiplicative FF restarts on its loading curve at the last input
    /// ([`Handover::Partial`]) and the direct inverse from rest; another kind of
    /// compensator leaves this one at rest ([`Handover::Reset`]).
    pub fn adopt_state(&mut self, old: &HysteresisCompensator) -> Handover {
        match (self, old) {
            (Self::InverseMultiplicative(f), Self::InverseMultiplicative(o)) => {
                if f.adopt_state(o) {
                    Handover::Adopted
                } else {
                    Handover::Partial
                }
            }
            (Self::DirectInverse(f), Self::DirectInverse(o)) => {
                if f.adopt_state(o) {
                    Handover::Adopted
                } else {
                    Handover::Reset
                }
            }
            (me, _) => {
                me.reset();
                Handover::Reset
            }
        }
    }
}

impl From<InverseMultiplicativeFf> for HysteresisCompensator {
    fn from(f: InverseMultiplicativeFf) -> Self {
        Self::InverseMultiplicative(f)
    }
}

impl From<DirectInverse> for HysteresisCompensator {
    fn from(f: DirectInverse) -> Self {
        Self::DirectInverse(f)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::hysteresis::play;

    /// The operator equals eq 2 written with `f64::max`/`min`, and the hot-loop sum equals the hysteresis module's model.
    #[test]
    fn fast_operators_match_the_model() {
        for u in [-3.0, -0.5, 0.0, 0.2, 1.0, 7.5] {
            for w in [-2.0, 0.0, 0.3, 5.0] {
                for r in [0.0, 0.5, 4.5] {
                    assert_eq!(play(u, w, r), (u - r).max(u.min(w)));
                }
            }
        }
        let h = PrandtlIshlinskii::ming2018_table1();
        for n in [10, 9] {
            let h = PrandtlIshlinskii::new(h.thresholds()[..n].to_vec(), h.weights()[..n].to_vec())
                .unwrap();
            let mut ff = InverseMultiplicativeFf::new(h.clone()).unwrap();
            let mut s = h.new_state();
            for k in 0..2000 {
                let v = 4.0 + 4.0 * (0.01 * k as f64).sin() * (0.0007 * k as f64).cos();
                let u = ff.apply(v);
                let hk = h.step(&mut s, u);
                assert!(
                    (ff.model_output() - hk).abs() <= 1e-13 * (1.0 + hk.abs()),
                    "n={n} k={k}"
                );
            }
        }
    }
}
