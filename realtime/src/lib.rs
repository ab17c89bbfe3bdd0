//! The real-time loop: the loop thread, DAQ backends (sim, udp, replay, comedi),
//! safety and the lock-free rings to the rest of the program, and a probe of
//! whether the machine can hold a loop's period at all ([`machine`]).
//!
//! **The contract.** Everything allocates in `new`/`start`; [`Engine::tick`] does
//! bounded work and never allocates, locks, blocks, logs, formats or does file I/O.
//! The backend's `read`/`write` are the only device I/O of a tick, each with a
//! bounded wait. Every command passes the [`safety::OutputGuard`]: clamped to the
//! stage's range and moved at most one slew step per sample.
//!
//! ```
//! use control::controller::Controller;
//! use control::linear::DiscreteSs;
//! use control::scenario::HammersteinPlant;
//! use realtime::{Engine, EngineConfig, LoopController, SafetyLimits, SimBackend, SimClock, run_on};
//!
//! /// u = r: the command is the reference (open loop, unit gain).
//! struct Feedthrough;
//! impl Controller for Feedthrough {
//!     fn step(&mut self, r: &[f64], _y: f64) -> f64 { r[0] }
//!     fn reset(&mut self) {}
//! }
//! impl LoopController for Feedthrough {
//!     fn adopt_state(&mut self, _old: &Self) {}
//! }
//!
//! // A first-order stage y(k+1) = 0.5 y(k) + 0.5 u(k) at 5 kHz.
//! let g = DiscreteSs::new(vec![vec![0.5]], vec![0.5], vec![1.0], 0.0, 2e-4).unwrap();
//! let stage = HammersteinPlant::new(None, g);
//! let limits = SafetyLimits::new(0.0, 10.0, 1e5, 0.0).unwrap();
//! let reference = vec![1.0; 1000];
//! let (mut engine, mut links) = Engine::new(
//!     SimBackend::new(stage), Feedthrough, &reference, EngineConfig::new(2e-4, limits),
//! ).unwrap();
//! let reason = run_on(&mut engine, &mut SimClock::new(0), 10);
//! assert!(reason.is_normal());
//! // 1000 samples, then the ramp back to 0 V at the slew limit (20 V/sample here).
//! let samples: Vec<_> = (0..links.samples.slots()).map(|_| links.samples.pop().unwrap()).collect();
//! assert!((samples[999].y - 1.0).abs() < 1e-12);
//! assert_eq!(samples.last().unwrap().u_v, 0.0);
//! ```

pub mod abort;
pub mod backend;
pub mod clock;
pub mod comedi;
pub mod engine;
pub mod estop;
pub mod machine;
pub mod os;
pub mod replay;
pub mod rings;
pub mod runner;
pub mod safety;
pub mod select;
pub mod sim;
pub mod telemetry;
pub mod udp;

pub use abort::{AbortCause, AbortLatch};
pub use backend::{Backend, BackendError, Fault, LinkCounters};
pub use clock::{Clock, MonotonicClock, SimClock};
pub use engine::{Engine, EngineConfig, EngineError, EngineLinks, LoopController, TickStatus};
pub use estop::EStopLatch;
pub use machine::{GapReport, ProbeOptions};
pub use os::{RtReport, RtRequest};
pub use replay::ReplayBackend;
pub use rings::{Bucket, Command, Decimator, MinMaxMean, Sample};
pub use runner::{LoopOptions, LoopThread, PRESETS_HZ, RunError, RunOutcome, run_on};
pub use safety::{EndReason, Guarded, OutputGuard, SafetyError, SafetyLimits, StageLimits};
pub use sim::SimBackend;
pub use telemetry::{Counters, DurationHistogram, DurationSummary, Telemetry};
