//! The mismatch finder on concealed effects: a simulated "true" stage (000's stage
//! model plus one hidden effect, or none) recorded under a multi-sine with 10 nm of
//! sensor noise and 16-bit quantisation. The right effect must come first, its
//! parameters near the true ones, a second recording with another excitation must be
//! predicted better by the augmented model, and the null case must say "no mismatch".

use control::diagnose::{DiagnoseOptions, RejectReason, diagnose};
use control::model::{ExtensionSpec, Model};

const TS_S: f64 = 2e-4;

fn stage() -> Model {
    Model::from_json(include_str!("../../../examples/ming2018-stage.json")).unwrap()
}

/// A multi-sine command around mid-range (000's stage: 0-10 V in, sensor in V).
fn excitation(seconds: f64, freqs_hz: &[f64], seed_phase: f64) -> Vec<f64> {
    let n = (seconds / TS_S) as usize;
    (0..n)
        .map(|k| {
            let t = k as f64 * TS_S;
            let s: f64 = freqs_hz
                .iter()
                .enumerate()
                .map(|(i, f)| {
                    (2.0 * std::f64::consts::PI * f * t + seed_phase * (i + 1) as f64).sin()
                })
                .sum::<f64>()
                / freqs_hz.len() as f64;
            5.0 + 4.0 * s
        })
        .collect()
}

/// The recording of `truth` under `u`: 10 nm of noise (0.001 V of 000's sensor at
/// 10 um/V) and 16-bit quantisation over the sensor's 0-10 V.
fn record(truth: &Model, u: &[f64], seed: u64) -> Vec<f64> {
    let noisy = truth
        .with_extra(&[ExtensionSpec::SensorNoise { rms: 0.001, seed }])
        .unwrap();
    let lsb = 10.0 / 65536.0;
    noisy
        .simulate(u)
        .unwrap()
        .iter()
        .map(|y| (y / lsb).round() * lsb)
        .collect()
}

/// The finder with its default options.
fn run(model: &Model, u: &[f64], y: &[f64]) -> control::diagnose::Diagnosis {
    diagnose(model, TS_S, u, y, DiagnoseOptions::default(), &mut |_| {}).unwrap()
}

fn rmse(a: &[f64], b: &[f64]) -> f64 {
    (a.iter().zip(b).map(|(x, y)| (x - y).powi(2)).sum::<f64>() / a.len() as f64).sqrt()
}

/// `u` plus ±`amp` of white noise (xorshift, fixed seed): broadband content.
fn with_noise(mut u: Vec<f64>, amp: f64) -> Vec<f64> {
    let mut s = 0x9e37_79b9_7f4a_7c15u64;
    for v in &mut u {
        s ^= s << 13;
        s ^= s >> 7;
        s ^= s << 17;
        *v += amp * (2.0 * ((s >> 11) as f64 / (1u64 << 53) as f64) - 1.0);
    }
    u
}

/// The first finding's name and parameters, and the RMSE on a second recording
/// before and after the findings are added.
type Outcome = (Option<&'static str>, Vec<(&'static str, f64)>, f64, f64);

/// Diagnoses a recording of `stage + hidden`.
fn case(hidden: Option<ExtensionSpec>) -> Outcome {
    case_with(hidden.into_iter().collect(), 0.0).0
}

/// The same for any hidden effects and broadband excitation of ±`noise_v`; also the
/// names of every finding.
fn case_with(hidden: Vec<ExtensionSpec>, noise_v: f64) -> (Outcome, Vec<&'static str>) {
    let model = stage();
    let truth = model.with_extra(&hidden).unwrap();
    let u = with_noise(excitation(8.0, &[0.3, 1.1, 2.3, 4.7], 0.0), noise_v);
    let y = record(&truth, &u, 1);
    let d = run(&model, &u, &y);
    // A second recording, another excitation, other noise.
    let u2 = with_noise(excitation(4.0, &[0.7, 1.9, 3.1], 1.3), noise_v);
    let y2 = record(&truth, &u2, 2);
    let before = rmse(&model.simulate(&u2).unwrap(), &y2);
    let after = rmse(&d.model.simulate(&u2).unwrap(), &y2);
    let first = d.findings.first();
    assert_eq!(d.mismatch, first.is_some());
    // The table of the issue note: `cargo test -p control --test it diagnose -- --nocapture`.
    eprintln!(
        "| {hidden:?} | {:?} | {:?} | {before:.5} | {after:.5} |",
        d.findings.iter().map(|f| f.effect).collect::<Vec<_>>(),
        first.map(|f| &f.parameters)
    );
    (
        (
            first.map(|f| f.effect),
            first.map(|f| f.parameters.clone()).unwrap_or_default(),
            before,
            after,
        ),
        d.findings.iter().map(|f| f.effect).collect(),
    )
}

