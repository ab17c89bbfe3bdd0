//! Tests: controllers built from the whole model. A stage with a concealed input
//! delay and gain error, run in closed loop with 000's FF+MPC+I designed on the
//! nominal model and on the model with those extensions (what the mismatch finder
//! writes): the MPC predicts over the delay and with the gain, and tracks better.

use control::controller_config::ControllerConfig;
use control::model::{ExtensionSpec, Model};
use control::papers::ming2018;
use control::scenario::{InputRange, run_closed_loop};
use control::stage::SimulatedStage;

fn example(name: &str) -> String {
    std::fs::read_to_string(format!("{}/../examples/{name}", env!("CARGO_MANIFEST_DIR"))).unwrap()
}

/// RMSE of `controller` built on `design` tracking `r` on the stage `truth`, after
/// the first `skip` samples.
fn track(truth: &Model, design: &Model, controller: &str, r: &[f64], skip: usize) -> f64 {
    let mut stage = SimulatedStage::new(truth);
    let (lo, hi) = truth.input_range();
    let mut c = ControllerConfig::from_json(controller)
        .unwrap()
        .build(design)
        .unwrap();
    let range = InputRange::new(lo, hi).unwrap();
    let ts_s = 1.0 / truth.sample_rate_hz();
    let trace = run_closed_loop(&mut stage, &mut c, r, range, ts_s).unwrap();
    trace.tracking(skip).rmse
}

/// RMSE (sensor V) of `controller` built on `design` tracking 000's signal `signal` on
/// the stage `truth`, after the first period.
fn rmse(truth: &Model, design: &Model, controller: &str, signal: usize) -> f64 {
    let (s, _) = ming2018::signals()[signal];
    let per_period = (s.period_s() / ming2018::TS_S).round() as usize;
    let r = s.samples_v(per_period * s.periods()).unwrap();
    track(truth, design, controller, &r, per_period)
}

/// 000's MPC+I gains (Nc = 3, Q0 = 1, R0 = 0.1, Ki = 595 1/s) with the horizon
/// lengthened by the delay (Np = 4 + 3): the first three predictions cannot be moved
/// by the current command, so a horizon of 4 leaves one sample to act on.
const MPC_I: &str = r#"{"format": "piezolab.controller/1", "controller": {"kind": "mpc",
    "np": 7, "nc": 3, "q0": 1.0, "r0": 0.1, "integral": {"ki": 595.0}}}"#;

/// Observed (sensor V; 10 Hz, 20 Hz): designed on the nominal model 2.58, 2.48; on the
/// augmented model 0.031, 0.058; the same controller on a stage without the concealed
/// effects 0.020, 0.034. Bounds: a tenth of the nominal design's, and within 2.5 × the
/// figure without the effects.
#[test]
fn an_mpc_built_on_the_augmented_model_tracks_a_stage_with_a_delay_and_a_gain_error() {
    let nominal = Model::from_json(&example("ming2018-stage.json")).unwrap();
    let found = [
        ExtensionSpec::InputDelay { samples: 3 },
        ExtensionSpec::GainError { factor: 1.05 },
    ];
    let truth = nominal.with_extra(&found).unwrap();
    for signal in [1, 2] {
        let before = rmse(&truth, &nominal, MPC_I, signal);
        let after = rmse(&truth, &truth, MPC_I, signal);
        let ideal = rmse(&nominal, &nominal, MPC_I, signal);
        assert!(after < 0.1 * before, "signal {signal}: {before} -> {after}");
        assert!(after < 2.5 * ideal, "signal {signal}: {after} vs {ideal}");
    }
}

/// RMSE (µm) of `controller` built on `design` tracking a 10 Hz sine of 7.5 µm about
/// 30 µm on 001's stage `truth`, after the first period.
fn pi_rmse(truth: &Model, design: &Model, controller: &str) -> f64 {
    let fs = truth.sample_rate_hz();
    let r: Vec<f64> = (0..(0.5 * fs) as usize)
        .map(|k| 30.0 + 7.5 * (2.0 * std::f64::consts::PI * 10.0 * k as f64 / fs).sin())
        .collect();
    track(truth, design, controller, &r, (0.1 * fs) as usize)
}

