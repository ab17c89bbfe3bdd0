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

/// RMSE (sensor V) of `controller` built on `design` tracking 000's signal `signal` on
/// the stage `truth`, after the first period.
fn rmse(truth: &Model, design: &Model, controller: &str, signal: usize) -> f64 {
    let (s, _) = ming2018::signals()[signal];
    let per_period = (s.period_s() / ming2018::TS_S).round() as usize;
    let r = s.samples_v(per_period * s.periods()).unwrap();
    let mut stage = SimulatedStage::new(truth);
    let (lo, hi) = truth.input_range();
    let mut c = ControllerConfig::from_json(controller)
        .unwrap()
        .build(design)
        .unwrap();
    let trace = run_closed_loop(
        &mut stage,
        &mut c,
        &r,
        InputRange::new(lo, hi).unwrap(),
        ming2018::TS_S,
    )
    .unwrap();
    trace.tracking(per_period).rmse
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
