//! Tests: the `piezolab.model/1` reader, writer and simulator, against hand-computed
//! responses, the JSON Schema in docs/, and fuzzed input.

use control::hysteresis::ModifiedPrandtlIshlinskii;
use control::model::{MODEL_FORMAT, Model, ModelError, ModelFile};
use proptest::prelude::*;

/// The example of docs/model-format.md.
const EXAMPLE: &str = r#"{"format": "piezolab.model/1", "sample_rate_hz": 5000.0,
 "input": {"unit": "V", "min": 0.0, "max": 10.0}, "output": {"unit": "um"},
 "hysteresis": {"kind": "prandtl_ishlinskii", "thresholds": [0.0, 0.5], "weights": [0.8353, 0.1803]},
 "dynamics": {"kind": "discrete_state_space", "a": [[0.5]], "b": [0.5], "c": [1.0], "d": 0.0},
 "extensions": []}"#;

const SCHEMA: &str = include_str!("../../../docs/model.schema.json");

fn input() -> Vec<f64> {
    (0..400)
        .map(|k| 4.0 * (k as f64 * 0.05).sin() + 5.0 + 0.5 * (k as f64 * 0.31).cos())
        .collect()
}

/// 000 eqs 1-3 and a first-order lag, written out by hand.
fn example_by_hand(u: &[f64]) -> Vec<f64> {
    let (r, q) = ([0.0, 0.5], [0.8353, 0.1803]);
    let mut w_op = [0.0f64; 2];
    let mut x = 0.0;
    let mut y = Vec::new();
    for &uk in u {
        let mut w = 0.0;
        for i in 0..2 {
            w_op[i] = (uk - r[i]).max(uk.min(w_op[i]));
            w += q[i] * w_op[i];
        }
        y.push(x);
        x = 0.5 * x + 0.5 * w;
    }
    y
}

fn with(key_path: &[&str], value: serde_json::Value) -> String {
    let mut v: serde_json::Value = serde_json::from_str(EXAMPLE).unwrap();
    let mut at = &mut v;
    for k in &key_path[..key_path.len() - 1] {
        at = at.get_mut(*k).unwrap();
    }
    at[key_path[key_path.len() - 1]] = value;
    v.to_string()
}

#[test]
fn the_documented_example_simulates_as_computed_by_hand() {
    let m = Model::from_json(EXAMPLE).unwrap();
    assert_eq!(m.sample_rate_hz(), 5000.0);
    assert_eq!(m.input_range(), (0.0, 10.0));
    let u = input();
    let y = m.simulate(&u).unwrap();
    for (a, b) in y.iter().zip(example_by_hand(&u)) {
        assert!((a - b).abs() <= 1e-14, "{a} vs {b}");
    }
}

#[test]
fn written_and_read_back_gives_the_same_file_and_bits() {
    let m = Model::from_json(EXAMPLE).unwrap();
    let text = m.to_json();
    let back = Model::from_json(&text).unwrap();
    assert_eq!(back.file(), m.file());
    let u = input();
    let (y1, y2) = (m.simulate(&u).unwrap(), back.simulate(&u).unwrap());
    assert!(y1.iter().zip(&y2).all(|(a, b)| a.to_bits() == b.to_bits()));
}

#[test]
fn a_transfer_function_is_discretised_by_zoh() {
    // P(s) = 1 / (tau s + 1): ZOH gives y(k) = 1 - exp(-k ts / tau) for a unit step
    // from rest (y(0) = 0: strictly proper).
    let tau = 2e-3;
    let text = r#"{"format": "piezolab.model/1", "sample_rate_hz": 5000.0,
        "input": {"unit": "V", "min": -1.0, "max": 1.0}, "output": {"unit": "um"},
        "hysteresis": null,
        "dynamics": {"kind": "continuous_transfer_function", "num": [1.0], "den": [0.002, 1.0]}}"#;
    let m = Model::from_json(text).unwrap();
    let y = m.simulate(&[1.0; 50]).unwrap();
    for (k, yk) in y.iter().enumerate() {
        let exact = 1.0 - (-(k as f64) * 2e-4 / tau).exp();
        assert!((yk - exact).abs() <= 1e-12, "k = {k}: {yk} vs {exact}");
    }
}