/// 001's PI+HC+IS+SP on its stage with a concealed delay of 20 samples (1 ms):
/// designed on the nominal model the loop goes unstable (18.4 µm RMS); built on the
/// augmented model, the Smith predictor's `u_c` copy runs the delay-free chain and
/// takes the stage's delay out of the loop with the shaper's (0.51 µm). What is left
/// is mostly the delay itself: `r(t) − r(t − 1 ms)` of this sine has an RMS of 0.33
/// µm, and the loop without a delay tracks to 0.18 µm. (With 10 samples the nominal
/// design is still stable and tracks to 0.18 µm, the predictor's to 0.34 µm: it keeps
/// the delay's lag; whether to use it there is the tuning's choice.)
#[test]
fn a_smith_predictor_built_on_the_augmented_model_keeps_a_delayed_stage_stable() {
    let nominal = Model::from_json(&example("yang2014-stage.json")).unwrap();
    let truth = nominal
        .with_extra(&[ExtensionSpec::InputDelay { samples: 20 }])
        .unwrap();
    let config = example("pi-hc-is-sp.json");
    let before = pi_rmse(&truth, &nominal, &config);
    let after = pi_rmse(&truth, &truth, &config);
    assert!(
        before > 5.0,
        "the nominal design should lose the loop: {before}"
    );
    assert!(after < 0.6, "{before} -> {after}");
}

/// The creep compensator of an MPC built on a model with creep: in open loop (the
/// compensator alone in front of the stage), a step through it leaves the stage with
/// creep where the stage without creep goes, within 1 % of the creep's swing at every
/// sample (the lag runs at τ = 2 s, its 4 % swing would take seconds to settle), and
/// the stage without the compensator 4 % above it at the end.
#[test]
fn the_creep_compensator_takes_the_creep_out_of_a_step() {
    use control::controller::CreepCompensator;
    use control::scenario::Plant;
    let nominal = Model::from_json(&example("ming2018-stage.json")).unwrap();
    let file = nominal.file().clone();
    let linear = Model::new(control::model::ModelFile {
        hysteresis: None,
        ..file
    })
    .unwrap();
    let creep = ExtensionSpec::Creep {
        tau_s: 2.0,
        gain: 0.04,
    };
    let truth = linear.with_extra(&[creep]).unwrap();
    let g1 = linear.dynamics().dc_gain().unwrap();
    let ts_s = 1.0 / truth.sample_rate_hz();
    let mut comp = CreepCompensator::new(&[(2.0, 0.04)], ts_s, g1).unwrap();
    let (mut with, mut without, mut ideal) = (
        SimulatedStage::new(&truth),
        SimulatedStage::new(&truth),
        SimulatedStage::new(&linear),
    );
    let swing = 0.04 * 5.0;
    for _ in 0..20_000 {
        with.apply(comp.apply(5.0));
        without.apply(5.0);
        ideal.apply(5.0);
        assert!((with.measure() - ideal.measure()).abs() < 0.01 * swing);
    }
    let creep_left = without.measure() - ideal.measure();
    assert!(creep_left > 0.8 * swing, "{creep_left}");
}

/// [`ff_error_to`] with 000's span: a sine from 0 to 5 V.
fn ff_error(truth: &Model, design: &Model) -> (f64, f64) {
    ff_error_to(truth, design, 5.0)
}

