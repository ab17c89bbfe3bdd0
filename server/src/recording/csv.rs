//! CSV recordings: a header line, then one row per sample, read with the `csv` crate
//! and written with the shortest round-trip decimal of each value.
//!
//! Reading checks the whole file (UTF-8, every row's field count) but parses only the
//! mapped columns; a leading UTF-8 byte-order mark and blanks around cells are
//! ignored. Line numbers in errors are the file's, 1-based, the header being line 1.

use std::io::{BufWriter, Write};
use std::path::Path;

use ::csv::{ByteRecord, ReaderBuilder};
use thiserror::Error;

use super::{
    Column, Mapping, Recording, RecordingError, TimeBase, TimeError, WriteError, check_time_name,
    create_file, uniform_time_base,
};

/// Cells longer than this are cut in error messages.
const MAX_QUOTED_CHARS: usize = 40;

/// Why CSV content is not a valid recording.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum CsvError {
    /// No content at all (or only blanks).
    #[error("the file is empty (allowed: a header line, then 2 or more rows)")]
    Empty,
    /// Bytes that are not UTF-8.
    #[error("line {line}: not valid UTF-8 (allowed: UTF-8 text)")]
    NotUtf8 {
        /// 1-based line of the first invalid byte.
        line: u64,
    },
    /// The header has no column of the mapped name.
    #[error("line 1: no column `{name}` for the {role} (columns: {})", header.join(", "))]
    MissingColumn {
        /// `time`, `input` or `output`.
        role: &'static str,
        /// The name the mapping asks for.
        name: String,
        /// The header's column names.
        header: Vec<String>,
    },
    /// A row with fewer or more fields than the header.
    #[error(
        "line {line}: {found} fields, but the header has {expected} (allowed: {expected} fields per row; {detail})"
    )]
    FieldCount {
        /// 1-based line of the row.
        line: u64,
        /// Its number of fields.
        found: usize,
        /// The header's number of columns.
        expected: usize,
        /// Which column is missing, or how many fields are extra.
        detail: String,
    },
    /// An empty cell in a mapped column: a missing sample.
    #[error(
        "line {line}, column `{column}`: empty cell, a missing sample (allowed: a finite number)"
    )]
    EmptyCell {
        /// 1-based line of the row.
        line: u64,
        /// Header name of the column.
        column: String,
    },
    /// Text that is not a number.
    #[error(
        "line {line}, column `{column}`: {text:?} is not a number (allowed: a finite decimal number)"
    )]
    Text {
        /// 1-based line of the row.
        line: u64,
        /// Header name of the column.
        column: String,
        /// The cell (cut to 40 characters).
        text: String,
    },
    /// NaN or an infinite value (also a number too large for f64).
    #[error("line {line}, column `{column}`: {text:?} is not allowed (allowed: a finite number)")]
    NonFinite {
        /// 1-based line of the row.
        line: u64,
        /// Header name of the column.
        column: String,
        /// The cell (cut to 40 characters).
        text: String,
    },
    /// Fewer than 2 data rows.
    #[error("{rows} data rows are not allowed (allowed: 2 or more)")]
    TooFewRows {
        /// Number of data rows.
        rows: usize,
    },
    /// Time that does not increase.
    #[error(
        "line {line}, column `{column}`: time {value} is not greater than the previous {previous} (allowed: increasing time)"
    )]
    NotIncreasing {
        /// 1-based line of the row.
        line: u64,
        /// Header name of the time column.
        column: String,
        /// The time on that line.
        value: f64,
        /// The time on the line before.
        previous: f64,
    },
    /// A time step that differs from the median step by more than 1 % (an irregular
    /// clock, or missing samples).
    #[error(
        "line {line}, column `{column}`: time step {step} differs from the median step {median} by more than 1 % (allowed: uniform sampling; missing samples make a gap)"
    )]
    NonUniform {
        /// 1-based line of the row ending the step.
        line: u64,
        /// Header name of the time column.
        column: String,
        /// The step, in the column's unit.
        step: f64,
        /// The median step, in the column's unit.
        median: f64,
    },
    /// The columns do not make a valid recording (e.g. input and output are one column).
    #[error(transparent)]
    Recording(#[from] RecordingError),
    /// The CSV parser's own error (not expected for in-memory text).
    #[error("CSV parser: {0}")]
    Parser(String),
}

/// How a cell failed to be a finite number.
enum CellError {
    Empty,
    Text,
    NonFinite,
}

/// Parses one cell, ignoring blanks around it. `fast-float2` is correctly rounded like
/// `str::parse` and takes the bytes as they are, which saves a UTF-8 check per cell.
fn parse_cell(field: &[u8]) -> Result<f64, CellError> {
    let field = field.trim_ascii();
    if field.is_empty() {
        return Err(CellError::Empty);
    }
    let value: f64 = fast_float2::parse(field).map_err(|_| CellError::Text)?;
    if value.is_finite() {
        Ok(value)
    } else {
        Err(CellError::NonFinite)
    }
}

