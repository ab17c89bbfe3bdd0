//! The mismatch finder on effects concealed in recordings of the independent stage
//! generator ([`super::independent_stage`]), whose forms are not the candidates'.
//!
//! The base model is made the way a user makes one: P-I weights by least squares
//! (`control::identify::pi_least_squares_offset`, thresholds by 000 eq 5) from a slow
//! calibration recording of the nominal stage, and the main mode's known continuous
//! transfer function. The "true" stage is the nominal one with one effect added; the
//! finder must name it first, and the augmented model must predict a second
//! recording (another input, another noise seed) better than the base model.
//!
//! Both recordings start at 0 V, the model's zero state.

use control::diagnose::{DiagnoseOptions, Diagnosis, diagnose, diagnose_with_inputs};
use control::hysteresis::uniform_thresholds;
use control::identify::pi_least_squares_offset;
use control::model::{
    DynamicsSpec, ExtensionSpec, HysteresisSpec, InputSpec, MODEL_FORMAT, Model, ModelFile,
    OutputSpec,
};

use super::independent_stage::{
    IndependentStage, PoleZero, SecondOrder, growing_triangles, multisine, staircase,
};

const FS: f64 = 5000.0;
/// The main mode: 600 Hz, ζ 0.15, unit DC gain.
const MODE: (f64, f64, f64) = (600.0, 0.15, 1.0);
/// Sensor noise, um RMS.
const NOISE_UM: f64 = 0.01;

/// The nominal stage: a symmetric P-I whose thresholds are not on the fit's grid,
/// its operators as after coming down to 0 V, a slight envelope, the main mode, noise.
fn nominal(seed: u64) -> IndependentStage {
    let r = [0.0, 0.3, 0.7, 1.2, 1.8, 2.5, 3.3];
    IndependentStage::new(FS)
        .pi(&r, &[0.9, 0.25, 0.15, 0.12, 0.1, 0.08, 0.06])
        .initial_state(&r)
        .envelope(5e-4, 0.0)
        .mode(MODE.0, MODE.1, MODE.2)
        .noise(NOISE_UM, seed)
}

/// The base model: P-I weights and offset fitted on nested triangles (0.5 Hz, up to
/// 10 V) of the nominal stage, 10 thresholds over 10 V; the main mode as given.
fn base_model() -> Model {
    let u = growing_triangles(FS, 0.0, &[2.0, 4.0, 6.0, 8.0, 10.0], 2.0);
    let y = nominal(100).generate(&u, None);
    let thresholds = uniform_thresholds(10, 10.0).unwrap();
    let fit = pi_least_squares_offset(&u, &y, &thresholds).unwrap();
    let w = 2.0 * std::f64::consts::PI * MODE.0;
    Model::new(ModelFile {
        format: MODEL_FORMAT.to_owned(),
        sample_rate_hz: FS,
        input: InputSpec {
            unit: "V".to_owned(),
            min: 0.0,
            max: 10.0,
        },
        output: OutputSpec {
            unit: "um".to_owned(),
        },
        hysteresis: Some(HysteresisSpec::PrandtlIshlinskii {
            thresholds: fit.fit.model.thresholds().to_vec(),
            weights: fit.fit.model.weights().to_vec(),
        }),
        dynamics: DynamicsSpec::ContinuousTransferFunction {
            num: vec![MODE.2 * w * w],
            den: vec![1.0, 2.0 * MODE.1 * w, w * w],
        },
        extensions: vec![ExtensionSpec::OutputOffset { value: fit.offset }],
    })
    .unwrap()
}

/// 0.1 V of broadband command: 40 log-spaced tones from 5 Hz to 2 kHz.
fn dither(seconds: f64, phase: f64) -> Vec<f64> {
    let freqs: Vec<f64> = (0..40)
        .map(|i| (5.0 * 400f64.powf(i as f64 / 39.0) * 4.0).round() / 4.0)
        .collect();
    multisine(FS, seconds, 0.0, 0.1, &freqs, phase)
}

/// `min(1, t / seconds)`: a command that starts at 0 V, as a recording from rest does
/// (the model's state starts at zero; the stage's at rest at its first command).
fn fade_in(k: usize, seconds: f64) -> f64 {
    (k as f64 / (seconds * FS)).min(1.0)
}

/// The diagnosed command: a staircase from 0 V over 2-9 V with holds of 1.025 s, so
/// that the steps fall into the finder's fitting and judging blocks (50 ms) alike,
/// and the dither faded in over the first hold.
fn first_input() -> Vec<f64> {
    let hold = 1.025;
    let steps = staircase(FS, &[0.0, 3.0, 7.0, 5.0, 9.0, 2.0, 6.0, 4.0, 8.0], hold);
    let d = dither(9.0 * hold, 0.0);
    (0..steps.len())
        .map(|k| steps[k] + fade_in(k, 1.0) * d[k])
        .collect()
}

/// The judging command: a slow multi-sine around 5 V with another dither, both faded
/// in from 0 V over the first second.
fn second_input() -> Vec<f64> {
    let slow = multisine(FS, 7.0, 5.0, 4.0, &[0.5, 1.5, 2.5], 0.7);
    let d = dither(7.0, 1.3);
    (0..slow.len())
        .map(|k| fade_in(k, 1.0) * (slow[k] + d[k]))
        .collect()
}

