//! Tests: the `piezolab.controller/1` reader and writer (errors, round trip, the JSON
//! Schema in docs/, fuzzed input), what `build` makes of each part against loops built
//! by hand, and the bumpless parameter swap of `ConfiguredController::adopt_state`.

use std::path::Path;

use control::controller::{
    Controller, DelayMode, DirectInverse, Handover, InverseMultiplicativeFf, Mpc, MpcConfig,
    MpcConstraints, MpcLoop, OpenLoop, Pi, PiConfig, PiLoop, QpBackend, ZvShaper, ZvShaperDesign,
};
use control::controller_config::{
    BuildError, ConfigError, ConfiguredController, ControllerConfig, ControllerFile,
    ControllerSpec, least_damped_mode,
};
use control::hysteresis::ModifiedPrandtlIshlinskii;
use control::model::{HysteresisModel, Model};
use control::plants;
use control::qp::QpStatus;
use control::scenario::{HammersteinPlant, Plant};
use proptest::prelude::*;
use serde_json::{Value, json};

const SCHEMA: &str = include_str!("../../../docs/controller.schema.json");

fn example(name: &str) -> String {
    let path = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../examples")
        .join(name);
    std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

const CONFIG_EXAMPLES: [&str; 12] = [
    "open-loop.json",
    "ff.json",
    "mpc.json",
    "mpc-i.json",
    "ff-mpc-i.json",
    "mpc-constrained.json",
    "ff-mpc-i-constrained.json",
    "pi.json",
    "pi-hc.json",
    "pi-hc-high-gain.json",
    "pi-hc-is.json",
    "pi-hc-is-sp.json",
];

fn ming_model() -> Model {
    Model::from_json(&example("ming2018-stage.json")).unwrap()
}

fn yang_model() -> Model {
    Model::from_json(&example("yang2014-stage.json")).unwrap()
}

/// The stage model that goes with an example configuration.
fn model_for(name: &str) -> Model {
    if name.starts_with("pi") {
        yang_model()
    } else {
        ming_model()
    }
}

fn model_with(edit: impl FnOnce(&mut Value)) -> Model {
    let mut v: Value = serde_json::from_str(&example("ming2018-stage.json")).unwrap();
    edit(&mut v);
    Model::from_json(&v.to_string()).unwrap()
}

fn config(controller: Value) -> String {
    json!({"format": "piezolab.controller/1", "controller": controller}).to_string()
}

fn mpc(extra: Value) -> String {
    let mut c = json!({"kind": "mpc", "np": 4, "nc": 3, "q0": 1.0, "r0": 0.1});
    for (k, v) in extra.as_object().unwrap() {
        c[k] = v.clone();
    }
    config(c)
}

fn pi(extra: Value) -> String {
    let mut c = json!({"kind": "pi", "kp": 0.7, "ki": 1000.0});
    for (k, v) in extra.as_object().unwrap() {
        c[k] = v.clone();
    }
    config(c)
}

fn direct_inverse(thresholds: Value) -> Value {
    json!({"kind": "direct_inverse", "cubic": 1e-7, "linear": 0.0,
           "thresholds": thresholds, "weights": [2.0, -0.5, -0.1]})
}

fn plant_for(model: &Model) -> HammersteinPlant {
    let h = match model.hysteresis() {
        Some(HysteresisModel::Classical(h)) => Some(h.clone()),
        _ => None,
    };
    HammersteinPlant::new(h, model.dynamics().clone())
}

/// Steps `c` on `plant` over `r` (window of `1 + preview`, last value held), clamped to `range`; the commands.
fn run(c: &mut impl Controller, plant: &mut impl Plant, r: &[f64], range: (f64, f64)) -> Vec<f64> {
    let p = c.preview();
    (0..r.len())
        .map(|k| {
            let win: Vec<f64> = (0..=p).map(|i| r[(k + i).min(r.len() - 1)]).collect();
            let u = c.step(&win, plant.measure());
            plant.apply(u.clamp(range.0, range.1));
            u
        })
        .collect()
}

fn sine(n: usize, amp: f64, period: usize) -> Vec<f64> {
    (0..n)
        .map(|k| amp * (1.0 - (2.0 * std::f64::consts::PI * k as f64 / period as f64).cos()))
        .collect()
}

// ---------------------------------------------------------------- reading and writing

#[test]
fn every_example_round_trips_exactly() {
    for name in CONFIG_EXAMPLES {
        let text = example(name);
        let c = ControllerConfig::from_json(&text).unwrap_or_else(|e| panic!("{name}: {e}"));
        assert_eq!(c.to_json() + "\n", text, "{name}");
        assert_eq!(ControllerConfig::from_json(&c.to_json()).unwrap(), c);
    }
    // Every optional field, present and absent.
    for text in [
        mpc(
            json!({"constraints": {"u_min": -1.0, "u_max": 2.5, "du_min": 0.0, "du_max": 0.25,
                                   "qp_backend": "clarabel", "max_iterations": 7},
                   "compensator": direct_inverse(json!([0.0, 1.0, 2.0]))}),
        ),
        pi(
            json!({"shaper": {"mode": "explicit", "freq_hz": 1000.0, "zeta": 0.1, "fractional_delay": "round"},
                  "smith_predictor": false, "compensator": {"kind": "inverse_multiplicative"}}),
        ),
        pi(json!({"shaper": {"mode": "from_model"}})),
        config(json!({"kind": "open_loop", "gain": 2.5})),
    ] {
        let c = ControllerConfig::from_json(&text).unwrap();
        let back = ControllerConfig::from_json(&c.to_json()).unwrap();
        assert_eq!(back, c);
        let (a, b): (Value, Value) = (
            serde_json::from_str(&text).unwrap(),
            serde_json::from_str(&c.to_json()).unwrap(),
        );
        assert_eq!(a, b, "written as read");
    }
}

fn error_of(text: &str) -> String {
    ControllerConfig::from_json(text).unwrap_err().to_string()
}

fn build_error_of(text: &str, model: &Model) -> String {
    ControllerConfig::from_json(text)
        .unwrap()
        .build(model)
        .unwrap_err()
        .to_string()
}

#[test]
fn bad_files_name_the_field_and_the_allowed_range() {
    let mut unknown_top: Value = serde_json::from_str(&example("mpc.json")).unwrap();
    unknown_top["colour"] = json!("red");
    let cases: Vec<(String, &str)> = vec![
        (
            unknown_top.to_string(),
            "unknown field `colour`, expected one of `format`, `description`, `controller`",
        ),
        (mpc(json!({"horizon": 3})), "at `controller`"),
        (mpc(json!({"horizon": 3})), "unknown field `horizon`"),
        (
            example("mpc.json").replace("piezolab.controller/1", "piezolab.controller/2"),
            "field `format`: \"piezolab.controller/2\" is not allowed (allowed: \"piezolab.controller/1\")",
        ),
        (
            mpc(json!({"np": 0})),
            "in `controller`: field `np`: 0 is not allowed (allowed: 1 <= np <= 200)",
        ),
        (
            mpc(json!({"nc": 5})),
            "in `controller`: field `nc`: 5 is not allowed (allowed: 1 <= nc <= np = 4)",
        ),
        (
            mpc(json!({"r0": -0.1})),
            "in `controller`: field `r0`: -0.1 is not allowed (allowed: finite and >= 0)",
        ),
        (
            mpc(json!({"q0": 0.0})),
            "field `q0`: 0 is not allowed (allowed: finite and > 0)",
        ),
        (
            mpc(json!({"np": 1.5})),
            "invalid type: floating point `1.5`",
        ),
        (
            mpc(json!({"integral": {"ki": -1.0}})),
            "in `controller.integral`: field `ki`: -1 is not allowed (allowed: finite and >= 0, in 1/s)",
        ),
        (
            mpc(
                json!({"constraints": {"u_min": 0.0, "u_max": 10.0, "du_min": 0.1, "du_max": 0.2}}),
            ),
            "in `controller.constraints`: field `du_min`: 0.1 is not allowed (allowed: du_min <= 0)",
        ),
        (
            mpc(
                json!({"constraints": {"u_min": 0.0, "u_max": 0.0, "du_min": -0.1, "du_max": 0.1}}),
            ),
            "field `u_max`: 0 is not allowed (allowed: u_max > u_min = 0)",
        ),
        (
            mpc(
                json!({"constraints": {"u_min": 0.0, "u_max": 10.0, "du_min": -0.1, "du_max": 0.1, "qp_backend": "osqp"}}),
            ),
            "unknown variant `osqp`, expected `active_set` or `clarabel`",
        ),
        (
            mpc(
                json!({"constraints": {"u_min": 0.0, "u_max": 10.0, "du_min": -0.1, "du_max": 0.1, "max_iterations": 0}}),
            ),
            "field `max_iterations`: 0 is not allowed (allowed: 1 <= max_iterations <= 100000)",
        ),
        (
            config(json!({"kind": "lqr"})),
            "unknown variant `lqr`, expected one of `open_loop`, `mpc`, `pi`",
        ),
        (
            pi(json!({"kp": -0.7})),
            "in `controller`: field `kp`: -0.7 is not allowed (allowed: finite and >= 0)",
        ),
        (
            pi(json!({"shaper": {"mode": "explicit", "freq_hz": 1878.4, "zeta": 1.0}})),
            "in `controller.shaper`: field `zeta`: 1 is not allowed (allowed: 0 <= zeta < 1)",
        ),
        (
            pi(json!({"shaper": {"mode": "explicit", "freq_hz": 0.0, "zeta": 0.1}})),
            "field `freq_hz`: 0 is not allowed (allowed: finite and > 0)",
        ),
        (
            pi(json!({"shaper": {"mode": "measured"}})),
            "unknown variant `measured`, expected `from_model` or `explicit`",
        ),
        (
            pi(json!({"compensator": direct_inverse(json!([0.0, 0.5, 0.5]))})),
            "in `controller.compensator`: field `thresholds`: entry 2 = 0.5 is not allowed (allowed: > the previous threshold 0.5)",
        ),
        (
            pi(json!({"compensator": direct_inverse(json!([0.0, 0.5]))})),
            "field `weights`: length 3 is not allowed (allowed: equal to the number of thresholds = 2)",
        ),
        (
            pi(json!({"compensator": {"kind": "inverse_multiplicative", "weights": [1.0]}})),
            "unknown field `weights`",
        ),
        (
            pi(json!({"smith_predictor": true})),
            "field `controller.smith_predictor`: true is not allowed without `controller.shaper`",
        ),
        (
            config(json!({"kind": "open_loop", "gain": 0.0})),
            "in `controller`: field `gain`: 0 is not allowed (allowed: finite and != 0)",
        ),
        (
            config(json!({"kind": "open_loop", "gain": "dc"})),
            "invalid value: string \"dc\", expected a number or \"model_dc_gain\"",
        ),
        (config(json!({"kind": "open_loop"})), "missing field `gain`"),
        ("{".to_string(), "line 1"),
        (String::new(), "controller file"),
    ];
    for (text, expect) in cases {
        let e = error_of(&text);
        assert!(
            e.contains(expect),
            "expected `{expect}` in: {e}\nfor: {text}"
        );
    }
}

#[test]
fn non_finite_gains_set_through_the_struct_name_the_field() {
    // JSON has no NaN; a dashboard editing the struct can still produce one.
    let file = |kp: f64, cubic: f64| ControllerFile {
        format: "piezolab.controller/1".into(),
        description: None,
        controller: ControllerSpec::Pi {
            kp,
            ki: 1000.0,
            compensator: Some(control::controller_config::CompensatorSpec::DirectInverse {
                cubic,
                linear: 0.0,
                thresholds: vec![0.0],
                weights: vec![1.0],
            }),
            shaper: None,
            smith_predictor: None,
            input_range_rails: false,
        },
    };
    let e = ControllerConfig::new(file(f64::NAN, 0.0)).unwrap_err();
    assert_eq!(
        e.to_string(),
        "in `controller`: field `kp`: NaN is not allowed (allowed: finite and >= 0)"
    );
    let e = ControllerConfig::new(file(0.7, f64::INFINITY)).unwrap_err();
    assert_eq!(
        e,
        ConfigError::Value {
            field: "controller.compensator.cubic",
            value: f64::INFINITY,
            allowed: "any finite number"
        }
    );
    assert!(
        e.to_string()
            .starts_with("field `controller.compensator.cubic`: inf")
    );
}

#[test]
fn model_dependent_parts_name_the_field_and_what_the_model_lacks() {
    let no_hysteresis = model_with(|v| v["hysteresis"] = Value::Null);
    let ff = example("ff.json");
    let e = build_error_of(&ff, &no_hysteresis);
    assert_eq!(
        e,
        "field `controller.compensator.kind`: \"inverse_multiplicative\" is not allowed with this model (allowed: a model whose `hysteresis` is of kind `prandtl_ishlinskii`; this one has none)"
    );
    let modified = model_with(|v| {
        v["hysteresis"] = json!({"kind": "modified_prandtl_ishlinskii", "cubic": 0.0, "linear": 1.0,
                                 "thresholds": [0.0], "weights": [0.5]})
    });
    assert!(
        build_error_of(&example("ff-mpc-i.json"), &modified)
            .ends_with("this one has a `modified_prandtl_ishlinskii`)")
    );
    // A P-I whose branch slope reaches 2 cannot be inverted by eq 6.
    let steep = model_with(|v| v["hysteresis"]["weights"][0] = json!(2.5));
    assert!(build_error_of(&ff, &steep).starts_with(
        "in the model's `hysteresis`, for `controller.compensator`: field `weights`: q_1 + … + q_1 = 2.5 is not allowed"
    ));
    // The MPC's model of eq 17 is strictly proper.
    let biproper = model_with(|v| v["dynamics"]["d"] = json!(0.1));
    assert!(
        build_error_of(&example("mpc.json"), &biproper)
            .contains("field `model.d`: 0.1 is not allowed (allowed: 0")
    );
    // A first-order lag has no vibration mode for the shaper.
    let lag = model_with(|v| {
        v["dynamics"] =
            json!({"kind": "discrete_state_space", "a": [[0.5]], "b": [0.5], "c": [1.0], "d": 0.0})
    });
    assert_eq!(
        build_error_of(&pi(json!({"shaper": {"mode": "from_model"}})), &lag),
        "field `controller.shaper.mode`: \"from_model\" is not allowed with this model (allowed: a model whose `dynamics` has a complex pole pair)"
    );
    // A 0.01 Hz mode needs a 50 s delay line at 5 kHz.
    let e = build_error_of(
        &pi(json!({"shaper": {"mode": "explicit", "freq_hz": 0.01, "zeta": 0.0}})),
        &lag,
    );
    assert!(
        e.starts_with("in `controller.shaper`, at the model's `sample_rate_hz`: field `ts_s`: t2/ts = 249999.9")
            && e.ends_with("samples is not allowed (allowed: <= 100000 samples)"),
        "{e}"
    );
    // DC gain of a model with a pole at z = 1.
    let integrator = model_with(|v| {
        v["dynamics"] =
            json!({"kind": "discrete_state_space", "a": [[1.0]], "b": [1.0], "c": [1.0], "d": 0.0})
    });
    let e = ControllerConfig::from_json(&ff)
        .unwrap()
        .build(&integrator)
        .unwrap_err();
    assert!(matches!(e, BuildError::DcGain(_)), "{e}");
    assert!(
        e.to_string()
            .starts_with("field `controller.gain`: \"model_dc_gain\"")
    );
}

fn schema() -> jsonschema::Validator {
    jsonschema::validator_for(&serde_json::from_str(SCHEMA).unwrap()).unwrap()
}

#[test]
fn the_schema_and_the_reader_agree() {
    let v = schema();
    let mut good: Vec<String> = CONFIG_EXAMPLES.iter().map(|n| example(n)).collect();
    good.extend([
        mpc(json!({})),
        mpc(json!({"constraints": {"u_min": -1.0, "u_max": 2.5, "du_min": 0.0, "du_max": 0.25,
                                   "qp_backend": "clarabel", "max_iterations": 7},
                   "integral": {"ki": 0.0},
                   "compensator": direct_inverse(json!([0.0, 1.0, 2.0]))})),
        pi(json!({"shaper": {"mode": "explicit", "freq_hz": 1000.0, "zeta": 0.0, "fractional_delay": "round"},
                  "smith_predictor": true, "compensator": {"kind": "inverse_multiplicative"}})),
        pi(json!({"smith_predictor": false})),
        config(json!({"kind": "open_loop", "gain": -2, "compensator": direct_inverse(json!([0.0, 1.0, 2.0]))})),
        json!({"format": "piezolab.controller/1", "description": "",
               "controller": {"kind": "open_loop", "gain": "model_dc_gain"}})
        .to_string(),
    ]);
    for text in &good {
        let json: Value = serde_json::from_str(text).unwrap();
        assert!(v.is_valid(&json), "schema refuses {text}");
        ControllerConfig::from_json(text).unwrap_or_else(|e| panic!("{e}: {text}"));
    }
    let mut unknown_top: Value = serde_json::from_str(&example("mpc.json")).unwrap();
    unknown_top["colour"] = json!("red");
    let bad = [
        unknown_top.to_string(),
        example("mpc.json").replace("piezolab.controller/1", "piezolab.controller/2"),
        json!({"format": "piezolab.controller/1"}).to_string(),
        config(json!({"kind": "lqr"})),
        mpc(json!({"horizon": 3})),
        mpc(json!({"np": 0})),
        mpc(json!({"np": 201})),
        mpc(json!({"nc": 0})),
        mpc(json!({"np": 2.5})),
        mpc(json!({"q0": 0.0})),
        mpc(json!({"r0": -0.1})),
        mpc(json!({"integral": {"ki": -1.0}})),
        mpc(json!({"integral": {"ki": 1.0, "anti_windup": true}})),
        mpc(json!({"constraints": {"u_min": 0.0, "u_max": 10.0, "du_min": 0.1, "du_max": 0.2}})),
        mpc(json!({"constraints": {"u_min": 0.0, "u_max": 10.0, "du_min": -0.2, "du_max": -0.1}})),
        mpc(json!({"constraints": {"u_min": 0.0, "u_max": 10.0, "du_min": -0.1}})),
        mpc(
            json!({"constraints": {"u_min": 0.0, "u_max": 10.0, "du_min": -0.1, "du_max": 0.1, "qp_backend": "osqp"}}),
        ),
        mpc(
            json!({"constraints": {"u_min": 0.0, "u_max": 10.0, "du_min": -0.1, "du_max": 0.1, "max_iterations": 0}}),
        ),
        mpc(json!({"compensator": {"kind": "preisach"}})),
        pi(json!({"kp": -0.7})),
        pi(json!({"ki": -1.0})),
        pi(json!({"shaper": {"mode": "explicit", "freq_hz": 1878.4, "zeta": 1.0}})),
        pi(json!({"shaper": {"mode": "explicit", "freq_hz": 0.0, "zeta": 0.1}})),
        pi(json!({"shaper": {"mode": "explicit", "freq_hz": 1878.4}})),
        pi(json!({"shaper": {"mode": "from_model", "freq_hz": 1878.4}})),
        pi(json!({"shaper": {"mode": "from_model", "fractional_delay": "cubic"}})),
        pi(json!({"shaper": {"mode": "measured"}})),
        pi(json!({"smith_predictor": 1})),
        pi(json!({"compensator": direct_inverse(json!([-1.0, 0.5, 1.0]))})),
        pi(
            json!({"compensator": {"kind": "direct_inverse", "cubic": 0.0, "linear": 1.0, "thresholds": [0.0]}}),
        ),
        pi(json!({"compensator": {"kind": "inverse_multiplicative", "weights": [1.0]}})),
        config(json!({"kind": "open_loop", "gain": "dc"})),
        config(json!({"kind": "open_loop", "gain": 0.0})),
        config(json!({"kind": "open_loop"})),
        json!({"format": "piezolab.controller/1", "description": 3,
               "controller": {"kind": "open_loop", "gain": 1.0}})
        .to_string(),
    ];
    for text in &bad {
        let json: Value = serde_json::from_str(text).unwrap();
        assert!(!v.is_valid(&json), "schema accepts {text}");
        assert!(
            ControllerConfig::from_json(text).is_err(),
            "reader accepts {text}"
        );
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(1000))]

    /// Any text: an error or a configuration, never a panic.
    #[test]
    fn arbitrary_text_never_panics(text in ".{0,300}") {
        let _ = ControllerConfig::from_json(&text);
    }

    /// An example with one byte replaced or removed: never a panic, and whatever
    /// parses builds (or names why not) and steps.
    #[test]
    fn mutated_examples_never_panic(which in 0usize..3, pos in 0usize..2000, byte in 0u8..128, remove in any::<bool>()) {
        let name = ["ff-mpc-i-constrained.json", "pi-hc-is-sp.json", "open-loop.json"][which];
        let mut bytes = example(name).into_bytes();
        let pos = pos % bytes.len();
        if remove { bytes.remove(pos); } else { bytes[pos] = byte; }
        if let Ok(text) = String::from_utf8(bytes)
            && let Ok(c) = ControllerConfig::from_json(&text)
            && let Ok(mut ctrl) = c.build(&model_for(name))
        {
            let r = vec![1.0; 1 + ctrl.preview()];
            for _ in 0..5 {
                let _ = ctrl.step(&r, 0.5);
            }
        }
    }
}

