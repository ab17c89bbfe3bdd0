//! Integration tests of the real-time loop: the engine tick by tick, the runner with
//! simulated and real clocks, and the loop against the scenario runner.

mod common;
mod engine;
mod equivalence;
mod guard_property;
mod runner;