fn param(p: &[(&str, f64)], name: &str) -> f64 {
    p.iter().find(|(n, _)| *n == name).unwrap().1
}

#[test]
fn a_hidden_delay_of_two_samples_is_named_and_fitted() {
    let (name, p, before, after) = case(Some(ExtensionSpec::InputDelay { samples: 2 }));
    assert_eq!(name, Some("time_delay"));
    assert_eq!(param(&p, "samples"), 2.0);
    assert!(after < 0.5 * before, "{before} -> {after}");
}

#[test]
fn hidden_creep_of_three_percent_is_named_and_fitted() {
    let (name, p, before, after) = case(Some(ExtensionSpec::Creep {
        tau_s: 2.0,
        gain: 0.03,
    }));
    assert_eq!(name, Some("creep"), "{p:?}");
    let tau = param(&p, "tau_s");
    assert!((tau - 2.0).abs() < 0.2, "tau {tau}");
    assert!((param(&p, "gain") - 0.03).abs() < 0.01, "{p:?}");
    assert!(after < 0.5 * before, "{before} -> {after}");
}

#[test]
fn a_hidden_gain_error_of_three_percent_is_named_and_fitted() {
    let (name, p, before, after) = case(Some(ExtensionSpec::GainError { factor: 1.03 }));
    assert_eq!(name, Some("gain_error"), "{p:?}");
    assert!((param(&p, "factor") - 1.03).abs() < 0.003, "{p:?}");
    assert!(after < 0.5 * before, "{before} -> {after}");
}

#[test]
fn a_drifting_sensor_is_named_and_fitted() {
    let (name, p, before, after) = case(Some(ExtensionSpec::SensorDrift {
        um_per_s: 0.002,
        initial_um: 0.0,
    }));
    assert_eq!(name, Some("sensor_drift"), "{p:?}");
    assert!((param(&p, "um_per_s") - 0.002).abs() < 0.0005, "{p:?}");
    assert!(after < before, "{before} -> {after}");
}

#[test]
fn a_faithful_model_gives_no_mismatch() {
    let (name, p, _, _) = case(None);
    assert_eq!(name, None, "{p:?}");
}

#[test]
fn bad_recordings_are_refused_with_a_reason() {
    let model = stage();
    let opts = DiagnoseOptions::default();
    let e = diagnose(&model, TS_S, &[1.0; 100], &[1.0; 100], opts, &mut |_| {}).unwrap_err();
    assert!(e.to_string().contains("too short to say anything"), "{e}");
    assert!(e.to_string().contains("at least 2 s"), "{e}");
    let e = diagnose(
        &model,
        TS_S,
        &[1.0; 20_000],
        &[0.5; 20_000],
        opts,
        &mut |_| {},
    )
    .unwrap_err();
    assert!(e.to_string().contains("flat"), "{e}");
    let e = diagnose(
        &model,
        TS_S,
        &[1.0; 20_000],
        &[0.5; 19_999],
        opts,
        &mut |_| {},
    )
    .unwrap_err();
    assert!(e.to_string().contains("same number"), "{e}");
}

