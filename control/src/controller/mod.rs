//! Controllers of both papers behind one per-sample [`Controller`] trait.
//!
//! A controller is called once per sample with the reference window and the
//! measured output, and returns the actuator command. Every controller allocates
//! in its constructor only; `step` does bounded work and never allocates (except
//! the constrained MPC on its clarabel reference backend).
//!
//! Timing convention shared with the scenario runner and every internal model:
//! at sample `k` the sensor reads `y(k) = C x(k) + D u(k−1)`, the controller then
//! computes `u(k)`, and the plant advances `x(k+1) = A x(k) + B u(k)`.
//!
//! Building blocks: [`feedforward`] (000 eq 6, 001 eq 3), [`creep`] (the found creep
//! inverted in the command path), [`mpc`] (000 eqs 17-25),
//! [`integral`] (000 eqs 28-29), [`pi`] (001 Table 1), [`shaper`] (001 eqs 4-6),
//! [`smith`] (001 eq 10); compositions in [`loops`].

pub mod creep;
pub mod feedforward;
pub mod integral;
pub mod loops;
pub mod mpc;
mod mpc_qp;
pub mod pi;
pub mod shaper;
pub mod smith;

pub use creep::CreepCompensator;
pub use feedforward::{
    DirectInverse, FfFront, HysteresisCompensator, InverseMultiplicativeFf,
    InverseMultiplicativeFfError,
};
pub use integral::{IntegralCompensator, IntegralConfig, IntegralConfigError};
pub use loops::{
    AdoptError, Adoption, Handover, MpcLoop, MpcLoopError, OpenLoop, OpenLoopError, PiLoop,
    PiLoopError,
};
pub use mpc::{
    MAX_NP, Mpc, MpcConfig, MpcConfigError, MpcConstraints, MpcConstraintsError, MpcError,
    MpcStepOutcome, QpBackend,
};
pub use mpc_qp::MAX_QP_ITERATIONS;
pub use pi::{Pi, PiConfig, PiConfigError};
pub use shaper::{
    DelayMode, MAX_DELAY_SAMPLES, ZvShaper, ZvShaperDesign, ZvShaperDesignError, ZvShaperError,
};
pub use smith::SmithPredictor;

/// One discrete-time controller, stepped once per sample.
pub trait Controller {
    /// How many future reference samples `r(k+1) ..= r(k+N)` the controller reads (0 for none).
    fn preview(&self) -> usize {
        0
    }

    /// Computes `u(k)` from the reference window and the measurement `y(k)`.
    ///
    /// `r[0]` is `r(k)` and `r[i]` is `r(k+i)`; `r.len() == 1 + self.preview()`.
    fn step(&mut self, r: &[f64], y: f64) -> f64;

    /// Returns every internal state to its initial value.
    fn reset(&mut self);
}
