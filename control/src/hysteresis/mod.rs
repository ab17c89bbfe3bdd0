//! Rate-independent hysteresis: the one-sided play operator and the classical
//! (000 eqs 1-3) and modified (001 eqs 1-3) Prandtl-Ishlinskii models built on it.
//!
//! Both models keep their operator outputs in a separate [`PlayState`], so one
//! model can drive several simulations, and a state can be saved and restored by
//! cloning it. Stepping a model does no allocation and touches each operator once.
//!
//! ```
//! use control::hysteresis::PrandtlIshlinskii;
//! let h = PrandtlIshlinskii::ming2018_table1();
//! let mut s = h.new_state();
//! // From the zero state a rising input moves every operator whose threshold it exceeds.
//! let w = h.step(&mut s, 1.0);
//! assert!((w - (0.8353 * 1.0 + 0.1803 * 0.5)).abs() < 1e-12);
//! ```

use nalgebra::DMatrix;
use thiserror::Error;

mod bank;
pub use bank::{BANK_MAX_OPERATORS, PlayBank};

/// Eq. (2) of 000: the one-sided play operator `f_r(u, w) = max(u − r, min(u, w))`.
///
/// `w_prev` is the operator's previous output (0 at the first sample, eq. 1 of 000);
/// the output stays within `[u − r, u]`. A NaN input leaves the output at `w_prev`.
///
/// Written with plain compares rather than `f64::max`/`min`, whose NaN handling costs
/// a compare-and-blend per call in the closed loop's hottest code; on finite inputs the
/// value is the same, and a NaN `u` holds the state as `f64::max`/`min` would.
#[inline(always)]
pub fn play(u: f64, w_prev: f64, r: f64) -> f64 {
    let m = if u < w_prev { u } else { w_prev };
    let lo = u - r;
    if lo > m { lo } else { m }
}

/// Why a hysteresis model (or an operator matrix) was refused.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum HysteresisError {
    /// No operator was given.
    #[error("field `thresholds`: 0 operators is not allowed (allowed: at least 1)")]
    Empty,
    /// `thresholds` and `weights` differ in length.
    #[error(
        "field `weights`: length {weights} is not allowed (allowed: equal to the number of thresholds = {thresholds})"
    )]
    LengthMismatch {
        /// Number of thresholds.
        thresholds: usize,
        /// Number of weights.
        weights: usize,
    },
    /// A value is NaN or infinite.
    #[error("field `{field}`: entry {index} is not finite (allowed: any finite number)")]
    NotFinite {
        /// Which field (`thresholds`, `weights`, `a1`, `a2`).
        field: &'static str,
        /// Index of the entry (0 for a scalar).
        index: usize,
    },
    /// A threshold is negative.
    #[error("field `thresholds`: entry {index} = {value} is not allowed (allowed: >= 0)")]
    NegativeThreshold {
        /// Index of the threshold.
        index: usize,
        /// Its value.
        value: f64,
    },
    /// Thresholds are not strictly increasing.
    #[error(
        "field `thresholds`: entry {index} = {value} is not allowed (allowed: > the previous threshold {previous})"
    )]
    NotIncreasing {
        /// Index of the offending threshold.
        index: usize,
        /// Its value.
        value: f64,
        /// The threshold before it.
        previous: f64,
    },
}

/// Why [`uniform_thresholds`] refused its arguments.
#[derive(Debug, Error, Clone, Copy, PartialEq)]
pub enum UniformThresholdsError {
    /// `n` is zero.
    #[error("field `n`: 0 is not allowed (allowed: n >= 1)")]
    Count,
    /// The amplitude is not a positive finite number.
    #[error("field `amplitude`: {0} is not allowed (allowed: finite and > 0)")]
    Amplitude(f64),
}

/// A [`PlayState`] was copied from a state of a different operator count.
#[derive(Debug, Error, Clone, Copy, PartialEq, Eq)]
#[error(
    "field `state`: {got} operators is not allowed (allowed: the model's {expected} operators)"
)]
pub struct StateMismatch {
    /// Operators in the receiving state.
    pub expected: usize,
    /// Operators in the state that was offered.
    pub got: usize,
}

