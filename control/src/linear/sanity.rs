//! Plausibility checks of a published discrete model: stability and agreement of
//! its DC gain with the value the paper states.

use nalgebra::Complex;

use super::ss::DiscreteSs;

/// Relative deviation of the DC gain from the stated value above which it is reported.
pub const DC_GAIN_REL_TOL: f64 = 0.01;

/// One problem found in a model.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Finding {
    /// A pole on or outside the unit circle.
    Unstable {
        /// The offending eigenvalue of `A`.
        eigenvalue: Complex<f64>,
        /// Its magnitude.
        magnitude: f64,
    },
    /// The DC gain differs from the stated one by more than [`DC_GAIN_REL_TOL`].
    DcGainMismatch {
        /// The value the source states.
        stated: f64,
        /// `C (I - A)^-1 B + D` of the model.
        actual: f64,
    },
    /// The DC gain does not exist (pole at z = 1).
    DcGainUndefined,
    /// The eigenvalues could not be computed.
    EigenvaluesFailed,
}

/// The findings of [`sanity_check`]; empty when the model is plausible.
#[derive(Debug, Clone, PartialEq)]
pub struct SanityReport {
    /// Every problem found, unstable poles first.
    pub findings: Vec<Finding>,
    /// The DC gain of the model, when it exists.
    pub dc_gain: Option<f64>,
    /// The spectral radius of `A`, when it could be computed.
    pub spectral_radius: Option<f64>,
}

impl SanityReport {
    /// Whether nothing was found.
    pub fn is_ok(&self) -> bool {
        self.findings.is_empty()
    }
}

/// Lists the unstable poles of `sys` and, when `stated_dc_gain` is given, a DC gain
/// that disagrees with it (relative tolerance [`DC_GAIN_REL_TOL`]).
pub fn sanity_check(sys: &DiscreteSs, stated_dc_gain: Option<f64>) -> SanityReport {
    let mut findings = Vec::new();
    let spectral_radius = match sys.poles() {
        Ok(poles) => {
            for &eigenvalue in &poles {
                let magnitude = eigenvalue.norm();
                if magnitude >= 1.0 {
                    findings.push(Finding::Unstable {
                        eigenvalue,
                        magnitude,
                    });
                }
            }
            Some(poles.iter().map(|z| z.norm()).fold(0.0, f64::max))
        }
        Err(_) => {
            findings.push(Finding::EigenvaluesFailed);
            None
        }
    };
    let dc_gain = sys.dc_gain().ok();
    match (dc_gain, stated_dc_gain) {
        (None, _) => findings.push(Finding::DcGainUndefined),
        (Some(actual), Some(stated)) => {
            let within = (actual - stated).abs() <= DC_GAIN_REL_TOL * stated.abs();
            if !within {
                findings.push(Finding::DcGainMismatch { stated, actual });
            }
        }
        (Some(_), None) => {}
    }
    SanityReport {
        findings,
        dc_gain,
        spectral_radius,
    }
}
