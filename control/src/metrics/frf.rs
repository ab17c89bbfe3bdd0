//! Frequency-response estimation from input/output records and the −3 dB
//! closed-loop bandwidth (001 §4.3), from measured data or from a model.
//!
//! The H1 estimate `Ĥ = Σ Ū Y / Σ |U|²` averages Hann-windowed segments with
//! 50 % overlap (Welch), which makes it unbiased by output noise; the coherence
//! `|Σ Ū Y|² / (Σ|U|² Σ|Y|²)` tells where the estimate can be trusted.

use nalgebra::{DMatrix, DVector};
use rustfft::FftPlanner;
use rustfft::num_complex::Complex64;
use thiserror::Error;

use super::{first_non_finite, is_positive_finite};

/// Why a frequency response could not be estimated.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum FrfError {
    /// The sample rate is not a positive finite number.
    #[error("field `fs_hz`: {0} is not allowed (allowed: finite and > 0)")]
    SampleRate(f64),
    /// `u` and `y` differ in length.
    #[error(
        "field `y`: length {got} is not allowed (allowed: equal to the length of `u` = {expected})"
    )]
    LengthMismatch {
        /// Length of `y`.
        got: usize,
        /// Length of `u`.
        expected: usize,
    },
    /// The segment length does not fit the record.
    #[error(
        "field `segment_len`: {value} is not allowed (allowed: 4 <= segment_len <= {len}, the record length)"
    )]
    SegmentLength {
        /// The segment length given.
        value: usize,
        /// The record length.
        len: usize,
    },
    /// A sample of one of several inputs is NaN or infinite.
    #[error("field `inputs[{input}]`: sample {index} is not finite (allowed: any finite number)")]
    InputNotFinite {
        /// Which input, 0-based.
        input: usize,
        /// Index of the first bad sample.
        index: usize,
    },
    /// A sample is NaN or infinite.
    #[error("field `{field}`: sample {index} is not finite (allowed: any finite number)")]
    NotFinite {
        /// `u` or `y`.
        field: &'static str,
        /// Index of the first bad sample.
        index: usize,
    },
}

/// An averaged frequency-response estimate on the bins `k·fs/L`, `k = 1 ..= L/2`.
#[derive(Debug, Clone, PartialEq)]
pub struct FrfEstimate {
    /// Bin frequencies (DC is left out: every segment's mean is removed).
    pub freqs_hz: Vec<f64>,
    /// The H1 estimate at each frequency.
    pub h: Vec<Complex64>,
    /// The magnitude-squared coherence at each frequency, in `[0, 1]`.
    pub coherence: Vec<f64>,
    /// Number of segments averaged.
    pub segments: usize,
}

impl FrfEstimate {
    /// `|Ĥ|` at each frequency.
    pub fn magnitude(&self) -> Vec<f64> {
        self.h.iter().map(|h| h.norm()).collect()
    }

    /// `20 log10 |Ĥ|` at each frequency.
    pub fn magnitude_db(&self) -> Vec<f64> {
        self.h.iter().map(|h| 20.0 * h.norm().log10()).collect()
    }

    /// The phase of `Ĥ` at each frequency, in radians in `(−π, π]`.
    pub fn phase_rad(&self) -> Vec<f64> {
        self.h.iter().map(|h| h.arg()).collect()
    }
}

/// Estimates the frequency response from `u` to `y`, sampled at `fs_hz`, by H1
/// with Welch averaging: Hann-windowed segments of `segment_len` samples with
/// 50 % overlap, each with its mean removed.
pub fn h1_estimate(
    u: &[f64],
    y: &[f64],
    fs_hz: f64,
    segment_len: usize,
) -> Result<FrfEstimate, FrfError> {
    let mut paths = h1_estimate_inputs(&[u], y, fs_hz, segment_len)?;
    Ok(paths.remove(0))
}

