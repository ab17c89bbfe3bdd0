//! JSON recordings, `piezolab.recording/1`:
//!
//! ```json
//! {"format": "piezolab.recording/1", "sample_rate_hz": 5000.0, "t0_s": 0.0,
//!  "columns": [{"name": "u", "unit": "V", "values": [0.0, 0.5]},
//!              {"name": "y", "unit": "um", "values": [0.0, 0.1]}]}
//! ```
//!
//! Every key is required and unknown keys are rejected. Floats are parsed exactly and
//! written as the shortest decimal that reads back to the same `f64`, so a write and a
//! read give the same bits.

use std::io::{BufWriter, Write};
use std::path::Path;

use serde::{Deserialize, Serialize};
use thiserror::Error;

use super::{Column, Mapping, Recording, RecordingError, WriteError, create_file};

/// The value of the `format` key.
pub const FORMAT: &str = "piezolab.recording/1";

/// Why JSON content is not a valid recording.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum JsonError {
    /// Not JSON, or not this shape (a missing or unknown key, a wrong type).
    #[error("field `{path}`: {message}")]
    Syntax {
        /// Where: `columns[1].values[37]`, or `.` for the top level.
        path: String,
        /// What serde found, with the line and column in the text.
        message: String,
    },
    /// A `format` other than [`FORMAT`].
    #[error("field `format`: {0:?} is not allowed (allowed: \"piezolab.recording/1\")")]
    Format(String),
    /// No column of the mapped name.
    #[error("field `columns`: no column named `{name}` for the {role} (columns: {})", available.join(", "))]
    MissingColumn {
        /// `input` or `output`.
        role: &'static str,
        /// The name the mapping asks for.
        name: String,
        /// The file's column names.
        available: Vec<String>,
    },
    /// The content does not make a valid recording.
    #[error(transparent)]
    Recording(#[from] RecordingError),
}

#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct JsonRecording {
    format: String,
    sample_rate_hz: f64,
    t0_s: f64,
    columns: Vec<JsonColumn>,
}

#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct JsonColumn {
    name: String,
    unit: String,
    values: Vec<f64>,
}

/// Borrowing twin of [`JsonColumn`], so writing copies no samples.
#[derive(Serialize)]
struct JsonColumnRef<'a> {
    name: &'a str,
    unit: &'a str,
    values: &'a [f64],
}

#[derive(Serialize)]
struct JsonRecordingRef<'a> {
    format: &'a str,
    sample_rate_hz: f64,
    t0_s: f64,
    columns: Vec<JsonColumnRef<'a>>,
}

/// Reads a whole recording (every column) from JSON text.
pub fn read(bytes: &[u8]) -> Result<Recording, JsonError> {
    let mut de = serde_json::Deserializer::from_slice(bytes);
    let parsed: JsonRecording =
        serde_path_to_error::deserialize(&mut de).map_err(|e| JsonError::Syntax {
            path: e.path().to_string(),
            message: e.inner().to_string(),
        })?;
    de.end().map_err(|e| JsonError::Syntax {
        path: ".".to_owned(),
        message: e.to_string(),
    })?;
    if parsed.format != FORMAT {
        return Err(JsonError::Format(parsed.format));
    }
    let columns = parsed
        .columns
        .into_iter()
        .map(|c| Column::new(c.name, c.unit, c.values))
        .collect();
    Ok(Recording::new(parsed.sample_rate_hz, parsed.t0_s, columns)?)
}

/// Reads a recording from JSON text and keeps the columns `mapping` names, input then
/// output, with the file's units and time base.
pub fn read_mapped(bytes: &[u8], mapping: &Mapping) -> Result<Recording, JsonError> {
    let whole = read(bytes)?;
    let pick = |role: &'static str, name: &str| {
        whole
            .column(name)
            .cloned()
            .ok_or_else(|| JsonError::MissingColumn {
                role,
                name: name.to_owned(),
                available: whole
                    .columns()
                    .iter()
                    .map(|c| c.name().to_owned())
                    .collect(),
            })
    };
    let mut columns = vec![pick("input", &mapping.input.name)?];
    if let Some(output) = &mapping.output {
        columns.push(pick("output", &output.name)?);
    }
    Ok(Recording::new(
        whole.sample_rate_hz(),
        whole.t0_s(),
        columns,
    )?)
}

/// Writes `recording` as `piezolab.recording/1` JSON.
pub fn write<W: Write>(recording: &Recording, out: W) -> Result<(), WriteError> {
    let doc = JsonRecordingRef {
        format: FORMAT,
        sample_rate_hz: recording.sample_rate_hz(),
        t0_s: recording.t0_s(),
        columns: recording
            .columns()
            .iter()
            .map(|c| JsonColumnRef {
                name: c.name(),
                unit: c.unit(),
                values: c.values(),
            })
            .collect(),
    };
    let mut out = BufWriter::with_capacity(1 << 16, out);
    serde_json::to_writer(&mut out, &doc).map_err(|e| WriteError::Write(e.into()))?;
    out.flush().map_err(WriteError::Write)
}

/// Writes `recording` as JSON to the file `path` (see [`write()`]).
pub fn write_file(recording: &Recording, path: &Path) -> Result<(), WriteError> {
    let file = create_file(path)?;
    write(recording, file).map_err(|e| e.at(path))
}
