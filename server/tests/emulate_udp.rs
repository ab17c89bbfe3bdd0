//! `piezolab emulate` as a process, driven by `realtime::udp::UdpBackend` over real
//! loopback UDP: its readings against `SimulatedStage` run in-process on the same
//! model and extra physics, a dead device, a lossy link and malformed datagrams; and
//! driven by a raw socket that goes silent, its watchdog and its `--record` file.

use control::model::Model;
use control::model::extra::parse_extra_physics;
use control::plants::ming2018_repaired;
use control::scenario::Plant;
use control::stage::SimulatedStage;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use realtime::udp::protocol::{MAX_LEN, Message, decode, encode};
use realtime::udp::{UdpBackend, UdpOptions};
use realtime::{Backend, Fault};
use std::io::{BufRead, BufReader, Read};
use std::net::{SocketAddr, UdpSocket};
use std::path::{Path, PathBuf};
use std::process::{Child, ChildStdout, Command, Stdio};
use std::time::{Duration, Instant};

const EXTRA: &str = "input_saturation:min=0.2,max=9.8;slew_rate_limit:v_per_s=4000;\
    input_delay:samples=2;unmodeled_resonance:freq_hz=800,zeta=0.05,gain=0.02;\
    creep:tau_s=0.5,gain=0.05;gain_error:factor=1.02;sensor_drift:um_per_s=0.01,initial_um=0.1;\
    sensor_noise:rms=0.001,seed=3";

/// Table 1's P-I and 000's repaired dynamics at 5 kHz, written to a model file.
fn model_file(dir: &Path) -> (PathBuf, Model) {
    let g = ming2018_repaired();
    let rows: Vec<Vec<f64>> = g.a_flat().chunks(g.order()).map(<[f64]>::to_vec).collect();
    let h = control::hysteresis::PrandtlIshlinskii::ming2018_table1();
    let text = serde_json::json!({
        "format": "piezolab.model/1", "sample_rate_hz": 5000.0,
        "input": {"unit": "V", "min": 0.0, "max": 10.0}, "output": {"unit": "V"},
        "hysteresis": {"kind": "prandtl_ishlinskii", "thresholds": h.thresholds(), "weights": h.weights()},
        "dynamics": {"kind": "discrete_state_space", "a": rows, "b": g.b_flat(), "c": g.c_flat(), "d": g.d()},
    })
    .to_string();
    let path = dir.join("stage.json");
    std::fs::write(&path, &text).unwrap();
    // Read back from the file, as the emulator does.
    let model = Model::from_json(&std::fs::read_to_string(&path).unwrap()).unwrap();
    (path, model)
}

/// A running emulator; killed when dropped, unless it already exited.
struct Emulator {
    child: Child,
    stdout: BufReader<ChildStdout>,
    addr: SocketAddr,
    first_lines: Vec<String>,
}

impl Emulator {
    fn spawn(args: &[&str]) -> Self {
        let mut child = Command::new(env!("CARGO_BIN_EXE_piezolab"))
            .arg("emulate")
            .args(["--listen", "127.0.0.1:0"])
            .args(args)
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit())
            .spawn()
            .expect("the piezolab binary runs");
        let mut stdout = BufReader::new(child.stdout.take().unwrap());
        let mut first_lines = Vec::new();
        let addr = loop {
            let mut line = String::new();
            assert!(
                stdout.read_line(&mut line).unwrap() > 0,
                "emulate exited before listening: {first_lines:?}"
            );
            if let Some(a) = line.trim().strip_prefix("listening on ") {
                break a.parse().unwrap();
            }
            first_lines.push(line);
        };
        Self {
            child,
            stdout,
            addr,
            first_lines,
        }
    }

    /// Waits (at most 10 s) for the process to exit after STOP; returns the rest of stdout.
    fn finish(mut self) -> String {
        let t0 = Instant::now();
        let status = loop {
            if let Some(s) = self.child.try_wait().unwrap() {
                break s;
            }
            assert!(
                t0.elapsed() < Duration::from_secs(10),
                "emulate did not exit on STOP"
            );
            std::thread::sleep(Duration::from_millis(10));
        };
        assert!(status.success(), "{status}");
        let mut rest = String::new();
        self.stdout.read_to_string(&mut rest).unwrap();
        rest
    }
}