/// Eq. (5) of 000 (equal to eq. 18 of 001): `r_i = (i − 1)/n · ‖u‖∞`, `i = 1..=n`.
///
/// `amplitude` is `‖u‖∞` of the signal the model will see.
pub fn uniform_thresholds(n: usize, amplitude: f64) -> Result<Vec<f64>, UniformThresholdsError> {
    if n == 0 {
        return Err(UniformThresholdsError::Count);
    }
    if !(amplitude.is_finite() && amplitude > 0.0) {
        return Err(UniformThresholdsError::Amplitude(amplitude));
    }
    Ok((0..n).map(|i| i as f64 / n as f64 * amplitude).collect())
}

/// Checks that thresholds are non-empty, finite, non-negative and strictly increasing.
pub fn validate_thresholds(thresholds: &[f64]) -> Result<(), HysteresisError> {
    if thresholds.is_empty() {
        return Err(HysteresisError::Empty);
    }
    for (index, &value) in thresholds.iter().enumerate() {
        if !value.is_finite() {
            return Err(HysteresisError::NotFinite {
                field: "thresholds",
                index,
            });
        }
        if value < 0.0 {
            return Err(HysteresisError::NegativeThreshold { index, value });
        }
        if index > 0 && value <= thresholds[index - 1] {
            return Err(HysteresisError::NotIncreasing {
                index,
                value,
                previous: thresholds[index - 1],
            });
        }
    }
    Ok(())
}

fn validate_weights(thresholds: &[f64], weights: &[f64]) -> Result<(), HysteresisError> {
    validate_thresholds(thresholds)?;
    if weights.len() != thresholds.len() {
        return Err(HysteresisError::LengthMismatch {
            thresholds: thresholds.len(),
            weights: weights.len(),
        });
    }
    if let Some(index) = weights.iter().position(|w| !w.is_finite()) {
        return Err(HysteresisError::NotFinite {
            field: "weights",
            index,
        });
    }
    Ok(())
}

/// Each play operator's output over a whole signal, from the zero state.
///
/// Column `i` is `F_{r_i}[u]` sampled at every entry of `u` (one row per sample):
/// the regressor of the least-squares identification of the weights (000 §2.3.2),
/// since eq. (3) of 000 is linear in `q`.
pub fn operator_matrix(thresholds: &[f64], u: &[f64]) -> Result<DMatrix<f64>, HysteresisError> {
    validate_thresholds(thresholds)?;
    let mut m = DMatrix::zeros(u.len(), thresholds.len());
    for (j, &r) in thresholds.iter().enumerate() {
        let mut w = 0.0;
        let mut col = m.column_mut(j);
        for (k, &uk) in u.iter().enumerate() {
            w = play(uk, w, r);
            col[k] = w;
        }
    }
    Ok(m)
}

/// The outputs of a bank of play operators: the whole memory of a P-I model.
///
/// Starts at zero (eq. 1 of 000: `F_r[u](0) = f_r(u(0), 0)`). Save with `clone`,
/// restore with [`PlayState::copy_from`] (no allocation).
#[derive(Debug, Clone, PartialEq)]
pub struct PlayState {
    w: Vec<f64>,
}

impl PlayState {
    /// A zero state for `n` operators.
    pub fn zeros(n: usize) -> Self {
        Self { w: vec![0.0; n] }
    }

    /// The state a long rest at `rest` leaves in `n` operators: every output `rest`
    /// (`f_r(rest, rest) = rest` for every threshold `r`, so it stays there while the
    /// input does).
    pub fn at_rest(n: usize, rest: f64) -> Self {
        Self { w: vec![rest; n] }
    }

    /// The operators' last outputs `F_{r_i}[u](k)`.
    pub fn outputs(&self) -> &[f64] {
        &self.w
    }

    /// Number of operators.
    pub fn len(&self) -> usize {
        self.w.len()
    }

    /// True if the state holds no operator.
    pub fn is_empty(&self) -> bool {
        self.w.is_empty()
    }

    /// Returns every operator to zero.
    pub fn reset(&mut self) {
        self.w.fill(0.0);
    }

    /// Overwrites this state with `other` (restore a saved state without allocating).
    pub fn copy_from(&mut self, other: &PlayState) -> Result<(), StateMismatch> {
        if other.w.len() != self.w.len() {
            return Err(StateMismatch {
                expected: self.w.len(),
                got: other.w.len(),
            });
        }
        self.w.copy_from_slice(&other.w);
        Ok(())
    }
}

