//! The mismatch finder's report (`piezolab.diagnosis/1`, `docs/diagnosis-format.md`):
//! whether a model misses something a recording shows, the named and fitted effects,
//! and the residual tests before and after they were added.

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

#[cfg(feature = "openapi")]
use utoipa::ToSchema;

/// The `format` value of a diagnosis report.
pub const DIAGNOSIS_FORMAT: &str = "piezolab.diagnosis/1";

/// The report, as `piezolab diagnose --report` writes it and the server stores it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(ToSchema))]
#[serde(deny_unknown_fields)]
pub struct DiagnosisReport {
    /// Always [`DIAGNOSIS_FORMAT`].
    pub format: String,
    /// Whether anything significant is missing from the model.
    pub mismatch: bool,
    /// The output's unit (the `_um` fields are in it).
    pub unit: String,
    /// The recording's and the model's sample rate, Hz.
    pub sample_rate_hz: f64,
    /// Samples of the recording.
    pub samples: usize,
    /// Held-out RMSE of the model as given.
    pub rmse_before_um: f64,
    /// Held-out RMSE with every finding added.
    pub rmse_after_um: f64,
    /// The sensor noise estimated from the residual.
    pub noise_rms_um: f64,
    /// The findings, most important first (empty when `mismatch` is false).
    pub findings: Vec<FindingReport>,
    /// Candidates that would have cut the held-out RMSE but are not named, with the
    /// reason (absent in reports written before they were kept: none).
    #[serde(default)]
    pub rejected: Vec<RejectedReport>,
    /// The residual tests of the model as given.
    pub residual_before: ResidualReport,
    /// The residual tests of the model with the findings added.
    pub residual_after: ResidualReport,
    /// Whether the recording was diagnosed as a closed loop's (it carries `r`).
    #[serde(default)]
    pub closed_loop: bool,
}

/// One named effect.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(ToSchema))]
#[serde(deny_unknown_fields)]
pub struct FindingReport {
    /// The candidate's name (`creep`, `time_delay`, ...), or `unexplained`.
    pub effect: String,
    /// Plain words, with numbers.
    pub explanation: String,
    /// Where the residual it explains is largest, s.
    pub time_windows_s: Vec<[f64; 2]>,
    /// The frequency band it acts in, Hz, for frequency effects.
    pub band_hz: Option<[f64; 2]>,
    /// The fitted parameters, by name.
    pub parameters: BTreeMap<String, f64>,
    /// The `extensions[]` entry of the model file that adds it (`null` for
    /// `unexplained`).
    #[cfg_attr(feature = "openapi", schema(value_type = Option<Object>))]
    pub extension: Option<serde_json::Value>,
    /// Held-out RMSE before adding it.
    pub rmse_before_um: f64,
    /// Held-out RMSE after adding it.
    pub rmse_after_um: f64,
    /// The standard error of each fitted parameter, by name (a jackknife over the
    /// fitting blocks); empty for `unexplained` and in older reports.
    #[serde(default)]
    pub uncertainty: BTreeMap<String, f64>,
}

/// A candidate that was fitted but not named.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(ToSchema))]
#[serde(deny_unknown_fields)]
pub struct RejectedReport {
    /// The candidate's name.
    pub effect: String,
    /// Why it is not named, in words.
    pub reason: String,
    /// What kind of reason: `unphysical`, `at_search_bound` or `no_longer_significant`.
    pub reason_kind: RejectionKind,
    /// Its fitted parameters, by name.
    pub parameters: BTreeMap<String, f64>,
    /// Held-out RMSE it would have given (`null` for one dropped after the joint refit).
    pub rmse_after_um: Option<f64>,
}

/// The kind of a rejection.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(ToSchema))]
#[serde(rename_all = "snake_case")]
pub enum RejectionKind {
    /// A parameter outside what a real stage can do.
    Unphysical,
    /// A parameter at the edge of the range searched.
    AtSearchBound,
    /// Dropped by the backward elimination after the joint refit.
    NoLongerSignificant,
}