impl Drop for Emulator {
    fn drop(&mut self) {
        if let Ok(None) = self.child.try_wait() {
            let _ = self.child.kill();
            let _ = self.child.wait();
        }
    }
}

fn backend(addr: SocketAddr, reply_wait_us: u64) -> UdpBackend {
    UdpBackend::connect(
        addr,
        UdpOptions {
            reply_wait_us,
            start_timeout_ms: 5000,
            // Ten seconds at 5 kHz: a loaded machine never trips it by a stall.
            watchdog_periods: 50_000,
            safe_output_v: 0.0,
        },
    )
    .unwrap()
}

/// The open-loop input: a 5 Hz sine over most of the range.
fn u_at(k: u64) -> f64 {
    5.0 + 4.5 * (2.0 * std::f64::consts::PI * 5.0 * k as f64 / 5000.0).sin()
}

/// Runs `n` ticks in lockstep; returns each tick's reading (or fault) and the
/// in-process stage's reading for the same tick.
fn drive(b: &mut UdpBackend, stage: &mut SimulatedStage, n: u64) -> Vec<(Result<f64, Fault>, f64)> {
    b.start(2e-4).unwrap();
    stage.reset();
    let mut out = Vec::with_capacity(n as usize);
    for k in 0..n {
        out.push((b.read(k), stage.measure()));
        let u = u_at(k);
        b.write(k, u).unwrap();
        stage.apply(u);
    }
    out
}

fn summary_count(summary: &str, what: &str) -> u64 {
    let i = summary
        .find(&format!(" {what}"))
        .unwrap_or_else(|| panic!("{summary}"));
    let before = summary[..i].rsplit(' ').next().unwrap();
    before.parse().unwrap()
}

#[test]
fn readings_over_udp_equal_the_in_process_stage_to_the_bit() {
    let dir = tempfile::tempdir().unwrap();
    let (path, model) = model_file(dir.path());
    let extra = parse_extra_physics(EXTRA).unwrap();
    // The extra physics as a JSON file, the same objects as a model's extensions.
    let extra_path = dir.path().join("extra.json");
    std::fs::write(
        &extra_path,
        control::model::extra::extra_physics_to_json(&extra),
    )
    .unwrap();
    let emu = Emulator::spawn(&[
        "--model",
        path.to_str().unwrap(),
        "--extra-physics",
        extra_path.to_str().unwrap(),
    ]);
    assert!(
        emu.first_lines
            .iter()
            .any(|l| l.contains("creep:tau_s=0.5")),
        "{:?}",
        emu.first_lines
    );
    let truth = model.with_extra(&extra).unwrap();
    let mut stage = SimulatedStage::new(&truth);
    let mut b = backend(emu.addr, 200_000);
    let n = 4000;
    let run = drive(&mut b, &mut stage, n);
    // A second run on the same emulator starts from rest again.
    let again = drive(&mut b, &mut stage, 300);
    b.stop(0.0);
    let summary = emu.finish();
    for (k, (got, want)) in run.iter().chain(&again).enumerate() {
        let got = got.unwrap_or_else(|f| panic!("tick {k}: {f:?}"));
        assert_eq!(got.to_bits(), want.to_bits(), "tick {k}: {got} vs {want}");
    }
    // Stale (in the second run's counters): the first run's last reply, never read,
    // if it arrives after `start` drained the socket; and a second READY if a slow
    // emulator (on a loaded machine) answered a re-sent START.
    let c = b.link_counters();
    let extra_starts = summary_count(&summary, "starts") - 2;
    assert_eq!((c.lost, c.malformed), (0, 0), "{c:?}");
    assert!(c.stale <= 1 + extra_starts, "{c:?} {summary}");
    assert_eq!(summary_count(&summary, "commands"), n + 300);
    assert_eq!(summary_count(&summary, "malformed"), 0);
}