// ---------------------------------------------------------------- building

/// The config's controller and one composed by hand give the same commands to the bit.
fn assert_same_commands(
    name: &str,
    built: &mut ConfiguredController,
    by_hand: &mut dyn Controller,
    model: &Model,
) {
    assert_eq!(built.preview(), by_hand.preview(), "{name}");
    let r = sine(600, 2.0, 200);
    let (mut p1, mut p2) = (plant_for(model), plant_for(model));
    let (a, b) = (
        run(built, &mut p1, &r, model.input_range()),
        run(
            &mut DynController(by_hand),
            &mut p2,
            &r,
            model.input_range(),
        ),
    );
    assert!(
        a.iter().zip(&b).all(|(x, y)| x.to_bits() == y.to_bits()),
        "{name}: the configured controller differs from the one built by hand"
    );
}

/// `&mut dyn Controller` as a sized `Controller`.
struct DynController<'a>(&'a mut dyn Controller);

impl Controller for DynController<'_> {
    fn preview(&self) -> usize {
        self.0.preview()
    }
    fn step(&mut self, r: &[f64], y: f64) -> f64 {
        self.0.step(r, y)
    }
    fn reset(&mut self) {
        self.0.reset()
    }
}

#[test]
fn custom_combinations_build_the_parts_they_name() {
    let model = ming_model();
    let ts_s = 1.0 / 5000.0;
    let g = model.dynamics();
    let Some(HysteresisModel::Classical(h)) = model.hysteresis() else {
        unreachable!()
    };
    let mpi = ModifiedPrandtlIshlinskii::new(1e-7, 0.0, vec![0.0, 1.0, 2.0], vec![2.0, -0.5, -0.1])
        .unwrap();

    // MPC with clarabel and the direct inverse (a combination neither paper uses).
    let text = mpc(json!({"np": 6, "nc": 2, "q0": 2.0, "r0": 0.5,
        "constraints": {"u_min": 0.5, "u_max": 9.0, "du_min": -0.2, "du_max": 0.3, "qp_backend": "clarabel"},
        "compensator": direct_inverse(json!([0.0, 1.0, 2.0]))}));
    let mut built = ControllerConfig::from_json(&text)
        .unwrap()
        .build(&model)
        .unwrap();
    let cons = MpcConstraints::new(0.5, 9.0, -0.2, 0.3)
        .unwrap()
        .with_backend(QpBackend::Clarabel);
    let mut by_hand = MpcLoop::new(
        Mpc::new(g, MpcConfig::new(6, 2, 2.0, 0.5).unwrap(), Some(cons)).unwrap(),
        None,
        Some(DirectInverse::new(mpi.clone()).into()),
    )
    .unwrap();
    assert_eq!(built.assumed_input_range(), Some((0.5, 9.0)));
    assert_eq!(built.last_qp_status(), Some(QpStatus::Solved));
    assert_same_commands(
        "mpc + clarabel + direct inverse",
        &mut built,
        &mut by_hand,
        &model,
    );

    // PI with the inverse multiplicative FF and an explicit shaper whose delay is rounded.
    let text = pi(json!({"kp": 0.2, "ki": 50.0,
        "compensator": {"kind": "inverse_multiplicative"},
        "shaper": {"mode": "explicit", "freq_hz": 180.0, "zeta": 0.05, "fractional_delay": "round"},
        "smith_predictor": true}));
    let mut built = ControllerConfig::from_json(&text)
        .unwrap()
        .build(&model)
        .unwrap();
    let shaper = ZvShaper::new(
        ZvShaperDesign::from_mode(180.0, 0.05).unwrap(),
        ts_s,
        DelayMode::Round,
    )
    .unwrap();
    let mut by_hand = PiLoop::new(
        Pi::new(PiConfig::new(0.2, 50.0, ts_s).unwrap()),
        Some(InverseMultiplicativeFf::new(h.clone()).unwrap().into()),
        Some(shaper),
        Some(control::controller::SmithPredictor::new(g.clone())),
    )
    .unwrap();
    assert_eq!(built.kind(), "pi");
    assert_eq!(built.ts_s(), Some(ts_s));
    assert_eq!(built.assumed_input_range(), None);
    assert_same_commands(
        "pi + ff + rounded shaper + smith",
        &mut built,
        &mut by_hand,
        &model,
    );

    // Open loop with a numeric gain and the direct inverse.
    let text = config(
        json!({"kind": "open_loop", "gain": 0.5, "compensator": direct_inverse(json!([0.0, 1.0, 2.0]))}),
    );
    let mut built = ControllerConfig::from_json(&text)
        .unwrap()
        .build(&model)
        .unwrap();
    let mut by_hand = OpenLoop::new(0.5, Some(DirectInverse::new(mpi).into())).unwrap();
    assert_eq!((built.kind(), built.ts_s()), ("open_loop", None));
    assert_same_commands(
        "open loop + direct inverse",
        &mut built,
        &mut by_hand,
        &model,
    );
}

