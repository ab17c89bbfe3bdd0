//! The loop thread: absolute deadlines from the sample rate, the engine's tick at each,
//! lateness and compute time into the telemetry, and the overrun rule.
//!
//! A panic in the loop (a controller's bug, a backend's) does not leave the stage
//! where it was: [`run_on`] catches the unwind, ramps the output to the safe value on
//! the engine's own ending path (no controller involved), stops the backend there and
//! reports [`EndReason::Panicked`]; the engine is handed back as after any run.

use std::panic::{AssertUnwindSafe, catch_unwind};
use std::sync::mpsc;
use std::thread::JoinHandle;

use thiserror::Error;

use crate::backend::{Backend, BackendError};
use crate::clock::{Clock, MonotonicClock};
use crate::engine::{Engine, LoopController, TickStatus};
use crate::os::{RtReport, RtRequest};
use crate::safety::EndReason;

/// How the loop thread runs.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LoopOptions {
    /// Consecutive missed deadlines that abort the run.
    pub max_consecutive_overruns: u32,
    /// Spin this long before each deadline instead of sleeping, ns (the start, when
    /// `adapt_spin`); at most half the period is spun, so the thread sleeps in every
    /// period (a SCHED_FIFO thread that never sleeps is throttled by the kernel for
    /// 50 ms each second).
    pub spin_ns: u64,
    /// Adapt the spin to how late this machine's sleeps end (their 99th percentile,
    /// within 2 µs and half the period; `clock::MonotonicClock::adaptive`).
    pub adapt_spin: bool,
    /// Priority, affinity and memory locking to ask for.
    pub rt: RtRequest,
}

impl Default for LoopOptions {
    /// 10 consecutive overruns abort; spin the last 30 µs at first, then as long as
    /// the sleeps overshoot; no OS requests.
    fn default() -> Self {
        Self {
            max_consecutive_overruns: 10,
            spin_ns: 30_000,
            adapt_spin: true,
            rt: RtRequest::default(),
        }
    }
}

/// The sample rates of the papers: 000 ran at 5 kHz, 001 at 20 kHz.
pub const PRESETS_HZ: [f64; 2] = [5_000.0, 20_000.0];

