//! The real-time loop: the loop thread, DAQ backends (sim, udp, replay, comedi),
//! safety and the lock-free rings to the rest of the program.
//!
//! The contract: everything allocates in `new`/`start`; a tick does bounded work and
//! never allocates, locks, blocks, logs, formats or does file I/O. The backend's
//! `read`/`write` are the only device I/O of a tick, each with a bounded wait.

pub mod backend;
pub mod comedi;
pub mod udp;

pub use backend::{Backend, BackendError, Fault, LinkCounters};
