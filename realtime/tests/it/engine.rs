//! The engine tick by tick: end reasons, the watchdog, the e-stop, the stop ramp,
//! the armed start, and the bumpless swap.

use control::controller::Controller;
use realtime::rings::flags;
use realtime::{
    Backend, BackendError, Command, EndReason, Engine, EngineConfig, Fault, LoopController,
    SafetyLimits, TickStatus,
};

use crate::common::drain;

const TS_S: f64 = 1e-3;

/// A stage whose reading is the last command; it can go silent, fail, or read NaN.
struct Echo {
    last_u: f64,
    silent_from: u64,
    nan_at: Option<u64>,
    io_error_at: Option<u64>,
}

impl Echo {
    fn new() -> Self {
        Self {
            last_u: 0.0,
            silent_from: u64::MAX,
            nan_at: None,
            io_error_at: None,
        }
    }
}

impl Backend for Echo {
    fn describe(&self) -> String {
        "echo".into()
    }
    fn start(&mut self, _ts_s: f64) -> Result<(), BackendError> {
        Ok(())
    }
    fn read(&mut self, seq: u64) -> Result<f64, Fault> {
        if self.io_error_at == Some(seq) {
            return Err(Fault::Io(5));
        }
        if seq >= self.silent_from {
            return Err(Fault::NoReply);
        }
        if self.nan_at == Some(seq) {
            return Ok(f64::NAN);
        }
        Ok(self.last_u)
    }
    fn write(&mut self, _seq: u64, u_v: f64) -> Result<(), Fault> {
        self.last_u = u_v;
        Ok(())
    }
    fn stop(&mut self, u_safe_v: f64) {
        self.last_u = u_safe_v;
    }
}

/// u = kp·e + xi with xi += ki·e: a PI controller with visible state.
struct TestPi {
    kp: f64,
    ki: f64,
    xi: f64,
    nan_at_step: Option<u32>,
    steps: u32,
}

impl TestPi {
    fn new(kp: f64, ki: f64) -> Self {
        Self {
            kp,
            ki,
            xi: 0.0,
            nan_at_step: None,
            steps: 0,
        }
    }
}

impl Controller for TestPi {
    fn step(&mut self, r: &[f64], y: f64) -> f64 {
        self.steps += 1;
        if self.nan_at_step == Some(self.steps) {
            return f64::NAN;
        }
        let e = r[0] - y;
        self.xi += self.ki * e;
        self.kp * e + self.xi
    }
    fn reset(&mut self) {
        self.xi = 0.0;
    }
}

impl LoopController for TestPi {
    /// Bumpless: keep u continuous by taking the old command's integral part.
    fn adopt_state(&mut self, old: &Self) {
        self.xi = old.xi;
    }
}

fn limits() -> SafetyLimits {
    SafetyLimits::new(0.0, 10.0, 1000.0, 0.0).expect("limits")
}

fn engine(
    backend: Echo,
    c: TestPi,
    n: usize,
) -> (Engine<Echo, TestPi>, realtime::EngineLinks<TestPi>) {
    Engine::new(backend, c, &vec![5.0; n], EngineConfig::new(TS_S, limits())).expect("engine")
}

fn run_to_end(e: &mut Engine<Echo, TestPi>) -> EndReason {
    for _ in 0..100_000 {
        if let TickStatus::Done(r) = e.tick() {
            return r;
        }
    }
    panic!("the run did not end");
}

#[test]
fn watchdog_ends_the_run_as_a_daq_timeout_and_keeps_the_samples() {
    let mut b = Echo::new();
    b.silent_from = 300;
    let (mut e, mut links) = engine(b, TestPi::new(0.1, 0.05), 10_000);
    let reason = run_to_end(&mut e);
    assert_eq!(reason, EndReason::DaqTimeout { ticks: 20 });
    assert_eq!(
        reason.to_string(),
        "aborted: DAQ timeout (20 ticks without a reading)"
    );
    let s = drain(&mut links);
    // 300 good ticks, 19 held readings, then the ramp from the last command to 0 V.
    assert!(s[..300].iter().all(|s| s.flags & flags::MISSING == 0));
    assert!(s[300..319].iter().all(|s| s.flags & flags::MISSING != 0));
    assert!(s[319..].iter().all(|s| s.flags & flags::ENDING != 0));
    assert_eq!(s.last().map(|s| s.u_v), Some(0.0));
    assert_eq!(
        links.telemetry.counters().missing_readings as usize,
        s.len() - 300
    );
    // Every tick is in the ring, numbered without a gap.
    assert!(s.iter().enumerate().all(|(i, s)| s.k == i as u64));
}

