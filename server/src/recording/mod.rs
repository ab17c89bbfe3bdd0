//! Lab recordings in and out: uniformly sampled signal columns read from and written to
//! CSV, MATLAB `.mat` (level 5), JSON and HDF5 files.
//!
//! # The data
//! A [`Recording`] is a set of named columns (name, unit, `Vec<f64>` values) of equal
//! length, sampled uniformly at `sample_rate_hz` from `t0_s` on. Time is not stored:
//! [`Recording::time_s`] computes it. Construction validates everything: at least 2
//! samples, finite values, equal lengths, a positive finite sample rate, a finite
//! `t0_s`, unique non-empty names. A `Recording` that exists is valid.
//!
//! # Formats
//! - **CSV** ([`csv`]): a header line naming the columns, one row per sample. Time is
//!   either a column (in s, ms or us), from which the sample rate is derived, or absent
//!   and then the sample rate is given. Units are not in the file: the [`Mapping`]
//!   gives them. Written as `t,u,y` with the shortest decimal that reads back to the
//!   same `f64`.
//! - **MATLAB `.mat`, level 5** ([`mat`]): numeric row or column vectors (double,
//!   single or integer, compressed or not) found by variable name, mapped as for CSV.
//!   Written as double column vectors named after the columns.
//! - **JSON** ([`json`]): `{"format": "piezolab.recording/1", "sample_rate_hz": …,
//!   "t0_s": …, "columns": [{"name": …, "unit": …, "values": […]}, …]}`. The file
//!   carries its own time base and units; unknown keys are rejected.
//! - **HDF5** ([`h5`]): one float64 dataset per column with its `unit` attribute, the
//!   time base as root attributes (docs/recording-h5.md). Read as JSON is: the file's
//!   time base and units, the mapping's when the file has none.
//!
//! [`read_recording`] and [`write_recording`] choose the format by the file's
//! extension (`.csv`, `.mat`, `.json`, `.h5` or `.hdf5`).
//!
//! # The mapping
//! A [`Mapping`] says which columns (CSV) or variables (MAT) hold the time, the input
//! and the output, or that there is no time column and the sample rate is given; and
//! the unit of each (defaults: time s, input V, output um). A mapped read yields a
//! recording with two columns, input then output, named as in the file. For JSON the
//! mapping only picks the input and output columns by name.
//!
//! # Errors
//! Every reader returns a typed error and never panics on any input. Each message says
//! where (CSV: the 1-based line of the file and the column name; MAT: the variable and
//! the 1-based element; JSON: the field path such as `columns[1].values[37]`), what was
//! found, and what is allowed. A time column must increase with steps that differ from
//! their median by at most 1 % ([`MAX_STEP_DEVIATION`]); a gap of missing samples is
//! such a step.

pub mod csv;
pub mod h5;
pub mod json;
pub mod mat;

use std::fmt;
use std::path::{Path, PathBuf};
use std::str::FromStr;

use thiserror::Error;

pub use self::csv::CsvError;
pub use self::h5::H5Error;
pub use self::json::JsonError;
pub use self::mat::MatError;

/// Largest allowed relative deviation of one time step from the median step (1 %).
pub const MAX_STEP_DEVIATION: f64 = 0.01;

/// One signal: a name, a unit and one value per sample.
#[derive(Debug, Clone, PartialEq)]
pub struct Column {
    name: String,
    unit: String,
    values: Vec<f64>,
}

impl Column {
    /// A column; it is validated when it becomes part of a [`Recording`].
    pub fn new(name: impl Into<String>, unit: impl Into<String>, values: Vec<f64>) -> Self {
        Self {
            name: name.into(),
            unit: unit.into(),
            values,
        }
    }

    /// The column's name (a CSV header, a MAT variable, a JSON `name`).
    pub fn name(&self) -> &str {
        &self.name
    }

    /// The unit of the values, e.g. `V` or `um`.
    pub fn unit(&self) -> &str {
        &self.unit
    }

