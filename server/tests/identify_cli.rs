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

/// Issue 15: a window that starts mid-motion has no sample that reads the sensor
/// offset. The default (`auto`) must see that and fit the offset, as `fit` does, instead
/// of taking the first samples' mean (which gave 25 % RMSE); a fit that does not
/// describe the recording is warned about loudly.
#[test]
fn identify_hysteresis_defaults_fit_the_offset_of_a_window_that_does_not_start_at_rest() {
    let fit_line = |stdout: &str| -> f64 {
        let line = stdout
            .lines()
            .find(|l| l.starts_with("fit on"))
            .expect("a fit line");
        let rmse = line.split("RMSE ").nth(1).expect("an RMSE");
        rmse.split(' ').next().unwrap().parse().expect("a number")
    };
    let run = |extra: &[&str]| {
        let out = tmp("pi.json");
        let mut args = vec![
            "identify",
            "hysteresis",
            "--recording",
            REC,
            "--fit-from-s",
            "3.2572",
            "--fit-to-s",
            "6.2572",
            "--out-model",
        ];
        args.push(out.to_str().unwrap());
        args.extend_from_slice(extra);
        let o = piezolab(&args);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let model = Model::from_json(&std::fs::read_to_string(&out).unwrap()).unwrap();
        (
            String::from_utf8_lossy(&o.stdout).into_owned(),
            String::from_utf8_lossy(&o.stderr).into_owned(),
            model,
        )
    };
    let (default_out, default_err, default_model) = run(&[]);
    let (fit_out, _, fit_model) = run(&["--output-offset", "fit"]);
    assert!(
        default_out.contains("the window does not start at rest"),
        "{default_out}"
    );
    // The same fit as `fit`, to the printed digits, and a model that describes the data.
    assert_eq!(fit_line(&default_out), fit_line(&fit_out));
    assert!(fit_line(&default_out) < 3.0, "{default_out}");
    assert_eq!(default_model.output_offset(), fit_model.output_offset());
    assert!(!default_err.contains("WARNING"), "{default_err}");
    // A wrong offset given by hand: the fit is poor, and it says so.
    let (_, err, _) = run(&["--output-offset", "40"]);
    assert!(err.contains("WARNING: RMSE"), "{err}");
    assert!(err.contains("does not describe this recording"), "{err}");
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

/// `identify dynamics` on a simulated sweep of 000's repaired plant: the model file's
/// frequency response matches the plant's.
#[test]
fn identify_dynamics_from_a_sweep_recording() {
    use control::reference::{Reference, Sweep, SweepLaw};
    use server::recording::{Column, Recording, csv};
    let g = control::plants::ming2018_repaired();
    let ts = g.ts_s();
    let s = Sweep::new(1.0, 500.0, 40.0, 0.2, 0.0, SweepLaw::Logarithmic).unwrap();
    let u = Reference::Sweep(s).samples(ts, (40.0 / ts) as usize + 16384);
    let y = g.dlsim(&u);
    let rec = Recording::new(
        1.0 / ts,
        0.0,
        vec![Column::new("u", "V", u), Column::new("y", "V", y)],
    )
    .unwrap();
    let path = tmp("sweep.csv");
    csv::write_file(&rec, &path, Some("t")).unwrap();
    let out = tmp("dyn.json");
    let o = piezolab(&[
        "identify",
        "dynamics",
        "--recording",
        path.to_str().unwrap(),
        "--output-unit",
        "V",
        "--segment",
        "16384",
        "--fmin-hz",
        "1",
        "--fmax-hz",
        "500",
        "--min-coherence",
        "0.5",
        "--out-model",
        out.to_str().unwrap(),
    ]);
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(stdout.contains("fit % (NRMSE"), "{stdout}");
    let model = Model::from_json(&std::fs::read_to_string(&out).unwrap()).unwrap();
    assert_eq!(model.dynamics().order(), 6);
    // The fit may describe part of the plant's lag as a one-sample input delay in front
    // of a strictly proper 6th-order model; compare with the delay included.
    let d = model.input_delay_samples() as f64;
    assert!(d <= 1.0, "{stdout}");
    for k in 0..100 {
        let f = 2.0 * (250.0f64).powf(k as f64 / 99.0);
        let delay = nalgebra::Complex::from_polar(1.0, -2.0 * std::f64::consts::PI * f * ts * d);
        let (a, b) = (
            model.dynamics().freq_response(f) * delay,
            g.freq_response(f),
        );
        let db = 20.0 * (a.norm() / b.norm()).log10();
        let deg = (a / b).arg().to_degrees();
        assert!(
            db.abs() < 0.5 && deg.abs() < 3.0,
            "{f} Hz: {db} dB, {deg} deg"
        );
    }
}

/// `piezolab diagnose` on the real recording with a P-I fitted on its sine cycles:
/// a report in `piezolab.diagnosis/1` form with ranked findings, and an augmented
/// model file that reads back; a model at another rate is refused with the reason.
#[test]
fn diagnose_writes_a_report_and_the_augmented_model() {
    let model = tmp("diag-pi.json");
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
        model.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let (report, out) = (tmp("diag-report.json"), tmp("diag-model.json"));
    let o = piezolab(&[
        "diagnose",
        "--model",
        model.to_str().unwrap(),
        "--recording",
        REC,
        "--report",
        report.to_str().unwrap(),
        "--out-model",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let r: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&report).unwrap()).unwrap();
    assert_eq!(r["format"], "piezolab.diagnosis/1");
    let schema: serde_json::Value = serde_json::from_str(include_str!(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../docs/diagnosis.schema.json"
    )))
    .unwrap();
    let validator = jsonschema::validator_for(&schema).unwrap();
    let errors: Vec<String> = validator.iter_errors(&r).map(|e| e.to_string()).collect();
    assert!(errors.is_empty(), "{errors:?}");
    let findings = r["findings"].as_array().unwrap();
    assert_eq!(r["mismatch"], !findings.is_empty());
    for f in findings {
        let (before, after) = (
            f["rmse_before_um"].as_f64().unwrap(),
            f["rmse_after_um"].as_f64().unwrap(),
        );
        if f["effect"] == "unexplained" {
            assert_eq!(before, after);
            assert!(f["extension"].is_null());
        } else {
            assert!(after < before, "{f}");
        }
        assert!(!f["explanation"].as_str().unwrap().is_empty());
    }
    Model::from_json(&std::fs::read_to_string(&out).unwrap()).unwrap();
    // `simulate` on the augmented model reproduces the improved fit: its held-out
    // RMSE (odd 50 ms blocks) against the recording is the report's `rmse_after_um`.
    let sim = tmp("diag-sim.csv");
    let o = piezolab(&[
        "simulate",
        "--model",
        out.to_str().unwrap(),
        "--input",
        REC,
        "--out",
        sim.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let column = |path: &str, name: &str| -> Vec<f64> {
        let text = std::fs::read_to_string(path).unwrap();
        let mut lines = text.lines();
        let header: Vec<&str> = lines.next().unwrap().split(',').collect();
        let i = header.iter().position(|h| *h == name).unwrap();
        lines
            .map(|l| l.split(',').nth(i).unwrap().parse().unwrap())
            .collect()
    };
    let (y_sim, y_rec) = (column(sim.to_str().unwrap(), "y"), column(REC, "y"));
    let block = 250;
    let (s2, n) = y_sim
        .iter()
        .zip(&y_rec)
        .enumerate()
        .filter(|(k, _)| (k / block) % 2 == 1)
        .fold((0.0, 0usize), |(s, n), (_, (a, b))| {
            (s + (a - b) * (a - b), n + 1)
        });
    let held_out = (s2 / n as f64).sqrt();
    let after = r["rmse_after_um"].as_f64().unwrap();
    assert!(
        (held_out - after).abs() <= 1e-6 * after.max(1e-9),
        "simulate on M2: {held_out} against the report's {after}"
    );
    if findings.iter().any(|f| f["effect"] != "unexplained") {
        assert!(after < r["rmse_before_um"].as_f64().unwrap());
    }
    // A model at 20 kHz against the 5 kHz recording.
    let examples = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../examples");
    let o = piezolab(&[
        "diagnose",
        "--model",
        examples.join("yang2014-stage.json").to_str().unwrap(),
        "--recording",
        REC,
        "--report",
        report.to_str().unwrap(),
    ]);
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("5000") && err.contains("20000"), "{err}");
}
