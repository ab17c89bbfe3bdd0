//! Identification of the linear dynamics from an input/output record in one call:
//! the H1 frequency-response estimate (Welch, Hann, 50 % overlap) followed by the
//! parametric fit of [`super::fit_frequency_response`].
//!
//! The record is a small-amplitude sine sweep (000 §2.3.1) or band-limited noise
//! (001 §3.3), small enough that the hysteresis acts as a constant gain.

use thiserror::Error;

use super::frequency_fit::{
    DynamicsFit, DynamicsFitConfig, DynamicsFitError, fit_frequency_response,
};
use crate::metrics::{FrfError, FrfEstimate, h1_estimate};

/// Why the dynamics could not be identified.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum IdentifyDynamicsError {
    /// The frequency-response estimate was refused.
    #[error(transparent)]
    Frf(#[from] FrfError),
    /// The parametric fit was refused or failed.
    #[error(transparent)]
    Fit(#[from] DynamicsFitError),
}

/// The non-parametric estimate, the fitted model and the estimate's quality in the band.
#[derive(Debug, Clone, PartialEq)]
pub struct DynamicsIdentification {
    /// The H1 estimate of the whole record.
    pub frf: FrfEstimate,
    /// The model fitted to it.
    pub fit: DynamicsFit,
    /// The lowest coherence over the fitted band `f_min_hz..=f_max_hz`.
    pub min_coherence_in_band: f64,
}

/// Estimates the frequency response from `u` to `y` (sampled at `1/config.ts_s()`)
/// with segments of `segment_len` samples and fits the configured model to it.
///
/// The segment length sets the frequency resolution `1/(segment_len · ts_s)`; it
/// should leave several bins below the lowest frequency of interest and be long
/// against the plant's slowest time constant.
pub fn identify_dynamics(
    u: &[f64],
    y: &[f64],
    segment_len: usize,
    config: &DynamicsFitConfig,
) -> Result<DynamicsIdentification, IdentifyDynamicsError> {
    let frf = h1_estimate(u, y, 1.0 / config.ts_s(), segment_len)?;
    let fit = fit_frequency_response(&frf, config)?;
    let min_coherence_in_band = frf
        .freqs_hz
        .iter()
        .zip(&frf.coherence)
        .filter(|(f, _)| (config.f_min_hz()..=config.f_max_hz()).contains(*f))
        .map(|(_, &c)| c)
        .fold(f64::INFINITY, f64::min);
    Ok(DynamicsIdentification {
        frf,
        fit,
        min_coherence_in_band,
    })
}