    /// The samples, one per sampling instant.
    pub fn values(&self) -> &[f64] {
        &self.values
    }

    /// The samples, giving up the name and unit.
    pub fn into_values(self) -> Vec<f64> {
        self.values
    }
}

/// Why a set of columns and a time base is not a valid [`Recording`].
#[derive(Debug, Clone, PartialEq, Error)]
pub enum RecordingError {
    /// No columns at all.
    #[error("field `columns`: 0 columns are not allowed (allowed: 1 or more)")]
    NoColumns,
    /// Fewer than two samples.
    #[error(
        "field `columns[0].values` (column `{name}`): {len} samples are not allowed (allowed: 2 or more)"
    )]
    TooFewSamples {
        /// Name of the first column.
        name: String,
        /// Its number of samples.
        len: usize,
    },
    /// A column's length differs from the first column's.
    #[error(
        "field `columns[{index}].values` (column `{name}`): {len} samples, but column `{first}` has {expected} (allowed: equal lengths)"
    )]
    LengthMismatch {
        /// Position of the column (0-based).
        index: usize,
        /// Its name.
        name: String,
        /// Its number of samples.
        len: usize,
        /// Name of the first column.
        first: String,
        /// The first column's number of samples.
        expected: usize,
    },
    /// A value is NaN or infinite.
    #[error(
        "field `columns[{index}].values[{sample}]` (column `{name}`): {value} is not allowed (allowed: finite numbers)"
    )]
    NonFinite {
        /// Position of the column (0-based).
        index: usize,
        /// Its name.
        name: String,
        /// Position of the sample (0-based).
        sample: usize,
        /// The value.
        value: f64,
    },
    /// The sample rate is not positive and finite.
    #[error("field `sample_rate_hz`: {0} is not allowed (allowed: positive and finite)")]
    SampleRate(f64),
    /// The start time is not finite.
    #[error("field `t0_s`: {0} is not allowed (allowed: finite)")]
    T0(f64),
    /// A column has an empty name.
    #[error(
        "field `columns[{0}].name`: an empty name is not allowed (allowed: 1 or more characters)"
    )]
    EmptyName(usize),
    /// Two columns share a name.
    #[error(
        "field `columns[{index}].name`: `{name}` is already the name of columns[{first}] (allowed: unique names)"
    )]
    DuplicateName {
        /// Position of the second column with the name (0-based).
        index: usize,
        /// The shared name.
        name: String,
        /// Position of the first column with the name (0-based).
        first: usize,
    },
}

/// Uniformly sampled signal columns of equal length, validated on construction.
#[derive(Debug, Clone, PartialEq)]
pub struct Recording {
    sample_rate_hz: f64,
    t0_s: f64,
    columns: Vec<Column>,
}

impl Recording {
    /// A recording sampled at `sample_rate_hz` from `t0_s` on; see the module doc for
    /// what is checked.
    pub fn new(
        sample_rate_hz: f64,
        t0_s: f64,
        columns: Vec<Column>,
    ) -> Result<Self, RecordingError> {
        if !(sample_rate_hz.is_finite() && sample_rate_hz > 0.0) {
            return Err(RecordingError::SampleRate(sample_rate_hz));
        }
        if !t0_s.is_finite() {
            return Err(RecordingError::T0(t0_s));
        }
        let first = columns.first().ok_or(RecordingError::NoColumns)?;
        let expected = first.values.len();
        if expected < 2 {
            return Err(RecordingError::TooFewSamples {
                name: first.name.clone(),
                len: expected,
            });
        }
        for (index, column) in columns.iter().enumerate() {
            if column.name.is_empty() {
                return Err(RecordingError::EmptyName(index));
            }
            if let Some(first_with_name) =
                columns[..index].iter().position(|c| c.name == column.name)
            {
                return Err(RecordingError::DuplicateName {
                    index,
                    name: column.name.clone(),
                    first: first_with_name,
                });
            }
            if column.values.len() != expected {
                return Err(RecordingError::LengthMismatch {
                    index,
                    name: column.name.clone(),
                    len: column.values.len(),
                    first: first.name.clone(),
                    expected,
                });
            }
            if let Some(sample) = column.values.iter().position(|v| !v.is_finite()) {
                return Err(RecordingError::NonFinite {
                    index,
                    name: column.name.clone(),
                    sample,
                    value: column.values[sample],
                });
            }
        }
        Ok(Self {
            sample_rate_hz,
            t0_s,
            columns,
        })
    }

