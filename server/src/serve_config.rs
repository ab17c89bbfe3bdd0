//! `piezolab serve --config FILE`: the server's settings in a TOML file (address, data
//! directory, token requirement, allowed hosts, stages' hard limits, job workers, log
//! format). A flag wins over its environment variable, which wins over the file,
//! which wins over the built-in default. A key the file does not know is refused,
//! with its line.

use std::net::SocketAddr;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use realtime::StageLimits;
use serde::Deserialize;

use crate::serve_cmd::LogFormat;

/// The file's contents; every key optional.
#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ServeFile {
    /// Where to listen (`--addr`).
    pub addr: Option<SocketAddr>,
    /// The data directory (`--data`).
    pub data: Option<PathBuf>,
    /// Serve the dashboard from this folder (`--static`).
    #[serde(rename = "static")]
    pub static_dir: Option<PathBuf>,
    /// Ask for a bearer token even on loopback (`--require-token`).
    pub require_token: Option<bool>,
    /// Host names that reach the server besides `localhost` and its address
    /// (`--allowed-host`); a request's `Origin` passes when its host is allowed.
    #[serde(default)]
    pub allowed_hosts: Vec<String>,
    /// Identification, diagnosis and tuning jobs run at once (default: one per core
    /// but one).
    pub job_workers: Option<usize>,
    /// `text` or `json` (`--log-format`).
    pub log_format: Option<LogFormat>,
    /// Stages' hard limits, stored at start-up as `piezolab stage limits` stores them.
    #[serde(default)]
    pub stage_limits: Vec<StageLimitsEntry>,
}

/// One `[[stage_limits]]` table.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StageLimitsEntry {
    /// The stage's id (GET /api/stages).
    pub stage: i64,
    /// Lowest output, V.
    pub u_min_v: f64,
    /// Highest output, V.
    pub u_max_v: f64,
    /// Fastest change of the output, V/s.
    pub slew_v_per_s: f64,
    /// The output a run leaves the stage at, V.
    pub safe_output_v: Option<f64>,
    /// The sensor's lowest reading, output unit (with `y_max`).
    pub y_min: Option<f64>,
    /// The sensor's highest reading, output unit (with `y_min`).
    pub y_max: Option<f64>,
}

impl StageLimitsEntry {
    /// The stage's id and its limits (checked when they are stored).
    pub fn limits(&self) -> (i64, StageLimits) {
        (
            self.stage,
            StageLimits {
                u_min_v: self.u_min_v,
                u_max_v: self.u_max_v,
                slew_v_per_s: self.slew_v_per_s,
                safe_output_v: self.safe_output_v,
                y_range: self.y_min.zip(self.y_max),
            },
        )
    }
}

/// Reads and checks `path`; an unknown key or a wrong type names its line.
pub fn read(path: &Path) -> Result<ServeFile> {
    let text = std::fs::read_to_string(path)
        .with_context(|| format!("reading the config file {}", path.display()))?;
    let file: ServeFile = toml::from_str(&text)
        .map_err(|e| anyhow::anyhow!("in the config file {}: {e}", path.display()))?;
    for entry in &file.stage_limits {
        if entry.y_min.is_some() != entry.y_max.is_some() {
            anyhow::bail!(
                "in the config file {}: stage {}: `y_min` and `y_max` go together",
                path.display(),
                entry.stage
            );
        }
    }
    if file.job_workers == Some(0) {
        anyhow::bail!(
            "in the config file {}: `job_workers` = 0 is not allowed (allowed: 1 or more)",
            path.display()
        );
    }
    Ok(file)
}
