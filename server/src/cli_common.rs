//! Command-line pieces that several subcommands share: which columns of a recording
//! are time, input and output, the fit window, and reading/writing model files.

use anyhow::{Context, Result, bail};
use clap::Args;
use control::model::{Model, ModelFile};
pub use server::identify::{new_model_file, range_of};
pub use server::identify_dynamics::default_segment;
use server::recording::{Mapping, Recording, TimeUnit, read_recording};
use std::path::{Path, PathBuf};

/// Where a recording's sampling instants come from.
#[derive(Debug, Clone, Args)]
pub struct TimeArgs {
    /// Name of the time column (CSV header or MAT variable).
    #[arg(long, default_value = "t", conflicts_with = "sample_rate_hz")]
    pub time: String,
    /// Unit of the time column: s, ms or us.
    #[arg(long, default_value = "s")]
    pub time_unit: String,
    /// The recording has no time column: its samples are this many per second apart.
    #[arg(long)]
    pub sample_rate_hz: Option<f64>,
}

/// Which columns of the recording hold time, input and output, and their units.
#[derive(Debug, Clone, Args)]
pub struct MappingArgs {
    #[command(flatten)]
    pub time: TimeArgs,
    /// Name of the input (command) column.
    #[arg(long, default_value = "u")]
    pub input: String,
    /// Name of the output (sensor) column.
    #[arg(long, default_value = "y")]
    pub output: String,
    /// Unit of the input column.
    #[arg(long, default_value = "V")]
    pub input_unit: String,
    /// Unit of the output column.
    #[arg(long, default_value = "um")]
    pub output_unit: String,
}

impl MappingArgs {
    /// The recording mapping these arguments describe.
    pub fn mapping(&self) -> Result<Mapping> {
        let m = match self.time.sample_rate_hz {
            Some(fs) => Mapping::sample_rate(fs, &self.input, &self.output),
            None => {
                let unit: TimeUnit = self
                    .time
                    .time_unit
                    .parse()
                    .map_err(|e| anyhow::anyhow!("option `--time-unit`: {e}"))?;
                Mapping::time_column(&self.time.time, &self.input, &self.output)
                    .with_time_unit(unit)
            }
        };
        Ok(m.with_units(&self.input_unit, &self.output_unit))
    }

    /// Reads the columns `names` of `path` as further inputs (the other actuators'
    /// commands), each through this mapping with it in the input's place, so they are
    /// checked and aligned as the input is.
    pub fn read_others(&self, path: &Path, names: &[String]) -> Result<Vec<Vec<f64>>> {
        names
            .iter()
            .map(|name| {
                let mut m = self.mapping()?;
                m.input.name = name.clone();
                let rec = read_recording(path, &m).with_context(|| {
                    format!("reading the other input `{name}` of {}", path.display())
                })?;
                Ok(rec
                    .values(name)
                    .context("the recording has no such input column")?
                    .to_vec())
            })
            .collect()
    }

    /// Whether the recording at `path` has a column `name` (read with this mapping's
    /// time base).
    pub fn has_column(&self, path: &Path, name: &str) -> bool {
        self.read_others(path, &[name.to_owned()]).is_ok()
    }

    /// Reads `path` with this mapping: `(recording, u, y)`.
    pub fn read(&self, path: &Path) -> Result<(Recording, Vec<f64>, Vec<f64>)> {
        let rec = read_recording(path, &self.mapping()?)
            .with_context(|| format!("reading the recording {}", path.display()))?;
        let u = rec
            .values(&self.input)
            .context("the recording has no input column")?
            .to_vec();
        let y = rec
            .values(&self.output)
            .context("the recording has no output column")?
            .to_vec();
        Ok((rec, u, y))
    }
}

/// A time window of a recording, in seconds from its first sample's time.
#[derive(Debug, Clone, Args)]
pub struct WindowArgs {
    /// Fit from this time on (s, in the recording's time base).
    #[arg(long)]
    pub fit_from_s: Option<f64>,
    /// Fit up to this time (s); the rest of the recording validates the model.
    #[arg(long)]
    pub fit_to_s: Option<f64>,
}