    /// Samples per second.
    pub fn sample_rate_hz(&self) -> f64 {
        self.sample_rate_hz
    }

    /// The sampling period, 1 / `sample_rate_hz`.
    pub fn ts_s(&self) -> f64 {
        1.0 / self.sample_rate_hz
    }

    /// Time of the first sample.
    pub fn t0_s(&self) -> f64 {
        self.t0_s
    }

    /// Number of samples (of every column).
    pub fn len(&self) -> usize {
        self.columns[0].values.len()
    }

    /// Always false: a recording has at least 2 samples.
    pub fn is_empty(&self) -> bool {
        false
    }

    /// All columns, in order.
    pub fn columns(&self) -> &[Column] {
        &self.columns
    }

    /// The column called `name`, if any.
    pub fn column(&self, name: &str) -> Option<&Column> {
        self.columns.iter().find(|c| c.name == name)
    }

    /// The values of the column called `name`, if any.
    pub fn values(&self, name: &str) -> Option<&[f64]> {
        self.column(name).map(Column::values)
    }

    /// The time of sample k, `t0_s + k / sample_rate_hz`.
    pub fn time_at_s(&self, k: usize) -> f64 {
        self.t0_s + k as f64 / self.sample_rate_hz
    }

    /// The time of every sample, `t0_s + k / sample_rate_hz`.
    pub fn time_s(&self) -> Vec<f64> {
        (0..self.len()).map(|k| self.time_at_s(k)).collect()
    }

    /// The columns, giving up the time base.
    pub fn into_columns(self) -> Vec<Column> {
        self.columns
    }
}

/// The unit of a time column.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TimeUnit {
    /// Seconds.
    S,
    /// Milliseconds.
    Ms,
    /// Microseconds.
    Us,
}

impl TimeUnit {
    /// Seconds per unit.
    pub fn to_s(self) -> f64 {
        match self {
            Self::S => 1.0,
            Self::Ms => 1e-3,
            Self::Us => 1e-6,
        }
    }
}

impl fmt::Display for TimeUnit {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Self::S => "s",
            Self::Ms => "ms",
            Self::Us => "us",
        })
    }
}

/// A time unit that is none of s, ms, us.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
#[error("field `time unit`: `{0}` is not allowed (allowed: s, ms, us)")]
pub struct TimeUnitError(pub String);

impl FromStr for TimeUnit {
    type Err = TimeUnitError;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "s" => Ok(Self::S),
            "ms" => Ok(Self::Ms),
            "us" | "µs" => Ok(Self::Us),
            other => Err(TimeUnitError(other.to_owned())),
        }
    }
}

/// Where the sampling instants come from.
#[derive(Debug, Clone, PartialEq)]
pub enum TimeBase {
    /// A time column (CSV header name or MAT variable) in `unit`; the sample rate is
    /// the mean step's inverse, after checking the steps are uniform.
    Column {
        /// Name of the time column.
        name: String,
        /// Its unit.
        unit: TimeUnit,
    },
    /// No time column: samples are `1 / sample_rate_hz` apart from `t0_s` on.
    SampleRate {
        /// Samples per second.
        sample_rate_hz: f64,
        /// Time of the first sample.
        t0_s: f64,
    },
}

/// A column to read: its name in the file and the unit of its values.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ColumnSpec {
    /// Name in the file (CSV header, MAT variable, JSON `name`).
    pub name: String,
    /// Unit given to the values (CSV and MAT carry none).
    pub unit: String,
}