#[test]
fn the_modified_pi_kind_is_the_forward_map_of_001_eq3() {
    let text = with(
        &["hysteresis"],
        serde_json::json!({"kind": "modified_prandtl_ishlinskii", "cubic": 0.01, "linear": 0.2,
                           "thresholds": [0.0, 1.0, 2.0], "weights": [0.5, 0.2, 0.1]}),
    );
    let m = Model::from_json(&text).unwrap();
    let mpi = ModifiedPrandtlIshlinskii::new(0.01, 0.2, vec![0.0, 1.0, 2.0], vec![0.5, 0.2, 0.1])
        .unwrap();
    let u = input();
    let w = mpi.evaluate(&u);
    let y_expect = m.dynamics().dlsim(&w);
    assert_eq!(m.simulate(&u).unwrap(), y_expect);
}

#[test]
fn input_delay_shifts_the_dynamics_input() {
    let text = with(
        &["extensions"],
        serde_json::json!([{"kind": "input_delay", "samples": 3}]),
    );
    let delayed = Model::from_json(&text).unwrap();
    assert_eq!(delayed.input_delay_samples(), 3);
    let plain = Model::from_json(EXAMPLE).unwrap();
    let u = input();
    let (yd, y) = (delayed.simulate(&u).unwrap(), plain.simulate(&u).unwrap());
    // The first-order lag of the example has y(0) = 0; three samples later it starts.
    assert!(yd[..4].iter().all(|&v| v == 0.0));
    for k in 3..u.len() {
        assert!((yd[k] - y[k - 3]).abs() <= 1e-15, "{k}");
    }
}

fn error_of(text: &str) -> String {
    Model::from_json(text).unwrap_err().to_string()
}

#[test]
fn bad_files_name_the_field() {
    let cases: Vec<(String, &str)> = vec![
        (
            with(&["colour"], serde_json::json!("red")),
            "unknown field `colour`",
        ),
        (
            with(&["format"], serde_json::json!("piezolab.model/2")),
            "field `format`",
        ),
        (
            with(&["sample_rate_hz"], serde_json::json!(0.0)),
            "field `sample_rate_hz`: 0",
        ),
        (
            with(&["input", "max"], serde_json::json!(-1.0)),
            "field `input.max`: -1",
        ),
        (
            with(&["input", "volts"], serde_json::json!(1)),
            "at `input.volts`",
        ),
        (
            with(&["hysteresis", "kind"], serde_json::json!("preisach")),
            "unknown variant `preisach`",
        ),
        (
            with(&["hysteresis", "weights"], serde_json::json!([1.0, "x"])),
            "at `hysteresis` (line 1, column 213): invalid type: string \"x\"",
        ),
        (
            with(&["hysteresis", "thresholds"], serde_json::json!([0.5, 0.0])),
            "in `hysteresis`: field `thresholds`",
        ),
        (
            with(&["dynamics", "a"], serde_json::json!([[0.5, 0.1]])),
            "in `dynamics`: field `a`",
        ),
        (
            with(&["dynamics", "c"], serde_json::json!([1.0, 2.0])),
            "in `dynamics`: field `c`",
        ),
        (
            with(
                &["dynamics"],
                serde_json::json!({"kind": "continuous_transfer_function", "num": [1.0, 0.0, 0.0], "den": [1.0, 1.0]}),
            ),
            "in `dynamics`: field `num`",
        ),
        (
            with(
                &["dynamics"],
                serde_json::json!({"kind": "continuous_transfer_function", "num": [1.0], "den": [0.0]}),
            ),
            "field `den`",
        ),
        (
            with(
                &["extensions"],
                serde_json::json!([{"kind": "thermal", "tau_s": 1.0}]),
            ),
            "unknown variant `thermal`",
        ),
        (
            with(
                &["extensions"],
                serde_json::json!([{"kind": "input_delay", "samples": 20001}]),
            ),
            "field `extensions[0].samples`",
        ),
        ("{".to_string(), "line 1"),
        ("".to_string(), "model file"),
    ];
    for (text, expect) in cases {
        let e = error_of(&text);
        assert!(
            e.contains(expect),
            "expected `{expect}` in: {e}\nfor: {text}"
        );
    }
    assert!(
        error_of(&with(
            &["hysteresis", "kind"],
            serde_json::json!("preisach")
        ))
        .contains("expected `prandtl_ishlinskii` or `modified_prandtl_ishlinskii`")
    );
    // A missing required field names itself.
    let mut v: serde_json::Value = serde_json::from_str(EXAMPLE).unwrap();
    v.as_object_mut().unwrap().remove("dynamics");
    assert!(error_of(&v.to_string()).contains("missing field `dynamics`"));
}

