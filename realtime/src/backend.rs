//! Where samples come from and go to: the stage behind one small trait.
//!
//! The loop calls [`Backend::read`] and then [`Backend::write`] once per tick, so a
//! backend sees the crate's timing convention directly: at tick k, `read(k)` returns
//! the reading `y(k)` (for a device, the reply to command k − 1), the controller
//! computes `u(k)`, and `write(k, u)` sends it. Swapping the simulator for a DAQ
//! changes the constructor call and nothing else.

use thiserror::Error;

/// Why a backend could not be opened, started or stopped (outside the tick).
#[derive(Debug, Error)]
pub enum BackendError {
    /// A setting out of range, with the field and what is allowed.
    #[error("field `{field}`: {message}")]
    Config {
        /// The setting.
        field: &'static str,
        /// What is wrong and what is allowed.
        message: String,
    },
    /// The device or library is not there (e.g. libcomedi not installed).
    #[error("{0}")]
    Unavailable(String),
    /// An operating-system error (socket, device file).
    #[error("{context}: {source}")]
    Io {
        /// What was being done.
        context: String,
        /// The OS error.
        source: std::io::Error,
    },
}

/// What went wrong in one tick's exchange: small and `Copy`, recorded, never a panic.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Fault {
    /// No reading arrived for this tick within the backend's wait budget.
    NoReply,
    /// The replay ran out of samples: the run ends normally.
    EndOfData,
    /// An OS error code from the device or socket.
    Io(i32),
}

/// The stage, simulated or real, seen from the loop.
///
/// `start` and `stop` run outside the tick and may block and allocate; `read` and
/// `write` run inside it and must do bounded work without allocating.
pub trait Backend: Send {
    /// A short description for status lines, e.g. `sim`, `udp://127.0.0.1:9000`.
    fn describe(&self) -> String;

    /// Prepares a run at sample time `ts_s`; the next `read(0)` is the reading before
    /// any command.
    fn start(&mut self, ts_s: f64) -> Result<(), BackendError>;

    /// The reading `y(k)` for tick `seq`, in the model's output unit.
    fn read(&mut self, seq: u64) -> Result<f64, Fault>;

    /// Sends the command `u(k)` (volts) of tick `seq`.
    fn write(&mut self, seq: u64, u_v: f64) -> Result<(), Fault>;

    /// Drives the output to `u_safe_v` and releases the device; called once after
    /// the last tick, whatever ended the run.
    fn stop(&mut self, u_safe_v: f64);

    /// Counters the backend keeps itself (lost or out-of-order replies), for telemetry.
    fn link_counters(&self) -> LinkCounters {
        LinkCounters::default()
    }
}

/// Counters of a device link; all zero for a backend without one.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct LinkCounters {
    /// Replies that never arrived for their tick.
    pub lost: u64,
    /// Replies that arrived for an older sequence number and were discarded.
    pub stale: u64,
    /// Datagrams that did not decode (wrong size, magic or version).
    pub malformed: u64,
}
