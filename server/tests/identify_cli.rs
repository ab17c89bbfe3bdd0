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
/// offset. The default (`auto`) fits the offset, as `fit` does, instead of taking the
/// first samples' mean (which gave 25 % RMSE); a fit that does not describe the
/// recording is warned about loudly.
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
        default_out.contains("fitted with the weights") && default_out.contains("in motion"),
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

/// A symmetric P-I written out here, not the crate's one-sided operators: backlash
/// `z_i = max(u − r_i, min(u + r_i, z_i))` with 30 operators over `[0, r_max)` and an
/// exponentially decaying density, plus a sensor offset. The stage the bipolar tests
/// identify. At rest at 0 V before the input starts, each operator is where 000 eq 1
/// puts it, `f(0, 0)` of a one-sided operator of width `2 r_i`: the top of its band,
/// `z_i = r_i` (what a descent to 0 V leaves).
fn symmetric_pi(u: &[f64], r_max: f64, offset: f64) -> Vec<f64> {
    let n = 30;
    let r: Vec<f64> = (0..n).map(|i| r_max * i as f64 / n as f64).collect();
    let p: Vec<f64> = r
        .iter()
        .map(|&ri| {
            if ri == 0.0 {
                0.12
            } else {
                0.012 * (-ri / (0.4 * r_max)).exp()
            }
        })
        .collect();
    let mut z = r.clone();
    u.iter()
        .map(|&uk| {
            let mut y = offset;
            for i in 0..n {
                z[i] = (uk - r[i]).max((uk + r[i]).min(z[i]));
                y += p[i] * z[i];
            }
            y
        })
        .collect()
}

/// `n` samples of seeded white noise of RMS `sigma` (Box-Muller on a 64-bit LCG).
fn white_noise(n: usize, sigma: f64, mut seed: u64) -> Vec<f64> {
    let mut uniform = move || {
        seed = seed
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((seed >> 11) as f64 + 0.5) / (1u64 << 53) as f64
    };
    (0..n)
        .map(|_| {
            let (a, b) = (uniform(), uniform());
            sigma * (-2.0 * a.ln()).sqrt() * (2.0 * std::f64::consts::PI * b).cos()
        })
        .collect()
}

/// At 1 kHz: 0.5 s held at `hold` (reached from rest at 0 V before the recording), then
/// eight 1 s cycles from `hold` growing to `hold + 2·amp`, then three full cycles.
/// Returns the input with the 0.2 s ramp from 0 V that precedes the recording, and
/// the number of samples of that pre-roll.
fn held_growing_cycles(hold: f64, amp: f64) -> (Vec<f64>, usize) {
    let pre = 200;
    let mut u: Vec<f64> = (0..pre).map(|k| hold * k as f64 / pre as f64).collect();
    u.extend(std::iter::repeat_n(hold, 500));
    let cycle = |a: f64| {
        (0..1000)
            .map(move |k| hold + a * (1.0 - (2.0 * std::f64::consts::PI * k as f64 / 1000.0).cos()))
    };
    for i in 1..=8 {
        u.extend(cycle(amp * i as f64 / 8.0));
    }
    for _ in 0..3 {
        u.extend(cycle(amp));
    }
    (u, pre)
}

/// The RMSE figure of a `fit on` or `validation on` line of `identify hysteresis`.
fn rmse_of(stdout: &str, prefix: &str) -> f64 {
    let line = stdout
        .lines()
        .find(|l| l.starts_with(prefix))
        .unwrap_or_else(|| panic!("a `{prefix}` line in {stdout}"));
    let rmse = line.split("RMSE ").nth(1).expect("an RMSE");
    rmse.split(' ').next().unwrap().parse().expect("a number")
}

/// The defaults of `identify hysteresis` before thresholds and start state followed
/// the recording, written out here: thresholds over `max|u|`, the mean of the first 50
/// samples as the offset (the window starts at rest), plain least squares from the
/// zero state. RMSE % of the window's output range.
fn old_defaults_rmse_pct(u: &[f64], y: &[f64]) -> f64 {
    let amplitude = u.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    let r = control::hysteresis::uniform_thresholds(10, amplitude).unwrap();
    let off = y[..50].iter().sum::<f64>() / 50.0;
    let shifted: Vec<f64> = y.iter().map(|v| v - off).collect();
    control::identify::pi_least_squares(u, &shifted, &r)
        .unwrap()
        .rmse_pct_of_range
}