/// The multiple-input H1 estimate: the response of `y` to each of `inputs` with the
/// others' parts taken out, `Ĥ(f) = S_uu(f)⁻¹ S_uy(f)` per bin, where `S_uu` is the
/// inputs' cross-spectral matrix and `S_uy` their cross-spectra with `y` (Bendat &
/// Piersol ch. 7), each averaged as [`h1_estimate`] averages. Inputs that are driven
/// at the same time, even correlated ones, are told apart as long as `S_uu` is
/// invertible; a bin where it is not reads NaN. Each path's `coherence` is the
/// multiple coherence `S_yu S_uu⁻¹ S_uy / S_yy`: how much of `y` the inputs together
/// explain there. With one input this is [`h1_estimate`].
pub fn h1_estimate_inputs(
    inputs: &[&[f64]],
    y: &[f64],
    fs_hz: f64,
    segment_len: usize,
) -> Result<Vec<FrfEstimate>, FrfError> {
    check_records(inputs, y, fs_hz, segment_len)?;
    let spectra = CrossSpectra::welch(inputs, y, segment_len);
    let m = inputs.len();
    let bins = segment_len / 2;
    let mut h = vec![Vec::with_capacity(bins); m];
    let mut coherence = Vec::with_capacity(bins);
    for k in 0..bins {
        let (hk, c) = spectra.solve(k);
        for (path, v) in h.iter_mut().zip(hk) {
            path.push(v);
        }
        coherence.push(c);
    }
    let freqs_hz: Vec<f64> = (1..=bins)
        .map(|k| k as f64 * fs_hz / segment_len as f64)
        .collect();
    Ok(h.into_iter()
        .map(|h| FrfEstimate {
            freqs_hz: freqs_hz.clone(),
            h,
            coherence: coherence.clone(),
            segments: spectra.segments,
        })
        .collect())
}

/// The records' checks: a sample rate, equal lengths, a segment that fits, finite
/// samples (`u` for a single input, `inputs[i]` for several).
fn check_records(
    inputs: &[&[f64]],
    y: &[f64],
    fs_hz: f64,
    segment_len: usize,
) -> Result<(), FrfError> {
    if !is_positive_finite(fs_hz) {
        return Err(FrfError::SampleRate(fs_hz));
    }
    let n = inputs.first().map_or(0, |u| u.len());
    for u in inputs {
        if u.len() != n || y.len() != n {
            return Err(FrfError::LengthMismatch {
                got: if u.len() != n { u.len() } else { y.len() },
                expected: n,
            });
        }
    }
    if segment_len < 4 || segment_len > n {
        return Err(FrfError::SegmentLength {
            value: segment_len,
            len: n,
        });
    }
    for (input, u) in inputs.iter().enumerate() {
        if let Some(index) = first_non_finite(u) {
            return Err(if inputs.len() == 1 {
                FrfError::NotFinite { field: "u", index }
            } else {
                FrfError::InputNotFinite { input, index }
            });
        }
    }
    if let Some(index) = first_non_finite(y) {
        return Err(FrfError::NotFinite { field: "y", index });
    }
    Ok(())
}

/// Welch-averaged auto- and cross-spectra of the inputs and the output, bins
/// `1 ..= L/2` (DC left out).
struct CrossSpectra {
    /// `S_uu[k]`, m × m, Hermitian: `Σ Ū_i U_j`.
    suu: Vec<DMatrix<Complex64>>,
    /// `S_uy[k]`: `Σ Ū_i Y`.
    suy: Vec<DVector<Complex64>>,
    /// `S_yy[k]`: `Σ |Y|²`.
    syy: Vec<f64>,
    segments: usize,
}

