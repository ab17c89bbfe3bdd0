//! The model's linear chain as one state space, for the controllers' internal models
//! (the MPC's prediction, the Smith predictor): from the hysteresis output `w` to the
//! sensor, with every linear extension the stage runs,
//!
//! `w → z⁻ᵈ → M_1 … M_k → (G ∥ modes ∥ creep ∥ log creep) → × gain`,
//!
//! built from the same ZOH discretisations as the stage, so its response is
//! [`linear_chain_response`](super::linear_chain_response). The delay line comes first
//! in the state (`d` states), then the structural modes (two each), then the parallel
//! branches (the dynamics, two per mode, one per creep lag).

use nalgebra::{DMatrix, DVector};

use super::{mode_zoh, structural_zoh};
use crate::linear::{DiscreteSs, SsError};
use crate::model::Model;

/// A state space as matrices, for building the chain.
struct Block {
    a: DMatrix<f64>,
    b: DVector<f64>,
    c: DVector<f64>,
    d: f64,
}

impl Block {
    fn of(s: &DiscreteSs) -> Self {
        Self {
            a: s.a(),
            b: s.b(),
            c: s.c(),
            d: s.d(),
        }
    }

    fn two(a: [[f64; 2]; 2], b: [f64; 2], c: [f64; 2], d: f64) -> Self {
        Self {
            a: DMatrix::from_row_slice(2, 2, &[a[0][0], a[0][1], a[1][0], a[1][1]]),
            b: DVector::from_column_slice(&b),
            c: DVector::from_column_slice(&c),
            d,
        }
    }

    /// `s(k+1) = a s(k) + (1 − a) w(k)`, output `gain·s(k)`.
    fn lag(ts_s: f64, tau_s: f64, gain: f64) -> Self {
        let a = (-ts_s / tau_s).exp();
        Self {
            a: DMatrix::from_element(1, 1, a),
            b: DVector::from_element(1, 1.0 - a),
            c: DVector::from_element(1, gain),
            d: 0.0,
        }
    }

    /// `z⁻ᵈ`: a shift register, `x(k+1) = [w(k), x_1(k), …]`, output `x_d(k)`.
    fn delay(d: usize) -> Self {
        let mut a = DMatrix::zeros(d, d);
        for i in 1..d {
            a[(i, i - 1)] = 1.0;
        }
        let mut b = DVector::zeros(d);
        b[0] = 1.0;
        let mut c = DVector::zeros(d);
        c[d - 1] = 1.0;
        Self { a, b, c, d: 0.0 }
    }

    fn order(&self) -> usize {
        self.b.len()
    }

    /// `self` then `next`: `A = [A1 0; B2 C1 A2]`, `B = [B1; B2 D1]`, `C = [D2 C1, C2]`,
    /// `D = D2 D1`.
    fn then(self, next: Block) -> Block {
        let (n1, n2) = (self.order(), next.order());
        let mut a = DMatrix::zeros(n1 + n2, n1 + n2);
        a.view_mut((0, 0), (n1, n1)).copy_from(&self.a);
        a.view_mut((n1, n1), (n2, n2)).copy_from(&next.a);
        a.view_mut((n1, 0), (n2, n1))
            .copy_from(&(&next.b * self.c.transpose()));
        let mut b = DVector::zeros(n1 + n2);
        b.rows_mut(0, n1).copy_from(&self.b);
        b.rows_mut(n1, n2).copy_from(&(&next.b * self.d));
        let mut c = DVector::zeros(n1 + n2);
        c.rows_mut(0, n1).copy_from(&(&self.c * next.d));
        c.rows_mut(n1, n2).copy_from(&next.c);
        Block {
            a,
            b,
            c,
            d: next.d * self.d,
        }
    }

