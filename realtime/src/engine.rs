//! The tick: one sample of the loop, from the reading to the recorded sample, with the
//! safety rules applied. No clock and no thread here, so a test can drive it tick by
//! tick; [`crate::runner`] puts it on a thread with a clock.

use std::sync::Arc;

use control::controller::Controller;
use rtrb::{Consumer, Producer, RingBuffer};
use thiserror::Error;

use crate::abort::AbortLatch;
use crate::backend::{Backend, Fault};
use crate::estop::EStopLatch;
use crate::rings::{Bucket, Command, Decimator, Sample, flags};
use crate::safety::{EndReason, Guarded, OutputGuard, SafetyError, SafetyLimits};
use crate::telemetry::{Counter, Telemetry};

/// A controller the loop can run: a [`Controller`] that can be swapped bumplessly.
pub trait LoopController: Controller + Send {
    /// Takes over `old`'s dynamic state (integral, model copy, delay lines) so that the
    /// command stays continuous across a swap. Called inside the tick: no allocation.
    fn adopt_state(&mut self, old: &Self);

    /// Cumulative steps where a constrained MPC fell back to its clamped unconstrained law.
    fn qp_fallbacks(&self) -> u64 {
        0
    }
}

/// Why the engine could not be built.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum EngineError {
    /// The safety limits or the sample time.
    #[error(transparent)]
    Safety(#[from] SafetyError),
    /// The reference has no samples.
    #[error("field `reference`: it has no samples (allowed: at least 1)")]
    EmptyReference,
    /// A reference sample is NaN or infinite.
    #[error("field `reference`: sample {0} is not finite (allowed: finite values)")]
    NonFiniteReference(usize),
    /// The watchdog would never trip, or trips at once.
    #[error("field `watchdog_ticks`: {0} is not allowed (allowed: 1..=1000000)")]
    Watchdog(u32),
    /// A ring size out of range.
    #[error("field `{field}`: {value} is not allowed (allowed: 16..=67108864)")]
    Ring {
        /// Which ring.
        field: &'static str,
        /// The size given.
        value: usize,
    },
}

/// How the engine runs: validated once.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EngineConfig {
    /// Sample time, s.
    pub ts_s: f64,
    /// Output range, slew limit and safe output.
    pub limits: SafetyLimits,
    /// Consecutive ticks without a reading that abort the run ("DAQ timeout").
    pub watchdog_ticks: u32,
    /// Wait for a [`Command::Start`] before following the reference.
    pub start_armed: bool,
    /// Capacity of the full-rate sample ring.
    pub sample_ring: usize,
    /// Capacity of the live-plot bucket ring.
    pub bucket_ring: usize,
    /// Samples per live-plot bucket.
    pub per_bucket: u32,
    /// Capacity of the command ring (and of the ring returning swapped-out controllers).
    pub command_ring: usize,
    /// The sensor's hard range, output unit: a reading outside it ends the run.
    pub y_range: Option<(f64, f64)>,
}

impl EngineConfig {
    /// Defaults for everything but the limits and the sample time: watchdog 20 ticks,
    /// rings for 2^20 samples, 2^14 buckets of 50 samples, 64 commands.
    pub fn new(ts_s: f64, limits: SafetyLimits) -> Self {
        Self {
            ts_s,
            limits,
            watchdog_ticks: 20,
            start_armed: false,
            sample_ring: 1 << 20,
            bucket_ring: 1 << 14,
            per_bucket: 50,
            command_ring: 64,
            y_range: None,
        }
    }

    fn check(&self) -> Result<(), EngineError> {
        if let Some((lo, hi)) = self.y_range
            && !(lo.is_finite() && hi.is_finite() && lo < hi)
        {
            return Err(SafetyError::SensorRange(lo, hi).into());
        }
        if !(1..=1_000_000).contains(&self.watchdog_ticks) {
            return Err(EngineError::Watchdog(self.watchdog_ticks));
        }
        for (field, value) in [
            ("sample_ring", self.sample_ring),
            ("bucket_ring", self.bucket_ring),
            ("command_ring", self.command_ring),
        ] {
            if !(16..=1 << 26).contains(&value) {
                return Err(EngineError::Ring { field, value });
            }
        }
        Ok(())
    }
}