/// Which columns of a file hold time, input and output.
#[derive(Debug, Clone, PartialEq)]
pub struct Mapping {
    /// The time column, or the sample rate when there is none.
    pub time: TimeBase,
    /// The stage's input (the command), unit V by default.
    pub input: ColumnSpec,
    /// The stage's output (the sensor), unit um by default; `None` for an input-only
    /// recording (e.g. the input of `piezolab simulate`).
    pub output: Option<ColumnSpec>,
}

impl Mapping {
    /// Time in column `time` (s), input in `input` (V), output in `output` (um).
    pub fn time_column(time: &str, input: &str, output: &str) -> Self {
        Self {
            time: TimeBase::Column {
                name: time.to_owned(),
                unit: TimeUnit::S,
            },
            input: ColumnSpec {
                name: input.to_owned(),
                unit: "V".to_owned(),
            },
            output: Some(ColumnSpec {
                name: output.to_owned(),
                unit: "um".to_owned(),
            }),
        }
    }

    /// No time column: sampled at `sample_rate_hz` from t = 0; input in `input` (V),
    /// output in `output` (um).
    pub fn sample_rate(sample_rate_hz: f64, input: &str, output: &str) -> Self {
        Self {
            time: TimeBase::SampleRate {
                sample_rate_hz,
                t0_s: 0.0,
            },
            ..Self::time_column("", input, output)
        }
    }

    /// The same mapping with other units for input and output.
    pub fn with_units(mut self, input_unit: &str, output_unit: &str) -> Self {
        input_unit.clone_into(&mut self.input.unit);
        if let Some(o) = &mut self.output {
            output_unit.clone_into(&mut o.unit);
        }
        self
    }

    /// The same mapping with the time column in another unit (no effect without one).
    pub fn with_time_unit(mut self, time_unit: TimeUnit) -> Self {
        if let TimeBase::Column { unit, .. } = &mut self.time {
            *unit = time_unit;
        }
        self
    }
}

/// Why a time vector is not a uniform, increasing time base (indices 0-based).
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) enum TimeError {
    /// `t[index] <= t[index - 1]`.
    NotIncreasing {
        index: usize,
        previous: f64,
        value: f64,
    },
    /// `t[index] - t[index - 1]` differs from the median step by more than 1 %.
    NonUniform {
        index: usize,
        step: f64,
        median: f64,
    },
}

/// Checks that `t` (finite, at least 2 values) increases in uniform steps and returns
/// `(sample_rate_hz, t0_s)` for times in `unit`.
///
/// The rate is `(n − 1) / (t[n−1] − t[0])`, the mean step's inverse: it averages the
/// file's rounding of t instead of taking one rounded step.
///
/// One pass finds the smallest and largest step. The median lies between them, so
/// when `max − min <= 1 % · min` no step can be farther than 1 % from it and the
/// median is not needed (both differences are exact in floating point, as the steps
/// are within a factor 2 of each other, and rounding `0.01 · min` up to
/// `0.01 · median` keeps the order). Only other time columns take the median.
pub(crate) fn uniform_time_base(t: &[f64], unit: TimeUnit) -> Result<(f64, f64), TimeError> {
    let (Some(&first), Some(&last)) = (t.first(), t.last()) else {
        return Err(TimeError::NotIncreasing {
            index: 0,
            previous: f64::NAN,
            value: f64::NAN,
        });
    };
    let (mut min, mut max) = (f64::INFINITY, 0.0_f64);
    for (k, pair) in t.windows(2).enumerate() {
        let step = pair[1] - pair[0];
        // NaN comes from infinite times.
        if step <= 0.0 || step.is_nan() {
            return Err(TimeError::NotIncreasing {
                index: k + 1,
                previous: pair[0],
                value: pair[1],
            });
        }
        min = min.min(step);
        max = max.max(step);
    }
    if max - min > MAX_STEP_DEVIATION * min {
        check_steps_against_median(t)?;
    }
    let span_s = (last - first) * unit.to_s();
    Ok(((t.len() - 1) as f64 / span_s, first * unit.to_s()))
}

