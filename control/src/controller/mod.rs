//! Controllers of both papers behind one per-sample [`Controller`] trait.
//!
//! A controller is called once per sample with the reference window and the
//! measured output, and returns the actuator command. Every controller allocates
//! in its constructor only; `step` does bounded work and never allocates.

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