#[test]
fn the_shaper_mode_from_discrete_dynamics_is_the_continuous_one() {
    // 001's P_m(s): the mode of s² + 1005 s + 1.393e8 (1878.4 Hz, ζ = 0.0426).
    let from_tf = least_damped_mode(&yang_model()).unwrap();
    let wn = 1.393e8_f64.sqrt();
    assert!((from_tf.freq_hz - wn / (2.0 * std::f64::consts::PI)).abs() < 1e-9 * 1878.4);
    assert!((from_tf.zeta - 1005.0 / (2.0 * wn)).abs() < 1e-12);
    // The same P_m written as its ZOH discretisation: s = ln(z)/Ts recovers the mode.
    let g = plants::yang2014_pm_discrete();
    let n = g.order();
    let a: Vec<Vec<f64>> = g.a_flat().chunks(n).map(|r| r.to_vec()).collect();
    let mut v: Value = serde_json::from_str(&example("yang2014-stage.json")).unwrap();
    v["dynamics"] = json!({"kind": "discrete_state_space", "a": a, "b": g.b_flat(), "c": g.c_flat(), "d": g.d()});
    let from_z = least_damped_mode(&Model::from_json(&v.to_string()).unwrap()).unwrap();
    assert!(
        (from_z.freq_hz - from_tf.freq_hz).abs() < 1e-9 * from_tf.freq_hz,
        "{from_z:?} vs {from_tf:?}"
    );
    assert!(
        (from_z.zeta - from_tf.zeta).abs() < 1e-9,
        "{from_z:?} vs {from_tf:?}"
    );
}