/// Advances every operator by one sample and returns `Σ q_i F_{r_i}[u](k)`.
///
/// A state with another operator count is a programming error: debug builds
/// assert, release builds use the common operators only.
#[inline]
fn step_operators(thresholds: &[f64], weights: &[f64], state: &mut [f64], u: f64) -> f64 {
    debug_assert_eq!(state.len(), thresholds.len(), "state from another model");
    // Two partial sums halve the add chain that the output waits for.
    let (mut s0, mut s1) = (0.0, 0.0);
    let mut w2 = state.chunks_exact_mut(2);
    let mut r2 = thresholds.chunks_exact(2);
    let mut q2 = weights.chunks_exact(2);
    for ((w, r), q) in (&mut w2).zip(&mut r2).zip(&mut q2) {
        w[0] = play(u, w[0], r[0]);
        w[1] = play(u, w[1], r[1]);
        s0 += q[0] * w[0];
        s1 += q[1] * w[1];
    }
    for ((w, &r), &q) in w2
        .into_remainder()
        .iter_mut()
        .zip(r2.remainder())
        .zip(q2.remainder())
    {
        *w = play(u, *w, r);
        s0 += q * *w;
    }
    s0 + s1
}

/// A rate-independent hysteresis model stepped one sample at a time.
///
/// Lets feedforward compensators be written once for both P-I variants.
pub trait Hysteresis {
    /// A zero initial state for this model.
    fn new_state(&self) -> PlayState;
    /// Advances `state` by one input sample and returns the model output.
    fn step(&self, state: &mut PlayState, u: f64) -> f64;
}

/// The classical Prandtl-Ishlinskii model, eq. (3) of 000: `w = H[u] = Σ q_i F_{r_i}[u]`.
#[derive(Debug, Clone, PartialEq)]
pub struct PrandtlIshlinskii {
    thresholds: Vec<f64>,
    weights: Vec<f64>,
}

impl PrandtlIshlinskii {
    /// Builds the model from thresholds `r_i` (finite, >= 0, strictly increasing) and weights `q_i`.
    pub fn new(thresholds: Vec<f64>, weights: Vec<f64>) -> Result<Self, HysteresisError> {
        validate_weights(&thresholds, &weights)?;
        Ok(Self {
            thresholds,
            weights,
        })
    }

    /// Table 1 of 000: ten operators, `r = 0, 0.5, …, 4.5` V, identified from `u = 5 sin(0.2πt)` V.
    pub fn ming2018_table1() -> Self {
        let thresholds = (0..10).map(|i| 0.5 * i as f64).collect();
        let weights = vec![
            0.8353, 0.1803, 0.0636, 0.0821, 0.0665, 0.0653, 0.0534, 0.0756, -0.0170, 0.2653,
        ];
        Self {
            thresholds,
            weights,
        }
    }

    /// The thresholds `r_i`.
    pub fn thresholds(&self) -> &[f64] {
        &self.thresholds
    }

    /// The weights `q_i`.
    pub fn weights(&self) -> &[f64] {
        &self.weights
    }

    /// Number of play operators `n`.
    pub fn len(&self) -> usize {
        self.thresholds.len()
    }

    /// Always false: a model has at least one operator.
    pub fn is_empty(&self) -> bool {
        false
    }

    /// A zero initial state.
    pub fn new_state(&self) -> PlayState {
        PlayState::zeros(self.len())
    }

    /// The state after a long rest at `rest`: every operator output `rest`.
    pub fn state_at_rest(&self, rest: f64) -> PlayState {
        PlayState::at_rest(self.len(), rest)
    }

    /// Advances `state` by one input sample `u(k)` and returns `w(k)`.
    #[inline]
    pub fn step(&self, state: &mut PlayState, u: f64) -> f64 {
        step_operators(&self.thresholds, &self.weights, &mut state.w, u)
    }

    /// The response to a whole input signal from the zero state.
    pub fn evaluate(&self, u: &[f64]) -> Vec<f64> {
        let mut s = self.new_state();
        u.iter().map(|&uk| self.step(&mut s, uk)).collect()
    }
}

impl Hysteresis for PrandtlIshlinskii {
    fn new_state(&self) -> PlayState {
        PrandtlIshlinskii::new_state(self)
    }
    fn step(&self, state: &mut PlayState, u: f64) -> f64 {
        PrandtlIshlinskii::step(self, state, u)
    }
}