/// The first step of `t` (increasing, at least 2 values) farther than 1 % from the
/// median step, as an error.
fn check_steps_against_median(t: &[f64]) -> Result<(), TimeError> {
    let mut steps: Vec<f64> = t.windows(2).map(|pair| pair[1] - pair[0]).collect();
    let mid = steps.len() / 2;
    let median = if steps.is_empty() {
        0.0
    } else {
        *steps.select_nth_unstable_by(mid, f64::total_cmp).1
    };
    // `steps` is reordered now; the steps are taken again from `t`, in order.
    let tolerance = MAX_STEP_DEVIATION * median;
    match t
        .windows(2)
        .position(|pair| ((pair[1] - pair[0]) - median).abs() > tolerance)
    {
        Some(k) => Err(TimeError::NonUniform {
            index: k + 1,
            step: t[k + 1] - t[k],
            median,
        }),
        None => Ok(()),
    }
}

/// The file formats, by extension.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Format {
    /// `.csv`
    Csv,
    /// `.mat` (level 5)
    Mat,
    /// `.json`
    Json,
    /// `.h5` or `.hdf5`
    H5,
}

impl Format {
    /// The format for `path`'s extension (case-insensitive), if it names one.
    pub fn from_path(path: &Path) -> Option<Self> {
        match extension(path).as_str() {
            "csv" => Some(Self::Csv),
            "mat" => Some(Self::Mat),
            "json" => Some(Self::Json),
            "h5" | "hdf5" => Some(Self::H5),
            _ => None,
        }
    }
}

/// `path`'s extension in lower case, empty when there is none.
fn extension(path: &Path) -> String {
    path.extension()
        .map(|e| e.to_string_lossy().to_ascii_lowercase())
        .unwrap_or_default()
}

/// Why a recording could not be read from a file.
#[derive(Debug, Error)]
pub enum ReadError {
    /// The file could not be read.
    #[error("`{path}`: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// What the OS said.
        source: std::io::Error,
    },
    /// The extension names no known format.
    #[error("`{path}`: extension `{ext}` is not supported (allowed: .csv, .mat, .json, .h5, .hdf5)", ext = display_ext(.ext))]
    Extension {
        /// The file.
        path: PathBuf,
        /// Its extension, lower case, without the dot (empty when there is none).
        ext: String,
    },
    /// The CSV content is not a valid recording.
    #[error("`{path}`: {source}")]
    Csv {
        /// The file.
        path: PathBuf,
        /// What is wrong, and where.
        source: CsvError,
    },
    /// The MAT content is not a valid recording.
    #[error("`{path}`: {source}")]
    Mat {
        /// The file.
        path: PathBuf,
        /// What is wrong, and where.
        source: MatError,
    },
    /// The JSON content is not a valid recording.
    #[error("`{path}`: {source}")]
    Json {
        /// The file.
        path: PathBuf,
        /// What is wrong, and where.
        source: JsonError,
    },
    /// The HDF5 content is not a valid recording.
    #[error("`{path}`: {source}")]
    H5 {
        /// The file.
        path: PathBuf,
        /// What is wrong, and where.
        source: H5Error,
    },
}

fn display_ext(ext: &str) -> String {
    if ext.is_empty() {
        "(none)".to_owned()
    } else {
        format!(".{ext}")
    }
}

