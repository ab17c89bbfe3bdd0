//! A discrete-time linear model of a chosen order fitted to a measured frequency
//! response (000 §2.3.1: the linear part from a small-amplitude sine sweep; 001 §3.3:
//! `P_m` from band-limited white noise).
//!
//! # Method
//!
//! The fit works in the frequency domain, on an H1 estimate
//! ([`crate::metrics::h1_estimate`]), rather than on the time records: the estimate
//! has already averaged the output noise out, its coherence says which points to
//! trust, the band of interest is chosen explicitly, and the cost of the fit depends on
//! the number of frequency points (hundreds to thousands), not on the record length.
//!
//! The model is `G(z) = z^{-d} B(z) / A(z)` with `n` poles, `n − r` zeros (relative
//! degree `r`) and `d` samples of input delay. Rational fitting in `z^{-1}` on a band
//! far below Nyquist is badly conditioned (the powers `e^{-jkωTs}` are nearly
//! collinear there), so the rational function is fitted in the bilinear variable
//! `w = (z − 1)/(z + 1)`, which is `j tan(ωTs/2)` on the unit circle, scaled by
//! `Ω = tan(π f_max Ts)` so that the band maps onto `w̃ = w/Ω ∈ j[0, 1]`:
//!
//! `G = (1 − w)^r β(w̃) / α(w̃)`, `α` monic of degree `n`, `β` of degree `n − r`.
//!
//! The factor `(1 − w)^r` puts `r` zeros at `w = 1`, i.e. at `z = ∞`, which is exactly
//! relative degree `r` in `z`; the substitution is exact, nothing is approximated.
//!
//! 1. **Levy's linearisation refined by Sanathanan-Koerner iterations**: minimise
//!    `Σ W_k |(1 − w_k)^r β(w̃_k) − Ĥ_k α(w̃_k)|² / |α_prev(w̃_k)|²`, a linear least-squares
//!    problem, until `α` stops changing (Levy is the first step, `α_prev = 1`).
//! 2. **Gauss-Newton (Levenberg-Marquardt)** on the output-error cost itself,
//!    `Σ W_k |G(w̃_k) − Ĥ_k|²`, from the Sanathanan-Koerner solution: its fixed point is
//!    close to but not exactly the minimiser of the output error.
//! 3. **Stability**: poles of `α` in the right half `w̃`-plane (outside the unit circle
//!    in `z`) are *reflected* across the imaginary axis (`z → 1/z̄`), which leaves `|G|`
//!    unchanged on the unit circle, and the numerator is refitted with the poles held;
//!    the number reflected is reported in [`DynamicsFit::reflected_poles`]. (A pole
//!    left exactly on the unit circle is refused as [`DynamicsFitError::Marginal`].)
//!
//! Iteration counts and stopping rules: Sanathanan-Koerner stops when `α` changes by
//! less than 1e-7 relative (it only has to land in the right basin); Levenberg-
//! Marquardt stops when a Gauss-Newton step could gain less than 1e-6 of the cost, or
//! an accepted step gains less than 1e-8. Since `α` is monic in `w̃`, a pole exactly
//! at `z = −1` (`w̃ = ∞`) cannot be represented.
//!
//! The weights are the inverse variance of the H1 estimate (Bendat & Piersol):
//! `var Ĥ ≈ (1 − γ²) |H|² / (2 n_d γ²)`, so `W_k = γ_k² / ((1 − γ_k²) |Ĥ_k|²)`, with `γ²`
//! capped at [`COHERENCE_CAP`]. The fit is thus in relative error, the measure a Bode
//! plot shows, and points with poor coherence count less; points below
//! `min_coherence` are left out altogether.
//!
//! Accuracy limit: the poles and zeros are the roots of the fitted polynomials in
//! `w̃`, and roots of high-degree polynomials are sensitive to rounding. Exact data
//! are reproduced to about 1e-12 up to order 10 with distinct roots; a root of
//! multiplicity `m` is found only to about `ε^(1/m)`, at order 16 over a band with
//! modes from 100 Hz to 3 kHz (10 kHz sampling) the error grows to about 1e-4, and
//! near order 20 the linearised problem can become numerically singular (reported
//! as [`DynamicsFitError::Singular`]).
//!
//! The poles and zeros are mapped back to `z` and the model is realised as a cascade
//! of first- and second-order sections (each in controllable canonical form). Unlike
//! one companion matrix of order `n`, whose roots are hypersensitive to rounding of
//! its coefficients, the cascade keeps the fitted poles to rounding accuracy, and its
//! relative degree is structural: `D = 0` and the first `r − 1` Markov parameters are
//! exact zeros.

use std::f64::consts::PI;

use nalgebra::{Complex, DMatrix, DVector};
use thiserror::Error;

use crate::linear::poly::poly_roots;
use crate::linear::{DiscreteSs, EigError, SsError};
use crate::metrics::FrfEstimate;

/// The highest model order accepted.
pub const MAX_ORDER: usize = 20;

/// The longest input delay accepted, in samples.
pub const MAX_DELAY_SAMPLES: usize = 1000;

/// Coherences above this are treated as this value when weighting (so that a
/// noise-free estimate, `γ² = 1`, still has finite weights).
pub const COHERENCE_CAP: f64 = 0.999_999;

/// Sanathanan-Koerner iterations at most.
const SK_MAX_ITERATIONS: usize = 50;

/// Levenberg-Marquardt iterations at most.
const LM_MAX_ITERATIONS: usize = 100;

/// Relative change of the denominator that ends the Sanathanan-Koerner iterations
/// (they only provide the starting point of Levenberg-Marquardt).
const SK_TOLERANCE: f64 = 1e-7;

/// Levenberg-Marquardt stops when a Gauss-Newton step could lower the cost by less
/// than this fraction: far below the statistical spread of the cost itself,
/// `√(2 / (2K))` for `K` points.
const LM_TOLERANCE: f64 = 1e-6;

/// Restarts of the whole fit at the delay found, when the delay is free.
const DELAY_RESTARTS: usize = 4;

