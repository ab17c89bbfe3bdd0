//! The `sim` backend: a simulated stage (any `control::scenario::Plant`, e.g. the
//! model file's stage with its extra physics) read and driven once per tick.

use control::scenario::Plant;

use crate::backend::{Backend, BackendError, Fault};

/// A simulated stage behind the [`Backend`] trait.
#[derive(Debug, Clone)]
pub struct SimBackend<P> {
    plant: P,
}

impl<P: Plant + Send> SimBackend<P> {
    /// The backend for `plant`, which starts from its current state.
    pub fn new(plant: P) -> Self {
        Self { plant }
    }

    /// The simulated stage.
    pub fn plant(&self) -> &P {
        &self.plant
    }
}

impl<P: Plant + Send> Backend for SimBackend<P> {
    fn describe(&self) -> String {
        "sim".to_owned()
    }

    fn start(&mut self, _ts_s: f64) -> Result<(), BackendError> {
        Ok(())
    }

    #[inline]
    fn read(&mut self, _seq: u64) -> Result<f64, Fault> {
        Ok(self.plant.measure())
    }

    #[inline]
    fn write(&mut self, _seq: u64, u_v: f64) -> Result<(), Fault> {
        self.plant.apply(u_v);
        Ok(())
    }

    fn stop(&mut self, _u_safe_v: f64) {}
}