impl WindowArgs {
    /// The sample range `[start, end)` of `rec` the window covers.
    pub fn range(&self, rec: &Recording) -> Result<std::ops::Range<usize>> {
        let n = rec.len();
        let index = |t: f64, name: &str| -> Result<usize> {
            if !t.is_finite() {
                bail!("option `--{name}`: {t} is not allowed (allowed: a finite time)");
            }
            let k = ((t - rec.t0_s()) * rec.sample_rate_hz()).round();
            Ok(k.clamp(0.0, n as f64) as usize)
        };
        let start = self.fit_from_s.map_or(Ok(0), |t| index(t, "fit-from-s"))?;
        let end = self.fit_to_s.map_or(Ok(n), |t| index(t, "fit-to-s"))?;
        if end < start + 2 {
            bail!(
                "options `--fit-from-s`/`--fit-to-s`: the window holds {} samples (allowed: at least 2 of the recording's {n}, from t = {} s to {} s)",
                end.saturating_sub(start),
                rec.t0_s(),
                rec.time_at_s(n - 1)
            );
        }
        Ok(start..end)
    }
}

/// Reads and validates a model file.
pub fn read_model(path: &Path) -> Result<Model> {
    let text = std::fs::read_to_string(path)
        .with_context(|| format!("reading the model file {}", path.display()))?;
    Model::from_json(&text).with_context(|| format!("in the model file {}", path.display()))
}

/// Validates `file` and writes it to `path`.
pub fn write_model(file: ModelFile, path: &PathBuf) -> Result<Model> {
    let model = Model::new(file).context("the identified model does not validate")?;
    std::fs::write(path, model.to_json() + "\n")
        .with_context(|| format!("writing the model file {}", path.display()))?;
    Ok(model)
}

/// Which columns of an input-only recording hold time and the input.
#[derive(Debug, Clone, Args)]
pub struct InputMappingArgs {
    #[command(flatten)]
    pub time: TimeArgs,
    /// Name of the input (command) column.
    #[arg(long, default_value = "u")]
    pub input_column: String,
    /// Unit of the input column.
    #[arg(long, default_value = "V")]
    pub input_unit: String,
}

impl InputMappingArgs {
    /// Reads the column `name` of `path` through this mapping in the input's place
    /// (another actuator's command, checked and aligned as the input is).
    pub fn read_column(&self, path: &Path, name: &str) -> Result<Vec<f64>> {
        let other = Self {
            input_column: name.to_owned(),
            ..self.clone()
        };
        other
            .read(path)
            .map(|(_, _, v)| v)
            .with_context(|| format!("reading the other input `{name}`"))
    }

    /// Reads `path`: `(sample_rate_hz, t0_s, u)`; the file needs no output column.
    pub fn read(&self, path: &Path) -> Result<(f64, f64, Vec<f64>)> {
        let full = MappingArgs {
            time: self.time.clone(),
            input: self.input_column.clone(),
            output: String::new(),
            input_unit: self.input_unit.clone(),
            output_unit: String::new(),
        };
        let mut mapping = full.mapping()?;
        mapping.output = None;
        let rec = read_recording(path, &mapping)
            .with_context(|| format!("reading the recording {}", path.display()))?;
        let (sample_rate_hz, t0_s) = (rec.sample_rate_hz(), rec.t0_s());
        // A mapped read without output holds the input alone; it is moved, not copied.
        let u = rec
            .into_columns()
            .into_iter()
            .find(|c| c.name() == self.input_column)
            .context("the recording has no input column")?
            .into_values();
        Ok((sample_rate_hz, t0_s, u))
    }
}

/// What a loop thread asks of the OS (`piezolab run` and `piezolab serve`).
#[derive(Debug, Clone, Args)]
pub struct RtArgs {
    /// Ask for SCHED_FIFO at this priority (1..=99).
    #[arg(long)]
    pub rt_priority: Option<i32>,
    /// Pin the loop thread to this CPU.
    #[arg(long)]
    pub cpu: Option<usize>,
    /// Lock the process's memory (no page faults in the loop).
    #[arg(long)]
    pub lock_memory: bool,
}

impl RtArgs {
    /// The request these arguments make.
    pub fn request(&self) -> realtime::RtRequest {
        realtime::RtRequest {
            priority: self.rt_priority,
            cpu: self.cpu,
            lock_memory: self.lock_memory,
        }
    }
}