fn quote(field: &[u8]) -> String {
    let text = String::from_utf8_lossy(field.trim_ascii());
    if text.chars().count() > MAX_QUOTED_CHARS {
        let mut cut: String = text.chars().take(MAX_QUOTED_CHARS).collect();
        cut.push('…');
        cut
    } else {
        text.into_owned()
    }
}

fn line_of(record: &ByteRecord) -> u64 {
    record.position().map_or(0, |p| p.line())
}

fn parser_error(e: ::csv::Error) -> CsvError {
    CsvError::Parser(e.to_string())
}

fn reader(bytes: &[u8]) -> ::csv::Reader<&[u8]> {
    ReaderBuilder::new()
        .has_headers(false)
        .flexible(true)
        .from_reader(bytes)
}

/// The 1-based line on which record `index` (0 = the header) starts; only for errors.
fn line_of_record(bytes: &[u8], index: usize) -> u64 {
    let mut reader = reader(bytes);
    let mut record = ByteRecord::new();
    for _ in 0..=index {
        match reader.read_byte_record(&mut record) {
            Ok(true) => {}
            _ => return 0,
        }
    }
    line_of(&record)
}

/// Reads a recording from CSV text: the columns `mapping` names, input then output.
pub fn read(bytes: &[u8], mapping: &Mapping) -> Result<Recording, CsvError> {
    let bytes = bytes.strip_prefix(b"\xEF\xBB\xBF").unwrap_or(bytes);
    if bytes.trim_ascii().is_empty() {
        return Err(CsvError::Empty);
    }
    if let Err(e) = std::str::from_utf8(bytes) {
        let newlines = memchr::memchr_iter(b'\n', &bytes[..e.valid_up_to()]).count();
        return Err(CsvError::NotUtf8 {
            line: newlines as u64 + 1,
        });
    }

    let mut reader = reader(bytes);
    let mut record = ByteRecord::new();
    if !reader.read_byte_record(&mut record).map_err(parser_error)? {
        return Err(CsvError::Empty);
    }
    let header: Vec<String> = record
        .iter()
        .map(|name| String::from_utf8_lossy(name.trim_ascii()).into_owned())
        .collect();
    let find = |role: &'static str, name: &str| {
        header
            .iter()
            .position(|h| h == name)
            .ok_or_else(|| CsvError::MissingColumn {
                role,
                name: name.to_owned(),
                header: header.clone(),
            })
    };
    // One row per line unless cells are quoted across lines: enough room for all.
    let rows_max = memchr::memchr_iter(b'\n', bytes).count() + 1;
    let values = || Vec::with_capacity(rows_max);
    // (index in the row, header name, values): time (if any), input, output.
    let mut wanted: Vec<(usize, &str, Vec<f64>)> = Vec::with_capacity(3);
    if let TimeBase::Column { name, .. } = &mapping.time {
        wanted.push((find("time", name)?, name, values()));
    }
    wanted.push((
        find("input", &mapping.input.name)?,
        &mapping.input.name,
        values(),
    ));
    if let Some(output) = &mapping.output {
        wanted.push((find("output", &output.name)?, &output.name, values()));
    }

    let expected = header.len();
    while reader.read_byte_record(&mut record).map_err(parser_error)? {
        if record.len() != expected {
            let detail = if record.len() < expected {
                format!("column `{}` is missing", header[record.len()])
            } else {
                format!("{} extra", record.len() - expected)
            };
            return Err(CsvError::FieldCount {
                line: line_of(&record),
                found: record.len(),
                expected,
                detail,
            });
        }
        for (index, name, values) in &mut wanted {
            let field = &record[*index];
            match parse_cell(field) {
                Ok(v) => values.push(v),
                Err(kind) => {
                    let line = line_of(&record);
                    let column = (*name).to_owned();
                    return Err(match kind {
                        CellError::Empty => CsvError::EmptyCell { line, column },
                        CellError::Text => CsvError::Text {
                            line,
                            column,
                            text: quote(field),
                        },
                        CellError::NonFinite => CsvError::NonFinite {
                            line,
                            column,
                            text: quote(field),
                        },
                    });
                }
            }
        }
    }

    let rows = wanted.last().map_or(0, |w| w.2.len());
    if rows < 2 {
        return Err(CsvError::TooFewRows { rows });
    }
    let mut wanted = wanted.into_iter();
    let (sample_rate_hz, t0_s) = match &mapping.time {
        TimeBase::SampleRate {
            sample_rate_hz,
            t0_s,
        } => (*sample_rate_hz, *t0_s),
        TimeBase::Column { unit, .. } => {
            let Some((_, name, t)) = wanted.next() else {
                return Err(CsvError::Parser("time column lost".to_owned()));
            };
            uniform_time_base(&t, *unit).map_err(|e| {
                let column = name.to_owned();
                match e {
                    TimeError::NotIncreasing {
                        index,
                        previous,
                        value,
                    } => CsvError::NotIncreasing {
                        line: line_of_record(bytes, index + 1),
                        column,
                        value,
                        previous,
                    },
                    TimeError::NonUniform {
                        index,
                        step,
                        median,
                    } => CsvError::NonUniform {
                        line: line_of_record(bytes, index + 1),
                        column,
                        step,
                        median,
                    },
                }
            })?
        }
    };
    let units =
        std::iter::once(&mapping.input.unit).chain(mapping.output.as_ref().map(|o| &o.unit));
    let columns = wanted
        .zip(units)
        .map(|((_, name, values), unit)| Column::new(name, unit.as_str(), values))
        .collect();
    Ok(Recording::new(sample_rate_hz, t0_s, columns)?)
}