#[test]
fn a_dead_device_gives_no_reply_from_the_tick_after_its_last_reply() {
    let dir = tempfile::tempdir().unwrap();
    let (path, model) = model_file(dir.path());
    let emu = Emulator::spawn(&[
        "--model",
        path.to_str().unwrap(),
        "--extra-physics",
        EXTRA,
        "--drop-from-seq",
        "500",
    ]);
    let mut stage = SimulatedStage::new(
        &model
            .with_extra(&parse_extra_physics(EXTRA).unwrap())
            .unwrap(),
    );
    let mut b = backend(emu.addr, 20_000);
    let run = drive(&mut b, &mut stage, 600);
    b.stop(0.0);
    let summary = emu.finish();
    // Reply 499 carries y(500); command 500 is the first unanswered one.
    for (k, (got, want)) in run.iter().enumerate() {
        if k <= 500 {
            assert_eq!(got.map(f64::to_bits), Ok(want.to_bits()), "tick {k}");
        } else {
            assert_eq!(*got, Err(Fault::NoReply), "tick {k}");
        }
    }
    assert_eq!(b.link_counters().lost, 99);
    // Only a second READY (a re-sent START on a loaded machine) can be stale.
    assert!(b.link_counters().stale < summary_count(&summary, "starts"));
    assert_eq!(summary_count(&summary, "dropped"), 100);
    assert_eq!(summary_count(&summary, "replies"), 500);
}

#[test]
fn a_lossy_link_loses_the_seeded_replies_and_the_stage_still_advances() {
    let dir = tempfile::tempdir().unwrap();
    let (path, model) = model_file(dir.path());
    let emu = Emulator::spawn(&[
        "--model",
        path.to_str().unwrap(),
        "--loss-probability",
        "0.1",
        "--seed",
        "11",
    ]);
    let mut stage = SimulatedStage::new(&model);
    let mut b = backend(emu.addr, 20_000);
    let n = 1000;
    let run = drive(&mut b, &mut stage, n);
    b.stop(0.0);
    emu.finish();
    // The emulator draws one ChaCha8 Bernoulli(0.1) per command, seeded with 11.
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let lost: Vec<bool> = (0..n).map(|_| rng.random_bool(0.1)).collect();
    let n_lost = lost[..n as usize - 1].iter().filter(|&&l| l).count() as u64;
    assert!((60..=140).contains(&n_lost), "{n_lost}");
    for (k, (got, want)) in run.iter().enumerate().skip(1) {
        if lost[k - 1] {
            assert_eq!(*got, Err(Fault::NoReply), "tick {k}");
        } else {
            // A lost reply does not stop the stage: later readings still agree.
            assert_eq!(got.map(f64::to_bits), Ok(want.to_bits()), "tick {k}");
        }
    }
    assert_eq!(b.link_counters().lost, n_lost);
}

