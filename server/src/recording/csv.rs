//! CSV recordings: a header line, then one row per sample, read in one pass over the
//! file's bytes and written with the shortest round-trip decimal of each value.
//!
//! Reading checks the whole file (UTF-8, every row's field count) but parses only the
//! mapped columns; a leading UTF-8 byte-order mark and blanks around cells are
//! ignored. Line numbers in errors are the file's, 1-based, the header being line 1.
//!
//! # Two record splitters, one meaning
//! A file without a quote character and without a carriage return that does not end a
//! line (nearly every recording) is split by [`PlainRecords`]: lines at `\n` (a
//! preceding `\r` dropped, empty lines skipped), fields at `,`, located with `memchr`
//! in place. Any other file goes through the `csv` crate, which also handles quoted
//! cells spanning lines. Both give the same records and the same line numbers (a unit
//! test compares them on random text); the fast one only avoids the general parser's
//! state machine and its copy of every cell.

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

/// The 1-based line on which `record` starts, `bytes` being what the reader read.
///
/// The `csv` crate's position is where it stood after the previous record: before the
/// `\n` of a `\r\n` and before any empty lines, which it skips afterwards. Those line
/// feeds are counted here, so the line is the record's own.
fn line_of(bytes: &[u8], record: &ByteRecord) -> u64 {
    let Some(p) = record.position() else {
        return 0;
    };
    let skipped = bytes
        .get(p.byte() as usize..)
        .unwrap_or_default()
        .iter()
        .take_while(|&&b| b == b'\r' || b == b'\n')
        .filter(|&&b| b == b'\n')
        .count();
    p.line() + skipped as u64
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
    line_of(bytes, &record)
}

/// A record splitter: the file's records one at a time, each its fields and the line
/// it is reported on.
trait Records {
    /// Moves to the next record; false at the end of the file.
    fn advance(&mut self) -> Result<bool, CsvError>;
    /// Number of fields of the current record.
    fn len(&self) -> usize;
    /// Field `i` (< `len`) of the current record, as in the file.
    fn field(&self, i: usize) -> &[u8];
    /// The 1-based line the current record is reported on.
    fn line(&self) -> u64;
}

/// The `csv` crate's reader of `bytes` and its one reused record.
struct GeneralRecords<'a> {
    bytes: &'a [u8],
    reader: ::csv::Reader<&'a [u8]>,
    record: ByteRecord,
}

impl Records for GeneralRecords<'_> {
    fn advance(&mut self) -> Result<bool, CsvError> {
        self.reader
            .read_byte_record(&mut self.record)
            .map_err(parser_error)
    }
    fn len(&self) -> usize {
        self.record.len()
    }
    fn field(&self, i: usize) -> &[u8] {
        &self.record[i]
    }
    fn line(&self) -> u64 {
        line_of(self.bytes, &self.record)
    }
}

/// True if the `csv` crate's records of `bytes` are its lines split at commas: no
/// quote character, and every `\r` ends a line (`\r\n`).
fn is_plain(bytes: &[u8]) -> bool {
    memchr::memchr2_iter(b'"', b'\r', bytes)
        .all(|i| bytes[i] == b'\r' && bytes.get(i + 1) == Some(&b'\n'))
}

/// The records of a file for which [`is_plain`] holds, as the `csv` crate reads them:
/// a record per non-empty line (without its `\r\n` or `\n`), fields split at commas.
struct PlainRecords<'a> {
    bytes: &'a [u8],
    /// Every comma and line feed of `bytes`, in order.
    hits: memchr::Memchr2<'a>,
    /// Where the next line starts; past the end when all is read.
    start: usize,
    /// The 1-based line starting at `start`.
    next_line: u64,
    /// The current record: where it starts, the end of each of its fields, its line.
    record_start: usize,
    ends: Vec<usize>,
    line: u64,
}

impl<'a> PlainRecords<'a> {
    fn new(bytes: &'a [u8]) -> Self {
        Self {
            bytes,
            hits: memchr::memchr2_iter(b',', b'\n', bytes),
            start: 0,
            next_line: 1,
            record_start: 0,
            ends: Vec::with_capacity(16),
            line: 1,
        }
    }
}

impl Records for PlainRecords<'_> {
    fn advance(&mut self) -> Result<bool, CsvError> {
        while self.start <= self.bytes.len() {
            let line = self.next_line;
            let line_start = self.start;
            self.ends.clear();
            let line_end = loop {
                match self.hits.next() {
                    Some(i) if self.bytes[i] == b',' => self.ends.push(i),
                    Some(i) => break i,
                    None => break self.bytes.len(),
                }
            };
            self.start = line_end + 1;
            self.next_line += 1;
            let mut end = line_end;
            if end > line_start && self.bytes[end - 1] == b'\r' {
                end -= 1;
            }
            if self.ends.is_empty() && end == line_start {
                continue;
            }
            self.ends.push(end);
            self.record_start = line_start;
            self.line = line;
            return Ok(true);
        }
        Ok(false)
    }

    fn len(&self) -> usize {
        self.ends.len()
    }
    fn field(&self, i: usize) -> &[u8] {
        let start = if i == 0 {
            self.record_start
        } else {
            self.ends[i - 1] + 1
        };
        &self.bytes[start..self.ends[i]]
    }
    fn line(&self) -> u64 {
        self.line
    }
}

