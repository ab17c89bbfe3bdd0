//! The real-time loop: the loop thread, DAQ backends (sim, udp, replay, comedi),
//! safety and the lock-free rings to the rest of the program.
//!
//! This crate is empty so far: the loop arrives with its own issue. It exists so
//! that the workspace has its final shape and the dependency direction
//! `control <- realtime <- server` is fixed from the start.