/// The outside ends of the engine's rings.
#[derive(Debug)]
pub struct EngineLinks<C> {
    /// Commands into the loop.
    pub commands: Producer<Command<C>>,
    /// Controllers swapped out, to be dropped outside the loop.
    pub retired: Consumer<Box<C>>,
    /// Every sample, at full rate (for the recorder).
    pub samples: Consumer<Sample>,
    /// Decimated buckets (for live plots).
    pub buckets: Consumer<Bucket>,
    /// The loop's counters and histograms.
    pub telemetry: Arc<Telemetry>,
    /// The e-stop, checked by every tick.
    pub estop: Arc<EStopLatch>,
    /// The abort request (e.g. storage failed), checked by every tick.
    pub abort: Arc<AbortLatch>,
}

/// Where a run is.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Phase {
    Armed,
    Running,
    /// Ramping the output to the safe value, for this reason.
    Ending(EndReason),
    Done(EndReason),
}

/// What one tick left behind.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum TickStatus {
    /// Waiting for the start command.
    Armed,
    /// The run goes on.
    Running,
    /// The run has ended; no further tick does anything.
    Done(EndReason),
}

/// Commands handled per tick at most (bounded work).
const COMMANDS_PER_TICK: usize = 4;

/// The loop's state between ticks: backend, controller, reference, guard and rings.
pub struct Engine<B: Backend, C: LoopController> {
    backend: B,
    controller: Box<C>,
    /// The reference followed by `pad` copies of its last value.
    reference: Vec<f64>,
    n: usize,
    /// The longest preview a controller (also one swapped in later) may read.
    pad: usize,
    guard: OutputGuard,
    cfg: EngineConfig,
    k: u64,
    y_last: f64,
    missing_run: u32,
    phase: Phase,
    swapped: bool,
    decimator: Decimator,
    samples: Producer<Sample>,
    buckets: Producer<Bucket>,
    commands: Consumer<Command<C>>,
    retired: Producer<Box<C>>,
    telemetry: Arc<Telemetry>,
    estop: Arc<EStopLatch>,
    abort: Arc<AbortLatch>,
}

impl<B: Backend, C: LoopController> Engine<B, C> {
    /// An engine that will follow `reference` (output unit, one value per tick; the run
    /// completes after its last sample). Allocates every buffer here.
    pub fn new(
        backend: B,
        controller: C,
        reference: &[f64],
        cfg: EngineConfig,
    ) -> Result<(Self, EngineLinks<C>), EngineError> {
        cfg.check()?;
        let Some(&last) = reference.last() else {
            return Err(EngineError::EmptyReference);
        };
        if let Some(i) = reference.iter().position(|r| !r.is_finite()) {
            return Err(EngineError::NonFiniteReference(i));
        }
        let guard = OutputGuard::new(cfg.limits, cfg.ts_s, cfg.limits.safe_output_v())?;
        // Room for the longest MPC preview, so a swap to a longer horizon needs no
        // new buffer.
        let pad = controller.preview().max(control::controller::MAX_NP);
        let mut padded = Vec::with_capacity(reference.len() + pad);
        padded.extend_from_slice(reference);
        padded.resize(reference.len() + pad, last);
        let (samples_tx, samples_rx) = RingBuffer::new(cfg.sample_ring);
        let (buckets_tx, buckets_rx) = RingBuffer::new(cfg.bucket_ring);
        let (commands_tx, commands_rx) = RingBuffer::new(cfg.command_ring);
        let (retired_tx, retired_rx) = RingBuffer::new(cfg.command_ring);
        let telemetry = Arc::new(Telemetry::new());
        let estop = Arc::new(EStopLatch::new());
        let abort = Arc::new(AbortLatch::new());
        let engine = Self {
            backend,
            controller: Box::new(controller),
            reference: padded,
            n: reference.len(),
            pad,
            guard,
            cfg,
            k: 0,
            y_last: 0.0,
            missing_run: 0,
            phase: if cfg.start_armed {
                Phase::Armed
            } else {
                Phase::Running
            },
            swapped: false,
            decimator: Decimator::new(cfg.per_bucket),
            samples: samples_tx,
            buckets: buckets_tx,
            commands: commands_rx,
            retired: retired_tx,
            telemetry: Arc::clone(&telemetry),
            estop: Arc::clone(&estop),
            abort: Arc::clone(&abort),
        };
        let links = EngineLinks {
            commands: commands_tx,
            retired: retired_rx,
            samples: samples_rx,
            buckets: buckets_rx,
            telemetry,
            estop,
            abort,
        };
        Ok((engine, links))
    }

    /// The backend (e.g. to read its link counters).
    pub fn backend(&self) -> &B {
        &self.backend
    }

