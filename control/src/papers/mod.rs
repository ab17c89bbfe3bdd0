//! The reproductions of both papers' experiments on the simulator, as data.
//!
//! Each submodule builds the paper's stage and controllers from the published
//! models, runs the paper's test signals through the scenario runner and returns
//! the simulated values beside the published ones. Formatting is left to the caller.

pub mod ming2018;
pub mod yang2014;

use thiserror::Error;

/// Why a reproduction could not run (a published model or a configuration was refused).
#[derive(Debug, Error)]
#[error("{stage}: {message}")]
pub struct ReproduceError {
    /// Which step failed.
    pub stage: &'static str,
    /// What went wrong.
    pub message: String,
}

/// Wraps any error with the step it happened in.
pub(crate) fn ctx<T, E: std::fmt::Display>(
    stage: &'static str,
    r: Result<T, E>,
) -> Result<T, ReproduceError> {
    r.map_err(|e| ReproduceError {
        stage,
        message: e.to_string(),
    })
}