/// A mapped column being read: its index in the row, its header name, its values.
type Wanted<'m> = (usize, &'m str, Vec<f64>);

/// Checks `record`'s field count and appends its mapped cells to `wanted`.
#[inline]
fn take_row(
    record: &impl Records,
    header: &[String],
    wanted: &mut [Wanted],
) -> Result<(), CsvError> {
    let expected = header.len();
    let found = record.len();
    if found != expected {
        let detail = if found < expected {
            format!("column `{}` is missing", header[found])
        } else {
            format!("{} extra", found - expected)
        };
        return Err(CsvError::FieldCount {
            line: record.line(),
            found,
            expected,
            detail,
        });
    }
    for (index, name, values) in wanted {
        let field = record.field(*index);
        match parse_cell(field) {
            Ok(v) => values.push(v),
            Err(kind) => {
                let line = record.line();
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
    Ok(())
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

    if is_plain(bytes) {
        read_records(PlainRecords::new(bytes), bytes, mapping)
    } else {
        let records = GeneralRecords {
            bytes,
            reader: reader(bytes),
            record: ByteRecord::new(),
        };
        read_records(records, bytes, mapping)
    }
}

/// [`read`] after the checks of the whole text, with either splitter.
fn read_records(
    mut records: impl Records,
    bytes: &[u8],
    mapping: &Mapping,
) -> Result<Recording, CsvError> {
    if !records.advance()? {
        return Err(CsvError::Empty);
    }
    let header: Vec<String> = (0..records.len())
        .map(|i| String::from_utf8_lossy(records.field(i).trim_ascii()).into_owned())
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
    // Time (if any), input, output.
    let mut wanted: Vec<Wanted> = Vec::with_capacity(3);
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

    while records.advance()? {
        take_row(&records, &header, &mut wanted)?;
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
    let mut chunk = vec![0u8; CHUNK_BYTES + (MAX_F64_CHARS + 1) * (columns.len() + 1)];
    let mut n = 0;
    for k in 0..recording.len() {
        if time_column.is_some() {
            n = put(
                &mut chunk,
                n,
                float.format(recording.time_at_s(k)).as_bytes(),
            );
            chunk[n] = b',';
            n += 1;
        }
        for values in &columns {
            n = put(&mut chunk, n, float.format_finite(values[k]).as_bytes());
            chunk[n] = b',';
            n += 1;
        }
        // Replace the row's last comma by the line end.
        chunk[n - 1] = b'\n';
        if n >= CHUNK_BYTES {
            out.write_all(&chunk[..n]).map_err(WriteError::Write)?;
            n = 0;
        }
    }
    out.write_all(&chunk[..n]).map_err(WriteError::Write)?;
    out.flush().map_err(WriteError::Write)
}

/// The longest shortest-round-trip decimal of an `f64`, `-2.2250738585072014e-308`.
const MAX_F64_CHARS: usize = 24;

/// Copies `text` (a formatted number) to `buf[at..]` and returns the end.
///
/// Two or three overlapping copies of a fixed 8 (or 4) bytes, which compile to a few
/// moves, instead of a `memcpy` call of a variable length: the call was a tenth of the
/// writer's time.
#[inline(always)]
fn put(buf: &mut [u8], at: usize, text: &[u8]) -> usize {
    let len = text.len();
    if !(4..=MAX_F64_CHARS).contains(&len) {
        buf[at..at + len].copy_from_slice(text);
        return at + len;
    }
    // One bounds check for the whole number.
    let dst = &mut buf[at..at + MAX_F64_CHARS];
    if len >= 8 {
        dst[..8].copy_from_slice(&text[..8]);
        if len > 16 {
            dst[8..16].copy_from_slice(&text[8..16]);
        }
        dst[len - 8..len].copy_from_slice(&text[len - 8..]);
    } else {
        dst[..4].copy_from_slice(&text[..4]);
        dst[len - 4..len].copy_from_slice(&text[len - 4..]);
    }
    at + len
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

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    /// Every record as `(line, fields)`, by either splitter.
    fn records(mut r: impl Records) -> Vec<(u64, Vec<Vec<u8>>)> {
        let mut all = Vec::new();
        while r.advance().expect("in-memory text") {
            all.push((
                r.line(),
                (0..r.len()).map(|i| r.field(i).to_vec()).collect(),
            ));
        }
        all
    }

    fn general(bytes: &[u8]) -> GeneralRecords<'_> {
        GeneralRecords {
            bytes,
            reader: reader(bytes),
            record: ByteRecord::new(),
        }
    }

    /// Text for which `is_plain` holds: cells of digits, signs, blanks and letters,
    /// commas, `\n` and `\r\n` line ends, empty lines, an end with or without one.
    fn plain_text() -> impl Strategy<Value = String> {
        prop::collection::vec(
            prop_oneof![
                6 => "[0-9]{1,4}",
                2 => Just(",".to_owned()),
                2 => Just("\n".to_owned()),
                1 => Just("\r\n".to_owned()),
                1 => Just(".".to_owned()),
                1 => Just("-".to_owned()),
                1 => Just("e".to_owned()),
                1 => Just(" ".to_owned()),
                1 => Just("\t".to_owned()),
                1 => Just("nan".to_owned()),
                1 => Just("t".to_owned()),
                1 => Just("u".to_owned()),
                1 => Just("y".to_owned()),
                1 => Just("é".to_owned()),
            ],
            0..80,
        )
        .prop_map(|parts| parts.concat())
    }

    #[test]
    fn plain_means_no_quote_and_no_bare_carriage_return() {
        assert!(is_plain(b"t,u\r\n0,1\n"));
        assert!(is_plain(b""));
        assert!(!is_plain(b"t,\"u\"\n"));
        assert!(!is_plain(b"t,u\r0,1\n"));
        assert!(!is_plain(b"t,u\r"));
        assert!(!is_plain(b"t,u\r\r\n"));
    }

    #[test]
    fn both_splitters_report_each_record_on_its_own_line() {
        let text = b"t,u\n\n0,1\r\n\r\n\n1,2\n,\n3";
        let plain = records(PlainRecords::new(text));
        assert_eq!(plain, records(general(text)));
        let lines: Vec<u64> = plain.iter().map(|r| r.0).collect();
        // Each record on its own line, after `\r\n` and empty lines too.
        assert_eq!(lines, [1, 3, 6, 7, 8]);
    }

    #[test]
    fn rows_are_the_numbers_joined_for_every_length_of_number() {
        // From "0.0" (3 characters) to "-2.2250738585072014e-308" (24).
        let u: Vec<f64> = (0..40)
            .map(|i| match i % 8 {
                0 => 0.0,
                1 => -(i as f64),
                2 => 1.0 / (i as f64 + 3.0),
                3 => -f64::MIN_POSITIVE * (i as f64 + 1.0),
                4 => 1e300 / (i as f64 + 1.0),
                5 => 123456.75,
                6 => -5e-324,
                _ => (i as f64).sqrt(),
            })
            .collect();
        let y: Vec<f64> = u.iter().rev().map(|v| -v * 0.7).collect();
        let rec = Recording::new(
            5000.0,
            -1.5,
            vec![
                Column::new("u", "V", u.clone()),
                Column::new("y", "um", y.clone()),
            ],
        )
        .expect("valid");
        let mut out = Vec::new();
        write(&rec, &mut out, Some("t")).expect("in memory");
        let mut f = zmij::Buffer::new();
        let mut expected = "t,u,y\n".to_owned();
        for k in 0..u.len() {
            expected += &format!(
                "{},{},{}\n",
                f.format(rec.time_at_s(k)).to_owned(),
                f.format(u[k]).to_owned(),
                f.format(y[k]).to_owned()
            );
        }
        assert_eq!(String::from_utf8(out).expect("utf-8"), expected);
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(512))]

        #[test]
        fn both_splitters_give_the_same_records(text in plain_text()) {
            let bytes = text.as_bytes();
            prop_assume!(is_plain(bytes));
            prop_assert_eq!(records(PlainRecords::new(bytes)), records(general(bytes)));
        }

        #[test]
        fn both_splitters_give_the_same_recording_or_error(
            rows in prop::collection::vec(
                prop::collection::vec(prop_oneof!["-?[0-9]{1,3}(\\.[0-9]{0,3})?", " ?[a-z0-9.]{0,3} ?"], 1..5),
                0..8,
            ),
            crlf in any::<bool>(),
        ) {
            let end = if crlf { "\r\n" } else { "\n" };
            let text: String = std::iter::once("t,u,y".to_owned())
                .chain(rows.iter().map(|r| r.join(",")))
                .map(|line| line + end)
                .collect();
            let bytes = text.as_bytes();
            prop_assume!(is_plain(bytes));
            let mapping = Mapping::time_column("t", "u", "y");
            let plain = read_records(PlainRecords::new(bytes), bytes, &mapping);
            let general = read_records(general(bytes), bytes, &mapping);
            prop_assert_eq!(plain, general);
        }
    }
}
