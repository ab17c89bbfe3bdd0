//! A safe output on any death of the host: `piezolab run`, then `piezolab serve`,
//! drive `piezolab emulate` (000's stage, `examples/ming2018-stage.json`) over
//! loopback UDP with a command well away from the safe output, and are killed with
//! SIGKILL a second into the run (no STOP, no clean-up of any kind). The emulator's
//! watchdog must apply the safe output within 50 ms of the last command it received,
//! as its `--record` file shows.
//!
//! The hosts run the same model at 1 kHz instead of 5 kHz (the emulator has no clock
//! of its own and follows their pace): the default watchdog of 20 periods is then
//! 20 ms, and the host's own rules (10 missed deadlines in `serve`) allow stalls of
//! 10 ms, which a shared two-core test machine does cause at 5 kHz's 4 ms and 2 ms.
//! A stall that still ends the run before the kill (the device trips, as it should,
//! or the host aborts) leaves an attempt that tests nothing: it is started again, up
//! to five times, a second apart; the two tests run one at a time.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::Mutex;
use std::time::{Duration, Instant};

use serde_json::{Value, json};

#[path = "support/emulate_process.rs"]
mod emulate_process;
#[path = "support/serve_process.rs"]
mod serve_process;

use emulate_process::{Applied, Emulator, record_rows};
use serve_process::{Server, example};

/// 000's stage (0..10 V, safe output 0 V, the sensor in volts).
const SAFE_V: f64 = 0.0;
/// The hosts' sample rate.
const RATE_HZ: f64 = 1000.0;
/// The device watchdog the host asks for: 20 periods.
const WATCHDOG_S: f64 = 20.0 / RATE_HZ;
/// The open-loop command follows r / 1.034: 2.9 V to 4.8 V, far from 0 V.
const REFERENCE: &str = "sine:amp_um=1,offset_um=4,freq_hz=2";
/// Attempts before an early end of every one fails the test.
const ATTEMPTS: usize = 5;

/// One test at a time: each runs a loop at 5 kHz on a two-core machine.
static SERIAL: Mutex<()> = Mutex::new(());

fn examples() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../examples")
}

/// The hosts' model: 000's stage at [`RATE_HZ`].
fn host_model() -> Value {
    let mut m = example("ming2018-stage");
    m["sample_rate_hz"] = json!(RATE_HZ);
    m
}

/// An emulator of 000's stage recording to `dir/NAME.csv`.
fn emulator(dir: &Path, name: &str) -> Emulator {
    Emulator::start(
        &examples().join("ming2018-stage.json"),
        &dir.join(format!("{name}.csv")),
    )
}

/// Waits until the emulator has applied a second of commands: `Err` with what it
/// said if the run ended first (its watchdog tripped, or a STOP came).
fn a_second_of_commands(emu: &Emulator) -> Result<(), String> {
    let t0 = Instant::now();
    loop {
        let said = emu.lines();
        if said
            .iter()
            .any(|l| l.contains("watchdog tripped") || l.starts_with("stopped"))
        {
            return Err(format!("the run ended before the kill: {said:?}"));
        }
        if record_rows(&emu.record).last().is_some_and(|a| a.t >= 1.0) {
            return Ok(());
        }
        assert!(
            t0.elapsed() < Duration::from_secs(20),
            "the run never got going: {said:?}"
        );
        std::thread::sleep(Duration::from_millis(5));
    }
}

/// After the host's death: the watchdog's trip, and the record's last two rows (the
/// last command, the safe output). Returns the time from one to the other, s.
fn safe_output_after_death(emu: &mut Emulator, host: &str) -> f64 {
    let trip = emu.wait_for_line("watchdog tripped", Duration::from_secs(10));
    assert!(
        trip.is_some(),
        "no watchdog trip after {host} was killed: {:?}",
        emu.lines()
    );
    assert!(emu.is_running(), "the emulator waits for a new START");
    let rows = record_rows(&emu.record);
    let [.., command, safe]: &[Applied] = &rows[..] else {
        panic!("{rows:?}");
    };
    // The last command held the stage well away from the safe output; the last row
    // is the safe output, and nothing was applied after it.
    assert!(command.u > 2.0, "{command:?}");
    assert_eq!(safe.u, SAFE_V, "{safe:?}");
    let gap = safe.t - command.t;
    eprintln!(
        "{host} killed: the safe output {:.3} ms after the last command ({})",
        gap * 1e3,
        trip.unwrap()
    );
    assert!(
        (WATCHDOG_S..=0.05).contains(&gap),
        "{gap} s from the last command to the safe output (allowed: the watchdog, {WATCHDOG_S} s, to 0.05 s)"
    );
    gap
}

