//! A small discrete state-space model in fixed-size, zero-padded arrays, for
//! per-sample loops.
//!
//! [`DiscreteSs::advance`] loops over the model's order, which is known only at run
//! time; for the orders of the papers' stages (4-6) the loop bookkeeping costs more
//! than the arithmetic. [`PaddedSs`] holds any model of order ≤ [`PADDED_MAX_ORDER`]
//! in arrays of 4, 6 or 8 entries (the smallest that fits) padded with zeros, so
//! every loop has a compile-time length, unrolls, and runs on SIMD lanes, and every
//! sum is a balanced tree. The padded states stay exactly zero, so the result is that
//! of the model itself; only the order of floating-point additions differs from
//! [`DiscreteSs::advance`] (by a few ulps).

use super::DiscreteSs;
use crate::tree::tree_dot;

/// Largest model order that [`PaddedSs`] holds.
pub const PADDED_MAX_ORDER: usize = 8;

/// A model of order ≤ 8 and its state `x(k)`, with the output convention of the
/// closed loop: [`PaddedSs::advance`] returns `y(k+1) = C x(k+1) + D w(k)`.
#[derive(Debug, Clone, PartialEq)]
pub struct PaddedSs {
    n: usize,
    fixed: Sized3,
}

/// The three array sizes; the match per call is on a value that never changes.
/// Inline, not boxed, so that a sample does not chase a pointer.
#[derive(Debug, Clone, PartialEq)]
#[allow(clippy::large_enum_variant)]
enum Sized3 {
    M4(Fixed<4>),
    M6(Fixed<6>),
    M8(Fixed<8>),
}

/// The model in `M`-entry arrays.
#[derive(Debug, Clone, PartialEq)]
struct Fixed<const M: usize> {
    /// Columns of `A`: `a_cols[j][i] = A[i][j]`, zero outside the model's order.
    a_cols: [[f64; M]; M],
    b: [f64; M],
    /// `C A`, so that the next output needs only `x(k)` and one product with `w(k)`.
    ca: [f64; M],
    /// `C B + D`.
    cb_d: f64,
    c: [f64; M],
    x: [f64; M],
}

impl<const M: usize> Fixed<M> {
    fn new(sys: &DiscreteSs) -> Self {
        let n = sys.order();
        let (a, b, c) = (sys.a_flat(), sys.b_flat(), sys.c_flat());
        let mut s = Self {
            a_cols: [[0.0; M]; M],
            b: [0.0; M],
            ca: [0.0; M],
            cb_d: sys.d(),
            c: [0.0; M],
            x: [0.0; M],
        };
        for i in 0..n {
            for j in 0..n {
                s.a_cols[j][i] = a[i * n + j];
                s.ca[j] += c[i] * a[i * n + j];
            }
            s.b[i] = b[i];
            s.c[i] = c[i];
            s.cb_d += c[i] * b[i];
        }
        s
    }

    #[inline(always)]
    fn advance(&mut self, w: f64) -> f64 {
        let y_next = tree_dot(&self.ca, &self.x) + self.cb_d * w;
        // `A x(k)` sums its columns as a tree and `B w(k)` comes last, so `x(k+1)`
        // waits on one product and one add after `w`. Each step works on whole
        // columns, lane by lane.
        let mut p = [[0.0; M]; M];
        for (pj, (col, &xj)) in p.iter_mut().zip(self.a_cols.iter().zip(&self.x)) {
            for (pij, a) in pj.iter_mut().zip(col) {
                *pij = a * xj;
            }
        }
        let mut len = M;
        while len > 1 {
            let upper = len.div_ceil(2);
            for j in 0..len / 2 {
                for i in 0..M {
                    p[j][i] += p[j + upper][i];
                }
            }
            len = upper;
        }
        let mut next = [0.0; M];
        for ((n, ax), b) in next.iter_mut().zip(&p[0]).zip(&self.b) {
            *n = ax + b * w;
        }
        self.x = next;
        y_next
    }
}