#[test]
fn qp_fallbacks_are_counted_and_reported() {
    let model = ming_model();
    // One active-set iteration per sample cannot follow a fast 20 Hz sine within ±0.1 V.
    let text = mpc(
        json!({"constraints": {"u_min": 0.0, "u_max": 10.0, "du_min": -0.1, "du_max": 0.1,
                                          "max_iterations": 1}}),
    );
    let mut c = ControllerConfig::from_json(&text)
        .unwrap()
        .build(&model)
        .unwrap();
    let mut plant = plant_for(&model);
    let r = sine(2000, 2.5, 250);
    let mut seen = 0;
    for k in 0..r.len() {
        let win: Vec<f64> = (0..=4).map(|i| r[(k + i).min(r.len() - 1)]).collect();
        let u = c.step(&win, plant.measure());
        if c.last_qp_status() != Some(QpStatus::Solved) {
            seen += 1;
        }
        plant.apply(u.clamp(0.0, 10.0));
    }
    assert!(seen > 0);
    assert_eq!(c.qp_fallbacks(), seen);
    // A swap continues the count; a reset clears it.
    let mut next = ControllerConfig::from_json(&text)
        .unwrap()
        .build(&model)
        .unwrap();
    next.adopt_state(&c).unwrap();
    assert_eq!(next.qp_fallbacks(), seen);
    next.reset();
    assert_eq!(next.qp_fallbacks(), 0);
}