#[test]
fn a_hidden_resonance_above_the_main_band_is_named_and_fitted() {
    // A 600 Hz mode, ζ 0.02, gain 0.005: the multi-sine's main band ends at 4.7 Hz;
    // ±0.1 V of broadband command reaches the mode.
    let hidden = ExtensionSpec::UnmodeledResonance {
        freq_hz: 600.0,
        zeta: 0.02,
        gain: 0.005,
    };
    let ((name, p, before, after), _) = case_with(vec![hidden], 0.1);
    assert_eq!(name, Some("unmodeled_resonance"), "{p:?}");
    assert!((param(&p, "freq_hz") - 600.0).abs() < 6.0, "{p:?}");
    assert!((param(&p, "zeta") - 0.02).abs() < 0.003, "{p:?}");
    assert!((param(&p, "gain") - 0.005).abs() < 0.0005, "{p:?}");
    assert!(after < before, "{before} -> {after}");
}

#[test]
fn two_hidden_effects_are_both_named() {
    let ((_, _, before, after), names) = case_with(
        vec![
            ExtensionSpec::InputDelay { samples: 3 },
            ExtensionSpec::Creep {
                tau_s: 5.0,
                gain: 0.04,
            },
        ],
        0.0,
    );
    assert!(
        names.contains(&"time_delay") && names.contains(&"creep"),
        "{names:?}"
    );
    assert!(after < 0.5 * before, "{before} -> {after}");
    let ((_, _, before, after), names) = case_with(
        vec![
            ExtensionSpec::GainError { factor: 0.97 },
            ExtensionSpec::SensorDrift {
                um_per_s: -0.003,
                initial_um: 0.01,
            },
        ],
        0.0,
    );
    assert!(
        names.contains(&"gain_error") && names.contains(&"sensor_drift"),
        "{names:?}"
    );
    assert!(after < 0.5 * before, "{before} -> {after}");
}

#[test]
fn a_faithful_model_under_broadband_excitation_gives_no_mismatch() {
    let ((name, p, _, _), _) = case_with(vec![], 0.1);
    assert_eq!(name, None, "{p:?}");
}

#[test]
fn rate_dependent_hysteresis_is_named_and_fitted() {
    // Each threshold widens by 1 ms × the rate: 0.05 V at 50 V/s, the multi-sine's
    // fast parts; the loop at rest is the model's.
    let ((name, p, before, after), _) = case_with(
        vec![ExtensionSpec::RateDependentHysteresis { rate_s: 1e-3 }],
        0.0,
    );
    assert_eq!(name, Some("rate_dependent_hysteresis"), "{p:?}");
    let rate = param(&p, "rate_s");
    assert!((rate - 1e-3).abs() < 2e-4, "{p:?}");
    assert!(after < 0.5 * before, "{before} -> {after}");
}

#[test]
fn asymmetric_hysteresis_is_named_and_fitted() {
    let ((name, p, before, after), _) = case_with(
        vec![ExtensionSpec::AsymmetricHysteresis {
            centre_v: 5.0,
            quadratic: 0.002,
            cubic: 0.0005,
        }],
        0.0,
    );
    assert_eq!(name, Some("asymmetric_hysteresis"), "{p:?}");
    // The fit centres on the command's range (≈ 5 V); compare the polynomial there.
    let poly = |v: f64| {
        let x = v - param(&p, "centre_v");
        param(&p, "quadratic") * x * x + param(&p, "cubic") * x * x * x
    };
    for v in [2.0, 8.0] {
        let truth = 0.002 * (v - 5.0f64).powi(2) + 0.0005 * (v - 5.0f64).powi(3);
        assert!((poly(v) - poly(5.0) - truth).abs() < 0.004, "{v}: {p:?}");
    }
    assert!(after < 0.5 * before, "{before} -> {after}");
}

#[test]
fn an_amplifier_that_clips_early_is_named_and_fitted() {
    // The command peaks once at 9 V (in the last second); the amplifier gives at most
    // 8.6 V, so 0.7 % of the samples are clipped, by 0.4 V at most.
    let ((name, p, before, after), _) = case_with(
        vec![ExtensionSpec::InputSaturation { min: 0.0, max: 8.6 }],
        0.0,
    );
    assert_eq!(name, Some("input_saturation"), "{p:?}");
    assert!((param(&p, "max") - 8.6).abs() < 0.05, "{p:?}");
    assert!(after < 0.5 * before, "{before} -> {after}");
}

