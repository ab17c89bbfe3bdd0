//! Eigenvalues of real matrices (balanced Schur decomposition) and the poles,
//! spectral radius and stability of discrete state-space models.

use nalgebra::linalg::Schur;
use nalgebra::linalg::balancing::balance_parlett_reinsch;
use nalgebra::{Complex, DMatrix};
use thiserror::Error;

use super::DiscreteSs;

/// Why eigenvalues could not be computed.
#[derive(Debug, Error, Clone, Copy, PartialEq)]
pub enum EigError {
    /// The matrix is not square.
    #[error("field `a`: a {rows} x {cols} matrix has no eigenvalues (allowed: square)")]
    NotSquare {
        /// Rows given.
        rows: usize,
        /// Columns given.
        cols: usize,
    },
    /// An entry is NaN or infinite.
    #[error("field `a`: entry {index} is not finite (allowed: any finite number)")]
    NotFinite {
        /// Column-major flat index of the entry.
        index: usize,
    },
    /// The QR iteration of the Schur decomposition did not converge.
    #[error("the Schur decomposition of a {order} x {order} matrix did not converge")]
    NoConvergence {
        /// Matrix order.
        order: usize,
    },
}

/// Iteration cap per matrix order: the Francis QR needs a handful of sweeps per
/// eigenvalue, so this is far above what a sane matrix needs but stops a runaway.
const SCHUR_SWEEPS_PER_ORDER: usize = 200;

/// Eigenvalues of a real square matrix, largest magnitude first (conjugate pairs
/// adjacent, positive imaginary part first).
///
/// The matrix is balanced first (a diagonal similarity by powers of two, exact in
/// floating point), which matters for companion matrices whose coefficients span
/// many decades.
pub fn eigenvalues(a: &DMatrix<f64>) -> Result<Vec<Complex<f64>>, EigError> {
    if a.nrows() != a.ncols() {
        return Err(EigError::NotSquare {
            rows: a.nrows(),
            cols: a.ncols(),
        });
    }
    if let Some(index) = a.iter().position(|x| !x.is_finite()) {
        return Err(EigError::NotFinite { index });
    }
    let n = a.nrows();
    if n == 0 {
        return Ok(Vec::new());
    }
    let mut m = a.clone();
    balance_parlett_reinsch(&mut m);
    let schur = Schur::try_new(m, f64::EPSILON, SCHUR_SWEEPS_PER_ORDER * n.max(1))
        .ok_or(EigError::NoConvergence { order: n })?;
    let mut ev: Vec<Complex<f64>> = schur.complex_eigenvalues().iter().copied().collect();
    sort_eigenvalues(&mut ev);
    Ok(ev)
}

/// Sorts by decreasing magnitude, then decreasing real part, then decreasing imaginary part.
pub(crate) fn sort_eigenvalues(ev: &mut [Complex<f64>]) {
    ev.sort_by(|x, y| {
        y.norm()
            .total_cmp(&x.norm())
            .then(y.re.total_cmp(&x.re))
            .then(y.im.total_cmp(&x.im))
    });
}

impl DiscreteSs {
    /// The poles: eigenvalues of `A`, largest magnitude first.
    pub fn poles(&self) -> Result<Vec<Complex<f64>>, EigError> {
        eigenvalues(&self.a())
    }

    /// The spectral radius `max |eig(A)|`.
    pub fn spectral_radius(&self) -> Result<f64, EigError> {
        Ok(self.poles()?.iter().map(|z| z.norm()).fold(0.0, f64::max))
    }

    /// Whether every pole lies strictly inside the unit circle.
    pub fn is_stable(&self) -> Result<bool, EigError> {
        Ok(self.spectral_radius()? < 1.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rotation_scaled_has_known_eigenvalues() {
        // r [[cos t, -sin t], [sin t, cos t]] has eigenvalues r e^{±jt}.
        let (r, t) = (0.9_f64, 0.7_f64);
        let a =
            DMatrix::from_row_slice(2, 2, &[r * t.cos(), -r * t.sin(), r * t.sin(), r * t.cos()]);
        let ev = eigenvalues(&a).unwrap();
        assert!((ev[0] - Complex::from_polar(r, t)).norm() < 1e-14);
        assert!((ev[1] - Complex::from_polar(r, -t)).norm() < 1e-14);
    }

    #[test]
    fn rejects_non_finite() {
        let a = DMatrix::from_row_slice(1, 1, &[f64::NAN]);
        assert_eq!(eigenvalues(&a), Err(EigError::NotFinite { index: 0 }));
    }
}
