//! Tests: gain tuning on a model. The margins the tuner computes from the built
//! controller are checked against a second method (the gain at which the simulated
//! closed loop loses stability); the search is checked to meet the margins, to be
//! never worse than the controller's own gains, and to recover tracking on a stage
//! whose model has a delay the gains were not chosen for.

use control::controller_config::ControllerConfig;
use control::model::{ExtensionSpec, Model, ModelFile};
use control::scenario::{InputRange, run_closed_loop};
use control::stage::SimulatedStage;
use control::tune::{Gains, TuneOptions, TuneReference, Tuner, loop_margins};

fn example(name: &str) -> String {
    std::fs::read_to_string(format!("{}/../examples/{name}", env!("CARGO_MANIFEST_DIR"))).unwrap()
}

/// An example stage with its hysteresis taken out and an input range no loop reaches:
/// the closed loop is linear, and an unstable one grows without bound.
fn linear_stage(name: &str) -> Model {
    let mut file: ModelFile = serde_json::from_str(&example(name)).unwrap();
    file.hysteresis = None;
    (file.input.min, file.input.max) = (-1e12, 1e12);
    Model::new(file).unwrap()
}

/// Whether `controller` built on `design` holds the loop on `design` with its gain
/// scaled by `factor`: the largest |y| of a unit step over its last tenth stays small.
fn holds(design: &Model, controller: &ControllerConfig, factor: f64) -> bool {
    let truth = design
        .with_extra(&[ExtensionSpec::GainError { factor }])
        .unwrap();
    let mut stage = SimulatedStage::new(&truth);
    let mut c = controller.build(design).unwrap();
    let r = vec![1.0; 20_000];
    let range = InputRange::new(-1e12, 1e12).unwrap();
    let ts_s = 1.0 / design.sample_rate_hz();
    let trace = run_closed_loop(&mut stage, &mut c, &r, range, ts_s).unwrap();
    trace.y[18_000..].iter().all(|y| y.abs() < 10.0)
}

/// The gain margin says by how much the stage's gain may grow before the loop is
/// lost: the simulated loop holds at 0.8 of that factor and is lost at 1.25 of it,
/// for 000's MPC+I and for 001's PI with its shaper and Smith predictor.
#[test]
fn the_gain_margin_is_where_the_simulated_loop_is_lost() {
    let cases = [
        ("ming2018-stage.json", example("mpc-i.json")),
        (
            "yang2014-stage.json",
            r#"{"format": "piezolab.controller/1", "controller": {"kind": "pi",
                "kp": 1.2, "ki": 3500.0, "shaper": {"mode": "from_model"},
                "smith_predictor": true}}"#
                .to_string(),
        ),
    ];
    for (stage, controller) in cases {
        let model = linear_stage(stage);
        let config = ControllerConfig::from_json(&controller).unwrap();
        let built = config.build(&model).unwrap();
        let m = loop_margins(&built, &model).unwrap().unwrap();
        assert!(m.gm_db.is_finite() && m.gm_db > 0.0, "{stage}: {m:?}");
        assert!(m.pm_deg > 0.0 && m.pm_deg < 180.0, "{stage}: {m:?}");
        let k = 10f64.powf(m.gm_db / 20.0);
        assert!(
            holds(&model, &config, 0.8 * k),
            "{stage}: GM {} dB",
            m.gm_db
        );
        assert!(
            !holds(&model, &config, 1.25 * k),
            "{stage}: GM {} dB",
            m.gm_db
        );
    }
}

/// 000's sines at 10 and 20 Hz (0.5 s each, the first 0.1 s settling).
fn references(model: &Model) -> Vec<TuneReference> {
    let fs = model.sample_rate_hz();
    [10.0, 20.0]
        .map(|f| {
            let r: Vec<f64> = (0..(0.5 * fs) as usize)
                .map(|k| 5.0 + 2.0 * (2.0 * std::f64::consts::PI * f * k as f64 / fs).sin())
                .collect();
            TuneReference::new(r, (0.1 * fs) as usize)
        })
        .to_vec()
}

