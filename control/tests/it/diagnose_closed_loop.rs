//! The mismatch finder on closed-loop recordings: the project's own loop (000's
//! FF+MPC+I designed on the nominal stage) runs on a stage with concealed physics and
//! 1 mV of sensor noise; the finder, told the recording is a closed loop's, must name
//! the stage's physics with parameters near the concealed ones.

use control::controller_config::ControllerConfig;
use control::diagnose::{DiagnoseOptions, Diagnosis, diagnose};
use control::model::{ExtensionSpec, Model};
use control::papers::ming2018;
use control::scenario::{InputRange, run_closed_loop};
use control::stage::SimulatedStage;

fn example(name: &str) -> String {
    std::fs::read_to_string(format!("{}/../examples/{name}", env!("CARGO_MANIFEST_DIR"))).unwrap()
}

/// `seconds` of a `hz` sine of 4 V about 5 V, then of one at 1.7 × `hz` (a run's
/// reference need not be one tone; two give the finder two points of the loop).
fn reference(fs: f64, hz: f64, seconds: f64) -> Vec<f64> {
    let n = (seconds * fs) as usize;
    (0..n)
        .map(|k| {
            let t = k as f64 / fs;
            let f = if k < n / 2 { hz } else { 1.7 * hz };
            5.0 - 4.0 * (2.0 * std::f64::consts::PI * f * t).cos()
        })
        .collect()
}

/// The recording `(u, y)` of 000's FF+MPC+I designed on `nominal` tracking `r` on
/// `nominal + hidden` with 1 mV of sensor noise.
fn record(nominal: &Model, hidden: &[ExtensionSpec], r: &[f64]) -> (Vec<f64>, Vec<f64>) {
    let noise = ExtensionSpec::SensorNoise {
        rms: 0.001,
        seed: 7,
    };
    let truth = nominal.with_extra(&[hidden, &[noise]].concat()).unwrap();
    let mut stage = SimulatedStage::new(&truth);
    let mut c = ControllerConfig::from_json(&example("ff-mpc-i.json"))
        .unwrap()
        .build(nominal)
        .unwrap();
    let (lo, hi) = nominal.input_range();
    let range = InputRange::new(lo, hi).unwrap();
    let trace =
        run_closed_loop(&mut stage, &mut c, r, range, 1.0 / truth.sample_rate_hz()).unwrap();
    (trace.u, trace.y)
}

fn diagnosis(model: &Model, u: &[f64], y: &[f64], closed_loop: bool) -> Diagnosis {
    let options = DiagnoseOptions {
        closed_loop,
        ..DiagnoseOptions::default()
    };
    let ts_s = 1.0 / model.sample_rate_hz();
    diagnose(model, ts_s, u, y, options, &mut |_| {}).unwrap()
}

fn names(d: &Diagnosis) -> Vec<&'static str> {
    d.findings.iter().map(|f| f.effect).collect()
}

fn param(d: &Diagnosis, effect: &str, name: &str) -> f64 {
    let f = d.findings.iter().find(|f| f.effect == effect).unwrap();
    f.parameters.iter().find(|(n, _)| *n == name).unwrap().1
}

/// An amplifier that clips at 4.5 V under a loop that asks for up to 9 V: the command
/// winds far past the rail, further in than the open-loop search goes. Observed: rail
/// 4.50 V. Bound: within 2 % of the concealed rail; not named when the recording is
/// taken for an open loop's.
#[test]
fn a_rail_that_a_closed_loop_winds_past_is_named_and_fitted() {
    let nominal = Model::from_json(&example("ming2018-stage.json")).unwrap();
    let fs = nominal.sample_rate_hz();
    let hidden = [ExtensionSpec::InputSaturation { min: 0.0, max: 4.5 }];
    let (u, y) = record(&nominal, &hidden, &reference(fs, 1.0, 6.0));
    let d = diagnosis(&nominal, &u, &y, true);
    assert!(names(&d).contains(&"input_saturation"), "{:?}", names(&d));
    let max = param(&d, "input_saturation", "max");
    assert!((max - 4.5).abs() < 0.02 * 4.5, "rail {max}");
    // Searched as an open-loop recording, the rail is out of reach.
    let open = diagnosis(&nominal, &u, &y, false);
    assert!(
        !names(&open).contains(&"input_saturation"),
        "{:?}",
        names(&open)
    );
}