/// RMS of `w_lin − v` (hysteresis output against the command, input unit) when the
/// inverse multiplicative FF of `design` drives the front of the stage `truth` with a
/// 10 Hz sine from 0 to `peak` V, and the largest voltage the FF sent.
fn ff_error_to(truth: &Model, design: &Model, peak: f64) -> (f64, f64) {
    use control::controller::InverseMultiplicativeFf;
    use control::controller_config::ff_front;
    use control::model::HysteresisModel;
    let Some(HysteresisModel::Classical(h)) = design.hysteresis() else {
        panic!("000's model has a classical P-I");
    };
    let mut ff = InverseMultiplicativeFf::new(h.clone())
        .unwrap()
        .with_front(ff_front(design), design.input_range())
        .unwrap();
    let mut stage = SimulatedStage::new(truth);
    let fs = truth.sample_rate_hz();
    let (mut sse, mut u_max) = (0.0, f64::NEG_INFINITY);
    let n = (fs * 0.3) as usize;
    for k in 0..n {
        let t = k as f64 / fs;
        let v = 0.5 * peak * (1.0 - (2.0 * std::f64::consts::PI * 10.0 * t).cos());
        let u = ff.apply(v);
        u_max = u_max.max(u);
        let w = stage.linear_input(u);
        sse += (w - v).powi(2);
    }
    ((sse / n as f64).sqrt(), u_max)
}

/// The inverse multiplicative FF built on a model with rate-dependent and asymmetric
/// hysteresis inverts them (000 §2.3: the feedback path of eq 6 holds the whole
/// forward model). The stage's own front is the independent forward model. Observed
/// (V): the bare P-I's FF 0.127 off the command on that stage, the augmented FF
/// 0.0021, the bare FF on the bare stage 0.0019 (eq 6's one-sample lag). Bounds: a
/// tenth of the bare FF's error, and within 2 × the bare FF on the bare stage.
#[test]
fn the_feedforward_inverts_rate_dependent_and_asymmetric_hysteresis() {
    let nominal = Model::from_json(&example("ming2018-stage.json")).unwrap();
    let truth = nominal
        .with_extra(&[
            ExtensionSpec::RateDependentHysteresis { rate_s: 0.0005 },
            ExtensionSpec::AsymmetricHysteresis {
                centre_v: 0.0,
                quadratic: 0.03,
                cubic: 0.0,
            },
        ])
        .unwrap();
    let (bare, _) = ff_error(&truth, &nominal);
    let (augmented, _) = ff_error(&truth, &truth);
    let (ideal, _) = ff_error(&nominal, &nominal);
    assert!(augmented < 0.1 * bare, "{bare} -> {augmented}");
    assert!(augmented < 2.0 * ideal, "{augmented} vs {ideal}");
}

/// An asymmetry `0.06·v²` on 000's P-I (branch slopes 0.84 to 1.67) makes the
/// loading curve's slope 2.75 near 9 V, where eq 6 with `c = 1` stops contracting
/// (`|1 − F'| > 1`). The FF chooses `c` from the slope where it is. Driven with a sine
/// from 0 to 9 V, the stage's own front is the independent forward model; the bare
/// P-I's FF on the bare stage is eq 6's one-sample lag at that speed. Observed (V):
/// augmented 0.0099, bare on bare 0.0122, largest c 1.85; with `c = 1` throughout
/// 0.0178. Bounds: within 1.2 × the bare on bare, and c above 1.
#[test]
fn the_feedforward_contracts_where_the_augmented_slope_passes_2() {
    use control::controller::InverseMultiplicativeFf;
    use control::controller_config::ff_front;
    use control::model::HysteresisModel;
    let nominal = Model::from_json(&example("ming2018-stage.json")).unwrap();
    let truth = nominal
        .with_extra(&[ExtensionSpec::AsymmetricHysteresis {
            centre_v: 0.0,
            quadratic: 0.06,
            cubic: 0.0,
        }])
        .unwrap();
    let (augmented, _) = ff_error_to(&truth, &truth, 9.0);
    let (ideal, _) = ff_error_to(&nominal, &nominal, 9.0);
    let Some(HysteresisModel::Classical(h)) = truth.hysteresis() else {
        panic!("000's model has a classical P-I");
    };
    let c = InverseMultiplicativeFf::new(h.clone())
        .unwrap()
        .with_front(ff_front(&truth), truth.input_range())
        .unwrap()
        .largest_command_gain();
    assert!(c > 1.0, "{c}");
    assert!(augmented < 1.2 * ideal, "{augmented} vs {ideal}");
}