impl PaddedSs {
    /// The padded copy of `sys` at `x = 0`, or `None` if its order exceeds [`PADDED_MAX_ORDER`].
    pub fn new(sys: &DiscreteSs) -> Option<Self> {
        let n = sys.order();
        let fixed = match n {
            0..=4 => Sized3::M4(Fixed::new(sys)),
            5..=6 => Sized3::M6(Fixed::new(sys)),
            7..=PADDED_MAX_ORDER => Sized3::M8(Fixed::new(sys)),
            _ => return None,
        };
        Some(Self { n, fixed })
    }

    /// `C x(k)` of the current state.
    #[inline]
    pub fn output_strict(&self) -> f64 {
        match &self.fixed {
            Sized3::M4(f) => tree_dot(&f.c, &f.x),
            Sized3::M6(f) => tree_dot(&f.c, &f.x),
            Sized3::M8(f) => tree_dot(&f.c, &f.x),
        }
    }

    /// Advances `x(k) → x(k+1) = A x(k) + B w(k)` and returns `C x(k+1) + D w(k)`.
    #[inline(always)]
    pub fn advance(&mut self, w: f64) -> f64 {
        match &mut self.fixed {
            Sized3::M4(f) => f.advance(w),
            Sized3::M6(f) => f.advance(w),
            Sized3::M8(f) => f.advance(w),
        }
    }

    /// Returns the state to `x = 0`.
    pub fn reset(&mut self) {
        match &mut self.fixed {
            Sized3::M4(f) => f.x = [0.0; 4],
            Sized3::M6(f) => f.x = [0.0; 6],
            Sized3::M8(f) => f.x = [0.0; 8],
        }
    }

    /// The state `x(k)`, of the model's order.
    pub fn state(&self) -> &[f64] {
        match &self.fixed {
            Sized3::M4(f) => &f.x[..self.n],
            Sized3::M6(f) => &f.x[..self.n],
            Sized3::M8(f) => &f.x[..self.n],
        }
    }

    /// Sets `x(k)` to the first entries of `x` (up to the model's order; the rest is zero).
    pub fn set_state(&mut self, x: &[f64]) {
        let n = self.n.min(x.len());
        self.reset();
        match &mut self.fixed {
            Sized3::M4(f) => f.x[..n].copy_from_slice(&x[..n]),
            Sized3::M6(f) => f.x[..n].copy_from_slice(&x[..n]),
            Sized3::M8(f) => f.x[..n].copy_from_slice(&x[..n]),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The two differ only in the order of additions; 000's companion-form model
    /// (coefficients up to about 6 with cancelling sums) amplifies that rounding to a
    /// few 1e-12 relative over 2000 samples, hence the 1e-10 tolerance.
    #[test]
    fn matches_the_dynamic_model_to_rounding() {
        let sys = crate::plants::ming2018_repaired();
        let mut p = PaddedSs::new(&sys).unwrap();
        let mut s = sys.zero_state();
        let mut y_pad = p.output_strict();
        for k in 0..2000 {
            let w = (k as f64 * 0.01).sin() * 3.0 + 2.0;
            if k == 0 {
                assert_eq!(y_pad, sys.output_strict(&s));
            }
            sys.advance(&mut s, w);
            y_pad = p.advance(w);
            let y_dyn = sys.output_strict(&s) + sys.d() * w;
            assert!(
                (y_pad - y_dyn).abs() <= 1e-10 * (1.0 + y_dyn.abs()),
                "{k}: {y_pad} vs {y_dyn}"
            );
            for (a, b) in p.state().iter().zip(&s.x) {
                assert!((a - b).abs() <= 1e-10 * (1.0 + b.abs()));
            }
        }
        assert_eq!(p.state().len(), sys.order());
    }

    #[test]
    fn refuses_orders_above_eight() {
        let n = 9;
        let a = (0..n)
            .map(|i| (0..n).map(|j| if i == j { 0.5 } else { 0.0 }).collect())
            .collect();
        let sys = DiscreteSs::new(a, vec![1.0; n], vec![1.0; n], 0.0, 1e-3).unwrap();
        assert!(PaddedSs::new(&sys).is_none());
    }
}