    /// `self ∥ other`: block-diagonal `A`, stacked `B`, concatenated `C`, `D` summed.
    fn beside(self, other: Block) -> Block {
        let (n1, n2) = (self.order(), other.order());
        let mut a = DMatrix::zeros(n1 + n2, n1 + n2);
        a.view_mut((0, 0), (n1, n1)).copy_from(&self.a);
        a.view_mut((n1, n1), (n2, n2)).copy_from(&other.a);
        let stack = |x: &DVector<f64>, y: &DVector<f64>| {
            DVector::from_iterator(n1 + n2, x.iter().chain(y.iter()).copied())
        };
        Block {
            b: stack(&self.b, &other.b),
            c: stack(&self.c, &other.c),
            a,
            d: self.d + other.d,
        }
    }
}

/// The linear chain of `model` as one discrete state space at its sample time.
pub fn linear_chain_ss(model: &Model) -> Result<DiscreteSs, SsError> {
    chain(model, true, true, true)
}

/// [`linear_chain_ss`] without the input delay (`P_0` of `P = z⁻ᵈ P_0`).
pub fn linear_chain_ss_without_delay(model: &Model) -> Result<DiscreteSs, SsError> {
    chain(model, false, true, true)
}

/// [`linear_chain_ss`] without the found modes (`structural_mode`,
/// `unmodeled_resonance`): the MPC's prediction model. A short-horizon MPC that
/// predicts a lightly damped mode acts on it with its few moves, and on 000's stage
/// with a 1 kHz mode that loop is unstable at 000's gains (a closed-loop pole outside
/// the unit circle) where the same MPC without the mode is stable; the tuner still
/// simulates the mode, so gains are chosen with it.
pub fn linear_chain_ss_without_modes(model: &Model) -> Result<DiscreteSs, SsError> {
    chain(model, true, false, true)
}

/// [`linear_chain_ss_without_modes`] without the creep lags either: the MPC's
/// prediction model when a creep compensator takes the creep out of the command path.
pub fn linear_chain_ss_without_modes_or_creep(model: &Model) -> Result<DiscreteSs, SsError> {
    chain(model, true, false, false)
}

/// The creep lags of `model` (`creep` and `log_creep`) as `(τ_s, gain)`.
pub fn creep_lags(model: &Model) -> Vec<(f64, f64)> {
    let x = model.extensions();
    let single = x.creep.iter().map(|c| (c.tau_s, c.gain));
    let log = x
        .log_creep
        .iter()
        .flat_map(|l| l.terms())
        .map(|t| (t.tau_s, t.gain));
    single.chain(log).collect()
}

fn chain(
    model: &Model,
    with_delay: bool,
    with_modes: bool,
    with_creep: bool,
) -> Result<DiscreteSs, SsError> {
    let ts_s = 1.0 / model.sample_rate_hz();
    let x = model.extensions();
    let mut parallel = Block::of(model.dynamics());
    let resonances = x.resonances.iter().filter(|_| with_modes);
    for m in resonances.filter_map(|r| mode_zoh(r, ts_s)) {
        parallel = parallel.beside(Block::two(m.a, m.b, m.c, 0.0));
    }
    for (tau_s, gain) in creep_lags(model).into_iter().filter(|_| with_creep) {
        parallel = parallel.beside(Block::lag(ts_s, tau_s, gain));
    }
    let mut chain: Option<Block> =
        (with_delay && x.input_delay > 0).then(|| Block::delay(x.input_delay));
    for m in x
        .structural_modes
        .iter()
        .filter(|_| with_modes)
        .filter_map(|m| structural_zoh(m, ts_s))
    {
        let s = Block::two(m.a, m.b, m.c, m.d);
        chain = Some(match chain {
            Some(c) => c.then(s),
            None => s,
        });
    }
    let mut whole = match chain {
        Some(c) => c.then(parallel),
        None => parallel,
    };
    whole.c *= x.gain;
    whole.d *= x.gain;
    DiscreteSs::from_matrices(&whole.a, &whole.b, &whole.c, whole.d, ts_s)
}