#[test]
fn malformed_datagrams_are_counted_and_ignored() {
    let dir = tempfile::tempdir().unwrap();
    let (path, model) = model_file(dir.path());
    let emu = Emulator::spawn(&["--model", path.to_str().unwrap()]);
    let stranger = UdpSocket::bind("127.0.0.1:0").unwrap();
    let mut cmd = [0u8; MAX_LEN];
    let len = encode(
        &Message::Command {
            session: 1,
            seq: 0,
            u_v: 1.0,
        },
        &mut cmd,
    );
    // A version-1 command: refused by a version-2 device.
    let mut wrong_version = cmd;
    wrong_version[2] = 1;
    let mut wrong_magic = cmd;
    wrong_magic[0] = b'Q';
    let mut nan = cmd;
    nan[16..24].copy_from_slice(&f64::NAN.to_le_bytes());
    let garbage: Vec<&[u8]> = vec![
        b"",
        b"hello",
        &wrong_version[..len],
        &wrong_magic[..len],
        &cmd[..len - 1],
        &nan[..len],
        &[0xFF; 200],
    ];
    for g in &garbage {
        stranger.send_to(g, emu.addr).unwrap();
    }
    // A well-formed command outside any run is ignored, not applied.
    stranger.send_to(&cmd[..len], emu.addr).unwrap();
    let mut stage = SimulatedStage::new(&model);
    let mut b = backend(emu.addr, 200_000);
    b.start(2e-4).unwrap();
    let mut k = 0;
    for _ in 0..3 {
        for _ in 0..200 {
            let y = b.read(k).unwrap();
            assert_eq!(y.to_bits(), stage.measure().to_bits(), "tick {k}");
            b.write(k, u_at(k)).unwrap();
            stage.apply(u_at(k));
            k += 1;
        }
        // More garbage in the middle of the run, and a forged command of another host.
        stranger.send_to(b"\x50\x5A\x01\x03", emu.addr).unwrap();
        stranger.send_to(&cmd[..len], emu.addr).unwrap();
    }
    b.stop(0.0);
    let summary = emu.finish();
    assert_eq!(
        summary_count(&summary, "malformed"),
        garbage.len() as u64 + 3,
        "{summary}"
    );
    assert_eq!(summary_count(&summary, "ignored"), 4, "{summary}");
    assert_eq!(summary_count(&summary, "commands"), 600, "{summary}");
}

#[test]
fn bad_options_are_refused_with_the_option_named() {
    let dir = tempfile::tempdir().unwrap();
    let (path, _) = model_file(dir.path());
    let run = |args: &[&str]| {
        Command::new(env!("CARGO_BIN_EXE_piezolab"))
            .args([
                "emulate",
                "--listen",
                "127.0.0.1:0",
                "--model",
                path.to_str().unwrap(),
            ])
            .args(args)
            .output()
            .unwrap()
    };
    for (args, expect) in [
        (
            &["--loss-probability", "1.5"][..],
            "option `--loss-probability`: 1.5 is not allowed (allowed: 0..=1)",
        ),
        (
            &["--extra-physics", "creep:tau_s=1"][..],
            "key `gain` is missing",
        ),
        (
            &["--extra-physics", "creep:tau_s=1001,gain=1"][..],
            "field `extra[0].tau_s`: 1001 is not allowed (allowed: 0.005..=1000)",
        ),
        (
            &["--extra-physics", "missing.json"][..],
            "option `--extra-physics`: no file missing.json",
        ),
    ] {
        let o = run(args);
        assert!(!o.status.success());
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(
            err.contains(expect),
            "{args:?}: expected `{expect}` in {err}"
        );
    }
}

/// A host on a raw socket: sends `msg` to `to` and returns the answer, if one comes
/// within `wait`.
fn exchange(sock: &UdpSocket, to: SocketAddr, msg: &Message, wait: Duration) -> Option<Message> {
    let mut buf = [0u8; MAX_LEN];
    let n = encode(msg, &mut buf);
    sock.send_to(&buf[..n], to).unwrap();
    sock.set_read_timeout(Some(wait)).unwrap();
    let mut rx = [0u8; 64];
    let n = sock.recv(&mut rx).ok()?;
    Some(decode(&rx[..n]).unwrap())
}

/// The rows `t,u_applied,y` of a `--record` file.
fn record_rows(path: &Path) -> Vec<[f64; 3]> {
    let text = std::fs::read_to_string(path).unwrap();
    let mut lines = text.lines();
    assert_eq!(lines.next(), Some("t,u_applied,y"));
    lines
        .map(|l| {
            let v: Vec<f64> = l.split(',').map(|x| x.parse().unwrap()).collect();
            [v[0], v[1], v[2]]
        })
        .collect()
}