// ---------------------------------------------------------------- parameter swaps

fn build(text: &str, model: &Model) -> ConfiguredController {
    ControllerConfig::from_json(text)
        .unwrap()
        .build(model)
        .unwrap()
}

/// Runs `text` on `model`'s stage for `n` samples of `r`; the controller and stage after.
fn warm_up(text: &str, model: &Model, r: &[f64]) -> (ConfiguredController, HammersteinPlant) {
    let mut c = build(text, model);
    let mut plant = plant_for(model);
    run(&mut c, &mut plant, r, model.input_range());
    (c, plant)
}

#[test]
fn adopting_the_state_of_the_same_configuration_continues_the_run() {
    for name in CONFIG_EXAMPLES {
        let model = model_for(name);
        let (amp, period) = if name.starts_with("pi") {
            (5.0, 400)
        } else {
            (2.5, 500)
        };
        let r = sine(1200, amp, period);
        let (old, plant) = warm_up(&example(name), &model, &r[..500]);
        let mut new = build(&example(name), &model);
        let a = new.adopt_state(&old).unwrap();
        assert!(a.is_complete(), "{name}: {a:?}");
        let (mut continued, mut p1, mut p2) = (old.clone(), plant.clone(), plant);
        let u_old = run(&mut continued, &mut p1, &r[500..], model.input_range());
        let u_new = run(&mut new, &mut p2, &r[500..], model.input_range());
        // The QP's first solve after the swap starts cold; its answer is the same
        // minimiser, up to rounding.
        let tol = if name.contains("constrained") {
            1e-12
        } else {
            0.0
        };
        for (k, (a, b)) in u_old.iter().zip(&u_new).enumerate() {
            assert!(
                (a - b).abs() <= tol * a.abs().max(1.0),
                "{name} sample {k}: {a} vs {b}"
            );
        }
    }
}