/// The tracker's bipolar and offset-unipolar stages: a symmetric P-I (written above,
/// 30 operators, not the fit's structure) held at −90 V then cycled up to ±90 V, and
/// held at −20 V then cycled up to +120 V, with 0.02 µm of sensor noise and a sensor
/// offset. With the defaults the fit reaches the noise: its RMSE is within 1.6× the
/// noise's RMS (as % of the range; the rest is ten one-sided operators standing in for
/// thirty symmetric ones), the held-out cycles too, and it beats the old defaults
/// several times over; `simulate` on the model file reproduces the fit.
#[test]
fn identify_hysteresis_defaults_reach_the_noise_on_bipolar_and_offset_recordings() {
    use server::recording::{Column, Recording, csv};
    for (hold, amp, r_max) in [(-90.0, 90.0, 90.0), (-20.0, 70.0, 70.0)] {
        let (u_all, pre) = held_growing_cycles(hold, amp);
        let sigma = 0.02;
        let clean = symmetric_pi(&u_all, r_max, 1.7);
        let noise = white_noise(clean.len(), sigma, 42);
        let y: Vec<f64> = clean[pre..]
            .iter()
            .zip(&noise)
            .map(|(a, b)| a + b)
            .collect();
        let u = u_all[pre..].to_vec();
        let rec = Recording::new(
            1000.0,
            0.0,
            vec![
                Column::new("u", "V", u.clone()),
                Column::new("y", "um", y.clone()),
            ],
        )
        .unwrap();
        let path = tmp("bipolar.csv");
        csv::write_file(&rec, &path, Some("t")).unwrap();
        let out = tmp("bipolar-pi.json");
        // The window: the hold and the eight growing cycles; the last three validate.
        let o = piezolab(&[
            "identify",
            "hysteresis",
            "--recording",
            path.to_str().unwrap(),
            "--fit-to-s",
            "8.5",
            "--out-model",
            out.to_str().unwrap(),
        ]);
        let stdout = String::from_utf8_lossy(&o.stdout).into_owned();
        let stderr = String::from_utf8_lossy(&o.stderr).into_owned();
        assert!(o.status.success(), "{stderr}");
        let win = 8500;
        let range = |v: &[f64]| {
            v.iter().copied().fold(f64::NEG_INFINITY, f64::max)
                - v.iter().copied().fold(f64::INFINITY, f64::min)
        };
        let noise_pct = 100.0 * sigma / range(&y[..win]);
        let (fit, val) = (
            rmse_of(&stdout, "fit on"),
            rmse_of(&stdout, "validation on"),
        );
        let old = old_defaults_rmse_pct(&u[..win], &y[..win]);
        println!(
            "hold {hold} V, up to {} V: fit {fit} %, validation {val} %, noise {noise_pct:.3} %, old defaults {old:.3} %\n{stdout}{stderr}",
            hold + 2.0 * amp
        );
        assert!(fit < 1.6 * noise_pct, "{stdout}");
        assert!(val < 1.6 * 100.0 * sigma / range(&y[win..]), "{stdout}");
        assert!(old > 3.0 * fit, "old defaults {old} %, now {fit} %");
        assert!(!stderr.contains("WARNING"), "{stderr}");
        assert!(
            stdout.contains("cond(Φ)") && stdout.contains("weights: "),
            "{stdout}"
        );
        assert!(
            stdout.contains(&format!("every operator at {hold}")),
            "{stdout}"
        );
        // `simulate` runs the model file from the recording's start: the same fit.
        let sim = tmp("bipolar-sim.csv");
        let o = piezolab(&[
            "simulate",
            "--model",
            out.to_str().unwrap(),
            "--input",
            path.to_str().unwrap(),
            "--out",
            sim.to_str().unwrap(),
        ]);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let simulated = server::recording::read_recording(
            &sim,
            &server::recording::Mapping::time_column("t", "u", "y"),
        )
        .unwrap();
        let y_sim = simulated.values("y").unwrap();
        let e: Vec<f64> = y_sim[..win]
            .iter()
            .zip(&y[..win])
            .map(|(a, b)| a - b)
            .collect();
        let sim_pct = 100.0 * control::metrics::rmse(&e) / range(&y[..win]);
        assert!(
            (sim_pct - fit).abs() < 1e-3,
            "simulate {sim_pct} %, fit {fit} %"
        );
    }
}