#[test]
fn a_slew_limited_amplifier_is_named_and_fitted() {
    // The multi-sine moves at up to 52.8 V/s; the amplifier follows 45 V/s, which
    // only 3 % of the samples ask more of.
    let ((name, p, before, after), _) =
        case_with(vec![ExtensionSpec::SlewRateLimit { v_per_s: 45.0 }], 0.0);
    assert_eq!(name, Some("slew_rate_limit"), "{p:?}");
    assert!((param(&p, "v_per_s") - 45.0).abs() < 1.5, "{p:?}");
    assert!(after < 0.5 * before, "{before} -> {after}");
}

#[test]
fn mains_hum_on_the_sensor_is_unexplained_and_located_in_its_band() {
    // 5 mV of 50 Hz on the sensor (3.5 × its noise): no candidate acts there, since
    // the command has nothing near 50 Hz.
    let model = stage();
    let u = excitation(8.0, &[0.3, 1.1, 2.3, 4.7], 0.0);
    let mut y = record(&model, &u, 1);
    for (k, v) in y.iter_mut().enumerate() {
        *v += 0.005 * (2.0 * std::f64::consts::PI * 50.0 * k as f64 * TS_S).sin();
    }
    let d = run(&model, &u, &y);
    assert!(d.mismatch);
    let names: Vec<_> = d.findings.iter().map(|f| f.effect).collect();
    assert_eq!(names, ["unexplained"], "{:?}", d.findings);
    let f = &d.findings[0];
    assert!(f.extension.is_none());
    let (a, b) = f.band_hz.unwrap();
    assert!(a <= 50.0 && 50.0 <= b, "{:?}", f.band_hz);
    assert!(f.explanation.contains("Hz"), "{}", f.explanation);
    assert!(!d.residual_before.whiteness.passed);
}

#[test]
fn the_residual_tests_pass_for_a_faithful_model_and_fail_for_a_delayed_stage() {
    let model = stage();
    let u = excitation(8.0, &[0.3, 1.1, 2.3, 4.7], 0.0);
    let y = record(&model, &u, 1);
    let d = run(&model, &u, &y);
    let t = &d.residual_before;
    assert!(t.whiteness.passed, "{:?}", t.whiteness);
    assert!(t.excess_bands_hz.is_empty(), "{:?}", t.bands);
    // The noise estimate: 10 nm of noise in a sensor of 10 um/V is 0.001 V.
    assert!((d.noise_rms - 0.001).abs() < 1e-4, "{}", d.noise_rms);
    let truth = model
        .with_extra(&[ExtensionSpec::InputDelay { samples: 2 }])
        .unwrap();
    let y = record(&truth, &u, 1);
    let d = run(&model, &u, &y);
    let (before, after) = (&d.residual_before, &d.residual_after);
    assert!(!before.whiteness.passed && !before.input_correlation.passed);
    // Fast moves carry a delay's error, holds do not.
    let phase = |t: &control::diagnose::ResidualTests, name: &str| {
        t.motion.iter().find(|m| m.phase == name).unwrap().rmse
    };
    assert!(phase(before, "fast") > 2.0 * phase(before, "hold").max(1e-12));
    assert!(
        after.rmse < 0.3 * before.rmse,
        "{} -> {}",
        before.rmse,
        after.rmse
    );
    assert!(d.findings[0].band_hz.is_some());
}

/// The dynamics' DC gain of the test stage, so a concealed branch can be stated as a
/// fraction of the displacement.
fn g1() -> f64 {
    stage().dynamics().dc_gain().unwrap()
}