/// Drives `text` to steady state on a constant reference, then swaps to `next`: the
/// commands before and after the swap (and those of a controller started cold).
fn steady_swap(
    text: &str,
    next: &str,
    model: &Model,
    level: f64,
) -> (f64, Vec<f64>, f64, control::controller::Adoption) {
    let r = vec![level; 20_000];
    let (old, plant) = warm_up(text, model, &r);
    let mut probe = old.clone();
    let before = probe.step(&vec![level; 1 + probe.preview()], plant.measure());
    let mut new = build(next, model);
    let mut cold = new.clone();
    let cold_u = cold.step(&vec![level; 1 + cold.preview()], plant.measure());
    let adoption = new.adopt_state(&old).unwrap();
    let mut p = plant;
    let after = run(&mut new, &mut p, &r[..50], model.input_range());
    (before, after, cold_u, adoption)
}

#[test]
fn new_gains_at_steady_state_leave_the_command_where_it_was() {
    // At rest on a constant reference every law of both papers holds its command
    // (Δu = 0 for the MPC, e = 0 for the integrators): a swap that takes over the
    // state must too, whatever the new gains.
    let ming = ming_model();
    let yang = yang_model();
    let new_mpc = mpc(json!({"np": 10, "nc": 2, "q0": 3.0, "r0": 0.5,
        "integral": {"ki": 100.0}, "compensator": {"kind": "inverse_multiplicative"}}));
    let mut high_gain: Value = serde_json::from_str(&example("pi-hc-is-sp.json")).unwrap();
    high_gain["controller"]["kp"] = json!(0.4);
    high_gain["controller"]["ki"] = json!(800.0);
    let cases = [
        (
            "ff-mpc-i -> other MPC gains",
            example("ff-mpc-i.json"),
            new_mpc,
            &ming,
            2.5,
        ),
        (
            "ff-mpc-i constrained -> unconstrained",
            example("ff-mpc-i-constrained.json"),
            example("ff-mpc-i.json"),
            &ming,
            2.5,
        ),
        (
            "mpc-i -> mpc (integral folded)",
            example("mpc-i.json"),
            example("mpc.json"),
            &ming,
            3.0,
        ),
        (
            "pi-hc-is-sp -> other gains",
            example("pi-hc-is-sp.json"),
            high_gain.to_string(),
            &yang,
            10.0,
        ),
        (
            "pi-hc -> pi-hc-is (shaper added)",
            example("pi-hc.json"),
            example("pi-hc-is.json"),
            &yang,
            10.0,
        ),
        (
            "pi-hc-is-sp -> pi-hc (parts removed)",
            example("pi-hc-is-sp.json"),
            example("pi-hc.json"),
            &yang,
            10.0,
        ),
    ];
    for (what, from, to, model, level) in cases {
        let (before, after, cold, a) = steady_swap(&from, &to, model, level);
        for (k, u) in after.iter().enumerate() {
            assert!(
                (u - before).abs() <= 1e-9 * before.abs(),
                "{what}: sample {k}: {u} vs {before} ({a:?})"
            );
        }
        // Without the swap the new controller would start from rest: a bump.
        assert!(
            (cold - before).abs() > 0.05 * before.abs(),
            "{what}: {cold} vs {before}"
        );
    }
}