/// Issue: `identify dynamics` printed a fit % of −1907 % for a model within 0.03 dB of
/// the true response, because the recording sat at an operating point (a DC input and
/// a sensor offset). On such a recording of 000's repaired plant, the fit % about the
/// operating point is above 90 %, while the figure the command printed before (the raw
/// `compare`, here recomputed with the model it wrote) is negative.
#[test]
fn identify_dynamics_fit_percent_handles_the_operating_point() {
    use control::identify::{InitialState, compare};
    use control::reference::{Reference, Sweep, SweepLaw};
    use server::recording::{Column, Recording, csv};
    let g = control::plants::ming2018_repaired();
    let ts = g.ts_s();
    let s = Sweep::new(1.0, 500.0, 20.0, 0.2, 0.0, SweepLaw::Logarithmic).unwrap();
    let (u0, y_off, run_in) = (30.0, 12.0, 20_000);
    let dev = Reference::Sweep(s).samples(ts, (20.0 / ts) as usize + 16384);
    let u_all: Vec<f64> = std::iter::repeat_n(u0, run_in)
        .chain(dev.iter().map(|d| u0 + d))
        .collect();
    // The plant settles at the operating point before the recording starts.
    let y: Vec<f64> = g.dlsim(&u_all)[run_in..]
        .iter()
        .map(|v| v + y_off)
        .collect();
    let u = u_all[run_in..].to_vec();
    let rec = Recording::new(
        1.0 / ts,
        0.0,
        vec![
            Column::new("u", "V", u.clone()),
            Column::new("y", "V", y.clone()),
        ],
    )
    .unwrap();
    let path = tmp("dc-sweep.csv");
    csv::write_file(&rec, &path, Some("t")).unwrap();
    let out = tmp("dc-dyn.json");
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
    let stdout = String::from_utf8_lossy(&o.stdout).into_owned();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let fit_line = stdout
        .lines()
        .find(|l| l.contains("about the operating point, initial state estimated"))
        .unwrap_or_else(|| panic!("{stdout}"));
    let value: f64 = fit_line
        .rsplit(": ")
        .next()
        .unwrap()
        .trim_end_matches(" %")
        .parse()
        .unwrap();
    assert!(value > 90.0, "{stdout}");
    assert!(stdout.contains("mean input 30."), "{stdout}");
    // What the command printed before: compare on the raw window with the model written.
    let model = Model::from_json(&std::fs::read_to_string(&out).unwrap()).unwrap();
    let mut ss = model.dynamics().clone();
    if model.input_delay_samples() > 0 {
        ss = control::identify::with_input_delay(&ss, model.input_delay_samples()).unwrap();
    }
    for policy in [InitialState::Zero, InitialState::Estimated] {
        let old = compare(&ss, &u, &y, policy).unwrap().fit_percent;
        println!("before: {old:.1} % ({policy:?}); now {value} %");
        assert!(old < 0.0, "{policy:?}: {old}");
    }
}

