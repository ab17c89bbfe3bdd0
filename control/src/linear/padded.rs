//! A small discrete state-space model in fixed-size, zero-padded arrays, for
//! per-sample loops.
//!
//! [`DiscreteSs::advance`] loops over the model's order, which is known only at run
//! time; for the orders of the papers' stages (4-6) the loop bookkeeping costs more
//! than the arithmetic. [`PaddedSs`] holds any model of order ≤ [`PADDED_MAX_ORDER`]
//! in `[f64; 8]` arrays padded with zeros, so every loop has a compile-time length,
//! unrolls, and runs on SIMD lanes. The padded states stay exactly zero, so the
//! result is that of the model itself; only the order of floating-point additions
//! differs from [`DiscreteSs::advance`] (by a few ulps).

use super::DiscreteSs;

/// Largest model order that [`PaddedSs`] holds.
pub const PADDED_MAX_ORDER: usize = 8;
const M: usize = PADDED_MAX_ORDER;

/// A model of order ≤ 8 and its state `x(k)`, with the output convention of the
/// closed loop: [`PaddedSs::advance`] returns `y(k+1) = C x(k+1) + D w(k)`.
#[derive(Debug, Clone, PartialEq)]
pub struct PaddedSs {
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

impl PaddedSs {
    /// The padded copy of `sys` at `x = 0`, or `None` if its order exceeds [`PADDED_MAX_ORDER`].
    pub fn new(sys: &DiscreteSs) -> Option<Self> {
        let n = sys.order();
        if n > M {
            return None;
        }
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
        Some(s)
    }

    /// `C x(k)` of the current state.
    #[inline]
    pub fn output_strict(&self) -> f64 {
        tree_dot(&self.c, &self.x)
    }

    /// Advances `x(k) → x(k+1) = A x(k) + B w(k)` and returns `C x(k+1) + D w(k)`.
    #[inline]
    pub fn advance(&mut self, w: f64) -> f64 {
        let y_next = tree_dot(&self.ca, &self.x) + self.cb_d * w;
        let mut next = [0.0; M];
        for (n, b) in next.iter_mut().zip(&self.b) {
            *n = b * w;
        }
        for (col, &xj) in self.a_cols.iter().zip(&self.x) {
            for (n, a) in next.iter_mut().zip(col) {
                *n += a * xj;
            }
        }
        self.x = next;
        y_next
    }

    /// Returns the state to `x = 0`.
    pub fn reset(&mut self) {
        self.x = [0.0; M];
    }

    /// The state `x(k)` (the model's order first, then zeros).
    pub fn state(&self) -> &[f64; M] {
        &self.x
    }
}

/// `Σ a_i b_i` summed as a balanced tree: three dependent adds instead of seven.
#[inline(always)]
fn tree_dot(a: &[f64; M], b: &[f64; M]) -> f64 {
    let mut p = [0.0; M];
    for ((p, a), b) in p.iter_mut().zip(a).zip(b) {
        *p = a * b;
    }
    ((p[0] + p[1]) + (p[2] + p[3])) + ((p[4] + p[5]) + (p[6] + p[7]))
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
        assert!(p.state()[sys.order()..].iter().all(|&v| v == 0.0));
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