/// The loop designed on the nominal stage run on one with a 3-sample input delay, a
/// creep of 4 % (τ = 2 s) and a 5 % gain error, over 000's complex signal: the loop
/// rings at its limits. Observed: the delay named first, 3 samples, with a
/// logarithmic creep (the creep and the gain, which a run that holds its mean level
/// does not tell apart). Bound: the delay exactly.
#[test]
fn a_closed_loop_run_that_rings_names_the_delay_of_the_stage() {
    let nominal = Model::from_json(&example("ming2018-stage.json")).unwrap();
    let hidden = [
        ExtensionSpec::InputDelay { samples: 3 },
        ExtensionSpec::Creep {
            tau_s: 2.0,
            gain: 0.04,
        },
        ExtensionSpec::GainError { factor: 1.05 },
    ];
    let (s, _) = ming2018::signals()[3];
    let per_period = (s.period_s() / ming2018::TS_S).round() as usize;
    let r = s.samples_v(per_period).unwrap();
    let (u, y) = record(&nominal, &hidden, &r);
    let d = diagnosis(&nominal, &u, &y, true);
    assert!(names(&d).contains(&"time_delay"), "{:?}", names(&d));
    assert_eq!(param(&d, "time_delay", "samples"), 3.0);
}

/// An asymmetry `0.03·(v − 5)²` under 000's complex signal, whose command spans about
/// half the stage's 0-10 V. With the polynomial's centre fixed at the command's middle
/// the fit was a cubic that turns the output over above the command (slope −2.95 V/V
/// at 10 V, which the inverse feedforward refuses), and without the cubic the effect
/// went unnamed. With the centre searched, observed: centre 4.999 V, quadratic
/// 0.0300, cubic 4e-6, least slope 0.535 (the truth's: 0.835 − 0.3), held-out RMSE
/// 0.284 → 0.0010 V (the noise). Bounds: the centre within 0.1 V and the quadratic
/// within 5 %, the least slope above 0, and 000's FF+MPC+I builds on the augmented
/// model.
#[test]
fn an_asymmetry_found_on_half_the_range_leaves_the_stage_rising() {
    let nominal = Model::from_json(&example("ming2018-stage.json")).unwrap();
    let hidden = [ExtensionSpec::AsymmetricHysteresis {
        centre_v: 5.0,
        quadratic: 0.03,
        cubic: 0.0,
    }];
    let (s, _) = ming2018::signals()[3];
    let per_period = (s.period_s() / ming2018::TS_S).round() as usize;
    let r = s.samples_v(per_period).unwrap();
    let (u, y) = record(&nominal, &hidden, &r);
    let d = diagnosis(&nominal, &u, &y, true);
    assert!(
        names(&d).contains(&"asymmetric_hysteresis"),
        "{:?}",
        names(&d)
    );
    let least = param(&d, "asymmetric_hysteresis", "least_slope");
    assert!(least > 0.0, "least slope {least}");
    let centre = param(&d, "asymmetric_hysteresis", "centre_v");
    let quadratic = param(&d, "asymmetric_hysteresis", "quadratic");
    assert!((centre - 5.0).abs() < 0.1, "centre {centre}");
    assert!(
        (quadratic - 0.03).abs() < 0.05 * 0.03,
        "quadratic {quadratic}"
    );
    ControllerConfig::from_json(&example("ff-mpc-i.json"))
        .unwrap()
        .build(&d.model)
        .unwrap();
}
