//! The mismatch finder on a model and a recording, shared by `piezolab diagnose` and
//! the server's diagnosis jobs: checks that they fit together, runs
//! [`control::diagnose`] and writes its report (`piezolab.diagnosis/1`).

use api::diagnosis::{
    BandReport, CorrelationTest, DIAGNOSIS_FORMAT, DiagnosisReport, FindingReport, MotionPhase,
    RejectedReport, RejectionKind, ResidualReport,
};
use control::diagnose::residual::{self, ResidualTests};
use control::diagnose::{
    DiagnoseError, DiagnoseOptions, Diagnosis, RejectReason, diagnose_with_inputs,
};
use control::model::Model;
use thiserror::Error;

/// Why a model and a recording cannot be diagnosed.
#[derive(Debug, Error)]
pub enum DiagnosisError {
    /// The sample rates differ.
    #[error(
        "the recording is sampled at {recording_hz} Hz and the model at {model_hz} Hz (allowed: the same rate; resample one of them)"
    )]
    SampleRate {
        /// The recording's rate, Hz.
        recording_hz: f64,
        /// The model's rate, Hz.
        model_hz: f64,
    },
    /// The finder refused the recording.
    #[error(transparent)]
    Diagnose(#[from] DiagnoseError),
}

/// Diagnoses `model` against the recording (`u`, `y`, and the other actuators'
/// commands `others`, channel 1 first) sampled at `recording_hz`, a closed loop's
/// if `closed_loop` ([`DiagnoseOptions::closed_loop`]); `progress` is told the
/// fraction done.
pub fn run(
    model: &Model,
    recording_hz: f64,
    (u, y): (&[f64], &[f64]),
    others: &[&[f64]],
    closed_loop: bool,
    progress: &mut dyn FnMut(f64),
) -> Result<Diagnosis, DiagnosisError> {
    let fs = model.sample_rate_hz();
    if recording_hz.is_nan() || (recording_hz - fs).abs() > 1e-6 * fs {
        return Err(DiagnosisError::SampleRate {
            recording_hz,
            model_hz: fs,
        });
    }
    Ok(diagnose_with_inputs(
        model,
        1.0 / fs,
        u,
        y,
        others,
        DiagnoseOptions {
            closed_loop,
            ..DiagnoseOptions::default()
        },
        progress,
    )?)
}

fn correlation(t: &residual::CorrelationTest) -> CorrelationTest {
    CorrelationTest {
        max_lag: t.max_lag,
        bound: t.bound,
        max_abs: t.max_abs,
        at_lag: t.at_lag,
        outside_fraction: t.outside_fraction,
        passed: t.passed,
    }
}

fn residual_report(t: &ResidualTests) -> ResidualReport {
    let pair = |(a, b): (f64, f64)| [a, b];
    ResidualReport {
        rmse_um: t.rmse,
        whiteness: correlation(&t.whiteness),
        input_correlation: correlation(&t.input_correlation),
        bands: t
            .bands
            .iter()
            .map(|b| BandReport {
                band_hz: pair(b.band_hz),
                residual_psd: b.residual_psd,
                input_psd: b.input_psd,
                ratio_to_noise: b.ratio_to_noise.is_finite().then_some(b.ratio_to_noise),
            })
            .collect(),
        excess_bands_hz: t.excess_bands_hz.iter().copied().map(pair).collect(),
        motion: t
            .motion
            .iter()
            .map(|m| MotionPhase {
                phase: m.phase.to_owned(),
                fraction: m.fraction,
                rmse_um: m.rmse,
            })
            .collect(),
        trend_um_per_s: t.trend_per_s,
        hot_windows_s: t.hot_windows_s.iter().copied().map(pair).collect(),
    }
}

/// Named values as a JSON object's map.
fn named(p: &[(&str, f64)]) -> std::collections::BTreeMap<String, f64> {
    p.iter().map(|(k, v)| ((*k).to_owned(), *v)).collect()
}

/// The report of `d`, a diagnosis of `model` on a recording of `samples` samples.
pub fn report(d: &Diagnosis, model: &Model, samples: usize, closed_loop: bool) -> DiagnosisReport {
    let findings = d
        .findings
        .iter()
        .map(|f| FindingReport {
            effect: f.effect.to_owned(),
            explanation: f.explanation.clone(),
            time_windows_s: f.time_windows_s.iter().map(|&(a, b)| [a, b]).collect(),
            band_hz: f.band_hz.map(|(a, b)| [a, b]),
            parameters: named(&f.parameters),
            // An extension is an enum of numbers: it always serialises.
            extension: f
                .extension
                .as_ref()
                .and_then(|e| serde_json::to_value(e).ok()),
            rmse_before_um: f.rmse_before,
            rmse_after_um: f.rmse_after,
            uncertainty: named(&f.uncertainty),
        })
        .collect();
    let rejected = d
        .rejected
        .iter()
        .map(|r| RejectedReport {
            effect: r.effect.to_owned(),
            reason: r.explanation(),
            reason_kind: match r.reason {
                RejectReason::Unphysical { .. } => RejectionKind::Unphysical,
                RejectReason::AtSearchBound { .. } => RejectionKind::AtSearchBound,
                RejectReason::NoLongerSignificant { .. } => RejectionKind::NoLongerSignificant,
            },
            parameters: named(&r.parameters),
            rmse_after_um: r.rmse_after.is_finite().then_some(r.rmse_after),
        })
        .collect();
    DiagnosisReport {
        format: DIAGNOSIS_FORMAT.to_owned(),
        mismatch: d.mismatch,
        unit: model.file().output.unit.clone(),
        sample_rate_hz: model.sample_rate_hz(),
        samples,
        rmse_before_um: d.rmse_before,
        rmse_after_um: d.rmse_after,
        noise_rms_um: d.noise_rms,
        findings,
        rejected,
        residual_before: residual_report(&d.residual_before),
        residual_after: residual_report(&d.residual_after),
        closed_loop,
    }
}