#[test]
fn a_creep_of_impossible_sign_is_rejected_with_its_reason_not_named() {
    // The stage "un-creeps" by 5 % of its displacement: no piezo does that, so a
    // creep that fits it must not be named as physics.
    let model = stage();
    let truth = model
        .with_extra(&[ExtensionSpec::Creep {
            tau_s: 1.0,
            gain: -0.05 * g1(),
        }])
        .unwrap();
    let u = excitation(8.0, &[0.3, 1.1, 2.3, 4.7], 0.0);
    let y = record(&truth, &u, 1);
    let d = run(&model, &u, &y);
    assert!(
        d.findings.iter().all(|f| f.effect != "creep"),
        "{:?}",
        d.findings
    );
    let r = d
        .rejected
        .iter()
        .find(|r| r.effect == "creep")
        .expect("creep rejected");
    assert!(
        matches!(
            r.reason,
            RejectReason::Unphysical {
                parameter: "fraction",
                ..
            }
        ),
        "{:?}",
        r.reason
    );
    assert!(
        r.explanation().contains("outside what a real stage can do"),
        "{}",
        r.explanation()
    );
}

#[test]
fn a_concealed_creep_is_stated_as_its_share_of_the_displacement_with_an_uncertainty() {
    // Two lags, 0.6 s and 6 s, 1.5 % and 3 % of the displacement: 4.5 % in all.
    let model = stage();
    let g = g1();
    let truth = model
        .with_extra(&[
            ExtensionSpec::Creep {
                tau_s: 0.6,
                gain: 0.015 * g,
            },
            ExtensionSpec::Creep {
                tau_s: 6.0,
                gain: 0.03 * g,
            },
        ])
        .unwrap();
    let u = excitation(8.0, &[0.3, 1.1, 2.3, 4.7], 0.0);
    let y = record(&truth, &u, 1);
    let d = run(&model, &u, &y);
    let f = d.findings.first().unwrap();
    // Two lags a decade apart: the log-spaced bank follows them, one lag would not.
    assert_eq!(f.effect, "log_creep", "{:?}", d.findings);
    let fraction = param(&f.parameters, "fraction");
    // The bank ends at the recording's 8 s, so a little of the 6 s lag is out of reach
    // and some goes to its longest lag: within 1 % of the displacement.
    assert!((fraction - 0.045).abs() < 0.01, "{fraction}");
    let pct = format!("{:.2} %", fraction * 100.0);
    assert!(f.explanation.contains(&pct), "{} / {pct}", f.explanation);
    assert!(
        f.explanation.contains("of the displacement"),
        "{}",
        f.explanation
    );
    // Every parameter has a finite, positive standard error, printed with it.
    for (name, _) in &f.parameters {
        let s = param(&f.uncertainty, name);
        assert!(s.is_finite() && s >= 0.0, "{name}: {s}");
    }
    let s_fraction = param(&f.uncertainty, "fraction");
    assert!(
        s_fraction > 0.0 && s_fraction < 0.2 * fraction,
        "{s_fraction}"
    );
    assert!(f.explanation.contains(" ± "), "{}", f.explanation);
}

#[test]
fn the_uncertainty_of_a_creep_covers_the_concealed_values() {
    let model = stage();
    let truth = model
        .with_extra(&[ExtensionSpec::Creep {
            tau_s: 2.0,
            gain: 0.03 * g1(),
        }])
        .unwrap();
    let u = excitation(8.0, &[0.3, 1.1, 2.3, 4.7], 0.0);
    let y = record(&truth, &u, 1);
    let d = run(&model, &u, &y);
    let f = &d.findings[0];
    assert_eq!(f.effect, "creep");
    // Within four standard errors (plus 2 % for the single-lag bias) of the truth.
    for (name, truth) in [("tau_s", 2.0), ("fraction", 0.03)] {
        let (v, s) = (param(&f.parameters, name), param(&f.uncertainty, name));
        assert!(
            (v - truth).abs() <= 4.0 * s + 0.02 * truth,
            "{name}: {v} ± {s} vs {truth}"
        );
    }
}

#[test]
fn a_hidden_structural_mode_with_its_zero_pair_is_named_and_fitted() {
    // A mode at 800 Hz with an anti-resonance at 600 Hz, reached by ±0.1 V of
    // broadband command.
    let hidden = ExtensionSpec::StructuralMode {
        freq_hz: 800.0,
        zeta: 0.02,
        zero_freq_hz: 600.0,
        zero_zeta: 0.02,
    };
    let ((name, p, before, after), _) = case_with(vec![hidden], 0.1);
    assert_eq!(name, Some("structural_mode"), "{p:?}");
    assert!((param(&p, "freq_hz") - 800.0).abs() < 16.0, "{p:?}");
    assert!((param(&p, "zero_freq_hz") - 600.0).abs() < 30.0, "{p:?}");
    assert!(after < 0.5 * before, "{before} -> {after}");
}