    /// The controller now running.
    pub fn controller(&self) -> &C {
        &self.controller
    }

    /// The shared telemetry.
    pub fn telemetry(&self) -> &Arc<Telemetry> {
        &self.telemetry
    }

    /// The configuration.
    pub fn config(&self) -> &EngineConfig {
        &self.cfg
    }

    /// Samples of the reference (the run's length, before the ramp at its end).
    pub fn reference_len(&self) -> usize {
        self.n
    }

    /// Ticks recorded so far.
    pub fn ticks(&self) -> u64 {
        self.k
    }

    /// Prepares the backend; call once before the first tick (may block).
    pub fn start(&mut self) -> Result<(), crate::backend::BackendError> {
        self.backend.start(self.cfg.ts_s)
    }

    /// Ends the run for `reason` from outside the tick's own checks (the runner's
    /// overrun rule); the output then ramps to the safe value. Ignored once ending,
    /// except that an e-stop replaces any other reason.
    pub fn request_end(&mut self, reason: EndReason) {
        match self.phase {
            Phase::Armed | Phase::Running => self.phase = Phase::Ending(reason),
            Phase::Ending(_) if reason == EndReason::EStop => self.phase = Phase::Ending(reason),
            _ => {}
        }
    }

    /// The e-stop latch of this engine (the same one as in its [`EngineLinks`]).
    pub fn estop(&self) -> &Arc<EStopLatch> {
        &self.estop
    }

    /// One sample. Bounded work, no allocation, no lock, no logging.
    pub fn tick(&mut self) -> TickStatus {
        if let Phase::Done(r) = self.phase {
            return TickStatus::Done(r);
        }
        // The e-stop first, then an abort request: no queued command runs once
        // either is set.
        if self.estop.is_set() {
            self.request_end(EndReason::EStop);
        } else if let Some(cause) = self.abort.requested() {
            self.request_end(cause.end_reason());
        } else {
            self.handle_commands();
        }
        match self.phase {
            Phase::Armed => TickStatus::Armed,
            Phase::Running => self.run_step(),
            Phase::Ending(reason) => self.ending_step(reason),
            Phase::Done(r) => TickStatus::Done(r),
        }
    }

    /// Applies up to [`COMMANDS_PER_TICK`] commands.
    fn handle_commands(&mut self) {
        for _ in 0..COMMANDS_PER_TICK {
            // A swap waits in the ring until the retired ring has room, so that no
            // controller is ever dropped (freed) on the loop thread.
            if matches!(self.commands.peek(), Ok(Command::Swap(_))) && self.retired.is_full() {
                return;
            }
            let Ok(cmd) = self.commands.pop() else {
                return;
            };
            match cmd {
                Command::Start => {
                    if self.phase == Phase::Armed {
                        self.phase = Phase::Running;
                    }
                }
                Command::Stop => self.request_end(EndReason::Stopped),
                Command::EStop => self.request_end(EndReason::EStop),
                Command::Swap(mut new) => {
                    new.adopt_state(&self.controller);
                    std::mem::swap(&mut self.controller, &mut new);
                    if self.retired.push(new).is_err() {
                        // Unreachable: room was checked above and only this thread pushes.
                        debug_assert!(false, "retired ring full after the check");
                    }
                    self.swapped = true;
                    self.telemetry.bump(Counter::Swaps);
                }
            }
        }
    }

    #[inline]
    fn reference_at(&self, k: u64) -> f64 {
        let i = (k as usize).min(self.n - 1);
        self.reference[i]
    }

    /// Reads y(k), applying the watchdog and the finiteness rule; returns the value to
    /// use, its flags, and the reason to end (if any).
    #[inline]
    fn read(&mut self) -> (f64, u8, Option<EndReason>) {
        match self.backend.read(self.k) {
            Ok(y) if y.is_finite() => {
                self.y_last = y;
                self.missing_run = 0;
                let outside = self
                    .cfg
                    .y_range
                    .is_some_and(|(lo, hi)| !(lo..=hi).contains(&y));
                (
                    y,
                    0,
                    outside.then_some(EndReason::SensorRange { tick: self.k }),
                )
            }
            Ok(_) => (
                self.y_last,
                flags::MISSING,
                Some(EndReason::NonFiniteReading { tick: self.k }),
            ),
            Err(Fault::NoReply) => {
                self.missing_run += 1;
                self.telemetry.bump(Counter::MissingReadings);
                let end = (self.missing_run >= self.cfg.watchdog_ticks).then_some(
                    EndReason::DaqTimeout {
                        ticks: self.missing_run,
                    },
                );
                (self.y_last, flags::MISSING, end)
            }
            Err(Fault::EndOfData) => (self.y_last, flags::MISSING, Some(EndReason::Completed)),
            Err(Fault::Io(code)) => (
                self.y_last,
                flags::MISSING,
                Some(EndReason::DeviceError { code }),
            ),
        }
    }