#[test]
fn e_stop_ramps_to_the_safe_output_from_the_next_tick_at_the_slew_limit() {
    let (mut e, mut links) = engine(Echo::new(), TestPi::new(0.1, 0.05), 10_000);
    for _ in 0..500 {
        e.tick();
    }
    // A stop and a gain swap are queued; the e-stop, set after them, goes first.
    links.commands.push(Command::Stop).expect("room");
    assert!(links.estop.trip(std::time::Instant::now()));
    assert_eq!(run_to_end(&mut e), EndReason::EStop);
    let s = drain(&mut links);
    assert!(s[499].u_v > 1.0, "the loop had moved the output");
    let step = 1000.0 * TS_S;
    // Tick 500 is already the first step of the ramp: down by one slew step.
    assert!(s[500].flags & flags::ENDING != 0);
    assert!(
        (s[499].u_v - s[500].u_v - step).abs() < 1e-12,
        "{} {}",
        s[499].u_v,
        s[500].u_v
    );
    for w in s.windows(2) {
        assert!((w[1].u_v - w[0].u_v).abs() <= step + 1e-12);
    }
    assert_eq!(s.last().map(|s| s.u_v), Some(0.0));
    let ramp = s.len() - 500;
    assert_eq!(
        ramp,
        (s[499].u_v / step).ceil() as usize,
        "whole steps to 0 V"
    );
    assert!(links.estop.applied() && links.estop.latency().is_some());
    // The ring's own e-stop command does the same.
    let (mut e, mut links) = engine(Echo::new(), TestPi::new(0.1, 0.05), 10_000);
    for _ in 0..500 {
        e.tick();
    }
    links.commands.push(Command::EStop).expect("room");
    assert_eq!(run_to_end(&mut e), EndReason::EStop);
    assert_eq!(drain(&mut links).last().map(|s| s.u_v), Some(0.0));
}

#[test]
fn stop_ramps_down_at_the_slew_limit() {
    let (mut e, mut links) = engine(Echo::new(), TestPi::new(0.1, 0.05), 10_000);
    for _ in 0..500 {
        e.tick();
    }
    links.commands.push(Command::Stop).expect("room");
    assert_eq!(run_to_end(&mut e), EndReason::Stopped);
    let s = drain(&mut links);
    let step = 1000.0 * TS_S;
    for w in s.windows(2) {
        assert!((w[1].u_v - w[0].u_v).abs() <= step + 1e-12);
    }
    assert_eq!(s.last().map(|s| s.u_v), Some(0.0));
}

#[test]
fn an_armed_loop_waits_for_start() {
    let mut cfg = EngineConfig::new(TS_S, limits());
    cfg.start_armed = true;
    let (mut e, mut links) =
        Engine::new(Echo::new(), TestPi::new(0.1, 0.05), &[5.0; 100], cfg).expect("engine");
    for _ in 0..50 {
        assert_eq!(e.tick(), TickStatus::Armed);
    }
    assert_eq!(links.samples.slots(), 0);
    links.commands.push(Command::Start).expect("room");
    assert_eq!(run_to_end(&mut e), EndReason::Completed);
    assert!(drain(&mut links).len() >= 100);
}

#[test]
fn non_finite_command_reading_and_device_errors_end_the_run_with_their_reason() {
    let mut c = TestPi::new(0.1, 0.05);
    c.nan_at_step = Some(42);
    let (mut e, _l) = engine(Echo::new(), c, 1000);
    assert_eq!(run_to_end(&mut e), EndReason::NonFiniteCommand { tick: 41 });

    let mut b = Echo::new();
    b.nan_at = Some(7);
    let (mut e, _l) = engine(b, TestPi::new(0.1, 0.05), 1000);
    assert_eq!(run_to_end(&mut e), EndReason::NonFiniteReading { tick: 7 });

    let mut b = Echo::new();
    b.io_error_at = Some(9);
    let (mut e, _l) = engine(b, TestPi::new(0.1, 0.05), 1000);
    let r = run_to_end(&mut e);
    assert_eq!(r, EndReason::DeviceError { code: 5 });
    assert!(r.to_string().starts_with("aborted: device error"), "{r}");
}

#[test]
fn a_swap_applies_at_a_sample_boundary_and_keeps_the_integral_state() {
    let (mut e, mut links) = engine(Echo::new(), TestPi::new(0.0, 0.01), 10_000);
    for _ in 0..2000 {
        e.tick();
    }
    let before = e.controller().xi;
    assert!(before > 1.0);
    links
        .commands
        .push(Command::Swap(Box::new(TestPi::new(0.0, 0.02))))
        .expect("room");
    e.tick();
    assert_eq!(e.controller().ki, 0.02);
    let s = drain(&mut links);
    let swapped: Vec<_> = s.iter().filter(|s| s.flags & flags::SWAPPED != 0).collect();
    assert_eq!(swapped.len(), 1);
    // With kp = 0, u = xi: continuous across the swap (one integral step apart).
    let (a, b) = (s[1999].u_v, s[2000].u_v);
    assert!((b - a).abs() < 0.02 * 5.0 + 1e-12, "{a} → {b}");
    // The old controller comes back for dropping outside the loop.
    let old = links.retired.pop().expect("retired");
    assert_eq!(old.ki, 0.01);
    assert_eq!(links.telemetry.counters().swaps, 1);
}

#[test]
fn a_swap_waits_while_the_retired_ring_is_full() {
    let mut cfg = EngineConfig::new(TS_S, limits());
    cfg.command_ring = 16;
    let (mut e, mut links) =
        Engine::new(Echo::new(), TestPi::new(0.0, 0.01), &[5.0; 10_000], cfg).expect("engine");
    for i in 0..16 {
        links
            .commands
            .push(Command::Swap(Box::new(TestPi::new(0.0, i as f64))))
            .expect("room");
    }
    for _ in 0..10 {
        e.tick();
    }
    // 16 swaps fill the retired ring; nothing was freed on the loop thread.
    assert_eq!(links.retired.slots(), 16);
    links
        .commands
        .push(Command::Swap(Box::new(TestPi::new(0.0, 99.0))))
        .expect("room");
    e.tick();
    assert_eq!(e.controller().ki, 15.0, "the 17th swap waits");
    drop(links.retired.pop());
    e.tick();
    assert_eq!(e.controller().ki, 99.0);
}