/// Runs `attempt` until one gets to the kill, at most [`ATTEMPTS`] times.
fn with_attempts(mut attempt: impl FnMut(usize) -> Result<f64, String>) -> f64 {
    let _one_at_a_time = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let mut early = Vec::new();
    for i in 0..ATTEMPTS {
        match attempt(i) {
            Ok(gap) => return gap,
            Err(why) => {
                eprintln!("attempt {i}: {why}");
                early.push(why);
                std::thread::sleep(Duration::from_secs(1));
            }
        }
    }
    panic!("every attempt ended before the kill: {early:?}");
}

/// `piezolab run` with the open-loop controller against the emulator for 30 s, on
/// the model file `model`.
fn start_run(emu: &Emulator, model: &Path) -> Child {
    Command::new(env!("CARGO_BIN_EXE_piezolab"))
        .arg("run")
        .args(["--backend", &format!("udp://{}", emu.addr)])
        .arg("--model")
        .arg(model)
        .arg("--controller")
        .arg(examples().join("open-loop.json"))
        .args(["--reference", REFERENCE, "--duration-s", "30"])
        // The host's own timing rules are not under test.
        .args(["--max-overruns", "1000000000", "--reply-wait-us", "20000"])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .expect("piezolab run starts")
}

#[test]
fn a_killed_run_process_leaves_the_stage_at_the_safe_output() {
    let dir = tempfile::tempdir().unwrap();
    let model = dir.path().join("host-model.json");
    std::fs::write(&model, host_model().to_string()).unwrap();
    with_attempts(|i| {
        let mut emu = emulator(dir.path(), &format!("run-{i}"));
        let mut run = start_run(&emu, &model);
        let going = a_second_of_commands(&emu);
        if let Err(why) = going {
            let _ = run.kill();
            let _ = run.wait();
            return Err(why);
        }
        if let Some(status) = run.try_wait().unwrap() {
            return Err(format!("the run ended before the kill: {status}"));
        }
        run.kill().unwrap(); // SIGKILL: no STOP, no drop, nothing.
        run.wait().unwrap();
        Ok(safe_output_after_death(&mut emu, "piezolab run"))
    });
}

async fn post(http: &reqwest::Client, url: String, body: Value) -> Value {
    // `json` sends `Content-Type: application/json`; the Host is the server's address.
    let r = http.post(url).json(&body).send().await.unwrap();
    let status = r.status();
    let text = r.text().await.unwrap();
    assert!(status.is_success(), "{status}: {text}");
    serde_json::from_str(&text).unwrap()
}

/// Sets the stage's hard limits on the lab machine (0..10 V), as a device run needs.
fn set_stage_limits(data: &Path, stage: i64) {
    let out = Command::new(env!("CARGO_BIN_EXE_piezolab"))
        .args(["stage", "limits", "--data"])
        .arg(data)
        .args(["--stage", &stage.to_string()])
        .args(["--u-min", "0", "--u-max", "10", "--slew-v-per-s", "10000"])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
}

/// A server on `data` with a 30 s run on the emulator; killed a second into it.
async fn serve_attempt(data: &Path, emu: &mut Emulator) -> Result<f64, String> {
    let http = reqwest::Client::new();
    let mut server = Server::start(data, Some(&data.join("static")));
    let b = server.base.clone();
    let stage = post(&http, format!("{b}/api/stages"), json!({"name": "P-753"})).await;
    set_stage_limits(data, stage["id"].as_i64().unwrap());
    let model = post(
        &http,
        format!("{b}/api/models"),
        json!({"name": "000 stage at 1 kHz", "model": host_model()}),
    )
    .await;
    let config = post(
        &http,
        format!("{b}/api/configs"),
        json!({"name": "open loop", "config": example("open-loop")}),
    )
    .await;
    let run = post(
        &http,
        format!("{b}/api/runs"),
        json!({"stage_id": stage["id"], "model_id": model["id"], "config_id": config["id"],
               "backend": format!("udp://{}", emu.addr),
               "reference": REFERENCE, "duration_s": 30.0}),
    )
    .await;
    let id = run["id"].as_i64().unwrap();
    // Blocking is fine here: nothing else runs on this test's runtime meanwhile.
    let going = a_second_of_commands(emu);
    let now: Value = http
        .get(format!("{b}/api/runs/{id}"))
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    if going.is_err() || now["status"] != "running" {
        return Err(format!(
            "the run ended before the kill: {} ({:?})",
            now["end_reason"], going
        ));
    }
    server.child.kill().unwrap(); // SIGKILL: the loop thread dies with the process.
    server.child.wait().unwrap();
    Ok(safe_output_after_death(emu, "piezolab serve"))
}

#[test]
fn a_killed_server_leaves_the_stage_of_its_udp_run_at_the_safe_output() {
    let dir = tempfile::tempdir().unwrap();
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .unwrap();
    with_attempts(|i| {
        let data = dir.path().join(format!("serve-{i}"));
        std::fs::create_dir_all(&data).unwrap();
        let mut emu = emulator(dir.path(), &format!("serve-{i}"));
        rt.block_on(serve_attempt(&data, &mut emu))
    });
}