/// Levenberg-Marquardt also stops when an accepted step lowers the cost by less
/// than this fraction (a flat valley that is not worth crawling along).
const LM_STALL: f64 = 1e-8;

/// Why a dynamics fit was refused or failed.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum DynamicsFitError {
    /// A configuration value is outside its range.
    #[error("field `{field}`: {value} is not allowed (allowed: {allowed})")]
    OutOfRange {
        /// The field's name.
        field: &'static str,
        /// The value given, printed.
        value: String,
        /// The allowed range, in words.
        allowed: String,
    },
    /// A field of the frequency-response estimate has the wrong length.
    #[error(
        "field `{field}`: length {got} is not allowed (allowed: equal to the length of `freqs_hz` = {expected})"
    )]
    LengthMismatch {
        /// `h` or `coherence`.
        field: &'static str,
        /// Its length.
        got: usize,
        /// The length of `freqs_hz`.
        expected: usize,
    },
    /// A value is NaN or infinite.
    #[error("field `{field}`: entry {index} is not finite (allowed: any finite number)")]
    NotFinite {
        /// `freqs_hz`, `h` or `coherence`.
        field: &'static str,
        /// Index of the first bad entry.
        index: usize,
    },
    /// The frequencies are not positive and strictly increasing.
    #[error(
        "field `freqs_hz`: entry {index} = {value} is not allowed (allowed: > 0 and > the previous frequency)"
    )]
    Frequencies {
        /// Index of the offending entry.
        index: usize,
        /// Its value.
        value: f64,
    },
    /// Too few frequency points in the band for the number of unknowns.
    #[error(
        "field `freqs_hz`: {got} points in f_min_hz..=f_max_hz = {f_min_hz}..={f_max_hz} Hz is not allowed (allowed: at least {needed}, one per unknown)"
    )]
    TooFewPoints {
        /// Points in the band.
        got: usize,
        /// Unknowns of the model.
        needed: usize,
        /// Lower band edge.
        f_min_hz: f64,
        /// Upper band edge.
        f_max_hz: f64,
    },
    /// Too few points in the band reach the coherence threshold.
    #[error(
        "field `min_coherence`: only {got} of the {in_band} points in the band have coherence >= {min_coherence} (highest: {best:.4}); the fit needs at least {needed} (allowed: a threshold that keeps {needed} points, or a better excited band)"
    )]
    LowCoherence {
        /// Points at or above the threshold.
        got: usize,
        /// Points in the band.
        in_band: usize,
        /// The threshold.
        min_coherence: f64,
        /// The highest coherence in the band.
        best: f64,
        /// Unknowns of the model.
        needed: usize,
    },
    /// The linear least-squares problem is singular (e.g. the estimate is zero).
    #[error("the least-squares problem is singular: {0}")]
    Singular(&'static str),
    /// After reflection some pole is still on the unit circle.
    #[error("the fitted model has a pole on the unit circle (spectral radius {0})")]
    Marginal(f64),
    /// The roots of the fitted polynomials could not be computed.
    #[error("roots of the fitted polynomials: {0}")]
    Roots(#[from] EigError),
    /// The realised model was refused (e.g. overflowed).
    #[error("the realised model: {0}")]
    Model(#[from] SsError),
}

fn out_of_range(
    field: &'static str,
    value: impl ToString,
    allowed: impl ToString,
) -> DynamicsFitError {
    DynamicsFitError::OutOfRange {
        field,
        value: value.to_string(),
        allowed: allowed.to_string(),
    }
}

/// What to fit: model structure, band and coherence threshold, validated once.
#[derive(Debug, Clone, PartialEq)]
pub struct DynamicsFitConfig {
    ts_s: f64,
    order: usize,
    relative_degree: usize,
    delay_samples: usize,
    f_min_hz: f64,
    f_max_hz: f64,
    min_coherence: f64,
}

impl DynamicsFitConfig {
    /// Validates a fit: sample time `ts_s > 0`, `order` in `1..=20` poles,
    /// `relative_degree` in `0..=order` (0: biproper, 1: strictly proper), input delay
    /// `delay_samples` in `0..=1000`, band `0 <= f_min_hz < f_max_hz < 1/(2 ts_s)` and
    /// `min_coherence` in `[0, 1)`.
    pub fn new(
        ts_s: f64,
        order: usize,
        relative_degree: usize,
        delay_samples: usize,
        f_min_hz: f64,
        f_max_hz: f64,
        min_coherence: f64,
    ) -> Result<Self, DynamicsFitError> {
        if !(ts_s.is_finite() && ts_s > 0.0) {
            return Err(out_of_range("ts_s", ts_s, "finite and > 0"));
        }
        if !(1..=MAX_ORDER).contains(&order) {
            return Err(out_of_range("order", order, format!("1..={MAX_ORDER}")));
        }
        if relative_degree > order {
            return Err(out_of_range(
                "relative_degree",
                relative_degree,
                format!("0..={order}, the order"),
            ));
        }
        if delay_samples > MAX_DELAY_SAMPLES {
            return Err(out_of_range(
                "delay_samples",
                delay_samples,
                format!("0..={MAX_DELAY_SAMPLES}"),
            ));
        }
        if !(f_min_hz.is_finite() && f_min_hz >= 0.0) {
            return Err(out_of_range("f_min_hz", f_min_hz, "finite and >= 0"));
        }
        let nyquist_hz = 0.5 / ts_s;
        if !(f_max_hz.is_finite() && f_max_hz > f_min_hz && f_max_hz < nyquist_hz) {
            return Err(out_of_range(
                "f_max_hz",
                f_max_hz,
                format!("> f_min_hz = {f_min_hz} and < the Nyquist frequency {nyquist_hz} Hz"),
            ));
        }
        if !(min_coherence.is_finite() && (0.0..1.0).contains(&min_coherence)) {
            return Err(out_of_range(
                "min_coherence",
                min_coherence,
                "0 <= min_coherence < 1",
            ));
        }
        Ok(Self {
            ts_s,
            order,
            relative_degree,
            delay_samples,
            f_min_hz,
            f_max_hz,
            min_coherence,
        })
    }

    /// Sample time of the model.
    pub fn ts_s(&self) -> f64 {
        self.ts_s
    }
    /// Number of poles `n`.
    pub fn order(&self) -> usize {
        self.order
    }
    /// Poles minus zeros `r`.
    pub fn relative_degree(&self) -> usize {
        self.relative_degree
    }
    /// Input delay `d` in samples.
    pub fn delay_samples(&self) -> usize {
        self.delay_samples
    }
    /// Lower edge of the fitted band.
    pub fn f_min_hz(&self) -> f64 {
        self.f_min_hz
    }
    /// Upper edge of the fitted band.
    pub fn f_max_hz(&self) -> f64 {
        self.f_max_hz
    }
    /// Points with a lower coherence are left out.
    pub fn min_coherence(&self) -> f64 {
        self.min_coherence
    }
    /// Number of real unknowns: `n` denominator and `n − r + 1` numerator coefficients.
    pub(crate) fn unknowns(&self) -> usize {
        2 * self.order - self.relative_degree + 1
    }
}

/// A fitted model and how well it matches the estimate it was fitted to.
#[derive(Debug, Clone, PartialEq)]
pub struct DynamicsFit {
    /// The model without the input delay: `order` states, relative degree as configured.
    pub model: DiscreteSs,
    /// Input delay `d` in samples, in front of `model`.
    pub delay_samples: usize,
    /// Frequency points the fit used (in the band and coherent enough).
    pub points_used: usize,
    /// `√(Σ c_k |G_k − Ĥ_k|² / |Ĥ_k|² / Σ c_k)` over the points used, `c_k = γ²/(1 − γ²)`.
    pub weighted_rms_relative_error: f64,
    /// Largest `|20 log10 |G_k / Ĥ_k||` over the points used, in dB.
    pub max_mag_error_db: f64,
    /// Largest `|arg(G_k / Ĥ_k)|` over the points used, in degrees.
    pub max_phase_error_deg: f64,
    /// Poles that came out unstable and were reflected into the unit circle.
    pub reflected_poles: usize,
    /// Sanathanan-Koerner iterations run.
    pub sk_iterations: usize,
    /// Levenberg-Marquardt iterations run.
    pub lm_iterations: usize,
}

impl DynamicsFit {
    /// `z^{-d} G(e^{j2πf Ts})`: the fitted response including the delay.
    pub fn freq_response(&self, freq_hz: f64) -> Complex<f64> {
        let phase = -2.0 * PI * freq_hz * self.model.ts_s() * self.delay_samples as f64;
        self.model.freq_response(freq_hz) * Complex::from_polar(1.0, phase)
    }

    /// The model with its delay as `d` extra states (a shift register at the input):
    /// order `n + d`, the same transfer function `z^{-d} G(z)`.
    pub fn model_with_delay(&self) -> Result<DiscreteSs, DynamicsFitError> {
        with_input_delay(&self.model, self.delay_samples)
    }
}

/// `z^{-d} G(z)` as a state-space model of order `n + d`: the delay line comes first
/// in the state vector, `x_delay(k+1) = [u(k), x_delay,1(k), …]`, and its last entry
/// drives `G`; `delay_samples` at most 1000.
pub fn with_input_delay(
    g: &DiscreteSs,
    delay_samples: usize,
) -> Result<DiscreteSs, DynamicsFitError> {
    if delay_samples > MAX_DELAY_SAMPLES {
        return Err(out_of_range(
            "delay_samples",
            delay_samples,
            format!("0..={MAX_DELAY_SAMPLES}"),
        ));
    }
    if delay_samples == 0 {
        return Ok(g.clone());
    }
    let (n, d) = (g.order(), delay_samples);
    let big = n + d;
    let mut a = vec![0.0; big * big];
    let mut b = vec![0.0; big];
    let mut c = vec![0.0; big];
    b[0] = 1.0;
    for i in 1..d {
        a[i * big + i - 1] = 1.0;
    }
    let (ga, gb, gc) = (g.a_flat(), g.b_flat(), g.c_flat());
    for i in 0..n {
        for j in 0..n {
            a[(d + i) * big + d + j] = ga[i * n + j];
        }
        a[(d + i) * big + d - 1] = gb[i];
        c[d + i] = gc[i];
    }
    c[d - 1] = g.d();
    Ok(DiscreteSs::from_flat(big, a, b, c, 0.0, g.ts_s())?)
}

/// The frequency points a fit uses, in the scaled bilinear variable.
#[derive(Debug, Clone)]
pub(crate) struct Points {
    /// `ω Ts` in rad per sample.
    pub(crate) omega_ts: Vec<f64>,
    /// `x = tan(ωTs/2) / Ω`, so that `w̃ = j x`.
    pub(crate) x: Vec<f64>,
    /// The estimate `Ĥ`.
    pub(crate) h: Vec<Complex<f64>>,
    /// `γ²/(1 − γ²)`, capped.
    pub(crate) c: Vec<f64>,
    /// `Ω = tan(π f_max Ts)`.
    pub(crate) omega_scale: f64,
}

impl Points {
    /// Checks the estimate and keeps the points in the band with enough coherence.
    pub(crate) fn select(
        frf: &FrfEstimate,
        config: &DynamicsFitConfig,
    ) -> Result<Self, DynamicsFitError> {
        let len = frf.freqs_hz.len();
        for (field, got) in [("h", frf.h.len()), ("coherence", frf.coherence.len())] {
            if got != len {
                return Err(DynamicsFitError::LengthMismatch {
                    field,
                    got,
                    expected: len,
                });
            }
        }
        for (index, &value) in frf.freqs_hz.iter().enumerate() {
            if !value.is_finite() {
                return Err(DynamicsFitError::NotFinite {
                    field: "freqs_hz",
                    index,
                });
            }
            if value <= 0.0 || (index > 0 && value <= frf.freqs_hz[index - 1]) {
                return Err(DynamicsFitError::Frequencies { index, value });
            }
        }
        let needed = config.unknowns();
        let band: Vec<usize> = (0..len)
            .filter(|&k| (config.f_min_hz..=config.f_max_hz).contains(&frf.freqs_hz[k]))
            .collect();
        for &k in &band {
            if !(frf.h[k].re.is_finite() && frf.h[k].im.is_finite()) {
                return Err(DynamicsFitError::NotFinite {
                    field: "h",
                    index: k,
                });
            }
            if !frf.coherence[k].is_finite() {
                return Err(DynamicsFitError::NotFinite {
                    field: "coherence",
                    index: k,
                });
            }
        }
        if band.len() < needed {
            return Err(DynamicsFitError::TooFewPoints {
                got: band.len(),
                needed,
                f_min_hz: config.f_min_hz,
                f_max_hz: config.f_max_hz,
            });
        }
        let kept: Vec<usize> = band
            .iter()
            .copied()
            .filter(|&k| frf.coherence[k] >= config.min_coherence && frf.h[k].norm() > 0.0)
            .collect();
        if kept.len() < needed {
            return Err(DynamicsFitError::LowCoherence {
                got: kept.len(),
                in_band: band.len(),
                min_coherence: config.min_coherence,
                best: band.iter().map(|&k| frf.coherence[k]).fold(0.0, f64::max),
                needed,
            });
        }
        let omega_scale = (PI * config.f_max_hz * config.ts_s).tan();
        let omega_ts: Vec<f64> = kept
            .iter()
            .map(|&k| 2.0 * PI * frf.freqs_hz[k] * config.ts_s)
            .collect();
        Ok(Self {
            x: omega_ts
                .iter()
                .map(|&o| (0.5 * o).tan() / omega_scale)
                .collect(),
            omega_ts,
            h: kept.iter().map(|&k| frf.h[k]).collect(),
            c: kept
                .iter()
                .map(|&k| {
                    let g2 = frf.coherence[k].clamp(0.0, COHERENCE_CAP);
                    g2 / (1.0 - g2)
                })
                .collect(),
            omega_scale,
        })
    }

    /// Number of points.
    pub(crate) fn len(&self) -> usize {
        self.x.len()
    }

    /// The estimate with a (possibly fractional) delay of `tau` samples removed.
    pub(crate) fn delay_removed(&self, tau: f64) -> Vec<Complex<f64>> {
        self.h
            .iter()
            .zip(&self.omega_ts)
            .map(|(h, o)| h * Complex::from_polar(1.0, o * tau))
            .collect()
    }
}

/// A rational function in `w̃`, `(1 − Ω w̃)^r β(w̃) / α(w̃)` (coefficients ascending, `α`
/// monic with its leading 1 not stored), times a residual delay `e^{-jωτTs}`.
#[derive(Debug, Clone)]
pub(crate) struct Rational {
    alpha: Vec<f64>,
    beta: Vec<f64>,
    r: usize,
    /// Residual delay in samples (zero unless the delay is a free parameter).
    pub(crate) tau: f64,
}

/// Per-point values the fit reuses: powers of `w̃` and the factor `(1 − w)^r`.
struct Basis {
    /// `w̃_k^i` for `i = 0..=n`, row `k`.
    pow: Vec<Vec<Complex<f64>>>,
    /// `(1 − w_k)^r`.
    f: Vec<Complex<f64>>,
    /// `ω_k Ts`.
    omega_ts: Vec<f64>,
}

impl Basis {
    fn new(points: &Points, n: usize, r: usize) -> Self {
        let pow = points
            .x
            .iter()
            .map(|&x| {
                let w = Complex::new(0.0, x);
                let mut p = Vec::with_capacity(n + 1);
                let mut acc = Complex::new(1.0, 0.0);
                for _ in 0..=n {
                    p.push(acc);
                    acc *= w;
                }
                p
            })
            .collect();
        let f = points
            .x
            .iter()
            .map(|&x| Complex::new(1.0, -points.omega_scale * x).powu(r as u32))
            .collect();
        Self {
            pow,
            f,
            omega_ts: points.omega_ts.clone(),
        }
    }
}

impl Rational {
    fn den(&self, pow: &[Complex<f64>]) -> Complex<f64> {
        let n = self.alpha.len();
        self.alpha
            .iter()
            .zip(pow)
            .map(|(a, p)| p * *a)
            .sum::<Complex<f64>>()
            + pow[n]
    }

    fn num(&self, pow: &[Complex<f64>], f: Complex<f64>) -> Complex<f64> {
        f * self
            .beta
            .iter()
            .zip(pow)
            .map(|(b, p)| p * *b)
            .sum::<Complex<f64>>()
    }

    /// The rational part alone at point `k`.
    fn eval_rational(&self, basis: &Basis, k: usize) -> Complex<f64> {
        self.num(&basis.pow[k], basis.f[k]) / self.den(&basis.pow[k])
    }

    /// The residual delay factor `e^{-jω_k τ Ts}`.
    fn delay_factor(&self, basis: &Basis, k: usize) -> Complex<f64> {
        Complex::from_polar(1.0, -basis.omega_ts[k] * self.tau)
    }

    /// The model at point `k`, residual delay included.
    fn eval(&self, basis: &Basis, k: usize) -> Complex<f64> {
        self.eval_rational(basis, k) * self.delay_factor(basis, k)
    }

    /// `Σ W_k |G_k − H_k|²` with `W_k = c_k / |H_k|²`.
    fn cost(&self, basis: &Basis, points: &Points, h: &[Complex<f64>]) -> f64 {
        (0..points.len())
            .map(|k| points.c[k] * (self.eval(basis, k) - h[k]).norm_sqr() / h[k].norm_sqr())
            .sum()
    }
}

/// Solves `min ‖a θ − b‖₂` by Householder QR with unit-norm columns; `None` if
/// `a` is numerically rank deficient.
fn lstsq(mut a: DMatrix<f64>, b: DVector<f64>) -> Option<DVector<f64>> {
    let cols = a.ncols();
    let mut scale = vec![0.0; cols];
    for j in 0..cols {
        let norm = a.column(j).norm();
        if !(norm > 0.0 && norm.is_finite()) {
            return None;
        }
        scale[j] = norm;
        a.column_mut(j).unscale_mut(norm);
    }
    let qr = a.qr();
    let r = qr.r();
    let rmax = (0..cols).map(|i| r[(i, i)].abs()).fold(0.0, f64::max);
    if (0..cols).any(|i| r[(i, i)].abs() <= 1e-14 * rmax) {
        return None;
    }
    let mut rhs = b;
    qr.q_tr_mul(&mut rhs);
    let top = rhs.rows(0, cols).into_owned();
    let x = r.solve_upper_triangular(&top)?;
    Some(DVector::from_iterator(
        cols,
        (0..cols).map(|j| x[j] / scale[j]),
    ))
}

/// QR of `jac` with unit-norm columns: `(R, Qᵀ res, column norms)`, or `None` if a
/// column is zero or not finite.
fn factor(
    jac: &DMatrix<f64>,
    res: &DVector<f64>,
) -> Option<(DMatrix<f64>, DVector<f64>, Vec<f64>)> {
    let p = jac.ncols();
    let mut a = jac.clone();
    let mut norms = vec![0.0; p];
    for j in 0..p {
        let norm = a.column(j).norm();
        if !(norm > 0.0 && norm.is_finite()) {
            return None;
        }
        norms[j] = norm;
        a.column_mut(j).unscale_mut(norm);
    }
    let qr = a.qr();
    let mut rhs = res.clone();
    qr.q_tr_mul(&mut rhs);
    Some((qr.r(), rhs.rows(0, p).into_owned(), norms))
}

/// Writes the complex value `v` into rows `2k`, `2k + 1` (real, imaginary parts).
fn put(m: &mut DMatrix<f64>, k: usize, j: usize, v: Complex<f64>) {
    m[(2 * k, j)] = v.re;
    m[(2 * k + 1, j)] = v.im;
}

/// Outcome of the rational fit before realisation.
pub(crate) struct CoreFit {
    pub(crate) rational: Rational,
    /// `Σ W_k |G_k − H_k|²` at the end.
    pub(crate) cost: f64,
    pub(crate) sk_iterations: usize,
    pub(crate) lm_iterations: usize,
    pub(crate) reflected_poles: usize,
}

/// Fits `(1 − w)^r β / α` of order `n` to `h` (the known delay already removed) at
/// `points`; with `free_delay` a residual delay `τ` is fitted too, from zero.
pub(crate) fn fit_rational(
    points: &Points,
    h: &[Complex<f64>],
    n: usize,
    r: usize,
    free_delay: bool,
) -> Result<CoreFit, DynamicsFitError> {
    let basis = Basis::new(points, n, r);
    let nb = n - r + 1;
    let k_len = points.len();
    let sqrt_w: Vec<f64> = (0..k_len)
        .map(|k| (points.c[k] / h[k].norm_sqr()).sqrt())
        .collect();

    // 1. Levy, then Sanathanan-Koerner: weights 1/|α_prev|².
    let mut rat = Rational {
        alpha: vec![0.0; n],
        beta: vec![0.0; nb],
        r,
        tau: 0.0,
    };
    let mut den_prev = vec![1.0; k_len];
    let mut sk_iterations = 0;
    for it in 0..SK_MAX_ITERATIONS {
        let mut a = DMatrix::zeros(2 * k_len, nb + n);
        let mut b = DVector::zeros(2 * k_len);
        for k in 0..k_len {
            let v = sqrt_w[k] / den_prev[k];
            let pow = &basis.pow[k];
            for i in 0..nb {
                put(&mut a, k, i, basis.f[k] * pow[i] * v);
            }
            for i in 0..n {
                put(&mut a, k, nb + i, -h[k] * pow[i] * v);
            }
            let rhs = h[k] * pow[n] * v;
            b[2 * k] = rhs.re;
            b[2 * k + 1] = rhs.im;
        }
        let theta = lstsq(a, b).ok_or(DynamicsFitError::Singular(
            "the linearised fit has dependent columns (is the estimate zero or the order too high for the points?)",
        ))?;
        let alpha_new: Vec<f64> = theta.iter().skip(nb).copied().collect();
        let change = alpha_new
            .iter()
            .zip(&rat.alpha)
            .map(|(x, y)| (x - y).powi(2))
            .sum::<f64>()
            .sqrt();
        let size = 1.0 + alpha_new.iter().map(|x| x * x).sum::<f64>().sqrt();
        rat.beta = theta.iter().take(nb).copied().collect();
        rat.alpha = alpha_new;
        sk_iterations = it + 1;
        for k in 0..k_len {
            den_prev[k] = rat.den(&basis.pow[k]).norm();
        }
        if den_prev.iter().any(|d| !(d.is_finite() && *d > 0.0)) {
            return Err(DynamicsFitError::Singular(
                "the fitted denominator vanishes at a data point",
            ));
        }
        if it > 0 && change <= SK_TOLERANCE * size {
            break;
        }
    }

    // 2. Levenberg-Marquardt on the output error, then with the delay free.
    let (mut cost, mut lm_iterations) =
        levenberg_marquardt(&mut rat, &basis, points, h, &sqrt_w, false);
    if free_delay {
        let (c, it) = levenberg_marquardt(&mut rat, &basis, points, h, &sqrt_w, true);
        cost = c;
        lm_iterations += it;
    }

    // 3. Reflect unstable poles and refit the numerator with the poles held.
    let mut den_desc: Vec<f64> = vec![1.0];
    den_desc.extend(rat.alpha.iter().rev());
    let roots = poly_roots(&den_desc)?;
    let reflected_poles = roots.iter().filter(|p| p.re > 0.0).count();
    if reflected_poles > 0 {
        let stable: Vec<Complex<f64>> = roots
            .iter()
            .map(|p| if p.re > 0.0 { -p.conj() } else { *p })
            .collect();
        let asc = poly_from_roots(&stable);
        rat.alpha = asc[..n].to_vec();
        let mut a = DMatrix::zeros(2 * k_len, nb);
        let mut b = DVector::zeros(2 * k_len);
        for k in 0..k_len {
            let pow = &basis.pow[k];
            let v = rat.delay_factor(&basis, k) * sqrt_w[k] / rat.den(pow);
            for i in 0..nb {
                put(&mut a, k, i, basis.f[k] * pow[i] * v);
            }
            let rhs = h[k] * sqrt_w[k];
            b[2 * k] = rhs.re;
            b[2 * k + 1] = rhs.im;
        }
        let beta = lstsq(a, b).ok_or(DynamicsFitError::Singular(
            "the numerator refit after pole reflection has dependent columns",
        ))?;
        rat.beta = beta.iter().copied().collect();
        cost = rat.cost(&basis, points, h);
    }
    Ok(CoreFit {
        rational: rat,
        cost,
        sk_iterations,
        lm_iterations,
        reflected_poles,
    })
}

/// Levenberg-Marquardt on `Σ W_k |G_k − H_k|²` from `rat`, over the coefficients and,
/// with `free_delay`, the residual delay; returns the final cost and the iterations.
///
/// The Jacobian is factored once per iteration (`J = QR`); each damping trial then
/// solves only the small stacked problem `[R; √λ I] δ = [Qᵀ(−e); 0]` in unit-norm
/// columns (Moré's scheme in MINPACK).
fn levenberg_marquardt(
    rat: &mut Rational,
    basis: &Basis,
    points: &Points,
    h: &[Complex<f64>],
    sqrt_w: &[f64],
    free_delay: bool,
) -> (f64, usize) {
    let n = rat.alpha.len();
    let nb = rat.beta.len();
    let k_len = points.len();
    let p = nb + n + usize::from(free_delay);
    let mut cost = rat.cost(basis, points, h);
    let mut lambda: f64 = 1e-3;
    let mut iterations = 0;
    let mut jac = DMatrix::zeros(2 * k_len, p);
    let mut res = DVector::zeros(2 * k_len);
    for it in 0..LM_MAX_ITERATIONS {
        iterations = it + 1;
        for k in 0..k_len {
            let pow = &basis.pow[k];
            let den = rat.den(pow);
            let delay = rat.delay_factor(basis, k);
            let g = rat.num(pow, basis.f[k]) / den * delay;
            let s = sqrt_w[k];
            for i in 0..nb {
                put(&mut jac, k, i, basis.f[k] * pow[i] / den * delay * s);
            }
            for i in 0..n {
                put(&mut jac, k, nb + i, -g * pow[i] / den * s);
            }
            if free_delay {
                put(
                    &mut jac,
                    k,
                    nb + n,
                    g * Complex::new(0.0, -basis.omega_ts[k]) * s,
                );
            }
            let e = (g - h[k]) * s;
            res[2 * k] = -e.re;
            res[2 * k + 1] = -e.im;
        }
        let Some((r_factor, qtr, col_norms)) = factor(&jac, &res) else {
            break;
        };
        // The most a Gauss-Newton step could gain, relative to the cost: zero at a
        // stationary point (MINPACK's gradient test).
        if qtr.norm_squared() <= LM_TOLERANCE * res.norm_squared() {
            break;
        }
        let mut improved = false;
        for _ in 0..20 {
            let mut stacked = DMatrix::zeros(2 * p, p);
            stacked.view_mut((0, 0), (p, p)).copy_from(&r_factor);
            let mut rhs = DVector::zeros(2 * p);
            rhs.rows_mut(0, p).copy_from(&qtr);
            for j in 0..p {
                stacked[(p + j, j)] = lambda.sqrt();
            }
            let Some(step) = lstsq(stacked, rhs) else {
                lambda *= 10.0;
                continue;
            };
            let mut cand = rat.clone();
            for i in 0..nb {
                cand.beta[i] += step[i] / col_norms[i];
            }
            for i in 0..n {
                cand.alpha[i] += step[nb + i] / col_norms[nb + i];
            }
            if free_delay {
                cand.tau += step[nb + n] / col_norms[nb + n];
            }
            let c = cand.cost(basis, points, h);
            if c.is_finite() && c < cost {
                let rel = (cost - c) / cost.max(f64::MIN_POSITIVE);
                *rat = cand;
                cost = c;
                lambda = (lambda / 10.0).max(1e-12);
                improved = rel > LM_STALL;
                break;
            }
            lambda *= 10.0;
        }
        if !improved {
            break;
        }
    }
    (cost, iterations)
}

/// Real ascending coefficients of the monic `Π (x − p_i)` (conjugate pairs assumed).
fn poly_from_roots(roots: &[Complex<f64>]) -> Vec<f64> {
    let mut c = vec![Complex::new(1.0, 0.0)];
    for &p in roots {
        // Multiply by (x − p): new[i] = old[i−1] − p old[i].
        let mut next = vec![Complex::new(0.0, 0.0); c.len() + 1];
        for (i, &ci) in c.iter().enumerate() {
            next[i + 1] += ci;
            next[i] -= p * ci;
        }
        c = next;
    }
    c.iter().map(|v| v.re).collect()
}

/// `z = (1 + w)/(1 − w)`, computed as `(1/w + 1)/(1/w − 1)` for large `|w|`.
fn w_to_z(w: Complex<f64>) -> Option<Complex<f64>> {
    let z = if w.norm() > 1.0 {
        let iw = w.inv();
        (iw + 1.0) / (iw - 1.0)
    } else {
        (w + 1.0) / (-w + 1.0)
    };
    (z.re.is_finite() && z.im.is_finite()).then_some(z)
}

/// The fitted rational function as discrete poles, zeros and gain.
pub(crate) struct ZeroPoleGain {
    pub(crate) zeros: Vec<Complex<f64>>,
    pub(crate) poles: Vec<Complex<f64>>,
    pub(crate) gain: f64,
}

/// Maps the fit to `z`: `G(z) = K Π (z − ζ_i) / Π (z − p_i)`.
pub(crate) fn to_zpk(
    fit: &Rational,
    points: &Points,
    h_scale: &[Complex<f64>],
) -> Result<ZeroPoleGain, DynamicsFitError> {
    let n = fit.alpha.len();
    let m = fit.beta.len() - 1;
    let omega = points.omega_scale;
    let mut den_desc = vec![1.0];
    den_desc.extend(fit.alpha.iter().rev());
    let poles = poly_roots(&den_desc)?
        .into_iter()
        .map(|p| w_to_z(p * omega))
        .collect::<Option<Vec<_>>>()
        .ok_or(DynamicsFitError::Singular(
            "a fitted pole maps to z = infinity",
        ))?;
    let num_desc: Vec<f64> = fit.beta.iter().rev().copied().collect();
    let zero_numerator = fit.beta.iter().all(|&b| b == 0.0);
    let mut zeros: Vec<Complex<f64>> = if zero_numerator {
        Vec::new()
    } else {
        poly_roots(&num_desc)?
            .into_iter()
            .map(|q| w_to_z(q * omega))
            .collect::<Option<Vec<_>>>()
            .ok_or(DynamicsFitError::Singular(
                "a fitted zero maps to z = infinity",
            ))?
    };
    // Zeros of β at w̃ = ∞ (a vanishing leading coefficient) are zeros at z = −1.
    if !zero_numerator {
        while zeros.len() < m {
            zeros.push(Complex::new(-1.0, 0.0));
        }
    }
    debug_assert_eq!(poles.len(), n);
    // The gain by least squares against the fitted rational function itself.
    let basis = Basis::new(points, n, fit.r);
    let (mut num, mut den) = (0.0, 0.0);
    for k in 0..points.len() {
        let z = Complex::from_polar(1.0, points.omega_ts[k]);
        let shape = zeros.iter().map(|q| z - q).product::<Complex<f64>>()
            / poles.iter().map(|p| z - p).product::<Complex<f64>>();
        let target = fit.eval_rational(&basis, k);
        let w = points.c[k] / h_scale[k].norm_sqr();
        num += w * (shape.conj() * target).re;
        den += w * shape.norm_sqr();
    }
    let gain = if zero_numerator || den == 0.0 {
        0.0
    } else {
        num / den
    };
    Ok(ZeroPoleGain { zeros, poles, gain })
}

/// Splits roots into real ones and complex pairs (the member with positive imaginary part).
fn split_roots(roots: &[Complex<f64>]) -> (Vec<f64>, Vec<Complex<f64>>) {
    let mut real = Vec::new();
    let mut pairs = Vec::new();
    for &p in roots {
        if p.im.abs() <= 1e-10 * p.norm().max(1e-300) {
            real.push(p.re);
        } else if p.im > 0.0 {
            pairs.push(p);
        }
    }
    real.sort_by(f64::total_cmp);
    (real, pairs)
}

/// One section of the cascade: monic denominator, numerator, both descending and of
/// the same length (numerator padded with leading zeros).
struct Section {
    den: Vec<f64>,
    num: Vec<f64>,
}

impl Section {
    fn capacity(&self) -> usize {
        self.den.len() - 1 - (self.num.len() - 1 - leading_zeros(&self.num))
    }
}

fn leading_zeros(p: &[f64]) -> usize {
    p.iter().take_while(|&&c| c == 0.0).count()
}

/// Multiplies the numerator by `(z − q)` (or `z² − 2 Re q z + |q|²` for a pair)
/// keeping its length.
fn add_zeros(num: &mut [f64], factor: &[f64]) {
    let deg = num.len() - 1 - leading_zeros(num);
    let coeffs: Vec<f64> = num[num.len() - 1 - deg..].to_vec();
    let prod = crate::linear::poly::poly_mul(&coeffs, factor);
    let len = num.len();
    for c in num.iter_mut() {
        *c = 0.0;
    }
    num[len - prod.len()..].copy_from_slice(&prod);
}

/// Realises `K Π (z − ζ) / Π (z − p)` as a cascade of first- and second-order sections.
pub(crate) fn realise_cascade(zpk: &ZeroPoleGain, ts_s: f64) -> Result<DiscreteSs, SsError> {
    let (real_p, pair_p) = split_roots(&zpk.poles);
    let mut sections: Vec<(Section, Complex<f64>)> = Vec::new();
    for p in &pair_p {
        sections.push((
            Section {
                den: vec![1.0, -2.0 * p.re, p.norm_sqr()],
                num: vec![0.0, 0.0, 1.0],
            },
            *p,
        ));
    }
    let mut i = 0;
    while i < real_p.len() {
        if i + 1 < real_p.len() {
            let (a, b) = (real_p[i], real_p[i + 1]);
            sections.push((
                Section {
                    den: vec![1.0, -(a + b), a * b],
                    num: vec![0.0, 0.0, 1.0],
                },
                Complex::new(0.5 * (a + b), 0.0),
            ));
            i += 2;
        } else {
            sections.push((
                Section {
                    den: vec![1.0, -real_p[i]],
                    num: vec![0.0, 1.0],
                },
                Complex::new(real_p[i], 0.0),
            ));
            i += 1;
        }
    }
    // Each zero (pair) goes to the nearest section with room for it.
    let (real_z, pair_z) = split_roots(&zpk.zeros);
    for q in &pair_z {
        let best = (0..sections.len())
            .filter(|&s| sections[s].0.capacity() >= 2)
            .min_by(|&x, &y| {
                (sections[x].1 - q)
                    .norm()
                    .total_cmp(&(sections[y].1 - q).norm())
            });
        if let Some(s) = best {
            add_zeros(&mut sections[s].0.num, &[1.0, -2.0 * q.re, q.norm_sqr()]);
        }
    }
    for &q in &real_z {
        let best = (0..sections.len())
            .filter(|&s| sections[s].0.capacity() >= 1)
            .min_by(|&x, &y| {
                (sections[x].1 - q)
                    .norm()
                    .total_cmp(&(sections[y].1 - q).norm())
            });
        if let Some(s) = best {
            add_zeros(&mut sections[s].0.num, &[1.0, -q]);
        }
    }
    // Series connection u → S1 → S2 → … → y.
    let mut a: Vec<Vec<f64>> = Vec::new();
    let mut b: Vec<f64> = Vec::new();
    let mut c: Vec<f64> = Vec::new();
    let mut d = 1.0;
    for (sec, _) in &sections {
        let (sa, sb, sc, sd) = section_ss(sec);
        let (n_old, k) = (b.len(), sb.len());
        for row in &mut a {
            row.extend(std::iter::repeat_n(0.0, k));
        }
        for i in 0..k {
            // New rows: [B_s C_old, A_s].
            let mut row: Vec<f64> = c.iter().map(|cj| sb[i] * cj).collect();
            row.extend_from_slice(&sa[i]);
            a.push(row);
        }
        b.extend(sb.iter().map(|bi| bi * d));
        let mut new_c: Vec<f64> = c.iter().map(|cj| sd * cj).collect();
        new_c.extend_from_slice(&sc);
        c = new_c;
        d *= sd;
        debug_assert_eq!(a.len(), n_old + k);
    }
    for cj in &mut c {
        *cj *= zpk.gain;
    }
    DiscreteSs::new(a, b, c, d * zpk.gain, ts_s)
}

/// Controllable canonical form of one section: `(A rows, B, C, D)`.
fn section_ss(sec: &Section) -> (Vec<Vec<f64>>, Vec<f64>, Vec<f64>, f64) {
    let k = sec.den.len() - 1;
    let n0 = sec.num[0];
    let mut a = vec![vec![0.0; k]; k];
    for j in 0..k {
        a[0][j] = -sec.den[j + 1];
    }
    for i in 1..k {
        a[i][i - 1] = 1.0;
    }
    let mut b = vec![0.0; k];
    b[0] = 1.0;
    let c: Vec<f64> = (0..k)
        .map(|j| sec.num[j + 1] - n0 * sec.den[j + 1])
        .collect();
    (a, b, c, n0)
}

/// Fits a model of the configured structure to a frequency-response estimate.
///
/// `frf` is typically [`crate::metrics::h1_estimate`]'s output for the same sample
/// time as `config.ts_s()`; points outside `f_min_hz..=f_max_hz` or below
/// `min_coherence` are ignored. The delay `config.delay_samples()` is taken as known
/// (see [`super::estimate_delay`] to find it).
pub fn fit_frequency_response(
    frf: &FrfEstimate,
    config: &DynamicsFitConfig,
) -> Result<DynamicsFit, DynamicsFitError> {
    let points = Points::select(frf, config)?;
    fit_points(&points, config)
}

/// Fits at the selected points with the configured delay removed first.
pub(crate) fn fit_points(
    points: &Points,
    config: &DynamicsFitConfig,
) -> Result<DynamicsFit, DynamicsFitError> {
    let tau = config.delay_samples as f64;
    let h = points.delay_removed(tau);
    let core = fit_rational(points, &h, config.order, config.relative_degree, false)?;
    let zpk = to_zpk(&core.rational, points, &h)?;
    let model = realise_cascade(&zpk, config.ts_s)?;
    let radius = model.spectral_radius()?;
    if radius >= 1.0 {
        return Err(DynamicsFitError::Marginal(radius));
    }
    let fit = DynamicsFit {
        model,
        delay_samples: config.delay_samples,
        points_used: points.len(),
        weighted_rms_relative_error: 0.0,
        max_mag_error_db: 0.0,
        max_phase_error_deg: 0.0,
        reflected_poles: core.reflected_poles,
        sk_iterations: core.sk_iterations,
        lm_iterations: core.lm_iterations,
    };
    let fs_over_2pi = 1.0 / (2.0 * PI * config.ts_s);
    let (mut sum, mut wsum, mut mag, mut phase) = (0.0, 0.0, 0.0f64, 0.0f64);
    for k in 0..points.len() {
        let f_hz = points.omega_ts[k] * fs_over_2pi;
        let g = fit.model.freq_response(f_hz) * Complex::from_polar(1.0, -points.omega_ts[k] * tau);
        let ratio = g / points.h[k];
        sum += points.c[k] * (ratio - 1.0).norm_sqr();
        wsum += points.c[k];
        mag = mag.max((20.0 * ratio.norm().log10()).abs());
        phase = phase.max(ratio.arg().to_degrees().abs());
    }
    Ok(DynamicsFit {
        weighted_rms_relative_error: (sum / wsum).sqrt(),
        max_mag_error_db: mag,
        max_phase_error_deg: phase,
        ..fit
    })
}

/// The cost `Σ W_k |G_k − Ĥ_k|²` of the best model with `tau` samples of delay, and,
/// with `free_delay`, the delay that the fit moved to from `tau`.
///
/// With the delay free, the whole fit (Sanathanan-Koerner included) is restarted
/// from each new delay until the delay settles: Levenberg-Marquardt alone, started
/// from the coefficients of a wrong delay, can stall in a local minimum.
pub(crate) fn cost_at_delay(
    points: &Points,
    config: &DynamicsFitConfig,
    tau: f64,
    free_delay: bool,
) -> Result<(f64, f64), DynamicsFitError> {
    let mut tau = tau;
    let mut best: Option<(f64, f64)> = None;
    for _ in 0..DELAY_RESTARTS {
        let h = points.delay_removed(tau);
        let core = fit_rational(points, &h, config.order, config.relative_degree, free_delay)?;
        let moved = tau + core.rational.tau;
        if best.is_none_or(|(c, _)| core.cost < c) {
            best = Some((core.cost, moved));
        }
        if !free_delay || (moved - tau).abs() < 1e-9 {
            break;
        }
        tau = moved;
    }
    Ok(best.unwrap_or((f64::INFINITY, tau)))
}