/// A judging command with steps, for effects that show after them: another staircase
/// from 0 V (holds of 0.775 s) and another dither.
fn second_staircase() -> Vec<f64> {
    let hold = 0.775;
    let steps = staircase(FS, &[0.0, 6.0, 2.0, 8.0, 4.0, 9.0, 3.0, 7.0], hold);
    let d = dither(8.0 * hold, 2.1);
    (0..steps.len())
        .map(|k| steps[k] + fade_in(k, hold) * d[k])
        .collect()
}

fn rmse(a: &[f64], b: &[f64]) -> f64 {
    (a.iter().zip(b).map(|(x, y)| (x - y).powi(2)).sum::<f64>() / a.len() as f64).sqrt()
}

/// The finder's answer on a recording of `truth(seed)`, and the RMSE of the base and
/// the augmented model on a second recording.
struct Outcome {
    diagnosis: Diagnosis,
    before: f64,
    after: f64,
}

impl Outcome {
    fn names(&self) -> Vec<&'static str> {
        self.diagnosis.findings.iter().map(|f| f.effect).collect()
    }
    fn first(&self) -> Option<&'static str> {
        self.names().first().copied()
    }
    fn param(&self, name: &str) -> f64 {
        self.diagnosis.findings[0]
            .parameters
            .iter()
            .find(|(n, _)| *n == name)
            .unwrap()
            .1
    }
}

/// Diagnoses the base model on a recording of `truth(1)` under [`first_input`], and
/// predicts a recording of `truth(2)` under [`second_input`] with both models.
fn case(label: &str, truth: impl Fn(u64) -> IndependentStage) -> Outcome {
    case_judged_on(label, truth, second_input())
}

/// The same, the second recording under the command `u2`.
fn case_judged_on(label: &str, truth: impl Fn(u64) -> IndependentStage, u2: Vec<f64>) -> Outcome {
    let model = base_model();
    let u = first_input();
    let y = truth(1).generate(&u, None);
    let diagnosis = diagnose(
        &model,
        1.0 / FS,
        &u,
        &y,
        DiagnoseOptions::default(),
        &mut |_| {},
    )
    .unwrap();
    let y2 = truth(2).generate(&u2, None);
    let before = rmse(&model.simulate(&u2).unwrap(), &y2);
    let after = rmse(&diagnosis.model.simulate(&u2).unwrap(), &y2);
    // `cargo test -p control --test it diagnose_independent -- --nocapture`
    eprintln!(
        "| {label} | {:?} | {:?} | judged {:.4} -> {:.4} | second recording {before:.4} -> {after:.4} um |",
        diagnosis
            .findings
            .iter()
            .map(|f| f.effect)
            .collect::<Vec<_>>(),
        diagnosis
            .findings
            .iter()
            .map(|f| &f.parameters)
            .collect::<Vec<_>>(),
        diagnosis.rmse_before,
        diagnosis.rmse_after,
    );
    Outcome {
        diagnosis,
        before,
        after,
    }
}

#[test]
fn logarithmic_creep_is_named_log_creep_and_the_augmented_model_predicts_better() {
    // 1 % of the stage input per decade since each change, from τ0 = 10 ms: 0.02 um a
    // decade after a 2 um step, still rising at the end of every hold. The finder's
    // bank of lags (5 ms to the recording's 9.2 s) follows it. Measured: 0.92 % per
    // decade, judged RMSE at the noise (0.0116 um), second recording 0.163 -> 0.020 um.
    let o = case("log creep 1 %/decade, τ0 10 ms", |seed| {
        nominal(seed).log_creep(0.01, 0.01)
    });
    assert_eq!(o.first(), Some("log_creep"), "{:?}", o.names());
    let per_decade = o.param("fraction_per_decade");
    assert!((per_decade - 0.01).abs() < 0.002, "{per_decade}");
    assert!(o.after < 0.2 * o.before, "{} -> {}", o.before, o.after);
}

#[test]
fn a_stiffer_main_mode_is_named_a_gain_error_and_the_augmented_model_predicts_better() {
    // The main mode's DC gain 3 % above the calibration's; the log creep, envelope and
    // P-I are unchanged, so only the linear path is scaled. Measured: factor 1.032,
    // second recording 0.237 -> 0.022 um.
    let o = case("main mode gain 1.03", |seed| {
        nominal(seed).mode(MODE.0, MODE.1, 1.03 * MODE.2)
    });
    assert_eq!(o.first(), Some("gain_error"), "{:?}", o.names());
    assert!(
        (o.param("factor") - 1.03).abs() < 0.005,
        "{}",
        o.param("factor")
    );
    assert!(o.after < 0.15 * o.before, "{} -> {}", o.before, o.after);
}