/// On a stage whose amplifier saturates at 3.5 V, below the 4.2 V that the command's
/// peak needs, the FF built on that model never asks for more; the bare FF's eq 6
/// asks for 4.2 V.
#[test]
fn the_feedforward_on_a_saturating_stage_stays_within_its_rails() {
    let nominal = Model::from_json(&example("ming2018-stage.json")).unwrap();
    let truth = nominal
        .with_extra(&[ExtensionSpec::InputSaturation { min: 0.0, max: 3.5 }])
        .unwrap();
    let (_, bare_max) = ff_error(&truth, &nominal);
    let (_, max) = ff_error(&truth, &truth);
    assert!(max <= 3.5, "{max}");
    assert!(bare_max > 4.0, "{bare_max}");
}

/// 000's FF+MPC+I on a stage that saturates at 4.5 V below the command's peak:
/// built on the nominal model its integral and its own moves wind up on the rail
/// (the command goes to the 10 V limit and the stage stays clipped well after the
/// reference has come down); built on the model with the saturation, the loop
/// carries the command the stage got back into the MPC and holds the integral.
///
/// The independent value is the floor the saturation sets: the RMS of what the
/// reference asks above the output that 4.5 V held gives (the stage without the
/// saturation, ramped to 4.5 V and held for 1 s). Observed (V, 1 Hz, 10 Hz): floor
/// 0.1521, 0.1521; nominal design 0.2703, 0.2725; augmented 0.1524, 0.1656 (at 10 Hz
/// the loop leaves the rail a little late). Bounds: within 10 % of the floor, and
/// below 0.7 of the nominal design.
#[test]
fn an_mpc_built_on_a_saturating_model_reaches_the_floor_the_saturation_sets() {
    let nominal = Model::from_json(&example("ming2018-stage.json")).unwrap();
    let truth = nominal
        .with_extra(&[ExtensionSpec::InputSaturation { min: 0.0, max: 4.5 }])
        .unwrap();
    let fs = nominal.sample_rate_hz();
    let held: Vec<f64> = (0..(1.5 * fs) as usize)
        .map(|k| (k as f64 / (0.5 * fs)).min(1.0) * 4.5)
        .collect();
    let y_max = *nominal.simulate(&held).unwrap().last().unwrap();
    let ff_mpc_i = example("ff-mpc-i.json");
    for signal in [0, 1] {
        let (s, _) = ming2018::signals()[signal];
        let per = (s.period_s() / ming2018::TS_S).round() as usize;
        let r = s.samples_v(per * s.periods()).unwrap();
        let floor = (r[per..]
            .iter()
            .map(|r| (r - y_max).max(0.0).powi(2))
            .sum::<f64>()
            / (r.len() - per) as f64)
            .sqrt();
        let before = track(&truth, &nominal, &ff_mpc_i, &r, per);
        let after = track(&truth, &truth, &ff_mpc_i, &r, per);
        assert!(after < 1.1 * floor, "signal {signal}: {after} vs {floor}");
        assert!(after < 0.7 * before, "signal {signal}: {before} -> {after}");
    }
}

