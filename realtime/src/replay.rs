//! The `replay` backend, for dry runs: readings come from a recording, and the
//! commands the loop sends are kept beside the recorded ones for comparison.

use crate::backend::{Backend, BackendError, Fault};

/// Readings from a recording; the run ends when they do.
#[derive(Debug, Clone)]
pub struct ReplayBackend {
    y: Vec<f64>,
    recorded_u_v: Option<Vec<f64>>,
    max_u_deviation_v: f64,
    writes: u64,
}

impl ReplayBackend {
    /// Replays the readings `y`; `recorded_u_v`, if given, is compared with each command.
    pub fn new(y: Vec<f64>, recorded_u_v: Option<Vec<f64>>) -> Result<Self, BackendError> {
        if y.is_empty() {
            return Err(BackendError::Config {
                field: "y",
                message: "the recording has no samples (allowed: at least 1)".into(),
            });
        }
        if let Some(u) = &recorded_u_v
            && u.len() != y.len()
        {
            return Err(BackendError::Config {
                field: "u",
                message: format!(
                    "{} samples, but y has {} (allowed: as many as y)",
                    u.len(),
                    y.len()
                ),
            });
        }
        Ok(Self {
            y,
            recorded_u_v,
            max_u_deviation_v: 0.0,
            writes: 0,
        })
    }

    /// The largest |u sent − u recorded| so far, V (0 without a recorded input).
    pub fn max_u_deviation_v(&self) -> f64 {
        self.max_u_deviation_v
    }

    /// Commands received.
    pub fn writes(&self) -> u64 {
        self.writes
    }
}

impl Backend for ReplayBackend {
    fn describe(&self) -> String {
        format!("replay ({} samples)", self.y.len())
    }

    fn start(&mut self, _ts_s: f64) -> Result<(), BackendError> {
        self.max_u_deviation_v = 0.0;
        self.writes = 0;
        Ok(())
    }

    #[inline]
    fn read(&mut self, seq: u64) -> Result<f64, Fault> {
        self.y.get(seq as usize).copied().ok_or(Fault::EndOfData)
    }

    #[inline]
    fn write(&mut self, seq: u64, u_v: f64) -> Result<(), Fault> {
        self.writes += 1;
        if let Some(u) = self.recorded_u_v.as_ref().and_then(|u| u.get(seq as usize)) {
            self.max_u_deviation_v = self.max_u_deviation_v.max((u - u_v).abs());
        }
        Ok(())
    }

    fn stop(&mut self, _u_safe_v: f64) {}
}