#[test]
fn a_shape_on_the_hysteresis_output_is_named_and_fitted() {
    // The hysteresis output of the test stage spans about 0..9 (its unit): a 3 % bow.
    let hidden = ExtensionSpec::OutputAsymmetry {
        centre: 4.5,
        quadratic: 0.01,
        cubic: 0.0,
    };
    let ((name, p, before, after), _) = case_with(vec![hidden], 0.0);
    assert!(
        matches!(name, Some("output_asymmetry") | Some("sensor_nonlinearity")),
        "{name:?} {p:?}"
    );
    assert!(after < 0.5 * before, "{before} -> {after}");
}

#[test]
fn a_recording_that_starts_after_a_rest_elsewhere_is_named_with_that_rest() {
    // The stage had rested at 8 V before the recording began.
    let ((name, p, before, after), _) = case_with(
        vec![ExtensionSpec::InitialHysteresisState { rest_v: 8.0 }],
        0.0,
    );
    assert_eq!(name, Some("initial_hysteresis_state"), "{p:?}");
    assert!((param(&p, "rest_v") - 8.0).abs() < 0.3, "{p:?}");
    assert!(after <= before * 1.01, "{before} -> {after}");
}

#[test]
fn the_part_of_the_output_that_follows_another_actuator_is_named_cross_coupling() {
    let model = stage();
    let u = excitation(8.0, &[0.3, 1.1, 2.3, 4.7], 0.0);
    // A second actuator driven by its own multi-sine; 5 % of it reaches this output
    // through a 200 Hz path.
    let other = excitation(8.0, &[0.5, 1.7, 3.3], 0.7);
    let w = 2.0 * std::f64::consts::PI * 200.0;
    let path = ExtensionSpec::CrossCoupling {
        channel: 1,
        num: vec![0.05 * w * w],
        den: vec![1.0, 2.0 * 0.3 * w, w * w],
    };
    let truth = model
        .with_extra(&[
            path,
            ExtensionSpec::SensorNoise {
                rms: 0.001,
                seed: 1,
            },
        ])
        .unwrap();
    let y = truth.simulate_with_inputs(&u, &[&other]).unwrap();
    let d = control::diagnose::diagnose_with_inputs(
        &model,
        TS_S,
        &u,
        &y,
        &[&other],
        DiagnoseOptions::default(),
        &mut |_| {},
    )
    .unwrap();
    let f = &d.findings[0];
    assert_eq!(f.effect, "cross_coupling", "{:?}", d.findings);
    assert_eq!(param(&f.parameters, "channel"), 1.0);
    // The static gain of the path: 0.05 per volt of the other command.
    assert!(
        (param(&f.parameters, "dc_gain") - 0.05).abs() < 0.005,
        "{:?}",
        f.parameters
    );
    assert!(
        d.rmse_after < 0.2 * d.rmse_before,
        "{} -> {}",
        d.rmse_before,
        d.rmse_after
    );
}

#[test]
fn a_long_recording_is_searched_on_its_head_and_judged_whole() {
    // 60 s (300 000 samples): the costly searches see the first 2^18 samples only, the
    // finding is judged on all of them; a hidden delay of 2 samples still comes out.
    let model = stage();
    let truth = model
        .with_extra(&[ExtensionSpec::InputDelay { samples: 2 }])
        .unwrap();
    let u = excitation(60.0, &[0.3, 1.1, 2.3, 4.7], 0.0);
    let y = record(&truth, &u, 1);
    let d = run(&model, &u, &y);
    let f = &d.findings[0];
    assert_eq!(f.effect, "time_delay", "{:?}", d.findings);
    assert_eq!(param(&f.parameters, "samples"), 2.0);
    assert!(d.rmse_after < 0.5 * d.rmse_before);
}