/// 001's PI+HC+IS on its stage whose amplifier clips at 90 % of the peak voltage the
/// loop asks for on a 10 Hz sine of 7.5 µm about 30 µm. Built on the nominal model the
/// PI's integral winds up while the voltage sits on the rail and the loop leaves it
/// late; built on the augmented model (the rail in the model) the voltage stays
/// within the rail and the integral holds there. Observed: rail 101.9 V (the loop's
/// peak 113.2 V); tracking 3.32 µm RMS built on the nominal model, 1.99 µm on the
/// augmented one; without the integral's hold (the rail alone) 3.32 µm, as built on the nominal model. Bounds:
/// below 0.8 of the nominal design, and the voltage never above the rail.
#[test]
fn a_pi_built_on_a_saturating_model_holds_its_integral_on_the_rail() {
    let nominal = Model::from_json(&example("yang2014-stage.json")).unwrap();
    let config = example("pi-hc-is.json");
    let fs = nominal.sample_rate_hz();
    let r: Vec<f64> = (0..(0.5 * fs) as usize)
        .map(|k| 30.0 + 7.5 * (2.0 * std::f64::consts::PI * 10.0 * k as f64 / fs).sin())
        .collect();
    let skip = (0.1 * fs) as usize;
    let run = |truth: &Model, design: &Model| {
        let mut stage = SimulatedStage::new(truth);
        let mut c = ControllerConfig::from_json(&config)
            .unwrap()
            .build(design)
            .unwrap();
        let range = InputRange::new(0.0, 150.0).unwrap();
        run_closed_loop(&mut stage, &mut c, &r, range, 1.0 / fs).unwrap()
    };
    let free = run(&nominal, &nominal);
    let u_peak = free.u[skip..].iter().copied().fold(f64::MIN, f64::max);
    let rail = 0.9 * u_peak;
    let truth = nominal
        .with_extra(&[ExtensionSpec::InputSaturation {
            min: 0.0,
            max: rail,
        }])
        .unwrap();
    let before = run(&truth, &nominal);
    let after = run(&truth, &truth);
    let (b, a) = (before.tracking(skip).rmse, after.tracking(skip).rmse);
    let u_max = after.u.iter().copied().fold(f64::MIN, f64::max);
    assert!(u_max <= rail + 1e-9, "{u_max} above the rail {rail}");
    assert!(a < 0.8 * b, "{b} -> {a}");
}

/// 000's FF+MPC+I on a stage whose hysteresis is asymmetric, `0.03·(v − 5)²` added
/// (what the finder writes for it): the asymmetry lifts the output at 0 V, so the
/// bottom of 000's sines is out of reach, and the FF asks for negative volts there.
/// The loop clamps those to the stage's input range; without `input_range_rails` the
/// FF's model, the MPC's moves and the integral go on as if they had been applied
/// and the loop leaves the bottom late. With it, they take what the stage got.
///
/// The independent value is the floor the input range sets: the RMS of what the
/// reference asks below the output that 0 V gives after a descent (the stage ramped
/// down from the reference's peak to 0 V and held there for 1 s). Observed (V, 1 Hz,
/// 10 Hz): floor 0.2197 for both; without the rails 2.573, 2.571; with them 0.2200,
/// 0.2329. Bounds: within 10 % of the floor with the rails, and below the loop
/// without them.
#[test]
fn the_input_range_as_rails_keeps_the_loop_out_of_windup_below_an_asymmetric_floor() {
    let nominal = Model::from_json(&example("ming2018-stage.json")).unwrap();
    let truth = nominal
        .with_extra(&[ExtensionSpec::AsymmetricHysteresis {
            centre_v: 5.0,
            quadratic: 0.03,
            cubic: 0.0,
        }])
        .unwrap();
    let fs = nominal.sample_rate_hz();
    let plain = example("ff-mpc-i.json");
    let railed = ControllerConfig::from_json(&plain)
        .unwrap()
        .with_input_range_rails()
        .to_json();
    for signal in [0, 1] {
        let (s, _) = ming2018::signals()[signal];
        let per = (s.period_s() / ming2018::TS_S).round() as usize;
        let r = s.samples_v(per * s.periods()).unwrap();
        let peak = r.iter().copied().fold(f64::MIN, f64::max);
        let descent: Vec<f64> = (0..(1.5 * fs) as usize)
            .map(|k| peak * (1.0 - (k as f64 / (0.5 * fs)).min(1.0)))
            .collect();
        let y_min = *truth.simulate(&descent).unwrap().last().unwrap();
        let floor = (r[per..]
            .iter()
            .map(|r| (y_min - r).max(0.0).powi(2))
            .sum::<f64>()
            / (r.len() - per) as f64)
            .sqrt();
        let before = track(&truth, &truth, &plain, &r, per);
        let after = track(&truth, &truth, &railed, &r, per);
        println!("signal {signal}: floor {floor:.4}, without {before:.4}, with {after:.4}");
        assert!(after < 1.1 * floor, "signal {signal}: {after} vs {floor}");
        assert!(after < before, "signal {signal}: {before} -> {after}");
    }
}