#[test]
fn simulate_refuses_non_finite_input() {
    let m = Model::from_json(EXAMPLE).unwrap();
    assert_eq!(
        m.simulate(&[1.0, f64::NAN]).unwrap_err(),
        ModelError::InputNotFinite { index: 1 }
    );
}

fn schema() -> jsonschema::Validator {
    jsonschema::validator_for(&serde_json::from_str(SCHEMA).unwrap()).unwrap()
}

#[test]
fn the_schema_and_the_reader_agree() {
    let v = schema();
    let good = [
        EXAMPLE.to_string(),
        with(&["hysteresis"], serde_json::Value::Null),
        with(
            &["extensions"],
            serde_json::json!([{"kind": "input_delay", "samples": 2}]),
        ),
        with(
            &["dynamics"],
            serde_json::json!({"kind": "continuous_transfer_function", "num": [1.0], "den": [1e-3, 1.0]}),
        ),
    ];
    for text in &good {
        let json: serde_json::Value = serde_json::from_str(text).unwrap();
        assert!(v.is_valid(&json), "schema refuses {text}");
        Model::from_json(text).unwrap();
    }
    let bad = [
        with(&["colour"], serde_json::json!("red")),
        with(&["format"], serde_json::json!("piezolab.model/2")),
        with(&["sample_rate_hz"], serde_json::json!(-5.0)),
        with(&["hysteresis", "kind"], serde_json::json!("preisach")),
        with(
            &["hysteresis", "thresholds"],
            serde_json::json!([-1.0, 0.5]),
        ),
        with(&["dynamics", "kind"], serde_json::json!("zpk")),
        with(&["extensions"], serde_json::json!([{"kind": "creep"}])),
        with(
            &["output"],
            serde_json::json!({"unit": "um", "offset": 1.0}),
        ),
    ];
    for text in &bad {
        let json: serde_json::Value = serde_json::from_str(text).unwrap();
        assert!(!v.is_valid(&json), "schema accepts {text}");
        assert!(Model::from_json(text).is_err(), "reader accepts {text}");
    }
}

#[test]
fn the_format_tag_is_the_documented_one() {
    assert_eq!(MODEL_FORMAT, "piezolab.model/1");
    let f = ModelFile::from_json(EXAMPLE).unwrap();
    assert_eq!(f.format, MODEL_FORMAT);
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(2000))]

    /// Any text: an error or a model, never a panic.
    #[test]
    fn arbitrary_text_never_panics(text in ".{0,300}") {
        let _ = Model::from_json(&text);
    }

    /// The example with one byte replaced or removed: never a panic, and whatever
    /// parses simulates.
    #[test]
    fn mutated_example_never_panics(pos in 0usize..EXAMPLE.len(), byte in 0u8..128, remove in any::<bool>()) {
        let mut bytes = EXAMPLE.as_bytes().to_vec();
        if remove { bytes.remove(pos); } else { bytes[pos] = byte; }
        if let Ok(text) = String::from_utf8(bytes)
            && let Ok(m) = Model::from_json(&text)
        {
            let _ = m.simulate(&[0.0, 1.0, 2.0]);
        }
    }
}

#[test]
fn output_offset_adds_a_constant() {
    let text = with(
        &["extensions"],
        serde_json::json!([{"kind": "output_offset", "value": 1.5}, {"kind": "output_offset", "value": -0.25}]),
    );
    let m = Model::from_json(&text).unwrap();
    assert_eq!(m.output_offset(), 1.25);
    let plain = Model::from_json(EXAMPLE).unwrap();
    let u = input();
    for (a, b) in m
        .simulate(&u)
        .unwrap()
        .iter()
        .zip(plain.simulate(&u).unwrap())
    {
        assert_eq!(*a, b + 1.25);
    }
    let v = schema();
    assert!(v.is_valid(&serde_json::from_str(&text).unwrap()));
}

