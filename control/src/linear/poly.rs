//! Real polynomials as coefficient slices in descending powers: products,
//! evaluation, derivative and roots.

use nalgebra::{Complex, DMatrix};

use super::poles::{EigError, eigenvalues, sort_eigenvalues};

/// Product of two polynomials.
pub fn poly_mul(a: &[f64], b: &[f64]) -> Vec<f64> {
    if a.is_empty() || b.is_empty() {
        return Vec::new();
    }
    let mut out = vec![0.0; a.len() + b.len() - 1];
    for (i, ai) in a.iter().enumerate() {
        for (j, bj) in b.iter().enumerate() {
            out[i + j] += ai * bj;
        }
    }
    out
}

/// Value at a complex point (Horner).
pub fn poly_eval(p: &[f64], s: Complex<f64>) -> Complex<f64> {
    p.iter().fold(Complex::new(0.0, 0.0), |acc, &c| acc * s + c)
}

/// The derivative polynomial.
pub fn poly_derivative(p: &[f64]) -> Vec<f64> {
    let n = p.len();
    if n <= 1 {
        return vec![0.0];
    }
    p[..n - 1]
        .iter()
        .enumerate()
        .map(|(i, c)| c * (n - 1 - i) as f64)
        .collect()
}

/// Drops leading zero coefficients (keeps at least one coefficient).
pub fn poly_trim(p: &[f64]) -> Vec<f64> {
    match p.iter().position(|&c| c != 0.0) {
        Some(i) => p[i..].to_vec(),
        None => vec![0.0],
    }
}

/// Newton steps allowed when polishing one companion-matrix root.
const POLISH_STEPS: usize = 8;

/// Roots of a polynomial (complex, conjugate pairs adjacent, largest magnitude first).
///
/// Eigenvalues of the companion matrix of the polynomial after scaling `s = σ ŝ`
/// so that the constant term of the monic polynomial has magnitude one (coefficients
/// such as those of a fifth-order piezo model span 20 decades otherwise), each
/// polished by Newton steps on the original polynomial that are kept only while
/// they reduce the residual.
pub fn poly_roots(p: &[f64]) -> Result<Vec<Complex<f64>>, EigError> {
    let p = poly_trim(p);
    if let Some(index) = p.iter().position(|x| !x.is_finite()) {
        return Err(EigError::NotFinite { index });
    }
    if p.len() == 1 {
        // A nonzero constant has no roots; the zero polynomial is treated alike.
        return Ok(Vec::new());
    }
    // Trailing zeros are roots at the origin.
    let zeros_at_origin = p.iter().rev().take_while(|&&c| c == 0.0).count();
    let core = &p[..p.len() - zeros_at_origin];
    let n = core.len() - 1;
    let mut roots = vec![Complex::new(0.0, 0.0); zeros_at_origin];
    if n == 0 {
        return Ok(roots);
    }
    let lead = core[0];
    let monic: Vec<f64> = core.iter().map(|c| c / lead).collect();
    let sigma = monic[n].abs().powf(1.0 / n as f64);
    let mut comp = DMatrix::zeros(n, n);
    let mut scale = 1.0;
    for k in 1..=n {
        scale *= sigma;
        comp[(0, k - 1)] = -monic[k] / scale;
    }
    for i in 1..n {
        comp[(i, i - 1)] = 1.0;
    }
    let dp = poly_derivative(core);
    for z in eigenvalues(&comp)? {
        roots.push(polish(core, &dp, z * sigma));
    }
    sort_eigenvalues(&mut roots);
    Ok(roots)
}

fn polish(p: &[f64], dp: &[f64], mut z: Complex<f64>) -> Complex<f64> {
    let mut res = poly_eval(p, z).norm();
    for _ in 0..POLISH_STEPS {
        let d = poly_eval(dp, z);
        if d.norm() == 0.0 || res == 0.0 {
            break;
        }
        let cand = z - poly_eval(p, z) / d;
        let r = poly_eval(p, cand).norm();
        // A NaN residual also stops the polishing.
        if r.is_nan() || r >= res {
            break;
        }
        z = cand;
        res = r;
    }
    // A real polynomial's real roots must stay real when the imaginary part is noise.
    if z.im.abs() <= 1e-14 * z.norm() {
        z.im = 0.0;
    }
    z
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn roots_of_widely_scaled_product_are_recovered() {
        // (s + 6.208e4)(s^2 + 1005 s + 1.393e8): coefficients span 13 decades.
        let p = poly_mul(&[1.0, 6.208e4], &[1.0, 1005.0, 1.393e8]);
        let r = poly_roots(&p).unwrap();
        assert_eq!(r.len(), 3);
        let real = r.iter().find(|z| z.im == 0.0).unwrap();
        assert!((real.re + 6.208e4).abs() < 1e-9 * 6.208e4);
        let pair = r.iter().find(|z| z.im > 0.0).unwrap();
        assert!((pair.norm_sqr() - 1.393e8).abs() < 1e-10 * 1.393e8);
        assert!((2.0 * pair.re + 1005.0).abs() < 1e-8 * 1005.0);
    }

    #[test]
    fn zeros_at_origin_and_constants() {
        let r = poly_roots(&[2.0, -2.0, 0.0, 0.0]).unwrap();
        assert_eq!(r.len(), 3);
        assert!((r[0] - Complex::new(1.0, 0.0)).norm() < 1e-15);
        assert_eq!(r[1], Complex::new(0.0, 0.0));
        assert!(poly_roots(&[0.0, 3.0]).unwrap().is_empty());
    }
}