    fn run_step(&mut self) -> TickStatus {
        let (y, mut fl, end) = self.read();
        let end = end.or_else(|| (self.k as usize >= self.n).then_some(EndReason::Completed));
        if let Some(reason) = end {
            self.phase = Phase::Ending(reason);
            return self.ramp(y, fl);
        }
        let k = self.k as usize;
        let preview = self.controller.preview().min(self.pad);
        let raw = self.controller.step(&self.reference[k..=k + preview], y);
        if !raw.is_finite() {
            let reason = EndReason::NonFiniteCommand { tick: self.k };
            self.phase = Phase::Ending(reason);
            return self.ramp(y, fl);
        }
        let (u, what) = self.guard.apply(raw);
        match what {
            Guarded::Unchanged => {}
            Guarded::Clamped => {
                fl |= flags::CLAMPED;
                self.telemetry.bump(Counter::Clamped);
            }
            Guarded::SlewLimited => {
                fl |= flags::SLEW_LIMITED;
                self.telemetry.bump(Counter::SlewLimited);
            }
        }
        if let Err(f) = self.backend.write(self.k, u) {
            let reason = match f {
                Fault::Io(code) => EndReason::DeviceError { code },
                Fault::EndOfData => EndReason::Completed,
                Fault::NoReply => EndReason::DaqTimeout { ticks: 1 },
            };
            self.phase = Phase::Ending(reason);
        }
        if self.swapped {
            fl |= flags::SWAPPED;
            self.swapped = false;
        }
        self.telemetry
            .set_qp_fallbacks(self.controller.qp_fallbacks());
        self.record(self.reference_at(self.k), u, y, fl);
        TickStatus::Running
    }

    fn ending_step(&mut self, reason: EndReason) -> TickStatus {
        let (y, fl, _) = self.read();
        self.phase = Phase::Ending(reason);
        self.ramp(y, fl)
    }

    /// One step of the ramp to the safe output; the run is done when it is reached.
    fn ramp(&mut self, y: f64, fl: u8) -> TickStatus {
        let Phase::Ending(reason) = self.phase else {
            return TickStatus::Running;
        };
        let (u, reached) = self.guard.ramp_to_safe();
        // Best effort: the device may already be gone (its watchdog then acts).
        let _ = self.backend.write(self.k, u);
        if self.estop.is_set() {
            self.estop.mark_applied();
        }
        self.record(self.reference_at(self.k), u, y, fl | flags::ENDING);
        if reached {
            self.phase = Phase::Done(reason);
            TickStatus::Done(reason)
        } else {
            TickStatus::Running
        }
    }

    #[inline]
    fn record(&mut self, r: f64, u_v: f64, y: f64, fl: u8) {
        let s = Sample {
            k: self.k,
            r,
            u_v,
            y,
            flags: fl,
        };
        if self.samples.push(s).is_err() {
            self.telemetry.bump(Counter::SamplesDropped);
        }
        if let Some(b) = self.decimator.push(&s)
            && self.buckets.push(b).is_err()
        {
            self.telemetry.bump(Counter::BucketsDropped);
        }
        self.telemetry.bump(Counter::Ticks);
        self.k += 1;
    }

    /// After the last tick (outside the loop): flushes the partial bucket and stops the
    /// backend at the safe output.
    pub fn finish(&mut self) {
        if let Some(b) = self.decimator.flush()
            && self.buckets.push(b).is_err()
        {
            self.telemetry.bump(Counter::BucketsDropped);
        }
        self.backend.stop(self.cfg.limits.safe_output_v());
    }
}

impl LoopController for control::controller_config::ConfiguredController {
    /// A swap across kinds or sample times starts the new controller from rest; what
    /// was kept is the controller's business (`ConfiguredController::adopt_state`).
    fn adopt_state(&mut self, old: &Self) {
        if control::controller_config::ConfiguredController::adopt_state(self, old).is_err() {
            control::controller::Controller::reset(self);
        }
    }

    fn qp_fallbacks(&self) -> u64 {
        control::controller_config::ConfiguredController::qp_fallbacks(self)
    }
}