/// One entry of each extension kind, valid for the example (5 kHz, input 0..10 V).
fn every_kind() -> serde_json::Value {
    serde_json::json!([
        {"kind": "input_delay", "samples": 2},
        {"kind": "output_offset", "value": -0.5},
        {"kind": "creep", "tau_s": 2.0, "gain": 0.05},
        {"kind": "unmodeled_resonance", "freq_hz": 1200.0, "zeta": 0.02, "gain": 0.1},
        {"kind": "input_saturation", "min": 0.5, "max": 9.5},
        {"kind": "slew_rate_limit", "v_per_s": 5000.0},
        {"kind": "sensor_drift", "um_per_s": 0.01, "initial_um": 0.2},
        {"kind": "sensor_drift", "um_per_s": -0.002},
        {"kind": "sensor_noise", "rms": 0.01, "seed": 18446744073709551615u64},
        {"kind": "gain_error", "factor": 1.02},
        {"kind": "initial_hysteresis_state", "rest_v": 2.5},
        {"kind": "structural_mode", "freq_hz": 900.0, "zeta": 0.05, "zero_freq_hz": 700.0, "zero_zeta": -0.1},
        {"kind": "output_asymmetry", "centre": 1.0, "quadratic": 0.01, "cubic": -0.001},
        {"kind": "log_creep", "tau_min_s": 0.01, "tau_max_s": 100.0, "gains": [0.01, 0.02, 0.0, 0.01, 0.005]},
        {"kind": "sensor_nonlinearity", "centre": 3.0, "quadratic": -0.01, "cubic": 0.001},
        {"kind": "cross_coupling", "channel": 1, "num": [0.02, 1.0], "den": [0.001, 1.0]},
        {"kind": "cross_coupling_state_space", "channel": 2, "a": [[0.5, 0.1], [0.0, 0.25]], "b": [1.0, 0.0], "c": [0.0, 0.2], "d": 0.0}
    ])
}