/// Writes the header line (the csv crate quotes names that need it).
fn write_header<'a, W: Write>(
    out: &mut W,
    names: impl IntoIterator<Item = &'a str>,
) -> Result<(), WriteError> {
    let mut header = ::csv::Writer::from_writer(out);
    header
        .write_record(names)
        .map_err(|e| WriteError::Write(e.into()))?;
    header.flush().map_err(WriteError::Write)
}

/// Writes `recording` as CSV: a header of the column names (after `time_column`, if
/// given, whose values are [`Recording::time_at_s`]), then one row per sample, each
/// value as the shortest decimal that reads back to the same `f64`.
pub fn write<W: Write>(
    recording: &Recording,
    out: W,
    time_column: Option<&str>,
) -> Result<(), WriteError> {
    check_time_name(recording, time_column)?;
    let mut out = BufWriter::with_capacity(1 << 16, out);
    let names = time_column
        .into_iter()
        .chain(recording.columns().iter().map(Column::name));
    write_header(&mut out, names)?;
    let columns: Vec<&[f64]> = recording.columns().iter().map(Column::values).collect();
    let mut float = zmij::Buffer::new();
    // Rows are gathered in a chunk and handed to the BufWriter (which then passes
    // them straight through) a few hundred at a time.
    const CHUNK_BYTES: usize = 1 << 16;
    let mut chunk = Vec::with_capacity(CHUNK_BYTES + 32 * (columns.len() + 1));
    for k in 0..recording.len() {
        if time_column.is_some() {
            chunk.extend_from_slice(float.format(recording.time_at_s(k)).as_bytes());
            chunk.push(b',');
        }
        for values in &columns {
            chunk.extend_from_slice(float.format_finite(values[k]).as_bytes());
            chunk.push(b',');
        }
        // Replace the row's last comma by the line end.
        if let Some(last) = chunk.last_mut() {
            *last = b'\n';
        }
        if chunk.len() >= CHUNK_BYTES {
            out.write_all(&chunk).map_err(WriteError::Write)?;
            chunk.clear();
        }
    }
    out.write_all(&chunk).map_err(WriteError::Write)?;
    out.flush().map_err(WriteError::Write)
}

/// Writes `recording` as CSV to the file `path` (see [`write()`]).
pub fn write_file(
    recording: &Recording,
    path: &Path,
    time_column: Option<&str>,
) -> Result<(), WriteError> {
    let file = create_file(path)?;
    write(recording, file, time_column).map_err(|e| e.at(path))
}

/// Writes CSV rows one at a time as they arrive (a recorder), each value as the
/// shortest decimal that reads back to the same `f64`. What was written survives a
/// crash up to the last [`RowWriter::flush`].
pub struct RowWriter<W: Write> {
    out: BufWriter<W>,
    columns: usize,
    float: zmij::Buffer,
    rows: u64,
}

impl<W: Write> RowWriter<W> {
    /// Starts the file with the header `names`.
    pub fn new(out: W, names: &[&str]) -> Result<Self, WriteError> {
        let mut out = BufWriter::with_capacity(1 << 16, out);
        write_header(&mut out, names.iter().copied())?;
        Ok(Self {
            out,
            columns: names.len(),
            float: zmij::Buffer::new(),
            rows: 0,
        })
    }

    /// Appends one row; it must have as many values as the header has names.
    pub fn write_row(&mut self, values: &[f64]) -> Result<(), WriteError> {
        if values.len() != self.columns {
            return Err(WriteError::Write(std::io::Error::new(
                std::io::ErrorKind::InvalidInput,
                format!(
                    "a row of {} values for {} columns",
                    values.len(),
                    self.columns
                ),
            )));
        }
        for (i, v) in values.iter().enumerate() {
            if i > 0 {
                self.out.write_all(b",").map_err(WriteError::Write)?;
            }
            self.out
                .write_all(self.float.format(*v).as_bytes())
                .map_err(WriteError::Write)?;
        }
        self.out.write_all(b"\n").map_err(WriteError::Write)?;
        self.rows += 1;
        Ok(())
    }

    /// Rows written so far.
    pub fn rows(&self) -> u64 {
        self.rows
    }

    /// Hands everything written so far to the file.
    pub fn flush(&mut self) -> Result<(), WriteError> {
        self.out.flush().map_err(WriteError::Write)
    }
}