#[test]
fn a_pi_gain_change_mid_transient_is_a_bumpless_transfer() {
    // u(k) = u(k−1) + Kp_new (e(k) − e(k−1)) + Ki_new Ts e(k): no jump (Kp_new − Kp_old) e.
    let model = yang_model();
    let ts_s = 1.0 / 20_000.0;
    let r = vec![10.0; 30];
    let (old, plant) = warm_up(&example("pi.json"), &model, &r);
    let ConfiguredController::Pi(l) = &old else {
        unreachable!()
    };
    let (u_prev, e_prev) = (l.pi().last_output(), l.pi().last_error());
    assert!(e_prev.abs() > 1.0, "mid-transient: e = {e_prev}");
    let mut new = build(&pi(json!({"kp": 1.2, "ki": 3500.0})), &model);
    let a = new.adopt_state(&old).unwrap();
    assert_eq!(a.pi, Handover::Adopted);
    let y = plant.measure();
    let u = new.step(&[10.0], y);
    let e = 10.0 - y;
    let want = u_prev + 1.2 * (e - e_prev) + 3500.0 * ts_s * e;
    assert!((u - want).abs() <= 1e-12 * want.abs(), "{u} vs {want}");
}

#[test]
fn the_result_says_which_parts_started_from_rest() {
    let ming = ming_model();
    let yang = yang_model();
    let adopt = |from: &str, to: &str, model: &Model| {
        let (old, _) = warm_up(from, model, &sine(300, 2.0, 100));
        build(to, model).adopt_state(&old).unwrap()
    };
    use Handover::*;
    // Another loop kind: everything the new one has starts from rest.
    let pi_all = pi(json!({"compensator": {"kind": "inverse_multiplicative"},
        "shaper": {"mode": "explicit", "freq_hz": 180.0, "zeta": 0.05}, "smith_predictor": true}));
    let a = adopt(&example("ff-mpc-i.json"), &pi_all, &ming);
    assert_eq!(
        (a.pi, a.shaper, a.smith, a.compensator),
        (Reset, Reset, Reset, Reset)
    );
    assert_eq!(
        (a.mpc_command, a.mpc_model, a.integral),
        (Absent, Absent, Absent)
    );
    // Another compensator kind (here none): the PI output changes unit (V, µm).
    let a = adopt(&example("pi-hc.json"), &example("pi.json"), &yang);
    assert_eq!((a.pi, a.compensator), (Reset, Absent));
    // An integral added: it starts at 0, the MPC's state is taken over.
    let a = adopt(&example("mpc.json"), &example("mpc-i.json"), &ming);
    assert_eq!(
        (a.mpc_command, a.mpc_model, a.integral),
        (Adopted, Adopted, Reset)
    );
    // An integral removed: folded into u(k−1), so reported absent, not lost.
    let a = adopt(&example("mpc-i.json"), &example("mpc.json"), &ming);
    assert_eq!((a.mpc_command, a.integral), (Adopted, Absent));
    assert!(a.is_complete());
    // Another model of the same order: the model copy restarts.
    let other = model_with(|v| v["dynamics"]["b"][0] = json!(0.45));
    let (old, _) = warm_up(&example("mpc.json"), &ming, &sine(300, 2.0, 100));
    let a = build(&example("mpc.json"), &other)
        .adopt_state(&old)
        .unwrap();
    assert_eq!((a.mpc_command, a.mpc_model), (Adopted, Reset));
    // A shaper of another design: its delay line (13 samples against 7) is longer.
    let hc =
        serde_json::from_str::<Value>(&example("pi-hc.json")).unwrap()["controller"]["compensator"]
            .clone();
    let a = adopt(
        &example("pi-hc-is.json"),
        &pi(json!({"kp": 1.2, "ki": 3500.0, "compensator": hc,
                   "shaper": {"mode": "explicit", "freq_hz": 900.0, "zeta": 0.05}})),
        &yang,
    );
    assert_eq!((a.shaper, a.compensator), (Partial, Adopted));
    // A direct inverse with other thresholds restarts its operators; the FF of eq 6
    // restarts on its loading curve.
    let a = adopt(
        &example("pi-hc.json"),
        &pi(json!({"compensator": direct_inverse(json!([0.0, 1.0, 2.0]))})),
        &yang,
    );
    assert_eq!((a.pi, a.compensator), (Adopted, Reset));
    let coarse = model_with(|v| {
        v["hysteresis"] =
            json!({"kind": "prandtl_ishlinskii", "thresholds": [0.0, 1.0], "weights": [0.8, 0.2]})
    });
    let (old, _) = warm_up(&example("ff.json"), &ming, &sine(300, 2.0, 100));
    let a = build(&example("ff.json"), &coarse)
        .adopt_state(&old)
        .unwrap();
    assert_eq!(a.compensator, Partial);
}