impl CrossSpectra {
    fn welch(inputs: &[&[f64]], y: &[f64], l: usize) -> Self {
        let m = inputs.len();
        let hop = l / 2;
        let segments = (y.len() - l) / hop + 1;
        // The periodic Hann window: its 50 %-overlapped copies sum to a constant.
        let window: Vec<f64> = (0..l)
            .map(|i| 0.5 - 0.5 * (2.0 * std::f64::consts::PI * i as f64 / l as f64).cos())
            .collect();
        let fft = FftPlanner::<f64>::new().plan_fft_forward(l);
        let bins = l / 2;
        let zero = Complex64::new(0.0, 0.0);
        let mut out = Self {
            suu: vec![DMatrix::from_element(m, m, zero); bins],
            suy: vec![DVector::from_element(m, zero); bins],
            syy: vec![0.0; bins],
            segments,
        };
        let spectrum = |x: &[f64]| {
            let mean = x.iter().sum::<f64>() / l as f64;
            let mut b: Vec<Complex64> = x
                .iter()
                .zip(&window)
                .map(|(v, w)| Complex64::new((v - mean) * w, 0.0))
                .collect();
            fft.process(&mut b);
            b
        };
        for s in 0..segments {
            let span = s * hop..s * hop + l;
            let bu: Vec<Vec<Complex64>> =
                inputs.iter().map(|u| spectrum(&u[span.clone()])).collect();
            let by = spectrum(&y[span]);
            for k in 0..bins {
                let cy = by[k + 1];
                out.syy[k] += cy.norm_sqr();
                for i in 0..m {
                    let ci = bu[i][k + 1].conj();
                    out.suy[k][i] += ci * cy;
                    for j in 0..m {
                        out.suu[k][(i, j)] += ci * bu[j][k + 1];
                    }
                }
            }
        }
        out
    }

    /// Bin `k`'s paths `S_uu⁻¹ S_uy` and the multiple coherence; NaN paths and zero
    /// coherence where `S_uu` is singular.
    fn solve(&self, k: usize) -> (Vec<Complex64>, f64) {
        let (suu, suy, syy) = (&self.suu[k], &self.suy[k], self.syy[k]);
        let m = suy.len();
        let nan = Complex64::new(f64::NAN, f64::NAN);
        let scale = (0..m).map(|i| suu[(i, i)].re).fold(0.0, f64::max);
        let h = if scale > 0.0 && m == 1 {
            Some(DVector::from_element(1, suy[0] / suu[(0, 0)].re))
        } else if scale > 0.0 {
            suu.clone()
                .lu()
                .solve(suy)
                .filter(|h| h.iter().all(|v| v.is_finite()))
        } else {
            None
        };
        let Some(h) = h else {
            return (vec![nan; m], 0.0);
        };
        let explained = suy
            .iter()
            .zip(h.iter())
            .map(|(s, h)| s.conj() * h)
            .sum::<Complex64>()
            .re;
        let coherence = if syy > 0.0 {
            (explained / syy).clamp(0.0, 1.0)
        } else {
            0.0
        };
        (h.iter().copied().collect(), coherence)
    }
}

/// Why a bandwidth could not be computed.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum BandwidthError {
    /// `freqs_hz` and `mag` differ in length.
    #[error(
        "field `mag`: length {got} is not allowed (allowed: equal to the length of `freqs_hz` = {expected})"
    )]
    LengthMismatch {
        /// Length of `mag`.
        got: usize,
        /// Length of `freqs_hz`.
        expected: usize,
    },
    /// Fewer than two points.
    #[error("field `{field}`: {got} points is not allowed (allowed: at least 2)")]
    TooFewPoints {
        /// `freqs_hz` or `points`.
        field: &'static str,
        /// Points given.
        got: usize,
    },
    /// A value is NaN or infinite.
    #[error("field `{field}`: entry {index} is not finite (allowed: any finite number)")]
    NotFinite {
        /// `freqs_hz` or `mag`.
        field: &'static str,
        /// Index of the bad entry.
        index: usize,
    },
    /// Frequencies are not strictly increasing and non-negative.
    #[error(
        "field `freqs_hz`: entry {index} = {value} is not allowed (allowed: >= 0 and > the previous frequency)"
    )]
    Frequencies {
        /// Index of the offending entry.
        index: usize,
        /// Its value.
        value: f64,
    },
    /// The low-frequency magnitude is not positive, so "3 dB below" means nothing.
    #[error("field `mag`: entry 0 = {0} is not allowed (allowed: > 0)")]
    LowFrequencyGain(f64),
    /// The model's frequency range is invalid.
    #[error("field `{field}`: {value} is not allowed (allowed: {allowed})")]
    Range {
        /// `f_low_hz` or `f_high_hz`.
        field: &'static str,
        /// The value given.
        value: f64,
        /// The allowed range.
        allowed: &'static str,
    },
}