#[test]
fn a_silent_host_trips_the_watchdog_to_the_safe_output_and_a_new_start_is_served() {
    let dir = tempfile::tempdir().unwrap();
    let (path, model) = model_file(dir.path());
    let rec = dir.path().join("applied.csv");
    let emu = Emulator::spawn(&[
        "--model",
        path.to_str().unwrap(),
        "--record",
        rec.to_str().unwrap(),
    ]);
    let host = UdpSocket::bind("127.0.0.1:0").unwrap();
    let wait = Duration::from_secs(5);
    // A watchdog of 100 ms (500 periods of 200 µs): far above a loaded machine's
    // stalls between two commands, and the safe output 0.5 V.
    let start = |session| Message::Start {
        session,
        ts_s: 2e-4,
        watchdog_ns: 100_000_000,
        u_safe_v: 0.5,
    };
    assert!(matches!(
        exchange(&host, emu.addr, &start(9), wait),
        Some(Message::Ready { session: 9, .. })
    ));
    let mut stage = SimulatedStage::new(&model);
    let mut replies = Vec::new();
    for seq in 0..5 {
        let cmd = Message::Command {
            session: 9,
            seq,
            u_v: 6.0,
        };
        let Some(Message::Reply { y, .. }) = exchange(&host, emu.addr, &cmd, wait) else {
            panic!("no reply to command {seq}");
        };
        stage.apply(6.0);
        assert_eq!(y.to_bits(), stage.measure().to_bits());
        replies.push(y);
    }
    // The host goes silent: within the watchdog (and a loaded machine's slack) the
    // record ends with the safe row.
    let t0 = Instant::now();
    let rows = loop {
        let rows = record_rows(&rec);
        if rows.len() == 6 {
            break rows;
        }
        assert!(t0.elapsed() < Duration::from_secs(10), "{rows:?}");
        std::thread::sleep(Duration::from_millis(5));
    };
    for (row, y) in rows.iter().zip(&replies) {
        assert_eq!((row[1], row[2].to_bits()), (6.0, y.to_bits()), "{rows:?}");
    }
    // The safe row: 0.5 V applied for one sample of the stage, 100 ms (plus the
    // wake-up) after the last command.
    stage.apply(0.5);
    let [t_safe, u_safe, y_safe] = rows[5];
    assert_eq!((u_safe, y_safe.to_bits()), (0.5, stage.measure().to_bits()));
    let silent = t_safe - rows[4][0];
    assert!((0.1..0.5).contains(&silent), "{silent} s, {rows:?}");
    // A late command of the tripped run is not applied and not answered.
    let late = Message::Command {
        session: 9,
        seq: 5,
        u_v: 6.0,
    };
    assert_eq!(
        exchange(&host, emu.addr, &late, Duration::from_millis(300)),
        None
    );
    // The emulator is still there: a new START opens a new run.
    assert!(matches!(
        exchange(&host, emu.addr, &start(10), wait),
        Some(Message::Ready { session: 10, .. })
    ));
    let cmd = Message::Command {
        session: 10,
        seq: 0,
        u_v: 3.0,
    };
    assert!(matches!(
        exchange(&host, emu.addr, &cmd, wait),
        Some(Message::Reply { seq: 0, .. })
    ));
    let stop = Message::Stop {
        session: 10,
        seq: 1,
        u_safe_v: 0.5,
    };
    assert_eq!(
        exchange(&host, emu.addr, &stop, Duration::from_millis(100)),
        None
    );
    let summary = emu.finish();
    assert!(
        summary.contains("watchdog tripped: no command for"),
        "{summary}"
    );
    assert_eq!(summary_count(&summary, "watchdog trips"), 1, "{summary}");
    assert_eq!(summary_count(&summary, "starts"), 2, "{summary}");
    assert_eq!(summary_count(&summary, "commands"), 6, "{summary}");
    assert_eq!(summary_count(&summary, "ignored"), 1, "{summary}");
    // The second run's command, then the STOP's safe row, both flushed by the exit.
    let rows = record_rows(&rec);
    assert_eq!(rows.len(), 8, "{rows:?}");
    assert_eq!((rows[6][1], rows[7][1]), (3.0, 0.5));
    assert!(
        rows[6][0] < rows[5][0],
        "the second run's clock starts again"
    );
}