#[test]
fn a_controller_for_another_sample_rate_refuses_the_state() {
    let fast = model_with(|v| v["sample_rate_hz"] = json!(10_000.0));
    let (old, _) = warm_up(&example("mpc.json"), &ming_model(), &sine(100, 2.0, 50));
    let e = build(&example("mpc.json"), &fast)
        .adopt_state(&old)
        .unwrap_err();
    assert_eq!(
        e.to_string(),
        "field `ts_s`: 0.0001 is not allowed (allowed: the running controller's ts_s = 0.0002)"
    );
    assert!(build(&pi(json!({})), &fast).adopt_state(&old).is_err());
}

#[test]
fn a_longer_shaper_line_takes_the_known_past_and_holds_the_oldest() {
    // 001's mode (7-sample line at 20 kHz) handing over to a 900 Hz design (13 samples).
    let ts_s = 1.0 / 20_000.0;
    let short = ZvShaperDesign::from_mode(1878.4, 0.0426).unwrap();
    let long = ZvShaperDesign::from_mode(900.0, 0.05).unwrap();
    let mut old = ZvShaper::new(short, ts_s, DelayMode::Interpolate).unwrap();
    let u: Vec<f64> = (0..40)
        .map(|k| (k as f64 * 0.37).sin() + 0.1 * k as f64)
        .collect();
    for &x in &u {
        old.apply(x);
    }
    let mut new = ZvShaper::new(long, ts_s, DelayMode::Interpolate).unwrap();
    let h = new.impulse_response();
    assert_eq!((old.impulse_response().len(), h.len()), (7, 13));
    assert!(!new.adopt_history(&old));
    // u(k−j) for j ≤ 7 is known; older samples are taken as u(k−7).
    let past = |j: usize| u[u.len() - j.min(7)];
    let x = 2.0;
    let want: f64 = h[0] * x + (1..h.len()).map(|j| h[j] * past(j)).sum::<f64>();
    let got = new.apply(x);
    assert!((got - want).abs() <= 1e-14 * want.abs(), "{got} vs {want}");
    // The other way round the whole (shorter) line is known, and the output exact.
    let mut back = ZvShaper::new(short, ts_s, DelayMode::Interpolate).unwrap();
    assert!(back.adopt_history(&new));
    let h = back.impulse_response();
    let mut all = u.clone();
    all.push(x);
    let want: f64 = h[0] * 3.0 + (1..h.len()).map(|j| h[j] * all[all.len() - j]).sum::<f64>();
    assert!((back.apply(3.0) - want).abs() <= 1e-14 * want.abs());
}

#[test]
fn the_feedforward_keeps_its_operators_under_new_weights() {
    // Operator outputs depend on the thresholds and the input history alone: with new
    // weights the adopted FF's H[u](k−1) is the new P-I evaluated on the same history.
    use control::hysteresis::PrandtlIshlinskii;
    let table1 = PrandtlIshlinskii::ming2018_table1();
    let reweighted = PrandtlIshlinskii::new(
        table1.thresholds().to_vec(),
        table1.weights().iter().map(|q| 0.9 * q).collect(),
    )
    .unwrap();
    let mut old = InverseMultiplicativeFf::new(table1.clone()).unwrap();
    let mut u = Vec::new();
    for k in 0..500 {
        u.push(old.apply(3.0 + 2.0 * (k as f64 * 0.03).sin()));
    }
    let mut new = InverseMultiplicativeFf::new(reweighted.clone()).unwrap();
    assert!(new.adopt_state(&old));
    let want = *reweighted.evaluate(&u).last().unwrap();
    assert!((new.model_output() - want).abs() <= 1e-13 * want.abs());
    // Other thresholds: the initial loading curve at u(k−1), H = Σ q_i max(u − r_i, 0).
    let coarse = PrandtlIshlinskii::new(vec![0.0, 1.0, 2.5], vec![0.7, 0.2, 0.1]).unwrap();
    let mut new = InverseMultiplicativeFf::new(coarse).unwrap();
    assert!(!new.adopt_state(&old));
    let last = *u.last().unwrap();
    let want = 0.7 * last + 0.2 * (last - 1.0).max(0.0) + 0.1 * (last - 2.5).max(0.0);
    assert!((new.model_output() - want).abs() <= 1e-13 * want.abs());
}