/// Why the loop could not start.
#[derive(Debug, Error)]
pub enum RunError {
    /// The backend failed to start.
    #[error("starting the backend: {0}")]
    Backend(#[from] BackendError),
    /// The OS refused a thread.
    #[error("spawning the loop thread: {0}")]
    Thread(std::io::Error),
    /// The loop thread ended before it reported.
    #[error("the loop thread ended before starting")]
    Lost,
}

/// How a run ended, with the engine handed back for inspection.
pub struct RunOutcome<B: Backend, C: LoopController> {
    /// Why it ended.
    pub reason: EndReason,
    /// The engine after [`Engine::finish`].
    pub engine: Engine<B, C>,
}

/// Runs `engine` on the calling thread with `clock` until the run ends, then stops the
/// backend at the safe output ([`Engine::finish`]).
///
/// Deadlines are absolute: tick k is due at `t0 + k·period`, so lateness never
/// accumulates. A tick whose work ends after the next deadline is a missed deadline;
/// `max_consecutive_overruns` of them in a row end the run.
///
/// A panic inside a tick ends the run with [`EndReason::Panicked`]: the ticks go on,
/// on the same clock, with the run ending (the output ramps to the safe value at the
/// slew limit and is recorded, as for any abort); if a tick panics again, the ramp is
/// left to the backend's `stop`. A panic in `finish` is caught too (the output is then
/// as the backend left it, and a dropped `UdpBackend` still sends `STOP`).
pub fn run_on<B: Backend, C: LoopController, K: Clock>(
    engine: &mut Engine<B, C>,
    clock: &mut K,
    max_consecutive_overruns: u32,
) -> EndReason {
    let reason = match catch_unwind(AssertUnwindSafe(|| {
        tick_loop(engine, clock, max_consecutive_overruns)
    })) {
        Ok(reason) => reason,
        Err(_) => ramp_after_panic(engine, clock),
    };
    let finished = catch_unwind(AssertUnwindSafe(|| engine.finish())).is_ok();
    if finished {
        reason
    } else {
        EndReason::Panicked {
            tick: engine.ticks(),
        }
    }
}

/// After a tick panicked at tick k: ends the run and ticks on to the safe output.
fn ramp_after_panic<B: Backend, C: LoopController, K: Clock>(
    engine: &mut Engine<B, C>,
    clock: &mut K,
) -> EndReason {
    let reason = EndReason::Panicked {
        tick: engine.ticks(),
    };
    engine.request_end(reason);
    // A second panic (the backend's own read or write) stops the ramp; `finish` then
    // sends the safe output by `stop`.
    let _ = catch_unwind(AssertUnwindSafe(|| tick_loop(engine, clock, u32::MAX)));
    reason
}

/// The ticks at their deadlines until the engine is done.
fn tick_loop<B: Backend, C: LoopController, K: Clock>(
    engine: &mut Engine<B, C>,
    clock: &mut K,
    max_consecutive_overruns: u32,
) -> EndReason {
    let period_ns = (engine.config().ts_s * 1e9).round() as u64;
    let telemetry = std::sync::Arc::clone(engine.telemetry());
    let mut deadline = clock.now_ns() + period_ns;
    let mut overruns = 0u32;
    loop {
        clock.wait_until(deadline);
        let woke = clock.now_ns();
        telemetry.set_spin_ns(clock.spin_ns());
        let status = engine.tick();
        let done = clock.now_ns();
        if !matches!(status, TickStatus::Armed) {
            telemetry.lateness.record(woke.saturating_sub(deadline));
            telemetry.compute.record(done.saturating_sub(woke));
        }
        if let TickStatus::Done(reason) = status {
            return reason;
        }
        deadline += period_ns;
        if done > deadline {
            telemetry.bump(crate::telemetry::Counter::MissedDeadlines);
            overruns += 1;
            if overruns >= max_consecutive_overruns {
                engine.request_end(EndReason::Overruns {
                    consecutive: overruns,
                });
            }
        } else {
            overruns = 0;
        }
    }
}

/// The loop's clock: the spin of `options`, at most half the period `ts_s`.
fn loop_clock(options: &LoopOptions, ts_s: f64) -> MonotonicClock {
    let period_ns = (ts_s * 1e9) as u64;
    let max_spin_ns = period_ns / 2;
    if options.adapt_spin {
        MonotonicClock::adaptive(options.spin_ns.min(max_spin_ns), max_spin_ns)
    } else {
        MonotonicClock::new(options.spin_ns.min(max_spin_ns))
    }
}

/// A running loop thread.
pub struct LoopThread<B: Backend, C: LoopController> {
    /// What the OS granted the thread.
    pub os: RtReport,
    handle: JoinHandle<RunOutcome<B, C>>,
}

impl<B: Backend + 'static, C: LoopController + 'static> LoopThread<B, C> {
    /// Starts the backend and the loop thread with the monotonic clock.
    ///
    /// Returns once the thread has applied the OS requests; the rings were handed out
    /// by [`Engine::new`]. A panic on the thread before the loop (applying the OS
    /// requests) stops the backend at the safe output and ends the run as
    /// [`EndReason::Panicked`] at tick 0 (or, before the report, [`RunError::Lost`]).
    pub fn spawn(mut engine: Engine<B, C>, options: LoopOptions) -> Result<Self, RunError> {
        engine.start()?;
        let (report_tx, report_rx) = mpsc::sync_channel(1);
        let handle = std::thread::Builder::new()
            .name("piezolab-loop".into())
            .spawn(move || {
                let ts_s = engine.config().ts_s;
                let setup = catch_unwind(AssertUnwindSafe(|| {
                    let report = crate::os::apply(&options.rt);
                    let _ = report_tx.send(report);
                    loop_clock(&options, ts_s)
                }));
                let reason = match setup {
                    Ok(mut clock) => {
                        run_on(&mut engine, &mut clock, options.max_consecutive_overruns)
                    }
                    Err(_) => {
                        let _ = catch_unwind(AssertUnwindSafe(|| engine.finish()));
                        EndReason::Panicked { tick: 0 }
                    }
                };
                RunOutcome { reason, engine }
            })
            .map_err(RunError::Thread)?;
        let os = report_rx.recv().map_err(|_| RunError::Lost)?;
        Ok(Self { os, handle })
    }