#[test]
fn the_schema_and_the_reader_agree_on_every_extension() {
    let v = schema();
    let text = with(&["extensions"], every_kind());
    assert!(v.is_valid(&serde_json::from_str(&text).unwrap()));
    let m = Model::from_json(&text).unwrap();
    let x = m.extensions();
    assert_eq!(x.input_delay, 2);
    assert_eq!(x.saturation, Some((0.5, 9.5)));
    assert_eq!(x.slew_v_per_s, Some(5000.0));
    assert_eq!(x.creep.len(), 1);
    assert_eq!(x.resonances.len(), 1);
    assert_eq!(x.noise.unwrap().seed, u64::MAX);
    assert_eq!(x.rest_v, Some(2.5));
    assert_eq!(x.structural_modes.len(), 1);
    assert_eq!(x.output_asymmetry.unwrap().centre, 1.0);
    assert_eq!(x.log_creep.as_ref().unwrap().terms()[4].tau_s, 100.0);
    assert_eq!(x.sensor_nonlinearity.unwrap().quadratic, -0.01);
    assert_eq!(x.cross_couplings[0].channel, 1);
    let d = x.drift.unwrap();
    assert_eq!((d.um_per_s, d.initial_um), (0.01 - 0.002, 0.2));
    // Written and read back: the same file, and the same simulation to the bit.
    let back = Model::from_json(&m.to_json()).unwrap();
    assert_eq!(back.file(), m.file());
    let u = input();
    assert_eq!(back.simulate(&u).unwrap(), m.simulate(&u).unwrap());
    // Out of the ranges the schema can state: both refuse.
    let bad = [
        serde_json::json!({"kind": "creep", "tau_s": 0.004, "gain": 0.1}),
        serde_json::json!({"kind": "creep", "tau_s": 1001.0, "gain": 0.1}),
        serde_json::json!({"kind": "creep", "tau_s": 1.0}),
        serde_json::json!({"kind": "unmodeled_resonance", "freq_hz": 0.0, "zeta": 0.1, "gain": 1.0}),
        serde_json::json!({"kind": "unmodeled_resonance", "freq_hz": 100.0, "zeta": 1.0, "gain": 1.0}),
        serde_json::json!({"kind": "unmodeled_resonance", "freq_hz": 100.0, "zeta": 0.0, "gain": 1.0}),
        serde_json::json!({"kind": "slew_rate_limit", "v_per_s": 0.0}),
        serde_json::json!({"kind": "sensor_noise", "rms": -0.1, "seed": 1}),
        serde_json::json!({"kind": "sensor_noise", "rms": 0.1}),
        serde_json::json!({"kind": "sensor_noise", "rms": 0.1, "seed": -1}),
        serde_json::json!({"kind": "gain_error", "factor": 0.0}),
        serde_json::json!({"kind": "sensor_drift", "initial_um": 1.0}),
        serde_json::json!({"kind": "input_saturation", "min": 1.0}),
        serde_json::json!({"kind": "gain_error", "factor": 1.0, "offset": 1.0}),
        serde_json::json!({"kind": "initial_hysteresis_state"}),
        serde_json::json!({"kind": "initial_hysteresis_state", "rest_v": "5"}),
        serde_json::json!({"kind": "structural_mode", "freq_hz": 900.0, "zeta": 0.05, "zero_freq_hz": 700.0, "zero_zeta": -1.0}),
        serde_json::json!({"kind": "structural_mode", "freq_hz": 900.0, "zeta": 1.0, "zero_freq_hz": 700.0, "zero_zeta": 0.1}),
        serde_json::json!({"kind": "structural_mode", "freq_hz": 900.0, "zeta": 0.05, "zero_freq_hz": 0.0, "zero_zeta": 0.1}),
        serde_json::json!({"kind": "structural_mode", "freq_hz": 900.0, "zeta": 0.05, "zero_freq_hz": 700.0}),
        serde_json::json!({"kind": "output_asymmetry", "centre": 1.0, "quadratic": 0.01}),
        serde_json::json!({"kind": "log_creep", "tau_min_s": 0.001, "tau_max_s": 1.0, "gains": [0.1, 0.1]}),
        serde_json::json!({"kind": "log_creep", "tau_min_s": 0.01, "tau_max_s": 1001.0, "gains": [0.1, 0.1]}),
        serde_json::json!({"kind": "log_creep", "tau_min_s": 0.01, "tau_max_s": 1.0, "gains": []}),
        serde_json::json!({"kind": "log_creep", "tau_min_s": 0.01, "tau_max_s": 1.0, "gains": [0.1, -0.1]}),
        serde_json::json!({"kind": "log_creep", "tau_min_s": 0.01, "tau_max_s": 1.0, "gains": vec![0.1; 25]}),
        serde_json::json!({"kind": "sensor_nonlinearity", "centre": 3.0, "cubic": 0.001}),
        serde_json::json!({"kind": "cross_coupling", "channel": 0, "num": [1.0], "den": [1.0, 1.0]}),
        serde_json::json!({"kind": "cross_coupling", "channel": 1, "num": [], "den": [1.0, 1.0]}),
        serde_json::json!({"kind": "cross_coupling", "channel": 1, "den": [1.0, 1.0]}),
        serde_json::json!({"kind": "cross_coupling_state_space", "channel": 0, "a": [[0.5]], "b": [1.0], "c": [1.0], "d": 0.0}),
        serde_json::json!({"kind": "cross_coupling_state_space", "channel": 1, "a": [[0.5]], "b": [1.0], "c": [1.0]}),
        serde_json::json!({"kind": "cross_coupling_state_space", "channel": 1, "a": [], "b": [1.0], "c": [1.0], "d": 0.0}),
    ];
    for e in bad {
        let text = with(&["extensions"], serde_json::json!([e]));
        assert!(
            !v.is_valid(&serde_json::from_str(&text).unwrap()),
            "schema accepts {e}"
        );
        assert!(Model::from_json(&text).is_err(), "reader accepts {e}");
    }
    // Ranges that depend on other fields only the reader checks (documented).
    for (e, field) in [
        (
            serde_json::json!({"kind": "unmodeled_resonance", "freq_hz": 2500.0, "zeta": 0.1, "gain": 1.0}),
            "extensions[0].freq_hz",
        ),
        (
            serde_json::json!({"kind": "input_saturation", "min": -1.0, "max": 5.0}),
            "extensions[0].min",
        ),
        (
            serde_json::json!({"kind": "input_saturation", "min": 5.0, "max": 4.0}),
            "extensions[0].max",
        ),
        (
            serde_json::json!({"kind": "initial_hysteresis_state", "rest_v": -0.5}),
            "extensions[0].rest_v",
        ),
        (
            serde_json::json!({"kind": "structural_mode", "freq_hz": 900.0, "zeta": 0.05, "zero_freq_hz": 2600.0, "zero_zeta": 0.1}),
            "extensions[0].zero_freq_hz",
        ),
        (
            serde_json::json!({"kind": "log_creep", "tau_min_s": 1.0, "tau_max_s": 0.5, "gains": [0.1, 0.1]}),
            "extensions[0].tau_max_s",
        ),
    ] {
        let text = with(&["extensions"], serde_json::json!([e]));
        assert!(v.is_valid(&serde_json::from_str(&text).unwrap()));
        assert!(error_of(&text).contains(&format!("field `{field}`")), "{e}");
    }
}
