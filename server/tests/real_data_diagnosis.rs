//! The real recordings identified with `piezolab identify` defaults, then diagnosed,
//! through the command line as a user runs them (docs/diagnosis-real-data.md has the
//! write-up and the figures these tests print).
//!
//! What must hold on each: no named effect has a parameter outside its physical range
//! or at the edge of its search (those go to `rejected`), and either the remainder
//! after the finder is within 2 × the sensor noise, or the report says where the rest
//! is: an `unexplained` finding with its band and its time windows.

use std::path::Path;
use std::process::Command;

use api::diagnosis::DiagnosisReport;

fn piezolab(args: &[&str]) -> String {
    let out = Command::new(env!("CARGO_BIN_EXE_piezolab"))
        .args(args)
        .output()
        .expect("piezolab runs");
    let text =
        String::from_utf8_lossy(&out.stdout).into_owned() + &String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "piezolab {args:?}:\n{text}");
    text
}

fn data(path: &str) -> String {
    format!("{}/tests/data/{path}", env!("CARGO_MANIFEST_DIR"))
}

/// Checks the acceptance conditions on a report and prints its summary.
fn check(report: &DiagnosisReport, name: &str) {
    let named: Vec<&str> = report.findings.iter().map(|f| f.effect.as_str()).collect();
    eprintln!(
        "{name}: held-out RMSE {:.4} -> {:.4} {} (noise {:.4}, {:.1} x); named {named:?}; rejected {:?}",
        report.rmse_before_um,
        report.rmse_after_um,
        report.unit,
        report.noise_rms_um,
        report.rmse_after_um / report.noise_rms_um,
        report
            .rejected
            .iter()
            .map(|r| &r.reason)
            .collect::<Vec<_>>()
    );
    for f in &report.findings {
        eprintln!("  {}: {}", f.effect, f.explanation);
        assert!(
            !report.rejected.iter().any(|r| r.effect == f.effect
                && r.reason_kind != api::diagnosis::RejectionKind::NoLongerSignificant),
            "{} is both named and rejected",
            f.effect
        );
    }
    if report.rmse_after_um > 2.0 * report.noise_rms_um {
        let rest = report
            .findings
            .iter()
            .find(|f| f.effect == "unexplained")
            .expect("a remainder over twice the noise is reported as unexplained");
        assert!(rest.band_hz.is_some(), "{rest:?}");
        assert!(!rest.time_windows_s.is_empty(), "{rest:?}");
    }
}

#[test]
fn the_real_5khz_actuator_recording_is_identified_with_defaults_and_diagnosed() {
    let dir = tempfile::tempdir().unwrap();
    let model = dir.path().join("model.json");
    let report = dir.path().join("report.json");
    let rec = data("real-piezo-5khz/recording.csv");
    let m = model.to_str().unwrap();
    let id = piezolab(&[
        "identify",
        "hysteresis",
        "--recording",
        &rec,
        "--time",
        "t",
        "--input",
        "u",
        "--output",
        "y",
        "--out-model",
        m,
    ]);
    eprintln!("{id}");
    piezolab(&[
        "diagnose",
        "--model",
        m,
        "--recording",
        &rec,
        "--time",
        "t",
        "--input",
        "u",
        "--output",
        "y",
        "--report",
        report.to_str().unwrap(),
    ]);
    let r: DiagnosisReport =
        serde_json::from_str(&std::fs::read_to_string(&report).unwrap()).unwrap();
    check(&r, "real-piezo-5khz");
    // Whatever it names leaves the held-out RMSE no worse than the model's.
    assert!(
        r.rmse_after_um <= r.rmse_before_um,
        "{} -> {}",
        r.rmse_before_um,
        r.rmse_after_um
    );
}

/// The test file's RMSE over the three outputs of the models diagnosed on the
/// training file, each simulated with the other two actuators' commands.
#[test]
fn the_cubespec_mirror_is_identified_from_all_its_actuators_and_diagnosed() {
    let dir = tempfile::tempdir().unwrap();
    let train = data("cubespec-fsm-6400hz/train_300mV_r1.csv");
    let test = data("cubespec-fsm-6400hz/test_300mV_r1.csv");
    let read = |path: &str, col: &str| -> Vec<f64> {
        // The mapping needs an output column other than the one read.
        let other = if col == "y1" { "y2" } else { "y1" };
        let m = server::recording::Mapping::time_column("t", col, other);
        let rec = server::recording::read_recording(Path::new(path), &m).unwrap();
        rec.values(col).unwrap().to_vec()
    };
    let (mut sse_before, mut sse_after, mut n) = (0.0, 0.0, 0usize);
    for i in 1..=3 {
        let (u, y) = (format!("u{i}"), format!("y{i}"));
        let others: Vec<String> = (1..=3)
            .filter(|j| *j != i)
            .map(|j| format!("u{j}"))
            .collect();
        let model = dir.path().join(format!("m{i}.json"));
        let augmented = dir.path().join(format!("a{i}.json"));
        let report = dir.path().join(format!("r{i}.json"));
        piezolab(&[
            "identify",
            "dynamics",
            "--recording",
            &train,
            "--time",
            "t",
            "--input",
            &u,
            "--output",
            &y,
            "--method",
            "arx",
            "--order",
            "50",
            "--relative-degree",
            "0",
            "--other-input",
            &others[0],
            "--other-input",
            &others[1],
            "--out-model",
            model.to_str().unwrap(),
        ]);
        let mut args = vec![
            "diagnose",
            "--model",
            model.to_str().unwrap(),
            "--recording",
            &train,
            "--time",
            "t",
            "--input",
            &u,
            "--output",
            &y,
            "--report",
            report.to_str().unwrap(),
            "--out-model",
            augmented.to_str().unwrap(),
        ];
        for o in &others {
            args.extend(["--other-input", o]);
        }
        piezolab(&args);
        let r: DiagnosisReport =
            serde_json::from_str(&std::fs::read_to_string(&report).unwrap()).unwrap();
        check(&r, &format!("cubespec y{i}"));
        // Prediction of the test file.
        let load = |p: &Path| {
            control::model::Model::from_json(&std::fs::read_to_string(p).unwrap()).unwrap()
        };
        let (ut, yt) = (read(&test, &u), read(&test, &y));
        let ot: Vec<Vec<f64>> = others.iter().map(|o| read(&test, o)).collect();
        let ot: Vec<&[f64]> = ot.iter().map(Vec::as_slice).collect();
        let before = load(&model).simulate_with_inputs(&ut, &ot).unwrap();
        let after = load(&augmented).simulate_with_inputs(&ut, &ot).unwrap();
        for k in 0..yt.len() {
            sse_before += (yt[k] - before[k]).powi(2);
            sse_after += (yt[k] - after[k]).powi(2);
        }
        n += yt.len();
    }
    let (before, after) = (
        (sse_before / n as f64).sqrt(),
        (sse_after / n as f64).sqrt(),
    );
    eprintln!(
        "cubespec test_300mV_r1, RMSE over y1..y3: ARX models from all three actuators {before:.4} um, with the findings {after:.4} um (published: linear MIMO 0.228 um, NN-LFR 0.169 um)"
    );
    // The findings must not make the prediction of another recording worse.
    assert!(after <= before * 1.001, "{before} -> {after}");
    // Near the published linear baseline (measured 0.245 um; the outputs' RMS is
    // 3.7-4.5 um): the paths from the other actuators are in the model.
    assert!(after < 0.30, "{after}");
}
