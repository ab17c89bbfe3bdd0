//! `piezolab identify` and `piezolab bode` run as processes on the real recording.

use control::model::Model;
use std::path::PathBuf;
use std::process::Command;

const REC: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/tests/data/real-piezo-5khz/recording.csv"
);

fn piezolab(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_piezolab"))
        .args(args)
        .output()
        .expect("the piezolab binary runs")
}

fn tmp(name: &str) -> PathBuf {
    let dir = tempfile::tempdir().unwrap().keep();
    dir.join(name)
}

#[test]
fn identify_hysteresis_writes_a_model_that_predicts_the_held_out_cycles() {
    let out = tmp("pi.json");
    let o = piezolab(&[
        "identify",
        "hysteresis",
        "--recording",
        REC,
        "--fit-from-s",
        "3.2572",
        "--fit-to-s",
        "6.2572",
        "--output-offset",
        "fit",
        "--out-model",
        out.to_str().unwrap(),
    ]);
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(stdout.contains("validation on t = 6.2572"), "{stdout}");
    let model = Model::from_json(&std::fs::read_to_string(&out).unwrap()).unwrap();
    assert_eq!(model.sample_rate_hz().round(), 5000.0);
    assert_eq!(model.input_range(), (-150.0, 150.0));
    assert!(model.output_offset() != 0.0);
    // The Bode plot of the model with the recording's H1 beside it.
    let svg = tmp("bode.svg");
    let o = piezolab(&[
        "bode",
        "--model",
        out.to_str().unwrap(),
        "--recording",
        REC,
        "--out",
        svg.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let text = std::fs::read_to_string(&svg).unwrap();
    assert!(text.starts_with("<svg") && text.contains("<polyline"));
}

#[test]
fn identify_inverse_writes_a_compensator() {
    let out = tmp("inv.json");
    let o = piezolab(&[
        "identify",
        "inverse",
        "--recording",
        REC,
        "--fit-from-s",
        "3.2572",
        "--fit-to-s",
        "6.2572",
        "--output-offset",
        "0",
        "--out-model",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let model = Model::from_json(&std::fs::read_to_string(&out).unwrap()).unwrap();
    assert_eq!(model.file().input.unit, "um");
    assert_eq!(model.file().output.unit, "V");
}

#[test]
fn bad_options_name_the_option_and_the_range() {
    let out = tmp("x.json");
    let o = piezolab(&[
        "identify",
        "hysteresis",
        "--recording",
        REC,
        "--operators",
        "0",
        "--out-model",
        out.to_str().unwrap(),
    ]);
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("`--operators`: 0 is not allowed (allowed: 1..=200)"),
        "{err}"
    );
    assert!(!out.exists(), "a failed fit writes no model");
    let o = piezolab(&[
        "identify",
        "hysteresis",
        "--recording",
        "/nonexistent.csv",
        "--out-model",
        "x.json",
    ]);
    assert!(String::from_utf8_lossy(&o.stderr).contains("/nonexistent.csv"));
    let o = piezolab(&[
        "identify",
        "hysteresis",
        "--recording",
        REC,
        "--input",
        "volts",
        "--out-model",
        out.to_str().unwrap(),
    ]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && err.contains("volts"), "{err}");
}

/// The model that `identify` wrote, read back by `simulate`, gives the y that the model
/// computes in-process, to 1e-12; the output file is `t, u, y`.
#[test]
fn simulate_round_trips_an_identified_model() {
    let model_path = tmp("sim.json");
    let o = piezolab(&[
        "identify",
        "hysteresis",
        "--recording",
        REC,
        "--fit-from-s",
        "3.2572",
        "--fit-to-s",
        "6.2572",
        "--output-offset",
        "fit",
        "--out-model",
        model_path.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let out = tmp("sim.csv");
    let o = piezolab(&[
        "simulate",
        "--model",
        model_path.to_str().unwrap(),
        "--input",
        REC,
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let rec = server::recording::read_recording(
        &out,
        &server::recording::Mapping::time_column("t", "u", "y"),
    )
    .unwrap();
    let input = server::recording::read_recording(
        REC,
        &server::recording::Mapping::time_column("t", "u", "y"),
    )
    .unwrap();
    assert_eq!(rec.len(), input.len());
    assert_eq!(rec.values("u").unwrap(), input.values("u").unwrap());
    let model = Model::from_json(&std::fs::read_to_string(&model_path).unwrap()).unwrap();
    let expect = model.simulate(input.values("u").unwrap()).unwrap();
    for (a, b) in rec.values("y").unwrap().iter().zip(&expect) {
        assert!((a - b).abs() <= 1e-12 * (1.0 + b.abs()), "{a} vs {b}");
    }
    let header = std::fs::read_to_string(&out).unwrap();
    assert!(header.starts_with("t,u,y\n"), "{}", &header[..20]);
}