/// The modified Prandtl-Ishlinskii model, eq. (3) of 001:
/// `v = a1·y³ + a2·y + Σ p_i F_{r_i}[y]`.
///
/// In 001 it is the direct inverse: its input is the desired displacement and its
/// output the actuator command.
#[derive(Debug, Clone, PartialEq)]
pub struct ModifiedPrandtlIshlinskii {
    a1: f64,
    a2: f64,
    thresholds: Vec<f64>,
    weights: Vec<f64>,
}

impl ModifiedPrandtlIshlinskii {
    /// Builds the model from the polynomial coefficients `a1`, `a2`, thresholds `r_i` and weights `p_i`.
    pub fn new(
        a1: f64,
        a2: f64,
        thresholds: Vec<f64>,
        weights: Vec<f64>,
    ) -> Result<Self, HysteresisError> {
        if !a1.is_finite() {
            return Err(HysteresisError::NotFinite {
                field: "a1",
                index: 0,
            });
        }
        if !a2.is_finite() {
            return Err(HysteresisError::NotFinite {
                field: "a2",
                index: 0,
            });
        }
        validate_weights(&thresholds, &weights)?;
        Ok(Self {
            a1,
            a2,
            thresholds,
            weights,
        })
    }

    /// Eq. (1) of 001: the cubic coefficient of `g(y) = a1 y³ + a2 y`.
    pub fn a1(&self) -> f64 {
        self.a1
    }

    /// Eq. (1) of 001: the linear coefficient of `g(y) = a1 y³ + a2 y`.
    pub fn a2(&self) -> f64 {
        self.a2
    }

    /// The thresholds `r_i`.
    pub fn thresholds(&self) -> &[f64] {
        &self.thresholds
    }

    /// The weights `p_i`.
    pub fn weights(&self) -> &[f64] {
        &self.weights
    }

    /// Number of play operators `N`.
    pub fn len(&self) -> usize {
        self.thresholds.len()
    }

    /// Always false: a model has at least one operator.
    pub fn is_empty(&self) -> bool {
        false
    }

    /// A zero initial state.
    pub fn new_state(&self) -> PlayState {
        PlayState::zeros(self.len())
    }

    /// The state after a long rest at `rest`: every operator output `rest`.
    pub fn state_at_rest(&self, rest: f64) -> PlayState {
        PlayState::at_rest(self.len(), rest)
    }

    /// Advances `state` by one input sample `y(k)` and returns `v(k)`.
    #[inline]
    pub fn step(&self, state: &mut PlayState, y: f64) -> f64 {
        self.a1 * y * y * y
            + self.a2 * y
            + step_operators(&self.thresholds, &self.weights, &mut state.w, y)
    }

    /// The response to a whole input signal from the zero state.
    pub fn evaluate(&self, y: &[f64]) -> Vec<f64> {
        let mut s = self.new_state();
        y.iter().map(|&yk| self.step(&mut s, yk)).collect()
    }
}

impl Hysteresis for ModifiedPrandtlIshlinskii {
    fn new_state(&self) -> PlayState {
        ModifiedPrandtlIshlinskii::new_state(self)
    }
    fn step(&self, state: &mut PlayState, u: f64) -> f64 {
        ModifiedPrandtlIshlinskii::step(self, state, u)
    }
}

/// Advances every operator with its threshold widened by `dr >= 0` and returns
/// `Σ q_i F_{r_i + dr}[u](k)`: the rate-dependent P-I of the model file's
/// `rate_dependent_hysteresis` extension, where `dr` grows with the input's rate.
#[inline]
fn step_operators_widened(
    thresholds: &[f64],
    weights: &[f64],
    state: &mut [f64],
    u: f64,
    dr: f64,
) -> f64 {
    debug_assert_eq!(state.len(), thresholds.len(), "state from another model");
    let mut s = 0.0;
    for ((w, &r), &q) in state.iter_mut().zip(thresholds).zip(weights) {
        *w = play(u, *w, r + dr);
        s += q * *w;
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn play_stays_in_its_band_and_keeps_memory() {
        // r = 1: rising to 3 drags the output to 2; falling to 2.5 leaves it at 2.
        let mut w = play(3.0, 0.0, 1.0);
        assert_eq!(w, 2.0);
        w = play(2.5, w, 1.0);
        assert_eq!(w, 2.0);
        // Falling below the output drags it down with the input.
        w = play(1.5, w, 1.0);
        assert_eq!(w, 1.5);
    }
}