/// The magnitude ratio of −3 dB.
fn minus_3db() -> f64 {
    10f64.powf(-3.0 / 20.0)
}

/// The −3 dB bandwidth of a magnitude curve (linear magnitudes, not dB): the
/// first frequency where `mag` falls 3 dB below `mag[0]`, interpolated linearly in
/// dB between the two bracketing points; `Ok(None)` if it never does.
pub fn bandwidth_3db(freqs_hz: &[f64], mag: &[f64]) -> Result<Option<f64>, BandwidthError> {
    if mag.len() != freqs_hz.len() {
        return Err(BandwidthError::LengthMismatch {
            got: mag.len(),
            expected: freqs_hz.len(),
        });
    }
    if freqs_hz.len() < 2 {
        return Err(BandwidthError::TooFewPoints {
            field: "freqs_hz",
            got: freqs_hz.len(),
        });
    }
    for (field, v) in [("freqs_hz", freqs_hz), ("mag", mag)] {
        if let Some(index) = first_non_finite(v) {
            return Err(BandwidthError::NotFinite { field, index });
        }
    }
    for (index, &value) in freqs_hz.iter().enumerate() {
        if value < 0.0 || (index > 0 && value <= freqs_hz[index - 1]) {
            return Err(BandwidthError::Frequencies { index, value });
        }
    }
    if mag[0] <= 0.0 {
        return Err(BandwidthError::LowFrequencyGain(mag[0]));
    }
    let target_db = 20.0 * mag[0].log10() - 3.0;
    Ok((1..mag.len())
        .find(|&i| mag[i] < mag[0] * minus_3db())
        .map(|i| {
            let db = |m: f64| 20.0 * m.max(f64::MIN_POSITIVE).log10();
            let (a, b) = (db(mag[i - 1]), db(mag[i]));
            let frac = ((a - target_db) / (a - b)).clamp(0.0, 1.0);
            freqs_hz[i - 1] + frac * (freqs_hz[i] - freqs_hz[i - 1])
        }))
}

/// The −3 dB bandwidth of a model `g: f_hz ↦ G(j2πf)` (or `G(e^{j2πf Ts})`):
/// `|g|` is scanned on `points` log-spaced frequencies from `f_low_hz` (whose gain
/// is the reference) to `f_high_hz`, and the first bracketing interval is refined
/// by bisection to machine precision; `Ok(None)` if the scan never drops 3 dB.
///
/// A dip narrower than the grid spacing can be missed; choose `points` accordingly.
pub fn bandwidth_3db_model<G: Fn(f64) -> Complex64>(
    g: G,
    f_low_hz: f64,
    f_high_hz: f64,
    points: usize,
) -> Result<Option<f64>, BandwidthError> {
    if !(f_low_hz.is_finite() && f_low_hz > 0.0) {
        return Err(BandwidthError::Range {
            field: "f_low_hz",
            value: f_low_hz,
            allowed: "finite and > 0",
        });
    }
    if !(f_high_hz.is_finite() && f_high_hz > f_low_hz) {
        return Err(BandwidthError::Range {
            field: "f_high_hz",
            value: f_high_hz,
            allowed: "finite and > f_low_hz",
        });
    }
    if points < 2 {
        return Err(BandwidthError::TooFewPoints {
            field: "points",
            got: points,
        });
    }
    let m0 = g(f_low_hz).norm();
    if !(m0.is_finite() && m0 > 0.0) {
        return Err(BandwidthError::LowFrequencyGain(m0));
    }
    let target = m0 * minus_3db();
    let ratio = (f_high_hz / f_low_hz).ln();
    let freq = |i: usize| f_low_hz * (ratio * i as f64 / (points - 1) as f64).exp();
    let Some(i) = (1..points).find(|&i| g(freq(i)).norm() < target) else {
        return Ok(None);
    };
    let (mut lo, mut hi) = (freq(i - 1), freq(i));
    for _ in 0..200 {
        let mid = 0.5 * (lo + hi);
        if mid <= lo || mid >= hi {
            break;
        }
        if g(mid).norm() < target {
            hi = mid;
        } else {
            lo = mid;
        }
    }
    Ok(Some(0.5 * (lo + hi)))
}
