//! `piezolab run` as a process: a simulated run with its report and recording, the
//! same run against `piezolab emulate` over real loopback UDP, and a dead device that
//! trips the watchdog with the samples so far kept; and `piezolab check-machine`,
//! the probe of whether the machine can hold a loop rate.

use std::io::{BufRead, BufReader};
use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};

use api::run::RunReport;
use server::recording::{Mapping, read_recording};

const REFERENCE: &str = "sine:amp_um=2.5,offset_um=2.5,freq_hz=5,phase_rad=-1.5707963267948966";

fn examples() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../examples")
}

/// `piezolab run` on 000's stage with FF+MPC+I for `duration_s`, writing `out`.
fn run(backend: &str, out: &Path, duration_s: &str, extra: &[&str]) -> (Output, Option<RunReport>) {
    let ex = examples();
    let output = Command::new(env!("CARGO_BIN_EXE_piezolab"))
        .arg("run")
        .args(["--backend", backend])
        .arg("--model")
        .arg(ex.join("ming2018-stage.json"))
        .arg("--controller")
        .arg(ex.join("ff-mpc-i.json"))
        .args([
            "--reference",
            REFERENCE,
            "--duration-s",
            duration_s,
            "--json",
        ])
        // The test machine is shared: timing is the benchmark's business.
        .args(["--max-overruns", "1000000000"])
        .arg("--out")
        .arg(out)
        .args(extra)
        .output()
        .expect("the piezolab binary runs");
    let report = serde_json::from_slice(&output.stdout).ok();
    (output, report)
}

fn recording(path: &Path) -> (Vec<f64>, Vec<f64>) {
    let rec = read_recording(path, &Mapping::time_column("t", "u", "y")).expect("t,r,u,y reads");
    (
        rec.values("u").expect("u").to_vec(),
        rec.values("y").expect("y").to_vec(),
    )
}

/// A `piezolab emulate` process on a free port; killed when dropped.
struct Emulator {
    child: Child,
    addr: SocketAddr,
}

impl Emulator {
    fn spawn(extra: &[&str]) -> Self {
        let mut child = Command::new(env!("CARGO_BIN_EXE_piezolab"))
            .arg("emulate")
            .args(["--listen", "127.0.0.1:0", "--model"])
            .arg(examples().join("ming2018-stage.json"))
            .args(extra)
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit())
            .spawn()
            .expect("the piezolab binary runs");
        let mut stdout = BufReader::new(child.stdout.take().expect("stdout"));
        let addr = loop {
            let mut line = String::new();
            assert!(
                stdout.read_line(&mut line).expect("read") > 0,
                "emulate exited"
            );
            if let Some(a) = line.trim().strip_prefix("listening on ") {
                break a.parse().expect("address");
            }
        };
        // Keep draining its stdout so that it never blocks on a full pipe.
        std::thread::spawn(move || for _ in stdout.lines() {});
        Self { child, addr }
    }
}

