//! P-I weights by least squares with sign constraints (000 §2.3.2, constrained).
//!
//! Unconstrained least squares may give a weight below zero (Table 1 of 000 has
//! `q_9 = −0.0170`). Keeping `q_i ≥ 0` for every operator beyond the first keeps the
//! loading curve's slope `Σ_{j≤i} q_j` increasing, so the model stays monotone and
//! invertible. The problem `min ‖Φ q − y‖²` subject to `q_i ≥ 0 (i ≥ free)` is a
//! convex QP: when the unconstrained minimiser already satisfies the bounds it is the
//! answer; otherwise clarabel solves the QP on the column-scaled Gram matrix and the
//! result is polished to the exact minimiser of its active set
//! ([`crate::qp::solve_clarabel`]).

use nalgebra::DMatrix;

use super::{IdentifyError, PiFit, check_records, operator_names, solve_columns};
use crate::hysteresis::{PrandtlIshlinskii, operator_matrix};
use crate::qp::{QpProblem, solve_clarabel};

/// Fits the weights of a classical P-I model (000 eq. 3) to `(u, y)` with
/// `q_i ≥ 0` for every `i ≥ free` (0-based; `free = 1` leaves only the first weight,
/// the slope at the turning points, unconstrained; `free = thresholds.len()` is
/// plain least squares).
pub fn pi_least_squares_nonneg(
    u: &[f64],
    y: &[f64],
    thresholds: &[f64],
    free: usize,
) -> Result<PiFit, IdentifyError> {
    let n = thresholds.len();
    if free > n {
        return Err(IdentifyError::FreeWeights {
            got: free,
            operators: n,
        });
    }
    // The unconstrained fit also checks the records and detects collinear operators;
    // where it meets the bounds it is the answer.
    let plain = super::pi_least_squares(u, y, thresholds)?;
    if plain.model.weights()[free..].iter().all(|&v| v >= 0.0) {
        return Ok(plain);
    }
    let phi = operator_matrix(thresholds, u)?;
    let range = check_records(u, y, n, ("u", "y"))?;
    let q = solve_qp(&phi, y, free)?;
    let model = PrandtlIshlinskii::new(thresholds.to_vec(), q)?;
    let fitted = model.evaluate(u);
    Ok(PiFit::new(model, y, &fitted, range))
}

/// `min ½ q̃ᵀ (SΦᵀΦS) q̃ − (SΦᵀy)ᵀ q̃` s.t. `−q̃_i ≤ 0 (i ≥ free)`, with `S` the
/// inverse column norms, then `q = S q̃`.
fn solve_qp(phi: &DMatrix<f64>, y: &[f64], free: usize) -> Result<Vec<f64>, IdentifyError> {
    let n = phi.ncols();
    let scale: Vec<f64> = (0..n).map(|j| 1.0 / phi.column(j).norm()).collect();
    let gram = phi.tr_mul(phi);
    let mut h = vec![0.0; n * n];
    for i in 0..n {
        for j in 0..n {
            h[i * n + j] = gram[(i, j)] * scale[i] * scale[j];
        }
    }
    let yv = nalgebra::DVector::from_column_slice(y);
    let g: Vec<f64> = (0..n).map(|j| -phi.column(j).dot(&yv) * scale[j]).collect();
    let m = n - free;
    let mut a = vec![0.0; m * n];
    for (row, j) in (free..n).enumerate() {
        a[row * n + j] = -1.0;
    }
    let b = vec![0.0; m];
    let problem = QpProblem {
        n,
        m,
        h: &h,
        g: &g,
        a: &a,
        b: &b,
    };
    let x = solve_clarabel(&problem).map_err(|e| IdentifyError::ConstrainedSolve {
        message: e.to_string(),
    })?;
    // The bounds hold exactly: a polished zero may come back as −1e-18.
    Ok(x.iter()
        .zip(&scale)
        .enumerate()
        .map(|(j, (v, s))| if j >= free { (v * s).max(0.0) } else { v * s })
        .collect())
}

/// A P-I fit with a constant output offset fitted beside the weights.
#[derive(Debug, Clone, PartialEq)]
pub struct PiOffsetFit {
    /// The weights and the error statistics of `y − offset − H[u]`.
    pub fit: PiFit,
    /// The fitted constant `c` of `y ≈ c + H[u]`.
    pub offset: f64,
}

/// Fits `y ≈ c + Σ q_i F_{r_i}[u]`: the P-I weights and a constant `c` together.
///
/// The one-sided play operators start at rest (`F_r[u](0) = f_r(u(0), 0)`), so on a
/// symmetric excitation the model's loop is centred at `−Σ q_i r_i / 2`, not at the
/// sensor's rest value; a real record then needs the constant, which also takes the
/// sensor's bias.
pub fn pi_least_squares_offset(
    u: &[f64],
    y: &[f64],
    thresholds: &[f64],
) -> Result<PiOffsetFit, IdentifyError> {
    let n = thresholds.len();
    let ops = operator_matrix(thresholds, u)?;
    let range = check_records(u, y, n + 1, ("u", "y"))?;
    let mut phi = DMatrix::from_element(u.len(), n + 1, 1.0);
    phi.columns_mut(1, n).copy_from(&ops);
    let mut names = vec!["offset (constant)".to_string()];
    names.extend(operator_names(thresholds));
    let x = solve_columns(phi, y, &names, 1)?;
    let offset = x[0];
    let model = PrandtlIshlinskii::new(thresholds.to_vec(), x[1..].to_vec())?;
    let fitted: Vec<f64> = model.evaluate(u).iter().map(|w| w + offset).collect();
    Ok(PiOffsetFit {
        fit: PiFit::new(model, y, &fitted, range),
        offset,
    })
}
