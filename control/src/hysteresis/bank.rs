//! A bank of play operators with its thresholds, weights and outputs side by side in
//! fixed-size, zero-padded arrays, for per-sample loops (the stages' P-I and the
//! feedforward's model).
//!
//! [`PrandtlIshlinskii::step`](super::PrandtlIshlinskii::step) loops over a run-time
//! number of operators and sums `q_i F_{r_i}` in two chains. A [`PlayBank`] of up to
//! [`BANK_MAX_OPERATORS`] operators keeps them in arrays of an even length (the
//! smallest that fits: SIMD lanes come in pairs on baseline x86-64), so every loop has a compile-time length and runs on SIMD
//! lanes, and the weighted sum is a balanced tree: the closed loop's chain from the
//! command to the model output waits on one play, one product and at most four adds.
//! Padding operators have threshold 0 and weight 0; their output follows the input,
//! so for a finite input they add exactly 0 (a non-finite input makes the sum NaN, as
//! the model's own sum of operators at ±∞ with weights of both signs does). Only the
//! order of additions differs from the model's (a few ulps). Larger banks use
//! run-time-length slices.

use super::{play, step_operators, step_operators_widened};
use crate::tree::tree_sum;

/// Most operators that [`PlayBank`] holds in fixed-size arrays; larger banks work on slices.
pub const BANK_MAX_OPERATORS: usize = 16;

/// Thresholds `r_i`, weights `q_i` and outputs `F_{r_i}[u](k)` of a P-I model's operators.
#[derive(Debug, Clone, PartialEq)]
pub struct PlayBank {
    n: usize,
    ops: Ops,
}

/// Up to 16 operators inline (the hot case), more on the heap.
#[derive(Debug, Clone, PartialEq)]
enum Ops {
    M2(Fixed<2>),
    M4(Fixed<4>),
    M6(Fixed<6>),
    M8(Fixed<8>),
    M10(Fixed<10>),
    M12(Fixed<12>),
    M14(Fixed<14>),
    M16(Fixed<16>),
    General {
        r: Vec<f64>,
        q: Vec<f64>,
        w: Vec<f64>,
    },
}

/// `M` operators in arrays, zero-padded.
#[derive(Debug, Clone, PartialEq)]
struct Fixed<const M: usize> {
    r: [f64; M],
    q: [f64; M],
    w: [f64; M],
}

impl<const M: usize> Fixed<M> {
    fn new(thresholds: &[f64], weights: &[f64]) -> Self {
        let n = thresholds.len();
        let (mut r, mut q) = ([0.0; M], [0.0; M]);
        r[..n].copy_from_slice(thresholds);
        q[..n].copy_from_slice(weights);
        Self { r, q, w: [0.0; M] }
    }

    #[inline(always)]
    fn step(&mut self, u: f64) -> f64 {
        let mut p = [0.0; M];
        for i in 0..M {
            self.w[i] = play(u, self.w[i], self.r[i]);
            p[i] = self.q[i] * self.w[i];
        }
        tree_sum(p)
    }

    #[inline(always)]
    fn step_widened(&mut self, u: f64, dr: f64) -> f64 {
        let mut p = [0.0; M];
        for i in 0..M {
            self.w[i] = play(u, self.w[i], self.r[i] + dr);
            p[i] = self.q[i] * self.w[i];
        }
        tree_sum(p)
    }

    fn output(&self) -> f64 {
        let mut p = [0.0; M];
        for i in 0..M {
            p[i] = self.q[i] * self.w[i];
        }
        tree_sum(p)
    }
}

/// Runs `$body` with `$f` bound to the fixed-size bank, or `$general` for the heap one.
macro_rules! each_size {
    ($ops:expr, $f:ident => $body:expr, $r:ident, $q:ident, $w:ident => $general:expr) => {
        match $ops {
            Ops::M2($f) => $body,
            Ops::M4($f) => $body,
            Ops::M6($f) => $body,
            Ops::M8($f) => $body,
            Ops::M10($f) => $body,
            Ops::M12($f) => $body,
            Ops::M14($f) => $body,
            Ops::M16($f) => $body,
            Ops::General {
                r: $r,
                q: $q,
                w: $w,
            } => $general,
        }
    };
}