impl Drop for Emulator {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

#[test]
fn a_simulated_run_reports_the_metrics_of_its_recording() {
    let dir = tempfile::tempdir().expect("temp dir");
    let out = dir.path().join("rec.csv");
    let (output, report) = run("sim", &out, "1", &[]);
    assert!(
        output.status.success(),
        "{}",
        String::from_utf8_lossy(&output.stderr)
    );
    let report = report.expect("a JSON report");
    assert_eq!(report.format, "piezolab.run-report/1");
    assert_eq!(report.end, "completed");
    assert_eq!(report.tracked_samples, 5000);
    assert_eq!(report.backend, "sim");

    // The header is t,r,u,y and the report's RMSE is the recording's.
    let text = std::fs::read_to_string(&out).expect("recording");
    assert_eq!(text.lines().next(), Some("t,r,u,y"));
    let rec = read_recording(&out, &Mapping::time_column("t", "r", "y")).expect("reads");
    let r = rec.values("r").expect("r");
    let y = rec.values("y").expect("y");
    assert_eq!(r.len() as u64, report.samples);
    let e: Vec<f64> = r.iter().zip(y).take(5000).map(|(r, y)| r - y).collect();
    let t = report.tracking.expect("tracking");
    assert!((control::metrics::rmse(&e) - t.rmse).abs() <= 1e-12 * t.rmse);
    // 000's FF+MPC+I tracks a 5 Hz, 50 µm sine to well under 1 % of the range.
    assert!(t.rmse_pct < 1.0, "{t:?}");
    // A 5 Hz sine over 1 s has the periods for 001's delay-shifted errors.
    assert!(report.delay_shifted.is_some());
    // The spin the clock adapted to stays within 2 µs and half the 200 µs period.
    let spin = report.telemetry.spin_us;
    assert!((2.0..=100.0).contains(&spin), "{spin}");
    // The MPC's internal model is the nominal dynamics, nothing folded in.
    let m = report
        .internal_model
        .expect("the MPC has an internal model");
    assert_eq!((m.order, m.dynamics_order, m.delay_samples), (6, 6, 0));
}

/// A model with a found delay, creep and gain error: the report says what the MPC's
/// internal model holds (the delay and the gain; the creep it inverts in the command
/// path instead), in words.
#[test]
fn a_run_says_what_of_the_model_its_controller_uses() {
    let dir = tempfile::tempdir().expect("temp dir");
    let text = std::fs::read_to_string(examples().join("ming2018-stage.json")).expect("model");
    let mut v: serde_json::Value = serde_json::from_str(&text).expect("json");
    v["extensions"] = serde_json::json!([
        {"kind": "input_delay", "samples": 3},
        {"kind": "creep", "tau_s": 2.0, "gain": 0.02},
        {"kind": "gain_error", "factor": 1.05}
    ]);
    let model = dir.path().join("augmented.json");
    std::fs::write(&model, v.to_string()).expect("write");
    let output = Command::new(env!("CARGO_BIN_EXE_piezolab"))
        .arg("run")
        .arg("--model")
        .arg(&model)
        .arg("--controller")
        .arg(examples().join("mpc.json"))
        .args(["--reference", REFERENCE, "--duration-s", "0.2"])
        .args(["--max-overruns", "1000000000"])
        .output()
        .expect("the piezolab binary runs");
    let stdout = String::from_utf8_lossy(&output.stdout);
    assert!(
        output.status.success(),
        "{}",
        String::from_utf8_lossy(&output.stderr)
    );
    assert!(
        stdout.contains(
            "controller's internal model: order 9: the dynamics (6), a 3-sample input delay, gain error x1.05; 1 creep lag(s) inverted in the command path"
        ),
        "{stdout}"
    );
}

#[test]
fn the_same_run_over_udp_against_the_emulator_gives_the_same_samples() {
    let dir = tempfile::tempdir().expect("temp dir");
    let sim = dir.path().join("sim.csv");
    let (output, _) = run("sim", &sim, "0.5", &[]);
    assert!(
        output.status.success(),
        "{}",
        String::from_utf8_lossy(&output.stderr)
    );

    let emu = Emulator::spawn(&[]);
    let udp = dir.path().join("udp.csv");
    // A generous reply wait and device watchdog: on a busy machine a late reply must
    // not become a miss, nor a stalled host trip the device.
    let (output, report) = run(
        &format!("udp://{}", emu.addr),
        &udp,
        "0.5",
        &[
            "--reply-wait-us",
            "20000",
            "--device-watchdog-periods",
            "5000",
        ],
    );
    assert!(
        output.status.success(),
        "{}",
        String::from_utf8_lossy(&output.stderr)
    );
    let report = report.expect("report");
    assert_eq!(report.end, "completed");
    assert_eq!(report.telemetry.missing_readings, 0);
    assert!(report.backend.starts_with("udp://"), "{}", report.backend);

    let (u_sim, y_sim) = recording(&sim);
    let (u_udp, y_udp) = recording(&udp);
    assert_eq!(u_sim.len(), u_udp.len());
    // The emulator runs the same stage in lockstep: the same bits.
    assert_eq!(u_sim, u_udp);
    assert_eq!(y_sim, y_udp);
}

#[test]
fn a_dead_device_trips_the_watchdog_and_the_samples_so_far_are_kept() {
    let emu = Emulator::spawn(&["--drop-from-seq", "1000"]);
    let dir = tempfile::tempdir().expect("temp dir");
    let out = dir.path().join("rec.csv");
    let (output, report) = run(
        &format!("udp://{}", emu.addr),
        &out,
        "2",
        // The device's own watchdog is not under test: a stalled host must not trip it.
        &[
            "--reply-wait-us",
            "2000",
            "--watchdog-ticks",
            "25",
            "--device-watchdog-periods",
            "5000",
        ],
    );
    assert!(!output.status.success(), "an aborted run fails the process");
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(stderr.contains("aborted: DAQ timeout"), "{stderr}");
    let report = report.expect("the report is printed before failing");
    assert!(report.aborted);
    assert_eq!(
        report.end,
        "aborted: DAQ timeout (25 ticks without a reading)"
    );
    // Replies stop after command 1000: readings 0..=1000 arrived, then 25 misses.
    let (u, _) = recording(&out);
    assert!(u.len() >= 1000 + 25, "{} samples kept", u.len());
    assert_eq!(u.len() as u64, report.samples);
    assert!(report.telemetry.link_lost >= 25, "{:?}", report.telemetry);
}

#[test]
fn ctrl_c_stops_the_run_with_the_output_ramped_down_and_the_samples_kept() {
    let dir = tempfile::tempdir().expect("temp dir");
    let out = dir.path().join("rec.csv");
    let ex = examples();
    let child = Command::new(env!("CARGO_BIN_EXE_piezolab"))
        .arg("run")
        .arg("--model")
        .arg(ex.join("ming2018-stage.json"))
        .arg("--controller")
        .arg(ex.join("ff-mpc-i.json"))
        .args(["--reference", REFERENCE, "--duration-s", "60", "--json"])
        .args(["--max-overruns", "1000000000"])
        .arg("--out")
        .arg(&out)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("runs");
    std::thread::sleep(std::time::Duration::from_millis(1500));
    let status = Command::new("kill")
        .args(["-INT", &child.id().to_string()])
        .status()
        .expect("kill runs");
    assert!(status.success());
    let output = child.wait_with_output().expect("exits");
    assert!(
        output.status.success(),
        "{}",
        String::from_utf8_lossy(&output.stderr)
    );
    let report: RunReport = serde_json::from_slice(&output.stdout).expect("report");
    assert_eq!(report.end, "stopped");
    assert!(report.tracked_samples > 0 && report.tracked_samples < 300_000);
    let (u, _) = recording(&out);
    assert_eq!(u.len() as u64, report.samples);
    assert_eq!(u.last().copied(), Some(0.0), "ramped to the safe output");
}

#[test]
fn check_machine_reports_the_gaps_it_saw_and_names_a_bad_option() {
    // A 1 Hz "loop" has a 1 s period: no gap of a 50 ms spin can be that long, so the
    // check passes on any machine and the report is complete.
    let state = tempfile::tempdir().expect("temp dir");
    let output = Command::new(env!("CARGO_BIN_EXE_piezolab"))
        .args(["check-machine", "--rate-hz", "1", "--seconds", "0.3"])
        .args(["--width-s", "0.05", "--window-s", "0.1", "--json"])
        .env("PIEZOLAB_STATE_DIR", state.path())
        .output()
        .expect("the piezolab binary runs");
    // The verdict is kept on this machine for later runs.
    let kept: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(state.path().join("machine-checks.json")).expect("kept"),
    )
    .expect("JSON");
    assert_eq!(
        (kept[0]["rate_hz"].as_f64(), kept[0]["holds_rate"].as_bool()),
        (Some(1.0), Some(true))
    );
    assert!(
        output.status.success(),
        "{}",
        String::from_utf8_lossy(&output.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&output.stdout).expect("JSON");
    assert_eq!(v["period_us"], 1e6);
    assert_eq!(v["gaps_over_period"], 0);
    assert_eq!(v["holds_rate"], true);
    // The sleeping halves wake once a period (1 s): the two of 0.05 s and 0.1 s have
    // no deadline inside them, so no wake-up is recorded and none was late.
    assert_eq!(v["probe"]["wake"]["count"], 0);
    assert_eq!(v["probe"]["wakes_over_period"], 0);
    let probe = &v["probe"];
    let (spun, wall) = (
        probe["spun_s"].as_f64().unwrap(),
        probe["wall_s"].as_f64().unwrap(),
    );
    // Three windows of 50 ms spinning.
    assert!(
        spun >= 0.14 && spun <= wall && wall >= 0.25,
        "{spun} of {wall}"
    );
    // The counts fall as the threshold grows, and the longest gap bounds them.
    let gaps = v["gaps"].as_array().unwrap();
    let counts: Vec<u64> = gaps[..6]
        .iter()
        .map(|g| g["count"].as_u64().unwrap())
        .collect();
    assert!(counts.windows(2).all(|w| w[0] >= w[1]), "{counts:?}");
    let longest_us = probe["max_gap_ns"].as_f64().unwrap() / 1000.0;
    for g in gaps {
        let over = g["over_us"].as_f64().unwrap();
        assert_eq!(g["count"].as_u64().unwrap() > 0, longest_us > over, "{g}");
    }
    assert!(
        v["verdict"]
            .as_str()
            .unwrap()
            .starts_with("no gap longer than")
    );

    let output = Command::new(env!("CARGO_BIN_EXE_piezolab"))
        .args(["check-machine", "--seconds", "1", "--width-s", "2"])
        .output()
        .expect("the piezolab binary runs");
    assert!(!output.status.success());
    let err = String::from_utf8_lossy(&output.stderr);
    assert!(
        err.contains("option `--width-s`: 2 is not allowed (allowed: 0 < width_s <= window_s)"),
        "{err}"
    );
}

/// A verdict file of this machine in `dir` saying it cannot hold 5 kHz.
fn failed_check_at_5_khz(dir: &Path) {
    let verdict = serde_json::json!([{"rate_hz": 5000.0, "holds_rate": false,
        "verdict": "the CPU was taken for longer than a period 40 times.", "at_unix_s": 1}]);
    std::fs::write(dir.join("machine-checks.json"), verdict.to_string()).unwrap();
}

#[test]
fn a_device_run_at_a_rate_the_machine_failed_is_warned_on_the_command_line() {
    let state = tempfile::tempdir().expect("temp dir");
    failed_check_at_5_khz(state.path());
    let dir = tempfile::tempdir().expect("temp dir");
    let emu = Emulator::spawn(&[]);
    let go = |backend: &str| {
        let ex = examples();
        Command::new(env!("CARGO_BIN_EXE_piezolab"))
            .args(["run", "--backend", backend, "--model"])
            .arg(ex.join("ming2018-stage.json"))
            .arg("--controller")
            .arg(ex.join("ff-mpc-i.json"))
            .args(["--reference", REFERENCE, "--duration-s", "0.1", "--json"])
            .args(["--max-overruns", "1000000000", "--reply-wait-us", "20000"])
            .args(["--device-watchdog-periods", "5000", "--out"])
            .arg(dir.path().join("rec.csv"))
            .env("PIEZOLAB_STATE_DIR", state.path())
            .output()
            .expect("the piezolab binary runs")
    };
    let out = go(&format!("udp://{}", emu.addr));
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    assert!(
        stderr.contains("warning: this machine's check at 5000 Hz found"),
        "{stderr}"
    );
    // A simulated stage cannot be harmed by a late sample: no warning.
    let out = go("sim");
    assert!(!String::from_utf8_lossy(&out.stderr).contains("check at 5000 Hz"));
}

#[tokio::test]
async fn a_device_run_at_a_rate_the_machine_failed_is_warned_by_the_server() {
    use serde_json::{Value, json};
    let state = tempfile::tempdir().expect("temp dir");
    failed_check_at_5_khz(state.path());
    let data = tempfile::tempdir().expect("temp dir");
    let mut server = Command::new(env!("CARGO_BIN_EXE_piezolab"))
        .args(["serve", "--addr", "127.0.0.1:0", "--data"])
        .arg(data.path())
        .env("PIEZOLAB_STATE_DIR", state.path())
        .stdout(Stdio::piped())
        .spawn()
        .expect("piezolab serve starts");
    let mut line = String::new();
    BufReader::new(server.stdout.take().unwrap())
        .read_line(&mut line)
        .unwrap();
    let base = line
        .split_whitespace()
        .find(|w| w.starts_with("http://"))
        .unwrap()
        .to_owned();
    let emu = Emulator::spawn(&[]);
    let http = reqwest::Client::new();
    let get = async |path: &str| -> Value {
        let r = http.get(format!("{base}{path}")).send().await.unwrap();
        r.json().await.unwrap()
    };
    let post = async |path: &str, body: Value| -> Value {
        let r = http
            .post(format!("{base}{path}"))
            .json(&body)
            .send()
            .await
            .unwrap();
        r.json().await.unwrap()
    };
    let stage = get("/api/stages").await["items"][0]["id"].clone();
    let model = get("/api/models").await["items"][0]["id"].clone();
    let open_loop: Value =
        serde_json::from_str(&std::fs::read_to_string(examples().join("open-loop.json")).unwrap())
            .unwrap();
    let config = post("/api/configs", json!({"name": "ol", "config": open_loop})).await;
    let limits = Command::new(env!("CARGO_BIN_EXE_piezolab"))
        .args(["stage", "limits", "--data"])
        .arg(data.path())
        .args([
            "--stage",
            &stage.to_string(),
            "--u-min",
            "0",
            "--u-max",
            "10",
        ])
        .args(["--slew-v-per-s", "10000"])
        .output()
        .unwrap();
    assert!(limits.status.success());
    let run = post(
        "/api/runs",
        json!({"stage_id": stage, "model_id": model, "config_id": config["id"],
               "reference": REFERENCE, "duration_s": 0.2,
               "backend": format!("udp://{}", emu.addr)}),
    )
    .await;
    let warnings = run["warnings"]
        .as_array()
        .unwrap_or_else(|| panic!("no warnings: {run}"));
    assert!(
        warnings[0].as_str().unwrap().contains("check at 5000 Hz"),
        "{run}"
    );
    let _ = server.kill();
    let _ = server.wait();
}
