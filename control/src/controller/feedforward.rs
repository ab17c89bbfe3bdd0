//! Hysteresis compensators used as input stages: the inverse multiplicative
//! feedforward of 000 (eq 6) and the direct inverse of 001 (eq 3).
//!
//! Both sit between a controller's command and the actuator. [`HysteresisCompensator`]
//! names either one as a concrete enum, so a loop holding an `Option` of it inlines.

use thiserror::Error;

use super::loops::Handover;
use crate::hysteresis::{ModifiedPrandtlIshlinskii, PlayBank, PlayState, PrandtlIshlinskii};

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
}

impl InverseMultiplicativeFf {
    /// A compensator holding `model` (the plant's P-I of 000 eq 3) at rest.
    pub fn new(model: PrandtlIshlinskii) -> Result<Self, InverseMultiplicativeFfError> {
        let mut sum = 0.0;
        for (i, q) in model.weights().iter().enumerate() {
            sum += q;
            if !(0.0..2.0).contains(&sum) {
                return Err(InverseMultiplicativeFfError::Slope { count: i + 1, sum });
            }
        }
        let ops = PlayBank::new(model.thresholds(), model.weights());
        Ok(Self {
            model,
            ops,
            u_minus_h: 0.0,
            u_prev: 0.0,
            h_prev: 0.0,
        })
    }

    /// The P-I model inside the compensator.
    pub fn model(&self) -> &PrandtlIshlinskii {
        &self.model
    }

    /// `H[u](k)` of the internal model after the last [`apply`](Self::apply).
    pub fn model_output(&self) -> f64 {
        self.h_prev
    }

    /// `u(k−1) − H[u](k−1)`: the next output is `v(k)` plus this (eq 6).
    #[inline]
    pub fn offset(&self) -> f64 {
        self.u_minus_h
    }

    /// Returns the actuator input `u(k)` for the desired hysteresis output `v(k)`.
    #[inline]
    pub fn apply(&mut self, v: f64) -> f64 {
        let u = v + self.u_minus_h;
        self.advance(u);
        u
    }

    /// Steps the model with the output `u(k)` that [`apply`](Self::apply) returned for `v(k)`.
    ///
    /// For a loop that formed `u(k) = v(k) +` [`offset`](Self::offset) itself, earlier
    /// than `v(k)` alone was ready.
    #[inline]
    pub fn advance(&mut self, u: f64) {
        let h = self.ops.step(u);
        self.h_prev = h;
        self.u_prev = u;
        self.u_minus_h = u - h;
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
        let same = self.model.thresholds() == old.model.thresholds();
        if same {
            self.ops.set_outputs(old.ops.outputs());
            if self.model.weights() == old.model.weights() {
                self.h_prev = old.h_prev;
                self.u_minus_h = old.u_minus_h;
                return true;
            }
        } else {
            // From rest, one step to u(k−1) puts every operator on its loading curve.
            self.ops.reset();
            self.ops.step(self.u_prev);
        }
        self.h_prev = self.ops.output();
        self.u_minus_h = self.u_prev - self.h_prev;
        same
    }

    /// Returns to `u(−1) = 0`, `H[u](−1) = 0` and zero operator outputs.
    pub fn reset(&mut self) {
        self.ops.reset();
        self.u_minus_h = 0.0;
        self.u_prev = 0.0;
        self.h_prev = 0.0;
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