    /// Whether the run has ended.
    pub fn is_finished(&self) -> bool {
        self.handle.is_finished()
    }

    /// Waits for the end of the run. A panic of the loop is an outcome
    /// ([`EndReason::Panicked`], with the engine); only a panic while handling a panic
    /// (which has no engine to hand back) is resumed here.
    pub fn join(self) -> RunOutcome<B, C> {
        match self.handle.join() {
            Ok(outcome) => outcome,
            Err(panic) => std::panic::resume_unwind(panic),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::clock::SimClock;
    use crate::engine::EngineConfig;
    use crate::rings::flags;
    use crate::safety::SafetyLimits;
    use crate::udp::protocol::{MAX_LEN, Message, decode, encode};
    use crate::udp::{UdpBackend, UdpOptions};
    use control::controller::Controller;
    use std::net::UdpSocket;

    /// Commands 8 V until tick `at`, where it panics (a controller with a bug).
    struct PanicAt {
        at: u64,
        k: u64,
    }

    impl Controller for PanicAt {
        fn step(&mut self, _r: &[f64], _y: f64) -> f64 {
            assert!(self.k != self.at, "the controller's bug at tick {}", self.k);
            self.k += 1;
            8.0
        }
        fn reset(&mut self) {
            self.k = 0;
        }
    }

    impl LoopController for PanicAt {
        fn adopt_state(&mut self, _old: &Self) {}
    }

    /// 0..10 V, 2 V per 1 ms sample, safe output 1.5 V; a 1000-sample reference.
    fn config() -> EngineConfig {
        let limits = SafetyLimits::new(0.0, 10.0, 2000.0, 1.5).expect("limits");
        EngineConfig::new(1e-3, limits)
    }

    /// What the fake device heard: the START, every command's value, the STOP.
    type Heard = (Message, Vec<f64>, Option<Message>);

    /// A device on a loopback socket: READY with y = 0, REPLY y = u / 2 to every
    /// command, until a STOP (or 2 s of silence).
    fn device() -> (std::net::SocketAddr, std::thread::JoinHandle<Heard>) {
        let sock = UdpSocket::bind("127.0.0.1:0").unwrap();
        let addr = sock.local_addr().unwrap();
        let h = std::thread::spawn(move || {
            sock.set_read_timeout(Some(std::time::Duration::from_secs(2)))
                .unwrap();
            let (mut buf, mut out) = ([0u8; 64], [0u8; MAX_LEN]);
            let (mut start, mut commands) = (None, Vec::new());
            while let Ok((n, from)) = sock.recv_from(&mut buf) {
                let reply = match decode(&buf[..n]).unwrap() {
                    m @ Message::Start { session, .. } => {
                        start = Some(m);
                        Message::Ready {
                            session,
                            flags: 0,
                            y: 0.0,
                            device_time_ns: 0,
                        }
                    }
                    Message::Command { session, seq, u_v } => {
                        commands.push(u_v);
                        Message::Reply {
                            session,
                            flags: 0,
                            seq,
                            y: u_v / 2.0,
                            device_time_ns: seq,
                        }
                    }
                    stop @ Message::Stop { .. } => return (start.unwrap(), commands, Some(stop)),
                    other => panic!("{other:?}"),
                };
                let n = encode(&reply, &mut out);
                sock.send_to(&out[..n], from).unwrap();
            }
            (start.unwrap(), commands, None)
        });
        (addr, h)
    }

    #[test]
    fn a_panicking_controller_on_udp_ramps_to_the_safe_output_and_the_device_hears_stop() {
        let (addr, dev) = device();
        let options = UdpOptions {
            reply_wait_us: 300_000,
            start_timeout_ms: 2000,
            watchdog_periods: 20,
            safe_output_v: 1.5,
        };
        let backend = UdpBackend::connect(addr, options).unwrap();
        let (engine, mut links) =
            Engine::new(backend, PanicAt { at: 50, k: 0 }, &[5.0; 1000], config()).unwrap();
        let loop_options = LoopOptions {
            max_consecutive_overruns: u32::MAX,
            ..LoopOptions::default()
        };
        let outcome = LoopThread::spawn(engine, loop_options).unwrap().join();
        assert_eq!(outcome.reason, EndReason::Panicked { tick: 50 });
        assert_eq!(
            outcome.reason.to_string(),
            "aborted: the loop panicked (at tick 50)"
        );
        let (start, commands, stop) = dev.join().unwrap();
        // The device knew the safe output and its watchdog (20 periods of 1 ms) from START.
        let Message::Start {
            watchdog_ns,
            u_safe_v,
            ..
        } = start
        else {
            unreachable!()
        };
        assert_eq!((watchdog_ns, u_safe_v), (20_000_000, 1.5));
        // 50 commands slewed up from 1.5 V to 8 V, then the ramp down to 1.5 V, 2 V per
        // sample, and STOP at 1.5 V after the last command.
        let mut up = vec![3.5, 5.5, 7.5];
        up.resize(50, 8.0);
        assert_eq!(commands[..50], up[..]);
        assert_eq!(commands[50..], [6.0, 4.0, 2.0, 1.5]);
        assert_eq!(
            stop,
            Some(Message::Stop {
                session: outcome.engine.backend().session(),
                seq: 54,
                u_safe_v: 1.5,
            })
        );
        // The ramp is recorded as the end of the run; the engine is back.
        let mut samples = Vec::new();
        while let Ok(s) = links.samples.pop() {
            samples.push(s);
        }
        assert_eq!(samples.len(), 54);
        assert!(samples[50..].iter().all(|s| s.flags & flags::ENDING != 0));
        assert_eq!(outcome.engine.ticks(), 54);
        // After the STOP of `finish`, dropping the backend sends nothing more (the
        // device thread has returned; a second STOP would go nowhere unnoticed, so
        // `UdpBackend`'s own tests check that).
        drop(outcome);
    }

    /// A backend that reads y = 0 and whose `read` panics from tick `at` on (a
    /// backend's bug); it keeps what it was told to write and where it was stopped.
    struct BrokenRead {
        at: u64,
        writes: Vec<f64>,
        stopped: Option<f64>,
    }

    impl Backend for BrokenRead {
        fn describe(&self) -> String {
            "broken".into()
        }
        fn start(&mut self, _ts_s: f64) -> Result<(), BackendError> {
            Ok(())
        }
        fn read(&mut self, seq: u64) -> Result<f64, crate::Fault> {
            assert!(seq < self.at, "the backend's bug at tick {seq}");
            Ok(0.0)
        }
        fn write(&mut self, _seq: u64, u_v: f64) -> Result<(), crate::Fault> {
            self.writes.push(u_v);
            Ok(())
        }
        fn stop(&mut self, u_safe_v: f64) {
            self.stopped = Some(u_safe_v);
        }
    }

    #[test]
    fn a_panic_during_the_ramp_leaves_the_safe_output_to_stop() {
        let backend = BrokenRead {
            at: 7,
            writes: Vec::with_capacity(64),
            stopped: None,
        };
        let (mut engine, _links) =
            Engine::new(backend, PanicAt { at: 5, k: 0 }, &[5.0; 1000], config()).unwrap();
        let reason = run_on(&mut engine, &mut SimClock::new(0), 10);
        // The controller panicked at tick 5; the ramp's read at tick 7 panicked too, so
        // the ramp stopped at 4 V and `stop` took the output to 1.5 V.
        assert_eq!(reason, EndReason::Panicked { tick: 5 });
        let b = engine.backend();
        assert_eq!(b.writes, [3.5, 5.5, 7.5, 8.0, 8.0, 6.0, 4.0]);
        assert_eq!(b.stopped, Some(1.5));
    }
}