#[test]
fn a_dead_time_of_two_samples_is_named_a_time_delay() {
    // 0.4 ms of dead time between the command and the stage (2 samples). The second
    // recording's error is mostly the fitted P-I's (0.021 um with nothing hidden), so
    // the cut is small: measured 0.0267 -> 0.0208 um.
    let o = case("dead time 0.4 ms", |seed| nominal(seed).delay(0.4e-3));
    assert_eq!(o.first(), Some("time_delay"), "{:?}", o.names());
    assert_eq!(o.param("samples"), 2.0);
    assert!(o.after < 0.85 * o.before, "{} -> {}", o.before, o.after);
}

#[test]
fn a_dead_time_between_samples_is_named_a_time_delay_of_the_nearest_samples() {
    // 0.5 ms = 2.5 samples: the candidate's whole samples can only come near it.
    // Measured: 3 samples, then an unexplained remainder of 0.036 um (3.4 × the noise);
    // second recording 0.0288 -> 0.0217 um.
    let o = case("dead time 0.5 ms", |seed| nominal(seed).delay(0.5e-3));
    assert_eq!(o.first(), Some("time_delay"), "{:?}", o.names());
    let samples = o.param("samples");
    assert!(samples == 2.0 || samples == 3.0, "{samples}");
    assert!(o.after < 0.85 * o.before, "{} -> {}", o.before, o.after);
}

#[test]
fn a_pole_zero_pair_in_series_is_named_a_structural_mode() {
    // A lightly damped mode at 1200 Hz (ζ 0.01) with its zero pair at 1400 Hz
    // (ζ 0.03), in series with the main mode: unit gain at DC, so the calibration
    // could not see it; each step rings at 1200 Hz. The second recording is another
    // staircase, whose steps ring too. Measured: 1203 Hz, ζ 0.013, zero 1367 Hz
    // (zero ζ 0.15), judged 0.0276 -> 0.0142 um; second recording 0.0423 -> 0.0168 um.
    let o = case_judged_on(
        "pole-zero 1200/1400 Hz",
        |seed| {
            nominal(seed).pole_zero(PoleZero {
                zero_hz: 1400.0,
                zero_zeta: 0.03,
                pole_hz: 1200.0,
                pole_zeta: 0.01,
            })
        },
        second_staircase(),
    );
    assert_eq!(o.first(), Some("structural_mode"), "{:?}", o.names());
    assert!(
        (o.param("freq_hz") - 1200.0).abs() < 24.0,
        "{}",
        o.param("freq_hz")
    );
    assert!(
        (o.param("zero_freq_hz") - 1400.0).abs() < 70.0,
        "{}",
        o.param("zero_freq_hz")
    );
    assert!(o.after < 0.6 * o.before, "{} -> {}", o.before, o.after);
}

#[test]
fn another_actuators_command_through_its_own_path_is_named_cross_coupling() {
    // The neighbour actuator's command reaches this output through 0.15 um/V at
    // 150 Hz, ζ 0.3. Its commands are a staircase and a slow multi-sine of their own,
    // uncorrelated with this channel's, both from 0 V. Measured: DC gain 0.149 um/V,
    // second recording 0.723 -> 0.021 um.
    let path = SecondOrder {
        freq_hz: 150.0,
        zeta: 0.3,
        gain: 0.15,
    };
    let truth = |seed| nominal(seed).coupling(path);
    let model = base_model();
    let u = first_input();
    let hold = 0.6;
    let v = staircase(
        FS,
        &[
            0.0, 5.0, 1.0, 8.0, 3.0, 9.0, 6.0, 2.0, 7.0, 4.0, 0.0, 5.0, 8.0, 2.0, 6.0, 3.0,
        ],
        hold,
    );
    let v = &v[..u.len()];
    let y = truth(1).generate(&u, Some(v));
    let d = diagnose_with_inputs(
        &model,
        1.0 / FS,
        &u,
        &y,
        &[v],
        DiagnoseOptions::default(),
        &mut |_| {},
    )
    .unwrap();
    let u2 = second_input();
    let v2: Vec<f64> = multisine(FS, 7.0, 5.0, 4.0, &[0.35, 1.1, 3.3], 2.4)
        .iter()
        .enumerate()
        .map(|(k, x)| fade_in(k, 1.0) * x)
        .collect();
    let y2 = truth(2).generate(&u2, Some(&v2));
    let before = rmse(&model.simulate(&u2).unwrap(), &y2);
    let after = rmse(&d.model.simulate_with_inputs(&u2, &[&v2]).unwrap(), &y2);
    eprintln!(
        "| cross-coupling 0.15 um/V | {:?} | {:?} | judged {:.4} -> {:.4} | second recording {before:.4} -> {after:.4} um |",
        d.findings.iter().map(|f| f.effect).collect::<Vec<_>>(),
        d.findings.iter().map(|f| &f.parameters).collect::<Vec<_>>(),
        d.rmse_before,
        d.rmse_after,
    );
    let first = &d.findings[0];
    assert_eq!(first.effect, "cross_coupling", "{:?}", d.findings);
    let dc = first
        .parameters
        .iter()
        .find(|(n, _)| *n == "dc_gain")
        .unwrap()
        .1;
    assert!((dc - 0.15).abs() < 0.01, "{dc}");
    assert!(after < 0.1 * before, "{before} -> {after}");
}