/// 000's MPC+I gains (Np = 4) on a stage with a 3-sample input delay: built on the
/// augmented model they barely act (the first three predictions cannot be moved). The
/// tuner lengthens the horizon and retunes the weights; its pick meets GM ≥ 6 dB and
/// PM ≥ 45°, every ranked candidate does, and the pick is at least 5 times better
/// than the file's gains. Observed: 0.222 -> 0.022 V (mean RMSE over 10 and 20 Hz;
/// Np 4 -> 11, Nc 3 -> 2, R0 0.1 -> 10; GM 6.2 dB, PM 53°).
#[test]
fn tuning_an_mpc_on_a_model_with_a_delay_meets_the_margins_and_tracks_better() {
    let nominal = Model::from_json(&example("ming2018-stage.json")).unwrap();
    let model = nominal
        .with_extra(&[ExtensionSpec::InputDelay { samples: 3 }])
        .unwrap();
    let base = ControllerConfig::from_json(&example("mpc-i.json")).unwrap();
    let options = TuneOptions::default();
    let tuner = Tuner::new(&model, &base, references(&model), options).unwrap();
    let report = tuner.run(&mut |_| {});
    let best = report.best.clone().unwrap();
    for e in &report.ranked {
        let m = e.margins.unwrap();
        assert!(m.gm_db >= 6.0 && m.pm_deg >= 45.0, "{}: {m:?}", e.gains);
    }
    assert!(
        best.cost < 0.2 * report.base.cost,
        "{} -> {}",
        report.base.cost,
        best.cost
    );
    let Gains::Mpc { np, .. } = best.gains else {
        panic!("an MPC stays an MPC: {}", best.gains)
    };
    assert!(np > 4, "{}", best.gains);
    // The written file holds the gains and keeps the rest (the integral).
    let file = tuner.file_of(&best.gains);
    let again = ControllerConfig::new(file).unwrap();
    assert_eq!(Gains::of(&again.file().controller), Some(best.gains));
}

/// On the model the gains were chosen for, the tuner's pick is never worse than them.
/// 000's MPC+I has a gain margin of 5.09 dB on its stage (PM 58.7°), below the
/// default 6 dB, so this search asks for 5 dB. Observed: 0.0154 -> 0.0083 V (Nc 1,
/// R0 0.84, Ki 2001; GM 5.4 dB, PM 46.6°).
#[test]
fn tuning_is_never_worse_than_the_controllers_own_gains() {
    let model = Model::from_json(&example("ming2018-stage.json")).unwrap();
    let base = ControllerConfig::from_json(&example("mpc-i.json")).unwrap();
    let built = base.build(&model).unwrap();
    let m = loop_margins(&built, &model).unwrap().unwrap();
    assert!(
        (m.gm_db - 5.09).abs() < 0.01 && (m.pm_deg - 58.7).abs() < 0.1,
        "{m:?}"
    );
    let options = TuneOptions {
        min_gm_db: 5.0,
        ..TuneOptions::default()
    };
    let tuner = Tuner::new(&model, &base, references(&model), options).unwrap();
    let report = tuner.run(&mut |_| {});
    assert!(report.base.is_feasible(), "{:?}", report.base.margins);
    assert!(report.best.unwrap().cost <= report.base.cost);
}

/// The open loop has no gains, and a reference with nothing after its settling is refused.
#[test]
fn a_problem_without_gains_or_samples_is_refused() {
    let model = Model::from_json(&example("ming2018-stage.json")).unwrap();
    let open = ControllerConfig::from_json(&example("open-loop.json")).unwrap();
    let e = Tuner::new(&model, &open, references(&model), TuneOptions::default()).unwrap_err();
    assert!(e.to_string().contains("controller.kind"), "{e}");
    let base = ControllerConfig::from_json(&example("mpc-i.json")).unwrap();
    let short = vec![TuneReference::new(vec![1.0; 10], 10)];
    let e = Tuner::new(&model, &base, short, TuneOptions::default()).unwrap_err();
    assert!(e.to_string().contains("reference 0"), "{e}");
}

/// The MPC loop's closed-loop poles against a second method: for horizons and weights
/// from sluggish to violent, the eigenvalue verdict (every pole inside the unit
/// circle) agrees with whether the simulated linear loop holds a unit step. Both
/// kinds of verdict occur.
#[test]
fn the_mpc_loop_is_stable_exactly_when_the_simulated_loop_holds() {
    let model = linear_stage("ming2018-stage.json");
    let mut seen = [false, false];
    for (np, nc, r0, ki) in [
        (4, 3, 0.1, 595.0),
        (1, 1, 1e-6, 5000.0),
        (2, 1, 1e-4, 20_000.0),
        (7, 3, 1.0, 100.0),
        (1, 1, 1e-6, 50_000.0),
        (12, 2, 10.0, 2000.0),
    ] {
        let text = format!(
            r#"{{"format": "piezolab.controller/1", "controller": {{"kind": "mpc",
                "np": {np}, "nc": {nc}, "q0": 1.0, "r0": {r0}, "integral": {{"ki": {ki}}}}}}}"#
        );
        let config = ControllerConfig::from_json(&text).unwrap();
        let built = config.build(&model).unwrap();
        let stable = control::tune::mpc_loop_is_stable(&built, &model)
            .unwrap()
            .unwrap();
        assert_eq!(
            stable,
            holds(&model, &config, 1.0),
            "np {np} nc {nc} r0 {r0} ki {ki}"
        );
        seen[stable as usize] = true;
    }
    assert_eq!(seen, [true, true], "both verdicts occur");
}
