//! Continuous-time SISO transfer functions `num(s) / den(s)` (descending powers
//! of s): construction from coefficients or factors, evaluation, DC gain, poles,
//! lightly damped modes and the controllable canonical state-space form.

use std::f64::consts::PI;

use nalgebra::{Complex, DMatrix, DVector};
use thiserror::Error;

use super::continuous::ContinuousSs;
use super::poles::EigError;
use super::poly::{poly_eval, poly_mul, poly_roots, poly_trim};

/// Why a transfer function was refused or a quantity of it does not exist.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum TfError {
    /// A coefficient list is empty.
    #[error("field `{field}`: no coefficients given (allowed: at least one)")]
    Empty {
        /// `num` or `den`.
        field: &'static str,
    },
    /// A coefficient or the gain is NaN or infinite.
    #[error("field `{field}`: entry {index} is not finite (allowed: any finite number)")]
    NotFinite {
        /// `num`, `den` or `gain`.
        field: &'static str,
        /// Index of the coefficient (or of the factor).
        index: usize,
    },
    /// The denominator is the zero polynomial.
    #[error("field `den`: all coefficients are zero (allowed: a nonzero polynomial)")]
    ZeroDenominator,
    /// The numerator degree exceeds the denominator degree.
    #[error(
        "field `num`: degree {num_degree} is not allowed for a state-space form (allowed: <= deg den = {den_degree})"
    )]
    Improper {
        /// Degree of the numerator.
        num_degree: usize,
        /// Degree of the denominator.
        den_degree: usize,
    },
    /// The denominator vanishes at s = 0.
    #[error("the DC gain does not exist: the denominator vanishes at s = 0 (pole at the origin)")]
    PoleAtOrigin,
    /// The roots could not be computed.
    #[error("roots: {0}")]
    Roots(#[from] EigError),
}

/// A continuous-time transfer function with real coefficients in descending powers of s.
#[derive(Debug, Clone, PartialEq)]
pub struct TransferFunction {
    num: Vec<f64>,
    den: Vec<f64>,
}

/// One lightly damped (complex-pair) mode of a transfer function.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Mode {
    /// Natural frequency `|p| / 2π` in Hz.
    pub freq_hz: f64,
    /// Damping ratio `ζ = -Re p / |p|`.
    pub zeta: f64,
}

fn check_coeffs(field: &'static str, v: &[f64]) -> Result<(), TfError> {
    if v.is_empty() {
        return Err(TfError::Empty { field });
    }
    match v.iter().position(|x| !x.is_finite()) {
        Some(index) => Err(TfError::NotFinite { field, index }),
        None => Ok(()),
    }
}

impl TransferFunction {
    /// Builds `num(s) / den(s)` from coefficients in descending powers (leading zeros dropped).
    pub fn new(num: Vec<f64>, den: Vec<f64>) -> Result<Self, TfError> {
        check_coeffs("num", &num)?;
        check_coeffs("den", &den)?;
        let den = poly_trim(&den);
        if den == [0.0] {
            return Err(TfError::ZeroDenominator);
        }
        Ok(Self {
            num: poly_trim(&num),
            den,
        })
    }

    /// Builds `gain · Π num_factors / Π den_factors`, each factor a polynomial in
    /// descending powers (e.g. `&[1.0, 1095.0, 1.568e8]` for `s² + 1095 s + 1.568e8`),
    /// the way identified models are printed.
    pub fn from_factors(
        gain: f64,
        num_factors: &[&[f64]],
        den_factors: &[&[f64]],
    ) -> Result<Self, TfError> {
        if !gain.is_finite() {
            return Err(TfError::NotFinite {
                field: "gain",
                index: 0,
            });
        }
        let mut num = vec![gain];
        for f in num_factors {
            check_coeffs("num", f)?;
            num = poly_mul(&num, f);
        }
        let mut den = vec![1.0];
        for f in den_factors {
            check_coeffs("den", f)?;
            den = poly_mul(&den, f);
        }
        Self::new(num, den)
    }

    /// Numerator coefficients, descending powers.
    pub fn num(&self) -> &[f64] {
        &self.num
    }

    /// Denominator coefficients, descending powers.
    pub fn den(&self) -> &[f64] {
        &self.den
    }

    /// Value at a complex point `s`; non-finite at a pole.
    pub fn eval(&self, s: Complex<f64>) -> Complex<f64> {
        poly_eval(&self.num, s) / poly_eval(&self.den, s)
    }

    /// DC gain `num(0) / den(0)`.
    pub fn dc_gain(&self) -> Result<f64, TfError> {
        let d0 = self.den[self.den.len() - 1];
        if d0 == 0.0 {
            return Err(TfError::PoleAtOrigin);
        }
        Ok(self.num[self.num.len() - 1] / d0)
    }

    /// Roots of the denominator, largest magnitude first.
    pub fn poles(&self) -> Result<Vec<Complex<f64>>, TfError> {
        Ok(poly_roots(&self.den)?)
    }

    /// Roots of the numerator, largest magnitude first.
    pub fn zeros(&self) -> Result<Vec<Complex<f64>>, TfError> {
        Ok(poly_roots(&self.num)?)
    }

    /// Natural frequency and damping ratio of every complex pole pair, by increasing frequency.
    pub fn modes(&self) -> Result<Vec<Mode>, TfError> {
        let mut modes: Vec<Mode> = self
            .poles()?
            .into_iter()
            .filter(|p| p.im > 0.0)
            .map(|p| {
                let wn = p.norm();
                Mode {
                    freq_hz: wn / (2.0 * PI),
                    zeta: -p.re / wn,
                }
            })
            .collect();
        modes.sort_by(|x, y| x.freq_hz.total_cmp(&y.freq_hz));
        Ok(modes)
    }

    /// Controllable canonical form: `A` has `-a1 .. -an` (monic denominator) in its
    /// first row and ones on the subdiagonal, `B = e1`, `D` the ratio of leading
    /// coefficients when the degrees are equal; improper systems are refused.
    pub fn to_state_space(&self) -> Result<ContinuousSs, TfError> {
        let n = self.den.len() - 1;
        let m = self.num.len() - 1;
        if m > n {
            return Err(TfError::Improper {
                num_degree: m,
                den_degree: n,
            });
        }
        let lead = self.den[0];
        let den: Vec<f64> = self.den.iter().map(|c| c / lead).collect();
        // Numerator padded to n+1 coefficients, over the monic denominator.
        let mut num = vec![0.0; n + 1 - self.num.len()];
        num.extend(self.num.iter().map(|c| c / lead));
        let d = num[0];
        if n == 0 {
            // A static gain still needs one (unobservable, stable) state.
            return ContinuousSs::new(
                DMatrix::from_element(1, 1, -1.0),
                DVector::from_element(1, 1.0),
                DVector::from_element(1, 0.0),
                d,
            )
            .map_err(|_| TfError::NotFinite {
                field: "num",
                index: 0,
            });
        }
        let mut a = DMatrix::zeros(n, n);
        for k in 0..n {
            a[(0, k)] = -den[k + 1];
        }
        for i in 1..n {
            a[(i, i - 1)] = 1.0;
        }
        let mut b = DVector::zeros(n);
        b[0] = 1.0;
        let c = DVector::from_iterator(n, (0..n).map(|k| num[k + 1] - d * den[k + 1]));
        // Dividing by a tiny leading coefficient can overflow.
        ContinuousSs::new(a, b, c, d).map_err(|_| TfError::NotFinite {
            field: "den",
            index: 0,
        })
    }
}