/// Why a recording could not be written to a file.
#[derive(Debug, Error)]
pub enum WriteError {
    /// The file could not be written.
    #[error("`{path}`: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// What the OS said.
        source: std::io::Error,
    },
    /// Writing to a stream that is not a named file failed.
    #[error("writing: {0}")]
    Write(std::io::Error),
    /// The extension names no known format.
    #[error("`{path}`: extension `{ext}` is not supported (allowed: .csv, .mat, .json, .h5, .hdf5)", ext = display_ext(.ext))]
    Extension {
        /// The file.
        path: PathBuf,
        /// Its extension, lower case, without the dot (empty when there is none).
        ext: String,
    },
    /// The time column's name is also a data column's.
    #[error(
        "field `time column`: `{0}` is already a column's name (allowed: a name no column has)"
    )]
    TimeName(String),
    /// A name that MATLAB cannot use as a variable name.
    #[error(
        "column `{0}`: not a MATLAB variable name (allowed: a letter, then letters, digits or _, at most 63 characters)"
    )]
    MatName(String),
    /// The MAT encoder refused the data (e.g. more samples than the format's 32-bit sizes hold).
    #[error("MAT encoding: {0}")]
    Mat(String),
    /// A name that cannot name an HDF5 dataset, group or attribute.
    #[error(
        "column `{0}`: not an HDF5 name (allowed: 1 or more characters, no `/` or NUL, not `.`)"
    )]
    H5Name(String),
    /// libhdf5 refused to write (a full disk, a text with a NUL, ...).
    #[error("HDF5 writing: {0}")]
    H5(String),
}

impl WriteError {
    /// The same error, a stream failure now naming the file `path`.
    pub(crate) fn at(self, path: &Path) -> Self {
        match self {
            Self::Write(source) => Self::Io {
                path: path.to_owned(),
                source,
            },
            other => other,
        }
    }
}

/// Reads the recording in `path`, choosing the format by extension (`.csv`, `.mat`,
/// `.json`, `.h5`, `.hdf5`) and the columns by `mapping`: input, then output.
pub fn read_recording(path: impl AsRef<Path>, mapping: &Mapping) -> Result<Recording, ReadError> {
    let path = path.as_ref();
    let format = Format::from_path(path).ok_or_else(|| ReadError::Extension {
        path: path.to_owned(),
        ext: extension(path),
    })?;
    let bytes = || {
        std::fs::read(path).map_err(|source| ReadError::Io {
            path: path.to_owned(),
            source,
        })
    };
    let at = path.to_owned();
    match format {
        Format::Csv => {
            csv::read(&bytes()?, mapping).map_err(|source| ReadError::Csv { path: at, source })
        }
        Format::Mat => {
            mat::read(&bytes()?, mapping).map_err(|source| ReadError::Mat { path: at, source })
        }
        Format::Json => json::read_mapped(&bytes()?, mapping)
            .map_err(|source| ReadError::Json { path: at, source }),
        Format::H5 => {
            // libhdf5 reads the file itself; a missing one is still an I/O error.
            std::fs::metadata(path).map_err(|source| ReadError::Io {
                path: path.to_owned(),
                source,
            })?;
            h5::read(path, mapping).map_err(|source| ReadError::H5 { path: at, source })
        }
    }
}

/// Writes `recording` to `path` in the format its extension names. CSV, MAT and HDF5
/// get a time column called `time_column` first when it is given; JSON stores the time
/// base itself and ignores it.
pub fn write_recording(
    recording: &Recording,
    path: impl AsRef<Path>,
    time_column: Option<&str>,
) -> Result<(), WriteError> {
    let path = path.as_ref();
    let format = Format::from_path(path).ok_or_else(|| WriteError::Extension {
        path: path.to_owned(),
        ext: extension(path),
    })?;
    match format {
        Format::Csv => csv::write_file(recording, path, time_column),
        Format::Mat => mat::write_file(recording, path, time_column),
        Format::Json => json::write_file(recording, path),
        Format::H5 => h5::write_file(recording, path, time_column),
    }
}

/// Opens `path` for writing, with the error naming it.
pub(crate) fn create_file(path: &Path) -> Result<std::fs::File, WriteError> {
    std::fs::File::create(path).map_err(|source| WriteError::Io {
        path: path.to_owned(),
        source,
    })
}

/// Checks that `time_column` is not a data column's name.
pub(crate) fn check_time_name(
    recording: &Recording,
    time_column: Option<&str>,
) -> Result<(), WriteError> {
    match time_column {
        Some(name) if recording.column(name).is_some() => {
            Err(WriteError::TimeName(name.to_owned()))
        }
        _ => Ok(()),
    }
}