/// A recording that starts held at +60 V reached from above (the stage came down from
/// +120 V before it), then cycles down to −20 V and back: the start state "every
/// operator at 60 V" is not the model file's zero state, so the file names it
/// (`initial_hysteresis_state`), and `simulate` on the file reproduces the fit.
#[test]
fn identify_hysteresis_names_a_start_at_rest_away_from_zero_in_the_model_file() {
    use server::recording::{Column, Recording, csv};
    let (hold, top, pre) = (60.0, 120.0, 400);
    let mut u_all: Vec<f64> = (0..pre / 2)
        .map(|k| top * k as f64 / (pre / 2) as f64)
        .collect();
    u_all.extend((0..pre / 2).map(|k| top + (hold - top) * k as f64 / (pre / 2) as f64));
    u_all.extend(std::iter::repeat_n(hold, 500));
    for i in 1..=8 {
        let a = 40.0 * i as f64 / 8.0;
        u_all
            .extend((0..1000).map(|k| {
                hold - a * (1.0 - (2.0 * std::f64::consts::PI * k as f64 / 1000.0).cos())
            }));
    }
    let sigma = 0.02;
    let clean = symmetric_pi(&u_all, 70.0, 1.7);
    let noise = white_noise(clean.len(), sigma, 7);
    let y: Vec<f64> = clean[pre..]
        .iter()
        .zip(&noise)
        .map(|(a, b)| a + b)
        .collect();
    let u = u_all[pre..].to_vec();
    let rec = Recording::new(
        1000.0,
        0.0,
        vec![
            Column::new("u", "V", u.clone()),
            Column::new("y", "um", y.clone()),
        ],
    )
    .unwrap();
    let path = tmp("held-above.csv");
    csv::write_file(&rec, &path, Some("t")).unwrap();
    let out = tmp("held-above-pi.json");
    let o = piezolab(&[
        "identify",
        "hysteresis",
        "--recording",
        path.to_str().unwrap(),
        "--out-model",
        out.to_str().unwrap(),
    ]);
    let stdout = String::from_utf8_lossy(&o.stdout).into_owned();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let fit = rmse_of(&stdout, "fit on");
    println!("{stdout}");
    let file = std::fs::read_to_string(&out).unwrap();
    assert!(
        file.contains("initial_hysteresis_state"),
        "{stdout}\n{file}"
    );
    assert!(
        stdout.contains(&format!("every operator at {hold}")),
        "{stdout}"
    );
    let sim = tmp("held-above-sim.csv");
    let o = piezolab(&[
        "simulate",
        "--model",
        out.to_str().unwrap(),
        "--input",
        path.to_str().unwrap(),
        "--out",
        sim.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let simulated = server::recording::read_recording(
        &sim,
        &server::recording::Mapping::time_column("t", "u", "y"),
    )
    .unwrap();
    let e: Vec<f64> = simulated
        .values("y")
        .unwrap()
        .iter()
        .zip(&y)
        .map(|(a, b)| a - b)
        .collect();
    let range = y.iter().copied().fold(f64::NEG_INFINITY, f64::max)
        - y.iter().copied().fold(f64::INFINITY, f64::min);
    let sim_pct = 100.0 * control::metrics::rmse(&e) / range;
    assert!(
        (sim_pct - fit).abs() < 1e-3,
        "simulate {sim_pct} %, fit {fit} %"
    );
}

/// `simulate --other-input` feeds a model's cross-coupling path: a static path of 0.5
/// per volt from the second column adds 0.5·u2 to the output, exactly.
#[test]
fn simulate_feeds_other_inputs_to_the_cross_coupling_paths() {
    use server::recording::{Column, Recording, csv};
    let u: Vec<f64> = (0..1000).map(|k| (k as f64 * 0.01).sin()).collect();
    let u2: Vec<f64> = (0..1000).map(|k| (k as f64 * 0.037).cos()).collect();
    let rec = Recording::new(
        1000.0,
        0.0,
        vec![
            Column::new("u", "V", u.clone()),
            Column::new("u2", "V", u2.clone()),
        ],
    )
    .unwrap();
    let path = tmp("two-inputs.csv");
    csv::write_file(&rec, &path, Some("t")).unwrap();
    let model = tmp("coupled.json");
    std::fs::write(
        &model,
        r#"{"format": "piezolab.model/1", "sample_rate_hz": 1000.0,
            "input": {"unit": "V", "min": -2.0, "max": 2.0}, "output": {"unit": "um"},
            "dynamics": {"kind": "discrete_state_space", "a": [[0.5]], "b": [0.5], "c": [1.0], "d": 0.0},
            "extensions": [{"kind": "cross_coupling", "channel": 1, "num": [0.5], "den": [1.0]}]}"#,
    )
    .unwrap();
    let run = |extra: &[&str], out: &str| {
        let out = tmp(out);
        let mut args = vec![
            "simulate",
            "--model",
            model.to_str().unwrap(),
            "--input",
            path.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ];
        args.extend_from_slice(extra);
        let o = piezolab(&args);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        server::recording::read_recording(
            &out,
            &server::recording::Mapping::time_column("t", "u", "y"),
        )
        .unwrap()
        .values("y")
        .unwrap()
        .to_vec()
    };
    let alone = run(&[], "alone.csv");
    let coupled = run(&["--other-input", "u2"], "coupled.csv");
    for k in 0..u.len() {
        assert!(
            (coupled[k] - alone[k] - 0.5 * u2[k]).abs() < 1e-5,
            "{k}: {} vs {}",
            coupled[k] - alone[k],
            0.5 * u2[k]
        );
    }
}

/// Two actuators driven at once with independent noise: the output is a resonator of
/// the first behind a 2-sample delay plus a first-order lag of the second, written out
/// here (the delay given to the fit, as a user who knows it would). `identify
/// dynamics --other-input` separates them (both methods): the model's dynamics is the
/// first path, its `cross_coupling_state_space` the second, and the model predicts a
/// second recording from both inputs. Observed: prediction error 3.4e-5 (frequency)
/// and 1.7e-7 (ARX of order 3, the exact structure: the paths' poles together) of the
/// output's RMS; bound 1e-2.
#[test]
fn identify_dynamics_separates_a_second_actuators_path() {
    use rand::{Rng, SeedableRng};
    use server::recording::{Column, Recording, csv};
    let fs = 2000.0;
    let noise = |n: usize, seed: u64| -> Vec<f64> {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        (0..n).map(|_| rng.random::<f64>() - 0.5).collect()
    };
    // y = q⁻² 0.1 q⁻¹ (1 + 0.5 q⁻¹) / (1 − 1.6 q⁻¹ + 0.81 q⁻²) u1 + 0.2 q⁻¹ / (1 − 0.8 q⁻¹) u2:
    // the first path behind a 2-sample delay.
    let truth = |u1: &[f64], u2: &[f64]| -> Vec<f64> {
        let u1: Vec<f64> = (0..u1.len())
            .map(|k| if k >= 2 { u1[k - 2] } else { 0.0 })
            .collect();
        let (mut y1, mut y2) = (vec![0.0; u1.len()], vec![0.0; u1.len()]);
        for k in 1..u1.len() {
            let (u1p, u1pp) = (u1[k - 1], if k > 1 { u1[k - 2] } else { 0.0 });
            let y1pp = if k > 1 { y1[k - 2] } else { 0.0 };
            y1[k] = 0.1 * u1p + 0.05 * u1pp + 1.6 * y1[k - 1] - 0.81 * y1pp;
            y2[k] = 0.2 * u2[k - 1] + 0.8 * y2[k - 1];
        }
        y1.iter().zip(&y2).map(|(a, b)| a + b).collect()
    };
    let write = |n: usize, seed: u64, name: &str| -> (PathBuf, Vec<f64>, Vec<f64>, Vec<f64>) {
        let (u1, u2) = (noise(n, seed), noise(n, seed + 1));
        let y = truth(&u1, &u2);
        let rec = Recording::new(
            fs,
            0.0,
            vec![
                Column::new("u1", "V", u1.clone()),
                Column::new("u2", "V", u2.clone()),
                Column::new("y", "um", y.clone()),
            ],
        )
        .unwrap();
        let path = tmp(name);
        csv::write_file(&rec, &path, Some("t")).unwrap();
        (path, u1, u2, y)
    };
    let (train, ..) = write(1 << 16, 1, "two.csv");
    let (_, u1, u2, y) = write(8000, 7, "two-check.csv");
    for (method, order) in [("frequency", "2"), ("arx", "3")] {
        let out = tmp("two.json");
        let o = piezolab(&[
            "identify",
            "dynamics",
            "--recording",
            train.to_str().unwrap(),
            "--input",
            "u1",
            "--output",
            "y",
            "--other-input",
            "u2",
            "--method",
            method,
            "--order",
            order,
            "--delay-samples",
            "2",
            "--out-model",
            out.to_str().unwrap(),
        ]);
        let stdout = String::from_utf8_lossy(&o.stdout);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        assert!(
            stdout.contains("coupling path from `u2` (channel 1)"),
            "{stdout}"
        );
        assert!(stdout.contains("input delay 2 samples"), "{stdout}");
        let text = std::fs::read_to_string(&out).unwrap();
        assert!(text.contains("\"cross_coupling_state_space\""), "{text}");
        let model = Model::from_json(&text).unwrap();
        let got = model.simulate_with_inputs(&u1, &[&u2]).unwrap();
        let rms = |v: &[f64]| (v.iter().map(|x| x * x).sum::<f64>() / v.len() as f64).sqrt();
        let err: Vec<f64> = got.iter().zip(&y).map(|(a, b)| a - b).collect();
        let rel = rms(&err[200..]) / rms(&y[200..]);
        eprintln!("{method}: prediction error {:.3e} of the output RMS", rel);
        assert!(rel < 0.01, "{method}: {rel}\n{stdout}");
    }
}