/// The residual's tests (as MATLAB's `resid`, plus spectrum, motion phase and trend).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(ToSchema))]
#[serde(deny_unknown_fields)]
pub struct ResidualReport {
    /// RMSE of the residual over the whole recording.
    pub rmse_um: f64,
    /// Autocorrelation of the residual at lags 1..=max_lag.
    pub whiteness: CorrelationTest,
    /// Cross-correlation of the residual with the input at lags −max_lag..=max_lag.
    pub input_correlation: CorrelationTest,
    /// The residual's spectrum against the input's and the noise floor, per band.
    pub bands: Vec<BandReport>,
    /// Bands where the residual stands clearly above the noise floor, Hz.
    pub excess_bands_hz: Vec<[f64; 2]>,
    /// Residual RMS by part of the motion.
    pub motion: Vec<MotionPhase>,
    /// Slope of a straight line through the residual, output unit per second.
    pub trend_um_per_s: f64,
    /// Where the residual's moving RMS is over twice its median, s.
    pub hot_windows_s: Vec<[f64; 2]>,
}

/// A correlation test against the 99 % band of white noise, `±2.576/√N`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(ToSchema))]
#[serde(deny_unknown_fields)]
pub struct CorrelationTest {
    /// Largest lag tested, samples.
    pub max_lag: usize,
    /// The 99 % bound on a normalised correlation.
    pub bound: f64,
    /// Largest absolute normalised correlation over the lags.
    pub max_abs: f64,
    /// The lag where it is, samples.
    pub at_lag: i64,
    /// Fraction of the lags outside the bound.
    pub outside_fraction: f64,
    /// Whether the test passes: at most 1 % of the lags, plus one, outside the bound
    /// (what chance allows), and none beyond 1.5 times it.
    pub passed: bool,
}

/// One frequency band of the residual's spectrum.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(ToSchema))]
#[serde(deny_unknown_fields)]
pub struct BandReport {
    /// The band, Hz.
    pub band_hz: [f64; 2],
    /// Mean power spectral density of the residual, unit²/Hz.
    pub residual_psd: f64,
    /// Mean power spectral density of the input, input unit²/Hz.
    pub input_psd: f64,
    /// The residual's PSD over the white noise floor's (`null` for a zero floor).
    pub ratio_to_noise: Option<f64>,
}

/// Residual RMS on one part of the motion.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(ToSchema))]
#[serde(deny_unknown_fields)]
pub struct MotionPhase {
    /// `reversal`, `hold`, `fast` or `other`.
    pub phase: String,
    /// Fraction of the samples in it.
    pub fraction: f64,
    /// Residual RMS on them (0 when there are none).
    pub rmse_um: f64,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_report_round_trips_through_json_and_unknown_keys_are_refused() {
        let test = CorrelationTest {
            max_lag: 25,
            bound: 0.01,
            max_abs: 0.002,
            at_lag: 3,
            outside_fraction: 0.0,
            passed: true,
        };
        let residual = ResidualReport {
            rmse_um: 0.01,
            whiteness: test.clone(),
            input_correlation: test,
            bands: vec![],
            excess_bands_hz: vec![],
            motion: vec![],
            trend_um_per_s: 0.0,
            hot_windows_s: vec![],
        };
        let r = DiagnosisReport {
            format: DIAGNOSIS_FORMAT.into(),
            mismatch: false,
            unit: "um".into(),
            sample_rate_hz: 5000.0,
            samples: 10_000,
            rmse_before_um: 0.01,
            rmse_after_um: 0.01,
            noise_rms_um: 0.01,
            findings: vec![],
            rejected: vec![],
            residual_before: residual.clone(),
            residual_after: residual,
            closed_loop: false,
        };
        let text = serde_json::to_string(&r).unwrap();
        assert_eq!(serde_json::from_str::<DiagnosisReport>(&text).unwrap(), r);
        let extra = text.replacen('{', r#"{"guess": 1, "#, 1);
        assert!(serde_json::from_str::<DiagnosisReport>(&extra).is_err());
    }
}