impl PlayBank {
    /// A bank at rest (every output 0) for `thresholds` and `weights` of equal length.
    ///
    /// The lengths are the caller's invariant (a validated model's): a shorter one
    /// truncates the bank.
    pub fn new(thresholds: &[f64], weights: &[f64]) -> Self {
        let n = thresholds.len().min(weights.len());
        let (r, q) = (&thresholds[..n], &weights[..n]);
        let ops = match n {
            0..=2 => Ops::M2(Fixed::new(r, q)),
            3..=4 => Ops::M4(Fixed::new(r, q)),
            5..=6 => Ops::M6(Fixed::new(r, q)),
            7..=8 => Ops::M8(Fixed::new(r, q)),
            9..=10 => Ops::M10(Fixed::new(r, q)),
            11..=12 => Ops::M12(Fixed::new(r, q)),
            13..=14 => Ops::M14(Fixed::new(r, q)),
            15..=BANK_MAX_OPERATORS => Ops::M16(Fixed::new(r, q)),
            _ => Ops::General {
                r: r.to_vec(),
                q: q.to_vec(),
                w: vec![0.0; n],
            },
        };
        Self { n, ops }
    }

    /// Number of operators.
    pub fn len(&self) -> usize {
        self.n
    }

    /// True if the bank holds no operator.
    pub fn is_empty(&self) -> bool {
        self.n == 0
    }

    /// Advances every operator by `u(k)` and returns `Σ q_i F_{r_i}[u](k)` (eq. 3 of 000).
    #[inline(always)]
    pub fn step(&mut self, u: f64) -> f64 {
        each_size!(&mut self.ops, f => f.step(u), r, q, w => step_operators(r, q, w, u))
    }

    /// Advances every operator with its threshold widened by `dr >= 0` and returns
    /// `Σ q_i F_{r_i + dr}[u](k)` (the rate-dependent P-I extension; padding operators
    /// keep weight 0).
    #[inline]
    pub fn step_widened(&mut self, u: f64, dr: f64) -> f64 {
        each_size!(&mut self.ops, f => f.step_widened(u, dr), r, q, w => step_operators_widened(r, q, w, u, dr))
    }

    /// The operators' last outputs `F_{r_i}[u](k)`.
    pub fn outputs(&self) -> &[f64] {
        let n = self.n;
        each_size!(&self.ops, f => &f.w[..n], _r, _q, w => w)
    }

    /// Sets the operators' outputs (the common length is copied; no allocation).
    pub fn set_outputs(&mut self, outputs: &[f64]) {
        let n = self.n.min(outputs.len());
        let src = &outputs[..n];
        each_size!(&mut self.ops, f => f.w[..n].copy_from_slice(src), _r, _q, w => w[..n].copy_from_slice(src))
    }

    /// `Σ q_i F_{r_i}` of the current outputs, without stepping.
    pub fn output(&self) -> f64 {
        each_size!(&self.ops, f => f.output(), _r, q, w => q.iter().zip(w).map(|(q, w)| q * w).sum())
    }

    /// Returns every operator to zero.
    pub fn reset(&mut self) {
        each_size!(&mut self.ops, f => f.w.fill(0.0), _r, _q, w => w.fill(0.0))
    }

    /// Sets every operator's output to `rest`: the state a long rest at `rest` leaves
    /// (padding operators too, whose weight is 0). No allocation.
    pub fn fill(&mut self, rest: f64) {
        each_size!(&mut self.ops, f => f.w.fill(rest), _r, _q, w => w.fill(rest))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::hysteresis::PrandtlIshlinskii;

    /// Banks of 3 (padded to 4), 6, 10 (Table 1), 14 and 20 (on slices) operators agree with the model to rounding.
    #[test]
    fn matches_the_model_padded_and_general() {
        let models = [3, 6, 10, 14, 20].map(|n| {
            PrandtlIshlinskii::new(
                (0..n).map(|i| 0.25 * i as f64).collect(),
                (0..n).map(|i| 0.05 + 0.01 * (i % 3) as f64).collect(),
            )
            .unwrap()
        });
        let t1 = PrandtlIshlinskii::ming2018_table1();
        for h in models.iter().chain([&t1]) {
            let mut bank = PlayBank::new(h.thresholds(), h.weights());
            assert_eq!(bank.len(), h.len());
            let mut s = h.new_state();
            for k in 0..3000 {
                let u = 4.0 + 4.5 * (0.013 * k as f64).sin() * (0.0009 * k as f64).cos();
                let a = bank.step(u);
                let b = h.step(&mut s, u);
                assert!(
                    (a - b).abs() <= 1e-13 * (1.0 + b.abs()),
                    "k={k}: {a} vs {b}"
                );
                assert_eq!(bank.outputs(), s.outputs());
                assert!((bank.output() - a).abs() <= 1e-13 * (1.0 + a.abs()));
            }
        }
    }
}
